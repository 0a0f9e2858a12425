"""Shipped scene files: write, read and verify SceneSpecs under `<data root>/scenes/<split>/`.

Each scene is one JSON file `<scene_id>.json`; `index.json` beside them lists every scene id with
its content hash. Episodes name a scene by id and hash, so a scene file that no longer matches
its hash is refused instead of silently changing what an episode means.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ..io_utils import atomic_write_text, data_root
from .spec import SCENE_SPLITS, SceneSpec, SpecError, scene_from_dict

INDEX_NAME = "index.json"


def scenes_dir(split: str, root: Path | None = None) -> Path:
    if split not in SCENE_SPLITS:
        raise ValueError(f"scene split must be one of {SCENE_SPLITS}, got {split!r}")
    return (root or data_root() / "scenes") / split


def write_scene_set(specs: list[SceneSpec], out_dir: Path) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    for spec in specs:
        atomic_write_text(out_dir / f"{spec.scene_id}.json", json.dumps(spec.to_dict(), sort_keys=True, indent=1) + "\n")
    index = {"scenes": [{"scene_id": s.scene_id, "hash": s.content_hash()} for s in specs]}
    atomic_write_text(out_dir / INDEX_NAME, json.dumps(index, indent=1) + "\n")
    return out_dir


def load_scene_file(path: Path, expected_hash: str | None = None) -> SceneSpec:
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise SpecError(f"{path}: scene file not found") from None
    except IsADirectoryError:
        raise SpecError(f"{path}: is a directory, expected a scene file (<scene_id>.json)") from None
    except OSError as e:
        raise SpecError(f"{path}: cannot read the scene file ({e.strerror or e})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise SpecError(f"{path}: not valid JSON ({e})") from e
    spec = scene_from_dict(data, source=str(path))
    if expected_hash is not None and spec.content_hash() != expected_hash:
        raise SpecError(
            f"{path}: scene {spec.scene_id!r} has content hash {spec.content_hash()!r} but "
            f"{expected_hash!r} was expected; the scene file changed since the episodes were made"
        )
    return spec


class SceneStore:
    """Lazily loads and caches the scenes of a data root; checks hashes against the index."""

    def __init__(self, root: Path | None = None):
        self.root = Path(root) if root is not None else data_root() / "scenes"
        self._cache: dict[str, SceneSpec] = {}
        self._hash: dict[str, str] = {}  # content hash of each cached scene, computed once
        self._index: dict[str, dict[str, str]] = {}

    def index(self, split: str) -> dict[str, str]:
        """scene id → hash for a split, as listed in its index.json."""
        if split not in self._index:
            path = scenes_dir(split, self.root) / INDEX_NAME
            try:
                data = json.loads(path.read_text())
                self._index[split] = {e["scene_id"]: e["hash"] for e in data["scenes"]}
            except FileNotFoundError:
                raise SpecError(f"{path}: scene index not found; generate it with "
                                f"`python -m hpd_rearrange.scenes generate --split {split}`") from None
            except OSError as e:
                raise SpecError(f"{path}: cannot read the scene index ({e.strerror or e})") from None
            except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as e:
                raise SpecError(f"{path}: malformed scene index ({e!r})") from e
        return self._index[split]

    def scene_hash(self, scene_id: str) -> str:
        self.get(scene_id)
        return self._hash[scene_id]

    def scene_ids(self, split: str) -> list[str]:
        return list(self.index(split))

    def get(self, scene_id: str, expected_hash: str | None = None) -> SceneSpec:
        split = scene_id.split("_", 1)[0]
        if split not in SCENE_SPLITS:
            raise SpecError(f"{self.root}: no scene {scene_id!r} (scene ids start with "
                            f"{' or '.join(f'{s}_' for s in SCENE_SPLITS)})")
        if scene_id not in self._cache:
            listed = self.index(split).get(scene_id)
            if listed is None:
                raise SpecError(f"{scenes_dir(split, self.root) / INDEX_NAME}: no scene {scene_id!r}")
            self._cache[scene_id] = load_scene_file(scenes_dir(split, self.root) / f"{scene_id}.json", listed)
            self._hash[scene_id] = listed  # load_scene_file verified it
        spec = self._cache[scene_id]
        if expected_hash is not None and self._hash[scene_id] != expected_hash:
            raise SpecError(
                f"scene {scene_id!r} in {self.root} has hash {self._hash[scene_id]!r}, the episode expects "
                f"{expected_hash!r}: the episode was made for a different version of this scene"
            )
        return spec


def default_store() -> SceneStore:
    return SceneStore(Path(os.environ["HPD_SCENES_DIR"]) if "HPD_SCENES_DIR" in os.environ else None)
