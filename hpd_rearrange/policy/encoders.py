"""Observation encoders: a torchvision ResNet over depth images (+ raw state), or a state MLP.

Both are task-independent: the task id never enters the encoder, so SSD's teachers (the same
network under another task id) reuse one encoding of the observation.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import gymnasium as gym
import torch
from torch import nn

from .config import PolicyConfig
from .normalization import RunningNorm

# Observation keys that are never policy input: the task id enters through the task
# encoding only (if it were in the state vector, a teacher evaluated under another task id
# would still see the true one).
NOT_INPUT_KEYS = ("task_id",)
# Stacking order of depth images when both are present.
IMAGE_ORDER = ("head_depth", "arm_depth")


@dataclass(frozen=True)
class ObsLayout:
    """Which observation keys feed the encoder, in a fixed order, and their shapes."""

    image_keys: tuple[str, ...]
    image_shape: tuple[int, ...]  # (C, H, W) of one image key; all must agree
    state_keys: tuple[str, ...]
    state_dims: tuple[int, ...]

    @classmethod
    def from_space(cls, space: gym.spaces.Dict) -> ObsLayout:
        images, states = [], []
        for key, sub in space.spaces.items():
            if key in NOT_INPUT_KEYS:
                continue
            if not isinstance(sub, gym.spaces.Box):
                raise ValueError(f"observation key {key!r}: expected a Box space, got {sub}")
            if len(sub.shape) == 3:
                images.append(key)
            elif len(sub.shape) == 1:
                states.append(key)
            else:
                raise ValueError(f"observation key {key!r}: shape {sub.shape} is neither (C,H,W) nor (D,)")
        images.sort(key=lambda k: (IMAGE_ORDER.index(k) if k in IMAGE_ORDER else len(IMAGE_ORDER), k))
        states.sort()
        shapes = {tuple(space[k].shape) for k in images}
        if len(shapes) > 1:
            raise ValueError(f"depth images {images} have different shapes {sorted(shapes)}; "
                             "they are stacked as channels and must agree")
        return cls(tuple(images), shapes.pop() if shapes else (), tuple(states),
                   tuple(int(space[k].shape[0]) for k in states))

    @property
    def state_dim(self) -> int:
        return sum(self.state_dims)

    def state_vector(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([obs[k].float() for k in self.state_keys], dim=-1)

    def signature(self) -> dict:
        return {"image_keys": list(self.image_keys), "image_shape": list(self.image_shape),
                "state_keys": list(self.state_keys), "state_dims": list(self.state_dims)}


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers)


class StateEncoder(nn.Module):
    """State mode: the concatenated state vectors through an MLP (ReLU)."""

    def __init__(self, cfg: PolicyConfig, layout: ObsLayout):
        super().__init__()
        if layout.state_dim == 0:
            raise ValueError("state encoder: the observation space has no state vectors")
        self.layout = layout
        self.state_norm = RunningNorm(layout.state_dim, cfg.obs_clip) if cfg.normalize_obs else None
        self.net = _mlp([layout.state_dim, *cfg.state_mlp])
        self.out_dim = cfg.state_mlp[-1] if cfg.state_mlp else layout.state_dim

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        x = self.layout.state_vector(obs)
        return self.net(self.state_norm(x) if self.state_norm is not None else x)


class ResNetDepthEncoder(nn.Module):
    """Depth images through a torchvision ResNet, state vectors concatenated unchanged (paper V-A).

    The depth images (head, then arm) are stacked as input channels — Habitat's ResNet encoder
    does the same with its depth sensors — so `conv1` is replaced by one taking that many
    channels. The trunk is the torchvision ResNet up to `layer4` (weights=None), normalised by
    GroupNorm or BatchNorm; its feature map is compressed by a 3x3 conv to about
    `compressed_features` numbers, flattened and projected to `visual_dim` (ReLU).
    """

    def __init__(self, cfg: PolicyConfig, layout: ObsLayout):
        super().__init__()
        if not layout.image_keys:
            raise ValueError("resnet encoder: the observation space has no depth images "
                             "(use policy.encoder=mlp for state mode)")
        self.layout = layout
        self.max_depth = cfg.max_depth
        channels = layout.image_shape[0] * len(layout.image_keys)
        norm = (partial(nn.GroupNorm, cfg.resnet_groups) if cfg.resnet_norm == "group" else nn.BatchNorm2d)
        # imported here: torchvision adds seconds to every process start, and state and map-based
        # runs never build this encoder
        from torchvision.models import resnet as tv_resnet

        trunk = getattr(tv_resnet, cfg.resnet)(weights=None, norm_layer=norm)
        trunk.conv1 = nn.Conv2d(channels, trunk.conv1.out_channels, kernel_size=7, stride=2, padding=3, bias=False)
        self.trunk = nn.Sequential(trunk.conv1, trunk.bn1, trunk.relu, trunk.maxpool,
                                   trunk.layer1, trunk.layer2, trunk.layer3, trunk.layer4)
        with torch.no_grad():
            probe = self.trunk(torch.zeros(1, channels, *layout.image_shape[1:]))
        c, h, w = probe.shape[1:]
        squeeze = max(1, round(cfg.compressed_features / (h * w)))
        self.compress = nn.Sequential(
            nn.Conv2d(c, squeeze, kernel_size=3, padding=1, bias=False),
            nn.GroupNorm(1, squeeze) if cfg.resnet_norm == "group" else nn.BatchNorm2d(squeeze),
            nn.ReLU(),
            nn.Flatten(),
            nn.Linear(squeeze * h * w, cfg.visual_dim),
            nn.ReLU(),
        )
        self.out_dim = cfg.visual_dim + layout.state_dim
        self.state_norm = (RunningNorm(layout.state_dim, cfg.obs_clip)
                           if cfg.normalize_obs and layout.state_keys else None)

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        depth = torch.cat([obs[k].float() for k in self.layout.image_keys], dim=1)
        depth = depth.clamp(0.0, self.max_depth) / self.max_depth
        visual = self.compress(self.trunk(depth))
        if not self.layout.state_keys:
            return visual
        x = self.layout.state_vector(obs)
        return torch.cat([visual, self.state_norm(x) if self.state_norm is not None else x], dim=-1)


def build_encoder(cfg: PolicyConfig, layout: ObsLayout) -> nn.Module:
    kind = cfg.encoder
    if kind == "auto":
        kind = "resnet" if layout.image_keys else "mlp"
    return ResNetDepthEncoder(cfg, layout) if kind == "resnet" else StateEncoder(cfg, layout)
