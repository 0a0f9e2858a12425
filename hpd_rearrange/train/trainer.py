"""The training loop of `python -m hpd_rearrange.train` for recurrent PPO (+SSD, +SPD/baselines).

One update = one rollout of `ppo.rollout_steps` steps in every env of every rank, then the
PPO/SSD update (Algorithm 1 lines 7–12). Checkpoints every `log.checkpoint_every` updates and
at the end; `resume=PATH` restores model, optimiser, scheduler, RNGs, counters and logs, and —
when the env can save its state (the toy envs) — the env state and the rollout carry, so the
next update is the one the interrupted run would have made. An env that cannot (the simulator's
vector env) starts new episodes instead; the resume note says which of the two happened.

SIGINT / SIGTERM stop the run at an update boundary with a final checkpoint and the summary
(`summary["interrupted"]` names the signal). In one process a signal during the rollout drops
the partial rollout and saves the state from before it; a signal during the update (or under
torchrun, anywhere: the ranks agree at the next boundary) lets the update finish first. A second
signal aborts without a final checkpoint. SIGUSR1 writes `last.pt` at the next update boundary
(all ranks together under torchrun) and the run goes on.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import hashlib
import json
import math
import random
import re
import signal
import sys
import threading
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
    field,
    load_for_resume,
    load_prior,
    load_weights,
    progress,
    rng_state,
    save_ppo_checkpoint,
    set_rng_state,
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
    if cfg.env_kind == "mapmm":
        from ..mapmm.env import MapMMVecEnv

        return MapMMVecEnv(cfg.mapmm)
    try:
        from ..envs import make_vector_env
    except ImportError as e:
        raise EnvUnavailableError("env_kind=maniskill needs hpd_rearrange.envs.make_vector_env, which could not be "
                           f"imported ({e}); env_kind=toy trains on the pure-torch toy envs instead") from e
    from ..episodes.schema import EPISODE_SPLITS

    if env_cfg.workers > 0 and env_cfg.episodes not in EPISODE_SPLITS:
        # Read a user's episode file here once, so that a corrupt one is one SpecError naming it
        # rather than a traceback from every worker process (in-process envs raise it themselves).
        from ..episodes import load_episodes

        load_episodes(env_cfg.episodes)
    return make_vector_env(env_cfg)


def check_env(env, task_names: tuple[str, ...] = TASK_NAMES) -> None:
    if tuple(env.task_names) != task_names:
        raise ValueError(f"env.task_names {tuple(env.task_names)} differ from {task_names}")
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


# Temporary files of `io_utils.atomic_write_bytes`: tempfile.mkstemp(prefix=".NAME.", suffix=".tmp").
_TEMP_FILE = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp$")


def remove_stale_temp_files(run_dir: Path) -> list[Path]:
    """Delete the temp files that a killed atomic write left in the run folder (and its
    checkpoints folder). Called when a run starts, before it writes anything itself."""
    removed = []
    for folder in (run_dir, run_dir / "checkpoints"):
        if folder.is_dir():
            for p in sorted(folder.iterdir()):
                if _TEMP_FILE.match(p.name) and p.is_file():
                    p.unlink(missing_ok=True)
                    removed.append(p)
    if removed:
        print(f"removed {len(removed)} temp file(s) an interrupted write left behind: "
              + ", ".join(str(p) for p in removed), file=sys.stderr)
    return removed


def already_complete_note(path: str, step: int, update: int, total_steps: int) -> str:
    return (f"resume: {path} is at step {step} (update {update}), at or past total_steps={total_steps}: the run is "
            f"already complete at step {step}; nothing to do (pass total_steps=N with N > {step} to train further)")


def resume_note(path: str, step: int, update: int, env_restored: bool, reset_seed: int, world_size: int) -> str:
    """What a resume restores, exactly (printed once per resume)."""
    head = f"resume: {path}: update {update}, step {step}: "
    if env_restored:
        return (head + "weights, optimiser, learning-rate schedule, RNG states, counters, logs, the environment state "
                "and the rollout carry are restored; the run continues exactly as the uninterrupted run would have")
    ranks = f" on rank 0, +{ENV_SEED_STRIDE} per rank" if world_size > 1 else ""
    return (head + "weights, optimiser, learning-rate schedule, RNG states, counters and logs are restored; the "
            f"environment cannot save its state, so every env starts a new episode (reset seed {reset_seed}{ranks}) "
            "from a zero recurrent state, episodes in progress at the checkpoint are dropped, and training goes on "
            "from there, not step for step as the uninterrupted run would have")


class RolloutInterrupted(KeyboardInterrupt):
    """The first SIGINT / SIGTERM arrived during a rollout (which is then dropped)."""


class StopSignals:
    """SIGINT and SIGTERM during a training loop, turned into a stop at an update boundary.

    The first signal sets `requested` (its name). Inside `interruptible()` — the rollout of a
    one-process run — it also raises `RolloutInterrupted` at once; elsewhere the loop sees
    `requested` at its next boundary. With `abort_on_second` (one process) a second signal
    restores the previous handlers and raises KeyboardInterrupt wherever the loop is (an abort:
    no final checkpoint). Under torchrun later signals are ignored: a terminal's Ctrl-C reaches
    every rank and torchrun forwards another SIGINT right after; torchrun kills ranks that linger.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, immediate: bool, abort_on_second: bool):
        self.immediate = immediate
        self.abort_on_second = abort_on_second
        self.requested: str | None = None
        self.checkpoint_requested = False
        self._inside = False
        self._previous: dict = {}

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._previous[s] = signal.signal(s, self._handle)
            self._previous[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, self._handle_checkpoint)
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        self._previous = {}

    def _handle(self, signum, frame) -> None:
        if self.requested is not None:
            if not self.abort_on_second:
                return
            self.__exit__()
            raise KeyboardInterrupt
        self.requested = signal.Signals(signum).name
        if self._inside:
            raise RolloutInterrupted

    def _handle_checkpoint(self, signum, frame) -> None:
        self.checkpoint_requested = True

    def take_checkpoint_request(self) -> bool:
        """Whether a SIGUSR1 came since the last call (and forget it)."""
        asked, self.checkpoint_requested = self.checkpoint_requested, False
        return asked

    @contextlib.contextmanager
    def interruptible(self):
        if not self.immediate:
            yield
            return
        if self.requested is not None:
            raise RolloutInterrupted
        self._inside = True
        try:
            yield
        finally:
            self._inside = False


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
        ckpt = load_for_resume(resume, "ppo") if resume else None
        if ckpt is not None:
            check_architecture(resume, ckpt["architecture"], self.policy.signature())
        self.prior = None
        if cfg.finetune.active:
            prior_state = (field(resume, ckpt, "prior_model") if ckpt is not None
                           else load_prior(cfg.finetune.prior, "ppo", self.policy.signature()))
            load_weights(cfg.finetune.prior, self.policy, prior_state)
            self.prior = copy.deepcopy(self.policy).requires_grad_(False)
            if cfg.finetune.reinit_value and ckpt is None:
                reinit_value_head(self.policy)
        if cfg.init_from and ckpt is None:
            load_weights(cfg.init_from, self.policy, load_prior(cfg.init_from, "ppo", self.policy.signature()))
        dist_utils.broadcast_module(self.policy, info)
        n_per_rank = env.num_envs * cfg.ppo.rollout_steps
        self.steps_per_update = n_per_rank * info.world_size
        self.total_updates = max(1, math.ceil(cfg.total_steps / self.steps_per_update))
        self.storage = RolloutStorage(cfg.ppo.rollout_steps, env.num_envs, env.single_observation_space,
                                      (cfg.policy.num_layers, cfg.policy.hidden_size), self.policy.action_dim,
                                      len(SUBSKILLS), task_ids, self.device,
                                      store_prior_dist=cfg.finetune.method == "rl_kl")
        self.ppo = RecurrentPPO(self.policy, cfg.ppo, cfg.ssd, cfg.finetune, self.total_updates,
                                dist_utils.make_grad_reducer(info), seed=cfg.seed + info.rank,
                                stat_reducer=dist_utils.make_sum_reducer(info))
        self.collector = RolloutCollector(env, self.policy, self.storage, cfg.ppo.gammas(task_ids), self.prior,
                                          cfg.finetune, scale_rewards=cfg.ppo.scale_rewards)
        active = sorted(set(env.task_index.tolist()))
        all_active = sorted({t for ts in dist_utils.all_gather_objects(active, info) for t in ts})
        self.logger = TrainLogger(cfg.log, TASK_NAMES, all_active, self.total_updates * self.steps_per_update,
                                  enabled=info.is_main)
        self.update = 0
        self.step = 0
        self.resumed_from = resume
        if ckpt is not None:
            self._restore(ckpt, resume)
        else:
            seed_everything(cfg.seed * 7919 + info.rank + 1)
            self.collector.start(seed=self.env_cfg.seed)

    # ------------------------------------------------------------------ checkpoints
    def _carry(self) -> dict:
        """What the next rollout starts from: storage index 0 before the first rollout of a
        session, index T after a rollout (`RolloutStorage.current()` is the one in use)."""
        st = self.storage
        obs, hidden, starts, prev = st.current()
        prior = self.collector.prior_hidden
        return {"storage": {"obs": {k: v.clone() for k, v in obs.items()}, "hidden": tuple(h.clone() for h in hidden),
                            "episode_start": starts.clone(), "prev_action": prev.clone(),
                            "relevance": st.relevance[st.step].clone()},
                "prior_hidden": None if prior is None else tuple(h.clone() for h in prior)}

    def _rank_state(self) -> dict:
        env_state = self.env.state_dict() if hasattr(self.env, "state_dict") else None
        return {"rng": rng_state(), "env": env_state, "carry": self._carry(),
                "reward_scaler": self.collector.scaler.state_dict()}

    def save(self, path: Path, rank_state: dict | None = None) -> None:
        """Checkpoint now; `rank_state` (one process only): the per-rank state taken at the last
        update boundary, when the env and RNGs have moved on since (an interrupted rollout)."""
        rank_states = dist_utils.all_gather_objects(self._rank_state() if rank_state is None else rank_state,
                                                    self.info)
        if self.info.is_main:
            save_ppo_checkpoint(
                path, architecture=self.policy.signature(), model=self.policy.state_dict(),
                prior_model=None if self.prior is None else self.prior.state_dict(), learner=self.ppo.state_dict(),
                step=self.step, update=self.update, world_size=self.info.world_size, rank_states=rank_states,
                config=to_dict(self.cfg), logger=self.logger.state_dict())
        dist_utils.barrier(self.info)

    def _restore(self, ckpt: dict, path: str) -> None:
        load_weights(path, self.policy, ckpt["model"])
        self.ppo.load_state_dict(ckpt["learner"])
        self.step, self.update = progress(path, ckpt)
        self.logger.load_state_dict(ckpt["logger"])
        if ckpt["world_size"] != self.info.world_size:
            raise CheckpointError(f"{path}: saved by {ckpt['world_size']} ranks, resumed with {self.info.world_size}; "
                                  "an exact resume needs the same number of ranks")
        state = ckpt["rank_states"][self.info.rank]
        restored = state["env"] is not None and hasattr(self.env, "load_state_dict")
        if restored:
            self.env.load_state_dict(state["env"])
            self.collector.load_carry_state(to_device(state["carry"], self.device))
        else:
            self.collector.start(seed=self.env_cfg.seed + self.update)
        self.collector.scaler.load_state_dict(to_device(state["reward_scaler"], self.device))
        if not restored:  # the episodes restart: their running returns too
            self.collector.scaler.ret.zero_()
        set_rng_state(state["rng"])
        if self.info.is_main and self.update < self.total_updates:
            print(resume_note(path, self.step, self.update, restored, self.env_cfg.seed + self.update,
                              self.info.world_size), file=sys.stderr)

    # ------------------------------------------------------------------ the loop
    def _summary(self, session_steps: int, elapsed: float, interrupted: str | None, **extra) -> dict:
        cfg, info = self.cfg, self.info
        # Every rank's weight digest: under DD-PPO they must all be the same.
        digests = dist_utils.all_gather_objects(weight_digest(self.policy), info)
        return {"steps": self.step, "updates": self.update, "steps_per_s": session_steps / max(1e-9, elapsed),
                "success": self.logger.recent_success(), "checkpoint": str(checkpoint_dir(cfg) / "last.pt"),
                "run_dir": cfg.log.run_dir, "rank": info.rank, "world_size": info.world_size,
                "weight_digests": digests, "interrupted": interrupted, **extra}

    def _signals(self, stop: StopSignals) -> tuple[str | None, bool]:
        """(the signal that asks this run to stop, whether a SIGUSR1 asks for a checkpoint), agreed
        over all ranks in one gather: any rank's request is every rank's."""
        mine = (stop.requested, stop.take_checkpoint_request())
        if not self.info.enabled:
            return mine
        both = dist_utils.all_gather_objects(mine, self.info)
        return next((r for r, _ in both if r), None), any(a for _, a in both)

    def run(self) -> dict:
        cfg, info = self.cfg, self.info
        ckpt_dir = checkpoint_dir(cfg)
        if self.update >= self.total_updates:  # a resume of a finished run: write nothing
            if info.is_main:
                print(already_complete_note(self.resumed_from, self.step, self.update, cfg.total_steps),
                      file=sys.stderr)
            self.env.close()
            summary = self._summary(0, 1.0, None, already_complete=True)
            dist_utils.shutdown(info)
            return summary
        if info.is_main:
            remove_stale_temp_files(Path(cfg.log.run_dir))
        self.logger.start(self.step)
        session_start, session_steps = time.perf_counter(), 0
        stop = StopSignals(immediate=not info.enabled, abort_on_second=not info.enabled)
        interrupted = None
        try:
            with stop:
                while self.update < self.total_updates:
                    boundary = self._rank_state() if stop.immediate else None
                    t0 = time.perf_counter()
                    try:
                        with stop.interruptible():
                            episodes, rollout_stats = self.collector.collect(cfg.ppo.gae_lambda)
                    except RolloutInterrupted:
                        interrupted = stop.requested
                        self.save(ckpt_dir / "last.pt", rank_state=boundary)
                        self.logger.write_artifacts()
                        break
                    metrics = self.ppo.update(self.storage)
                    metrics.update(rollout_stats)
                    self.update += 1
                    self.step += self.steps_per_update
                    session_steps += self.steps_per_update
                    sps = self.steps_per_update / max(1e-9, time.perf_counter() - t0)
                    all_eps = [e for eps in dist_utils.all_gather_objects(episodes, info) for e in eps]
                    self.logger.log_update(self.step, self.update, all_eps, metrics, sps)
                    interrupted, asked = self._signals(stop)
                    last = self.update == self.total_updates
                    if (last or interrupted is not None or asked
                            or (cfg.log.checkpoint_every and self.update % cfg.log.checkpoint_every == 0)):
                        self.save(ckpt_dir / "last.pt")
                        if cfg.log.keep_all_checkpoints and info.is_main:
                            keep_checkpoint_copy(ckpt_dir, self.update)
                        self.logger.write_artifacts()
                    if interrupted is not None:
                        break
                    if asked and info.is_main:
                        print(f"SIGUSR1: wrote the checkpoint at update {self.update}; the run goes on", file=sys.stderr)
        finally:
            self.logger.close()
            self.env.close()
        summary = self._summary(session_steps, time.perf_counter() - session_start, interrupted)
        if info.is_main:
            atomic_write_text(Path(cfg.log.run_dir) / "summary.json", json.dumps(summary, indent=1))
        dist_utils.shutdown(info)
        return summary


def keep_checkpoint_copy(ckpt_dir: Path, update: int) -> None:
    """`log.keep_all_checkpoints`: keep the checkpoint just written to last.pt as update_NNNNNN.pt."""
    atomic_write_bytes(ckpt_dir / f"update_{update:06d}.pt", (ckpt_dir / "last.pt").read_bytes())
