"""The policies the leaderboard scores, behind one small interface.

    policy.reset(seed_words)   after every env.reset: start a new episode (recurrent state, RNG)
    policy.act(obs) -> (10,)   the next action, float32 in [-1, 1]

- `RandomPolicy`: uniform actions, seeded per (seed, split, episode), so a result does not
  depend on how episodes were spread over workers.
- `OraclePolicy`: the scripted expert (`hpd_rearrange.oracle.expert.OracleExpert`) with
  privileged state; `failure` says why it gave up on the last episode, if it did.
- `CheckpointPolicy`: a training checkpoint of `python -m hpd_rearrange.train`. Recurrent PPO
  checkpoints (`algo: ppo`) act with the mean of their Gaussian under the main task's id, their
  LSTM state reset at every episode start (and the previous action, when the architecture feeds
  it back, zeroed); SAC checkpoints (`algo: sac`) act with tanh of their actor's mean. Before
  any weight is loaded, the checkpoint's observation spec (image keys and shape, state keys and
  sizes), action size and task count are compared with the evaluation env's; a difference is a
  `CheckpointError` naming the file, the field and both values. The checkpoint format, its safe
  loader (plain data only: no code in the file runs) and the acting network are
  `hpd_rearrange.train.checkpoint`'s; this module reads no checkpoint field itself.

`PolicySpec` is the picklable description a worker process builds its policy from.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from ..contract import ACTION_DIM
from ..train import checkpoint as checkpoint_format
from ..train.checkpoint import CheckpointError
from .splits import file_sha256

POLICY_KINDS = ("random", "oracle", "checkpoint")


@dataclass(frozen=True)
class PolicySpec:
    kind: str  # random | oracle | checkpoint
    checkpoint: str | None = None
    checkpoint_sha256: str | None = None  # checked again where the policy is built (the file must not change)

    def __post_init__(self) -> None:
        if self.kind not in POLICY_KINDS:
            raise ValueError(f"policy must be one of {POLICY_KINDS}, got {self.kind!r}")
        if (self.kind == "checkpoint") != (self.checkpoint is not None):
            raise ValueError("a checkpoint policy needs a checkpoint path, and only it takes one")


class RandomPolicy:
    """Uniform random actions in [-1, 1]^10."""

    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)

    def reset(self, seed_words: tuple[int, ...] = (0,)) -> None:
        self.rng = np.random.default_rng(list(seed_words))

    def act(self, obs) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, ACTION_DIM).astype(np.float32)


class OraclePolicy:
    """The oracle expert, through its `reset()` / `act(obs)` / `failure` interface only."""

    def __init__(self, env) -> None:
        from ..oracle.expert import OracleExpert  # imported here: only oracle runs need it

        self.expert = OracleExpert(env)

    def reset(self, seed_words: tuple[int, ...] = (0,)) -> None:
        self.expert.reset()

    def act(self, obs) -> np.ndarray:
        return np.asarray(self.expert.act(obs), dtype=np.float32)

    @property
    def failure(self) -> str | None:
        return self.expert.failure


def checkpoint_env_settings(path: Path | str, ckpt: dict) -> dict:
    """The observation settings the checkpoint was trained with (the evaluation env must match)."""
    return checkpoint_format.env_settings(path, ckpt)


class CheckpointPolicy:
    """A trained checkpoint acting deterministically on `task` (the main task by default; see the
    module docstring).

    Loading, checking and acting are `hpd_rearrange.train.checkpoint.load_acting_policy`'s; this
    adds the check that the file is still the one the evaluation hashed."""

    def __init__(self, path: Path | str, obs_space: gym.spaces.Dict, action_space: gym.spaces.Box | None = None,
                 ckpt: dict | None = None, expected_sha256: str | None = None, task: str = "main"):
        self.path = Path(path)
        if expected_sha256 is not None and self.path.is_file() and file_sha256(self.path) != expected_sha256:
            raise CheckpointError(f"{self.path}: the file changed during the evaluation (sha256 differs from "
                                  f"{expected_sha256})")
        action_dim = int(action_space.shape[0]) if action_space is not None else ACTION_DIM
        self.policy = checkpoint_format.load_acting_policy(self.path, obs_space, action_dim, ckpt, task=task)
        self.algo = self.policy.algo
        self.step_count = self.policy.step

    @property
    def net(self):
        """The PPO network (None for a SAC checkpoint)."""
        return self.policy.net

    @property
    def actor(self):
        """The SAC actor (None for a PPO checkpoint)."""
        return self.policy.actor

    def reset(self, seed_words: tuple[int, ...] = (0,)) -> None:
        self.policy.reset()

    def act(self, obs: dict) -> np.ndarray:
        return self.policy.act(obs)


def describe_checkpoint(path: Path | str) -> tuple[dict, dict]:
    """(the checkpoint loaded, its description for the result JSON); errors name the file."""
    path = Path(path)
    ckpt = checkpoint_format.load_checkpoint(path)
    return ckpt, {"path": str(path), "sha256": file_sha256(path), **checkpoint_format.describe(path, ckpt)}


def build_policy(spec: PolicySpec, env, task: str = "main") -> RandomPolicy | OraclePolicy | CheckpointPolicy:
    """The policy of `spec` for one evaluation env (an `HPDGymEnv` of `task`)."""
    if spec.kind == "random":
        return RandomPolicy()
    if spec.kind == "oracle":
        return OraclePolicy(env)
    return CheckpointPolicy(spec.checkpoint, env.observation_space, env.action_space,
                            expected_sha256=spec.checkpoint_sha256, task=task)
