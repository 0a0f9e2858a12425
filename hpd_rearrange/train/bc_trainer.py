"""Behaviour cloning (`algo: bc`) of the task-conditioned recurrent policy from oracle demos.

The network is the RL policy (`RecurrentActorCritic`, the same `policy` config: state MLP or
ResNet depth encoder, LSTM, per-task heads), so a BC checkpoint is scored by the evaluator like a
PPO one. Each update takes `bc.batch_sequences` windows of `bc.seq_len` demo steps
(`demo_data.DemoWindows`; the recurrent state starts at zero at each window, as at an episode
start) and minimises the negative log-likelihood of the expert's actions under the policy's
Gaussian (`bc.loss: nll`, which also fits the std) or the squared error of its mean (`mse`),
averaged over the real steps (a window cut by its trajectory's end is masked). The task id of
each demo is its recording task, so one run can clone several tasks with per-task
conditioning, as SSD trains them. `total_steps` counts demo samples (window steps) consumed.
A `bc.val_fraction` of the trajectories (whole trajectories) is held out; its loss is logged at
every log interval. The observation normaliser (`policy.normalize_obs`) is fitted once to the
training demos' observations.

Checkpoints (`algo: bc`): the network, the optimiser, counters, RNG and the demo sampler's state,
the history; `--resume` continues exactly. SIGINT / SIGTERM write a final checkpoint and stop;
SIGUSR1 writes one and goes on.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

from ..algos.bc import bc_loss
from ..config import to_dict
from ..contract import ACTION_DIM, TASK_NAMES
from ..io_utils import atomic_write_text
from ..policy import RecurrentActorCritic
from .checkpoint import (
    check_architecture,
    load_checkpoint,
    require_algo,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from .checkpoint import field as ckpt_field
from .demo_data import DemoWindows, load_demos, relabel_grasp

BC_FIELDS = ("architecture", "model", "optimizer", "step", "update", "rng", "sampler", "history", "config")


class BCTrainer:
    def __init__(self, cfg, resume: str | None = None):
        from ..envs.gym_env import observation_space

        self.cfg, bc = cfg, cfg.bc
        if not bc.demos:
            raise ValueError("algo=bc needs bc.demos (demo folders from `python -m hpd_rearrange.oracle demos`)")
        if cfg.torch_threads:
            torch.set_num_threads(cfg.torch_threads)
        torch.manual_seed(cfg.seed)
        space = observation_space(cfg.env.obs_mode, cfg.env.camera_size, cfg.env.waypoint_obs)
        self.policy = RecurrentActorCritic(cfg.policy, space, ACTION_DIM, len(TASK_NAMES))
        demos = load_demos(bc.demos, space, ACTION_DIM, bc.max_demos_per_folder)
        trajs = [relabel_grasp(t, bc.grasp_labels, bc.hindsight_radius) for t in demos]
        order = np.random.default_rng(bc.seed).permutation(len(trajs))
        n_val = int(round(bc.val_fraction * len(trajs))) if len(trajs) > 1 else 0
        self.val = (DemoWindows([trajs[i] for i in order[:n_val]], bc.seq_len, bc.seed + 1, bc.full_episodes)
                    if n_val else None)
        self.windows = DemoWindows([trajs[i] for i in order[n_val:]], bc.seq_len, bc.seed, bc.full_episodes)
        self.num_demos = (len(trajs) - n_val, n_val)
        self.policy.update_obs_stats(self.windows.all_states())
        self.opt = torch.optim.Adam(self.policy.parameters(), lr=bc.lr)
        self.per_update = bc.batch_sequences * self.windows.seq_len
        self.total_updates = max(1, math.ceil(cfg.total_steps / self.per_update))
        self.update, self.history = 0, []
        self.run_dir = Path(cfg.log.run_dir)
        self.resumed_from = resume
        if resume:
            self._restore(resume)

    def _restore(self, path: str) -> None:
        ckpt = load_checkpoint(path)
        require_algo(path, ckpt, "bc", "cannot resume a BC run")
        for name in BC_FIELDS:
            ckpt_field(path, ckpt, name)
        check_architecture(path, ckpt["architecture"], self.policy.signature())
        self.policy.load_state_dict(ckpt["model"])
        self.opt.load_state_dict(ckpt["optimizer"])
        self.update, self.history = int(ckpt["update"]), list(ckpt["history"])
        set_rng_state(ckpt["rng"])
        self.windows.rng.bit_generator.state = json.loads(ckpt["sampler"])

    def save(self, path: Path) -> None:
        save_checkpoint(path, {"algo": "bc", "architecture": self.policy.signature(), "model": self.policy.state_dict(),
                               "optimizer": self.opt.state_dict(), "step": self.update * self.per_update,
                               "update": self.update, "rng": rng_state(),
                               "sampler": json.dumps(self.windows.rng.bit_generator.state, default=int),
                               "history": self.history, "config": to_dict(self.cfg),
                               "demos": {"train": self.num_demos[0], "val": self.num_demos[1],
                                         "transitions": self.windows.transitions}})

    @torch.no_grad()
    def val_loss(self) -> float | None:
        if self.val is None:
            return None
        picks = self.val.starts if self.cfg.bc.full_episodes else self.val.starts[:: max(1, self.val.seq_len)]
        return float(bc_loss(self.policy, self.val.window(picks), self.cfg.bc.loss, self.cfg.bc.dim_weights))

    def run(self) -> dict:
        from .trainer import StopSignals, remove_stale_temp_files

        cfg, bc = self.cfg, self.cfg.bc
        ckpt = self.run_dir / "checkpoints" / "last.pt"
        if self.update >= self.total_updates:
            print(f"resume: {self.resumed_from} is already at update {self.update} of {self.total_updates}; "
                  "nothing to do", file=sys.stderr)
            return {"steps": self.update * self.per_update, "updates": self.update, "already_complete": True}
        self.run_dir.mkdir(parents=True, exist_ok=True)
        remove_stale_temp_files(self.run_dir)
        writer = None
        if cfg.log.tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(str(self.run_dir / "tb"), purge_step=self.update or None)
        from tqdm import tqdm

        bar = tqdm(total=self.total_updates, initial=self.update, desc="bc", disable=not cfg.log.progress)
        stop = StopSignals(immediate=False, abort_on_second=True)
        t0, start_update, interrupted, losses = time.perf_counter(), self.update, None, []
        try:
            with stop:
                while self.update < self.total_updates:
                    self.policy.train()
                    loss = bc_loss(self.policy, self.windows.sample(bc.batch_sequences), bc.loss, bc.dim_weights)
                    if not bool(torch.isfinite(loss.detach())):
                        raise FloatingPointError(f"BC update {self.update}: loss is {float(loss)}")
                    self.opt.zero_grad()
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(self.policy.parameters(), bc.max_grad_norm)
                    self.opt.step()
                    self.update += 1
                    losses.append(float(loss.detach()))
                    bar.update(1)
                    last = self.update == self.total_updates
                    if self.update % bc.log_interval == 0 or last:
                        entry = {"update": self.update, "step": self.update * self.per_update,
                                 "train_loss": sum(losses) / len(losses), "val_loss": self.val_loss()}
                        self.history.append(entry)
                        losses = []
                        if writer is not None:
                            writer.add_scalar("loss/bc_train", entry["train_loss"], entry["step"])
                            if entry["val_loss"] is not None:
                                writer.add_scalar("loss/bc_val", entry["val_loss"], entry["step"])
                        logs = len(self.history)
                        if last or (cfg.log.checkpoint_every and logs % cfg.log.checkpoint_every == 0):
                            self.save(ckpt)
                    if stop.take_checkpoint_request() and stop.requested is None:
                        self.save(ckpt)
                        print(f"SIGUSR1: wrote the checkpoint at update {self.update}; the run goes on", file=sys.stderr)
                    if stop.requested is not None:
                        interrupted = stop.requested
                        self.save(ckpt)
                        break
        finally:
            bar.close()
            if writer is not None:
                writer.close()
        atomic_write_text(self.run_dir / "history.json", json.dumps(self.history, indent=1))
        summary = {"steps": self.update * self.per_update, "updates": self.update,
                   "updates_per_s": (self.update - start_update) / max(1e-9, time.perf_counter() - t0),
                   "train_loss": self.history[-1]["train_loss"] if self.history else None,
                   "val_loss": self.history[-1]["val_loss"] if self.history else None,
                   "demos": {"train": self.num_demos[0], "val": self.num_demos[1]},
                   "checkpoint": str(ckpt), "run_dir": str(self.run_dir), "interrupted": interrupted}
        atomic_write_text(self.run_dir / "summary.json", json.dumps(summary, indent=1))
        return summary
