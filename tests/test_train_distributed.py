"""DD-PPO on CPU: two ranks launched by torchrun (gloo) train together and end with identical weights."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hpd_rearrange.train.checkpoint import load_checkpoint
from tests.test_train import TINY

ROOT = Path(__file__).resolve().parents[1]
TORCHRUN = Path(sys.executable).with_name("torchrun")


@pytest.mark.skipif(not TORCHRUN.exists() and shutil.which("torchrun") is None, reason="needs torchrun")
def test_two_rank_torchrun_run_completes_with_identical_weights(tmp_path):
    run = tmp_path / "ddppo"
    cmd = [str(TORCHRUN if TORCHRUN.exists() else shutil.which("torchrun")), "--standalone", "--nproc_per_node=2",
           "-m", "hpd_rearrange.train", *TINY, f"log.run_dir={run}", "total_steps=192", "device=cpu"]
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["world_size"] == 2
    assert summary["steps"] == 192 and summary["updates"] == 3  # 2 ranks × 4 envs × 8 steps per update
    digests = summary["weight_digests"]
    assert len(digests) == 2 and digests[0] == digests[1]
    ckpt = load_checkpoint(run / "checkpoints" / "last.pt")
    assert ckpt["world_size"] == 2 and len(ckpt["rank_states"]) == 2
    # The ranks ran different environments (seeded env.seed + rank·1000), not copies of one.
    assert ckpt["rank_states"][0]["env"]["base"].tolist() != ckpt["rank_states"][1]["env"]["base"].tolist()
