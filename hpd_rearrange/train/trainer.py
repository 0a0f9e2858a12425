"""The training loop of `python -m hpd_rearrange.train` for recurrent PPO (+SSD, +SPD/baselines).

One update = one rollout of `ppo.rollout_steps` steps in every env of every rank, then the
PPO/SSD update (Algorithm 1 lines 7–12). Checkpoints every `log.checkpoint_every` updates and
at the end; `resume=PATH` restores model, optimiser, scheduler, RNGs, env state (when the env
can save it), rollout carry, counters and logs, so the next update is the one the interrupted
run would have made.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import random
import sys
import time
from pathlib import Path

import numpy as np
import torch

from ..algos import RecurrentPPO, RolloutCollector, RolloutStorage
from ..config import to_dict
from ..contract import SUBSKILLS, TASK_NAMES
from ..envs.config import EnvConfig
from ..io_utils import atomic_write_bytes, atomic_write_text
from ..policy import RecurrentActorCritic
from ..toy_envs import make_toy_env
from . import distributed as dist_utils
from .checkpoint import (
    CheckpointError,
    check_architecture,
    load_checkpoint,
    load_weights,
    rng_state,
    save_checkpoint,
    set_rng_state,
    to_cpu,
    to_device,
)
from .config import TrainConfig
from .logger import TrainLogger

ENV_SEED_STRIDE = 1000  # rank r's envs are seeded env.seed + r·1000


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


class EnvUnavailableError(RuntimeError):
    """env_kind=maniskill but the simulator's vector env cannot be imported."""


def build_env(cfg: TrainConfig, env_cfg: EnvConfig):
    """The vector env: the simulator's (imported here, lazily) or a toy one."""
    if cfg.env_kind == "toy":
        return make_toy_env(env_cfg, cfg.toy_env)
    try:
        from ..envs import make_vector_env
    except ImportError as e:
        raise EnvUnavailableError("env_kind=maniskill needs hpd_rearrange.envs.make_vector_env, which could not be "
                           f"imported ({e}); env_kind=toy trains on the pure-torch toy envs instead") from e
    return make_vector_env(env_cfg)


def check_env(env) -> None:
    if tuple(env.task_names) != TASK_NAMES:
        raise ValueError(f"env.task_names {tuple(env.task_names)} differ from {TASK_NAMES}")
    shape = tuple(env.single_action_space.shape)
    if len(shape) != 1:
        raise ValueError(f"env.single_action_space: expected a 1-D Box, got shape {shape}")


def checkpoint_dir(cfg: TrainConfig) -> Path:
    return Path(cfg.log.run_dir) / "checkpoints"


def weight_digest(module: torch.nn.Module) -> str:
    h = hashlib.sha256()
    for name, tensor in module.state_dict().items():
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def reinit_value_head(policy: RecurrentActorCritic) -> None:
    torch.nn.init.orthogonal_(policy.value_head.weight, gain=1.0)
    torch.nn.init.zeros_(policy.value_head.bias)


def load_prior(cfg: TrainConfig, policy: RecurrentActorCritic) -> dict:
    """The prior checkpoint's weights, checked against this run's architecture."""
    path = cfg.finetune.prior
    ckpt = load_checkpoint(path)
    if ckpt.get("algo") != "ppo":
        raise CheckpointError(f"{path}: algo {ckpt.get('algo')!r} checkpoint, a PPO policy prior is needed")
    check_architecture(path, ckpt["architecture"], policy.signature())
    return ckpt["model"]


class PPOTrainer:
    def __init__(self, cfg: TrainConfig, resume: str | None = None):
        self.cfg = cfg
        self.info = dist_utils.init_distributed(cfg.device)
        info = self.info
        threads = cfg.torch_threads
        if threads == 0 and info.enabled and info.device.type == "cpu":
            threads = max(1, (torch.get_num_threads()) // info.world_size)
        if threads:
            torch.set_num_threads(threads)
        self.device = info.device
        self.env_cfg = dataclasses.replace(cfg.env, seed=cfg.env.seed + ENV_SEED_STRIDE * info.rank)
        self.env = build_env(cfg, self.env_cfg)
        check_env(self.env)
        env = self.env
        task_ids = env.task_index.to(self.device)
        torch.manual_seed(cfg.seed)  # the same initial weights on every rank (and broadcast below)
        self.policy = RecurrentActorCritic(cfg.policy, env.single_observation_space,
                                           env.single_action_space.shape[0], len(TASK_NAMES)).to(self.device)
        ckpt = load_checkpoint(resume) if resume else None
        if ckpt is not None:
            if ckpt.get("algo") != "ppo":
                raise CheckpointError(f"{resume}: algo {ckpt.get('algo')!r} checkpoint cannot resume a PPO run")
            check_architecture(resume, ckpt["architecture"], self.policy.signature())
        self.prior = None
        if cfg.finetune.active:
            prior_state = ckpt["prior_model"] if ckpt is not None else load_prior(cfg, self.policy)
            load_weights(cfg.finetune.prior, self.policy, prior_state)
            self.prior = copy.deepcopy(self.policy).requires_grad_(False)
            if cfg.finetune.reinit_value and ckpt is None:
                reinit_value_head(self.policy)
        dist_utils.broadcast_module(self.policy, info)
        n_per_rank = env.num_envs * cfg.ppo.rollout_steps
        self.steps_per_update = n_per_rank * info.world_size
        self.total_updates = max(1, math.ceil(cfg.total_steps / self.steps_per_update))
        self.storage = RolloutStorage(cfg.ppo.rollout_steps, env.num_envs, env.single_observation_space,
                                      (cfg.policy.num_layers, cfg.policy.hidden_size), self.policy.action_dim,
                                      len(SUBSKILLS), task_ids, self.device,
                                      store_prior_dist=cfg.finetune.method == "rl_kl")
        self.ppo = RecurrentPPO(self.policy, cfg.ppo, cfg.ssd, cfg.finetune, self.total_updates,
                                dist_utils.make_grad_reducer(info), seed=cfg.seed + info.rank)
        self.collector = RolloutCollector(env, self.policy, self.storage, cfg.ppo.gammas(task_ids), self.prior,
                                          cfg.finetune)
        active = sorted(set(env.task_index.tolist()))
        all_active = sorted({t for ts in dist_utils.all_gather_objects(active, info) for t in ts})
        self.logger = TrainLogger(cfg.log, TASK_NAMES, all_active, self.total_updates * self.steps_per_update,
                                  enabled=info.is_main)
        self.update = 0
        self.step = 0
        if ckpt is not None:
            self._restore(ckpt, resume)
        else:
            seed_everything(cfg.seed * 7919 + info.rank + 1)
            self.collector.start(seed=self.env_cfg.seed)

    # ------------------------------------------------------------------ checkpoints
    def _rank_state(self) -> dict:
        env_state = self.env.state_dict() if hasattr(self.env, "state_dict") else None
        return to_cpu({"rng": rng_state(), "env": env_state, "carry": self.collector.carry_state()})

    def save(self, path: Path) -> None:
        rank_states = dist_utils.all_gather_objects(self._rank_state(), self.info)
        if self.info.is_main:
            save_checkpoint(path, {
                "algo": "ppo", "architecture": self.policy.signature(), "model": self.policy.state_dict(),
                "prior_model": None if self.prior is None else self.prior.state_dict(),
                "learner": self.ppo.state_dict(), "step": self.step, "update": self.update,
                "world_size": self.info.world_size, "rank_states": rank_states, "config": to_dict(self.cfg),
                "logger": self.logger.state_dict()})
        dist_utils.barrier(self.info)

    def _restore(self, ckpt: dict, path: str) -> None:
        load_weights(path, self.policy, ckpt["model"])
        self.ppo.load_state_dict(ckpt["learner"])
        self.step, self.update = ckpt["step"], ckpt["update"]
        self.logger.load_state_dict(ckpt["logger"])
        if ckpt["world_size"] != self.info.world_size:
            raise CheckpointError(f"{path}: saved by {ckpt['world_size']} ranks, resumed with {self.info.world_size}; "
                                  "an exact resume needs the same number of ranks")
        state = ckpt["rank_states"][self.info.rank]
        if state["env"] is not None and hasattr(self.env, "load_state_dict"):
            self.env.load_state_dict(state["env"])
            self.collector.load_carry_state(to_device(state["carry"], self.device))
        else:
            # The env cannot restore its state: start fresh episodes (seeded by the update count).
            if self.info.is_main:
                print(f"resume: the environment cannot restore its state; episodes restart at update {self.update}",
                      file=sys.stderr)
            self.collector.start(seed=self.env_cfg.seed + self.update)
        set_rng_state(state["rng"])

    # ------------------------------------------------------------------ the loop
    def run(self) -> dict:
        cfg, info = self.cfg, self.info
        ckpt_dir = checkpoint_dir(cfg)
        self.logger.start(self.step)
        session_start, session_steps = time.perf_counter(), 0
        try:
            while self.update < self.total_updates:
                t0 = time.perf_counter()
                episodes, rollout_stats = self.collector.collect(cfg.ppo.gae_lambda)
                metrics = self.ppo.update(self.storage)
                metrics.update(rollout_stats)
                self.update += 1
                self.step += self.steps_per_update
                session_steps += self.steps_per_update
                sps = self.steps_per_update / max(1e-9, time.perf_counter() - t0)
                all_eps = [e for eps in dist_utils.all_gather_objects(episodes, info) for e in eps]
                self.logger.log_update(self.step, self.update, all_eps, metrics, sps)
                last = self.update == self.total_updates
                if last or (cfg.log.checkpoint_every and self.update % cfg.log.checkpoint_every == 0):
                    self.save(ckpt_dir / "last.pt")
                    if cfg.log.keep_all_checkpoints and info.is_main:
                        self.save_copy(ckpt_dir / "last.pt", ckpt_dir / f"update_{self.update:06d}.pt")
                    self.logger.write_artifacts()
        finally:
            self.logger.close()
            self.env.close()
        elapsed = time.perf_counter() - session_start
        # Every rank's weight digest: under DD-PPO they must all be the same.
        digests = dist_utils.all_gather_objects(weight_digest(self.policy), info)
        summary = {"steps": self.step, "updates": self.update, "steps_per_s": session_steps / max(1e-9, elapsed),
                   "success": self.logger.recent_success(), "checkpoint": str(ckpt_dir / "last.pt"),
                   "run_dir": cfg.log.run_dir, "rank": info.rank, "world_size": info.world_size,
                   "weight_digests": digests}
        if info.is_main:
            atomic_write_text(Path(cfg.log.run_dir) / "summary.json", json.dumps(summary, indent=1))
        dist_utils.shutdown(info)
        return summary

    @staticmethod
    def save_copy(src: Path, dst: Path) -> None:
        atomic_write_bytes(dst, src.read_bytes())
