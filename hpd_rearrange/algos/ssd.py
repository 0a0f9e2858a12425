"""Sub-Skill Distillation (SSD): Eq. 4's second term, Algorithm 1 lines 8, 11 and 12.

On main-task samples only,

    J_SSD = Σ_{i ∈ distilled sub-skills} w_i(s_t) · KL( π(·|o_t, T_0) ‖ sg[π(·|o_t, T_i)] ),

added to the RL loss with weight λ (0.05 in the paper). The teachers π(·|o, T_i) are the same
network evaluated under sub-skill i's task id on the same observations and from the same
stored recurrent state (AuxDistill does the same), computed without gradient, so the gradient
reaches only the main-task branch π(·|o, T_0). w_i(s) ∈ {0, 1} is the simulator's stage oracle
(`info["relevance"]`), used only here, never observed by the policy.

Normalisation (`SSDConfig.normalize`), a choice the paper leaves open:
- "main_samples" (default): the weighted KL summed over sub-skills, averaged over the
  minibatch's main-task samples — the per-sample mean of Eq. 4 read as an expectation over
  main-task states, on the same scale as the per-sample RL losses that λ = 0.05 weighs it against.
- "per_subskill": each sub-skill's KL averaged over the samples where it is relevant, then
  summed over sub-skills (AuxDistill normalises by the count of masked entries); a rarely
  relevant stage then pulls as hard as a frequent one.
- "sum": Algorithm 1 line 11 literally: the sum over the B samples.
`kl_reduction`: "sum" over action dimensions (the KL of the joint diagonal Gaussian, default)
or "mean" (AuxDistill computes it per action dimension).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..contract import MAPMM_SUBSKILLS, SUBSKILLS, TASK_NAMES
from ..policy import RecurrentActorCritic
from ..policy.distributions import kl_per_dim

MAIN_TASK = TASK_NAMES.index("main")


@dataclass
class SSDConfig:
    enabled: bool = True
    coef: float = 0.05  # λ (paper V-A)
    # Which sub-skills distil into the main task (Tab. IV's ablations drop one at a time). Names of
    # the rearrangement benchmark's sub-skills or of the map-based system's (MAPMM_SUBSKILLS); the
    # trainer checks them against the env's tasks.
    subskills: list[str] = field(default_factory=lambda: list(SUBSKILLS))
    normalize: str = "main_samples"  # "main_samples" | "per_subskill" | "sum"
    kl_reduction: str = "sum"  # "sum" | "mean" over action dimensions

    def __post_init__(self) -> None:
        known = list(dict.fromkeys((*SUBSKILLS, *MAPMM_SUBSKILLS)))
        bad = [s for s in self.subskills if s not in known]
        if bad:
            raise ValueError(f"ssd.subskills: unknown sub-skills {bad} (known: {known})")
        if len(set(self.subskills)) != len(self.subskills):
            raise ValueError(f"ssd.subskills: listed twice in {self.subskills}")
        if self.normalize not in ("main_samples", "per_subskill", "sum"):
            raise ValueError(f"ssd.normalize: expected main_samples, per_subskill or sum, got {self.normalize!r}")
        if self.kl_reduction not in ("sum", "mean"):
            raise ValueError(f"ssd.kl_reduction: expected sum or mean, got {self.kl_reduction!r}")
        if self.coef < 0:
            raise ValueError(f"ssd.coef: must be >= 0, got {self.coef}")

    def check_tasks(self, task_names: tuple[str, ...]) -> None:
        """Every distilled sub-skill must be one of the env's tasks (other than the main task)."""
        bad = [s for s in self.subskills if s not in task_names[1:]]
        if bad:
            raise ValueError(f"ssd.subskills: {bad} are not sub-skills of this env (its sub-skills: "
                             f"{list(task_names[1:])})")

    def teacher_task_ids(self, task_names: tuple[str, ...] = TASK_NAMES) -> list[int]:
        self.check_tasks(task_names)
        return [task_names.index(s) for s in self.subskills]

    def relevance_columns(self, task_names: tuple[str, ...] = TASK_NAMES) -> list[int]:
        """Columns of info['relevance'] (the sub-skills, task ids 1.. in order) that distil."""
        return [i - 1 for i in self.teacher_task_ids(task_names)]


def distillation_loss(student_mean: torch.Tensor, student_log_std: torch.Tensor, teacher_mean: torch.Tensor,
                      teacher_log_std: torch.Tensor, relevance: torch.Tensor, normalize: str = "main_samples",
                      kl_reduction: str = "sum") -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The SSD term on main-task samples (without λ).

    student_*: (T, B, A) π(·|o, T_0); teacher_*: (T, K, B, A) π(·|o, T_k), treated as constants;
    relevance: (T, B, K) w_k(s). Returns (loss, per-sub-skill KL summed over active samples (K,),
    per-sub-skill active counts (K,)).
    """
    kl = kl_per_dim(student_mean.unsqueeze(1), student_log_std.unsqueeze(1),
                    teacher_mean.detach(), teacher_log_std.detach())
    kl = kl.sum(-1) if kl_reduction == "sum" else kl.mean(-1)  # (T, K, B)
    w = relevance.permute(0, 2, 1).to(kl.dtype)  # (T, K, B)
    weighted = w * kl
    kl_sum = weighted.sum(dim=(0, 2))
    counts = w.sum(dim=(0, 2))
    if normalize == "main_samples":
        loss = weighted.sum() / max(1, kl.shape[0] * kl.shape[2])
    elif normalize == "per_subskill":
        loss = (kl_sum / counts.clamp(min=1.0)).sum()
    elif normalize == "sum":
        loss = weighted.sum()
    else:
        raise ValueError(f"ssd.normalize: unknown normalisation {normalize!r}")
    return loss, kl_sum.detach(), counts.detach()


def ssd_term(policy: RecurrentActorCritic, cfg: SSDConfig, student_mean: torch.Tensor, student_log_std: torch.Tensor,
             features: torch.Tensor, hidden: tuple[torch.Tensor, torch.Tensor], episode_starts: torch.Tensor,
             prev_actions: torch.Tensor | None, task_ids: torch.Tensor, relevance: torch.Tensor
             ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, int]:
    """λ·J_SSD for one minibatch of sequences (T, B) of any tasks.

    Only columns whose task id is the main task take part, whatever `relevance` says elsewhere.
    The teachers of all distilled sub-skills come from one batched unroll (Alg. 1 line 8).
    Returns (λ·loss, KL sums (K,), active counts (K,), number of main-task samples).
    """
    k = len(cfg.subskills)
    device = student_mean.device
    main = task_ids == MAIN_TASK
    zeros = torch.zeros(k, device=device)
    if not cfg.enabled or k == 0 or not bool(main.any()):
        return student_mean.sum() * 0.0, zeros, zeros, 0
    idx = torch.nonzero(main).flatten()
    with torch.no_grad():
        t_mean, t_log_std = policy.evaluate_under_tasks(
            features[:, idx], tuple(h[:, idx] for h in hidden), episode_starts[:, idx],
            torch.tensor(cfg.teacher_task_ids(), device=device),
            None if prev_actions is None else prev_actions[:, idx])
    w = relevance[:, idx][..., cfg.relevance_columns()]
    loss, kl_sum, counts = distillation_loss(student_mean[:, idx], student_log_std[:, idx], t_mean, t_log_std, w,
                                             cfg.normalize, cfg.kl_reduction)
    return cfg.coef * loss, kl_sum, counts, int(idx.numel() * student_mean.shape[0])
