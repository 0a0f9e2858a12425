"""Configuration of the recurrent actor-critic (one dataclass, every choice documented)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class PolicyConfig:
    """Architecture of `RecurrentActorCritic`.

    The defaults are the paper's vision architecture (section V-A): depth images through a
    ResNet, the robot state concatenated with the visual embedding, a 2-layer LSTM with 512
    units, a diagonal Gaussian action head and a value head. Choices the paper leaves open
    follow the public AuxDistill implementation of the same setup (GroupNorm ResNet, task id
    one-hot into the LSTM and again into the heads, one critic output per task) and are noted
    per field. `paper_scale.yaml` switches the encoder to ResNet50; ResNet18 is the default
    because it trains on a CPU.
    """

    # "auto": ResNet when the observation space has depth images, else the state MLP.
    encoder: str = "auto"  # "auto" | "resnet" | "mlp"
    # torchvision ResNet, built with weights=None (nothing is downloaded). Paper: resnet50.
    resnet: str = "resnet18"  # "resnet18" | "resnet34" | "resnet50"
    # GroupNorm as in AuxDistill: BatchNorm's batch statistics differ between the rollout
    # (one step of N envs) and the update (sequence minibatches), which PPO's ratio does not forgive.
    resnet_norm: str = "group"  # "group" | "batch"
    resnet_groups: int = 16  # GroupNorm groups (every ResNet width is a multiple of 16)
    # The ResNet's last feature map is compressed by a 3x3 conv to about this many numbers
    # (keeping the spatial layout, which global pooling would lose), then a linear layer to visual_dim.
    compressed_features: int = 2048
    visual_dim: int = 512
    # Depth is clipped to [0, max_depth] metres and divided by it, so the ResNet sees [0, 1].
    max_depth: float = 10.0
    # State-mode encoder (no images): an MLP over the concatenated state vectors.
    state_mlp: list[int] = field(default_factory=lambda: [256, 256])
    # Recurrent core (paper: 2 layers x 512).
    hidden_size: int = 512
    num_layers: int = 2
    # Task id input, fed to the LSTM and again to the heads. "onehot" as AuxDistill;
    # "embedding" learns a task_embed_dim vector per task.
    task_encoding: str = "onehot"  # "onehot" | "embedding"
    task_embed_dim: int = 32
    # Previous action, embedded to prev_action_dim and fed to the LSTM (AuxDistill does; the
    # paper's observation list for the vision setup does not include it, hence off).
    prev_action: bool = False
    prev_action_dim: int = 32
    # One value output per task (AuxDistill), selected by the task id; False: one shared output.
    per_task_value: bool = True
    # Running normalisation of the state vector (policy/normalization.py): metres, radians and
    # flags on one scale; the statistics are buffers, saved in checkpoints, used at evaluation.
    normalize_obs: bool = True
    obs_clip: float = 10.0
    # Action std: "state" = a head output (Habitat's Gaussian head), "param" = one learned
    # log-std vector per task. Clamped to [min_log_std, max_log_std] (Habitat's bounds).
    std: str = "state"  # "state" | "param"
    # Initial log-std: one number for every action dimension, or one per dimension (e.g. a low
    # value on the grasp dimension, so that a stochastic policy can hold an object).
    log_std_init: float | list[float] = 0.0
    min_log_std: float = -5.0
    max_log_std: float = 2.0
    # Action mean squashed by tanh into the action box [-1, 1] (Habitat's action_activation).
    # "none" leaves it unbounded (the env clips the sample): a dimension whose mean saturates at
    # ±1 under tanh gets almost no gradient back, which the toy env's grasp dimension showed.
    mean_activation: str = "tanh"  # "tanh" | "none"

    # Fields that only set initial values: a checkpoint's weights mean the same whatever they were.
    INIT_ONLY = ("log_std_init",)

    def __post_init__(self) -> None:
        choices = {
            "encoder": ("auto", "resnet", "mlp"),
            "resnet": ("resnet18", "resnet34", "resnet50"),
            "resnet_norm": ("group", "batch"),
            "task_encoding": ("onehot", "embedding"),
            "std": ("state", "param"),
            "mean_activation": ("tanh", "none"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"policy.{name}: expected one of {list(allowed)}, got {getattr(self, name)!r}")
        for name in ("hidden_size", "num_layers", "visual_dim", "compressed_features", "resnet_groups"):
            if getattr(self, name) <= 0:
                raise ValueError(f"policy.{name}: must be positive, got {getattr(self, name)}")
        if self.min_log_std >= self.max_log_std:
            raise ValueError(f"policy.min_log_std {self.min_log_std} must be below max_log_std {self.max_log_std}")
        if self.max_depth <= 0:
            raise ValueError(f"policy.max_depth: must be positive, got {self.max_depth}")
        if self.obs_clip <= 0:
            raise ValueError(f"policy.obs_clip: must be positive, got {self.obs_clip}")
        if isinstance(self.log_std_init, list) and not self.log_std_init:
            raise ValueError("policy.log_std_init: an empty list (give one number, or one per action dimension)")

    def log_std_vector(self, action_dim: int) -> list[float]:
        """The initial log-std of each of `action_dim` dimensions."""
        if isinstance(self.log_std_init, list):
            if len(self.log_std_init) != action_dim:
                raise ValueError(f"policy.log_std_init: {len(self.log_std_init)} values for {action_dim} action "
                                 "dimensions")
            return [float(v) for v in self.log_std_init]
        return [float(self.log_std_init)] * action_dim
