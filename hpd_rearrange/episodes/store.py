"""Shipped episode splits: `<data root>/episodes/<split>.json.gz`, checked against their scenes."""

from __future__ import annotations

from pathlib import Path

from ..io_utils import data_root
from ..scenes.spec import SceneSpec, SpecError
from ..scenes.store import SceneStore, default_store
from .schema import EPISODE_SPLITS, EpisodeDataset, EpisodeSpec, load_dataset


def split_path(split: str, root: Path | None = None) -> Path:
    if split not in EPISODE_SPLITS:
        raise ValueError(f"episode split must be one of {EPISODE_SPLITS}, got {split!r}")
    return (root or data_root() / "episodes") / f"{split}.json.gz"


def verify_scenes(ds: EpisodeDataset, source: Path | str, store: SceneStore) -> None:
    """Every episode's scene exists and has the content hash the episode was made for, and every
    receptacle, surface and container link the episode names exists in that scene."""
    for ep in ds.episodes:
        where = f"{source}: episode {ep.episode_id!r}"
        try:
            store.get(ep.scene_id)
        except SpecError as e:
            raise SpecError(f"{where} field 'scene_id': {e}") from e
        try:
            spec = store.get(ep.scene_id, ep.scene_hash)
        except SpecError as e:
            raise SpecError(f"{where} field 'scene_hash': {e}") from e
        check_references(ep, spec, where)


def check_references(ep: EpisodeSpec, spec: SceneSpec, where: str) -> None:
    """The receptacles (and their surfaces and links) `ep` refers to exist in `spec`, else a SpecError."""
    receptacles = {r.id: r for r in spec.receptacles}
    refs = [("target", ep.target.receptacle, ep.target.surface), ("goal", ep.goal.receptacle, ep.goal.surface)]
    refs += [(f"distractors[{k}]", d.receptacle, d.surface) for k, d in enumerate(ep.distractors)]
    for name, rid, sid in refs:
        rec = receptacles.get(rid)
        if rec is None:
            raise SpecError(f"{where}: field '{name}.receptacle' is {rid!r}, not a receptacle of scene "
                            f"{spec.scene_id!r} (it has {', '.join(sorted(receptacles))})")
        if sid not in {s.id for s in rec.surfaces}:
            raise SpecError(f"{where}: field '{name}.surface' is {sid!r}, not a surface of receptacle {rid!r} "
                            f"in scene {spec.scene_id!r} (it has {', '.join(s.id for s in rec.surfaces)})")
    c = ep.container
    if c is not None:
        rec = receptacles.get(c.receptacle)
        if rec is None or not rec.articulated:
            raise SpecError(f"{where}: field 'container.receptacle' is {c.receptacle!r}, not an articulated "
                            f"receptacle of scene {spec.scene_id!r}")
        if c.link not in {lk.name for lk in rec.links}:
            raise SpecError(f"{where}: field 'container.link' is {c.link!r}, not a link of receptacle "
                            f"{c.receptacle!r} (it has {', '.join(lk.name for lk in rec.links)})")


def load_episodes(path: Path | str, store: SceneStore | None = None, check_scenes: bool = True) -> EpisodeDataset:
    ds = load_dataset(path)
    if check_scenes:
        verify_scenes(ds, path, store or default_store())
    return ds


def load_split(split: str, store: SceneStore | None = None) -> EpisodeDataset:
    return load_episodes(split_path(split), store)
