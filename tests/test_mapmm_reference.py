"""The scripted reference solves short episodes, and the CLI's bad-input convention."""

from __future__ import annotations

import subprocess
import sys

import torch

from hpd_rearrange.mapmm.generator import generate_episode
from hpd_rearrange.mapmm.reference import astar, run_reference

torch.set_num_threads(1)


def test_reference_solves_a_sample():
    # The main task's structure with a short horizon: "pick" sub-skill layouts, played as Task 1 episodes.
    eps = []
    for i in range(2):
        e = generate_episode("pick", i, 21)
        eps.append(type(e)(**{**e.__dict__, "task": "task1"}))
    recs, traces = run_reference(eps, "task1", trace_rows=(0,))
    assert [r["completed"] for r in recs] == [True, True], recs
    assert all(r["base_collisions"] <= 2 for r in recs)
    assert len(traces[0].base) == recs[0]["length"]


def test_astar_goes_around_a_wall():
    import numpy as np

    clear = np.ones((40, 40))
    clear[:30, 20] = 0.0  # a wall from the bottom, gap at the top
    path = astar(clear, (0.5, 0.5), (3.5, 0.5), need=0.5)
    assert path is not None and max(y for _, y in path) > 2.9  # through the gap
    assert astar(np.zeros((10, 10)), (0.1, 0.1), (0.5, 0.5), need=0.5) is None


def test_cli_bad_input_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "x.json.gz"
    bad.write_bytes(b"not gzip")
    r = subprocess.run([sys.executable, "-m", "hpd_rearrange.mapmm", "stats", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.startswith("error: ") and len(r.stderr.strip().splitlines()) == 1
    assert "x.json.gz" in r.stderr
    r = subprocess.run([sys.executable, "-m", "hpd_rearrange.mapmm", "bench", "--envs", "0"], capture_output=True, text=True)
    assert r.returncode == 2 and "positive integer" in r.stderr
