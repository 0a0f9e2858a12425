"""Collecting recurrent-PPO rollouts from a `MultiTaskVecEnv` (the simulator's or a toy one).

Per step: the policy acts for every env under its slot's task id; the action is sampled from
the Gaussian and clipped to the action box only for the env (log-probabilities are of the
unclipped sample); time-limit truncations are bootstrapped with γ·V(final observation) from
`info["final_obs"]`; under SPD the reward becomes r̃ (see `algos.spd`) using the frozen
prior, which keeps its own recurrent state; for the KL baseline the prior's distribution is
stored for the update. `info` describes the state after the step — for an env whose episode
just ended, its final state — so `info["relevance"]` of step t is stored as w(s_{t+1}) next to
obs[t+1], except where an episode ended: the first state of the next episode has no oracle
reading (the env's reset info is not passed on), so it gets w = 0 and that one step does not
distil.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..policy import RecurrentActorCritic
from ..policy import distributions as D
from .reward_scaling import RewardScaler
from .spd import FinetuneConfig, residual_reward, spd_ppo_reward
from .storage import RolloutStorage


@dataclass
class TrainingEpisode:
    """A finished training episode, for the logs (the evaluator's record is eval.metrics.EpisodeRecord)."""

    task: int
    ret: float
    length: int
    success: bool
    # the env's `episode_stats` at the episode's end (e.g. the map-based system's IK failures)
    stats: dict[str, float] | None = None


def check_finite(tensors: dict[str, torch.Tensor], what: str) -> None:
    for key, value in tensors.items():
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            row = int(torch.nonzero(~torch.isfinite(value.reshape(value.shape[0], -1)))[0, 0])
            raise FloatingPointError(f"{what} {key!r} holds a non-finite value (env row {row})")


class RolloutCollector:
    def __init__(self, env, policy: RecurrentActorCritic, storage: RolloutStorage, gamma: torch.Tensor,
                 prior: RecurrentActorCritic | None = None, finetune: FinetuneConfig | None = None,
                 scale_rewards: bool = False):
        self.env, self.policy, self.storage = env, policy, storage
        self.device = storage.device
        self.task_ids = storage.task_ids
        self.gamma = gamma.to(self.device)
        self.prior = prior
        self.finetune = finetune or FinetuneConfig()
        if self.finetune.active and prior is None:
            raise ValueError(f"finetune.method {self.finetune.method!r} needs a prior policy")
        self.prior_hidden = prior.initial_state(env.num_envs, self.device) if prior is not None else None
        # Rewards reach the storage divided by each task's running return std (see reward_scaling.py).
        self.scaler = RewardScaler(self.task_ids, policy.num_tasks, self.gamma, enabled=scale_rewards)

    def _obs(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {k: v.to(self.device, torch.float32) for k, v in obs.items()}

    def start(self, seed: int | None) -> None:
        obs = self._obs(self.env.reset(seed=seed))
        check_finite(obs, "observation")
        n = self.env.num_envs
        self.storage.set_first(obs, self.policy.initial_state(n, self.device),
                               torch.ones(n, dtype=torch.bool, device=self.device),
                               torch.zeros(n, self.policy.action_dim, device=self.device))
        if self.prior is not None:
            self.prior_hidden = self.prior.initial_state(n, self.device)

    def carry_state(self) -> dict:
        return {"storage": self.storage.carry(), "prior_hidden": self.prior_hidden,
                "reward_scaler": self.scaler.state_dict()}

    def load_carry_state(self, state: dict) -> None:
        c = state["storage"]
        self.storage.set_first(c["obs"], c["hidden"], c["episode_start"], c["prev_action"], c["relevance"])
        self.prior_hidden = state["prior_hidden"]
        if "reward_scaler" in state:
            self.scaler.load_state_dict(state["reward_scaler"])

    @torch.no_grad()
    def collect(self, gae_lambda: float) -> tuple[list[TrainingEpisode], dict[str, float]]:
        """Fill the storage with one rollout and compute its GAE(γ, gae_lambda) returns."""
        st, policy, ft = self.storage, self.policy, self.finetune
        if st.step == st.num_steps:  # the previous rollout's last step is where this one starts
            c = st.carry()
            st.set_first(c["obs"], c["hidden"], c["episode_start"], c["prev_action"], c["relevance"])
        use_prev = policy.cfg.prev_action
        episodes: list[TrainingEpisode] = []
        sums = {"reward/env": 0.0}
        if ft.method == "spd":
            sums.update({"spd/r_plus": 0.0, "spd/prior_log_prob": 0.0, "spd/log_prob": 0.0, "spd/reward": 0.0})
        ft_mask = ft.task_mask(self.task_ids) if ft.active else None
        for _ in range(st.num_steps):
            obs, hidden, starts, prev = st.current()
            out = policy.step(obs, hidden, starts, self.task_ids, prev if use_prev else None)
            action = D.sample(out.mean, out.log_std)
            log_prob = D.log_prob(out.mean, out.log_std, action)
            prior_out = None
            if self.prior is not None:
                prior_out = self.prior.step(obs, self.prior_hidden, starts, self.task_ids, prev if use_prev else None)
                self.prior_hidden = prior_out.hidden
            next_obs, reward, terminated, truncated, info = self.env.step(action.clamp(-1.0, 1.0))
            next_obs = self._obs(next_obs)
            reward = reward.to(self.device, torch.float32)
            check_finite(next_obs, "observation")
            check_finite({"reward": reward}, "env output")
            terminated = terminated.to(self.device).bool()
            truncated = truncated.to(self.device).bool()
            done = terminated | truncated
            sums["reward/env"] += float(reward.mean())
            r = reward
            if ft.method == "spd":
                prior_reward = info["prior_reward"].to(self.device, torch.float32)
                prior_lp = D.log_prob(prior_out.mean, prior_out.log_std, action)
                r_spd = spd_ppo_reward(reward, prior_reward, prior_lp, log_prob, ft.omega, ft.omega_prime,
                                       ft.alpha_hat, entropy_in_reward=ft.entropy_mode == "reward")
                r = torch.where(ft_mask, r_spd, reward)
                sums["spd/r_plus"] += float(residual_reward(reward, prior_reward, ft.omega)[ft_mask].mean())
                sums["spd/prior_log_prob"] += float(prior_lp[ft_mask].mean())
                sums["spd/log_prob"] += float(log_prob[ft_mask].mean())
                sums["spd/reward"] += float(r[ft_mask].mean())
            r = self.scaler.scale(r, done)
            boot = truncated & ~terminated
            if bool(boot.any()):
                rows = torch.nonzero(boot).flatten()
                final = {k: v[rows.to(v.device)].to(self.device, torch.float32) for k, v in info["final_obs"].items()}
                v_final = policy.step(final, tuple(h[:, rows] for h in out.hidden),
                                      torch.zeros(rows.numel(), dtype=torch.bool, device=self.device),
                                      self.task_ids[rows], action[rows].clamp(-1.0, 1.0) if use_prev else None).value
                r = r.clone()
                r[rows] += self.gamma[rows] * v_final
            relevance = info["relevance"].to(self.device, torch.float32) * (~done).unsqueeze(-1).float()
            st.insert(action=action, log_prob=log_prob, value=out.value, reward=r, done=done, next_relevance=relevance,
                      next_obs=next_obs, next_hidden=out.hidden,
                      prior_mean=None if prior_out is None else prior_out.mean,
                      prior_log_std=None if prior_out is None else prior_out.log_std)
            if bool(done.any()):
                ret, length, succ = (info["episode_return"].cpu(), info["episode_length"].cpu(),
                                     info["episode_success"].cpu())
                for i in torch.nonzero(done).flatten().tolist():
                    episodes.append(TrainingEpisode(int(self.task_ids[i]), float(ret[i]), int(length[i]), bool(succ[i])))
        obs, hidden, starts, prev = st.current()
        last_value = policy.step(obs, hidden, starts, self.task_ids, prev if use_prev else None).value
        st.compute_returns(last_value, self.gamma, gae_lambda)
        return episodes, {k: v / st.num_steps for k, v in sums.items()}
