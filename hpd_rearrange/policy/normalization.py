"""Running normalisation of the policy's state input, kept as module buffers.

The state vector mixes metres (up to ±12 in the base frame), radians and flags; a network sees
`(x − mean) / std`, clipped to ±`clip`. The statistics live in the policy's buffers, so they are
saved with its weights and used unchanged at evaluation. They are updated between PPO updates
(`update` on a rollout's observations), never during one: acting and the update that follows
see the same normalisation, so PPO's probability ratios start at 1.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn


class RunningNorm(nn.Module):
    def __init__(self, dim: int, clip: float = 10.0, eps: float = 1e-4):
        super().__init__()
        self.clip = clip
        self.eps = eps
        # float64: a long run adds up millions of samples.
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("m2", torch.zeros(dim, dtype=torch.float64))

    @property
    def var(self) -> torch.Tensor:
        return self.m2 / self.count.clamp(min=1.0) if self.count > 0 else torch.ones_like(self.m2)

    @torch.no_grad()
    def update(self, x: torch.Tensor, reduce: Callable[[torch.Tensor], torch.Tensor] | None = None) -> None:
        """Merge the samples x (..., dim) into the statistics (Chan et al.'s parallel update).

        `reduce` sums a tensor over distributed ranks, so that every rank gets the same statistics.
        """
        x = x.reshape(-1, self.mean.numel()).to(torch.float64)
        n = torch.tensor([float(x.shape[0])], dtype=torch.float64, device=x.device)
        total = torch.cat([n, x.sum(0), (x * x).sum(0)])
        if reduce is not None:
            total = reduce(total)
        n, s, ss = total[0], total[1:1 + x.shape[1]], total[1 + x.shape[1]:]
        if n <= 0:
            return
        batch_mean = s / n
        batch_m2 = (ss - n * batch_mean * batch_mean).clamp(min=0.0)
        delta = batch_mean - self.mean
        tot = self.count + n
        self.mean += delta * n / tot
        self.m2 += batch_m2 + delta * delta * self.count * n / tot
        self.count.copy_(tot)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        std = torch.sqrt(self.var + self.eps).to(x.dtype)
        return ((x - self.mean.to(x.dtype)) / std).clamp(-self.clip, self.clip)
