"""The reward-alignment table (oracle vs random returns per task)."""

from __future__ import annotations

import pytest

from hpd_rearrange.eval.alignment import alignment_row, to_markdown


def _doc(returns, success_pct):
    return {"episodes": [{"episode_return": r} for r in returns], "summary": {"all": {"success": {"mean": success_pct}}}}


def test_row_and_table():
    row = alignment_row("pick", _doc([10.0, 12.0], 100.0), _doc([-1.0, -3.0], 0.0))
    assert row["oracle_return"] == 11.0 and row["random_return"] == -2.0
    assert row["random_return_std"] == pytest.approx(2 ** 0.5)
    assert row["gap_in_random_std"] == pytest.approx(13.0 / 2 ** 0.5)
    md = to_markdown([row], "note")
    assert "| pick | 2 | 11.00 ± 1.41 | -2.00 ± 1.41 | 9.2 | 100.0 | 0.0 |" in md
