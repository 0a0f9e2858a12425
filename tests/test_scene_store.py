"""Shipped scene files: they match their index hashes and today's generator; bad files are refused clearly."""

from __future__ import annotations

import json

import pytest

from hpd_rearrange.scenes.generator import DEFAULT_SCENE_COUNTS, generate_scene
from hpd_rearrange.scenes.spec import SpecError
from hpd_rearrange.scenes.store import SceneStore, load_scene_file, scenes_dir, write_scene_set


@pytest.mark.parametrize("split", ["train", "val"])
def test_shipped_scenes_match_index_and_regenerate_identically(split):
    store = SceneStore()
    ids = store.scene_ids(split)
    assert len(ids) == DEFAULT_SCENE_COUNTS[split]
    for k, sid in enumerate(sorted(ids)):
        spec = store.get(sid)  # checks the index hash
        if split == "val" or k % 8 == 0:
            regenerated = generate_scene(split, spec.index, spec.seed)
            assert regenerated.to_json() == spec.to_json(), sid


def test_changed_scene_file_is_refused(tmp_path):
    spec = generate_scene("val", 0)
    out = write_scene_set([spec], tmp_path / "val")
    path = out / f"{spec.scene_id}.json"
    data = json.loads(path.read_text())
    data["receptacles"][0]["pose"][0] += 0.5
    path.write_text(json.dumps(data))
    with pytest.raises(SpecError, match="content hash"):
        SceneStore(tmp_path).get(spec.scene_id)


def test_malformed_scene_names_file_scene_and_field(tmp_path):
    spec = generate_scene("val", 1)
    data = spec.to_dict()
    del data["receptacles"][0]["footprint"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(SpecError) as e:
        load_scene_file(bad)
    assert str(bad) in str(e.value) and "val_0001" in str(e.value) and "footprint" in str(e.value)
    data = spec.to_dict()
    data["receptacles"][0]["kind"] = "sofa"
    bad.write_text(json.dumps(data))
    with pytest.raises(SpecError, match="'kind' is 'sofa'"):
        load_scene_file(bad)
    data["version"] = 99
    bad.write_text(json.dumps(data))
    with pytest.raises(SpecError, match="version"):
        load_scene_file(bad)
    bad.write_text("{not json")
    with pytest.raises(SpecError, match="not valid JSON"):
        load_scene_file(bad)


def test_unknown_scene_id_and_split():
    with pytest.raises(SpecError, match="val_0999"):
        SceneStore().get("val_0999")
    with pytest.raises(ValueError, match="split"):
        scenes_dir("test")


@pytest.mark.parametrize("path,value", [(("receptacles", 0, "pose", 0), float("nan")),
                                        (("walls", 2, "half_size", 1), float("inf")),
                                        (("generator", "config", "door_zone_depth"), float("nan"))])
def test_non_finite_numbers_are_refused(tmp_path, path, value):
    data = json.loads(generate_scene("val", 1).to_json())
    part = data
    for key in path[:-1]:
        part = part[key]
    part[path[-1]] = value
    bad = tmp_path / "nan.json"
    bad.write_text(json.dumps(data))  # json writes NaN / Infinity, and json reads them back
    with pytest.raises(SpecError) as e:
        load_scene_file(bad)
    dotted = "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in path).lstrip(".")
    assert str(bad) in str(e.value) and "val_0001" in str(e.value) and f"'{dotted}'" in str(e.value)


def test_scene_path_that_is_a_directory_and_a_bad_id(tmp_path):
    with pytest.raises(SpecError, match="is a directory"):
        load_scene_file(tmp_path)
    with pytest.raises(SpecError, match="'kitchen_7'"):
        SceneStore().get("kitchen_7")
