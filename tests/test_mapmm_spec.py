"""Map-based episode specs: deterministic generation, strict loading, pinned evaluation sets."""

from __future__ import annotations

import dataclasses
import gzip
import json
import shutil

import pytest

from hpd_rearrange.mapmm.generator import generate_dataset, generate_episode
from hpd_rearrange.mapmm.spec import (
    MapDataset,
    dataset_to_bytes,
    eval_set_path,
    load_dataset,
    load_eval_set,
    pins_path,
    save_dataset,
    write_pins,
)
from hpd_rearrange.scenes.spec import SpecError


def test_generation_is_deterministic_and_seed_dependent():
    a = dataset_to_bytes(generate_dataset("task2", 3, 5))
    b = dataset_to_bytes(generate_dataset("task2", 3, 5))
    c = dataset_to_bytes(generate_dataset("task2", 3, 6))
    assert a == b and a != c
    assert generate_episode("pick", 4, 0) == generate_episode("pick", 4, 0)
    with pytest.raises(ValueError, match="task must be one of"):
        generate_episode("fly", 0, 0)


def test_task_goal_sequences():
    t1, t2 = generate_episode("task1", 0, 3), generate_episode("task2", 0, 3)
    assert [g.name for g in t1.goals] == ["pick", "place"] and t1.door is None
    assert [g.name for g in t2.goals] == ["pick", "door_grasp", "door_open", "place"] and t2.door is not None
    assert len(t2.goals[2].via) >= 10  # the handle's arc
    assert [g.name for g in generate_episode("open", 0, 3).goals] == ["door_grasp", "door_open"]


def test_round_trip(tmp_path):
    ds = generate_dataset("task1", 2, 9)
    save_dataset(ds, tmp_path / "t.json.gz")
    back = load_dataset(tmp_path / "t.json.gz")
    assert back.episodes == ds.episodes and back.task == "task1" and back.seed == 9


def _write_raw(path, data):
    path.write_bytes(gzip.compress(json.dumps(data).encode()))


def test_corrupt_and_tampered_files_name_file_and_field(tmp_path):
    ds = generate_dataset("task1", 2, 9)
    good = tmp_path / "good.json.gz"
    save_dataset(ds, good)
    trunc = tmp_path / "trunc.json.gz"
    trunc.write_bytes(good.read_bytes()[:100])
    with pytest.raises(SpecError, match=r"trunc\.json\.gz: not a complete gzip stream"):
        load_dataset(trunc)
    data = json.loads(gzip.decompress(good.read_bytes()))
    bad = json.loads(json.dumps(data))
    bad["episodes"][1]["boxes"][0]["kind"] = "lava"
    p = tmp_path / "kind.json.gz"
    _write_raw(p, bad)
    with pytest.raises(SpecError, match=r"kind\.json\.gz: episode 'task1-s9-000001'.*boxes\[0\]\.kind.*'lava'"):
        load_dataset(p)
    bad = json.loads(json.dumps(data))
    bad["episodes"][0]["robot_start"][0] = "1.0"
    p = tmp_path / "type.json.gz"
    _write_raw(p, bad)
    with pytest.raises(SpecError, match=r"type\.json\.gz: episode 'task1-s9-000000'.*robot_start\[0\]"):
        load_dataset(p)
    bad = json.loads(json.dumps(data))
    bad["episodes"][0]["goals"][0]["pose"][2] = float("nan")
    p = tmp_path / "nan.json"
    p.write_bytes(gzip.compress(json.dumps(bad).encode()))  # json.dumps writes NaN
    with pytest.raises(SpecError, match=r"nan\.json: episode 'task1-s9-000000'.*goals\[0\]\.pose\[2\]"):
        load_dataset(p)
    bad = json.loads(json.dumps(data))
    bad["version"] = 7
    p = tmp_path / "ver.json.gz"
    _write_raw(p, bad)
    with pytest.raises(SpecError, match=r"ver\.json\.gz: field 'version' is 7"):
        load_dataset(p)
    bad = json.loads(json.dumps(data))
    bad["episodes"][0]["unknown_field"] = 1
    p = tmp_path / "unk.json.gz"
    _write_raw(p, bad)
    with pytest.raises(SpecError, match=r"unk\.json\.gz.*unknown_field: unknown key"):
        load_dataset(p)


def test_shipped_eval_sets_are_pinned():
    for task in ("task1", "task2"):
        ds = load_eval_set(task)
        assert len(ds.episodes) == 100 and ds.task == task
        assert ds.seed not in (0,)  # distinct from training's seed family


def test_tampered_eval_set_fails_the_hash_check(tmp_path):
    root = tmp_path / "mapmm"
    (root / "episodes").mkdir(parents=True)
    for task in ("task1", "task2"):
        shutil.copy(eval_set_path(task), eval_set_path(task, root))
    shutil.copy(pins_path(), pins_path(root))
    assert len(load_eval_set("task1", root).episodes) == 100
    ds = load_dataset(eval_set_path("task1", root))
    ep0 = ds.episodes[0]
    moved = dataclasses.replace(ep0, robot_start=(ep0.robot_start[0] + 0.01, *ep0.robot_start[1:]))
    save_dataset(MapDataset(ds.task, ds.seed, [moved, *ds.episodes[1:]], ds.generator), eval_set_path("task1", root))
    with pytest.raises(SpecError, match=r"task1\.json\.gz: field 'sha256' is [0-9a-f]{64}, the pinned value"):
        load_eval_set("task1", root)
    write_pins(root=root)  # re-pinning on purpose accepts it
    assert load_eval_set("task1", root).episodes[0].robot_start == moved.robot_start
