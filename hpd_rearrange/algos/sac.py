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
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import torch
from torch import nn

from ..policy import distributions as D
from .spd import FinetuneConfig, residual_reward, spd_policy_loss, spd_q_target

LOG2 = math.log(2.0)


@dataclass
class SACConfig:
    hidden: list[int] = field(default_factory=lambda: [256, 256])
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005  # Polyak rate of the target critics
    batch_size: int = 256
    buffer_size: int = 1_000_000
    learning_starts: int = 2_000  # environment steps of uniform random actions before learning
    updates_per_step: int = 1  # gradient steps per vector-env step
    alpha: float = 1.0  # entropy weight α of plain SAC (paper: α = 1.0); SPD uses finetune.alpha_hat
    auto_alpha: bool = False  # plain SAC only: tune α to the target entropy −|A|
    min_log_std: float = -5.0
    max_log_std: float = 2.0
    checkpoint_buffer: bool = True  # save the replay buffer in checkpoints (exact resume)
    log_interval: int = 100  # vector-env steps per logged "update" (checkpoint_every counts these)

    def __post_init__(self) -> None:
        if not 0 < self.tau <= 1:
            raise ValueError(f"sac.tau: expected 0 < tau <= 1, got {self.tau}")
        if self.batch_size < 1 or self.buffer_size < self.batch_size:
            raise ValueError(f"sac.buffer_size {self.buffer_size} must be >= sac.batch_size {self.batch_size} >= 1")


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def squash_correction(u: torch.Tensor) -> torch.Tensor:
    """Σ log(1 − tanh(u)²), written stably as Σ 2·(log 2 − u − softplus(−2u))."""
    return (2.0 * (LOG2 - u - nn.functional.softplus(-2.0 * u))).sum(-1)


class SquashedGaussianActor(nn.Module):
    """a = tanh(u), u ∼ N(μ(o), σ(o)²)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden: list[int], min_log_std: float, max_log_std: float):
        super().__init__()
        self.trunk = nn.Sequential(_mlp([obs_dim, *hidden]), nn.ReLU())
        self.mean = nn.Linear(hidden[-1], action_dim)
        self.log_std = nn.Linear(hidden[-1], action_dim)
        self.bounds = (min_log_std, max_log_std)

    def dist(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.trunk(obs)
        return self.mean(z), self.log_std(z).clamp(*self.bounds)

    def log_prob_pre_squash(self, obs: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """log density of the squashed action tanh(u) under this actor."""
        mean, log_std = self.dist(obs)
        return D.log_prob(mean, log_std, u) - squash_correction(u)

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reparameterised: (action, pre-squash u, log π(action|obs))."""
        mean, log_std = self.dist(obs)
        u = D.sample(mean, log_std)
        return torch.tanh(u), u, D.log_prob(mean, log_std, u) - squash_correction(u)


class TwinQ(nn.Module):
    def __init__(self, obs_dim: int, action_dim: int, hidden: list[int]):
        super().__init__()
        self.q1 = _mlp([obs_dim + action_dim, *hidden, 1])
        self.q2 = _mlp([obs_dim + action_dim, *hidden, 1])

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([obs, action], dim=-1)
        return self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)


@dataclass
class Batch:
    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    prior_reward: torch.Tensor
    next_obs: torch.Tensor
    terminal: torch.Tensor  # 1.0 where the episode truly ended (not a time-limit cut)


class ReplayBuffer:
    def __init__(self, capacity: int, obs_dim: int, action_dim: int, device: torch.device | str = "cpu", seed: int = 0):
        self.capacity, self.device = capacity, torch.device(device)
        z = lambda *s: torch.zeros(capacity, *s, device=self.device)  # noqa: E731
        self.data = {"obs": z(obs_dim), "action": z(action_dim), "reward": z(), "prior_reward": z(),
                     "next_obs": z(obs_dim), "terminal": z()}
        self.size = 0
        self.pos = 0
        self.generator = torch.Generator().manual_seed(seed)

    def add(self, **rows: torch.Tensor) -> None:
        n = rows["obs"].shape[0]
        idx = (self.pos + torch.arange(n)) % self.capacity
        for k, v in rows.items():
            self.data[k][idx.to(self.device)] = v.to(self.device, torch.float32)
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.capacity, self.size + n)

    def sample(self, batch_size: int) -> Batch:
        idx = torch.randint(0, self.size, (batch_size,), generator=self.generator).to(self.device)
        return Batch(**{k: v[idx] for k, v in self.data.items()})

    def state_dict(self) -> dict:
        return {"data": {k: v[: self.size].clone() for k, v in self.data.items()}, "size": self.size,
                "pos": self.pos, "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        for k, v in state["data"].items():
            self.data[k][: v.shape[0]] = v.to(self.device)
        self.size, self.pos = state["size"], state["pos"]
        self.generator.set_state(state["generator"])


class SAC:
    def __init__(self, obs_dim: int, action_dim: int, cfg: SACConfig, finetune: FinetuneConfig | None = None,
                 prior_actor: SquashedGaussianActor | None = None, device: torch.device | str = "cpu"):
        self.cfg = cfg
        self.finetune = finetune or FinetuneConfig()
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.device = torch.device(device)
        self.actor = SquashedGaussianActor(obs_dim, action_dim, cfg.hidden, cfg.min_log_std, cfg.max_log_std).to(device)
        self.critic = TwinQ(obs_dim, action_dim, cfg.hidden).to(device)
        self.prior: SquashedGaussianActor | None = None
        if self.finetune.active:
            if prior_actor is None:
                raise ValueError(f"finetune.method {self.finetune.method!r} needs a prior actor")
            self.actor.load_state_dict(prior_actor.state_dict())  # π̂ starts as the prior (Alg. 1 line 1)
            self.prior = copy.deepcopy(prior_actor).to(device).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr)
        self.log_alpha = torch.tensor(math.log(cfg.alpha), device=device, requires_grad=cfg.auto_alpha)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.lr) if cfg.auto_alpha else None
        self.updates = 0

    # The entropy weight and prior weight of the target and the actor loss.
    @property
    def alpha_hat(self) -> float:
        if self.finetune.method == "spd":
            return self.finetune.alpha_hat
        return float(self.log_alpha.exp())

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

    def actor_loss(self, obs: torch.Tensor) -> tuple[torch.Tensor, dict[str, float], torch.Tensor]:
        """Eq. 8 (plus the KL of rl_kl); returns (loss, stats, log π̂ of the sampled actions)."""
        action, u, logp = self.actor.sample(obs)
        q = torch.min(*self.critic(obs, action))
        prior_lp = (self.prior.log_prob_pre_squash(obs, u) if self.prior is not None and self.finetune.method == "spd"
                    else torch.zeros_like(q))
        loss = spd_policy_loss(q, logp, prior_lp, self.omega_prime, self.alpha_hat)
        stats = {"sac/log_prob": float(logp.detach().mean()), "sac/q": float(q.detach().mean())}
        if self.finetune.method == "rl_kl":
            mean, log_std = self.actor.dist(obs)
            with torch.no_grad():
                p_mean, p_log_std = self.prior.dist(obs)
            kl = D.kl(mean, log_std, p_mean, p_log_std).mean()
            loss = loss + self.finetune.kl_coef * kl
            stats["loss/prior_kl"] = float(kl.detach())
        if self.finetune.method == "spd":
            stats["spd/prior_log_prob"] = float(prior_lp.detach().mean())
        return loss, stats, logp

    def update(self, batch: Batch) -> dict[str, float]:
        target = self.q_target(batch)
        q1, q2 = self.critic(batch.obs, batch.action)
        critic_loss = 0.5 * ((q1 - target).pow(2).mean() + (q2 - target).pow(2).mean())
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()

        for p in self.critic.parameters():
            p.requires_grad_(False)  # the actor step must not move the critic
        actor_loss, stats, logp = self.actor_loss(batch.obs)
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        for p in self.critic.parameters():
            p.requires_grad_(True)

        if self.alpha_opt is not None and self.finetune.method != "spd":
            alpha_loss = -(self.log_alpha * (logp.detach() - self.action_dim)).mean()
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
