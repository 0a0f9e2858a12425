"""Test helpers: small observation spaces and policies (the toy envs themselves live in
hpd_rearrange.toy_envs because the trainer uses them at runtime)."""

from __future__ import annotations

import contextlib

import gymnasium as gym
import numpy as np
import torch

from hpd_rearrange.policy import PolicyConfig, RecurrentActorCritic
from hpd_rearrange.toy_envs import STATE_SHAPES


@contextlib.contextmanager
def one_thread():
    """Run tiny networks on one intra-op thread: on a loaded 2-core machine, two spinning
    OpenMP threads per process slow these tests down many times over."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def obs_space(depth: int | None = None) -> gym.spaces.Dict:
    spaces = {k: gym.spaces.Box(-np.inf, np.inf, (d,), np.float32) for k, d in STATE_SHAPES.items()}
    if depth:
        for k in ("head_depth", "arm_depth"):
            spaces[k] = gym.spaces.Box(0.0, np.inf, (1, depth, depth), np.float32)
    return gym.spaces.Dict(spaces)


def random_obs(space: gym.spaces.Dict, *batch: int, generator: torch.Generator | None = None) -> dict:
    return {k: torch.rand(*batch, *sp.shape, generator=generator) * 3.0 for k, sp in space.spaces.items()}


def small_policy(space: gym.spaces.Dict | None = None, seed: int = 0, **overrides) -> RecurrentActorCritic:
    torch.manual_seed(seed)
    kwargs = {"hidden_size": 16, "num_layers": 2, "state_mlp": [16], "visual_dim": 16, "compressed_features": 64}
    kwargs.update(overrides)
    return RecurrentActorCritic(PolicyConfig(**kwargs), space or obs_space(), 10, 5)


class ReachBanditVecEnv:
    """One-step contextual bandit with the vector-env contract: reward −‖a[7:9] − target‖ for a
    target shown in goal[0:2]; `prior_reward` is −‖a[7:9] − target‖ of the x coordinate only,
    so R⁺ = reward − prior_reward is the part a prior that ignores y would miss."""

    def __init__(self, num_envs: int = 16, seed: int = 0):
        from hpd_rearrange.envs.config import TASK_NAMES
        from hpd_rearrange.toy_envs import ACTION_DIM

        self.num_envs = num_envs
        self.task_names = TASK_NAMES
        self.task_index = torch.zeros(num_envs, dtype=torch.long)
        self.single_observation_space = obs_space()
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self.gen = torch.Generator().manual_seed(seed)
        self.target = torch.zeros(num_envs, 2)

    def _obs(self):
        obs = {k: torch.zeros(self.num_envs, sp.shape[0]) for k, sp in self.single_observation_space.spaces.items()}
        obs["goal"][:, :2] = self.target
        obs["task_id"][:, 0] = 1.0
        return obs

    def reset(self, seed=None):
        if seed is not None:
            self.gen.manual_seed(seed)
        self.target = torch.rand(self.num_envs, 2, generator=self.gen) * 1.6 - 0.8
        return self._obs()

    def step(self, action):
        err = action[:, 7:9] - self.target
        reward = -err.norm(dim=1)
        final = self._obs()
        done = torch.ones(self.num_envs, dtype=torch.bool)
        info = {"final_obs": final, "success": err.norm(dim=1) < 0.1, "relevance": torch.zeros(self.num_envs, 4),
                "prior_reward": -err[:, 0].abs(), "episode_return": reward, "episode_length": torch.ones(self.num_envs),
                "episode_success": err.norm(dim=1) < 0.1}
        self.target = torch.rand(self.num_envs, 2, generator=self.gen) * 1.6 - 0.8
        return self._obs(), reward, done, torch.zeros_like(done), info

    def close(self):
        return None
