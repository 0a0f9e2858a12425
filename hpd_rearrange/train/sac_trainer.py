"""The SAC training loop (`algo: sac`): state-mode continuous control, plain SAC, SPD's residual
form (Eq. 5–8) or the Tab. II baselines, from a SAC prior checkpoint.

The SAC policy is feed-forward, so it sees the flat concatenation of the state vectors
(including the task one-hot: there are no teachers to hide it from). One process only —
DD-PPO-style multi-process training is the recurrent-PPO path.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import torch

from ..algos.rollout import EpisodeRecord, check_finite
from ..algos.sac import SAC, ReplayBuffer, SquashedGaussianActor
from ..config import to_dict
from ..contract import TASK_NAMES
from ..io_utils import atomic_write_text
from . import distributed as dist_utils
from .checkpoint import (
    CheckpointError,
    check_architecture,
    load_checkpoint,
    load_weights,
    rng_state,
    save_checkpoint,
    set_rng_state,
    to_device,
)
from .config import TrainConfig
from .logger import TrainLogger
from .trainer import build_env, check_env, checkpoint_dir, seed_everything


class SACTrainer:
    def __init__(self, cfg: TrainConfig, resume: str | None = None):
        self.cfg = cfg
        self.info = dist_utils.init_distributed(cfg.device)
        if self.info.enabled:
            raise ValueError("algo=sac trains in one process; multi-process (torchrun) training is for algo=ppo")
        if cfg.torch_threads:
            torch.set_num_threads(cfg.torch_threads)
        self.device = self.info.device
        self.env = build_env(cfg, cfg.env)
        check_env(self.env)
        space = self.env.single_observation_space
        images = [k for k, s in space.spaces.items() if len(s.shape) != 1]
        if images:
            raise ValueError(f"algo=sac needs env.obs_mode=state; the observation has images {images}")
        self.obs_keys = sorted(space.spaces)
        obs_dim = sum(int(space[k].shape[0]) for k in self.obs_keys)
        self.action_dim = int(self.env.single_action_space.shape[0])
        torch.manual_seed(cfg.seed)
        prior = None
        if cfg.finetune.active:
            pck = load_checkpoint(cfg.finetune.prior)
            if pck.get("algo") != "sac":
                raise CheckpointError(f"{cfg.finetune.prior}: algo {pck.get('algo')!r} checkpoint, a SAC prior is needed")
            check_architecture(cfg.finetune.prior, pck["architecture"], self.signature(obs_dim))
            prior = SquashedGaussianActor(obs_dim, self.action_dim, cfg.sac.hidden, cfg.sac.min_log_std,
                                          cfg.sac.max_log_std)
            load_weights(cfg.finetune.prior, prior, pck["agent"]["actor"])
        self.agent = SAC(obs_dim, self.action_dim, cfg.sac, cfg.finetune, prior, self.device)
        self.buffer = ReplayBuffer(cfg.sac.buffer_size, obs_dim, self.action_dim, self.device, seed=cfg.seed)
        n = self.env.num_envs
        self.total_vsteps = max(1, math.ceil(cfg.total_steps / n))
        self.total_logs = max(1, math.ceil(self.total_vsteps / cfg.sac.log_interval))
        self.random_actions = torch.Generator().manual_seed(cfg.seed + 1)
        active = sorted(set(self.env.task_index.tolist()))
        self.logger = TrainLogger(cfg.log, TASK_NAMES, active, self.total_vsteps * n)
        self.vstep = 0
        self.update = 0
        self.step = 0
        if resume:
            self._restore(resume, obs_dim)
        else:
            seed_everything(cfg.seed * 7919 + 1)
            self.obs = self._vec(self.env.reset(seed=cfg.env.seed))

    def signature(self, obs_dim: int) -> dict:
        return {"algo": "sac", "obs_keys": self.obs_keys, "obs_dim": obs_dim, "action_dim": self.action_dim,
                "hidden": list(self.cfg.sac.hidden), "log_std": [self.cfg.sac.min_log_std, self.cfg.sac.max_log_std]}

    def _vec(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        check_finite(obs, "observation")
        return torch.cat([obs[k].to(self.device, torch.float32) for k in self.obs_keys], dim=-1)

    # ------------------------------------------------------------------ checkpoints
    def save(self, path: Path) -> None:
        save_checkpoint(path, {
            "algo": "sac", "architecture": self.signature(self.agent.obs_dim), "agent": self.agent.state_dict(),
            "buffer": self.buffer.state_dict() if self.cfg.sac.checkpoint_buffer else None,
            "step": self.step, "vstep": self.vstep, "update": self.update, "obs": self.obs,
            "env": self.env.state_dict() if hasattr(self.env, "state_dict") else None,
            "rng": rng_state(), "random_actions": self.random_actions.get_state(),
            "config": to_dict(self.cfg), "logger": self.logger.state_dict()})

    def _restore(self, path: str, obs_dim: int) -> None:
        ckpt = load_checkpoint(path)
        if ckpt.get("algo") != "sac":
            raise CheckpointError(f"{path}: algo {ckpt.get('algo')!r} checkpoint cannot resume a SAC run")
        check_architecture(path, ckpt["architecture"], self.signature(obs_dim))
        self.agent.load_state_dict(to_device(ckpt["agent"], self.device))
        if ckpt["buffer"] is not None:
            self.buffer.load_state_dict(ckpt["buffer"])
        self.step, self.vstep, self.update = ckpt["step"], ckpt["vstep"], ckpt["update"]
        self.logger.load_state_dict(ckpt["logger"])
        if ckpt["env"] is not None and hasattr(self.env, "load_state_dict"):
            self.env.load_state_dict(ckpt["env"])
            self.obs = ckpt["obs"].to(self.device)
        else:
            self.obs = self._vec(self.env.reset(seed=self.cfg.env.seed + self.vstep))
        self.random_actions.set_state(ckpt["random_actions"])
        set_rng_state(ckpt["rng"])

    # ------------------------------------------------------------------ the loop
    def run(self) -> dict:
        cfg, sac, env = self.cfg, self.cfg.sac, self.env
        n = env.num_envs
        ckpt_dir = checkpoint_dir(cfg)
        self.logger.start(self.step)
        session_start, session_steps = time.perf_counter(), 0
        episodes: list[EpisodeRecord] = []
        sums: dict[str, float] = {}
        count = 0
        t0 = time.perf_counter()
        try:
            while self.vstep < self.total_vsteps:
                if self.step < sac.learning_starts:
                    action = torch.rand(n, self.action_dim, generator=self.random_actions).to(self.device) * 2 - 1
                else:
                    with torch.no_grad():
                        action, _, _ = self.agent.actor.sample(self.obs)
                next_obs, reward, terminated, truncated, info = env.step(action)
                reward = reward.to(self.device, torch.float32)
                check_finite({"reward": reward}, "env output")
                done = (terminated | truncated).to(self.device)
                nxt = self._vec(next_obs)
                real_next = nxt
                if bool(done.any()):
                    final = self._vec(info["final_obs"])
                    real_next = torch.where(done.unsqueeze(1), final, nxt)
                    ret, length, succ = (info["episode_return"].cpu(), info["episode_length"].cpu(),
                                         info["episode_success"].cpu())
                    for i in torch.nonzero(done).flatten().tolist():
                        episodes.append(EpisodeRecord(int(env.task_index[i]), float(ret[i]), int(length[i]),
                                                      bool(succ[i])))
                self.buffer.add(obs=self.obs, action=action, reward=reward,
                                prior_reward=info["prior_reward"].to(self.device, torch.float32),
                                next_obs=real_next, terminal=terminated.to(self.device).float())
                self.obs = nxt
                self.vstep += 1
                self.step += n
                session_steps += n
                if self.step >= sac.learning_starts and self.buffer.size >= sac.batch_size:
                    for _ in range(sac.updates_per_step):
                        for k, v in self.agent.update(self.buffer.sample(sac.batch_size)).items():
                            sums[k] = sums.get(k, 0.0) + v
                        count += 1
                if self.vstep % sac.log_interval == 0 or self.vstep == self.total_vsteps:
                    self.update += 1
                    sps = n * sac.log_interval / max(1e-9, time.perf_counter() - t0)
                    self.logger.log_update(self.step, self.update, episodes,
                                           {k: v / count for k, v in sums.items()} if count else {}, sps)
                    episodes, sums, count, t0 = [], {}, 0, time.perf_counter()
                    last = self.vstep == self.total_vsteps
                    if last or (cfg.log.checkpoint_every and self.update % cfg.log.checkpoint_every == 0):
                        self.save(ckpt_dir / "last.pt")
                        self.logger.write_artifacts()
        finally:
            self.logger.close()
            env.close()
        elapsed = time.perf_counter() - session_start
        summary = {"steps": self.step, "updates": self.update, "steps_per_s": session_steps / max(1e-9, elapsed),
                   "success": self.logger.recent_success(), "checkpoint": str(ckpt_dir / "last.pt"),
                   "run_dir": cfg.log.run_dir, "rank": 0}
        atomic_write_text(Path(cfg.log.run_dir) / "summary.json", json.dumps(summary, indent=1))
        return summary
