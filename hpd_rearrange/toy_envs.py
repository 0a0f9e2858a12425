"""Pure-torch multi-task vector envs with the simulator's `MultiTaskVecEnv` interface.

They let the learners, the trainer and their tests run in seconds without SAPIEN, and they
implement exactly the contract of `hpd_rearrange.envs.make_vector_env`: batch-first float32
tensor observations (`joint`, `ee_pos`, `is_holding`, `obj_start`, `goal`, `task_id`, plus
`head_depth`/`arm_depth` in depth mode), same-step auto-reset with `info["final_obs"]`, and
`info` keys `success`, `relevance`, `prior_reward`, `episode_return`, `episode_length`,
`episode_success`. As in the simulator, `info` describes the state *after* the step (for an
env whose episode ended: its last state, not the first one of the next episode), so
`info["relevance"]` is the stage oracle of the returned observation's state.

- `ToyRearrangeVecEnv`: a 2-D point-mass rearrangement with the benchmark's stages. The agent
  drives its base (action dims 7, 8), grasps with dim 9 (> 0.5 grasps, < -0.5 releases, as the
  simulator's magic grasp: + grasp, − release), and opens a closed receptacle with dim 0
  (> 0.5 within reach). Main task: bring
  the object to the goal and release it within 0.15; in hard episodes the object starts in a
  closed receptacle that must be opened first. Sub-skills: navigate (reach the object), pick
  (start beside it, grasp it), place (start holding it, release it at the goal), open (start
  beside the closed receptacle, open it). `prior_reward` is the easy main task's reward
  function (no opening bonus) on main rows and equals `reward` on sub-skill rows.
- `ToyMemoryVecEnv`: a cue ±1 is shown in `goal[0]` at t = 0 only; at the last step the
  reward is clip(cue · action[0], −1, 1) and success means the signs agree. Solving it needs
  memory, which is what the recurrent-PPO test checks.

Both keep their whole state in tensors and a torch.Generator, so `state_dict()` /
`load_state_dict()` let a resumed run continue from the exact same environment state.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch

from .contract import ACTION_DIM, GRASP_DIM, GRASP_THRESHOLD, STATE_SHAPES, TASK_NAMES
from .envs.config import EnvConfig


@dataclass
class ToyEnvConfig:
    """Which toy env `env_kind: toy` builds; the rest (tasks, obs_mode, seed, camera_size,
    max_episode_steps, difficulty) comes from the shared `EnvConfig`."""

    kind: str = "rearrange"  # "rearrange" | "memory"
    memory_length: int = 6  # memory task: steps from the cue to the decision step
    speed: float = 0.1  # rearrange: base displacement per step at |action| = 1

    def __post_init__(self) -> None:
        if self.kind not in ("rearrange", "memory"):
            raise ValueError(f"toy_env.kind: expected 'rearrange' or 'memory', got {self.kind!r}")
        if self.memory_length < 1:
            raise ValueError(f"toy_env.memory_length: must be >= 1, got {self.memory_length}")


class _ToyVecEnv(abc.ABC):
    """Shared bookkeeping: task slots, spaces, seeding, auto-reset, episode statistics."""

    horizons: dict[str, int] = {}

    def __init__(self, env_cfg: EnvConfig, device: str = "cpu"):
        unknown = set(env_cfg.tasks) - set(TASK_NAMES)
        if unknown:
            raise ValueError(f"env.tasks: unknown task names {sorted(unknown)} (known: {list(TASK_NAMES)})")
        if env_cfg.waypoint_obs:
            raise ValueError("env.waypoint_obs: the toy envs have no apartment map (it needs env_kind: maniskill)")
        self.cfg = env_cfg
        self.device = torch.device(device)
        self.task_names = TASK_NAMES
        index = [TASK_NAMES.index(t) for t in TASK_NAMES for _ in range(env_cfg.tasks.get(t, 0))]
        if not index:
            raise ValueError("env.tasks: every task has 0 instances")
        self.task_index = torch.tensor(index, dtype=torch.long, device=self.device)
        self.num_envs = len(index)
        spaces = {k: gym.spaces.Box(-np.inf, np.inf, (d,), np.float32) for k, d in STATE_SHAPES.items()}
        if env_cfg.obs_mode == "depth":
            s = env_cfg.camera_size
            for k in ("head_depth", "arm_depth"):
                spaces[k] = gym.spaces.Box(0.0, np.inf, (1, s, s), np.float32)
        elif env_cfg.obs_mode != "state":
            raise ValueError(f"env.obs_mode: expected 'state' or 'depth', got {env_cfg.obs_mode!r}")
        self.single_observation_space = gym.spaces.Dict(spaces)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        limit = env_cfg.max_episode_steps
        self.horizon = torch.tensor([limit or self.horizons[TASK_NAMES[i]] for i in index], device=self.device)
        self.gen = torch.Generator(device="cpu").manual_seed(env_cfg.seed)
        self.t = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)
        self.ep_return = torch.zeros(self.num_envs, device=self.device)
        self.task_onehot = torch.eye(len(TASK_NAMES), device=self.device)[self.task_index]
        self._state_keys: list[str] = ["t", "ep_return"]

    # -- helpers
    def _rand(self, *shape: int) -> torch.Tensor:
        return torch.rand(shape, generator=self.gen).to(self.device)

    def _is(self, *names: str) -> torch.Tensor:
        return torch.isin(self.task_index, torch.tensor([TASK_NAMES.index(n) for n in names], device=self.device))

    # -- the interface
    def reset(self, seed: int | None = None) -> dict[str, torch.Tensor]:
        if seed is not None:
            self.gen.manual_seed(seed)
        everything = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        self._reset_rows(everything)
        self.t.zero_()
        self.ep_return.zero_()
        return self._observe()

    def step(self, action: torch.Tensor):
        action = torch.as_tensor(action, device=self.device, dtype=torch.float32)
        if action.shape != (self.num_envs, ACTION_DIM):
            raise ValueError(f"step(): action shape {tuple(action.shape)}, expected {(self.num_envs, ACTION_DIM)}")
        if not torch.isfinite(action).all():
            bad = torch.nonzero(~torch.isfinite(action))[0].tolist()
            raise ValueError(f"step(): non-finite action at env {bad[0]}, dim {bad[1]}")
        action = action.clamp(-1.0, 1.0)
        reward, prior_reward, success, terminated = self._transition(action)
        relevance = self._relevance()
        self.t += 1
        self.ep_return += reward
        truncated = (self.t >= self.horizon) & ~terminated
        done = terminated | truncated
        info = {"success": success, "relevance": relevance, "prior_reward": prior_reward,
                "episode_return": self.ep_return.clone(), "episode_length": self.t.clone(),
                "episode_success": success.clone()}
        if done.any():
            info["final_obs"] = self._observe()
            self._reset_rows(done)
            self.t[done] = 0
            self.ep_return[done] = 0.0
        obs = self._observe()
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        """Nothing to release: the state is a few tensors."""
        return None

    def state_dict(self) -> dict:
        return {"gen": self.gen.get_state(), **{k: getattr(self, k).clone() for k in self._state_keys}}

    def load_state_dict(self, state: dict) -> None:
        self.gen.set_state(state["gen"])
        for k in self._state_keys:
            getattr(self, k).copy_(state[k])

    # -- per env kind
    @abc.abstractmethod
    def _reset_rows(self, rows: torch.Tensor) -> None:
        """Draw new initial states for the rows where `rows` is True."""

    @abc.abstractmethod
    def _transition(self, action: torch.Tensor):
        """Apply the action: (reward, prior_reward, success, terminated), each (N,)."""

    @abc.abstractmethod
    def _observe(self) -> dict[str, torch.Tensor]:
        """The observation dict of every row."""

    def _relevance(self) -> torch.Tensor:
        return torch.zeros(self.num_envs, len(TASK_NAMES) - 1, device=self.device)


class ToyRearrangeVecEnv(_ToyVecEnv):
    horizons = {"main": 100, "navigate": 40, "pick": 20, "place": 40, "open": 20}
    REACH = 0.15  # grasp / open / place tolerance

    def __init__(self, env_cfg: EnvConfig, toy_cfg: ToyEnvConfig | None = None, device: str = "cpu"):
        super().__init__(env_cfg, device)
        self.speed = (toy_cfg or ToyEnvConfig()).speed
        n = self.num_envs
        self.base = torch.zeros(n, 2, device=self.device)
        self.obj = torch.zeros(n, 2, device=self.device)
        self.obj_start = torch.zeros(n, 2, device=self.device)
        self.goal = torch.zeros(n, 2, device=self.device)
        self.holding = torch.zeros(n, dtype=torch.bool, device=self.device)
        self.opened = torch.ones(n, dtype=torch.bool, device=self.device)
        self._state_keys += ["base", "obj", "obj_start", "goal", "holding", "opened"]

    def _closed_start(self, rows: torch.Tensor) -> torch.Tensor:
        """Which reset rows start with the object in a closed receptacle."""
        diff = self.cfg.difficulty
        if diff == "hard":
            closed = torch.ones_like(rows)
        elif diff == "easy":
            closed = torch.zeros_like(rows)
        else:  # both kinds of episodes: half and half
            closed = self._rand(self.num_envs) < 0.5
        return (closed & self._is("main")) | self._is("open")

    def _reset_rows(self, rows: torch.Tensor) -> None:
        n = self.num_envs
        base = self._rand(n, 2) * 2 - 1
        obj = self._rand(n, 2) * 1.6 - 0.8
        goal = self._rand(n, 2) * 1.6 - 0.8
        # Sub-skills start where the main task would reach their stage: pick and open a short
        # drive from the object, place holding it a short drive from the goal.
        beside = self._is("pick", "open").unsqueeze(1)
        base = torch.where(beside, obj + self._offset(n, 0.3), base)
        holding = self._is("place")
        base = torch.where(holding.unsqueeze(1), goal + self._offset(n, 0.4), base).clamp(-1.0, 1.0)
        obj = torch.where(holding.unsqueeze(1), base, obj)
        opened = ~self._closed_start(rows)
        r = rows.unsqueeze(1)
        self.base = torch.where(r, base, self.base)
        self.obj = torch.where(r, obj, self.obj)
        self.obj_start = torch.where(r, obj, self.obj_start)
        self.goal = torch.where(r, goal, self.goal)
        self.holding = torch.where(rows, holding, self.holding)
        self.opened = torch.where(rows, opened, self.opened)

    def _offset(self, n: int, radius: float) -> torch.Tensor:
        angle = self._rand(n) * 2 * torch.pi
        r = radius * self._rand(n).sqrt()
        return torch.stack([r * angle.cos(), r * angle.sin()], dim=1)

    def _relevance(self) -> torch.Tensor:
        """Stage oracle on main rows, the simulator's table: holding → place near the goal, else
        navigate; receptacle closed → open within reach, else navigate; beside the object → pick;
        otherwise navigate."""
        near = (self.base - self.obj).norm(dim=1) < self.REACH
        near_goal = (self.base - self.goal).norm(dim=1) < self.REACH
        stage = torch.where(self.holding, torch.where(near_goal, 2, 0),
                            torch.where(~self.opened, torch.where(near, 3, 0), torch.where(near, 1, 0)))
        rel = torch.nn.functional.one_hot(stage, len(TASK_NAMES) - 1).float()
        return rel * self._is("main").unsqueeze(1)

    def _transition(self, action: torch.Tensor):
        target = torch.where(self.holding.unsqueeze(1), self.goal, self.obj)
        d_before = (self.base - target).norm(dim=1)
        self.base = (self.base + self.speed * action[:, 7:9]).clamp(-1.0, 1.0)
        near_obj = (self.base - self.obj).norm(dim=1) < self.REACH
        opens = (~self.opened) & near_obj & (action[:, 0] > 0.5)
        self.opened = self.opened | opens
        grasps = (~self.holding) & self.opened & near_obj & (action[:, GRASP_DIM] > GRASP_THRESHOLD)
        releases = self.holding & (action[:, GRASP_DIM] < -GRASP_THRESHOLD)
        self.holding = (self.holding | grasps) & ~releases
        self.obj = torch.where(self.holding.unsqueeze(1) | releases.unsqueeze(1), self.base, self.obj)
        placed = releases & ((self.obj - self.goal).norm(dim=1) < self.REACH)
        d_after = (self.base - target).norm(dim=1)
        progress = torch.where(grasps | releases, torch.zeros_like(d_before), d_before - d_after)

        main = self._is("main")
        # Main task (AuxDistill-like): distance decrease, +1 pick, +10 success, slack 0.005; the
        # hard task's extra reward R⁺ is +1 for opening the receptacle.
        main_r = progress + 1.0 * grasps + 10.0 * placed - 0.005
        drop_far = releases & ~placed
        main_r = main_r - 1.0 * drop_far
        main_success = placed
        nav = self._is("navigate")
        nav_success = near_obj
        pick_success = grasps
        place_success = placed
        open_success = opens
        reward = torch.zeros(self.num_envs, device=self.device)
        prior = torch.zeros_like(reward)
        reward = torch.where(main, main_r + 1.0 * opens, reward)
        prior = torch.where(main, main_r, prior)
        sub = torch.where(nav, 2.0 * progress + 5.0 * nav_success,
              torch.where(self._is("pick"), 5.0 * grasps - 0.01,
              torch.where(self._is("place"), 2.0 * progress + 5.0 * placed - 0.01,
                          5.0 * opens - 0.01)))
        reward = torch.where(main, reward, sub)
        prior = torch.where(main, prior, sub)
        success = torch.where(main, main_success, torch.where(nav, nav_success, torch.where(
            self._is("pick"), pick_success, torch.where(self._is("place"), place_success, open_success))))
        # An object dropped away from the goal lies where it fell and can be grasped again.
        terminated = success
        return reward, prior, success, terminated

    def _observe(self) -> dict[str, torch.Tensor]:
        n = self.num_envs
        zero = torch.zeros(n, 1, device=self.device)
        rel_obj = torch.cat([self.obj_start - self.base, zero], dim=1)
        rel_goal = torch.cat([self.goal - self.base, zero], dim=1)
        joint = torch.cat([self.opened.float().unsqueeze(1), (self.obj - self.base), torch.zeros(n, 4, device=self.device)], 1)
        obs = {
            "joint": joint,
            "ee_pos": torch.cat([self.base, zero], dim=1),
            "is_holding": self.holding.float().unsqueeze(1),
            "obj_start": torch.cat([rel_obj, rel_obj], dim=1),
            "goal": torch.cat([rel_goal, rel_goal], dim=1),
            "task_id": self.task_onehot.clone(),
        }
        if self.cfg.obs_mode == "depth":
            obs["head_depth"] = self._blob(self.obj - self.base)
            obs["arm_depth"] = self._blob(self.goal - self.base)
        return obs

    def _blob(self, rel: torch.Tensor) -> torch.Tensor:
        """A synthetic depth image: the point `rel` (agent frame) as a near dip on a far floor."""
        s = self.cfg.camera_size
        grid = torch.linspace(-2.0, 2.0, s, device=self.device)
        gy, gx = torch.meshgrid(grid, grid, indexing="ij")
        d2 = (gx - rel[:, 0, None, None]) ** 2 + (gy - rel[:, 1, None, None]) ** 2
        return (5.0 - 4.0 * torch.exp(-d2 / 0.05)).unsqueeze(1)


class ToyMemoryVecEnv(_ToyVecEnv):
    """Cue at t = 0, decision at t = memory_length; see the module docstring."""

    def __init__(self, env_cfg: EnvConfig, toy_cfg: ToyEnvConfig | None = None, device: str = "cpu"):
        self.length = (toy_cfg or ToyEnvConfig()).memory_length
        self.horizons = dict.fromkeys(TASK_NAMES, self.length + 1)
        super().__init__(env_cfg, device)
        self.cue = torch.zeros(self.num_envs, device=self.device)
        self._state_keys += ["cue"]

    def _reset_rows(self, rows: torch.Tensor) -> None:
        cue = torch.where(self._rand(self.num_envs) < 0.5, -1.0, 1.0)
        self.cue = torch.where(rows, cue, self.cue)

    def _transition(self, action: torch.Tensor):
        last = self.t == self.length
        agree = self.cue * action[:, 0]
        reward = torch.where(last, agree.clamp(-1.0, 1.0), torch.zeros_like(agree))
        success = last & (agree > 0)
        return reward, reward.clone(), success, last

    def _observe(self) -> dict[str, torch.Tensor]:
        n = self.num_envs
        obs = {k: torch.zeros(n, d, device=self.device) for k, d in STATE_SHAPES.items()}
        obs["task_id"] = self.task_onehot.clone()
        obs["goal"][:, 0] = torch.where(self.t == 0, self.cue, torch.zeros_like(self.cue))
        obs["joint"][:, 0] = self.t.float() / self.length  # the clock: when to answer
        if self.cfg.obs_mode == "depth":
            s = self.cfg.camera_size
            for k in ("head_depth", "arm_depth"):
                obs[k] = torch.ones(n, 1, s, s, device=self.device)
        return obs


def make_toy_env(env_cfg: EnvConfig, toy_cfg: ToyEnvConfig, device: str = "cpu") -> _ToyVecEnv:
    cls = ToyRearrangeVecEnv if toy_cfg.kind == "rearrange" else ToyMemoryVecEnv
    return cls(env_cfg, toy_cfg, device)
