"""Shipped episode splits: `<data root>/episodes/<split>.json.gz`, checked against their scenes."""

from __future__ import annotations

from pathlib import Path

from ..io_utils import data_root
from ..scenes.spec import SpecError
from ..scenes.store import SceneStore, default_store
from .schema import EPISODE_SPLITS, EpisodeDataset, load_dataset


def split_path(split: str, root: Path | None = None) -> Path:
    if split not in EPISODE_SPLITS:
        raise ValueError(f"episode split must be one of {EPISODE_SPLITS}, got {split!r}")
    return (root or data_root() / "episodes") / f"{split}.json.gz"


def verify_scenes(ds: EpisodeDataset, source: Path | str, store: SceneStore) -> None:
    """Every episode's scene exists and has the content hash the episode was made for."""
    for ep in ds.episodes:
        try:
            store.get(ep.scene_id, ep.scene_hash)
        except SpecError as e:
            raise SpecError(f"{source}: episode {ep.episode_id!r} field 'scene_hash': {e}") from e


def load_episodes(path: Path | str, store: SceneStore | None = None, check_scenes: bool = True) -> EpisodeDataset:
    ds = load_dataset(path)
    if check_scenes:
        verify_scenes(ds, path, store or default_store())
    return ds


def load_split(split: str, store: SceneStore | None = None) -> EpisodeDataset:
    return load_episodes(split_path(split), store)
