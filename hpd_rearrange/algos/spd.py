r"""Self-boosting Policy Distillation (SPD, Eq. 5–8) and the Tab. II fine-tuning baselines.

Setting. A prior policy π (frozen) was trained on task X_0 with reward R. The new task X_0⁺
has reward ωR + R⁺. The trainer gets both from the env: `reward` is the new task's reward and
`info["prior_reward"]` the prior task's reward function on the same transition, so

    R⁺ = reward − ω · prior_reward.

How each task defines it: on main-task rows of the simulator's hard episodes, `prior_reward`
is the easy main task's reward function (distance shaping, pick/place bonuses, success,
slack), so with ω = 1 R⁺ is what the hard task adds (opening the receptacle); on rows without a
prior task, `prior_reward` equals `reward` and R⁺ = (1 − ω)·reward — zero for ω = 1: there the
new task *is* the prior task and SPD keeps π̂ at the prior through the log π term below.
The toy env defines the same split (its opening bonus is R⁺).

Derivation (paper Eq. 2, 3, 6, 7, 8). The prior is max-entropy optimal for R at temperature α:
Q*(o,a) = α log π(a|o) + V*(o) with V*(o) = α log Z_o (Eq. 3), and
Q*(o,a) = R + γ E_{o'}[V*(o')] (Eq. 2). π̂ with entropy weight α̂ has the soft backup (Eq. 7)

    Q̂(o,a) = R⁺ + ωR + γ E_{o', a'∼π̂}[Q̂(o',a') − α̂ log π̂(a'|o')].

Write Q̂ = Q_{R⁺} + ω Q*. Then ωQ*(o,a) = ωR + γ E[ω V*(o')] cancels ωR on the left, and
ωQ*(o',a') = ωα log π(a'|o') + ωV*(o') cancels the γωV*(o') that remains, leaving Eq. 6:

    Q_{R⁺}(o,a) = R⁺ + γ E_{a'∼π̂}[Q_{R⁺}(o',a') + ω' log π(a'|o') − α̂ log π̂(a'|o')],  ω' = ωα.

Policy improvement minimises KL(π̂ ‖ exp(Q̂/α̂)/Z); dropping the action-independent ωV*(o)
gives Eq. 8: E_{a∼π̂}[α̂ log π̂(a|o) − Q_{R⁺}(o,a) − ω' log π(a|o)].

SAC form (`spd_q_target`, `spd_policy_loss`, used by `algos.sac`): exactly Eq. 6 (with twin
target critics' minimum for Q_{R⁺}(o',a') and the bootstrap cut at terminal states) and Eq. 8.

On-policy (PPO) form, needed for the recurrent vision policy. Unroll Eq. 6 along a trajectory
of π̂ and add Eq. 8's t = 0 terms: π̂ maximises

    E_{π̂}[ Σ_t γ^t r̃_t ],   r̃_t = R⁺_t + ω'·log π(a_t|o_t) − α̂·log π̂(a_t|o_t),

an ordinary discounted return of a per-step reward, which PPO optimises with GAE
(`spd_ppo_reward`). log π is the frozen prior evaluated at rollout time on the same
observations with its own recurrent state; log π̂ is the behaviour policy's stored log-prob
(through the return, its score-function gradient is the entropy gradient). The critic learns
the residual soft value V_{R⁺}, which is why Algorithm 1 line 1 initialises a new value
function (`reinit_value_head`). With ω' = α̂ and π̂ = π at the start the added term is exactly
zero, and later it is α̂·log(π/π̂) — whose expectation is −α̂·KL(π̂ ‖ π) — while ωR is carried
by log π instead of being re-learnt. `entropy_mode: bonus` instead puts α̂ on PPO's per-step
entropy bonus for these samples and leaves −α̂ log π̂ out of r̃ (a cheaper, myopic variant).

Baselines of Tab. II: "rl" fine-tunes the prior with PPO on ωR + R⁺ (for ω = 1 that is the new
task's own reward); "rl_kl" adds kl_coef·KL(π̂(·|o) ‖ π(·|o)) to the loss on the same reward
("the technical route in SSD", so the default kl_coef is SSD's λ = 0.05).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..contract import TASK_NAMES

METHODS = ("none", "spd", "rl", "rl_kl")


@dataclass
class FinetuneConfig:
    """Start from a prior checkpoint and train on a new task (SPD or a Tab. II baseline)."""

    method: str = "none"  # "none" | "spd" | "rl" | "rl_kl"
    prior: str = ""  # checkpoint of the prior policy (needed unless method is none)
    omega: float = 1.0  # ω: weight of the prior task's reward R in the new reward ωR + R⁺
    omega_prime: float = 1.0  # ω' = ω·α (paper: 1.0)
    alpha_hat: float = 1.0  # α̂ (paper: 1.0)
    entropy_mode: str = "reward"  # "reward": −α̂·log π̂ in r̃ | "bonus": α̂ as PPO's entropy weight
    kl_coef: float = 0.05  # rl_kl: weight of KL(π̂ ‖ π_prior)
    tasks: list[str] = field(default_factory=lambda: list(TASK_NAMES))  # tasks SPD / the KL apply to (Alg. 1: all)
    # None: True for spd (Alg. 1 line 1 initialises a new value function), False for rl / rl_kl.
    reinit_value_head: bool | None = None

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"finetune.method: expected one of {list(METHODS)}, got {self.method!r}")
        if self.entropy_mode not in ("reward", "bonus"):
            raise ValueError(f"finetune.entropy_mode: expected reward or bonus, got {self.entropy_mode!r}")
        bad = [t for t in self.tasks if t not in TASK_NAMES]
        if bad:
            raise ValueError(f"finetune.tasks: unknown tasks {bad} (known: {list(TASK_NAMES)})")

    @property
    def active(self) -> bool:
        return self.method != "none"

    @property
    def reinit_value(self) -> bool:
        return self.method == "spd" if self.reinit_value_head is None else self.reinit_value_head

    def task_mask(self, task_ids: torch.Tensor) -> torch.Tensor:
        ids = torch.tensor([TASK_NAMES.index(t) for t in self.tasks], device=task_ids.device, dtype=task_ids.dtype)
        return torch.isin(task_ids, ids)


def residual_reward(reward: torch.Tensor, prior_reward: torch.Tensor, omega: float) -> torch.Tensor:
    """R⁺ = reward − ω · prior_reward."""
    return reward - omega * prior_reward


def spd_ppo_reward(reward: torch.Tensor, prior_reward: torch.Tensor, prior_log_prob: torch.Tensor,
                   behaviour_log_prob: torch.Tensor, omega: float, omega_prime: float, alpha_hat: float,
                   entropy_in_reward: bool = True) -> torch.Tensor:
    """r̃_t = R⁺_t + ω'·log π(a_t|o_t) − α̂·log π̂(a_t|o_t)  (the last term only if entropy_in_reward)."""
    r = residual_reward(reward, prior_reward, omega) + omega_prime * prior_log_prob
    return r - alpha_hat * behaviour_log_prob if entropy_in_reward else r


def spd_q_target(r_plus: torch.Tensor, not_done: torch.Tensor, gamma: float, q_next: torch.Tensor,
                 prior_log_prob_next: torch.Tensor, new_log_prob_next: torch.Tensor, omega_prime: float,
                 alpha_hat: float) -> torch.Tensor:
    """Eq. 6: R⁺ + γ·[Q_{R⁺}(o',a') + ω'·log π(a'|o') − α̂·log π̂(a'|o')], a' ∼ π̂(·|o')."""
    return r_plus + gamma * not_done * (q_next + omega_prime * prior_log_prob_next - alpha_hat * new_log_prob_next)


def spd_policy_loss(q: torch.Tensor, new_log_prob: torch.Tensor, prior_log_prob: torch.Tensor,
                    omega_prime: float, alpha_hat: float) -> torch.Tensor:
    """Eq. 8: E[α̂·log π̂(a|o) − Q_{R⁺}(o,a) − ω'·log π(a|o)], a ∼ π̂(·|o) (reparameterised)."""
    return (alpha_hat * new_log_prob - q - omega_prime * prior_log_prob).mean()
