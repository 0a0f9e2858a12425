"""Where a task env's episodes come from: a split name or a file, loaded once per process."""

from __future__ import annotations

import functools
import gc
import os
from pathlib import Path

from ..episodes.schema import EPISODE_SPLITS, EpisodeDataset
from ..episodes.store import load_episodes, split_path


def resolve_episodes(episodes: str) -> Path:
    """A split name (train / easy / hard) or a path to an episode file."""
    return split_path(episodes) if episodes in EPISODE_SPLITS else Path(episodes)


@functools.lru_cache(maxsize=8)
def _cached_dataset(path: str, mtime: float) -> EpisodeDataset:
    # The loaded objects move to the garbage collector's permanent generation: ManiSkill runs
    # `gc.collect()` on every scene rebuild, and walking 11,791 episodes made that 0.2 s per reset.
    ds = load_episodes(path)
    gc.freeze()
    return ds


def episode_dataset(path: Path) -> EpisodeDataset:
    """The episode file at `path`, loaded once per process (reloaded if the file changes)."""
    return _cached_dataset(str(path), os.path.getmtime(path) if path.exists() else 0.0)
