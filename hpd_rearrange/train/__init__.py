"""`python -m hpd_rearrange.train`: configs, the PPO and SAC training loops, checkpoints."""

from .config import LogConfig, TrainConfig


def train(cfg: TrainConfig, resume: str | None = None) -> dict:
    """Run one training session (rank-local under torchrun); returns the summary dict."""
    if cfg.algo == "sac":
        from .sac_trainer import SACTrainer

        return SACTrainer(cfg, resume).run()
    from .trainer import PPOTrainer

    return PPOTrainer(cfg, resume).run()


__all__ = ["LogConfig", "TrainConfig", "train"]
