"""Recurrent PPO (DD-PPO style) with the SSD term and the fine-tuning terms of SPD's baselines.

Per update (Algorithm 1 lines 9–12): GAE over the rollout; `epochs` passes over
`num_minibatches` sequence minibatches (each task spread evenly, LSTM state carried from the
stored state at each sequence start, reset at episode boundaries); for each minibatch

    J = mean over tasks present of J_task  +  λ·J_SSD (main-task samples)  [+ β·KL to the prior]
    J_task = mean over the task's samples of  −min(ρA, clip(ρ, 1±ε)A) + c_v·L_V − c_e·H

i.e. the RL loss is the mean of per-task losses (Eq. 4's first term, Alg. 1 line 10), not a
mean over samples that would let the task with the most envs dominate. Gradients are
all-reduced across ranks before clipping (DD-PPO) when a reducer is given; the learning rate
decays linearly to `lr_final` over the run (paper: 3e-4 → 0).

Defaults are AuxDistill's PPO values for the same vision setup (rollout 128, 2 epochs × 2
minibatches, entropy 0.001, clip 0.2, value coefficient 0.5, grad-norm 0.2, γ 0.99, GAE λ 0.95).
Choices the paper leaves open: advantages normalised per task over the whole rollout (reward
scales differ between tasks); clipped value loss (Habitat's default); Adam ε 1e-5 (Habitat);
sequences are the whole rollout column (Habitat/DD-PPO) unless `seq_len` cuts it into chunks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import nn

from ..contract import TASK_NAMES
from ..policy import RecurrentActorCritic
from ..policy import distributions as D
from .spd import FinetuneConfig
from .ssd import SSDConfig, ssd_term
from .storage import Minibatch, RolloutStorage


@dataclass
class PPOConfig:
    rollout_steps: int = 128
    epochs: int = 2
    num_minibatches: int = 2
    seq_len: int = 0  # 0: each sequence is a whole rollout column
    lr: float = 3e-4
    lr_final: float = 0.0
    lr_schedule: str = "linear"  # "linear" (lr → lr_final over the run) | "constant"
    adam_eps: float = 1e-5
    clip: float = 0.2
    clip_value_loss: bool = True
    value_coef: float = 0.5
    entropy_coef: float = 0.001
    max_grad_norm: float = 0.2
    gamma: float = 0.99
    task_gamma: dict[str, float] = field(default_factory=dict)  # per-task γ (AuxDistill: main 0.999)
    gae_lambda: float = 0.95
    normalize_advantage: str = "per_task"  # "per_task" | "batch" | "none"
    # Rewards divided by each task's running std of the discounted return (algos/reward_scaling.py).
    scale_rewards: bool = True
    task_weighting: str = "task_mean"  # "task_mean" (Eq. 4) | "sample_mean"

    def __post_init__(self) -> None:
        checks = {"lr_schedule": ("linear", "constant"), "normalize_advantage": ("per_task", "batch", "none"),
                  "task_weighting": ("task_mean", "sample_mean")}
        for name, allowed in checks.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"ppo.{name}: expected one of {list(allowed)}, got {getattr(self, name)!r}")
        bad = [t for t in self.task_gamma if t not in TASK_NAMES]
        if bad:
            raise ValueError(f"ppo.task_gamma: unknown tasks {bad} (known: {list(TASK_NAMES)})")
        for name in ("rollout_steps", "epochs", "num_minibatches"):
            if getattr(self, name) < 1:
                raise ValueError(f"ppo.{name}: must be >= 1, got {getattr(self, name)}")
        if self.seq_len < 0 or (self.seq_len and self.rollout_steps % self.seq_len):
            raise ValueError(f"ppo.seq_len {self.seq_len} must be 0 or divide ppo.rollout_steps {self.rollout_steps}")

    def gammas(self, task_ids: torch.Tensor) -> torch.Tensor:
        table = torch.tensor([self.task_gamma.get(t, self.gamma) for t in TASK_NAMES], device=task_ids.device)
        return table[task_ids]


def task_mean(values: torch.Tensor, task_ids: torch.Tensor, num_tasks: int) -> torch.Tensor:
    """Mean over the tasks present of each task's sample mean; values (L, B), task_ids (B,)."""
    tid = task_ids.unsqueeze(0).expand_as(values).reshape(-1)
    sums = torch.zeros(num_tasks, device=values.device, dtype=values.dtype).index_add(0, tid, values.reshape(-1))
    counts = torch.bincount(tid, minlength=num_tasks).to(values.dtype)
    present = counts > 0
    return (sums[present] / counts[present]).mean()


def normalize_advantages(adv: torch.Tensor, task_ids: torch.Tensor, mode: str) -> torch.Tensor:
    if mode == "none":
        return adv
    if mode == "batch":
        return (adv - adv.mean()) / (adv.std() + 1e-8)
    out = adv.clone()
    for task in torch.unique(task_ids):
        cols = task_ids == task
        a = adv[:, cols]
        std = a.std() if a.numel() > 1 else torch.ones((), device=adv.device)
        out[:, cols] = (a - a.mean()) / (std + 1e-8)
    return out


def linear_schedule(cfg: PPOConfig, total_updates: int) -> Callable[[int], float]:
    """Multiplier of cfg.lr after `u` updates: linear from 1 to lr_final/lr over total_updates."""
    if cfg.lr_schedule == "constant" or cfg.lr == 0:
        return lambda u: 1.0
    end = cfg.lr_final / cfg.lr
    return lambda u: 1.0 + (end - 1.0) * min(1.0, u / max(1, total_updates))


class RecurrentPPO:
    def __init__(self, policy: RecurrentActorCritic, cfg: PPOConfig, ssd: SSDConfig | None = None,
                 finetune: FinetuneConfig | None = None, total_updates: int = 1,
                 grad_reducer: Callable[[list[nn.Parameter]], None] | None = None, seed: int = 0,
                 stat_reducer: Callable[[torch.Tensor], torch.Tensor] | None = None):
        self.policy = policy
        self.cfg = cfg
        self.ssd = ssd or SSDConfig(enabled=False)
        self.finetune = finetune or FinetuneConfig()
        self.grad_reducer = grad_reducer
        self.stat_reducer = stat_reducer  # sums a tensor over ranks (the observation statistics)
        self.params = [p for p in policy.parameters() if p.requires_grad]
        self.optimizer = torch.optim.Adam(self.params, lr=cfg.lr, eps=cfg.adam_eps)
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(self.optimizer, linear_schedule(cfg, total_updates))
        # Minibatch shuffling has its own generator so it is reproducible independently of sampling.
        self.generator = torch.Generator().manual_seed(seed)
        self.updates = 0

    def state_dict(self) -> dict:
        return {"optimizer": self.optimizer.state_dict(), "scheduler": self.scheduler.state_dict(),
                "generator": self.generator.get_state(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        self.generator.set_state(state["generator"])
        self.updates = state["updates"]

    # ------------------------------------------------------------------ the update
    def update(self, storage: RolloutStorage) -> dict[str, float]:
        cfg = self.cfg
        adv = normalize_advantages(storage.advantages, storage.task_ids, cfg.normalize_advantage)
        sums: dict[str, float] = {}
        counts: dict[str, int] = {}
        n_mb = 0
        k = len(self.ssd.subskills)
        kl_tot = torch.zeros(k)
        act_tot = torch.zeros(k)
        main_samples = 0
        for _ in range(cfg.epochs):
            for mb in storage.minibatches(cfg.num_minibatches, cfg.seq_len, adv, self.generator):
                loss, stats, ssd_kl, ssd_act, n_main = self._minibatch_loss(mb)
                self.optimizer.zero_grad(set_to_none=False)
                loss.backward()
                if self.grad_reducer is not None:
                    self.grad_reducer(self.params)
                grad_norm = nn.utils.clip_grad_norm_(self.params, cfg.max_grad_norm)
                self.optimizer.step()
                stats["grad_norm"] = float(grad_norm)
                for name, v in stats.items():
                    sums[name] = sums.get(name, 0.0) + v
                    counts[name] = counts.get(name, 0) + 1
                kl_tot += ssd_kl.cpu()
                act_tot += ssd_act.cpu()
                main_samples += n_main
                n_mb += 1
        self.scheduler.step()
        self.updates += 1
        # After the update: the next rollout and the update on it share one normalisation.
        self.policy.update_obs_stats({k: v[:-1] for k, v in storage.obs.items()}, self.stat_reducer)
        out = {name: v / counts[name] for name, v in sums.items()}
        out["lr"] = self.optimizer.param_groups[0]["lr"]
        returns, values = storage.returns, storage.values[:-1]
        var = returns.var()
        out["explained_variance"] = float(1 - (returns - values).var() / var) if var > 0 else 0.0
        if self.ssd.enabled:
            for j, skill in enumerate(self.ssd.subskills):
                out[f"ssd/kl_{skill}"] = float(kl_tot[j] / act_tot[j]) if act_tot[j] > 0 else 0.0
                out[f"ssd/active_{skill}"] = float(act_tot[j] / main_samples) if main_samples else 0.0
        return out

    def _minibatch_loss(self, mb: Minibatch):
        cfg, policy = self.cfg, self.policy
        prev = mb.prev_actions if policy.cfg.prev_action else None
        out = policy.evaluate(mb.obs, mb.hidden, mb.episode_starts, mb.task_ids, prev)
        log_prob = D.log_prob(out.mean, out.log_std, mb.actions)
        ratio = torch.exp(log_prob - mb.old_log_probs)
        surr = torch.min(ratio * mb.advantages, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * mb.advantages)
        policy_loss = -surr
        if cfg.clip_value_loss:
            v_clipped = mb.old_values + (out.value - mb.old_values).clamp(-cfg.clip, cfg.clip)
            value_loss = 0.5 * torch.max((out.value - mb.returns) ** 2, (v_clipped - mb.returns) ** 2)
        else:
            value_loss = 0.5 * (out.value - mb.returns) ** 2
        entropy = D.entropy(out.log_std)
        ent_coef = torch.full_like(entropy, cfg.entropy_coef)
        ft = self.finetune
        on_ft = ft.task_mask(mb.task_ids).unsqueeze(0).expand_as(entropy) if ft.active else None
        if ft.method == "spd" and ft.entropy_mode == "bonus":
            ent_coef = torch.where(on_ft, torch.full_like(entropy, ft.alpha_hat), ent_coef)
        per_sample = policy_loss + cfg.value_coef * value_loss - ent_coef * entropy
        stats = {}
        if ft.method == "rl_kl":
            prior_kl = D.kl(out.mean, out.log_std, mb.prior_mean, mb.prior_log_std) * on_ft
            per_sample = per_sample + ft.kl_coef * prior_kl
            stats["loss/prior_kl"] = float(prior_kl.detach().sum() / on_ft.sum().clamp(min=1))
        if cfg.task_weighting == "task_mean":
            rl_loss = task_mean(per_sample, mb.task_ids, policy.num_tasks)
        else:
            rl_loss = per_sample.mean()
        ssd_loss, ssd_kl, ssd_act, n_main = ssd_term(
            policy, self.ssd, out.mean, out.log_std, out.features, mb.hidden, mb.episode_starts, prev,
            mb.task_ids, mb.relevance)
        loss = rl_loss + ssd_loss
        with torch.no_grad():
            stats.update({
                "loss/total": float(loss), "loss/rl": float(rl_loss), "loss/policy": float(policy_loss.mean()),
                "loss/value": float(value_loss.mean()), "loss/entropy": float(entropy.mean()),
                "loss/ssd": float(ssd_loss), "ppo/approx_kl": float((mb.old_log_probs - log_prob).mean()),
                "ppo/clip_fraction": float(((ratio - 1).abs() > cfg.clip).float().mean()),
                "policy/std": float(out.log_std.exp().mean()),
            })
            for tid in torch.unique(mb.task_ids).tolist():
                cols = mb.task_ids == tid
                stats[f"loss_task/{TASK_NAMES[tid]}"] = float(per_sample[:, cols].mean())
        for name, v in stats.items():
            if v != v or v in (float("inf"), float("-inf")):
                raise FloatingPointError(f"PPO update {self.updates}: {name} is {v} (check rewards, observations "
                                         "and the learning rate)")
        return loss, stats, ssd_kl, ssd_act, n_main

