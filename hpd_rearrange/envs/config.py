"""Configuration of the benchmark environments (one object travels from YAML to the env).

Every field is checked when the config is built (from YAML, the command line or a checkpoint),
so a bad value is one error naming the field and the value, not a failure deep in the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..contract import SUBSKILLS, TASK_NAMES  # noqa: F401 - re-exported for the env modules

OBS_MODES = ("state", "depth")
DIFFICULTIES = ("easy", "hard", None)
GRASP_MODES = ("magic", "physical")
SIM_BACKENDS = ("cpu", "gpu")


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


@dataclass
class EnvConfig:
    episodes: str = "train"  # a split name (train / easy / hard) or a path to an episode .json.gz
    difficulty: str | None = "easy"  # keep only "easy" or "hard" episodes; None keeps both
    obs_mode: str = "state"  # "state" (no images) | "depth" (head + arm depth images)
    camera_size: int = 128  # square depth images, pixels
    grasp_mode: str = "magic"  # "magic" | "physical"
    # How many environment instances run each task; a task with 0 instances is left out.
    tasks: dict[str, int] = field(default_factory=lambda: {"main": 2, "navigate": 1, "pick": 1, "place": 1, "open": 1})
    workers: int = 0  # CPU worker processes; 0 runs every instance in this process
    # Which slots each worker steps (slot indices, one list per worker); None deals them round-robin.
    # `envs.vector.balanced_slots` computes a partition from measured per-slot step times.
    worker_slots: list[list[int]] | None = None
    sim_backend: str = "cpu"  # "cpu" | "gpu" (ManiSkill batched GPU simulation)
    max_episode_steps: int | None = None  # None: each task's own budget (main task 1500)
    # Privileged observation `waypoint` (contract.WAYPOINT_KEY): the shortest path's point ~1 m
    # ahead toward where the base must go, and the geodesic distance left. State mode sees no
    # walls; this is its cheap, documented stand-in for perception (off: the paper's observation).
    waypoint_obs: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        from ..episodes.schema import EPISODE_SPLITS

        if not isinstance(self.episodes, str) or not self.episodes:
            raise ValueError(f"env.episodes: expected a split name {list(EPISODE_SPLITS)} or an episode file, "
                             f"got {self.episodes!r}")
        if self.episodes not in EPISODE_SPLITS and not Path(self.episodes).is_file():
            raise ValueError(f"env.episodes: {self.episodes!r} is neither a split name {list(EPISODE_SPLITS)} nor an "
                             "existing episode file")
        for name, allowed in (("difficulty", DIFFICULTIES), ("obs_mode", OBS_MODES), ("grasp_mode", GRASP_MODES),
                              ("sim_backend", SIM_BACKENDS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"env.{name}: expected one of {list(allowed)}, got {getattr(self, name)!r}")
        if not _is_int(self.camera_size) or self.camera_size < 1:
            raise ValueError(f"env.camera_size: must be >= 1 pixel, got {self.camera_size!r}")
        if not isinstance(self.tasks, dict):
            raise ValueError(f"env.tasks: expected a mapping task -> instance count, got {self.tasks!r}")
        unknown = [t for t in self.tasks if t not in TASK_NAMES]
        if unknown:
            raise ValueError(f"env.tasks: unknown task(s) {', '.join(repr(t) for t in unknown)} (tasks are "
                             f"{list(TASK_NAMES)})")
        for t, n in self.tasks.items():
            if not _is_int(n) or n < 0:
                raise ValueError(f"env.tasks.{t}: instance count must be an int >= 0, got {n!r}")
        if not any(self.tasks.values()):
            raise ValueError(f"env.tasks: at least one task needs an instance count > 0, got {self.tasks!r}")
        if not _is_int(self.workers) or self.workers < 0:
            raise ValueError(f"env.workers: must be >= 0, got {self.workers!r}")
        if self.max_episode_steps is not None and (not _is_int(self.max_episode_steps) or self.max_episode_steps < 1):
            raise ValueError(f"env.max_episode_steps: must be >= 1 or null, got {self.max_episode_steps!r}")
        if not _is_int(self.seed):
            raise ValueError(f"env.seed: expected an int, got {self.seed!r}")
        if self.worker_slots is not None:
            self._check_worker_slots()

    def _check_worker_slots(self) -> None:
        slots, num_envs = self.worker_slots, sum(self.tasks.values())
        if self.workers == 0:
            raise ValueError(f"env.worker_slots: {slots!r} given, but env.workers is 0 (every instance runs in this "
                             "process)")
        if len(slots) != self.workers:
            raise ValueError(f"env.worker_slots: {slots!r} has {len(slots)} groups, env.workers is {self.workers}: one "
                             "group per worker")
        flat = sorted(k for g in slots for k in g)
        if flat != list(range(num_envs)) or not all(slots):
            raise ValueError(f"env.worker_slots: {slots!r}: every slot 0..{num_envs - 1} must be in exactly one group, "
                             "and no group may be empty")
