"""Learners: recurrent PPO with Sub-Skill Distillation, SAC with SPD, the PPO form of SPD."""

from .ppo import PPOConfig, RecurrentPPO
from .rollout import RolloutCollector, TrainingEpisode
from .spd import FinetuneConfig
from .ssd import SSDConfig
from .storage import RolloutStorage

__all__ = ["TrainingEpisode", "FinetuneConfig", "PPOConfig", "RecurrentPPO", "RolloutCollector", "RolloutStorage",
           "SSDConfig"]
