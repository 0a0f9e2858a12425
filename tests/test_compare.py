"""Comparing training runs' curves from their history files."""

from __future__ import annotations

import json

from hpd_rearrange.train.compare import main


def _run(path, successes):
    path.mkdir()
    rows = [{"step": 100 * (k + 1), "update": k + 1, "success": {"place": s}, "return": {"place": None if s is None else 2 * s}}
            for k, s in enumerate(successes)]
    (path / "history.json").write_text(json.dumps(rows))


def test_compare_writes_the_png_and_the_curves(tmp_path, capsys):
    _run(tmp_path / "a", [0.0, 0.1, 0.3])
    _run(tmp_path / "b", [None, 0.0])  # no episode ended yet at the first update
    out, js = tmp_path / "c.png", tmp_path / "c.json"
    assert main([f"{tmp_path / 'a'}=first", str(tmp_path / "b"), "--out", str(out), "--json", str(js)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    curves = json.loads(js.read_text())
    assert curves["first"]["place"]["success"] == [0.0, 0.1, 0.3] and curves["first"]["place"]["step"][-1] == 300
    assert curves["b"]["place"]["success"] == [None, 0.0]
    # --max-steps: every run cut at equal steps
    assert main([str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(out), "--json", str(js), "--max-steps", "200"]) == 0
    curves = json.loads(js.read_text())
    assert curves["a"]["place"]["step"] == [100, 200] and curves["b"]["place"]["step"] == [100, 200]


def test_a_folder_without_history_is_one_error_line(tmp_path, capsys):
    assert main([str(tmp_path), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "history.json" in err[0] and not (tmp_path / "x.png").exists()
