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
  `CheckpointError` naming the file, the field and both values.

`PolicySpec` is the picklable description a worker process builds its policy from.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from ..config import ConfigError, from_dict
from ..contract import ACTION_DIM, TASK_NAMES
from ..train.checkpoint import CheckpointError, check_architecture, load_checkpoint, load_weights
from .splits import file_sha256

POLICY_KINDS = ("random", "oracle", "checkpoint")
MAIN_TASK = TASK_NAMES.index("main")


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


def _field(path: Path, ckpt: dict, *keys: str):
    """ckpt[k0][k1]... or a CheckpointError naming the missing field."""
    value = ckpt
    for i, k in enumerate(keys):
        if not isinstance(value, dict) or k not in value:
            raise CheckpointError(f"{path}: checkpoint has no field {'.'.join(keys[:i + 1])!r}")
        value = value[k]
    return value


def checkpoint_env_settings(path: Path | str, ckpt: dict) -> dict:
    """The observation settings the checkpoint was trained with (the evaluation env must match)."""
    env = _field(Path(path), ckpt, "config", "env")
    return {"obs_mode": env.get("obs_mode", "state"), "camera_size": int(env.get("camera_size", 128))}


def _compare(path: Path, what: str, saved: dict, env: dict) -> None:
    diffs = [f"{k}: checkpoint has {saved.get(k, '<missing>')!r}, the env has {env.get(k, '<missing>')!r}"
             for k in sorted(set(saved) | set(env)) if saved.get(k) != env.get(k)]
    if diffs:
        raise CheckpointError(f"{path}: the checkpoint's {what} differs from the evaluation env's — "
                              + "; ".join(diffs))


class CheckpointPolicy:
    """A trained checkpoint acting deterministically on the main task (see the module docstring)."""

    def __init__(self, path: Path | str, obs_space: gym.spaces.Dict, action_space: gym.spaces.Box | None = None,
                 ckpt: dict | None = None, expected_sha256: str | None = None):
        self.path = Path(path)
        if expected_sha256 is not None and self.path.is_file() and file_sha256(self.path) != expected_sha256:
            raise CheckpointError(f"{self.path}: the file changed during the evaluation (sha256 differs from "
                                  f"{expected_sha256})")
        ckpt = load_checkpoint(self.path) if ckpt is None else ckpt
        self.algo = ckpt.get("algo")
        action_dim = int(action_space.shape[0]) if action_space is not None else ACTION_DIM
        arch = _field(self.path, ckpt, "architecture")
        if self.algo == "ppo":
            self._init_ppo(ckpt, arch, obs_space, action_dim)
        elif self.algo == "sac":
            self._init_sac(ckpt, arch, obs_space, action_dim)
        else:
            raise CheckpointError(f"{self.path}: field 'algo' is {self.algo!r}; this evaluator reads 'ppo' and 'sac' "
                                  "checkpoints")
        self.step_count = ckpt.get("step")

    # -------------------------------------------------------------------- recurrent PPO policy
    def _init_ppo(self, ckpt: dict, arch: dict, obs_space: gym.spaces.Dict, action_dim: int) -> None:
        from ..policy import ObsLayout, PolicyConfig, RecurrentActorCritic

        try:
            layout = ObsLayout.from_space(obs_space)
        except ValueError as e:
            raise CheckpointError(f"{self.path}: the evaluation env's observation space is unusable: {e}") from None
        saved_obs = _field(self.path, ckpt, "architecture", "obs")
        _compare(self.path, "observation spec", saved_obs, layout.signature())
        _compare(self.path, "action and task sizes",
                 {"action_dim": arch.get("action_dim"), "num_tasks": arch.get("num_tasks")},
                 {"action_dim": action_dim, "num_tasks": len(TASK_NAMES)})
        try:
            cfg = from_dict(PolicyConfig, _field(self.path, ckpt, "config", "policy"), f"{self.path}: config.policy")
        except ConfigError as e:
            raise CheckpointError(str(e)) from None
        net = RecurrentActorCritic(cfg, obs_space, action_dim, len(TASK_NAMES))
        check_architecture(self.path, arch, net.signature())
        load_weights(self.path, net, _field(self.path, ckpt, "model"))
        self.net = net.eval().requires_grad_(False)
        self.layout = layout
        self.keys = (*layout.image_keys, *layout.state_keys)
        self.task = torch.tensor([MAIN_TASK])
        self.reset()

    # -------------------------------------------------------------------- SAC actor
    def _init_sac(self, ckpt: dict, arch: dict, obs_space: gym.spaces.Dict, action_dim: int) -> None:
        from ..algos.sac import SquashedGaussianActor

        env_keys = sorted(obs_space.spaces)
        images = [k for k in env_keys if len(obs_space[k].shape) != 1]
        env_spec = {"obs_keys": env_keys, "obs_dim": sum(int(np.prod(obs_space[k].shape)) for k in env_keys),
                    "action_dim": action_dim}
        saved = {k: arch.get(k) for k in ("obs_keys", "obs_dim", "action_dim")}
        _compare(self.path, "observation spec", saved, env_spec)
        if images:
            raise CheckpointError(f"{self.path}: a SAC checkpoint reads state vectors only; the env has images {images}")
        hidden = arch.get("hidden")
        log_std = arch.get("log_std")
        if not isinstance(hidden, list) or not isinstance(log_std, list) or len(log_std) != 2:
            raise CheckpointError(f"{self.path}: architecture fields 'hidden' / 'log_std' are {hidden!r} / {log_std!r}")
        actor = SquashedGaussianActor(env_spec["obs_dim"], action_dim, hidden, *log_std)
        load_weights(self.path, actor, _field(self.path, ckpt, "agent", "actor"))
        self.actor = actor.eval().requires_grad_(False)
        self.keys = tuple(env_keys)
        self.reset()

    # -------------------------------------------------------------------- acting
    def reset(self, seed_words: tuple[int, ...] = (0,)) -> None:
        if self.algo == "ppo":
            self.hidden = self.net.initial_state(1)
            self.start = torch.ones(1, dtype=torch.bool)
            self.prev = torch.zeros(1, self.net.action_dim)

    def _tensors(self, obs: dict) -> dict[str, torch.Tensor]:
        missing = [k for k in self.keys if k not in obs]
        if missing:
            raise CheckpointError(f"{self.path}: the observation lacks keys {missing} the checkpoint reads")
        return {k: torch.as_tensor(np.asarray(obs[k], dtype=np.float32)).unsqueeze(0) for k in self.keys}

    @torch.no_grad()
    def act(self, obs: dict) -> np.ndarray:
        t = self._tensors(obs)
        if self.algo == "sac":
            mean, _ = self.actor.dist(torch.cat([t[k].reshape(1, -1) for k in self.keys], dim=-1))
            return torch.tanh(mean)[0].numpy().astype(np.float32)
        out = self.net.step(t, self.hidden, self.start, self.task, self.prev if self.net.cfg.prev_action else None)
        self.hidden = out.hidden
        self.start = torch.zeros(1, dtype=torch.bool)
        action = out.mean.clamp(-1.0, 1.0)
        self.prev = action
        return action[0].numpy().astype(np.float32)


def describe_checkpoint(path: Path | str) -> tuple[dict, dict]:
    """(the checkpoint loaded, its description for the result JSON); errors name the file."""
    path = Path(path)
    ckpt = load_checkpoint(path)
    desc = {"path": str(path), "sha256": file_sha256(path), "algo": ckpt.get("algo"), "step": ckpt.get("step"),
            "update": ckpt.get("update"), "architecture": ckpt.get("architecture"), "config": ckpt.get("config")}
    return ckpt, desc


def build_policy(spec: PolicySpec, env) -> RandomPolicy | OraclePolicy | CheckpointPolicy:
    """The policy of `spec` for one evaluation env (an `HPDGymEnv`)."""
    if spec.kind == "random":
        return RandomPolicy()
    if spec.kind == "oracle":
        return OraclePolicy(env)
    return CheckpointPolicy(spec.checkpoint, env.observation_space, env.action_space,
                            expected_sha256=spec.checkpoint_sha256)
