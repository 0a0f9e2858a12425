"""`TrainConfig`: the one configuration object of a training run (YAML + command line).

The defaults are the no-argument run: a CPU-sized SSD run in `state` mode on the simulator's
easy training episodes (main task ×2 and one env per sub-skill), with the paper's recurrent
core (2-layer LSTM, 512 units) and AuxDistill's PPO values; only the run length is CPU-sized.
Vision configs (`obs_mode: depth`) get the ResNet encoder automatically (`policy.encoder: auto`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..algos.bc import BCConfig
from ..algos.ppo import PPOConfig
from ..algos.sac import SACConfig
from ..algos.spd import FinetuneConfig
from ..algos.ssd import SSDConfig
from ..envs.config import EnvConfig
from ..mapmm.config import MapMMConfig
from ..policy.config import PolicyConfig
from ..toy_envs import ToyEnvConfig


@dataclass
class LogConfig:
    run_dir: str = "runs/default"
    tensorboard: bool = True
    progress: bool = True  # tqdm bar with steps/s and recent success
    checkpoint_every: int = 25  # updates between checkpoints (0: only the final one)
    keep_all_checkpoints: bool = False  # also keep checkpoints/update_NNNNNN.pt, not just last.pt
    success_window: int = 100  # episodes per task in "recent success"

    def __post_init__(self) -> None:
        if not self.run_dir.strip():
            raise ValueError(f"log.run_dir: must name a folder, got {self.run_dir!r}")
        if self.checkpoint_every < 0:
            raise ValueError(f"log.checkpoint_every: must be >= 0, got {self.checkpoint_every}")
        if self.success_window < 1:
            raise ValueError(f"log.success_window: must be >= 1, got {self.success_window}")


@dataclass
class TrainConfig:
    algo: str = "ppo"  # "ppo" (recurrent PPO + SSD / SPD-PPO) | "sac" (SAC, SPD residual form) | "bc" (from demos)
    # "maniskill": hpd_rearrange.envs.make_vector_env | "toy": pure-torch toy envs |
    # "mapmm": the map-based system (hpd_rearrange.mapmm, its settings in `mapmm`; algo=sac)
    env_kind: str = "maniskill"
    env: EnvConfig = field(default_factory=EnvConfig)
    toy_env: ToyEnvConfig = field(default_factory=ToyEnvConfig)
    mapmm: MapMMConfig = field(default_factory=MapMMConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    ssd: SSDConfig = field(default_factory=SSDConfig)
    finetune: FinetuneConfig = field(default_factory=FinetuneConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    bc: BCConfig = field(default_factory=BCConfig)
    log: LogConfig = field(default_factory=LogConfig)
    # Start the policy (PPO: the network; SAC: the actor) from this checkpoint's weights — e.g. a
    # BC policy fine-tuned with SSD. Only at the start of a run (a --resume has its own weights).
    init_from: str = ""
    total_steps: int = 10_000  # environment steps over all envs and ranks (a few CPU minutes in state mode)
    seed: int = 0
    device: str = "auto"  # "auto" (CUDA when present) | "cpu" | "cuda"
    # Intra-op threads. 1 by default: the state-mode policy's batches are small, and with two
    # threads the default run fell from 131 to 22 steps/s (2-core machine, the other core busy).
    # 0: torch's default (all cores, split between ranks under torchrun) - for big CPU encoders.
    torch_threads: int = 1

    def __post_init__(self) -> None:
        if self.algo not in ("ppo", "sac", "bc"):
            raise ValueError(f"algo: expected ppo, sac or bc, got {self.algo!r}")
        if self.env_kind not in ("maniskill", "toy", "mapmm"):
            raise ValueError(f"env_kind: expected maniskill, toy or mapmm, got {self.env_kind!r}")
        if self.env_kind == "mapmm" and self.algo != "sac":
            raise ValueError("env_kind=mapmm trains with algo=sac (the map-based system's learner, as in the paper)")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"device: expected auto, cpu or cuda, got {self.device!r}")
        if self.total_steps < 1:
            raise ValueError(f"total_steps: must be >= 1, got {self.total_steps}")
        if self.torch_threads < 0:
            raise ValueError(f"torch_threads: must be >= 0 (0: torch's default), got {self.torch_threads}")
        if self.init_from and self.finetune.active:
            raise ValueError("init_from and finetune.method both set the starting policy; finetune starts from "
                             "finetune.prior, so leave init_from empty")
        if self.init_from and self.algo == "bc":
            raise ValueError("init_from is for the RL trainers (algo ppo / sac)")
        if self.finetune.active and not self.finetune.prior:
            raise ValueError(f"finetune.method {self.finetune.method!r} needs finetune.prior (a checkpoint path)")
