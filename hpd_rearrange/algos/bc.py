"""Behaviour cloning's config and loss (the loop is `train/bc_trainer.py`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from ..policy import RecurrentActorCritic

HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
GRASP_LABELS = ("expert", "latched", "hindsight")  # `bc.grasp_labels` (train/demo_data.relabel_grasp)
HINDSIGHT_RADIUS = 0.25  # metres, gripper → target start: where the hindsight labels grasp


@dataclass
class BCConfig:
    demos: list[str] = field(default_factory=list)  # demo folders (python -m hpd_rearrange.oracle demos)
    # Use only the first N trajectories of each folder (in recording order; None: all): the
    # success-against-demos curve clones growing prefixes of one demo set.
    max_demos_per_folder: int | None = None
    seq_len: int = 32
    # Whole trajectories from their first step (seq_len = the longest; the recurrent state then
    # sees exactly what it sees when the policy acts), rather than windows from random steps.
    full_episodes: bool = False
    batch_sequences: int = 16
    lr: float = 3e-4
    loss: str = "nll"  # "nll" | "mse"
    # The grasp dimension's targets (`train/demo_data.relabel_grasp`): the expert's own commands,
    # the held state it keeps (latched), or latched plus the steps where a grasp would also have
    # attached the target (hindsight).
    grasp_labels: str = "hindsight"
    hindsight_radius: float = HINDSIGHT_RADIUS
    # Per action dimension loss weights (None: all 1). The expert's grasp command is +1 for a
    # few steps of each demo and 0 otherwise, so its errors are rare; a larger weight on the grasp
    # dimension (the last) makes them count.
    dim_weights: list[float] | None = None
    max_grad_norm: float = 1.0
    val_fraction: float = 0.1
    log_interval: int = 50  # updates between logs (checkpoint_every counts these)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.loss not in ("nll", "mse"):
            raise ValueError(f"bc.loss: expected nll or mse, got {self.loss!r}")
        if self.seq_len < 1 or self.batch_sequences < 1 or self.log_interval < 1:
            raise ValueError("bc.seq_len, bc.batch_sequences and bc.log_interval must be >= 1")
        if self.grasp_labels not in GRASP_LABELS:
            raise ValueError(f"bc.grasp_labels: expected one of {GRASP_LABELS}, got {self.grasp_labels!r}")
        if self.max_demos_per_folder is not None and self.max_demos_per_folder < 1:
            raise ValueError(f"bc.max_demos_per_folder: must be >= 1, got {self.max_demos_per_folder}")
        if not self.hindsight_radius > 0:
            raise ValueError(f"bc.hindsight_radius: must be > 0, got {self.hindsight_radius}")
        if self.dim_weights is not None and any(not w >= 0 for w in self.dim_weights):
            raise ValueError(f"bc.dim_weights: must be >= 0, got {self.dim_weights}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"bc.val_fraction: expected 0 <= f < 1, got {self.val_fraction}")


def bc_loss(policy: RecurrentActorCritic, w, loss: str, dim_weights: list[float] | None = None) -> torch.Tensor:
    hidden = policy.initial_state(w.actions.shape[1])
    out = policy.evaluate(w.obs, hidden, w.episode_starts, w.task_ids,
                          w.prev_actions if policy.cfg.prev_action else None)
    if loss == "nll":  # −log N(a | μ, σ) per dimension
        per_dim = 0.5 * ((w.actions - out.mean) / out.log_std.exp()).square() + out.log_std + HALF_LOG_2PI
    else:
        per_dim = (out.mean - w.actions).square()
    if dim_weights is not None:
        if len(dim_weights) != per_dim.shape[-1]:
            raise ValueError(f"bc.dim_weights has {len(dim_weights)} entries, the action {per_dim.shape[-1]}")
        per_dim = per_dim * torch.tensor(dim_weights, dtype=per_dim.dtype)
    per = per_dim.sum(-1)
    return (per * w.mask).sum() / w.mask.sum().clamp(min=1.0)
