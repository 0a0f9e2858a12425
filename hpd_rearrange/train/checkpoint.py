"""Checkpoints: the one module that knows their format — save, safe load, fields, acting policy.

A checkpoint is one file holding everything an exact resume needs, written atomically:

    format, version        FORMAT, VERSION (below)
    algo                   "ppo" | "sac" | "bc" (behaviour cloning: the PPO network, see bc_trainer.py)
    architecture           the signature that must match to load the weights (policy config,
                           observation layout, action and task counts; SAC: keys, sizes, widths)
    config                 the full TrainConfig as a plain dict
    step, update           environment steps and updates (SAC also: vstep, env steps per env)
    logger                 recent-success windows and the per-update history
    PPO: model, prior_model, learner (optimiser, scheduler, shuffling generator), world_size,
         rank_states (per rank: torch / CUDA / numpy / Python RNGs, the env's state when it can
         save one, the rollout carry: observation, recurrent state, episode starts, previous action)
    SAC: agent (actor, critics, targets, optimisers, temperature, prior), buffer (the replay
         buffer, or None), obs, env, rng, random_actions, pending (the log interval in progress)

A **policy file** (`save_policy_file`) is the acting policy alone: algo, architecture, the policy's
weights, step, update, config and `policy_only: true`; it is read like a checkpoint wherever a
policy is needed (evaluation, fine-tuning prior) and refused for a resume.

**Only plain data**: tensors, numbers, strings, bools, None, and lists / tuples / dicts of them.
`save_checkpoint` refuses anything else (naming the field), and `load_checkpoint` reads with
`torch.load(weights_only=True)`, which cannot run code from the file: a crafted file is an
error, not an exploit. RNG states are stored in that form (numpy's key as an int64 tensor,
Python's state as a list) and rebuilt on load.

Errors are one-line `CheckpointError`s naming the file (and the field, and both values, where
a checkpoint does not fit the run or the evaluation env).
"""

from __future__ import annotations

import io
import random
import re
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from ..contract import ACTION_DIM, TASK_NAMES
from ..io_utils import atomic_write_bytes, flatten_dict

if TYPE_CHECKING:
    import gymnasium as gym

FORMAT = "hpd_rearrange.checkpoint"
VERSION = 2  # 1: pickled numpy RNG state (not loadable as plain data); 2: plain data only
ALGOS = ("ppo", "sac", "bc")

# The fields each algorithm's checkpoint has (checked when a checkpoint is read for a resume).
PPO_FIELDS = ("architecture", "model", "prior_model", "learner", "step", "update", "world_size", "rank_states",
              "config", "logger")
SAC_FIELDS = ("architecture", "agent", "buffer", "step", "vstep", "update", "obs", "env", "rng", "random_actions",
              "pending", "config", "logger")


class CheckpointError(ValueError):
    """A checkpoint that cannot be used here (missing, corrupt, unsafe, other format or architecture)."""


# ---------------------------------------------------------------------------------------- plain data
_SCALARS = (bool, int, float, str, type(None))


def plain(obj: Any, where: str = "checkpoint") -> Any:
    """`obj` as checkpoint data: tensors moved to the CPU, numpy scalars as Python numbers,
    mappings as dicts; anything else is a TypeError naming the field (`where`)."""
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu()
    if type(obj) in _SCALARS:
        return obj
    if isinstance(obj, np.generic) and not isinstance(obj, np.object_):
        return obj.item()
    if isinstance(obj, Mapping):
        out = {}
        for k, v in obj.items():
            if type(k) not in (str, int):
                raise TypeError(f"{where}: key {k!r} ({type(k).__name__}) is not checkpoint data (str or int keys)")
            out[k] = plain(v, f"{where}.{k}")
        return out
    if type(obj) in (list, tuple):
        return type(obj)(plain(v, f"{where}[{i}]") for i, v in enumerate(obj))
    kind = f"{type(obj).__module__}.{type(obj).__qualname__}".removeprefix("builtins.")
    raise TypeError(f"{where}: {kind} is not checkpoint data (tensors, numbers, strings, bools, None, and "
                    "lists, tuples and dicts of them)")


def to_device(obj: Any, device: torch.device) -> Any:
    if isinstance(obj, torch.Tensor):
        return obj.to(device)
    if isinstance(obj, dict):
        return {k: to_device(v, device) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return type(obj)(to_device(v, device) for v in obj)
    return obj


def rng_state() -> dict:
    """torch, numpy, Python (and CUDA, when in use) global RNG states, as plain data."""
    kind, key, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss_next = random.getstate()
    state = {"torch": torch.get_rng_state(),
             "numpy": {"kind": str(kind), "key": torch.from_numpy(np.asarray(key, dtype=np.int64)), "pos": int(pos),
                       "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
             "python": [version, list(internal), gauss_next]}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state((n["kind"], n["key"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                         n["cached_gaussian"]))
    version, internal, gauss_next = state["python"]
    random.setstate((version, tuple(internal), gauss_next))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


# ---------------------------------------------------------------------------------------- save / load
def save_checkpoint(path: Path | str, payload: Mapping) -> None:
    """Write `payload` (plain data, see `plain`) with the format tag, atomically."""
    data = {"format": FORMAT, "version": VERSION, **plain(payload)}
    buf = io.BytesIO()
    torch.save(data, buf)
    atomic_write_bytes(path, buf.getvalue())


def save_ppo_checkpoint(path: Path | str, *, architecture: dict, model: dict, prior_model: dict | None,
                        learner: dict, step: int, update: int, world_size: int, rank_states: list[dict],
                        config: dict, logger: dict) -> None:
    save_checkpoint(path, {"algo": "ppo", "architecture": architecture, "model": model, "prior_model": prior_model,
                           "learner": learner, "step": step, "update": update, "world_size": world_size,
                           "rank_states": rank_states, "config": config, "logger": logger})


def save_sac_checkpoint(path: Path | str, *, architecture: dict, agent: dict, buffer: dict | None, step: int,
                        vstep: int, update: int, obs: torch.Tensor, env: dict | None, rng: dict,
                        random_actions: torch.Tensor, pending: dict, config: dict, logger: dict) -> None:
    save_checkpoint(path, {"algo": "sac", "architecture": architecture, "agent": agent, "buffer": buffer,
                           "step": step, "vstep": vstep, "update": update, "obs": obs, "env": env, "rng": rng,
                           "random_actions": random_actions, "pending": pending, "config": config,
                           "logger": logger})


def save_policy_file(path: Path | str, checkpoint: Path | str) -> None:
    """Write the acting policy of the checkpoint at `checkpoint` alone to `path`, atomically: its algo,
    architecture, policy weights (SAC actor / PPO network), step, update and config, flagged
    `policy_only` — no critics, optimisers, replay buffer or RNG states (the map-based system's SAC
    actor: ~1 MB against a ~200 MB checkpoint). It loads wherever a policy is read — evaluation,
    `finetune.prior`, `init_from` — with the same checks as the checkpoint, and cannot resume a run.
    The experiment queue keeps one per fine-tuning prior with the results, so a new machine
    fine-tunes from it instead of training the prior again."""
    ckpt = load_checkpoint(checkpoint)
    algo = ckpt.get("algo")
    if algo not in ALGOS:
        raise CheckpointError(f"{checkpoint}: field 'algo' is {algo!r}, expected one of {', '.join(ALGOS)}")
    policy = policy_weights(checkpoint, ckpt)
    weights = {"model": policy} if algo in ("ppo", "bc") else {"agent": {"actor": policy}}
    extra = {"demos": ckpt["demos"]} if ckpt.get("demos") is not None else {}
    save_checkpoint(path, {"algo": algo, "policy_only": True, "architecture": field(checkpoint, ckpt, "architecture"),
                           **weights, "step": ckpt.get("step"), "update": ckpt.get("update"),
                           "config": field(checkpoint, ckpt, "config"), **extra})


def _refused_global(message: str) -> str | None:
    """The class or function torch's weights-only unpickler refused to import, if that was it."""
    if "Weights only load failed" not in message:
        return None
    m = re.search(r"GLOBAL ([\w.]+)", message)
    return m.group(1) if m else None


def _short(e: Exception) -> str:
    """One line of an unpickling error (torch's weights-only messages are a page long)."""
    text = str(e)
    m = re.search(r"WeightsUnpickler error:\s*([^\n]+)", text)
    return " ".join((m.group(1) if m else text).split())[:300]


def load_checkpoint(path: Path | str) -> dict:
    """The checkpoint at `path`, read as plain data only (no code in the file runs)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        with warnings.catch_warnings():  # e.g. "Detected pickle protocol 4": the error below says enough
            warnings.simplefilter("ignore")
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means the same thing here
        refused = _refused_global(str(e))
        if refused is not None:
            raise CheckpointError(f"{path}: refused, nothing in it was run: it holds a {refused} object, and a "
                                  "checkpoint holds only tensors and plain data (files of checkpoint version 1, "
                                  "which held numpy RNG objects, are refused too)") from None
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(e).__name__}: {_short(e)})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not an hpd_rearrange checkpoint (format field: "
                              f"{ckpt.get('format') if isinstance(ckpt, dict) else type(ckpt).__name__!r})")
    if ckpt.get("version") != VERSION:
        raise CheckpointError(f"{path}: checkpoint version {ckpt.get('version')!r}, this code reads {VERSION}")
    return ckpt


# ---------------------------------------------------------------------------------------- fields
def field(path: Path | str, ckpt: dict, *keys: str):
    """ckpt[k0][k1]... or a CheckpointError naming the missing field."""
    value = ckpt
    for i, k in enumerate(keys):
        if not isinstance(value, dict) or k not in value:
            raise CheckpointError(f"{path}: checkpoint has no field {'.'.join(keys[:i + 1])!r}")
        value = value[k]
    return value


def require_algo(path: Path | str, ckpt: dict, algo: str, purpose: str) -> None:
    if ckpt.get("algo") != algo:
        raise CheckpointError(f"{path}: algo {ckpt.get('algo')!r} checkpoint, {purpose}")


def load_for_resume(path: Path | str, algo: str) -> dict:
    """A checkpoint to continue a run of `algo` from, with every field that needs."""
    ckpt = load_checkpoint(path)
    if ckpt.get("policy_only"):
        raise CheckpointError(f"{path}: a policy file (the acting policy's weights only, no optimiser, replay "
                              "buffer or RNG state) cannot resume a run; resume from the run's checkpoints/last.pt")
    require_algo(path, ckpt, algo, f"cannot resume a{'n' if algo == 'sac' else ''} {algo.upper()} run")
    for name in PPO_FIELDS if algo == "ppo" else SAC_FIELDS:
        field(path, ckpt, name)
    return ckpt


def progress(path: Path | str, ckpt: dict) -> tuple[int, int]:
    """(step, update) of a checkpoint."""
    return int(field(path, ckpt, "step")), int(field(path, ckpt, "update"))


def env_settings(path: Path | str, ckpt: dict) -> dict:
    """The observation settings the checkpoint was trained with (the evaluation env must match)."""
    env = field(path, ckpt, "config", "env")
    return {"obs_mode": env.get("obs_mode", "state"), "camera_size": int(env.get("camera_size", 128)),
            "waypoint_obs": bool(env.get("waypoint_obs", False))}


def describe(path: Path | str, ckpt: dict) -> dict:
    """What a result file records about the checkpoint it scored (a BC checkpoint: also its demo
    counts, train / val trajectories and transitions)."""
    out = {"algo": ckpt.get("algo"), "step": ckpt.get("step"), "update": ckpt.get("update"),
           "architecture": ckpt.get("architecture"), "config": ckpt.get("config")}
    if ckpt.get("demos") is not None:
        out["demos"] = ckpt["demos"]
    return out


def policy_weights(path: Path | str, ckpt: dict) -> dict:
    """The acting policy's weights: the PPO network, or the SAC actor."""
    return field(path, ckpt, "model") if ckpt.get("algo") in ("ppo", "bc") else field(path, ckpt, "agent", "actor")


def load_prior(path: Path | str, algo: str, signature: dict, ignore: tuple[str, ...] = (),
               ckpt: dict | None = None) -> dict:
    """A fine-tuning prior's policy weights (PPO network / SAC actor), checked against this run's
    architecture `signature` (but for the fields in `ignore`); `ckpt`: the file, already loaded."""
    ckpt = load_checkpoint(path) if ckpt is None else ckpt
    if not (algo == "ppo" and ckpt.get("algo") == "bc"):  # BC trains the PPO network: it serves as a prior
        require_algo(path, ckpt, algo, f"a {algo.upper()} policy prior is needed")
    check_architecture(path, field(path, ckpt, "architecture"), signature, ignore)
    return policy_weights(path, ckpt)


def check_architecture(path: Path | str, saved: dict, expected: dict, ignore: tuple[str, ...] = ()) -> None:
    """Raise CheckpointError listing every field where the saved architecture differs (top-level
    fields named in `ignore` are not compared)."""
    a = flatten_dict({k: v for k, v in saved.items() if k not in ignore})
    b = flatten_dict({k: v for k, v in expected.items() if k not in ignore})
    diffs = [f"{k}: checkpoint has {a.get(k, '<missing>')!r}, this run has {b.get(k, '<missing>')!r}"
             for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    if diffs:
        raise CheckpointError(f"{path}: checkpoint of another architecture — " + "; ".join(diffs))


# A SAC actor's bound on its pre-squash mean (`sac.max_abs_mean`): in the architecture only when set,
# so the checkpoints of earlier, unbounded runs keep their signature. A prior is read with the
# tighter of its own bound and the fine-tune's (`sac_trainer.tighter_bound`) and a resume may set one,
# so these comparisons leave the field out (see `sac_mean_bound`).
SAC_MEAN_BOUND = "max_abs_mean"


def sac_mean_bound(path: Path | str, arch: dict) -> float | None:
    """The bound on a SAC checkpoint's pre-squash mean (None: unbounded)."""
    bound = arch.get(SAC_MEAN_BOUND)
    if bound is None:
        return None
    if isinstance(bound, bool) or not isinstance(bound, (int, float)) or not bound > 0:
        raise CheckpointError(f"{path}: architecture field {SAC_MEAN_BOUND!r} is {bound!r}, expected a number > 0")
    return float(bound)


def load_sac_prior(path: Path | str, signature: dict) -> tuple[dict, float | None]:
    """A SAC prior's actor weights and its own mean bound, its architecture checked against this
    run's `signature` except for the bound."""
    ckpt = load_checkpoint(path)
    weights = load_prior(path, "sac", signature, ignore=(SAC_MEAN_BOUND,), ckpt=ckpt)
    return weights, sac_mean_bound(path, ckpt["architecture"])


def load_weights(path: Path | str, module: torch.nn.Module, state: dict) -> None:
    try:
        module.load_state_dict(state)
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not fit this model: {' '.join(str(e).split())}") from None


# ---------------------------------------------------------------------------------------- acting policy
def _compare(path: Path, what: str, saved: dict, env: dict) -> None:
    diffs = [f"{k}: checkpoint has {saved.get(k, '<missing>')!r}, the env has {env.get(k, '<missing>')!r}"
             for k in sorted(set(saved) | set(env)) if saved.get(k) != env.get(k)]
    if diffs:
        raise CheckpointError(f"{path}: the checkpoint's {what} differs from the evaluation env's — "
                              + "; ".join(diffs))


class ActingPolicy:
    """A checkpoint's policy acting deterministically on one task (the main task by default).

    PPO: the mean of the Gaussian under the task's id, the LSTM state (and the previous
    action, when the architecture feeds it back) reset by `reset()`. SAC: tanh of the actor's mean.
    `act(obs)` takes one observation (a dict of arrays) and returns a float32 action in [-1, 1].
    """

    def __init__(self, path: Path, algo: str, step: int | None, keys: tuple[str, ...], net=None, actor=None,
                 layout=None, task: str = "main"):
        self.path, self.algo, self.step, self.keys = path, algo, step, keys
        self.net, self.actor, self.layout = net, actor, layout
        self.task = torch.tensor([TASK_NAMES.index(task)])
        self.reset()

    def reset(self) -> None:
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
            mean, _ = self.actor.dist(self.layout.flatten(t))
            return torch.tanh(mean)[0].numpy().astype(np.float32)
        out = self.net.step(t, self.hidden, self.start, self.task, self.prev if self.net.cfg.prev_action else None)
        self.hidden = out.hidden
        self.start = torch.zeros(1, dtype=torch.bool)
        action = out.mean.clamp(-1.0, 1.0)
        self.prev = action
        return action[0].numpy().astype(np.float32)


def load_acting_policy(path: Path | str, obs_space: gym.spaces.Dict, action_dim: int = ACTION_DIM,
                       ckpt: dict | None = None, task: str = "main") -> ActingPolicy:
    """The policy of the checkpoint at `path` (or the already loaded `ckpt`), built for an env with
    `obs_space` and `action_dim`. Before any weight is loaded the checkpoint's observation spec,
    action size and task count are compared with the env's; a difference is a CheckpointError
    naming the file, the field and both values."""
    path = Path(path)
    ckpt = load_checkpoint(path) if ckpt is None else ckpt
    algo = ckpt.get("algo")
    if algo not in ALGOS:
        raise CheckpointError(f"{path}: field 'algo' is {algo!r}; this evaluator reads 'ppo', 'sac' and 'bc' checkpoints")
    if task not in TASK_NAMES:
        raise ValueError(f"task must be one of {TASK_NAMES}, got {task!r}")
    arch = field(path, ckpt, "architecture")
    step = ckpt.get("step")
    if algo in ("ppo", "bc"):  # BC trains the PPO network
        acting = _acting_ppo(path, ckpt, arch, obs_space, action_dim, step)
    else:
        acting = _acting_sac(path, ckpt, arch, obs_space, action_dim, step)
    acting.task = torch.tensor([TASK_NAMES.index(task)])
    return acting


def _acting_ppo(path: Path, ckpt: dict, arch: dict, obs_space, action_dim: int, step) -> ActingPolicy:
    from ..config import ConfigError, from_dict
    from ..policy import ObsLayout, PolicyConfig, RecurrentActorCritic

    try:
        layout = ObsLayout.from_space(obs_space)
    except ValueError as e:
        raise CheckpointError(f"{path}: the evaluation env's observation space is unusable: {e}") from None
    _compare(path, "observation spec", field(path, ckpt, "architecture", "obs"), layout.signature())
    _compare(path, "action and task sizes", {"action_dim": arch.get("action_dim"), "num_tasks": arch.get("num_tasks")},
             {"action_dim": action_dim, "num_tasks": len(TASK_NAMES)})
    try:
        cfg = from_dict(PolicyConfig, field(path, ckpt, "config", "policy"), f"{path}: config.policy")
    except ConfigError as e:
        raise CheckpointError(str(e)) from None
    net = RecurrentActorCritic(cfg, obs_space, action_dim, len(TASK_NAMES))
    check_architecture(path, arch, net.signature())
    load_weights(path, net, field(path, ckpt, "model"))
    return ActingPolicy(path, "ppo", step, (*layout.image_keys, *layout.state_keys),
                        net=net.eval().requires_grad_(False), layout=layout)


def load_sac_actor(path: Path | str, obs_space: gym.spaces.Dict, action_dim: int, ckpt: dict | None = None):
    """(actor, FlatLayout) of a SAC checkpoint, for an env with `obs_space` and `action_dim`: the
    checkpoint's observation spec and map encoder are compared with the env's first (a
    difference is a CheckpointError naming the file, the field and both values)."""
    from ..policy.sac_nets import FlatLayout, SquashedGaussianActor

    path = Path(path)
    ckpt = load_checkpoint(path) if ckpt is None else ckpt
    require_algo(path, ckpt, "sac", "a SAC actor is needed")
    arch = field(path, ckpt, "architecture")
    try:
        layout = FlatLayout.from_space(obs_space)
    except ValueError as e:
        raise CheckpointError(f"{path}: the evaluation env's observation space is unusable for a SAC actor: {e}") \
            from None
    env_spec = {"obs_keys": layout.signature()["obs_keys"], "obs_dim": layout.dim, "action_dim": action_dim,
                "map": None if layout.map_key is None else {"key": layout.map_key, "shape": list(layout.map_shape)}}
    _compare(path, "observation spec", {k: arch.get(k) for k in env_spec}, env_spec)
    hidden, log_std = arch.get("hidden"), arch.get("log_std")
    if not isinstance(hidden, list) or not isinstance(log_std, list) or len(log_std) != 2:
        raise CheckpointError(f"{path}: architecture fields 'hidden' / 'log_std' are {hidden!r} / {log_std!r}")
    net = {}
    if layout.map_key is not None:
        enc = arch.get("map_encoder")
        if not isinstance(enc, dict) or set(enc) != {"channels", "features", "first_stride"}:
            raise CheckpointError(f"{path}: architecture field 'map_encoder' is {enc!r}")
        net = {"map_channels": enc["channels"], "map_features": enc["features"], "map_first_stride": enc["first_stride"]}
    actor = SquashedGaussianActor(layout.dim, action_dim, hidden, *log_std, layout=layout, **net,
                                  max_abs_mean=sac_mean_bound(path, arch))
    load_weights(path, actor, field(path, ckpt, "agent", "actor"))
    return actor.eval().requires_grad_(False), layout


def _acting_sac(path: Path, ckpt: dict, arch: dict, obs_space, action_dim: int, step) -> ActingPolicy:
    actor, layout = load_sac_actor(path, obs_space, action_dim, ckpt)
    return ActingPolicy(path, "sac", step, tuple(sorted(obs_space.spaces)), actor=actor, layout=layout)
