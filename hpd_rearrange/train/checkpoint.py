"""Checkpoints: one file holding everything an exact resume needs, written atomically.

Contents: format tag and version, the algorithm, the architecture signature (policy config,
observation layout, action and task counts), model weights, learner state (optimiser,
scheduler, shuffling generator), per-rank state (torch / CUDA / numpy / Python RNGs, the
environment's state when it can save one, the rollout carry: last observation, recurrent
state, episode-start flags), the full config, the step and update counts, and the logger's
history. Loading one of another architecture is an error naming the file and the fields.
"""

from __future__ import annotations

import io
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..io_utils import atomic_write_bytes

FORMAT = "hpd_rearrange.checkpoint"
VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that cannot be used here (missing, corrupt, other format or architecture)."""


def rng_state() -> dict:
    state = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def to_cpu(obj: Any) -> Any:
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu()
    if isinstance(obj, dict):
        return {k: to_cpu(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return type(obj)(to_cpu(v) for v in obj)
    return obj


def to_device(obj: Any, device: torch.device) -> Any:
    if isinstance(obj, torch.Tensor):
        return obj.to(device)
    if isinstance(obj, dict):
        return {k: to_device(v, device) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return type(obj)(to_device(v, device) for v in obj)
    return obj


def save_checkpoint(path: Path | str, payload: dict) -> None:
    buf = io.BytesIO()
    torch.save({"format": FORMAT, "version": VERSION, **to_cpu(payload)}, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: Path | str) -> dict:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means the same thing here
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not an hpd_rearrange checkpoint (format field: "
                              f"{ckpt.get('format') if isinstance(ckpt, dict) else type(ckpt).__name__!r})")
    if ckpt.get("version") != VERSION:
        raise CheckpointError(f"{path}: checkpoint version {ckpt.get('version')!r}, this code reads {VERSION}")
    return ckpt


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): d}


def check_architecture(path: Path | str, saved: dict, expected: dict) -> None:
    """Raise CheckpointError listing every field where the saved architecture differs."""
    a, b = _flatten(saved), _flatten(expected)
    diffs = [f"{k}: checkpoint has {a.get(k, '<missing>')!r}, this run has {b.get(k, '<missing>')!r}"
             for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    if diffs:
        raise CheckpointError(f"{path}: checkpoint of another architecture — " + "; ".join(diffs))


def load_weights(path: Path | str, module: torch.nn.Module, state: dict) -> None:
    try:
        module.load_state_dict(state)
    except RuntimeError as e:
        raise CheckpointError(f"{path}: weights do not fit this model: {e}") from None
