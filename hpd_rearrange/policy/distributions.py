"""Diagonal Gaussian action distributions as plain tensor functions (mean, log_std -> numbers).

Written out rather than through torch.distributions so the KL used by SSD and the
log-probabilities used by SPD are visibly the closed forms the tests check them against.
All reductions are over the last (action) dimension.
"""

from __future__ import annotations

import math

import torch

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def sample(mean: torch.Tensor, log_std: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
    return mean + log_std.exp() * noise


def log_prob(mean: torch.Tensor, log_std: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    z = (x - mean) * torch.exp(-log_std)
    return (-0.5 * z.pow(2) - log_std - LOG_SQRT_2PI).sum(-1)


def entropy(log_std: torch.Tensor) -> torch.Tensor:
    return (log_std + 0.5 + LOG_SQRT_2PI).sum(-1)


def kl_per_dim(mean_p: torch.Tensor, log_std_p: torch.Tensor, mean_q: torch.Tensor,
               log_std_q: torch.Tensor) -> torch.Tensor:
    """KL(p ‖ q) of each action dimension: log σq/σp + (σp² + (μp−μq)²) / (2σq²) − 1/2."""
    var_ratio = torch.exp(2.0 * (log_std_p - log_std_q))
    mahal = (mean_p - mean_q).pow(2) * torch.exp(-2.0 * log_std_q)
    return (log_std_q - log_std_p) + 0.5 * (var_ratio + mahal) - 0.5


def kl(mean_p: torch.Tensor, log_std_p: torch.Tensor, mean_q: torch.Tensor, log_std_q: torch.Tensor) -> torch.Tensor:
    """KL(p ‖ q) of two diagonal Gaussians (summed over action dimensions)."""
    return kl_per_dim(mean_p, log_std_p, mean_q, log_std_q).sum(-1)
