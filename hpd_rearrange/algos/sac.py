"""Soft Actor-Critic for continuous control, with SPD's residual formulation (Eq. 5–8).

Plain SAC: twin Q-networks with Polyak-averaged targets, a tanh-squashed Gaussian actor,
entropy weight α (fixed, or tuned to a target entropy of −|A|).

SPD (`FinetuneConfig.method == "spd"`, paper Section IV-B, Algorithm 1 lines 1, 13, 14): the
prior π is a frozen SAC actor loaded from a checkpoint; the new actor π̂ starts as a copy of it;
the critic is a new residual soft Q-function Q_{R⁺} trained on R⁺ = reward − ω·prior_reward with

    target = R⁺ + γ·(1 − terminal)·[min_j Q̄_j(o',a') + ω'·log π(a'|o') − α̂·log π̂(a'|o')],  a' ∼ π̂(·|o')
    J_Q    = ½·E[(target − Q_j(o,a))²]  for both critics (Eq. 5)
    J_π̂    = E_{a∼π̂}[α̂·log π̂(a|o) − min_j Q_j(o,a) − ω'·log π(a|o)]          (Eq. 8)

(`spd.spd_q_target`, `spd.spd_policy_loss`). The twin minimum and the terminal mask are the
standard SAC choices the paper's single-Q equations leave implicit. For a squashed action
a = tanh(u) both log-densities carry the same Jacobian term, so log π(a|o) is computed from
π̂'s pre-squash sample u without an atanh. α̂ and ω' are fixed (paper: 1.0).

Baselines (Tab. II): "rl" continues SAC from the prior's actor on the new task's reward
(ωR + R⁺); "rl_kl" adds kl_coef·KL(π̂(·|o) ‖ π(·|o)) to the actor loss (the KL of the
pre-squash Gaussians equals that of the squashed ones: tanh is a bijection).

SSD with SAC (Eq. 4, Algorithm 1 lines 8, 11, 12; `ssd`): the actor's loss on a replay batch gets
λ·Σ_i w_i(s)·KL(π(·|o,T_0) ‖ sg[π(·|o,T_i)]) on its main-task samples, the teachers being the same
actor under sub-skill i's task id, w_i the stage oracle's relevance stored with each transition;
the normalisation and KL reduction options are the PPO path's (`ssd.SSDConfig`).

Mirror augmentation (`sac.mirror_prob`, ours, off by default): each replay sample is replaced by
its left-right mirror image with that probability before the update, where the env defines a
mirror (`mapmm.symmetry`: the mirror of a transition is a transition of the mirrored floor plan,
with the same reward), so every experience also teaches its mirror case.

Cost (CPU): the critic's two Q heads share one map encoder, and the actor's Q evaluation reuses
the critic's features computed without gradient (the critic is frozen in the actor step), so
each update runs the conv backward twice (critic, actor) rather than four times.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, replace

import torch
from torch import nn

from ..contract import TASK_NAMES
from ..policy import distributions as D
from ..policy.sac_nets import FlatLayout, SquashedGaussianActor, TwinQ, squash_correction
from .spd import FinetuneConfig, residual_reward, spd_policy_loss, spd_q_target
from .ssd import SSDConfig, distillation_loss

__all__ = ["SAC", "SACConfig", "Batch", "ReplayBuffer", "SquashedGaussianActor", "TwinQ", "squash_correction"]


@dataclass
class SACConfig:
    hidden: list[int] = field(default_factory=lambda: [256, 256])
    lr: float = 3e-4
    lr_final: float | None = None  # decay every learning rate linearly from lr to this over the run (None: constant)
    gamma: float = 0.99
    tau: float = 0.005  # Polyak rate of the target critics
    batch_size: int = 256
    buffer_size: int = 1_000_000
    learning_starts: int = 2_000  # environment steps of uniform random actions before learning
    # Gradient steps per vector-env step; fractional values accumulate (N²M²: ~1 per 10 env
    # steps, i.e. 6.4 with 64 envs).
    updates_per_step: float = 1.0
    max_grad_norm: float | None = None  # clip every network's gradient norm to this (None: no clipping)
    alpha: float = 1.0  # entropy weight α of plain SAC (paper: α = 1.0); SPD uses finetune.alpha_hat
    auto_alpha: bool = False  # plain SAC only: tune α to the target entropy
    target_entropy: float | None = None  # None: −|A|
    min_log_std: float = -5.0
    max_log_std: float = 2.0
    # Clamp the actor's pre-squash mean to ±max_abs_mean (None: unbounded, as every run before this
    # option). tanh(5) = 0.99991: a bound of 5 leaves every reachable action reachable.
    max_abs_mean: float | None = None
    # The map encoder (observations with a map only, e.g. the map-based system's local_map).
    map_channels: list[int] = field(default_factory=lambda: [16, 32, 64])
    map_features: int = 256
    map_first_stride: int = 2
    checkpoint_buffer: bool = True  # save the replay buffer in checkpoints (exact resume)
    # Mirror augmentation: each replay sample is replaced by its left-right mirror image with this
    # probability (the env must define its mirror, `mirror` below; the map-based system does).
    mirror_prob: float = 0.0
    log_interval: int = 100  # vector-env steps per logged "update" (checkpoint_every counts these)

    def __post_init__(self) -> None:
        if not 0 < self.tau <= 1:
            raise ValueError(f"sac.tau: expected 0 < tau <= 1, got {self.tau}")
        if self.batch_size < 1 or self.buffer_size < self.batch_size:
            raise ValueError(f"sac.buffer_size {self.buffer_size} must be >= sac.batch_size {self.batch_size} >= 1")
        if not self.updates_per_step > 0:
            raise ValueError(f"sac.updates_per_step: must be > 0, got {self.updates_per_step}")
        if not self.lr >= 0 or (self.lr_final is not None and not 0 <= self.lr_final):
            raise ValueError(f"sac.lr {self.lr} and sac.lr_final {self.lr_final} must be >= 0")
        if self.max_grad_norm is not None and not self.max_grad_norm > 0:
            raise ValueError(f"sac.max_grad_norm: must be > 0 or null, got {self.max_grad_norm}")
        if not self.map_channels or any(c < 1 for c in self.map_channels) or self.map_features < 1 \
                or self.map_first_stride < 1:
            raise ValueError(f"sac.map_channels {self.map_channels}, map_features {self.map_features}, "
                             f"map_first_stride {self.map_first_stride}: all must be >= 1")
        if self.max_abs_mean is not None and not self.max_abs_mean > 0:
            raise ValueError(f"sac.max_abs_mean: must be > 0 or null, got {self.max_abs_mean}")
        if self.log_interval < 1:
            raise ValueError(f"sac.log_interval: must be >= 1, got {self.log_interval}")
        if not 0.0 <= self.mirror_prob <= 1.0:
            raise ValueError(f"sac.mirror_prob: must be in [0, 1], got {self.mirror_prob}")

    def net_kwargs(self, layout: FlatLayout | None) -> dict:
        return {"layout": layout, "map_channels": list(self.map_channels), "map_features": self.map_features,
                "map_first_stride": self.map_first_stride}


@dataclass
class Batch:
    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    prior_reward: torch.Tensor
    next_obs: torch.Tensor
    terminal: torch.Tensor  # 1.0 where the episode truly ended (not a time-limit cut)
    relevance: torch.Tensor | None = None  # (B, sub-skills) w_i(s) of the stage oracle (SSD)


class ReplayBuffer:
    """A ring buffer of transitions. `map_slice`: columns of the flat observation with values in
    [0, 1] (a map) stored as uint8 (quantised to 1/255): 4× less memory for the map-based
    system's 900 map cells. `relevance_dim` > 0 also stores the stage oracle's w_i(s) for SSD."""

    def __init__(self, capacity: int, obs_dim: int, action_dim: int, device: torch.device | str = "cpu", seed: int = 0,
                 map_slice: slice | None = None, relevance_dim: int = 0):
        self.capacity, self.device = capacity, torch.device(device)
        self.map_slice = map_slice
        cols = torch.arange(obs_dim)
        in_map = torch.zeros(obs_dim, dtype=torch.bool)
        if map_slice is not None:
            in_map[map_slice] = True
        self.vec_cols, self.map_cols = cols[~in_map].to(self.device), cols[in_map].to(self.device)
        z = lambda *s, dtype=torch.float32: torch.zeros(capacity, *s, device=self.device, dtype=dtype)  # noqa: E731
        self.data = {"obs": z(len(self.vec_cols)), "action": z(action_dim), "reward": z(), "prior_reward": z(),
                     "next_obs": z(len(self.vec_cols)), "terminal": z()}
        if len(self.map_cols):
            self.data["obs_map"] = z(len(self.map_cols), dtype=torch.uint8)
            self.data["next_obs_map"] = z(len(self.map_cols), dtype=torch.uint8)
        if relevance_dim:
            self.data["relevance"] = z(relevance_dim)
        self.obs_dim = obs_dim
        self.size = 0
        self.pos = 0
        self.generator = torch.Generator().manual_seed(seed)

    def _split(self, name: str, obs: torch.Tensor, rows: dict) -> None:
        obs = obs.to(self.device, torch.float32)
        if len(self.map_cols):
            rows[name] = obs[:, self.vec_cols]
            rows[name + "_map"] = (obs[:, self.map_cols].clamp(0, 1) * 255).round().to(torch.uint8)
        else:
            rows[name] = obs

    def _join(self, vec: torch.Tensor, quantised: torch.Tensor | None) -> torch.Tensor:
        if quantised is None:
            return vec
        out = torch.empty(vec.shape[0], self.obs_dim, device=self.device)
        out[:, self.vec_cols] = vec
        out[:, self.map_cols] = quantised.float() / 255.0
        return out

    def add(self, **rows: torch.Tensor) -> None:
        n = rows["obs"].shape[0]
        store: dict[str, torch.Tensor] = {}
        for k, v in rows.items():
            if k in ("obs", "next_obs"):
                self._split(k, v, store)
            elif k == "relevance" and "relevance" not in self.data:
                continue
            else:
                store[k] = v
        idx = ((self.pos + torch.arange(n)) % self.capacity).to(self.device)
        for k, v in store.items():
            self.data[k][idx] = v.to(self.device, self.data[k].dtype)
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.capacity, self.size + n)

    def sample(self, batch_size: int) -> Batch:
        idx = torch.randint(0, self.size, (batch_size,), generator=self.generator).to(self.device)
        d = {k: v[idx] for k, v in self.data.items()}
        return Batch(obs=self._join(d["obs"], d.get("obs_map")), action=d["action"], reward=d["reward"],
                     prior_reward=d["prior_reward"], next_obs=self._join(d["next_obs"], d.get("next_obs_map")),
                     terminal=d["terminal"], relevance=d.get("relevance"))

    def state_dict(self) -> dict:
        return {"data": {k: v[: self.size].clone() for k, v in self.data.items()}, "size": self.size,
                "pos": self.pos, "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        missing = set(self.data) - set(state["data"])
        if missing:
            raise ValueError(f"replay buffer state lacks {sorted(missing)}")
        for k, v in state["data"].items():
            if k in self.data:
                self.data[k][: v.shape[0]] = v.to(self.device, self.data[k].dtype)
        self.size, self.pos = state["size"], state["pos"]
        self.generator.set_state(state["generator"])


class SAC:
    """The agent. `layout` describes the flat observation (a map inside it gets the conv encoder);
    `ssd` adds Eq. 4's distillation term to the actor loss on main-task samples, with the
    sub-skills' task ids taken from `task_names` (the env's)."""

    def __init__(self, obs_dim: int, action_dim: int, cfg: SACConfig, finetune: FinetuneConfig | None = None,
                 prior_actor: SquashedGaussianActor | None = None, device: torch.device | str = "cpu",
                 layout: FlatLayout | None = None, ssd: SSDConfig | None = None,
                 task_names: tuple[str, ...] = TASK_NAMES, mirror=None):
        self.cfg = cfg
        if cfg.mirror_prob > 0 and mirror is None:
            raise ValueError(f"sac.mirror_prob is {cfg.mirror_prob}, but this environment defines no mirror symmetry")
        # An object with .obs(flat obs) and .action(actions), e.g. mapmm.symmetry.FlatMirror.
        self.mirror = mirror if cfg.mirror_prob > 0 else None
        self.finetune = finetune or FinetuneConfig()
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.device = torch.device(device)
        net = cfg.net_kwargs(layout)
        self.actor = SquashedGaussianActor(obs_dim, action_dim, cfg.hidden, cfg.min_log_std, cfg.max_log_std,
                                           **net, max_abs_mean=cfg.max_abs_mean).to(device)
        self.critic = TwinQ(obs_dim, action_dim, cfg.hidden, **net).to(device)
        self.prior: SquashedGaussianActor | None = None
        if self.finetune.active:
            if prior_actor is None:
                raise ValueError(f"finetune.method {self.finetune.method!r} needs a prior actor")
            self.actor.load_state_dict(prior_actor.state_dict())  # π̂ starts as the prior (Alg. 1 line 1)
            self.prior = copy.deepcopy(prior_actor).to(device).requires_grad_(False)
        self.ssd = ssd if ssd is not None and ssd.enabled and ssd.subskills else None
        if self.ssd is not None:
            if self.actor.encoder.layout.task_slice is None:
                raise ValueError("ssd: the observation has no task one-hot ('task_id'), so there are no teachers")
            self.teacher_ids = self.ssd.teacher_task_ids(task_names)
            self.relevance_cols = self.ssd.relevance_columns(task_names)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr)
        self.log_alpha = torch.tensor(math.log(cfg.alpha), device=device, requires_grad=cfg.auto_alpha)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.lr) if cfg.auto_alpha else None
        self.target_entropy = -float(action_dim) if cfg.target_entropy is None else cfg.target_entropy
        self.updates = 0

    def set_progress(self, fraction: float) -> float:
        """Linear learning-rate decay (sac.lr → sac.lr_final) at `fraction` ∈ [0, 1] of the run;
        returns the rate now in use."""
        cfg = self.cfg
        lr = cfg.lr if cfg.lr_final is None else cfg.lr + (cfg.lr_final - cfg.lr) * min(max(fraction, 0.0), 1.0)
        for opt in (self.actor_opt, self.critic_opt, self.alpha_opt):
            if opt is not None:
                for g in opt.param_groups:
                    g["lr"] = lr
        return lr

    # The entropy weight and prior weight of the target and the actor loss.
    @property
    def alpha_hat(self) -> float:
        if self.finetune.method == "spd":
            return self.finetune.alpha_hat
        return float(self.log_alpha.detach().exp())

    @property
    def omega_prime(self) -> float:
        return self.finetune.omega_prime if self.finetune.method == "spd" else 0.0

    def reward_for_critic(self, batch: Batch) -> torch.Tensor:
        """R⁺ under SPD; the new task's own reward (ωR + R⁺) otherwise."""
        if self.finetune.method == "spd":
            return residual_reward(batch.reward, batch.prior_reward, self.finetune.omega)
        return batch.reward

    def q_target(self, batch: Batch) -> torch.Tensor:
        with torch.no_grad():
            a_next, u_next, logp_next = self.actor.sample(batch.next_obs)
            q_next = torch.min(*self.critic_target(batch.next_obs, a_next))
            prior_next = (self.prior.log_prob_pre_squash(batch.next_obs, u_next) if self.prior is not None
                          and self.finetune.method == "spd" else torch.zeros_like(q_next))
            return spd_q_target(self.reward_for_critic(batch), 1.0 - batch.terminal, self.cfg.gamma, q_next,
                                prior_next, logp_next, self.omega_prime, self.alpha_hat)

    def ssd_loss(self, x: torch.Tensor, obs: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor,
                 relevance: torch.Tensor | None) -> tuple[torch.Tensor, dict[str, float]]:
        """λ·J_SSD (Eq. 4) on the batch's main-task samples: Σ_i w_i(s)·KL(π(·|o,T_0) ‖ sg[π(·|o,T_i)])
        of the pre-squash Gaussians (tanh is a bijection, so it is the KL of the squashed ones too),
        normalised as `ssd.normalize` says. x: the actor's encoded features of obs."""
        cfg = self.ssd
        if relevance is None:
            raise ValueError("ssd: the replay batch has no relevance (w_i) column")
        main = obs[:, self.actor.encoder.layout.task_slice][:, 0] > 0.5
        stats: dict[str, float] = {"ssd/main_fraction": float(main.float().mean())}
        if not bool(main.any()):
            return mean.sum() * 0.0, stats
        with torch.no_grad():
            t_mean, t_log_std = self.actor.heads_under_tasks(x[main].detach(), self.teacher_ids)  # (K, B, A)
        w = relevance[main][:, self.relevance_cols]  # (B, K)
        loss, kl_sum, counts = distillation_loss(mean[main][None], log_std[main][None], t_mean[None], t_log_std[None],
                                                 w[None], cfg.normalize, cfg.kl_reduction)
        n_main = int(main.sum())
        for j, skill in enumerate(cfg.subskills):
            stats[f"ssd/kl_{skill}"] = float(kl_sum[j] / counts[j]) if counts[j] > 0 else 0.0
            stats[f"ssd/active_{skill}"] = float(counts[j] / n_main)
        stats["loss/ssd"] = float(loss.detach())
        return cfg.coef * loss, stats

    def actor_loss(self, obs: torch.Tensor, relevance: torch.Tensor | None = None,
                   q_features: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, float], torch.Tensor]:
        """Eq. 8 (plus the KL of rl_kl, plus λ·J_SSD); returns (loss, stats, log π̂ of the sampled actions).
        q_features: the critic's encoding of obs, if already computed (only the action carries gradient)."""
        x = self.actor.encoder(obs)
        mean, log_std = self.actor.heads(x)
        action, u, logp = self.actor.sample_from(mean, log_std)
        if q_features is None:
            with torch.no_grad():
                q_features = self.critic.encoder(obs)
        q = torch.min(*self.critic.heads(q_features.detach(), action))
        prior_lp = (self.prior.log_prob_pre_squash(obs, u) if self.prior is not None and self.finetune.method == "spd"
                    else torch.zeros_like(q))
        loss = spd_policy_loss(q, logp, prior_lp, self.omega_prime, self.alpha_hat)
        # the pre-squash Gaussian itself: a run whose means run off into tanh's flat tails or whose
        # stds pile up at a bound shows it here before its returns fall
        ls, (lo, hi) = log_std.detach(), self.actor.bounds
        mean_abs, bound = mean.detach().abs(), self.actor.max_abs_mean
        stats = {"sac/log_prob": float(logp.detach().mean()), "sac/q": float(q.detach().mean()),
                 "sac/mean_abs_max": float(mean_abs.max()), "sac/log_std_mean": float(ls.mean()),
                 "sac/log_std_at_bound": float(((ls <= lo) | (ls >= hi)).float().mean()),
                 "sac/mean_at_bound": 0.0 if bound is None else float((mean_abs >= bound).float().mean())}
        if self.finetune.method == "rl_kl":
            with torch.no_grad():
                p_mean, p_log_std = self.prior.dist(obs)
            kl = D.kl(mean, log_std, p_mean, p_log_std).mean()
            loss = loss + self.finetune.kl_coef * kl
            stats["loss/prior_kl"] = float(kl.detach())
        if self.finetune.method == "spd":
            stats["spd/prior_log_prob"] = float(prior_lp.detach().mean())
        if self.ssd is not None:
            ssd, ssd_stats = self.ssd_loss(x, obs, mean, log_std, relevance)
            loss = loss + ssd
            stats.update(ssd_stats)
        return loss, stats, logp

    def _step(self, opt: torch.optim.Optimizer, module: nn.Module, loss: torch.Tensor) -> float | None:
        opt.zero_grad()
        loss.backward()
        norm = None
        if self.cfg.max_grad_norm is not None:
            norm = float(nn.utils.clip_grad_norm_(module.parameters(), self.cfg.max_grad_norm))
        opt.step()
        return norm

    def mirrored(self, batch: Batch) -> Batch:
        """The batch with each transition replaced by its mirror image with probability
        `sac.mirror_prob` (observation, next observation and action; reward, terminal and the stage
        relevance are the mirror image's too)."""
        flip = (torch.rand(batch.obs.shape[0], device=batch.obs.device) < self.cfg.mirror_prob).unsqueeze(1)
        m = self.mirror
        return replace(batch, obs=torch.where(flip, m.obs(batch.obs), batch.obs),
                       action=torch.where(flip, m.action(batch.action), batch.action),
                       next_obs=torch.where(flip, m.obs(batch.next_obs), batch.next_obs))

    def update(self, batch: Batch) -> dict[str, float]:
        if self.mirror is not None:
            batch = self.mirrored(batch)
        target = self.q_target(batch)
        q_features = self.critic.encoder(batch.obs)
        q1, q2 = self.critic.heads(q_features, batch.action)
        critic_loss = 0.5 * ((q1 - target).pow(2).mean() + (q2 - target).pow(2).mean())
        critic_norm = self._step(self.critic_opt, self.critic, critic_loss)

        for p in self.critic.parameters():
            p.requires_grad_(False)  # the actor step must not move the critic
        # The critic's encoding of the batch from before its step: its state-only encoder is the
        # identity, and with a map this saves a conv pass (the heads used are the updated ones).
        actor_loss, stats, logp = self.actor_loss(batch.obs, batch.relevance, q_features)
        actor_norm = self._step(self.actor_opt, self.actor, actor_loss)
        for p in self.critic.parameters():
            p.requires_grad_(True)

        if self.alpha_opt is not None and self.finetune.method != "spd":
            alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
            self.alpha_opt.zero_grad()
            alpha_loss.backward()
            self.alpha_opt.step()
        with torch.no_grad():
            for p, tp in zip(self.critic.parameters(), self.critic_target.parameters(), strict=True):
                tp.lerp_(p, self.cfg.tau)
        self.updates += 1
        stats.update({"loss/critic": float(critic_loss.detach()), "loss/actor": float(actor_loss.detach()),
                      "sac/alpha": self.alpha_hat,
                      "sac/target": float(target.mean())})
        if critic_norm is not None:
            stats.update({"sac/critic_grad_norm": critic_norm, "sac/actor_grad_norm": actor_norm})
        for name, v in stats.items():
            if not math.isfinite(v):
                raise FloatingPointError(f"SAC update {self.updates}: {name} is {v}")
        return stats

    def state_dict(self) -> dict:
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "critic_target": self.critic_target.state_dict(), "actor_opt": self.actor_opt.state_dict(),
                "critic_opt": self.critic_opt.state_dict(), "log_alpha": self.log_alpha.detach().clone(),
                "alpha_opt": None if self.alpha_opt is None else self.alpha_opt.state_dict(),
                "prior": None if self.prior is None else self.prior.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        if self.alpha_opt is not None and state["alpha_opt"] is not None:
            self.alpha_opt.load_state_dict(state["alpha_opt"])
        if self.prior is not None and state["prior"] is not None:
            self.prior.load_state_dict(state["prior"])
        self.updates = state["updates"]
