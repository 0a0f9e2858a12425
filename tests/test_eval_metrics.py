"""Leaderboard numbers from synthetic per-episode records: seed-wise mean ± std, All Episodes pooled
over both splits (Table III's 76% easy + 40% hard over 100 + 200 episodes = 52%), stage rates,
steps of successful episodes, collision counts, and the result document's schema."""

from __future__ import annotations

import copy
import json
import math

import pytest

from hpd_rearrange.eval.metrics import AggregationError, EpisodeRecord, aggregate, mean_std
from hpd_rearrange.eval.report import (
    ResultSchemaError,
    build_result,
    read_result,
    to_markdown,
    validate_result,
    write_result,
)

SIZES = {"easy": 100, "hard": 200}


def rec(split: str, k: int, seed: int, success: bool = False, steps: int = 1500, **kw) -> EpisodeRecord:
    fields = dict(reached_object=success, opened=success and split == "hard", picked=success, reached_goal=success,
                  placed=success, base_collisions=0, arm_collisions=0, drops=0)
    fields.update(kw)
    return EpisodeRecord(split=split, episode_index=k, episode_id=f"{split}_{k:05d}", difficulty=split, seed=seed,
                         success=success, steps=steps if not success else kw.get("steps", steps),
                         episode_return=0.0, **fields)


def grid(successes: dict[tuple[str, int], int], seeds=(0, 1, 2), sizes=SIZES, **kw) -> list[EpisodeRecord]:
    """successes[(split, seed)] = how many of the split's first episodes succeed for that seed."""
    return [rec(split, k, s, success=k < successes.get((split, s), 0), **kw)
            for split, n in sizes.items() for s in seeds for k in range(n)]


def test_all_episodes_pools_the_300_episodes_not_the_two_rates():
    records = grid({("easy", 0): 76, ("hard", 0): 80}, seeds=(0,))
    s = aggregate(records, ("easy", "hard"), (0,))
    assert s["easy"]["success"]["mean"] == pytest.approx(76.0)
    assert s["hard"]["success"]["mean"] == pytest.approx(40.0)
    assert s["all"]["success"]["mean"] == pytest.approx(52.0)  # (76 + 80) / 300, the paper's arithmetic
    assert s["all"]["episodes"] == 300 and s["easy"]["episodes"] == 100 and s["hard"]["episodes"] == 200
    assert s["all"]["success"]["std"] is None  # one seed: no spread to report


def test_mean_and_sample_std_over_seeds():
    # easy: 50, 60, 70 %; hard: 10, 20, 30 % -> All per seed (50+20)/300, (60+40)/300, (70+60)/300
    counts = {("easy", 0): 50, ("easy", 1): 60, ("easy", 2): 70, ("hard", 0): 20, ("hard", 1): 40, ("hard", 2): 60}
    s = aggregate(grid(counts), ("easy", "hard"), (0, 1, 2))
    assert s["easy"]["success"]["per_seed"] == pytest.approx([50.0, 60.0, 70.0])
    assert s["easy"]["success"]["mean"] == pytest.approx(60.0)
    assert s["easy"]["success"]["std"] == pytest.approx(10.0)  # sample std (ddof = 1)
    assert s["hard"]["success"]["mean"] == pytest.approx(20.0) and s["hard"]["success"]["std"] == pytest.approx(10.0)
    per_seed = [100 * 70 / 300, 100 * 100 / 300, 100 * 130 / 300]
    assert s["all"]["success"]["per_seed"] == pytest.approx(per_seed)
    m = sum(per_seed) / 3
    assert s["all"]["success"]["std"] == pytest.approx(math.sqrt(sum((v - m) ** 2 for v in per_seed) / 2))
    assert mean_std([1.0, None, 3.0])["mean"] == pytest.approx(2.0)


def test_stage_rates_steps_and_collisions():
    sizes = {"easy": 4, "hard": 4}
    records = []
    for s in (0, 1):
        records += [rec("easy", 0, s, success=True, steps=300 + s), rec("easy", 1, s, reached_object=True),
                    rec("easy", 2, s, base_collisions=4), rec("easy", 3, s, arm_collisions=2, drops=1)]
        records += [rec("hard", 0, s, success=True, steps=900), rec("hard", 1, s, opened=True, reached_object=True),
                    rec("hard", 2, s, opened=True, picked=True, reached_object=True), rec("hard", 3, s)]
    out = aggregate(records, tuple(sizes), (0, 1))
    assert out["easy"]["stages"]["reached_object"]["mean"] == pytest.approx(50.0)
    assert out["easy"]["stages"]["opened"]["mean"] is None  # easy episodes have nothing to open
    assert out["hard"]["stages"]["opened"]["mean"] == pytest.approx(75.0)
    assert out["all"]["stages"]["opened"]["mean"] == pytest.approx(75.0)  # over the hard episodes only
    assert out["all"]["stages"]["picked"]["mean"] == pytest.approx(100 * 3 / 8)
    assert out["all"]["stages"]["placed"]["mean"] == pytest.approx(25.0)
    assert out["easy"]["steps_success"] == {"mean": pytest.approx(300.5), "count": 2}
    assert out["all"]["steps_success"] == {"mean": pytest.approx((300 + 301 + 900 + 900) / 4), "count": 4}
    assert out["easy"]["per_episode"]["base_collisions"]["mean"] == pytest.approx(1.0)
    assert out["easy"]["per_episode"]["arm_collisions"]["mean"] == pytest.approx(0.5)
    assert out["all"]["per_episode"]["drops"]["mean"] == pytest.approx(1 / 8)
    none = aggregate([rec("easy", 0, 0)], ("easy",), (0,))
    assert none["easy"]["steps_success"] == {"mean": None, "count": 0}


def test_incomplete_or_duplicated_grids_are_errors():
    records = grid({}, seeds=(0, 1), sizes={"easy": 3, "hard": 2})
    with pytest.raises(AggregationError, match=r"split 'easy' seed 1: 1 episode\(s\) missing"):
        aggregate([r for r in records if not (r.split == "easy" and r.seed == 1 and r.episode_index == 2)],
                  ("easy", "hard"), (0, 1))
    with pytest.raises(AggregationError, match="recorded twice"):
        aggregate(records + records[:1], ("easy", "hard"), (0, 1))
    with pytest.raises(AggregationError, match="no records for split 'hard'"):
        aggregate([r for r in records if r.split == "easy"], ("easy", "hard"), (0, 1))
    with pytest.raises(AggregationError, match="seed 1"):
        aggregate(records, ("easy", "hard"), (0,))


# ------------------------------------------------------------------------------- result schema
def make_doc(records=None, seeds=(0, 1, 2), sizes=SIZES, horizon=1500, policy=None) -> dict:
    records = records if records is not None else grid({("easy", 0): 76, ("easy", 1): 75, ("easy", 2): 77,
                                                        ("hard", 0): 80, ("hard", 1): 78, ("hard", 2): 82},
                                                       seeds=seeds, sizes=sizes)
    splits = {s: {"path": f"episodes/{s}.json.gz", "sha256": "ab" * 32, "num_episodes": SIZES[s],
                  "num_easy": SIZES[s] if s == "easy" else 0, "num_hard": SIZES[s] if s == "hard" else 0,
                  "evaluated": n} for s, n in sizes.items()}
    config = {"splits": list(sizes), "seeds": list(seeds), "episodes_limit": None, "horizon": horizon,
              "grasp_mode": "magic", "obs_mode": "state", "camera_size": 128, "workers": 2, "video": 0}
    return build_result("SSD (Easy)", policy or {"kind": "random", "checkpoint": None}, config, splits, records, 12.0)


def test_result_document_schema_round_trip_and_markdown(tmp_path):
    doc = make_doc()
    assert doc["format"] == "hpd_rearrange.eval_result" and doc["version"] == 1
    assert set(doc) >= {"name", "created", "policy", "config", "run", "splits", "code", "summary", "episodes"}
    assert set(doc["code"]) == {"git_commit", "git_dirty", "package_version"}
    assert doc["run"] == {"standard": True, "reduced": []}
    assert len(doc["episodes"]) == 900
    assert doc["summary"]["all"]["success"]["mean"] == pytest.approx(100 * (76 + 75 + 77 + 80 + 78 + 82) / 900)
    md_path, js_path = write_result(tmp_path, doc)
    back = read_result(js_path)
    assert back["summary"] == json.loads(json.dumps(doc["summary"]))
    md = md_path.read_text()
    assert "| Method | All Episodes | Easy | Hard |" in md
    assert "| SSD (Easy) | 52.0 ± 1.0 | 76.0 ± 1.0 | 40.0 ± 1.0 |" in md
    assert "Reduced run" not in md
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave no temporaries


def test_reduced_runs_are_labelled():
    doc = make_doc(grid({}, seeds=(0,), sizes={"easy": 5}), seeds=(0,), sizes={"easy": 5}, horizon=20)
    assert doc["run"]["standard"] is False
    assert doc["run"]["reduced"] == ["easy: first 5 of 100 episodes", "hard split not evaluated",
                                     "1 seed (standard: 3)", "horizon 20 steps (standard: 1500)"]
    md = to_markdown(doc)
    assert md.count("**Reduced run**") == 1 and "| Method | All Episodes | Easy |" in md


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.pop("code"), "missing field 'code'"),
    (lambda d: d.update(format="other"), "field 'format' is 'other'"),
    (lambda d: d["splits"]["hard"].pop("sha256"), r"missing field splits\.hard\.'sha256'"),
    (lambda d: d["config"].update(horizon="1500"), r"field config\.'horizon' has type str"),
    (lambda d: d["summary"]["all"]["success"].update(mean=99.0), r"summary\.all' does not match"),
    (lambda d: d["splits"]["easy"].update(evaluated=99), "splits.easy.evaluated is 99, the records hold 100"),
    (lambda d: d["episodes"].pop(), r"field 'episodes': split 'hard' seed 2: 1 episode\(s\) missing"),
    (lambda d: d["episodes"][0].pop("steps"), r"missing fields \['steps'\]"),
])
def test_schema_violations_name_the_field(mutate, message):
    doc = copy.deepcopy(make_doc())
    mutate(doc)
    with pytest.raises(ResultSchemaError, match=message):
        validate_result(doc, "x.json")


def test_an_invalid_result_is_not_written(tmp_path):
    doc = make_doc()
    doc["summary"]["easy"]["success"]["mean"] = 1.0
    with pytest.raises(ResultSchemaError):
        write_result(tmp_path / "out", doc)
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())


def test_demo_curve_reads_the_demo_counts_of_bc_results(tmp_path, capsys):
    from hpd_rearrange.eval.demo_curve import main as curve_main

    paths = []
    for n, rates in ((200, (60, 20)), (50, (10, 0))):
        ck = {"path": f"runs/bc_{n}/last.pt", "sha256": "cd" * 32, "algo": "bc", "step": 1, "update": 1,
              "architecture": {}, "config": {}, "demos": {"train": n - n // 10, "val": n // 10, "transitions": 9}}
        recs = grid({("easy", 0): rates[0], ("hard", 0): 2 * rates[1]}, seeds=(0,))
        doc = make_doc(recs, seeds=(0,), policy={"kind": "checkpoint", "checkpoint": ck})
        _, js = write_result(tmp_path / f"r{n}", doc)
        paths.append(str(js))
    assert curve_main([*paths, "--out", str(tmp_path / "curve.png")]) == 0
    pts = json.loads((tmp_path / "curve.json").read_text())["points"]
    assert [p["demos"] for p in pts] == [50, 200] and [p["train_demos"] for p in pts] == [45, 180]
    assert pts[1]["success"]["easy"] == pytest.approx(60.0) and pts[1]["success"]["hard"] == pytest.approx(20.0)
    assert (tmp_path / "curve.png").stat().st_size > 1000
    _, rnd = write_result(tmp_path / "random", make_doc(seeds=(0,), records=grid({("easy", 0): 1, ("hard", 0): 1},
                                                                                   seeds=(0,))))
    capsys.readouterr()
    assert curve_main([str(rnd), "--out", str(tmp_path / "x.png")]) == 2
    assert "not a BC checkpoint" in capsys.readouterr().err
