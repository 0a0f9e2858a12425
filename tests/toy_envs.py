"""Test helpers: small observation spaces and policies (the toy envs themselves live in
hpd_rearrange.algos.toy_envs because the trainer uses them at runtime)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from hpd_rearrange.algos.toy_envs import STATE_SHAPES
from hpd_rearrange.policy import PolicyConfig, RecurrentActorCritic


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
