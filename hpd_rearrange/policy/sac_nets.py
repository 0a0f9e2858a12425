"""The SAC networks: how a Dict observation becomes one flat vector, and the encoders, actor and
twin critic that read it.

`FlatLayout` concatenates the state vectors (sorted by key) and then, flattened, at most one map
(a 3-D Box with values in [0, 1], e.g. the map-based system's `local_map` (1, 30, 30)). The flat
vector is what the replay buffer stores (the map columns as uint8, see `algos/sac.ReplayBuffer`)
and what the networks take.

`MapStateEncoder` (the paper's map-based system, section V-A (1): "3 conv layers with max-pooling
for the map, concatenated with the state, then an MLP"): conv 3×3 layers of `channels`, the first
with stride `first_stride`, the others each followed by a 2×2 max-pool, a linear layer to
`features`, ReLU, concatenated with the state vector. Without a map the encoder is the identity.
The conv runs in channels-last memory format: on these CPUs its backward pass is ~2.5× faster.

The task one-hot (`task_key`) is part of the state vector, so the conv features do not depend on
the task: `SquashedGaussianActor.dist_under_tasks` encodes the map once and evaluates the heads
under several task ids (SSD's teachers, Eq. 4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from . import distributions as D

LOG2 = math.log(2.0)


@dataclass(frozen=True)
class FlatLayout:
    vector_keys: tuple[str, ...]
    vector_sizes: tuple[int, ...]
    map_key: str | None = None
    map_shape: tuple[int, ...] | None = None
    task_key: str | None = "task_id"

    @classmethod
    def from_space(cls, space: gym.spaces.Dict, task_key: str | None = "task_id") -> FlatLayout:
        vec, maps = [], []
        for k in sorted(space.spaces):
            s = space[k]
            if len(s.shape) == 1:
                vec.append((k, int(s.shape[0])))
            elif len(s.shape) == 3:
                maps.append(k)
            else:
                raise ValueError(f"observation {k!r}: shape {s.shape}, expected a vector or a (C, H, W) map")
        if len(maps) > 1:
            raise ValueError(f"SAC reads at most one map; the observation has {maps}")
        map_key = maps[0] if maps else None
        map_shape = None
        if map_key is not None:
            s = space[map_key]
            if not (np.all(np.asarray(s.low) >= 0.0) and np.all(np.asarray(s.high) <= 1.0)):
                raise ValueError(f"observation {map_key!r}: a map must have values in [0, 1] (the replay buffer "
                                 f"stores it as uint8); its bounds are [{np.min(s.low)}, {np.max(s.high)}]")
            map_shape = tuple(int(d) for d in s.shape)
        if task_key is not None and task_key not in dict(vec):
            task_key = None
        return cls(tuple(k for k, _ in vec), tuple(n for _, n in vec), map_key, map_shape, task_key)

    @property
    def vector_dim(self) -> int:
        return sum(self.vector_sizes)

    @property
    def map_dim(self) -> int:
        return int(np.prod(self.map_shape)) if self.map_shape else 0

    @property
    def dim(self) -> int:
        return self.vector_dim + self.map_dim

    @property
    def map_slice(self) -> slice | None:
        return slice(self.vector_dim, self.dim) if self.map_key else None

    @property
    def task_slice(self) -> slice | None:
        if self.task_key is None:
            return None
        start = sum(n for k, n in zip(self.vector_keys, self.vector_sizes, strict=True)
                    if k < self.task_key)
        return slice(start, start + dict(zip(self.vector_keys, self.vector_sizes, strict=True))[self.task_key])

    def flatten(self, obs: dict[str, torch.Tensor], device: torch.device | str | None = None) -> torch.Tensor:
        parts = [obs[k].to(device, torch.float32) for k in self.vector_keys]
        if self.map_key:
            m = obs[self.map_key].to(device, torch.float32)
            parts.append(m.reshape(m.shape[0], -1))
        return torch.cat(parts, dim=-1)

    def signature(self) -> dict:
        return {"obs_keys": sorted((*self.vector_keys, *([self.map_key] if self.map_key else []))),
                "obs_dim": self.dim, "vector": dict(zip(self.vector_keys, self.vector_sizes, strict=True)),
                "map": None if self.map_key is None else {"key": self.map_key, "shape": list(self.map_shape)}}


def mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class MapStateEncoder(nn.Module):
    """flat obs → [state vector, conv features of the map] (see the module docstring)."""

    def __init__(self, layout: FlatLayout, channels: list[int], features: int, first_stride: int = 2):
        super().__init__()
        self.layout = layout
        if layout.map_key is None:
            self.conv = None
            self.out_dim = layout.vector_dim
            return
        c, h, w = layout.map_shape
        layers: list[nn.Module] = []
        for i, out in enumerate(channels):
            layers += [nn.Conv2d(c, out, 3, stride=first_stride if i == 0 else 1, padding=1), nn.ReLU()]
            if i > 0:
                layers.append(nn.MaxPool2d(2))
            c = out
        conv = nn.Sequential(*layers, nn.Flatten())
        with torch.no_grad():
            n = conv(torch.zeros(1, *layout.map_shape)).shape[1]
        self.conv = nn.Sequential(conv, nn.Linear(n, features), nn.ReLU()).to(memory_format=torch.channels_last)
        self.out_dim = layout.vector_dim + features

    def encode_map(self, obs: torch.Tensor) -> torch.Tensor | None:
        if self.conv is None:
            return None
        m = obs[:, self.layout.map_slice].reshape(-1, *self.layout.map_shape)
        return self.conv(m.contiguous(memory_format=torch.channels_last))

    def join(self, obs: torch.Tensor, map_features: torch.Tensor | None) -> torch.Tensor:
        vec = obs[:, : self.layout.vector_dim]
        return vec if map_features is None else torch.cat([vec, map_features], dim=-1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.join(obs, self.encode_map(obs))


def squash_correction(u: torch.Tensor) -> torch.Tensor:
    """Σ log(1 − tanh(u)²), written stably as Σ 2·(log 2 − u − softplus(−2u))."""
    return (2.0 * (LOG2 - u - nn.functional.softplus(-2.0 * u))).sum(-1)


def _encoder(obs_dim: int, layout: FlatLayout | None, channels: list[int], features: int,
             first_stride: int) -> MapStateEncoder:
    layout = layout or FlatLayout(("obs",), (obs_dim,), task_key=None)
    if layout.dim != obs_dim:
        raise ValueError(f"obs_dim {obs_dim} differs from the layout's {layout.dim}")
    return MapStateEncoder(layout, channels, features, first_stride)


class SquashedGaussianActor(nn.Module):
    """a = tanh(u), u ∼ N(μ(o), σ(o)²); o is encoded by its own `MapStateEncoder`.

    log σ is clamped to its bounds; μ is clamped to ±`max_abs_mean` when one is given (None: μ is
    the linear head's output). The clamp is the identity below the bound, so a run whose means stay
    inside it trains exactly as without; it stops means that run off into tanh's flat tails, where
    the action no longer changes but a KL between pre-squash Gaussians grows without limit."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: list[int], min_log_std: float, max_log_std: float,
                 layout: FlatLayout | None = None, map_channels: list[int] = (16, 32, 64), map_features: int = 256,
                 map_first_stride: int = 2, max_abs_mean: float | None = None):
        super().__init__()
        self.encoder = _encoder(obs_dim, layout, list(map_channels), map_features, map_first_stride)
        self.trunk = nn.Sequential(mlp([self.encoder.out_dim, *hidden]), nn.ReLU())
        self.mean = nn.Linear(hidden[-1], action_dim)
        self.log_std = nn.Linear(hidden[-1], action_dim)
        self.bounds = (min_log_std, max_log_std)
        if max_abs_mean is not None and not max_abs_mean > 0:
            raise ValueError(f"max_abs_mean: must be > 0 or None, got {max_abs_mean}")
        self.max_abs_mean = None if max_abs_mean is None else float(max_abs_mean)

    def heads(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.trunk(x)
        mean = self.mean(z)
        if self.max_abs_mean is not None:
            mean = mean.clamp(-self.max_abs_mean, self.max_abs_mean)
        return mean, self.log_std(z).clamp(*self.bounds)

    def dist(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.heads(self.encoder(obs))

    def dist_under_tasks(self, obs: torch.Tensor, task_ids: list[int]) -> tuple[torch.Tensor, torch.Tensor]:
        """(K, B, A) mean and log std of π(·|o, T_k) for each task id k: the observation with its
        task one-hot replaced; the map is encoded once."""
        return self.heads_under_tasks(self.encoder(obs), task_ids)

    def heads_under_tasks(self, x: torch.Tensor, task_ids: list[int]) -> tuple[torch.Tensor, torch.Tensor]:
        """`dist_under_tasks` from already encoded features x (B, encoder.out_dim)."""
        sl = self.encoder.layout.task_slice
        if sl is None:
            raise ValueError("dist_under_tasks: the observation has no task one-hot")
        means, stds = [], []
        for k in task_ids:
            xk = x.clone()
            xk[:, sl] = 0.0
            xk[:, sl.start + k] = 1.0
            m, s = self.heads(xk)
            means.append(m)
            stds.append(s)
        return torch.stack(means), torch.stack(stds)

    def log_prob_pre_squash(self, obs: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """log density of the squashed action tanh(u) under this actor."""
        mean, log_std = self.dist(obs)
        return D.log_prob(mean, log_std, u) - squash_correction(u)

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reparameterised: (action, pre-squash u, log π(action|obs))."""
        mean, log_std = self.dist(obs)
        return self.sample_from(mean, log_std)

    @staticmethod
    def sample_from(mean: torch.Tensor, log_std: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        u = D.sample(mean, log_std)
        return torch.tanh(u), u, D.log_prob(mean, log_std, u) - squash_correction(u)


class TwinQ(nn.Module):
    """Q1, Q2 heads on one shared `MapStateEncoder` (trained by both critics' losses): the conv
    runs once per batch for both."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: list[int], layout: FlatLayout | None = None,
                 map_channels: list[int] = (16, 32, 64), map_features: int = 256, map_first_stride: int = 2):
        super().__init__()
        self.encoder = _encoder(obs_dim, layout, list(map_channels), map_features, map_first_stride)
        self.q1 = mlp([self.encoder.out_dim + action_dim, *hidden, 1])
        self.q2 = mlp([self.encoder.out_dim + action_dim, *hidden, 1])

    def heads(self, features: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([features, action], dim=-1)
        return self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.heads(self.encoder(obs), action)
