"""Rollout storage for recurrent PPO: T steps of N envs, and the sequence minibatches over it.

Index t of the per-step buffers holds what the policy saw at step t: observation obs[t], whether
it starts an episode, the recurrent state *before* consuming it, the previous action. Index T
(one past the rollout) is the carry into the next rollout. Minibatches are sets of sequences
(env column, start time) of `seq_len` steps with their stored recurrent state at the start; the
episode boundaries inside a sequence reset the state in the policy's unroll.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import torch


@dataclass
class Minibatch:
    """Time-major (L, B, ...) sequences; B rows, each one env column's chunk."""

    obs: dict[str, torch.Tensor]
    hidden: tuple[torch.Tensor, torch.Tensor]  # (layers, B, H) each
    episode_starts: torch.Tensor  # (L, B) bool
    prev_actions: torch.Tensor  # (L, B, A)
    task_ids: torch.Tensor  # (B,)
    actions: torch.Tensor  # (L, B, A)
    old_log_probs: torch.Tensor  # (L, B)
    old_values: torch.Tensor  # (L, B)
    advantages: torch.Tensor  # (L, B)
    returns: torch.Tensor  # (L, B)
    relevance: torch.Tensor  # (L, B, S)
    prior_mean: torch.Tensor | None  # (L, B, A)
    prior_log_std: torch.Tensor | None


class RolloutStorage:
    def __init__(self, num_steps: int, num_envs: int, obs_space: gym.spaces.Dict, hidden_shape: tuple[int, int],
                 action_dim: int, num_subskills: int, task_ids: torch.Tensor, device: torch.device | str = "cpu",
                 store_prior_dist: bool = False):
        self.num_steps, self.num_envs = num_steps, num_envs
        self.device = torch.device(device)
        t1 = num_steps + 1
        z = lambda *s, dtype=torch.float32: torch.zeros(*s, dtype=dtype, device=self.device)  # noqa: E731
        self.obs = {k: z(t1, num_envs, *sp.shape) for k, sp in obs_space.spaces.items()}
        self.episode_starts = z(t1, num_envs, dtype=torch.bool)
        layers, hsize = hidden_shape
        self.hidden_h = z(t1, num_envs, layers, hsize)
        self.hidden_c = z(t1, num_envs, layers, hsize)
        self.prev_actions = z(t1, num_envs, action_dim)
        self.actions = z(num_steps, num_envs, action_dim)
        self.log_probs = z(num_steps, num_envs)
        self.values = z(t1, num_envs)
        self.rewards = z(num_steps, num_envs)
        self.dones = z(num_steps, num_envs, dtype=torch.bool)
        self.relevance = z(t1, num_envs, num_subskills)  # stage oracle w(s_t) of obs[t]
        self.advantages = z(num_steps, num_envs)
        self.returns = z(num_steps, num_envs)
        self.prior_mean = z(num_steps, num_envs, action_dim) if store_prior_dist else None
        self.prior_log_std = z(num_steps, num_envs, action_dim) if store_prior_dist else None
        self.task_ids = task_ids.to(self.device)
        self.step = 0

    # ------------------------------------------------------------------ writing
    def set_first(self, obs: dict[str, torch.Tensor], hidden, episode_start: torch.Tensor,
                  prev_action: torch.Tensor, relevance: torch.Tensor | None = None) -> None:
        """Put the carry (what the policy sees next) at index 0 (relevance unknown: zeros)."""
        for k, v in obs.items():
            self.obs[k][0].copy_(v)
        self.hidden_h[0].copy_(hidden[0].transpose(0, 1))
        self.hidden_c[0].copy_(hidden[1].transpose(0, 1))
        self.episode_starts[0].copy_(episode_start)
        self.prev_actions[0].copy_(prev_action)
        if relevance is None:
            self.relevance[0].zero_()
        else:
            self.relevance[0].copy_(relevance)
        self.step = 0

    def current(self) -> tuple[dict[str, torch.Tensor], tuple[torch.Tensor, torch.Tensor], torch.Tensor, torch.Tensor]:
        t = self.step
        hidden = (self.hidden_h[t].transpose(0, 1).contiguous(), self.hidden_c[t].transpose(0, 1).contiguous())
        return {k: v[t] for k, v in self.obs.items()}, hidden, self.episode_starts[t], self.prev_actions[t]

    def insert(self, *, action, log_prob, value, reward, done, next_relevance, next_obs, next_hidden,
               prior_mean=None, prior_log_std=None) -> None:
        """Step t's outcome; `next_relevance` is the stage oracle of next_obs (zeros where unknown)."""
        t = self.step
        self.actions[t].copy_(action)
        self.log_probs[t].copy_(log_prob)
        self.values[t].copy_(value)
        self.rewards[t].copy_(reward)
        self.dones[t].copy_(done)
        if self.prior_mean is not None:
            self.prior_mean[t].copy_(prior_mean)
            self.prior_log_std[t].copy_(prior_log_std)
        for k, v in next_obs.items():
            self.obs[k][t + 1].copy_(v)
        self.hidden_h[t + 1].copy_(next_hidden[0].transpose(0, 1))
        self.hidden_c[t + 1].copy_(next_hidden[1].transpose(0, 1))
        self.episode_starts[t + 1].copy_(done)
        self.relevance[t + 1].copy_(next_relevance)
        # The previous action as executed (clipped to the action box), zero at an episode start.
        self.prev_actions[t + 1].copy_(action.clamp(-1.0, 1.0) * (~done).unsqueeze(-1).to(action.dtype))
        self.step = t + 1

    def carry(self) -> dict:
        """What the next rollout starts from (saved in checkpoints for an exact resume)."""
        t = self.num_steps
        return {"obs": {k: v[t].clone() for k, v in self.obs.items()},
                "hidden": (self.hidden_h[t].transpose(0, 1).clone(), self.hidden_c[t].transpose(0, 1).clone()),
                "episode_start": self.episode_starts[t].clone(), "prev_action": self.prev_actions[t].clone(),
                "relevance": self.relevance[t].clone()}

    # ------------------------------------------------------------------ returns
    def compute_returns(self, last_value: torch.Tensor, gamma: torch.Tensor, gae_lambda: float) -> None:
        """GAE(γ, λ) with a per-env γ; an episode end at t cuts the bootstrap from t+1.

        Time-limit truncations are already bootstrapped inside `rewards` (reward + γ·V(final obs)),
        so every episode end is treated as terminal here.
        """
        self.values[self.num_steps].copy_(last_value)
        gae = torch.zeros(self.num_envs, device=self.device)
        for t in reversed(range(self.num_steps)):
            nonterminal = (~self.dones[t]).float()
            delta = self.rewards[t] + gamma * self.values[t + 1] * nonterminal - self.values[t]
            gae = delta + gamma * gae_lambda * nonterminal * gae
            self.advantages[t] = gae
        self.returns.copy_(self.advantages + self.values[: self.num_steps])

    # ------------------------------------------------------------------ reading
    def minibatches(self, num_minibatches: int, seq_len: int, advantages: torch.Tensor,
                    generator: torch.Generator | None = None):
        """Yield `num_minibatches` Minibatches of whole sequences, each task spread evenly.

        The sequences (env column, chunk) of each task are shuffled and dealt round-robin, so
        every minibatch holds each task's samples in proportion and the per-task loss mean
        sees every task wherever the env counts allow it.
        """
        seq_len = seq_len or self.num_steps
        if self.num_steps % seq_len:
            raise ValueError(f"ppo.seq_len {seq_len} must divide ppo.rollout_steps {self.num_steps}")
        chunks = self.num_steps // seq_len
        cols = torch.arange(self.num_envs).repeat_interleave(chunks)
        starts = torch.arange(chunks).repeat(self.num_envs) * seq_len
        tasks = self.task_ids.cpu()[cols]
        total = cols.numel()
        if num_minibatches > total:
            raise ValueError(f"ppo.num_minibatches {num_minibatches} exceeds the {total} sequences per rollout")
        buckets: list[list[int]] = [[] for _ in range(num_minibatches)]
        slot = 0
        for task in torch.unique(tasks).tolist():
            members = torch.nonzero(tasks == task).flatten()
            members = members[torch.randperm(members.numel(), generator=generator)]
            for m in members.tolist():
                buckets[slot % num_minibatches].append(m)
                slot += 1
        for bucket in buckets:
            if bucket:
                idx = torch.tensor(bucket)
                yield self._gather(cols[idx], starts[idx], seq_len, advantages)

    def _gather(self, cols: torch.Tensor, starts: torch.Tensor, seq_len: int, advantages: torch.Tensor) -> Minibatch:
        cols, starts = cols.to(self.device), starts.to(self.device)
        time = starts.unsqueeze(0) + torch.arange(seq_len, device=self.device).unsqueeze(1)  # (L, B)
        col = cols.unsqueeze(0).expand_as(time)
        pick = lambda x: x[time, col]  # noqa: E731
        hidden = (self.hidden_h[starts, cols].transpose(0, 1).contiguous(),
                  self.hidden_c[starts, cols].transpose(0, 1).contiguous())
        return Minibatch(
            obs={k: pick(v) for k, v in self.obs.items()}, hidden=hidden,
            episode_starts=pick(self.episode_starts), prev_actions=pick(self.prev_actions),
            task_ids=self.task_ids[cols], actions=pick(self.actions), old_log_probs=pick(self.log_probs),
            old_values=pick(self.values), advantages=pick(advantages), returns=pick(self.returns),
            relevance=pick(self.relevance),
            prior_mean=None if self.prior_mean is None else pick(self.prior_mean),
            prior_log_std=None if self.prior_log_std is None else pick(self.prior_log_std))
