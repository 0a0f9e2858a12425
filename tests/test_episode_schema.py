"""Episode file loading: every kind of bad input names the file, the episode and the field."""

from __future__ import annotations

import gzip
import json
import os
from pathlib import Path

import pytest

from hpd_rearrange.episodes.schema import load_dataset, save_dataset
from hpd_rearrange.episodes.store import load_episodes, split_path
from hpd_rearrange.scenes.spec import SpecError

SHIPPED = split_path("hard")


@pytest.fixture()
def raw():
    return json.loads(gzip.decompress(SHIPPED.read_bytes()))


def _write(path: Path, data) -> Path:
    path.write_bytes(gzip.compress(json.dumps(data).encode()))
    return path


def test_round_trip_is_byte_identical(tmp_path):
    ds = load_dataset(SHIPPED)
    save_dataset(ds, tmp_path / "copy.json.gz")
    assert (tmp_path / "copy.json.gz").read_bytes() == SHIPPED.read_bytes()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp file left behind


def test_truncated_gzip(tmp_path):
    p = tmp_path / "cut.json.gz"
    p.write_bytes(SHIPPED.read_bytes()[:500])
    with pytest.raises(SpecError, match=r"cut\.json\.gz.*truncated or corrupt"):
        load_dataset(p)


def test_json_error(tmp_path):
    p = tmp_path / "bad.json.gz"
    p.write_bytes(gzip.compress(b'{"format": "hpd_rearrange.episodes", "episodes": [}'))
    with pytest.raises(SpecError, match=r"bad\.json\.gz: invalid JSON"):
        load_dataset(p)


def test_missing_field_names_episode_and_field(tmp_path, raw):
    del raw["episodes"][3]["goal"]["receptacle"]
    p = _write(tmp_path / "missing.json.gz", raw)
    with pytest.raises(SpecError) as e:
        load_dataset(p)
    msg = str(e.value)
    assert "missing.json.gz" in msg and raw["episodes"][3]["episode_id"] in msg and "goal.receptacle" in msg


def test_wrong_type_names_field(tmp_path, raw):
    raw["episodes"][0]["robot_start"] = "kitchen"
    p = _write(tmp_path / "type.json.gz", raw)
    with pytest.raises(SpecError, match="robot_start"):
        load_dataset(p)


def test_unknown_object_kind(tmp_path, raw):
    raw["episodes"][5]["distractors"][0]["kind"] = "teapot"
    p = _write(tmp_path / "kind.json.gz", raw)
    with pytest.raises(SpecError) as e:
        load_dataset(p)
    assert "distractors[0].kind" in str(e.value) and "'teapot'" in str(e.value)
    assert raw["episodes"][5]["episode_id"] in str(e.value)


def test_version_mismatch_file_and_episode(tmp_path, raw):
    raw["version"] = 2
    with pytest.raises(SpecError, match="'version' is 2"):
        load_dataset(_write(tmp_path / "v.json.gz", raw))
    raw["version"] = 1
    raw["episodes"][7]["version"] = 0
    with pytest.raises(SpecError, match=r"hard_00007.*'version' is 0"):
        load_dataset(_write(tmp_path / "v2.json.gz", raw))


def test_wrong_format_and_duplicate_ids(tmp_path, raw):
    fmt = dict(raw, format="something-else")
    with pytest.raises(SpecError, match="'format'"):
        load_dataset(_write(tmp_path / "f.json.gz", fmt))
    raw["episodes"][1]["episode_id"] = raw["episodes"][0]["episode_id"]
    with pytest.raises(SpecError, match="appears twice"):
        load_dataset(_write(tmp_path / "d.json.gz", raw))


def test_hard_episode_without_container(tmp_path, raw):
    raw["episodes"][2]["container"] = None
    with pytest.raises(SpecError, match="'container' is null"):
        load_dataset(_write(tmp_path / "c.json.gz", raw))


def test_scene_hash_mismatch_is_an_error(tmp_path, raw):
    raw["episodes"][4]["scene_hash"] = "0" * 16
    p = _write(tmp_path / "hash.json.gz", raw)
    with pytest.raises(SpecError) as e:
        load_episodes(p)
    assert "hash.json.gz" in str(e.value) and "scene_hash" in str(e.value) and "hard_00004" in str(e.value)


def test_interrupted_write_keeps_the_old_file(tmp_path, monkeypatch):
    ds = load_dataset(SHIPPED)
    target = tmp_path / "out.json.gz"
    target.write_bytes(b"old")

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        save_dataset(ds, target)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.json.gz"]


@pytest.mark.parametrize("field,value", [("pose", float("nan")), ("pose", float("-inf"))])
def test_non_finite_numbers_are_refused(tmp_path, raw, field, value):
    raw["episodes"][3]["target"][field] = [value] * 7
    with pytest.raises(SpecError) as e:
        load_dataset(_write(tmp_path / "nan.json.gz", raw))
    msg = str(e.value)
    assert "nan.json.gz" in msg and "hard_00003" in msg and "target.pose[0]" in msg and repr(value) in msg


def test_non_finite_number_outside_the_episodes(tmp_path, raw):
    raw["stats"]["rejection_rate"] = float("nan")
    with pytest.raises(SpecError, match=r"s\.json\.gz: field 'stats\.rejection_rate' is nan"):
        load_dataset(_write(tmp_path / "s.json.gz", raw))


def test_robot_start_string_names_field_and_value(tmp_path, raw):
    raw["episodes"][0]["robot_start"] = "abc"
    with pytest.raises(SpecError) as e:
        load_dataset(_write(tmp_path / "abc.json.gz", raw))
    assert str(e.value).endswith("episode 'hard_00000': robot_start: expected a list, got 'abc'")


def test_numbers_must_be_json_numbers(tmp_path, raw):
    raw["episodes"][1]["robot_start"] = ["1.0", 2.0, 0.5]  # the config loader's lenient string → float is off
    with pytest.raises(SpecError, match=r"hard_00001.*robot_start\[0\]: expected float, got '1.0'"):
        load_dataset(_write(tmp_path / "str.json.gz", raw))
    raw["episodes"][1]["robot_start"] = [1.0, 2.0, 0.5]
    raw["episodes"][1]["index"] = 1.0
    with pytest.raises(SpecError, match=r"hard_00001.*index: expected int, got 1\.0"):
        load_dataset(_write(tmp_path / "int.json.gz", raw))


def test_missing_field_in_an_optional_part(tmp_path, raw):
    del raw["episodes"][2]["container"]["joint"]
    with pytest.raises(SpecError, match=r"hard_00002.*container\.joint: missing"):
        load_dataset(_write(tmp_path / "cj.json.gz", raw))


def test_zero_episodes_and_directory(tmp_path, raw):
    raw["episodes"] = []
    with pytest.raises(SpecError, match=r"zero\.json\.gz: field 'episodes' is an empty list"):
        load_dataset(_write(tmp_path / "zero.json.gz", raw))
    with pytest.raises(SpecError, match="is a directory"):
        load_dataset(tmp_path)


@pytest.mark.parametrize("where,field,value", [
    (("goal",), "receptacle", "sofa_9"),
    (("target",), "receptacle", "bathtub_0"),
    (("target",), "surface", "roof"),
    (("distractors", 0), "receptacle", "piano_0"),
    (("container",), "receptacle", "table_0"),  # exists, but is not articulated
    (("container",), "link", "lid"),
])
def test_references_into_the_scene_are_checked(tmp_path, raw, where, field, value):
    part = raw["episodes"][4]
    for key in where:
        part = part[key]
    part[field] = value
    p = _write(tmp_path / "ref.json.gz", raw)
    load_dataset(p)  # the file itself is well formed ...
    with pytest.raises(SpecError) as e:  # ... but names something its scene does not have
        load_episodes(p)
    dotted = ".".join(where[:1]) + (f"[{where[1]}]" if len(where) > 1 else "") + f".{field}"
    msg = str(e.value)
    assert "ref.json.gz" in msg and "hard_00004" in msg and f"'{dotted}'" in msg and repr(value) in msg


def test_unknown_scene_id(tmp_path, raw):
    raw["episodes"][9]["scene_id"] = "kitchen_7"
    with pytest.raises(SpecError, match=r"sid\.json\.gz: episode 'hard_00009' field 'scene_id'.*'kitchen_7'"):
        load_episodes(_write(tmp_path / "sid.json.gz", raw))
