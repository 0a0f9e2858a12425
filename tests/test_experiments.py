"""The experiment queue (resumable, never redoes a finished run, priors first) and the report
(Table I/II/IV layout from stored results, seed counts, the claims)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from hpd_rearrange.experiments.plan import FINETUNE, RunSpec, plan, select, tab1_run, tab2_run
from hpd_rearrange.experiments.queue import Paths, Queue, lock_run, trained
from hpd_rearrange.experiments.report import (
    build,
    claims,
    markdown,
    mean_curve,
    plot_finetune_curves,
    write_report,
)

TINY = ("mapmm.tasks={main: 2, navigate: 1, pick: 1}", "ssd.subskills=[navigate, pick]", "sac.hidden=[16]",
        "sac.map_channels=[2, 2, 2]", "sac.map_features=8", "sac.batch_size=16", "sac.learning_starts=32",
        "sac.updates_per_step=0.5", "sac.log_interval=8", "sac.buffer_size=1000", "log.tensorboard=false",
        "log.checkpoint_every=1")


def test_plan_shares_seeds_and_orders_priors_first():
    runs = plan("tab2", [0, 1])
    names = [r.name for r in runs]
    for r in runs:
        if r.prior:
            assert names.index(r.prior) < names.index(r.name) and r.prior.endswith(f"_s{r.seed}")
            assert r.eval_tasks == ("task1", "task2")
    assert len(runs) == 2 * (2 + 2 * len(FINETUNE))
    tab4 = plan("tab4", [0])
    wo_open = next(r for r in tab4 if r.name == "ssd_task2_wo_open_s0")
    assert "mapmm.tasks={main: 32, navigate: 8, avoid: 8, pick: 8, place: 8}" in wo_open.overrides
    assert "ssd.subskills=[navigate, avoid, pick, place]" in wo_open.overrides
    with pytest.raises(ValueError, match="unknown table"):
        plan("tab3", [0])


def test_the_all_plan_gives_every_cell_its_first_seed_before_any_second():
    seeds = [0, 1, 2]
    every = plan("all", seeds)
    names = [r.name for r in every]
    tables = {r.name: r for t in ("tab1", "tab2", "tab4") for r in plan(t, seeds)}
    assert sorted(names) == sorted(tables) and len(names) == len(set(names))  # each run once
    assert all(r == tables[r.name] for r in every)  # the same specs as the tables' own plans
    assert [r.seed for r in every] == sorted(r.seed for r in every)  # seed-major
    for r in every:
        if r.prior:
            assert names.index(r.prior) < names.index(r.name)
    first = [r.name for r in every if r.seed == 0]
    assert first[:4] == ["ssd_task1_s0", "n2m2_task1_s0", "ssd_task2_s0", "n2m2_task2_s0"]
    assert first[-2:] == ["e2e_task1_s0", "e2e_task2_s0"]  # End-to-End last within its seed


def test_only_selects_the_named_runs_with_their_priors(tmp_path, capsys):
    every = plan("all", [0, 1, 2])
    picked = select(every, ["ssd_task2_spd_task1_s1", "n2m2_task1_s2"])
    assert [r.name for r in picked] == ["ssd_task2_s1", "ssd_task2_spd_task1_s1", "n2m2_task1_s2"]  # plan order
    assert all(r in every for r in picked)
    assert [r.name for r in select(every, ["ssd_task1_s2", "ssd_task1_s2"])] == ["ssd_task1_s2"]
    with pytest.raises(ValueError, match="'ssd_task3_s0' not in this plan"):
        select(every, ["ssd_task1_s0", "ssd_task3_s0"])
    from hpd_rearrange.experiments.__main__ import main

    # the CLI: an unknown name is one error line (exit 2) before anything is trained
    assert main(["run", "tab1", "--seeds", "1", "--only", "ssd_task1_s1", "--root", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "'ssd_task1_s1' not in this plan" in err
    # segments: --segments needs --stop-at, and the benchmark's PPO controls have none
    assert main(["run", "tab1", "--seeds", "1", "--segments", "x", "--root", str(tmp_path / "runs")]) == 2
    assert "--segments x: only with --stop-at" in capsys.readouterr().err
    assert main(["run", "ssd_state", "--seeds", "1", "--stop-at", "64", "--root", str(tmp_path / "runs")]) == 2
    assert "segments are for the map-based tables' SAC runs" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def _tiny_runs(steps: int) -> list[RunSpec]:
    over = (*TINY, f"total_steps={steps}")
    a = RunSpec("ssd_task1_s0", "mapmm_task1_ssd", over, 0, ("task1",))
    b = RunSpec("ssd_task1_spd_task2_s0", "mapmm_task1_ssd", (*over, "finetune.method=spd"), 0, ("task1",),
                prior="ssd_task1_s0")
    return [b, a]  # listed out of order: the queue must still train the prior first


def test_queue_trains_priors_first_evaluates_and_never_redoes_a_run(tmp_path):
    """First a segment (--stop-at): the prior trains to the segment's end and is scored into the
    segments folder (not the results) while its fine-tune waits, and a second queue with the same
    stop does not train it again; then a queue without it finishes both runs from there."""
    paths, seg = Paths(tmp_path / "runs", tmp_path / "results"), tmp_path / "segments" / "step20"
    runs = _tiny_runs(48)
    fine, prior = runs
    log = tmp_path / "queue.log"
    with log.open("w") as f:
        assert Queue(runs, paths, {}, eval_num=1, log=f, stop_at=20, segments=seg).run() == 0
    text = log.read_text()
    rec = json.loads((seg / prior.name / "task1.json").read_text())
    assert rec["runs"][0]["step"] == 20 and (seg / prior.name / "curve.json").is_file()  # 4 envs: 20 is a step
    assert json.loads((paths.run_dir(prior) / "summary.json").read_text())["stopped_at"] == 20
    assert not trained(paths, prior) and not paths.results.exists() and not paths.run_dir(fine).exists()
    assert f"stopped at step 20 and scored in {seg}: {prior.name}" in text
    assert f"waiting for their prior to finish its budget: {fine.name}" in text
    stamp = paths.checkpoint(prior).stat().st_mtime_ns
    assert Queue(runs, paths, {}, eval_num=1, log=open(os.devnull, "w"), stop_at=20, segments=seg).run() == 0
    assert paths.checkpoint(prior).stat().st_mtime_ns == stamp  # at the segment's end already: not trained again
    with pytest.raises(ValueError, match="segments"):
        Queue(runs, paths, {}, stop_at=20)

    q = Queue(runs, paths, {}, eval_num=1, log=open(os.devnull, "w"))
    assert q.run() == 0
    assert f"resume: {paths.checkpoint(prior)}: update" in (paths.run_dir(prior) / "train.log").read_text()
    for r in runs:
        assert trained(paths, r)
        rec = json.loads(paths.result(r, "task1").read_text())
        assert rec["episodes"] == 1 and rec["runs"][0]["step"] == 48
        assert json.loads(paths.curve(r).read_text())["step"][-1] == 48
    spd = json.loads((paths.run_dir(runs[0]) / "summary.json").read_text())
    assert spd["steps"] == 48 and spd["total_steps"] == 48
    # `trained` reads the summary: a run whose summary is short of its budget is not trained
    short = paths.run_dir(runs[0]) / "summary.json"
    short.write_text(json.dumps({**spd, "steps": 40}))
    assert not trained(paths, runs[0])
    short.write_text(json.dumps(spd))
    stamp = {r.name: paths.checkpoint(r).stat().st_mtime_ns for r in runs}
    assert Queue(runs, paths, {}, eval_num=1, log=open(os.devnull, "w")).run() == 0
    assert stamp == {r.name: paths.checkpoint(r).stat().st_mtime_ns for r in runs}  # nothing redone
    # the prior keeps its policy file, also in a queue restricted to it (--only) when told the
    # plan's priors, as the CLI does; a queue over it alone, not told, does not know it is one
    prior = runs[1]
    policy = paths.policy_of(prior.name)
    assert policy.is_file() and not paths.policy_of(runs[0].name).exists()
    policy.unlink()
    assert Queue([prior], paths, {}, eval_num=1, log=open(os.devnull, "w")).run() == 0
    assert not policy.exists()
    assert Queue([prior], paths, {}, eval_num=1, log=open(os.devnull, "w"), priors={prior.name}).run() == 0
    assert policy.is_file()


def test_on_a_new_machine_kept_results_stand_and_a_prior_is_trained_again_only_without_its_policy_file(tmp_path):
    """Results are kept in git, training folders are not: a run with results but no folder is
    done, unless a run still to do fine-tunes from it and neither its checkpoint nor its policy
    file is there; then it is trained again and its new checkpoint scored beside the kept results
    (reproduction.json). Once trained, the prior keeps its policy file (the actor alone) with its
    results, and the next new machine fine-tunes from that: the same weights, no retraining."""
    paths = Paths(tmp_path / "runs", tmp_path / "results")
    b, a = _tiny_runs(48)
    log = open(os.devnull, "w")
    assert Queue([a], paths, {}, eval_num=1, log=log).run() == 0
    kept = paths.result(a, "task1").read_text()
    import shutil

    shutil.rmtree(paths.root)  # the new machine
    text = tmp_path / "queue.log"
    with open(text, "w") as f:
        assert Queue([a], paths, {}, eval_num=1, log=f).run() == 0  # no dependant: nothing to train
    assert "evaluated before (its training folder is not here); skipped" in text.read_text()
    assert not paths.run_dir(a).exists()
    with open(text, "w") as f:
        assert Queue([b, a], paths, {}, eval_num=1, log=f).run() == 0
    said = text.read_text()
    assert f"{a.name}: evaluated before, but neither its finished checkpoint (a fine-tuning prior)" in said
    assert trained(paths, a) and trained(paths, b) and paths.result(b, "task1").is_file()
    assert paths.result(a, "task1").read_text() == kept  # the tables' record is not overwritten
    rep = json.loads((paths.results / a.name / "reproduction.json").read_text())["task1"]
    assert rep["kept"]["metrics"] == json.loads(kept)["runs"][0]["metrics"]
    assert rep["retrained"]["step"] == 48 and isinstance(rep["same_episodes"], bool)
    assert ("the same episodes completed" in said) == rep["same_episodes"]
    # scoring a retraining again (as on a later machine) keeps the earlier scores under "earlier"
    first = json.loads((paths.results / a.name / "reproduction.json").read_text())
    Queue([b, a], paths, {}, eval_num=1, log=log)._check_reproduction(a)
    again = json.loads((paths.results / a.name / "reproduction.json").read_text())
    assert again["earlier"] == [first] and again["task1"] == first["task1"]
    from hpd_rearrange.train.checkpoint import CheckpointError, load_checkpoint, load_for_resume, load_prior

    policy = paths.policy_of(a.name)
    assert policy.is_file() and not paths.policy_of(b.name).exists()  # only runs others fine-tune from
    full, small = load_checkpoint(paths.checkpoint(a)), load_checkpoint(policy)
    assert small["policy_only"] and not {"buffer", "rng", "obs"} & set(small)
    assert set(small["agent"]) == {"actor"} and small["step"] == full["step"] == 48
    for k, v in full["agent"]["actor"].items():
        assert torch.equal(small["agent"]["actor"][k], v)
    assert load_prior(policy, "sac", full["architecture"]).keys() == full["agent"]["actor"].keys()
    with pytest.raises(CheckpointError, match="policy file .* cannot resume a run"):
        load_for_resume(policy, "sac")
    from hpd_rearrange.mapmm.evaluate import CheckpointPolicy

    scored_full, scored_small = CheckpointPolicy(paths.checkpoint(a)), CheckpointPolicy(policy)  # as `mapmm eval`
    assert scored_small.info["step"] == 48 and scored_small.env_overrides == scored_full.env_overrides
    x = torch.rand(3, scored_full.layout.dim)
    assert torch.equal(scored_full.actor.dist(x)[0], scored_small.actor.dist(x)[0])
    # the next new machine: both training folders gone, the fine-tune's results too (still to do)
    shutil.rmtree(paths.root)
    shutil.rmtree(paths.results / b.name)
    text = tmp_path / "queue.log"
    with open(text, "w") as f:
        assert Queue([b, a], paths, {}, eval_num=1, log=f).run() == 0
    assert f"{a.name}: evaluated before (its training folder is not here); its fine-tunes start from its " \
           f"policy file {policy}" in text.read_text()
    assert not paths.run_dir(a).exists()  # not trained again
    assert trained(paths, b) and paths.result(b, "task1").is_file()
    assert load_checkpoint(paths.checkpoint(b))["config"]["finetune"]["prior"] == str(policy)
    # a finished checkpoint here is preferred to the policy file; an unfinished one is not
    assert paths.prior_of(a.name) == policy
    paths.checkpoint(a).parent.mkdir(parents=True)
    shutil.copy(tmp_path / "results" / a.name / "policy.pt", paths.checkpoint(a))
    (paths.run_dir(a) / "summary.json").write_text(json.dumps({"steps": 20, "total_steps": 48}))
    assert paths.prior_of(a.name) == policy
    (paths.run_dir(a) / "summary.json").write_text(json.dumps({"steps": 48, "total_steps": 48}))
    assert paths.prior_of(a.name) == paths.checkpoint(a)


def test_a_run_held_by_another_queue_is_skipped_with_its_dependants(tmp_path):
    paths = Paths(tmp_path / "runs", tmp_path / "results")
    b, a = _tiny_runs(48)
    fd = lock_run(paths, a)  # another queue is training the prior
    assert fd is not None
    log = tmp_path / "queue.log"
    with open(log, "w") as f:
        assert Queue([b, a], paths, {}, eval_num=1, log=f).run() == 1
    text = log.read_text()
    assert f"{a.name}: held by another queue" in text and f"not done here (another queue holds them or their " \
           f"prior): {a.name}, {b.name}" in text
    assert not (paths.run_dir(a) / "train.log").exists() and not (paths.run_dir(b) / "train.log").exists()
    os.close(fd)


def test_a_stopped_queue_continues_from_the_checkpoint(tmp_path):
    script = tmp_path / "q.py"
    script.write_text(f"""
import sys
from pathlib import Path
from hpd_rearrange.experiments.plan import RunSpec
from hpd_rearrange.experiments.queue import Paths, Queue
over = {TINY!r} + ("total_steps=4000", "sac.log_interval=2")
runs = [RunSpec("ssd_task1_s0", "mapmm_task1_ssd", over, 0, ("task1",))]
sys.exit(Queue(runs, Paths(Path(sys.argv[1]), Path(sys.argv[2])), {{}}, eval_num=1).run())
""")
    root, results = tmp_path / "runs", tmp_path / "results"
    env = {**os.environ, "PYTHONPATH": os.getcwd()}
    p = subprocess.Popen([sys.executable, str(script), str(root), str(results)], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        ckpt = root / "ssd_task1_s0" / "checkpoints" / "last.pt"
        deadline = time.time() + 120
        while not ckpt.exists() and time.time() < deadline:
            time.sleep(0.5)
        assert ckpt.exists(), p.stderr.read() if p.poll() is not None else "no checkpoint in 120 s"
        spec = RunSpec("ssd_task1_s0", "mapmm_task1_ssd", TINY, 0, ("task1",))
        assert lock_run(Paths(root, results), spec) is None  # the queue's training holds the run's lock
        # SIGUSR1 to the queue reaches the training, which writes a checkpoint and goes on
        p.send_signal(signal.SIGUSR1)
        log = root / "ssd_task1_s0" / "train.log"
        while "SIGUSR1: wrote the checkpoint" not in log.read_text() and time.time() < deadline + 60:
            time.sleep(0.5)
        assert "SIGUSR1: wrote the checkpoint" in log.read_text() and p.poll() is None
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=120)
        assert p.returncode == 128 + signal.SIGTERM, err
        assert "run the same command to continue" in err
    finally:  # a failed assertion must not leave the queue and its training running
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=120)
            except subprocess.TimeoutExpired:
                p.kill()
    fd = lock_run(Paths(root, results), spec)  # released once the queue and its training have stopped
    assert fd is not None
    os.close(fd)
    from hpd_rearrange.train.checkpoint import load_checkpoint

    step = load_checkpoint(ckpt)["step"]
    assert 0 < step < 4000
    assert not (results / "ssd_task1_s0").exists()
    # The next queue resumes the run (its log says so) instead of starting it again.
    runs = [RunSpec("ssd_task1_s0", "mapmm_task1_ssd", (*TINY, "total_steps=4000"), 0, ("task1",))]
    train_cmd = __import__("hpd_rearrange.experiments.queue", fromlist=["train_command"]).train_command
    cmd = train_cmd(Paths(root, results), runs[0])
    assert "--resume" in cmd and str(ckpt) in cmd


def _fake_trainings(monkeypatch, seconds: dict[str, float]) -> None:
    """Trainings that write a finished summary and checkpoint after `seconds[run]`: the queue's
    scheduling without the learner."""
    from hpd_rearrange.experiments import queue

    def command(paths, run, python=sys.executable, stop_at=None, threads=None):
        code = (f"import json, pathlib, time; time.sleep({seconds[run.name]}); d = pathlib.Path({str(paths.run_dir(run))!r}); "
                "(d / 'checkpoints').mkdir(parents=True, exist_ok=True); (d / 'checkpoints' / 'last.pt').write_bytes(b'x'); "
                "(d / 'summary.json').write_text(json.dumps({'steps': 8, 'total_steps': 8}))")
        return [python, "-c", code]

    monkeypatch.setattr(queue, "train_command", command)


def _write_scores(paths, run):
    for task in run.eval_tasks:
        paths.result(run, task).parent.mkdir(parents=True, exist_ok=True)
        paths.result(run, task).write_text("{}")
    paths.curve(run).write_text("{}")


def test_a_run_being_scored_holds_a_slot_but_not_the_queue(tmp_path, monkeypatch):
    """With two slots, a run's scoring runs beside the other's training, and the other's scoring
    starts the moment its training ends (the queue used to score in its own loop, so the second
    run's scoring waited for the first's to end). SIGTERM stops a scoring's process with the queue,
    which exits 143 without records and frees the lock; the next queue scores the run."""
    import threading

    from hpd_rearrange.experiments import queue

    fast = RunSpec("fast_s0", "mapmm_task1_ssd", (), 0, ("task1",))
    slow = RunSpec("slow_s0", "mapmm_task1_ssd", (), 0, ("task1", "task2"))
    paths = Paths(tmp_path / "runs", tmp_path / "results")
    _fake_trainings(monkeypatch, {"fast_s0": 0.0, "slow_s0": 1.0})
    slow_scoring = threading.Event()
    seen = {}

    def evaluate(paths, run, label, num=None, max_steps=None, started=None):
        if run.name == "fast_s0":  # still scoring when the slow run's training ends and it is scored
            seen["slow scored during fast's scoring"] = slow_scoring.wait(timeout=30)
        else:
            slow_scoring.set()
        _write_scores(paths, run)

    monkeypatch.setattr(queue, "evaluate", evaluate)
    log = tmp_path / "queue.log"
    with log.open("w") as f:
        assert Queue([fast, slow], paths, {}, parallel=2, log=f).run() == 0
    assert seen == {"slow scored during fast's scoring": True}, log.read_text()
    assert all(queue.evaluated(paths, r) and trained(paths, r) for r in (fast, slow))

    # a scoring stopped with the queue: its process is ended, nothing is recorded, the lock is freed
    late = RunSpec("late_s0", "mapmm_task1_ssd", (), 0, ("task1",))
    procs = []

    def evaluate_slowly(paths, run, label, num=None, max_steps=None, started=None):
        proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
        procs.append(proc)
        started(proc)
        if proc.wait() != 0:
            raise RuntimeError(f"evaluation of {run.name} failed (exit {proc.returncode})")
        _write_scores(paths, run)

    def stop_when_scoring():
        deadline = time.time() + 60
        while not procs and time.time() < deadline:
            time.sleep(0.05)
        if procs:  # scoring, so the queue's handler is installed (it is only while the queue runs)
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(queue, "evaluate", evaluate_slowly)
    (paths.run_dir(late) / "checkpoints").mkdir(parents=True)
    paths.checkpoint(late).write_bytes(b"x")
    (paths.run_dir(late) / "summary.json").write_text(json.dumps({"steps": 8, "total_steps": 8}))
    stopper = threading.Thread(target=stop_when_scoring)
    stopper.start()
    t0 = time.time()
    with log.open("w") as f:
        assert Queue([late], paths, {}, parallel=2, log=f).run() == 128 + signal.SIGTERM
    stopper.join()
    assert time.time() - t0 < 60 and procs[0].returncode == -signal.SIGTERM
    assert "stopped by signal 15" in log.read_text() and not queue.evaluated(paths, late)
    fd = lock_run(paths, late)
    assert fd is not None
    os.close(fd)
    monkeypatch.setattr(queue, "evaluate", evaluate)
    assert Queue([late], paths, {}, log=open(os.devnull, "w")).run() == 0 and queue.evaluated(paths, late)


def _fake_result(results, name, task, tcr, ik, seeds_step=100, config=None):
    recs = [{"episode_id": f"e{k}", "ik_failures": ik, "base_collisions": 0, "completed": k < tcr,
             "length": 10, "return": 0.0} for k in range(100)]
    doc = {"runs": [{"episodes": recs, "step": seeds_step, "config": {"seed": name, **(config or {})}}],
           "episodes": 100,
           "code": {"commit": "abc"}}
    (results / name).mkdir(parents=True, exist_ok=True)
    (results / name / f"{task}.json").write_text(json.dumps(doc))
    (results / name / "curve.json").write_text(json.dumps(
        {"step": [10, 20], "success": {"main": [0.0, tcr / 100]}, "return": {}, "episode_stats": {}}))


def test_report_tables_seed_counts_and_claims(tmp_path):
    results = tmp_path / "results"
    for s, (a, b) in enumerate([(80, 50), (86, 54)]):
        _fake_result(results, tab1_run("ssd", "task1", s).name, "task1", a, 0)
        _fake_result(results, tab1_run("n2m2", "task1", s).name, "task1", b, 0)
    t = build(results, [0, 1, 2])
    c = t["tab1"]["N²M² + SSD"]["task1"]
    assert c["seeds"] == 2 and c["summary"]["TCR"]["mean"] == pytest.approx(83) and c["summary"]["TCR"]["std"] == 3
    md = markdown(t)
    assert "| N²M² + SSD (2 seeds) | 0.00 ± 0.00 | 0.00 ± 0.00 | 83 ± 3 | 83 ± 3 | – |" in md
    lines = claims(t)
    assert any("on Task 1: **yes** — TCR 83 vs 52, PSR 83 vs 52; TCR gap 31 > the larger seed std 3; TCR/PSR by "
               "seed: seed 0 80/80 vs 50/50, seed 1 86/86 vs 54/54 (ahead on both in 2 of 2) (seeds: 2, 2)"
               in x for x in lines), lines
    assert any("on Task 2: not measured yet" in x for x in lines)
    _fake_result(results, tab1_run("ssd", "task1", 2).name, "task1", 0, 0)
    _fake_result(results, tab1_run("n2m2", "task1", 2).name, "task1", 90, 0)
    t = build(results, [0, 1, 2])
    assert "| N²M² + SSD |" in markdown(t)  # 3 seeds: no count in the label
    assert any("on Task 1: **no**" in x and "TCR gap 9 ≤ the larger seed std 39; TCR/PSR by seed:" in x
               and "seed 2 0/0 vs 90/90 (ahead on both in 2 of 3) (seeds: 3, 3)" in x for x in claims(t)), claims(t)
    one = build(results, [0])  # one seed each: no spread to compare with, the seed counts say so
    assert any("on Task 1: **yes** — TCR 80 vs 50, PSR 80 vs 50 (seeds: 1, 1)" in x for x in claims(one)), claims(one)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "curves_tab2.png").write_bytes(b"an earlier report's figure")
    write_report(results, tmp_path / "out", [0, 1, 2], notes="tuned nothing")
    assert (tmp_path / "out" / "curves.png").stat().st_size > 1000
    doc = json.loads((tmp_path / "out" / "tables.json").read_text())
    assert doc["tab1"]["N²M² + SSD"]["task1"]["config_sha256"][0] != doc["tab1"]["N²M² + SSD"]["task1"]["config_sha256"][1]
    md = (tmp_path / "out" / "TABLES.md").read_text()
    assert "## Notes\n\ntuned nothing" in md
    # Table I's figure is linked; Table II has no fine-tune yet, so no figure (the stale one is gone) and no link
    assert "Training curves: [curves.png](curves.png)" in md and "curves_tab2" not in md
    assert not (tmp_path / "out" / "curves_tab2.png").exists()
    # a segment's cells (scored before the runs' budget) say at which step; a finished one does not

    seg = tmp_path / "segment"
    budget = {"total_steps": 1_000_000}
    _fake_result(seg, tab2_run("spd", "task1", 0).name, "task1", 70, 0, seeds_step=96_000, config=budget)
    _fake_result(seg, tab2_run("rl", "task1", 0).name, "task1", 40, 0, seeds_step=1_000_000, config=budget)
    md = markdown(build(seg, [0, 1, 2]), command="python -m hpd_rearrange.experiments report --results seg")
    assert "| N²M² + SSD (Task 1) + SPD (Task 2) (1 seed; at 96k steps, mid-training) | 0.00 ± 0.00 | 0.00 ± 0.00 " \
           "| 70 ± 0 |" in md
    assert "| N²M² + SSD (Task 1) + RL (Task 2) (1 seed) | 0.00 ± 0.00 | 0.00 ± 0.00 | 40 ± 0 |" in md
    assert "Regenerate with `python -m hpd_rearrange.experiments report --results seg`." in md


def test_mean_curve_pools_seeds_and_skips_points_without_a_rate():
    cs = [{"step": [10, 20, 30, 40], "success": {"main": [None, None, 0.2, 0.4]}},
          {"step": [10, 20, 30], "success": {"main": [None, 0.0, 0.6]}}]
    steps, mu, sd = mean_curve(cs, "success")
    assert steps.tolist() == [20, 30]  # cut to the shorter run; step 10 has no rate in either seed
    assert mu.tolist() == pytest.approx([0.0, 0.4]) and sd.tolist() == pytest.approx([0.0, 0.2])
    steps, mu, sd = mean_curve([{"step": [10], "success": {}}], "success")  # a task never logged
    assert steps.size == mu.size == sd.size == 0


def test_finetune_figure_needs_a_fine_tune_not_only_its_reference(tmp_path):
    results = tmp_path / "results"
    _fake_result(results, tab1_run("ssd", "task1", 0).name, "task1", 60, 0)
    assert not plot_finetune_curves(results, [0], tmp_path / "f.png") and not (tmp_path / "f.png").exists()
    _fake_result(results, tab2_run("spd", "task2", 0).name, "task1", 30, 0)
    assert plot_finetune_curves(results, [0], tmp_path / "f.png") and (tmp_path / "f.png").stat().st_size > 1000


def test_state_controls_plan_isolates_one_thing_per_control():
    from hpd_rearrange.config import load_config
    from hpd_rearrange.train.__main__ import resolve_config
    from hpd_rearrange.train.config import TrainConfig

    runs = plan("ssd_state", [0, 1, 2])
    assert [r.name for r in runs[:3]] == ["state_ssd_s0", "state_lambda0_s0", "state_e2e_s0"] and len(runs) == 9
    over = runs[4].train_overrides("d", None)
    assert "env.seed=1" in over and "seed=1" in over and not any(o.startswith("mapmm.") for o in over)
    cfg = {r.config: load_config(TrainConfig, resolve_config(r.config)) for r in runs[:3]}
    ssd, lam0, e2e = cfg["ssd_state"], cfg["ssd_state_lambda0"], cfg["ssd_state_e2e"]
    assert ssd.ssd.enabled and ssd.ssd.coef == 0.05 and not lam0.ssd.enabled and not e2e.ssd.enabled
    assert lam0.env.tasks == ssd.env.tasks and e2e.env.tasks == {"main": sum(ssd.env.tasks.values())}
    for c in (lam0, e2e):  # everything else equal: network, learner, budget, episodes, observations
        assert (c.policy, c.ppo, c.total_steps, c.env.difficulty, c.env.waypoint_obs, c.env.obs_mode) == (
            ssd.policy, ssd.ppo, ssd.total_steps, ssd.env.difficulty, ssd.env.waypoint_obs, ssd.env.obs_mode)


@pytest.mark.sim
def test_a_benchmark_run_is_trained_scored_on_the_easy_split_and_reported(tmp_path):
    from hpd_rearrange.experiments.state_report import write_state_report
    from tests.test_eval_checkpoint import TINY as TOY

    paths = Paths(tmp_path / "runs", tmp_path / "results")
    toy = tuple(o for o in TOY if not o.startswith("total_steps")) + ("env.waypoint_obs=false", "ppo.num_minibatches=1", "total_steps=8")
    runs = [RunSpec(f"state_{m}_s0", c, toy, 0, ("main",), system="bench")
            for m, c in (("ssd", "ssd_state"), ("e2e", "ssd_state_e2e"))]
    q = Queue(runs, paths, {"state_ssd_s0": "SSD, λ = 0.05"}, eval_num=2, eval_max_steps=3, log=open(os.devnull, "w"))
    assert q.run() == 0
    doc = json.loads(paths.result(runs[0], "main").read_text())
    assert doc["name"] == "SSD, λ = 0.05" and doc["config"]["splits"] == ["easy"]
    assert doc["summary"]["easy"]["episodes"] == 2 and doc["policy"]["checkpoint"]["step"] == 8
    assert sorted(p.name for p in (paths.results / runs[0].name).iterdir()) == ["curve.json", "main.json"]
    t = write_state_report(paths.results, tmp_path / "out", [0, 1, 2], notes="nothing tuned")
    assert list(t) == ["ssd", "e2e"] and len(t["ssd"]["seeds"]) == 1
    md = (tmp_path / "out" / "TABLE.md").read_text()
    assert "| SSD, λ = 0.05 | 1 | 0.0 |" in md and "first 2 episodes of the easy" in md and "nothing tuned" in md
    assert (tmp_path / "out" / "curves.png").stat().st_size > 1000
    js = json.loads((tmp_path / "out" / "table.json").read_text())
    assert js["label"].startswith("state mode") and len(js["methods"]["e2e"]["seeds"][0]["checkpoint_sha256"]) == 64


def test_state_report_means_over_seeds(tmp_path):
    from hpd_rearrange.experiments.plan import state_run
    from hpd_rearrange.experiments.state_report import build, markdown

    def fake(name, success, picked):
        stat = lambda v: {"mean": v, "std": None, "per_seed": [v]}  # noqa: E731
        easy = {"episodes": 50, "success": stat(success),
                "stages": {k: stat(picked if k == "picked" else 0.0) for k in ("reached_object", "opened", "picked",
                                                                               "placed", "reached_goal")},
                "per_episode": {k: stat(1.0) for k in ("base_collisions", "arm_collisions", "drops")}}
        doc = {"summary": {"easy": easy}, "code": {"git_commit": "x"},
               "policy": {"checkpoint": {"step": 100, "sha256": "0" * 64, "config": {"seed": name}}}}
        (tmp_path / name).mkdir()
        (tmp_path / name / "main.json").write_text(json.dumps(doc))
        (tmp_path / name / "curve.json").write_text(json.dumps(
            {"step": [1, 2], "success": {"main": [0.0, success / 100], "pick": [None, 0.5]},
             "return": {"main": [-1.0, 1.0]}, "episode_stats": {}}))

    fake(state_run("ssd", 0).name, 10.0, 30.0)
    fake(state_run("ssd", 1).name, 20.0, 50.0)
    fake(state_run("lambda0", 0).name, 0.0, 10.0)
    t = build(tmp_path, [0, 1, 2])
    assert t["ssd"]["success"]["mean"] == 15.0 and t["ssd"]["picked"]["std"] == pytest.approx(14.142, abs=1e-3)
    assert t["ssd"]["train_success_end"]["pick"]["mean"] == 0.5  # None (no finished episode yet) is skipped
    md = markdown(t, [0, 1, 2])
    assert "| SSD, λ = 0.05 | 2 | 15.0 ± 7.1 | 0.0 ± 0.0 | 40.0 ± 14.1 | 0.0 ± 0.0 |" in md
    assert "| Multi-task, λ = 0 | 1 | 0.0 | 0.0 | 10.0 | 0.0 |" in md and "End-to-end" not in md
    (tmp_path / state_run("e2e", 0).name).mkdir()
    (tmp_path / state_run("e2e", 0).name / "main.json").write_text("{not json")
    (tmp_path / state_run("e2e", 0).name / "curve.json").write_text("{}")
    with pytest.raises(ValueError, match="main.json: not valid JSON"):
        build(tmp_path, [0])


def test_segment_trajectory_starts_at_the_prior_and_follows_each_fine_tune(tmp_path, capsys):
    from hpd_rearrange.experiments.__main__ import main
    from hpd_rearrange.experiments.segment_report import build as trajectory
    from hpd_rearrange.experiments.segment_report import markdown as trajectory_md

    seg = tmp_path / "segments"
    prior = tab1_run("ssd", "task1", 0).name
    spd, rl = tab2_run("spd", "task1", 0).name, tab2_run("rl", "task1", 0).name
    _fake_result(seg / "step0", prior, "task1", 68, 0)
    _fake_result(seg / "step0", prior, "task2", 0, 0)
    for n, (a, b) in ((96000, (70, 5)), (160000, (66, 9))):
        _fake_result(seg / f"step{n}", spd, "task1", a, 0)
        _fake_result(seg / f"step{n}", spd, "task2", b, 0)
    _fake_result(seg / "step96000", rl, "task1", 3, 0)  # scored at one step, on one task only
    (seg / "stepx").mkdir()  # not a segment folder: ignored
    t = trajectory(seg, [0, 1, 2])
    assert set(t) == {"N²M² + SSD (Task 1) + SPD (Task 2)", "N²M² + SSD (Task 1) + RL (Task 2)"}
    row = t["N²M² + SSD (Task 1) + SPD (Task 2)"]
    assert row["prior"] == [prior, tab1_run("ssd", "task1", 1).name, tab1_run("ssd", "task1", 2).name]
    assert {n: c["summary"]["TCR"]["mean"] for n, c in row["points"]["task1"].items()} == {0: 68, 96000: 70,
                                                                                          160000: 66}
    assert t["N²M² + SSD (Task 1) + RL (Task 2)"]["points"]["task2"] == {0: row["points"]["task2"][0]}
    md = trajectory_md(t)
    assert "| Fine-tune | prior (0) | 96k | 160k | paper, 1e6 |" in md
    assert "| N²M² + SSD (Task 1) + SPD (Task 2) | 68 / 68 | 70 / 70 | 66 / 66 | 85 / 78 |" in md  # on Task 1
    assert "| N²M² + SSD (Task 1) + SPD (Task 2) | 0 / 0 | 5 / 5 | 9 / 9 | 37 / 30 |" in md  # on Task 2
    assert "| N²M² + SSD (Task 1) + RL (Task 2) | 68 / 68 | 3 / 3 | – | 44 / 31 |" in md
    # the claim only at steps where the prior, SPD and RL are all scored on the original task
    assert ("- SPD keeps Task 1's TCR within 5 points of the prior (68) while RL fine-tuning loses ≥ 10: "
            "96k **yes** (SPD 70, RL 3).") in md
    _fake_result(seg / "step160000", rl, "task1", 60, 0)  # RL keeps Task 1 too: the claim fails there
    assert "96k **yes** (SPD 70, RL 3); 160k **no** (SPD 66, RL 60)." in trajectory_md(trajectory(seg, [0]))
    # a Task 2 prior at TCR 0 leaves RL nothing to lose: the claim in that direction is not testable
    seg2 = tmp_path / "segments_task2"
    spd2, rl2 = tab2_run("spd", "task2", 0).name, tab2_run("rl", "task2", 0).name
    _fake_result(seg2 / "step0", tab1_run("ssd", "task2", 0).name, "task2", 0, 0)
    _fake_result(seg2 / "step96000", spd2, "task2", 0, 0)
    _fake_result(seg2 / "step96000", rl2, "task2", 0, 0)
    assert ("- SPD keeps Task 2's TCR within 5 points of the prior (0) while RL fine-tuning loses ≥ 10: not "
            "testable — RL fine-tuning has no 10 points to lose.") in trajectory_md(trajectory(seg2, [0]))
    (seg / "step160000" / rl / "task1.json").unlink()
    assert main(["report", "segments", "--results", str(seg), "--seeds", "1"]) == 0
    assert (seg / "trajectory.png").stat().st_size > 1000
    doc = json.loads((seg / "trajectory.json").read_text())
    assert doc["N²M² + SSD (Task 1) + SPD (Task 2)"]["points"]["task1"]["160000"]["seeds"] == 1
    assert "Seeds per point: 1 (the protocol has 3)" in (seg / "TRAJECTORY.md").read_text()
    # a folder with priors only, or no folder, is an error naming it
    only_prior = tmp_path / "only_prior"
    _fake_result(only_prior / "step0", prior, "task1", 68, 0)
    capsys.readouterr()
    assert main(["report", "segments", "--results", str(only_prior)]) == 2
    assert f"{only_prior}: no Table II fine-tune is scored" in capsys.readouterr().err
    assert main(["report", "segments", "--results", str(tmp_path / "missing")]) == 2
    assert "missing: no such segments folder" in capsys.readouterr().err


def _spd_and_rl_segments(seg, rl_at_160k: float) -> str:
    """The prior (68) and SPD / RL scored on Task 1 at 96k (70 / 16) and 160k (69 / rl_at_160k); the RL run's name."""

    spd, rl = tab2_run("spd", "task1", 0).name, tab2_run("rl", "task1", 0).name
    _fake_result(seg / "step0", tab1_run("ssd", "task1", 0).name, "task1", 68, 0)
    for n, (a, b) in ((96000, (70, 16)), (160000, (69, rl_at_160k))):
        _fake_result(seg / f"step{n}", spd, "task1", a, 0)
        _fake_result(seg / f"step{n}", rl, "task1", b, 0)
    return rl


def test_a_diverged_run_is_marked_and_answers_no_forgetting_claim(tmp_path, capsys):
    from hpd_rearrange.experiments.__main__ import main

    seg = tmp_path / "segments"
    rl = _spd_and_rl_segments(seg, 0)
    (seg / "diverged.json").write_text(json.dumps({rl: {"step": 120000, "evidence": "its KL ran off."}}))
    assert main(["report", "segments", "--results", str(seg), "--seeds", "1"]) == 0
    md = (seg / "TRAJECTORY.md").read_text()
    # before the divergence the claim is answered; after it, the RL point is marked and the claim is not
    assert "| N²M² + SSD (Task 1) + RL (Task 2) | 68 / 68 | 16 / 16 | 0 / 0 † | 44 / 31 |" in md
    assert f"- {rl}: diverged at step 120,000. its KL ran off." in md
    assert f"96k **yes** (SPD 70, RL 16); 160k **not answered** (SPD 69, RL 0; diverged: {rl})." in md
    # bad annotations are errors naming the file and field
    (seg / "diverged.json").write_text(json.dumps({rl: {"step": "late", "evidence": "x"}}))
    capsys.readouterr()
    assert main(["report", "segments", "--results", str(seg), "--seeds", "1"]) == 2
    assert f"diverged.json: {rl}.step: expected a positive integer, got 'late'" in capsys.readouterr().err
    (seg / "diverged.json").write_text(json.dumps({rl: {"step": 5}}))
    assert main(["report", "segments", "--results", str(seg), "--seeds", "1"]) == 2
    assert f"diverged.json: {rl}.evidence: expected the text" in capsys.readouterr().err


def test_a_run_trained_again_from_before_its_divergence_answers_the_claim_again(tmp_path, capsys):
    """diverged.json's `rerun`: the diverged run's scores are archived, the step folders hold the
    rerun's, which are marked ‡ (not †) and answer the claim; a bad rerun entry names its field."""
    from hpd_rearrange.experiments.__main__ import main

    seg = tmp_path / "segments"
    rl = _spd_and_rl_segments(seg, 30)
    _fake_result(seg / "diverged" / "rl_unbounded" / "step160000", rl, "task1", 0, 0)  # the diverged run's score
    entry = {"step": 120000, "evidence": "its KL ran off.",
             "rerun": {"from": 96000, "change": "sac.max_abs_mean=5", "archived": "diverged/rl_unbounded"}}
    (seg / "diverged.json").write_text(json.dumps({rl: entry}))
    assert main(["report", "segments", "--results", str(seg), "--seeds", "1"]) == 0
    md = (seg / "TRAJECTORY.md").read_text()
    assert "| N²M² + SSD (Task 1) + RL (Task 2) | 68 / 68 | 16 / 16 | 30 / 30 ‡ | 44 / 31 |" in md
    assert "†" not in md.split("Runs whose training diverged")[0]
    assert ("Rerun from its checkpoint at step 96,000 with sac.max_abs_mean=5: its points after 96k are the "
            "rerun's (‡); the diverged run's scores are kept in `diverged/rl_unbounded`.") in md
    assert "96k **yes** (SPD 70, RL 16); 160k **yes** (SPD 69, RL 30 ‡)." in md
    for bad, message in (({**entry["rerun"], "from": 120000}, "rerun.from: expected a step in [0, 120000)"),
                         ({**entry["rerun"], "change": " "}, "rerun.change: expected the text"),
                         ({**entry["rerun"], "archived": "nowhere"}, "rerun.archived: expected a folder under")):
        (seg / "diverged.json").write_text(json.dumps({rl: {**entry, "rerun": bad}}))
        capsys.readouterr()
        assert main(["report", "segments", "--results", str(seg), "--seeds", "1"]) == 2
        assert f"diverged.json: {rl}.{message}" in capsys.readouterr().err


def test_a_cell_refuses_to_pool_seeds_trained_with_different_configs(tmp_path):
    results = tmp_path / "results"
    cfg = {"sac": {"updates_per_step": 8.0, "lr": 1e-4}, "mapmm": {"seed": 0}, "log": {"run_dir": "a"}}
    _fake_result(results, tab1_run("ssd", "task2", 0).name, "task2", 10, 0, config={**cfg, "torch_threads": 1})
    # other seeds, run folders and priors, execution settings, and a field the older run lacks, are not differences
    _fake_result(results, tab1_run("ssd", "task2", 1).name, "task2", 20, 0,
                 config={**cfg, "mapmm": {"seed": 1}, "log": {"run_dir": "b"}, "bc": {"new_field": 1},
                         "torch_threads": 2, "device": "cuda"})
    assert build(results, [0, 1])["tab1"]["N²M² + SSD"]["task2"]["seeds"] == 2
    _fake_result(results, tab1_run("ssd", "task2", 2).name, "task2", 30, 0,
                 config={**cfg, "sac": {"updates_per_step": 4.0, "lr": 1e-4}})
    with pytest.raises(ValueError, match=r"ssd_task2_s2/task2.json: one table cell pools runs trained with different "
                                         r"configs: sac.updates_per_step \(8.0 vs 4.0\)"):
        build(results, [0, 1, 2])


def test_progress_writes_the_curves_of_training_runs_only(tmp_path, capsys):
    from hpd_rearrange.experiments.__main__ import main

    root, results, out = tmp_path / "runs", tmp_path / "results", tmp_path / "progress"
    run_dir = root / "ssd_task1_s0"
    run_dir.mkdir(parents=True)
    hist = [{"step": 640 * k, "update": k, "steps_per_s": 150.0, "success": {"main": 0.1 * k, "pick": None},
             "return": {"main": 1.0}, "episode_stats": {"main": {"ik_failures": 3.0}}} for k in (1, 2)]
    (run_dir / "history.json").write_text(json.dumps(hist))
    args = ["progress", "tab1", "--seeds", "1", "--root", str(root), "--results", str(results), "--out", str(out)]
    assert main(args) == 0
    line = capsys.readouterr().out
    assert "ssd_task1_s0: step 1280, success main 0.20, 150 steps/s →" in line and "n2m2" not in line
    (run_dir / "summary.json").write_text(json.dumps({"steps": 1280, "total_steps": 1280 + 540 * 150}))
    assert main(args) == 0
    assert "150 steps/s (~0.1 h to 82280 at that speed) →" in capsys.readouterr().out
    curve = json.loads((out / "ssd_task1_s0_curve_in_progress.json").read_text())
    assert curve["step"] == [640, 1280] and curve["success"]["main"] == [0.1, 0.2]
    assert curve["episode_stats"]["ik_failures"] == [[640, 3.0], [1280, 3.0]]
    # results kept from an earlier machine while the run trains again (for its checkpoint): still in progress
    _fake_result(results, "ssd_task1_s0", "task1", 50, 0)
    assert main(args) == 0
    assert "ssd_task1_s0 (trained again for its checkpoint): step 1280" in capsys.readouterr().out
    assert (out / "ssd_task1_s0_curve_in_progress.json").exists()
    # once the run is trained and evaluated its curve lives in the results: the in-progress file goes
    (run_dir / "summary.json").write_text(json.dumps({"steps": 1280, "total_steps": 1280}))
    (run_dir / "checkpoints").mkdir()
    (run_dir / "checkpoints" / "last.pt").write_bytes(b"")  # trained() reads the summary's budget, not this
    assert main(args) == 0
    assert not (out / "ssd_task1_s0_curve_in_progress.json").exists()
    assert "no run of tab1 is training" in capsys.readouterr().out
    (results / "ssd_task1_s0" / "task1.json").unlink()
    (run_dir / "history.json").write_text("[{")
    assert main(args) == 2
    assert f"{run_dir / 'history.json'}: not a training history" in capsys.readouterr().err


def test_table2_fine_tunes_take_the_plans_mean_bound_also_when_they_resume(tmp_path):
    """The mean bound was set on Table II's fine-tunes mid-run: a fresh start and a resume from a
    checkpoint (whose own config lacks it) both train with it; other overrides stay the checkpoint's."""
    from hpd_rearrange.experiments.queue import Paths, train_command

    paths = Paths(tmp_path / "runs", tmp_path / "results")
    for method in ("rl", "rl_kl", "spd"):
        run = tab2_run(method, "task1", 0)
        fresh = train_command(paths, run)
        assert "--config" in fresh and "sac.max_abs_mean=5" in fresh and f"finetune.method={method}" in fresh
        paths.checkpoint(run).parent.mkdir(parents=True)
        paths.checkpoint(run).write_bytes(b"x")
        resumed = train_command(paths, run)
        assert "--resume" in resumed and "sac.max_abs_mean=5" in resumed
        assert not [a for a in resumed if a.startswith(("finetune.", "seed=", "mapmm.seed="))]
        assert not [a for a in fresh + resumed if a.startswith("torch_threads=")]  # the config's unless asked


def test_threads_reach_every_training_the_queue_starts_or_resumes(tmp_path, monkeypatch):
    """`run --threads N` gives each training N torch threads, on a fresh start and on a resume (an
    execution setting: a run may resume with more threads than it started with)."""
    from hpd_rearrange.experiments import queue
    from hpd_rearrange.experiments.__main__ import main
    from hpd_rearrange.experiments.queue import Paths, train_command

    paths = Paths(tmp_path / "runs", tmp_path / "results")
    run = tab2_run("spd", "task1", 0)
    assert train_command(paths, run, threads=2)[-1] == "torch_threads=2"
    paths.checkpoint(run).parent.mkdir(parents=True)
    paths.checkpoint(run).write_bytes(b"x")
    resumed = train_command(paths, run, threads=2)
    assert "--resume" in resumed and resumed[-1] == "torch_threads=2"
    seen = {}

    def run_queue(self):
        seen["threads"] = self.threads
        return 0

    monkeypatch.setattr(queue.Queue, "run", run_queue)
    args = ["run", "tab1", "--seeds", "1", "--root", str(tmp_path / "runs"), "--results", str(tmp_path / "results")]
    assert main([*args, "--threads", "2"]) == 0 and seen == {"threads": 2}
    assert main(args) == 0 and seen == {"threads": None}


def test_the_forgetting_claim_is_answered_only_where_the_prior_has_points_to_lose(tmp_path):
    results = tmp_path / "results"
    _fake_result(results, tab1_run("ssd", "task1", 0).name, "task1", 70, 0)
    _fake_result(results, tab2_run("spd", "task1", 0).name, "task1", 68, 0)
    _fake_result(results, tab2_run("rl", "task1", 0).name, "task1", 40, 0)
    lines = claims(build(results, [0]))
    assert any("SPD keeps Task 1's TCR within 5 points while RL fine-tuning loses ≥ 10: **yes** — Task 1 TCR: "
               "task-specific 70, after SPD 68, after RL 40" in x for x in lines), lines
    assert any("SPD keeps Task 2's TCR" in x and "not measured yet" in x for x in lines), lines
    # more task-specific seeds than fine-tuned ones: the fine-tunes are held to the priors they started
    # from (seed 0's 70), not to the mean over seeds they did not start from (43, which RL is within 10 of)
    for s in (1, 2):
        _fake_result(results, tab1_run("ssd", "task1", s).name, "task1", 30, 0)
    lines = claims(build(results, [0, 1, 2]))
    assert any("SPD keeps Task 1's TCR within 5 points while RL fine-tuning loses ≥ 10: **yes** — Task 1 TCR: "
               "task-specific 70 (the fine-tunes' prior, seed 0; Table I's cell: 43), after SPD 68, after RL 40 "
               "(seeds: 3, 1, 1)" in x for x in lines), lines
    # a prior trained again for its checkpoint: the fine-tunes read the retraining's weights, so they
    # are held to its score (75: SPD's 68 is 7 below it), while Table I keeps the first training's
    rep = results / tab1_run("ssd", "task1", 0).name / "reproduction.json"
    rep.write_text(json.dumps({"task1": {"kept": {"metrics": {"TCR": 70}}, "retrained": {"metrics": {
        "AIKF": 1.0, "ABC": 0.0, "TCR": 75.0, "PSR": 70.0, "episodes": 100}}}}))
    t = build(results, [0, 1, 2])
    assert t["priors"]["task1"][0]["TCR"] == 75 and t["priors"]["task1"][1]["TCR"] == 30
    assert any("SPD keeps Task 1's TCR within 5 points while RL fine-tuning loses ≥ 10: **no** — Task 1 TCR: "
               "task-specific 75 (the fine-tunes' prior, seed 0; Table I's cell: 43), after SPD 68" in x
               for x in claims(t)), claims(t)
    rep.write_text(json.dumps({"task1": {"kept": {}}}))
    with pytest.raises(ValueError, match=r"reproduction.json: field 'task1.retrained.metrics.TCR' is missing"):
        build(results, [0])
    rep.unlink()
    # a Task 2 prior that completes nothing leaves RL nothing to forget: neither yes nor no
    _fake_result(results, tab1_run("ssd", "task2", 0).name, "task2", 0, 0)
    _fake_result(results, tab2_run("spd", "task2", 0).name, "task2", 0, 0)
    _fake_result(results, tab2_run("rl", "task2", 0).name, "task2", 0, 0)
    line = next(x for x in claims(build(results, [0])) if "SPD keeps Task 2's TCR" in x)
    assert line == ("- SPD keeps Task 2's TCR within 5 points while RL fine-tuning loses ≥ 10: not testable — the "
                    "task-specific policy's Task 2 TCR is 0, so RL fine-tuning has no 10 points to lose (seeds: 1)")


def test_runs_stopped_part_way_go_on_before_runs_from_zero(tmp_path, monkeypatch):
    """A queue restarted with one slot resumes the run that has a checkpoint before it starts the
    runs ahead of it in the plan from zero, and a fine-tune still waits for its prior."""
    from hpd_rearrange.experiments import queue

    first = RunSpec("first_s0", "mapmm_task1_ssd", (), 0, ("task1",))
    prior = RunSpec("prior_s0", "mapmm_task1_ssd", (), 0, ("task1",))
    tune = RunSpec("tune_s0", "mapmm_task1_ssd", (), 0, ("task1",), prior="prior_s0")
    halfway = RunSpec("halfway_s0", "mapmm_task1_ssd", (), 0, ("task1",))
    paths = Paths(tmp_path / "runs", tmp_path / "results")
    for run in (tune, halfway):  # both stopped part-way; the fine-tune's prior is not trained yet
        (paths.run_dir(run) / "checkpoints").mkdir(parents=True)
        paths.checkpoint(run).write_bytes(b"x")
        (paths.run_dir(run) / "summary.json").write_text(json.dumps({"steps": 4, "total_steps": 8}))
    _fake_trainings(monkeypatch, {r.name: 0.0 for r in (first, prior, tune, halfway)})
    started = []
    command = queue.train_command
    monkeypatch.setattr(queue, "train_command",
                        lambda paths, run, **kw: started.append(run.name) or command(paths, run, **kw))
    monkeypatch.setattr(queue, "evaluate", lambda paths, run, label, **kw: _write_scores(paths, run))
    monkeypatch.setattr(Queue, "_keep_policy", lambda self, run: None)  # the fake checkpoints hold no actor
    with open(os.devnull, "w") as f:
        assert Queue([first, prior, tune, halfway], paths, {}, parallel=1, log=f).run() == 0
    assert started == ["halfway_s0", "first_s0", "prior_s0", "tune_s0"]
