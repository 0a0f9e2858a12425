"""The leaderboard's episode splits, pinned by the SHA-256 of their files.

Scores are comparable only on the same episodes, so `eval/splits.json` records the hash of each
shipped evaluation split (`episodes/easy.json.gz`, `episodes/hard.json.gz`). Before anything
runs, the evaluator hashes the split files and compares; a file that differs is an error naming
the file and both hashes. If a split was regenerated on purpose (a generator fix), pin the new
files with `python -m hpd_rearrange.eval --pin-splits` and re-run the published rows
(`python -m hpd_rearrange.eval.leaderboard`): their results name the old hashes, so they are stale.

Every episode's scene is also checked against its content hash (`load_episodes`), which raises
`SpecError` naming the file, the episode and the field.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from ..episodes.store import load_episodes, split_path
from ..io_utils import atomic_write_text, data_relative, data_root

EVAL_SPLITS = ("easy", "hard")  # the leaderboard's splits, in table order
PINS_FORMAT = "hpd_rearrange.split_pins"


class SplitHashError(ValueError):
    """A split file whose SHA-256 is not the pinned one (or that has no pin)."""


def pins_path() -> Path:
    return data_root() / "eval" / "splits.json"


def file_sha256(path: Path | str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass(frozen=True)
class SplitInfo:
    name: str
    path: str
    sha256: str
    num_episodes: int
    num_easy: int
    num_hard: int

    def to_dict(self) -> dict:
        return {"path": self.path, "sha256": self.sha256, "num_episodes": self.num_episodes,
                "num_easy": self.num_easy, "num_hard": self.num_hard}


def read_pins(path: Path | None = None) -> dict[str, dict]:
    path = path or pins_path()
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise SplitHashError(f"{path}: the split pin file is missing; create it with "
                             "`python -m hpd_rearrange.eval --pin-splits`") from None
    except json.JSONDecodeError as e:
        raise SplitHashError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(data, dict) or data.get("format") != PINS_FORMAT or not isinstance(data.get("splits"), dict):
        raise SplitHashError(f"{path}: field 'format' must be {PINS_FORMAT!r} with a 'splits' mapping")
    return data["splits"]


def check_split(name: str, pins: dict[str, dict] | None = None) -> SplitInfo:
    """Hash the split's file, compare it with its pin, load it (scene hashes checked)."""
    if name not in EVAL_SPLITS:
        raise ValueError(f"split must be one of {EVAL_SPLITS}, got {name!r}")
    pins = read_pins() if pins is None else pins
    path = split_path(name)
    if not path.is_file():
        raise SplitHashError(f"{path}: episode split file not found")
    digest = file_sha256(path)
    pin = pins.get(name)
    if not isinstance(pin, dict) or "sha256" not in pin:
        raise SplitHashError(f"{pins_path()}: no pinned sha256 for split {name!r}; pin the shipped splits with "
                             "`python -m hpd_rearrange.eval --pin-splits`")
    if pin["sha256"] != digest:
        raise SplitHashError(f"{path}: sha256 {digest} differs from the pinned {pin['sha256']} in {pins_path()}: "
                             "this is not the leaderboard's split. If it was regenerated on purpose, pin it with "
                             "`python -m hpd_rearrange.eval --pin-splits` (published results then become stale)")
    ds = load_episodes(path)  # SpecError naming the episode when a scene does not match its hash
    n_hard = sum(e.difficulty == "hard" for e in ds.episodes)
    return SplitInfo(name, data_relative(path), digest, len(ds.episodes), len(ds.episodes) - n_hard, n_hard)


def pin_splits(names: tuple[str, ...] = EVAL_SPLITS) -> dict[str, dict]:
    """Write `eval/splits.json` with the current hash of each split file (loaded and checked first)."""
    splits = {}
    for name in names:
        path = split_path(name)
        ds = load_episodes(path)
        splits[name] = {"file": data_relative(path), "sha256": file_sha256(path), "episodes": len(ds.episodes)}
    atomic_write_text(pins_path(), json.dumps({"format": PINS_FORMAT, "splits": splits}, indent=1) + "\n")
    return splits
