"""The task-conditioned recurrent actor-critic π_φ(a | o, T) of the paper (section V-A).

    obs ─ encoder (task-independent) ─┐
    task id ─ encoding ───────────────┼─ 2-layer LSTM ─┬─ actor: mean, log-std (diagonal Gaussian)
    [previous action ─ embedding] ────┘  task id ──────┴─ critic: one value per task

The task id enters the LSTM and again the heads. SSD's teachers are this same network under
another task id, on the same observations and from the same stored recurrent state:
`evaluate_under_tasks` runs all of them as one batched LSTM unroll over (teacher task × env)
rows, reusing the one encoding of the observations.

Shapes: a hidden state is a pair (h, c), each (num_layers, B, hidden_size). Sequences are
time-major (T, B, ...). `episode_starts[t]` marks rows whose observation at t begins an
episode; their recurrent state (and previous action) is zeroed before step t.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import torch
from torch import nn

from .config import PolicyConfig
from .encoders import ObsLayout, build_encoder

Hidden = tuple[torch.Tensor, torch.Tensor]


@dataclass
class PolicyOutput:
    mean: torch.Tensor  # (..., A)
    log_std: torch.Tensor  # (..., A)
    value: torch.Tensor  # (...)
    hidden: Hidden | None = None
    features: torch.Tensor | None = None  # encoder output, (T, B, F) for sequences


def _orthogonal(layer: nn.Linear, gain: float) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain=gain)
    nn.init.zeros_(layer.bias)
    return layer


class RecurrentActorCritic(nn.Module):
    def __init__(self, cfg: PolicyConfig, obs_space: gym.spaces.Dict, action_dim: int, num_tasks: int):
        super().__init__()
        self.cfg = cfg
        self.layout = ObsLayout.from_space(obs_space)
        self.action_dim = action_dim
        self.num_tasks = num_tasks
        self.encoder = build_encoder(cfg, self.layout)
        if cfg.task_encoding == "embedding":
            self.task_embed = nn.Embedding(num_tasks, cfg.task_embed_dim)
            task_dim = cfg.task_embed_dim
        else:
            self.register_buffer("task_eye", torch.eye(num_tasks), persistent=False)
            task_dim = num_tasks
        self.task_dim = task_dim
        core_in = self.encoder.out_dim + task_dim
        if cfg.prev_action:
            self.prev_action_embed = nn.Sequential(nn.Linear(action_dim, cfg.prev_action_dim), nn.ReLU())
            core_in += cfg.prev_action_dim
        self.lstm = nn.LSTM(core_in, cfg.hidden_size, num_layers=cfg.num_layers)
        for name, p in self.lstm.named_parameters():
            if "weight" in name:
                nn.init.orthogonal_(p)
            else:
                nn.init.zeros_(p)
        head_in = cfg.hidden_size + task_dim
        # Small initial mean (gain 0.01) so the first policy is close to the log-std's noise.
        self.mean_head = _orthogonal(nn.Linear(head_in, action_dim), 0.01)
        log_std0 = torch.tensor(cfg.log_std_vector(action_dim))
        if cfg.std == "state":
            self.log_std_head = _orthogonal(nn.Linear(head_in, action_dim), 0.01)
            with torch.no_grad():
                self.log_std_head.bias.copy_(log_std0)
        else:
            self.log_std_param = nn.Parameter(log_std0.expand(num_tasks, action_dim).clone())
        self.value_head = _orthogonal(nn.Linear(head_in, num_tasks if cfg.per_task_value else 1), 1.0)

    # ----------------------------------------------------------------------------- pieces
    def signature(self) -> dict:
        """What must agree for a checkpoint's weights to mean the same thing here."""
        from ..config import to_dict

        policy = {k: v for k, v in to_dict(self.cfg).items() if k not in PolicyConfig.INIT_ONLY}
        return {"policy": policy, "obs": self.layout.signature(),
                "action_dim": self.action_dim, "num_tasks": self.num_tasks}

    def initial_state(self, batch: int, device: torch.device | str | None = None) -> Hidden:
        shape = (self.cfg.num_layers, batch, self.cfg.hidden_size)
        return torch.zeros(shape, device=device), torch.zeros(shape, device=device)

    @torch.no_grad()
    def update_obs_stats(self, obs: dict[str, torch.Tensor], reduce=None) -> None:
        """Merge a batch of observations (any leading shape) into the state normaliser, if any.
        `reduce` sums a tensor over distributed ranks (see `RunningNorm.update`)."""
        norm = getattr(self.encoder, "state_norm", None)
        if norm is not None:
            norm.update(self.layout.state_vector(obs), reduce)

    def encode_task(self, task_ids: torch.Tensor) -> torch.Tensor:
        if self.cfg.task_encoding == "embedding":
            return self.task_embed(task_ids)
        return self.task_eye[task_ids]

    def encode(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """(B, ...) observations -> (B, F) features; the task id is not used."""
        return self.encoder(obs)

    def unroll(self, feats: torch.Tensor, task_ids: torch.Tensor, hidden: Hidden,
               episode_starts: torch.Tensor, prev_actions: torch.Tensor | None = None
               ) -> tuple[torch.Tensor, Hidden]:
        """Run the LSTM over (T, B, F) features; returns (T, B, hidden_size) and the final state.

        The LSTM runs in segments between the time steps where some row starts an episode
        (one fused nn.LSTM call per segment instead of one per step); at each segment start
        the starting rows' state is zeroed.
        """
        t_len, batch = feats.shape[:2]
        task = self.encode_task(task_ids).unsqueeze(0).expand(t_len, batch, -1)
        parts = [feats, task]
        if self.cfg.prev_action:
            if prev_actions is None:
                raise ValueError("policy.prev_action is on: unroll() needs prev_actions")
            prev = prev_actions * (~episode_starts).unsqueeze(-1).to(prev_actions.dtype)
            parts.append(self.prev_action_embed(prev))
        x = torch.cat(parts, dim=-1)
        starts = episode_starts.bool()
        cuts = (torch.nonzero(starts[1:].any(dim=1)).flatten() + 1).tolist()
        bounds = [0, *cuts, t_len]
        h, c = hidden
        outs = []
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            keep = (~starts[a]).to(h.dtype).view(1, batch, 1)
            h, c = h * keep, c * keep
            out, (h, c) = self.lstm(x[a:b], (h, c))
            outs.append(out)
        return torch.cat(outs, dim=0), (h, c)

    def heads(self, core: torch.Tensor, task_ids: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(..., B, H) core output and (B,) task ids -> mean, log_std (..., B, A), value (..., B)."""
        task = self.encode_task(task_ids).expand(*core.shape[:-1], self.task_dim)
        z = torch.cat([core, task], dim=-1)
        mean = self.mean_head(z)
        if self.cfg.mean_activation == "tanh":
            mean = torch.tanh(mean)
        if self.cfg.std == "state":
            log_std = self.log_std_head(z)
        else:
            log_std = self.log_std_param[task_ids].expand_as(mean)
        log_std = log_std.clamp(self.cfg.min_log_std, self.cfg.max_log_std)
        values = self.value_head(z)
        if self.cfg.per_task_value:
            index = task_ids.view(*([1] * (core.dim() - 2)), -1, 1).expand(*core.shape[:-1], 1)
            value = values.gather(-1, index).squeeze(-1)
        else:
            value = values.squeeze(-1)
        return mean, log_std, value

    # ----------------------------------------------------------------------------- entry points
    def step(self, obs: dict[str, torch.Tensor], hidden: Hidden, episode_start: torch.Tensor,
             task_ids: torch.Tensor, prev_action: torch.Tensor | None = None) -> PolicyOutput:
        """One environment step for B rows: acting during the rollout."""
        feats = self.encode(obs).unsqueeze(0)
        core, hidden = self.unroll(feats, task_ids, hidden, episode_start.view(1, -1),
                                   None if prev_action is None else prev_action.unsqueeze(0))
        mean, log_std, value = self.heads(core[0], task_ids)
        return PolicyOutput(mean, log_std, value, hidden)

    def evaluate(self, obs_seq: dict[str, torch.Tensor], hidden: Hidden, episode_starts: torch.Tensor,
                 task_ids: torch.Tensor, prev_actions: torch.Tensor | None = None) -> PolicyOutput:
        """(T, B, ...) sequences from the stored recurrent state: the PPO update's forward pass."""
        t_len, batch = episode_starts.shape
        flat = {k: v.reshape(t_len * batch, *v.shape[2:]) for k, v in obs_seq.items()}
        feats = self.encode(flat).view(t_len, batch, -1)
        core, hidden = self.unroll(feats, task_ids, hidden, episode_starts, prev_actions)
        mean, log_std, value = self.heads(core, task_ids)
        return PolicyOutput(mean, log_std, value, hidden, feats)

    def evaluate_under_tasks(self, feats: torch.Tensor, hidden: Hidden, episode_starts: torch.Tensor,
                             teacher_tasks: torch.Tensor, prev_actions: torch.Tensor | None = None
                             ) -> tuple[torch.Tensor, torch.Tensor]:
        """The same rows re-evaluated under each of K task ids, in one batched unroll.

        feats (T, B, F) from `evaluate`, the same stored hidden state and episode starts;
        returns mean and log_std of shape (T, K, B, A): row k is π(·|o, T_{teacher_tasks[k]}).
        """
        t_len, batch, f = feats.shape
        k = teacher_tasks.numel()
        rep = lambda x: x.unsqueeze(1).expand(x.shape[0], k, *x.shape[1:]).reshape(x.shape[0], k * x.shape[1], *x.shape[2:])  # noqa: E731
        tasks = teacher_tasks.view(k, 1).expand(k, batch).reshape(k * batch)
        h0 = tuple(rep(s) for s in hidden)
        core, _ = self.unroll(rep(feats), tasks, h0, rep(episode_starts),
                              None if prev_actions is None else rep(prev_actions))
        mean, log_std, _ = self.heads(core, tasks)
        return mean.view(t_len, k, batch, -1), log_std.view(t_len, k, batch, -1)
