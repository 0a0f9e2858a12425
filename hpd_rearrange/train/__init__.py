"""`python -m hpd_rearrange.train`: configs, the PPO and SAC training loops, checkpoints."""

from ..config import ConfigError
from .config import LogConfig, TrainConfig


def make_trainer(cfg: TrainConfig, resume: str | None = None):
    """The trainer of `cfg.algo`, built (env, networks, checkpoint or prior loaded) but not run.

    Bad input shows here, before any training: a config the env cannot use, a checkpoint that
    does not fit, an episode file that cannot be read."""
    if cfg.algo == "sac":
        from .sac_trainer import SACTrainer

        return SACTrainer(cfg, resume)
    if cfg.algo == "bc":
        from .bc_trainer import BCTrainer

        return BCTrainer(cfg, resume)
    from .trainer import PPOTrainer

    return PPOTrainer(cfg, resume)


def check_stop_at(cfg: TrainConfig, stop_at: int | None, step: int = 0) -> None:
    """A segment's end (`stop_at`) must be for a SAC run and past the run's step, else ConfigError."""
    if stop_at is None:
        return
    if cfg.algo != "sac":
        raise ConfigError(f"--stop-at {stop_at}: segments are for SAC trainings; algo is {cfg.algo!r}")
    if stop_at <= step:
        raise ConfigError(f"--stop-at {stop_at}: must be past the run's step ({step})")


def train(cfg: TrainConfig, resume: str | None = None, stop_at: int | None = None) -> dict:
    """Run one training session (rank-local under torchrun); returns the summary dict.

    A SIGINT / SIGTERM stops it at an update boundary with a final checkpoint:
    `summary["interrupted"]` is then the signal's name (else None); a SIGUSR1 writes a checkpoint
    there and the run goes on. A resume of a run that is
    already at `total_steps` writes nothing and returns `summary["already_complete"] = True`.
    `stop_at` (SAC only): end the session with a checkpoint once the run has reached that many env
    steps (`summary["stopped_at"]`), so a budget can be trained in segments of one session each."""
    check_stop_at(cfg, stop_at)
    trainer = make_trainer(cfg, resume)
    return trainer.run() if stop_at is None else trainer.run(stop_at=stop_at)


__all__ = ["LogConfig", "TrainConfig", "make_trainer", "train"]
