"""The SAC training loop (`algo: sac`): state-mode continuous control, plain SAC, SPD's residual
form (Eq. 5–8) or the Tab. II baselines, from a SAC prior checkpoint.

The SAC policy is feed-forward, so it sees the flat concatenation of the state vectors
(including the task one-hot) and, flattened, at most one [0, 1] map (`policy/sac_nets.FlatLayout`;
the map-based system's local map, read by a conv encoder). SSD (`ssd.enabled`, Eq. 4) adds the
distillation term to the actor loss on main-task samples, with w_i from `info["relevance"]`
stored in the replay buffer. One process only — DD-PPO-style multi-process training is the
recurrent-PPO path. `env_kind: mapmm` trains the map-based system (`hpd_rearrange.mapmm`).

Checkpoints hold the agent, the replay buffer (`sac.checkpoint_buffer`), the env state (toy
envs), the RNGs and the log interval in progress, so a resume continues exactly. SIGINT /
SIGTERM are acted on after the env step (and its gradient steps) in progress: the run saves a
final checkpoint there and stops (`summary["interrupted"]` names the signal); SIGUSR1 writes a
checkpoint there and goes on. `run(stop_at=N)` ends the session at the first env step at or past
N env steps with a checkpoint there (`summary["stopped_at"]`), a budget's segment that fits a
machine's session; `--resume` goes on from it.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import torch

from ..algos.rollout import TrainingEpisode, check_finite
from ..algos.sac import SAC, ReplayBuffer, SquashedGaussianActor
from ..config import to_dict
from ..contract import MAPMM_TASK_NAMES, TASK_NAMES
from ..io_utils import atomic_write_text
from ..policy.sac_nets import FlatLayout
from . import distributed as dist_utils
from .checkpoint import (
    SAC_MEAN_BOUND,
    check_architecture,
    load_for_resume,
    load_sac_prior,
    load_weights,
    progress,
    rng_state,
    save_sac_checkpoint,
    set_rng_state,
    to_device,
)
from .config import TrainConfig
from .logger import TrainLogger
from .trainer import (
    StopSignals,
    already_complete_note,
    build_env,
    check_env,
    checkpoint_dir,
    keep_checkpoint_copy,
    remove_stale_temp_files,
    seed_everything,
)


def sac_resume_note(path: str, step: int, update: int, env_restored: bool, buffer_restored: bool,
                    reset_seed: int) -> str:
    """What a SAC resume restores, exactly."""
    head = (f"resume: {path}: update {update}, step {step}: actor, critics, targets, optimisers, temperature, RNG "
            "states, counters and logs are restored")
    parts = []
    if not buffer_restored:
        parts.append("the replay buffer is not (the checkpoint was saved with sac.checkpoint_buffer=false): it "
                     "refills from empty")
    if not env_restored:
        parts.append(f"the environment cannot save its state, so every env starts a new episode (reset seed "
                     f"{reset_seed}) and episodes in progress at the checkpoint are dropped")
    if parts:
        return head + "; " + "; ".join(parts) + "; training goes on from there, not step for step as the " \
            "uninterrupted run would have"
    return head + ", and so are the replay buffer and the environment state; the run continues exactly as the " \
        "uninterrupted run would have"


def sac_signature(layout: FlatLayout, action_dim: int, sac) -> dict:
    """What a SAC checkpoint's actor needs from an env and a config (compared on resume, on a prior
    and by the evaluator). The map entries appear only for observations with a map, so state-only
    checkpoints keep their earlier signature."""
    sig = {"algo": "sac", "obs_keys": layout.signature()["obs_keys"], "obs_dim": layout.dim,
           "action_dim": action_dim, "hidden": list(sac.hidden), "log_std": [sac.min_log_std, sac.max_log_std]}
    if layout.map_key is not None:
        sig["map"] = {"key": layout.map_key, "shape": list(layout.map_shape)}
        sig["map_encoder"] = {"channels": list(sac.map_channels), "features": sac.map_features,
                              "first_stride": sac.map_first_stride}
    if sac.max_abs_mean is not None:
        sig[SAC_MEAN_BOUND] = float(sac.max_abs_mean)
    return sig


def mean_bound_resume_note(path: str, step: int, saved: float | None, now: float | None) -> str | None:
    """What a resume that changes `sac.max_abs_mean` does (None when it does not change it)."""
    if saved == now:
        return None
    show = lambda b: "none" if b is None else f"±{b:g}"  # noqa: E731
    return (f"resume: {path}: sac.max_abs_mean (the bound on the actor's pre-squash mean) changes from "
            f"{show(saved)} to {show(now)} at step {step}; the weights are the checkpoint's, and the run is no "
            "longer the one its checkpoint would have continued")


def tighter_bound(a: float | None, b: float | None) -> float | None:
    """The tighter of two bounds on the pre-squash mean (None: unbounded).

    A fine-tune reads its prior through that of the prior's own and the run's: the new actor starts
    as the prior's weights under the run's bound, so the prior it is compared with (SPD's log π,
    RL&KL's KL) is the one it can represent, equal to it at step 0. An unbounded prior whose mean
    is at 15 in some state would give the fine-tune's actions there, held at 5, a log-density of
    −10²…−10⁴ (the pre-squash Gaussian is narrow), though tanh 5 = 0.99991 and tanh 15 ≈ 1 are
    the same action to the robot: SPD's critic targets and RL&KL's KL would be dominated by states
    where nothing can be changed."""
    if a is None:
        return b
    return a if b is None else min(a, b)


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
        task_names = MAPMM_TASK_NAMES if cfg.env_kind == "mapmm" else TASK_NAMES
        check_env(self.env, task_names)
        space = self.env.single_observation_space
        try:
            self.layout = FlatLayout.from_space(space)
        except ValueError as e:
            raise ValueError(f"algo=sac reads state vectors and at most one [0, 1] map (env.obs_mode=state for "
                             f"the rearrangement tasks): {e}") from None
        obs_dim = self.layout.dim
        self.action_dim = int(self.env.single_action_space.shape[0])
        torch.manual_seed(cfg.seed)
        prior = None
        net = cfg.sac.net_kwargs(self.layout)
        if cfg.finetune.active:
            weights, prior_bound = load_sac_prior(cfg.finetune.prior, self.signature(obs_dim))
            prior = SquashedGaussianActor(obs_dim, self.action_dim, cfg.sac.hidden, cfg.sac.min_log_std,
                                          cfg.sac.max_log_std, **net,
                                          max_abs_mean=tighter_bound(prior_bound, cfg.sac.max_abs_mean))
            load_weights(cfg.finetune.prior, prior, weights)
        ssd = cfg.ssd if cfg.ssd.enabled else None
        if ssd is not None:
            ssd.check_tasks(task_names)
        mirror = None
        if cfg.sac.mirror_prob > 0:
            if not hasattr(self.env, "flat_mirror"):
                raise ValueError(f"sac.mirror_prob is {cfg.sac.mirror_prob}, but env_kind {cfg.env_kind!r} defines "
                                 "no mirror symmetry (the map-based system does)")
            mirror = self.env.flat_mirror(self.layout)
        self.agent = SAC(obs_dim, self.action_dim, cfg.sac, cfg.finetune, prior, self.device, layout=self.layout,
                         ssd=ssd, task_names=task_names, mirror=mirror)
        if cfg.init_from and not resume:
            self.agent.actor.load_state_dict(load_sac_prior(cfg.init_from, self.signature(obs_dim))[0])
        self.buffer = ReplayBuffer(cfg.sac.buffer_size, obs_dim, self.action_dim, self.device, seed=cfg.seed,
                                   map_slice=self.layout.map_slice,
                                   relevance_dim=len(task_names) - 1 if self.agent.ssd is not None else 0)
        self.episode_stats = tuple(getattr(self.env, "episode_stats", ()))
        n = self.env.num_envs
        self.total_vsteps = max(1, math.ceil(cfg.total_steps / n))
        self.total_logs = max(1, math.ceil(self.total_vsteps / cfg.sac.log_interval))
        self.random_actions = torch.Generator().manual_seed(cfg.seed + 1)
        active = sorted(set(self.env.task_index.tolist()))
        self.logger = TrainLogger(cfg.log, task_names, active, self.total_vsteps * n)
        self.vstep = 0
        self.update = 0
        self.step = 0
        # The log interval in progress (checkpointed: a run can stop between two logged updates).
        self.episodes: list[TrainingEpisode] = []
        self.sums: dict[str, float] = {}
        self.count = 0
        self.update_credit = 0.0  # fractional gradient steps carried to the next env step
        self.resumed_from = resume
        if resume:
            self._restore(resume, obs_dim)
        else:
            seed_everything(cfg.seed * 7919 + 1)
            self.obs = self._vec(self.env.reset(seed=cfg.env.seed))

    def signature(self, obs_dim: int) -> dict:
        return sac_signature(self.layout, self.action_dim, self.cfg.sac)

    def _vec(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        check_finite(obs, "observation")
        return self.layout.flatten(obs, self.device)

    # ------------------------------------------------------------------ checkpoints
    def save(self, path: Path) -> None:
        save_sac_checkpoint(
            path, architecture=self.signature(self.agent.obs_dim), agent=self.agent.state_dict(),
            buffer=self.buffer.state_dict() if self.cfg.sac.checkpoint_buffer else None, step=self.step,
            vstep=self.vstep, update=self.update, obs=self.obs,
            env=self.env.state_dict() if hasattr(self.env, "state_dict") else None, rng=rng_state(),
            random_actions=self.random_actions.get_state(),
            pending={"episodes": [[e.task, e.ret, e.length, e.success, e.stats] for e in self.episodes],
                     "sums": self.sums, "count": self.count, "update_credit": self.update_credit},
            config=to_dict(self.cfg), logger=self.logger.state_dict())

    def _restore(self, path: str, obs_dim: int) -> None:
        ckpt = load_for_resume(path, "sac")
        signature = self.signature(obs_dim)
        check_architecture(path, ckpt["architecture"], signature, ignore=(SAC_MEAN_BOUND,))
        bound_note = mean_bound_resume_note(path, int(ckpt["step"]), ckpt["architecture"].get(SAC_MEAN_BOUND),
                                            signature.get(SAC_MEAN_BOUND))
        self.agent.load_state_dict(to_device(ckpt["agent"], self.device))
        if ckpt["buffer"] is not None:
            self.buffer.load_state_dict(ckpt["buffer"])
        self.step, self.update = progress(path, ckpt)
        self.vstep = int(ckpt["vstep"])
        self.logger.load_state_dict(ckpt["logger"])
        pending = ckpt["pending"]
        self.episodes = [TrainingEpisode(int(e[0]), float(e[1]), int(e[2]), bool(e[3]), e[4] if len(e) > 4 else None)
                         for e in pending["episodes"]]
        self.sums, self.count = dict(pending["sums"]), int(pending["count"])
        self.update_credit = float(pending.get("update_credit", 0.0))
        restored = ckpt["env"] is not None and hasattr(self.env, "load_state_dict")
        if restored:
            self.env.load_state_dict(ckpt["env"])
            self.obs = ckpt["obs"].to(self.device)
        else:
            self.obs = self._vec(self.env.reset(seed=self.cfg.env.seed + self.vstep))
        self.random_actions.set_state(ckpt["random_actions"])
        set_rng_state(ckpt["rng"])
        if self.vstep < self.total_vsteps:
            print(sac_resume_note(path, self.step, self.update, restored, ckpt["buffer"] is not None,
                                  self.cfg.env.seed + self.vstep), file=sys.stderr)
            if bound_note:
                print(bound_note, file=sys.stderr)

    # ------------------------------------------------------------------ the loop
    def _summary(self, session_steps: int, elapsed: float, interrupted: str | None, **extra) -> dict:
        cfg = self.cfg
        return {"steps": self.step, "total_steps": cfg.total_steps, "updates": self.update, "steps_per_s": session_steps / max(1e-9, elapsed),
                "success": self.logger.recent_success(), "checkpoint": str(checkpoint_dir(cfg) / "last.pt"),
                "run_dir": cfg.log.run_dir, "rank": 0, "interrupted": interrupted, **extra}

    def act(self) -> torch.Tensor:
        """The actions for the current observations: uniform random until `sac.learning_starts`
        env steps, then sampled from the actor."""
        if self.step < self.cfg.sac.learning_starts:
            return torch.rand(self.env.num_envs, self.action_dim, generator=self.random_actions).to(self.device) * 2 - 1
        with torch.no_grad():
            return self.agent.actor.sample(self.obs)[0]

    def store_step(self, action: torch.Tensor, next_obs: dict, reward: torch.Tensor, terminated: torch.Tensor,
                   truncated: torch.Tensor, info: dict) -> None:
        """Store one vector env step in the replay buffer and move on to its observations. Rows whose
        episode ended store the episode's final observation as their next one (the env has already
        reset them) and add their episode to the log interval in progress."""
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
            extra = {k: info[k].cpu().float() for k in self.episode_stats}
            for i in torch.nonzero(done).flatten().tolist():
                stats = {k: float(v[i]) for k, v in extra.items()} or None
                self.episodes.append(TrainingEpisode(int(self.env.task_index[i]), float(ret[i]), int(length[i]),
                                                     bool(succ[i]), stats))
        rows = {}
        if self.agent.ssd is not None:
            rows["relevance"] = info["relevance"].to(self.device, torch.float32)
        self.buffer.add(obs=self.obs, action=action, reward=reward,
                        prior_reward=info["prior_reward"].to(self.device, torch.float32),
                        next_obs=real_next, terminal=terminated.to(self.device).float(), **rows)
        self.obs = nxt

    def run(self, stop_at: int | None = None) -> dict:
        """Train to total_steps, or (stop_at) until the run has reached stop_at env steps."""
        cfg, sac, env = self.cfg, self.cfg.sac, self.env
        n = env.num_envs
        ckpt_dir = checkpoint_dir(cfg)
        if self.vstep >= self.total_vsteps:  # a resume of a finished run: write nothing
            print(already_complete_note(self.resumed_from, self.step, self.update, cfg.total_steps), file=sys.stderr)
            env.close()
            return self._summary(0, 1.0, None, already_complete=True)
        if stop_at is not None and stop_at <= self.step:
            env.close()
            raise ValueError(f"stop at step {stop_at}: the run is already at step {self.step}")
        remove_stale_temp_files(Path(cfg.log.run_dir))
        self.logger.start(self.step)
        session_start, session_steps = time.perf_counter(), 0
        t0 = time.perf_counter()
        stop = StopSignals(immediate=False, abort_on_second=True)  # acted on after the env step in progress
        interrupted, stopped_at = None, None
        try:
            with stop:
                while self.vstep < self.total_vsteps:
                    action = self.act()
                    self.store_step(action, *env.step(action))
                    self.vstep += 1
                    self.step += n
                    session_steps += n
                    if self.step >= sac.learning_starts and self.buffer.size >= sac.batch_size:
                        self.update_credit += sac.updates_per_step
                        k_updates = int(self.update_credit)
                        self.update_credit -= k_updates
                        lr = self.agent.set_progress(self.step / cfg.total_steps)
                        for _ in range(k_updates):
                            for k, v in self.agent.update(self.buffer.sample(sac.batch_size)).items():
                                self.sums[k] = self.sums.get(k, 0.0) + v
                            self.sums["lr"] = self.sums.get("lr", 0.0) + lr
                            self.count += 1
                    last = self.vstep == self.total_vsteps
                    saved = False
                    if self.vstep % sac.log_interval == 0 or last:
                        self.update += 1
                        sps = n * sac.log_interval / max(1e-9, time.perf_counter() - t0)
                        metrics = {k: v / self.count for k, v in self.sums.items()} if self.count else {}
                        self.logger.log_update(self.step, self.update, self.episodes, metrics, sps)
                        self.episodes, self.sums, self.count, t0 = [], {}, 0, time.perf_counter()
                        if last or (cfg.log.checkpoint_every and self.update % cfg.log.checkpoint_every == 0):
                            self.save(ckpt_dir / "last.pt")
                            if cfg.log.keep_all_checkpoints:
                                keep_checkpoint_copy(ckpt_dir, self.update)
                            self.logger.write_artifacts()
                            saved = True
                    if stop.take_checkpoint_request() and stop.requested is None:
                        if not saved:
                            self.save(ckpt_dir / "last.pt")
                            self.logger.write_artifacts()
                            saved = True
                        print(f"SIGUSR1: wrote the checkpoint at step {self.step}; the run goes on", file=sys.stderr)
                    segment_done = stop_at is not None and self.step >= stop_at and not last
                    if stop.requested is not None or segment_done:
                        interrupted = stop.requested
                        stopped_at = None if interrupted else self.step
                        if not saved:
                            self.save(ckpt_dir / "last.pt")
                            self.logger.write_artifacts()
                        break
        finally:
            self.logger.close()
            env.close()
        extra = {"stopped_at": stopped_at} if stopped_at is not None else {}
        summary = self._summary(session_steps, time.perf_counter() - session_start, interrupted, **extra)
        atomic_write_text(Path(cfg.log.run_dir) / "summary.json", json.dumps(summary, indent=1))
        return summary
