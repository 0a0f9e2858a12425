"""The gymnasium-facing environment users get: one task instance, numpy in and out, seeded resets.

`make_env("pick", episodes="easy", obs_mode="state")` builds the ManiSkill task on the CPU backend
and wraps it so that it behaves as a plain `gymnasium.Env`: observations are dicts of unbatched
float32 numpy arrays within `observation_space` (explicit bounds), actions are (10,) arrays in
[-1, 1], `info` values are numpy. ManiSkill's `BaseEnv.reset` does not seed `gym.Env`'s own RNG;
this wrapper does, so `gymnasium.utils.env_checker.check_env` passes. The time limit lives in the
task (truncation at its horizon), so no time-limit wrapper is used. `gym.make("HPDRearrange-v0",
...)` returns this env too (see `registration.py`).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from ..contract import ACTION_DIM, DEPTH_KEYS, STATE_SHAPES, WAYPOINT_DIM, WAYPOINT_KEY
from .registration import BATCHED_ENV_IDS, TASK_ENV_IDS
from .robot import CAMERA_FAR, CAMERA_NEAR

POSITION_BOUND = 30.0  # metres


def observation_space(obs_mode: str, camera_size: int, waypoint: bool = False) -> spaces.Dict:
    # Positions are bounded by the apartment (at most ~12 m across) and the arm's reach.
    bounds = {"joint": 2 * np.pi, "ee_pos": 3.0, "is_holding": (0.0, 1.0), "obj_start": POSITION_BOUND,
              "goal": POSITION_BOUND, "task_id": (0.0, 1.0)}
    s = {}
    for key, size in STATE_SHAPES.items():  # the shared contract fixes keys and sizes
        low, high = bounds[key] if isinstance(bounds[key], tuple) else (-bounds[key], bounds[key])
        s[key] = spaces.Box(low, high, (size,), np.float32)
    if waypoint:
        s[WAYPOINT_KEY] = spaces.Box(np.array([-POSITION_BOUND, -POSITION_BOUND, 0.0], np.float32),
                                     np.full(WAYPOINT_DIM, POSITION_BOUND, np.float32), dtype=np.float32)
    if obs_mode == "depth":
        for key in DEPTH_KEYS:
            s[key] = spaces.Box(CAMERA_NEAR, CAMERA_FAR, (1, camera_size, camera_size), np.float32)
    return spaces.Dict(s)


ACTION_SPACE = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)


def _to_numpy(x):
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
        return x[0] if x.ndim > 0 and x.shape[0] == 1 else x
    if isinstance(x, dict):
        return {k: _to_numpy(v) for k, v in x.items()}
    return x


class HPDGymEnv(gym.Wrapper):
    """A single-instance CPU ManiSkill task as a standard gymnasium env (numpy, unbatched)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        base = env.unwrapped
        if base.num_envs != 1 or base.gpu_sim_enabled:
            raise ValueError("HPDGymEnv wraps one CPU environment; use the vector env for batches")
        self.observation_space = observation_space(base.obs_mode, getattr(base.agent, "camera_size", 128),
                                                   base.waypoint_obs)
        self.action_space = ACTION_SPACE

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            gym.Env.reset(self.env.unwrapped, seed=seed)  # seeds gym.Env's RNG, which ManiSkill leaves alone
        obs, info = self.env.reset(seed=seed, options=options)
        return self._obs(obs), _to_numpy(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(action, dtype=np.float32))
        return (self._obs(obs), float(_to_numpy(reward)), bool(_to_numpy(terminated)), bool(_to_numpy(truncated)),
                _to_numpy(info))

    def _obs(self, obs) -> dict:
        return {k: np.ascontiguousarray(_to_numpy(v), dtype=np.float32) for k, v in obs.items()}

    def close(self):
        if getattr(self, "_closed", False):
            return
        self._closed = True
        self.env.close()


def make_env(task: str = "main", *, episodes: str = "train", difficulty: str | None = None,
             obs_mode: str = "state", grasp_mode: str = "magic", camera_size: int = 128,
             horizon: int | None = None, episode_order: str = "sample", render_mode: str | None = None,
             **kwargs) -> HPDGymEnv:
    """One task instance (CPU backend) as a gymnasium env. `task` is main/navigate/pick/place/open."""
    if task not in TASK_ENV_IDS:
        raise ValueError(f"unknown task {task!r}; tasks are {tuple(TASK_ENV_IDS)}")
    # The raw ManiSkill task through its batched id (so that `env.unwrapped.spec` names it and its
    # arguments, as ManiSkill's RecordEpisode and replay tools expect), without gym.make's wrappers.
    env = gym.make(BATCHED_ENV_IDS[task], episodes=episodes, difficulty=difficulty, obs_mode=obs_mode,
                   grasp_mode=grasp_mode, camera_size=camera_size, horizon=horizon, episode_order=episode_order,
                   render_mode=render_mode, sim_backend="physx_cpu", render_backend="cpu", **kwargs)
    return HPDGymEnv(env.unwrapped)
