"""Behaviour cloning's config and loss (the loop is `train/bc_trainer.py`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..policy import RecurrentActorCritic
from ..policy import distributions as D


@dataclass
class BCConfig:
    demos: list[str] = field(default_factory=list)  # demo folders (python -m hpd_rearrange.oracle demos)
    seq_len: int = 32
    # Whole trajectories from their first step (seq_len = the longest; the recurrent state then
    # sees exactly what it sees when the policy acts), rather than windows from random steps.
    full_episodes: bool = False
    batch_sequences: int = 16
    lr: float = 3e-4
    loss: str = "nll"  # "nll" | "mse"
    max_grad_norm: float = 1.0
    val_fraction: float = 0.1
    log_interval: int = 50  # updates between logs (checkpoint_every counts these)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.loss not in ("nll", "mse"):
            raise ValueError(f"bc.loss: expected nll or mse, got {self.loss!r}")
        if self.seq_len < 1 or self.batch_sequences < 1 or self.log_interval < 1:
            raise ValueError("bc.seq_len, bc.batch_sequences and bc.log_interval must be >= 1")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"bc.val_fraction: expected 0 <= f < 1, got {self.val_fraction}")


def bc_loss(policy: RecurrentActorCritic, w, loss: str) -> torch.Tensor:
    hidden = policy.initial_state(w.actions.shape[1])
    out = policy.evaluate(w.obs, hidden, w.episode_starts, w.task_ids,
                          w.prev_actions if policy.cfg.prev_action else None)
    if loss == "nll":
        per = -D.log_prob(out.mean, out.log_std, w.actions)
    else:
        per = (out.mean - w.actions).square().sum(-1)
    return (per * w.mask).sum() / w.mask.sum().clamp(min=1.0)
