"""Checkpoints are plain data: reading one never runs code from the file, whoever reads it
(the evaluator, `--resume`, an SPD prior of the PPO or the SAC trainer), and everything the
trainers save loads with `torch.load(weights_only=True)`."""

from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from hpd_rearrange.config import load_config
from hpd_rearrange.train import TrainConfig, train
from hpd_rearrange.train.__main__ import main as train_main
from hpd_rearrange.train.checkpoint import (
    FORMAT,
    VERSION,
    CheckpointError,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from tests.test_train import TINY
from tests.test_train_cli import SAC_TINY as SAC_TINY_160
from tests.toy_envs import one_thread

ROOT = Path(__file__).resolve().parents[1]
# The trainer tests' tiny configs (SAC: half their steps).
SAC_TINY = [*SAC_TINY_160, "total_steps=80"]


@pytest.fixture(autouse=True)
def _one_thread():
    with one_thread():
        yield


class RunsAShellCommand:
    """What a crafted checkpoint holds: unpickling it calls os.system(command)."""

    def __init__(self, command: str):
        self.command = command

    def __reduce__(self):
        return os.system, (self.command,)


def malicious_checkpoint(path: Path, marker: Path) -> Path:
    """A file that passes every check of the old loader (format, version) once unpickled."""
    torch.save({"format": FORMAT, "version": VERSION, "algo": "ppo", "step": RunsAShellCommand(f"touch {marker}")},
               path)
    return path


def one_line(text: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, text
    return lines[0]


def test_the_loader_refuses_a_pickle_that_runs_code(tmp_path):
    marker = tmp_path / "pwned"
    path = malicious_checkpoint(tmp_path / "evil.pt", marker)
    with pytest.raises(CheckpointError) as e:
        load_checkpoint(path)
    assert not marker.exists()
    msg = one_line(str(e.value))
    assert msg.startswith(f"{path}: ") and "posix.system" in msg and "weights_only=False" not in msg


def test_the_eval_cli_refuses_it_with_one_error_line(tmp_path):
    marker = tmp_path / "pwned"
    path = malicious_checkpoint(tmp_path / "evil.pt", marker)
    proc = subprocess.run([sys.executable, "-m", "hpd_rearrange.eval", "--checkpoint", str(path), "--splits", "easy",
                           "--episodes-limit", "1", "--seeds", "1", "--workers", "0", "--no-progress",
                           "--out", str(tmp_path / "out")],
                          cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True,
                          timeout=300)
    assert not marker.exists()
    assert proc.returncode == 2, proc.stderr[-2000:]
    line = one_line(proc.stderr)
    assert line.startswith(f"error: {path}: ") and "posix.system" in line
    assert not (tmp_path / "out").exists()


def test_resume_and_both_trainers_priors_refuse_it(tmp_path, capsys):
    marker = tmp_path / "pwned"
    path = malicious_checkpoint(tmp_path / "evil.pt", marker)
    assert train_main(["--resume", str(path)]) == 2
    assert one_line(capsys.readouterr().err).startswith(f"error: {path}: ")
    for algo_args in (TINY, SAC_TINY):
        with pytest.raises(CheckpointError, match="posix.system"):
            train(load_config(TrainConfig, None, [*algo_args, f"log.run_dir={tmp_path / 'run'}", "total_steps=32",
                                                  "finetune.method=spd", f"finetune.prior={path}"]))
    assert not marker.exists()


def test_everything_the_trainers_save_loads_as_plain_data(tmp_path):
    train(load_config(TrainConfig, None, [*TINY, f"log.run_dir={tmp_path / 'ppo'}", "total_steps=32"]))
    train(load_config(TrainConfig, None, [*SAC_TINY, f"log.run_dir={tmp_path / 'sac'}"]))
    for run in ("ppo", "sac"):
        raw = torch.load(tmp_path / run / "checkpoints" / "last.pt", weights_only=True)
        assert raw["format"] == FORMAT and raw["version"] == VERSION
    # The SAC replay buffer, the toy env's state and the observation carry are in there.
    sac = load_checkpoint(tmp_path / "sac" / "checkpoints" / "last.pt")
    assert sac["buffer"]["size"] == 80 and isinstance(sac["env"]["gen"], torch.Tensor)
    ppo = load_checkpoint(tmp_path / "ppo" / "checkpoints" / "last.pt")
    assert isinstance(ppo["rank_states"][0]["carry"]["storage"]["obs"]["joint"], torch.Tensor)


def test_saving_anything_but_plain_data_is_an_error_naming_the_field(tmp_path):
    with pytest.raises(TypeError, match=r"learner\.extra: numpy\.ndarray is not checkpoint data"):
        save_checkpoint(tmp_path / "x.pt", {"learner": {"extra": np.zeros(3)}})
    with pytest.raises(TypeError, match=r"config\[1\]: .*RunsAShellCommand is not checkpoint data"):
        save_checkpoint(tmp_path / "x.pt", {"config": [1, RunsAShellCommand("true")]})
    assert not (tmp_path / "x.pt").exists()


def test_rng_states_round_trip_through_a_checkpoint(tmp_path):
    torch.manual_seed(3)
    np.random.seed(4)
    random.seed(5)
    np.random.standard_normal()  # leaves a cached gaussian in numpy's state
    save_checkpoint(tmp_path / "rng.pt", {"rng": rng_state()})
    expected = (torch.rand(4), np.random.standard_normal(3), [random.random() for _ in range(3)])
    set_rng_state(load_checkpoint(tmp_path / "rng.pt")["rng"])
    got = (torch.rand(4), np.random.standard_normal(3), [random.random() for _ in range(3)])
    assert torch.equal(expected[0], got[0]) and np.array_equal(expected[1], got[1]) and expected[2] == got[2]


def test_a_checkpoint_of_the_old_pickled_format_is_refused_naming_that_format(tmp_path):
    path = tmp_path / "v1.pt"
    torch.save({"format": FORMAT, "version": 1, "rng": {"numpy": np.random.get_state()}}, path)
    with pytest.raises(CheckpointError) as e:
        load_checkpoint(path)
    msg = one_line(str(e.value))
    assert str(path) in msg and "version 1" in msg
