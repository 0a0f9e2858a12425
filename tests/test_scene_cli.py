"""`python -m hpd_rearrange.scenes show`: the map always, the rendered overview where SAPIEN renders."""

from __future__ import annotations

import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest


def _show(tmp_path, *extra):
    cmd = [sys.executable, "-m", "hpd_rearrange.scenes", "show", "--split", "val", "--index", "3",
           "--out", str(tmp_path), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.split()


def test_show_writes_a_map(tmp_path):
    paths = _show(tmp_path, "--no-render")
    assert [p.rsplit("/", 1)[-1] for p in paths] == ["val_0003_map.png"]
    img = iio.imread(paths[0])
    assert img.shape[0] > 200 and img.shape[1] > 200 and img.std() > 10


def test_show_index_out_of_range(tmp_path):
    cmd = [sys.executable, "-m", "hpd_rearrange.scenes", "show", "--split", "val", "--index", "99",
           "--out", str(tmp_path), "--no-render"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode != 0 and "out of range" in res.stderr


@pytest.mark.render
def test_show_renders_an_overview(tmp_path):
    """The scene alone; an episode over its scene is `python -m hpd_rearrange.episodes show` (test_data_cli)."""
    paths = _show(tmp_path)
    names = [p.rsplit("/", 1)[-1] for p in paths]
    assert names == ["val_0003_map.png", "val_0003_view.png"]
    view = iio.imread(paths[1])
    assert view.shape == (768, 1024, 3)
    # Not a blank frame: the rendered apartment has many distinct shades.
    assert len(np.unique(view.reshape(-1, 3), axis=0)) > 200
