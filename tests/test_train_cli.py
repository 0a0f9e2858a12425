"""`python -m hpd_rearrange.train` as a command: bad input is one `error:` line (exit 2), Ctrl-C /
SIGTERM end with a final checkpoint that resumes exactly, SIGUSR1 checkpoints without stopping, stale temp files are removed, a
finished run says so, and the resume note says exactly what is restored."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hpd_rearrange.algos import RecurrentPPO
from hpd_rearrange.config import load_config
from hpd_rearrange.train import TrainConfig, train
from hpd_rearrange.train.__main__ import main
from hpd_rearrange.train.checkpoint import load_checkpoint
from tests.test_train import TINY, assert_same_run, tiny
from tests.toy_envs import one_thread

ROOT = Path(__file__).resolve().parents[1]
STEPS_PER_UPDATE = 32  # TINY: 8 steps × 4 envs
SAC_TINY = ["algo=sac", "env_kind=toy", "env.tasks={navigate: 4}", "sac.hidden=[16]", "sac.batch_size=16",
            "sac.learning_starts=32", "sac.log_interval=10", "log.progress=false", "log.tensorboard=false",
            "total_steps=160", "env.waypoint_obs=false"]


@pytest.fixture(autouse=True)
def _one_thread():
    with one_thread():
        yield


def one_line(text: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, text
    return lines[0]


# ---------------------------------------------------------------------------------------- config errors
BAD = [
    (["env.obs_mode=rgb"], "env.obs_mode", "'rgb'"),
    (["env.difficulty=medium"], "env.difficulty", "'medium'"),
    (["env.tasks.fly=1"], "env.tasks", "'fly'"),
    (["env.tasks.main=-1"], "env.tasks.main", "-1"),
    (["env.tasks={main: 0}"], "env.tasks", "{'main': 0}"),
    (["env.camera_size=0"], "env.camera_size", "0"),
    (["env.sim_backend=tpu"], "env.sim_backend", "'tpu'"),
    (["env.grasp_mode=sticky"], "env.grasp_mode", "'sticky'"),
    (["env.workers=-1"], "env.workers", "-1"),
    (["env.workers=2", "env.worker_slots=[[0, 1], [9]]"], "env.worker_slots", "[[0, 1], [9]]"),
    (["env.max_episode_steps=0"], "env.max_episode_steps", "0"),
    (["env.episodes=/nonexistent/eps.json.gz"], "env.episodes", "'/nonexistent/eps.json.gz'"),
    (["torch_threads=-1"], "torch_threads", "-1"),
    (["log.run_dir="], "log.run_dir", "''"),
]


@pytest.mark.parametrize(("overrides", "field", "value"), BAD, ids=[b[0][-1] for b in BAD])
def test_a_bad_config_value_is_one_error_line_naming_field_and_value(overrides, field, value, capsys):
    for extra in (["--print-config"], []):
        assert main([*overrides, *extra]) == 2
        line = one_line(capsys.readouterr().err)
        assert line.startswith("error: ") and f"{field}:" in line and value in line, line


def test_good_configs_still_load():
    episodes = ROOT / "episodes" / "easy.json.gz"
    cfg = load_config(TrainConfig, None, ["env.obs_mode=depth", "env.difficulty=null", "env.tasks={main: 0, pick: 2}",
                                          f"env.episodes={episodes}", "env.workers=2", "env.worker_slots=[[1], [0]]",
                                          "env.camera_size=1", "torch_threads=0"])
    assert cfg.env.difficulty is None and cfg.env.tasks == {"main": 0, "pick": 2} and cfg.env.camera_size == 1
    assert load_config(TrainConfig, None, ["env.episodes=hard"]).env.episodes == "hard"


def test_a_corrupt_episode_file_is_one_error_line(tmp_path, capsys):
    bad = tmp_path / "bad.json.gz"
    bad.write_bytes(b"this is not gzip")
    for workers in (0, 2):
        rc = main([f"env.episodes={bad}", f"env.workers={workers}", "env.tasks={main: 1}", "total_steps=1",
                   f"log.run_dir={tmp_path / 'run'}", "log.progress=false", "log.tensorboard=false"])
        assert rc == 2
        line = one_line(capsys.readouterr().err)
        assert line.startswith(f"error: {bad}: ") and "gzip" in line, line


# ---------------------------------------------------------------------------------------- Ctrl-C / SIGTERM
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_writes_a_final_checkpoint_and_the_summary_then_exits(tmp_path, sig, code):
    run = tmp_path / "run"
    last = run / "checkpoints" / "last.pt"
    proc = subprocess.Popen([sys.executable, "-m", "hpd_rearrange.train", *TINY, f"log.run_dir={run}",
                             "total_steps=100000000", "log.checkpoint_every=3"],
                            cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        while not last.exists():
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.poll() else ""
            time.sleep(0.05)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err[-3000:]
    assert "Traceback" not in err
    note = one_line("\n".join(ln for ln in err.splitlines() if ln.startswith("interrupted")))
    assert signal.Signals(sig).name in note and str(last) in note and "--resume" in note
    ckpt = load_checkpoint(last)
    assert ckpt["update"] >= 3 and ckpt["step"] == ckpt["update"] * STEPS_PER_UPDATE
    summary = json.loads((run / "summary.json").read_text())
    assert summary["interrupted"] == signal.Signals(sig).name and summary["steps"] == ckpt["step"]
    assert json.loads(out[out.index("{"):])["steps"] == ckpt["step"]
    # ... and it resumes.
    b = tmp_path / "b"
    assert main(["--resume", str(last), f"total_steps={ckpt['step'] + 2 * STEPS_PER_UPDATE}", f"log.run_dir={b}"]) == 0
    assert load_checkpoint(b / "checkpoints" / "last.pt")["update"] == ckpt["update"] + 2


def signal_at_env_step(monkeypatch, at_step: int, sig=signal.SIGINT) -> None:
    """The toy env sends `sig` to this process at its `at_step`-th step (counted from the start)."""
    import hpd_rearrange.train.trainer as trainer_mod

    real = trainer_mod.make_toy_env

    def make(env_cfg, toy_cfg):
        env = real(env_cfg, toy_cfg)
        step, count = env.step, [0]

        def stepping(action):
            count[0] += 1
            if count[0] == at_step:
                os.kill(os.getpid(), sig)
            return step(action)

        env.step = stepping
        return env

    monkeypatch.setattr(trainer_mod, "make_toy_env", make)


def test_an_interrupted_rollout_is_discarded_and_the_checkpoint_resumes_exactly(tmp_path, monkeypatch):
    total = 6 * STEPS_PER_UPDATE
    before = signal.getsignal(signal.SIGINT)  # default_int_handler, or SIG_IGN under nohup / a background job
    train(tiny(tmp_path / "full", f"total_steps={total}"))
    with monkeypatch.context() as m:
        signal_at_env_step(m, 8 * 3 + 5)  # inside the 4th rollout
        summary = train(tiny(tmp_path / "cut", f"total_steps={total}"))
    assert summary["interrupted"] == "SIGINT" and summary["updates"] == 3 and summary["steps"] == 3 * STEPS_PER_UPDATE
    cut = tmp_path / "cut" / "checkpoints" / "last.pt"
    assert load_checkpoint(cut)["update"] == 3
    assert signal.getsignal(signal.SIGINT) is before  # the trainer put the handler back
    train(load_config(TrainConfig, None, [f"log.run_dir={tmp_path / 'resumed'}"], base=load_checkpoint(cut)["config"]),
          resume=str(cut))
    assert_same_run(load_checkpoint(tmp_path / "full" / "checkpoints" / "last.pt"),
                    load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt"))


def test_a_signal_during_the_update_stops_after_it(tmp_path, monkeypatch):
    total = 4 * STEPS_PER_UPDATE
    train(tiny(tmp_path / "full", f"total_steps={total}"))
    real_update, calls = RecurrentPPO.update, []

    def update(self, storage):
        calls.append(1)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGTERM)
        return real_update(self, storage)

    with monkeypatch.context() as m:
        m.setattr(RecurrentPPO, "update", update)
        summary = train(tiny(tmp_path / "cut", f"total_steps={total}"))
    assert summary["interrupted"] == "SIGTERM" and summary["updates"] == 2 and len(calls) == 2
    cut = tmp_path / "cut" / "checkpoints" / "last.pt"
    train(load_config(TrainConfig, None, [f"log.run_dir={tmp_path / 'resumed'}"], base=load_checkpoint(cut)["config"]),
          resume=str(cut))
    assert_same_run(load_checkpoint(tmp_path / "full" / "checkpoints" / "last.pt"),
                    load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt"))


def test_a_second_signal_aborts_without_a_final_checkpoint(tmp_path, monkeypatch, capsys):
    real_update = RecurrentPPO.update

    def update(self, storage):
        os.kill(os.getpid(), signal.SIGINT)  # noted: the update goes on ...
        os.kill(os.getpid(), signal.SIGINT)  # ... until a second one
        return real_update(self, storage)

    monkeypatch.setattr(RecurrentPPO, "update", update)
    run = tmp_path / "run"
    before = signal.getsignal(signal.SIGINT)
    assert main([*TINY, f"log.run_dir={run}", "total_steps=64"]) == 130
    assert "interrupted again while stopping: no final checkpoint written" in one_line(capsys.readouterr().err)
    assert not (run / "checkpoints" / "last.pt").exists() and not (run / "summary.json").exists()
    assert signal.getsignal(signal.SIGINT) is before


def test_sac_stops_after_the_interrupted_env_step_and_resumes_exactly(tmp_path, monkeypatch):
    train(load_config(TrainConfig, None, [*SAC_TINY, f"log.run_dir={tmp_path / 'full'}"]))
    with monkeypatch.context() as m:
        signal_at_env_step(m, 13)  # in the middle of the second logged interval (10 env steps each)
        summary = train(load_config(TrainConfig, None, [*SAC_TINY, f"log.run_dir={tmp_path / 'cut'}"]))
    assert summary["interrupted"] == "SIGINT" and summary["steps"] == 13 * 4
    cut = tmp_path / "cut" / "checkpoints" / "last.pt"
    assert load_checkpoint(cut)["vstep"] == 13
    train(load_config(TrainConfig, None, [f"log.run_dir={tmp_path / 'resumed'}"], base=load_checkpoint(cut)["config"]),
          resume=str(cut))
    assert_same_run(load_checkpoint(tmp_path / "full" / "checkpoints" / "last.pt"),
                    load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt"))


def test_sac_stop_at_ends_a_segment_with_a_checkpoint_that_resumes_exactly(tmp_path, capsys):
    """--stop-at N: a session that ends at the first env step at or past N (exit 0), a checkpoint there;
    resumed, the run ends as the uninterrupted one does. A stop at or before the run's step, or for a
    PPO run, is one error line."""
    assert main([*SAC_TINY, f"log.run_dir={tmp_path / 'full'}"]) == 0
    seg = tmp_path / "seg"
    assert main([*SAC_TINY, f"log.run_dir={seg}", "--stop-at", "50"]) == 0  # 4 envs: step 52 is the first past 50
    cut = seg / "checkpoints" / "last.pt"
    summary = json.loads((seg / "summary.json").read_text())
    assert summary["stopped_at"] == 52 and summary["steps"] == 52 and summary["interrupted"] is None
    assert load_checkpoint(cut)["vstep"] == 13
    assert f"stopped at step 52 (--stop-at 50): wrote the checkpoint {cut}" in capsys.readouterr().err
    assert main(["--resume", str(cut), "--stop-at", "52"]) == 2
    assert "--stop-at 52: must be past the run's step (52)" in one_line(capsys.readouterr().err)
    assert main([*TINY, f"log.run_dir={tmp_path / 'ppo'}", "--stop-at", "64"]) == 2
    assert "segments are for SAC trainings" in one_line(capsys.readouterr().err)
    assert main(["--resume", str(cut), "--stop-at", "120"]) == 0
    assert json.loads((seg / "summary.json").read_text())["stopped_at"] == 120
    assert main(["--resume", str(cut)]) == 0
    final = json.loads((seg / "summary.json").read_text())
    assert "stopped_at" not in final and final["steps"] == 160
    assert_same_run(load_checkpoint(tmp_path / "full" / "checkpoints" / "last.pt"), load_checkpoint(cut))


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_sigusr1_writes_a_checkpoint_and_the_run_goes_on_unchanged(tmp_path, monkeypatch, capsys, algo):
    """SIGUSR1 (a scheduler about to pause the machine): a checkpoint at the next boundary, no stop;
    the run ends as the unsignalled one does, and the mid-run checkpoint resumes to the same end."""
    import shutil

    from hpd_rearrange.train.sac_trainer import SACTrainer
    from hpd_rearrange.train.trainer import PPOTrainer

    cfg = (lambda d: tiny(d, f"total_steps={6 * STEPS_PER_UPDATE}")) if algo == "ppo" else \
        (lambda d: load_config(TrainConfig, None, [*SAC_TINY, f"log.run_dir={d}"]))
    cls = PPOTrainer if algo == "ppo" else SACTrainer
    at_step, boundary = (8 + 3, 2) if algo == "ppo" else (13, 13)  # inside the 2nd rollout / env step 13
    train(cfg(tmp_path / "full"))
    real_save, saved = cls.save, []

    def save(self, path, *args, **kwargs):
        real_save(self, path, *args, **kwargs)
        saved.append(shutil.copy(path, tmp_path / f"saved_{len(saved)}.pt"))

    before = signal.getsignal(signal.SIGUSR1)
    with monkeypatch.context() as m:
        m.setattr(cls, "save", save)
        signal_at_env_step(m, at_step, signal.SIGUSR1)
        summary = train(cfg(tmp_path / "signalled"))
    assert summary["interrupted"] is None and signal.getsignal(signal.SIGUSR1) is before
    unit = "update" if algo == "ppo" else "step"
    assert f"SIGUSR1: wrote the checkpoint at {unit} {boundary if algo == 'ppo' else 13 * 4}; the run goes on" \
        in capsys.readouterr().err
    assert len(saved) == 2  # the asked-for one and the final one (checkpoint_every is 25)
    mid = load_checkpoint(saved[0])
    assert (mid["update"] if algo == "ppo" else mid["vstep"]) == boundary
    full = load_checkpoint(tmp_path / "full" / "checkpoints" / "last.pt")
    assert_same_run(full, load_checkpoint(tmp_path / "signalled" / "checkpoints" / "last.pt"))
    train(load_config(TrainConfig, None, [f"log.run_dir={tmp_path / 'resumed'}"], base=mid["config"]),
          resume=str(saved[0]))
    assert_same_run(full, load_checkpoint(tmp_path / "resumed" / "checkpoints" / "last.pt"))


def test_sigusr1_while_the_run_is_being_built_is_ignored(tmp_path, monkeypatch):
    import hpd_rearrange.train as train_pkg

    real = train_pkg.make_trainer

    def make(cfg, resume=None):
        os.kill(os.getpid(), signal.SIGUSR1)  # its default action would end the process
        return real(cfg, resume)

    before = signal.getsignal(signal.SIGUSR1)
    monkeypatch.setattr(train_pkg, "make_trainer", make)
    assert main([*TINY, f"log.run_dir={tmp_path / 'run'}", f"total_steps={STEPS_PER_UPDATE}"]) == 0
    assert load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")["update"] == 1
    assert signal.getsignal(signal.SIGUSR1) is before


# ---------------------------------------------------------------------------------------- run folder, resume
def test_stale_temp_files_of_a_killed_write_are_removed_at_start(tmp_path):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    stale = [run / "checkpoints" / ".last.pt.k3j_x9ab.tmp", run / ".history.json.abcd1234.tmp",
             run / ".summary.json.zz_zz_zz.tmp"]
    keep = [run / "checkpoints" / "notes.tmp", run / ".hidden", run / "checkpoints" / ".x.tmp"]
    for p in stale + keep:
        p.write_bytes(b"partial")
    train(tiny(run, "total_steps=32"))
    assert [p.name for p in stale if p.exists()] == []
    assert all(p.exists() for p in keep)


def test_resume_of_a_finished_run_says_it_is_complete_and_writes_nothing(tmp_path, capsys):
    a = tmp_path / "a"
    train(tiny(a, "total_steps=96"))
    last = a / "checkpoints" / "last.pt"
    files = {p: p.read_bytes() for p in a.rglob("*") if p.is_file()}
    capsys.readouterr()
    for total in (96, 64):
        assert main(["--resume", str(last), f"total_steps={total}"]) == 0
        captured = capsys.readouterr()
        line = one_line(captured.err)
        assert "already complete at step 96" in line and f"total_steps={total}" in line and str(last) in line
        assert captured.out == ""
    summary = train(load_config(TrainConfig, None, [], base=load_checkpoint(last)["config"]), resume=str(last))
    assert summary["already_complete"] and summary["steps"] == 96
    assert "already complete at step 96" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in a.rglob("*") if p.is_file()} == files


def test_resume_notes_say_what_is_restored(tmp_path, monkeypatch, capsys):
    a = tmp_path / "a"
    train(tiny(a, "total_steps=64"))
    last = a / "checkpoints" / "last.pt"
    capsys.readouterr()
    assert main(["--resume", str(last), "total_steps=96", f"log.run_dir={tmp_path / 'b'}"]) == 0
    note = one_line("\n".join(ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("resume:")))
    assert f"{last}: update 2, step 64" in note and "environment state" in note
    assert "continues exactly as the uninterrupted run would have" in note

    # An env that cannot save its state (like the simulator's vector env): episodes restart.
    import hpd_rearrange.envs as envs
    from hpd_rearrange.toy_envs import ToyEnvConfig, make_toy_env

    resets = []

    class Stateless:
        def __init__(self, env):
            self._env = env

        def __getattr__(self, name):
            if name in ("state_dict", "load_state_dict"):
                raise AttributeError(name)
            return getattr(self._env, name)

        def reset(self, seed=None):
            resets.append(seed)
            return self._env.reset(seed=seed)

    monkeypatch.setattr(envs, "make_vector_env", lambda cfg: Stateless(make_toy_env(cfg, ToyEnvConfig())),
                        raising=False)
    c = tmp_path / "c"
    train(tiny(c, "total_steps=64", "env_kind=maniskill", "env.seed=5"))
    resets.clear()
    capsys.readouterr()
    assert main(["--resume", str(c / "checkpoints" / "last.pt"), "total_steps=96", f"log.run_dir={tmp_path / 'd'}"]) == 0
    note = one_line("\n".join(ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("resume:")))
    assert resets == [5 + 2]  # env.seed + the update count
    for words in ("update 2, step 64", "cannot save its state", "new episode", "reset seed 7", "zero recurrent state",
                  "weights, optimiser, learning-rate schedule, RNG states, counters and logs are restored",
                  "not step for step"):
        assert words in note, (words, note)
    ckpt = load_checkpoint(c / "checkpoints" / "last.pt")
    assert ckpt["rank_states"][0]["env"] is None


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="this machine has CUDA")
def test_asking_for_cuda_without_it_is_one_error_line(tmp_path, capsys):
    assert main([*TINY, f"log.run_dir={tmp_path / 'r'}", "device=cuda"]) == 2
    assert "device: cuda was asked for but torch sees no CUDA device" in one_line(capsys.readouterr().err)


def test_the_learner_device_is_a_config_value(tmp_path):
    summary = train(tiny(tmp_path / "cpu", "device=cpu"))
    assert summary["steps"] > 0
    assert load_checkpoint(tmp_path / "cpu" / "checkpoints" / "last.pt")["config"]["device"] == "cpu"
