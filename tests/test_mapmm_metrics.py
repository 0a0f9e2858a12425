"""AIKF / ABC / TCR / PSR on hand-made episode records, mean ± std over runs, Table I's layout."""

from __future__ import annotations

import pytest

from hpd_rearrange.mapmm.metrics import episode_metrics, summarize_runs, table_markdown


def rec(ik, bc, done):
    return {"ik_failures": ik, "base_collisions": bc, "completed": done}


def test_metrics_on_hand_made_records():
    records = [rec(0, 0, True), rec(3, 0, True), rec(0, 2, True), rec(20, 1, False), rec(21, 0, True)]
    m = episode_metrics(records)
    assert m["AIKF"] == pytest.approx((0 + 3 + 0 + 20 + 21) / 5)
    assert m["ABC"] == pytest.approx(3 / 5)
    # completed with ≤ 20 of each: the first three (the 21-failure record exceeds the limit)
    assert m["TCR"] == pytest.approx(60.0)
    assert m["PSR"] == pytest.approx(20.0)  # only the perfect one


def test_runs_mean_and_std_and_table():
    runs = [[rec(0, 0, True), rec(2, 0, False)], [rec(0, 0, True), rec(0, 0, True)], [rec(4, 2, False), rec(0, 0, True)]]
    s = summarize_runs(runs)
    assert s["TCR"]["mean"] == pytest.approx((50 + 100 + 50) / 3)
    assert s["PSR"]["std"] == pytest.approx(23.5702, abs=1e-3)
    assert s["runs"] == 3
    md = table_markdown({"N²M²": {"task1": s}})
    lines = md.strip().splitlines()
    assert lines[0].startswith("| Method | Task 1 AIKF↓ | Task 1 ABC↓ | Task 1 TCR↑ | Task 1 PSR↑ | Task 2 AIKF↓")
    assert "| N²M² | 1.00 ± 0.82 | 0.33 ± 0.47 | 67 ± 24 | 67 ± 24 | – | – | – | – |" in md


def test_bad_records():
    with pytest.raises(ValueError, match="no episode records"):
        episode_metrics([])
    with pytest.raises(ValueError, match="record 1: missing field 'completed'"):
        episode_metrics([rec(0, 0, True), {"ik_failures": 0, "base_collisions": 0}])
    with pytest.raises(ValueError, match="record 0: field 'ik_failures' is -1"):
        episode_metrics([rec(-1, 0, True)])
