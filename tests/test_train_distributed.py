"""DD-PPO on CPU: two ranks launched by torchrun (gloo) train together and end with identical weights."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hpd_rearrange.train.checkpoint import load_checkpoint
from tests.test_train import TINY

ROOT = Path(__file__).resolve().parents[1]
TORCHRUN = Path(sys.executable).with_name("torchrun")
needs_torchrun = pytest.mark.skipif(not TORCHRUN.exists() and shutil.which("torchrun") is None, reason="needs torchrun")


def torchrun_cmd(run: Path, *extra: str) -> list[str]:
    return [str(TORCHRUN if TORCHRUN.exists() else shutil.which("torchrun")), "--standalone", "--nproc_per_node=2",
            "-m", "hpd_rearrange.train", *TINY, f"log.run_dir={run}", "device=cpu", *extra]


@needs_torchrun
def test_two_rank_torchrun_run_completes_with_identical_weights(tmp_path):
    run = tmp_path / "ddppo"
    cmd = torchrun_cmd(run, "total_steps=192")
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


@needs_torchrun
def test_ctrl_c_stops_both_ranks_at_the_same_update_with_a_final_checkpoint(tmp_path):
    """SIGINT to torchrun (which forwards it to the ranks): the ranks agree on the boundary."""
    run = tmp_path / "ddppo"
    last = run / "checkpoints" / "last.pt"
    proc = subprocess.Popen(torchrun_cmd(run, "total_steps=100000000", "log.checkpoint_every=3"), cwd=ROOT,
                            env=dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        while not last.exists():
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        first = load_checkpoint(last)["update"]
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "interrupted by SIGINT: wrote the final checkpoint" in err, err[-3000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["interrupted"] == "SIGINT" and summary["world_size"] == 2
    digests = summary["weight_digests"]
    assert digests[0] == digests[1]
    ckpt = load_checkpoint(last)
    assert ckpt["update"] == summary["updates"] >= first and len(ckpt["rank_states"]) == 2
