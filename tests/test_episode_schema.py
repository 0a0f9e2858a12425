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
