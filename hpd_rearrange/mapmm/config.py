"""`MapMMConfig`: the map-based system's env settings (`TrainConfig.mapmm` when
`env_kind: mapmm`). Plain data, importable without the robot model or the IK."""

from __future__ import annotations

from dataclasses import dataclass, field

from .spec import MAIN_TASKS
from .tasks import MAPMM_TASK_NAMES, RewardConfig


@dataclass
class MapMMConfig:
    main_task: str = "task1"  # what "main" is: "task1" | "task2"
    tasks: dict[str, int] = field(default_factory=lambda: {"main": 8})  # instances per MAPMM_TASK_NAMES entry
    seed: int = 0  # the env's RNG (which training episode each reset draws)
    episode_seed: int = 0  # seed family of the generated training episodes (evaluation sets use 1001/1002)
    episode_pool: int = 100_000  # training episodes are indices 0..pool-1 of that family
    max_episode_steps: int | None = None  # None: per episode, its gripper path at full speed + 300 steps
    dt: float = 0.1
    base_speed: float = 0.2
    base_yaw_rate: float = 1.0
    ee_speed: float = 0.1
    ee_angular_speed: float = 0.3
    ik_iters: int = 8
    head_start_steps: int = 20  # N²M²'s head start: the desired gripper pose waits this long at the start
    # "ee": the policy commands the base (2-D), the IK moves the arm (the paper's system);
    # "joint": End-to-End (Tab. I's baseline): the policy also outputs the 7 arm joint velocities
    # (9-D action, ≤ joint_speed rad/s each) and no IK runs; a step whose gripper misses the
    # desired pose by the IK tolerance, or whose arm would collide, counts as an IK failure.
    action_mode: str = "ee"
    joint_speed: float = 1.0
    # Share of `open` sub-skill resets that start with the gripper already holding the handle (the
    # base drawn where the arm reaches it; `MapMMVecEnv._start_at_grasp`), so that the pull is
    # practised more often; 0 (the default): every open episode starts 1.2–2.2 m away.
    open_from_grasp: float = 0.0
    # Observe the desired gripper pose's velocity (`ee_velocity`) as a share of the motion
    # generator's limits (linear / ee_speed, angular / ee_angular_speed: each within [-1, 1])
    # instead of in m/s and rad/s (≤ 0.1 and ≤ 0.3), so that it is on the scale of the other
    # inputs; False (the default) keeps the trained checkpoints' observation.
    scaled_velocity_obs: bool = False
    reward: RewardConfig = field(default_factory=RewardConfig)

    def __post_init__(self) -> None:
        if self.main_task not in MAIN_TASKS:
            raise ValueError(f"mapmm.main_task: expected one of {MAIN_TASKS}, got {self.main_task!r}")
        unknown = set(self.tasks) - set(MAPMM_TASK_NAMES)
        if unknown:
            raise ValueError(f"mapmm.tasks: unknown task names {sorted(unknown)} (known: {list(MAPMM_TASK_NAMES)})")
        if any((not isinstance(v, int)) or v < 0 for v in self.tasks.values()):
            raise ValueError(f"mapmm.tasks: counts must be integers ≥ 0, got {self.tasks}")
        if sum(self.tasks.values()) == 0:
            raise ValueError("mapmm.tasks: every task has 0 instances")
        if self.main_task == "task1" and self.tasks.get("open", 0):
            raise ValueError("mapmm.tasks: 'open' is a Task 2 sub-skill (Task 1 has no door)")
        if self.action_mode not in ("ee", "joint"):
            raise ValueError(f"mapmm.action_mode: expected ee or joint, got {self.action_mode!r}")
        for name in ("dt", "base_speed", "base_yaw_rate", "ee_speed", "ee_angular_speed", "joint_speed"):
            if not getattr(self, name) > 0:
                raise ValueError(f"mapmm.{name}: must be > 0, got {getattr(self, name)}")
        if self.head_start_steps < 0:
            raise ValueError(f"mapmm.head_start_steps: must be ≥ 0, got {self.head_start_steps}")
        if not isinstance(self.scaled_velocity_obs, bool):
            raise ValueError(f"mapmm.scaled_velocity_obs: true or false, got {self.scaled_velocity_obs!r}")
        if not 0.0 <= self.open_from_grasp <= 1.0:
            raise ValueError(f"mapmm.open_from_grasp: a share in [0, 1], got {self.open_from_grasp}")
        if self.ik_iters < 1 or self.episode_pool < 1:
            raise ValueError("mapmm.ik_iters and mapmm.episode_pool must be ≥ 1")
