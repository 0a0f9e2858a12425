"""Policies: the task-conditioned recurrent actor-critic (ResNet depth or state-MLP encoder)."""

from .actor_critic import Hidden, PolicyOutput, RecurrentActorCritic
from .config import PolicyConfig
from .encoders import ObsLayout, ResNetDepthEncoder, StateEncoder

__all__ = ["Hidden", "ObsLayout", "PolicyConfig", "PolicyOutput", "RecurrentActorCritic",
           "ResNetDepthEncoder", "StateEncoder"]
