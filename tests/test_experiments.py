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

from hpd_rearrange.experiments.plan import FINETUNE, RunSpec, plan, tab1_run
from hpd_rearrange.experiments.queue import Paths, Queue, trained
from hpd_rearrange.experiments.report import build, claims, markdown, write_report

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


def _tiny_runs(steps: int) -> list[RunSpec]:
    over = (*TINY, f"total_steps={steps}")
    a = RunSpec("ssd_task1_s0", "mapmm_task1_ssd", over, 0, ("task1",))
    b = RunSpec("ssd_task1_spd_task2_s0", "mapmm_task1_ssd", (*over, "finetune.method=spd"), 0, ("task1",),
                prior="ssd_task1_s0")
    return [b, a]  # listed out of order: the queue must still train the prior first


def test_queue_trains_priors_first_evaluates_and_never_redoes_a_run(tmp_path):
    paths = Paths(tmp_path / "runs", tmp_path / "results")
    runs = _tiny_runs(48)
    q = Queue(runs, paths, {}, eval_num=1, log=open(os.devnull, "w"))
    assert q.run() == 0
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
    ckpt = root / "ssd_task1_s0" / "checkpoints" / "last.pt"
    deadline = time.time() + 120
    while not ckpt.exists() and time.time() < deadline:
        time.sleep(0.5)
    assert ckpt.exists(), p.stderr.read() if p.poll() is not None else "no checkpoint in 120 s"
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 128 + signal.SIGTERM, err
    assert "run the same command to continue" in err
    from hpd_rearrange.train.checkpoint import load_checkpoint

    step = load_checkpoint(ckpt)["step"]
    assert 0 < step < 4000
    assert not (results / "ssd_task1_s0").exists()
    # The next queue resumes the run (its log says so) instead of starting it again.
    runs = [RunSpec("ssd_task1_s0", "mapmm_task1_ssd", (*TINY, "total_steps=4000"), 0, ("task1",))]
    train_cmd = __import__("hpd_rearrange.experiments.queue", fromlist=["train_command"]).train_command
    cmd = train_cmd(Paths(root, results), runs[0])
    assert "--resume" in cmd and str(ckpt) in cmd


def _fake_result(results, name, task, tcr, ik, seeds_step=100):
    recs = [{"episode_id": f"e{k}", "ik_failures": ik, "base_collisions": 0, "completed": k < tcr,
             "length": 10, "return": 0.0} for k in range(100)]
    doc = {"runs": [{"episodes": recs, "step": seeds_step, "config": {"seed": name}}], "episodes": 100,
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
    assert any("on Task 1: **yes** — TCR 83 vs 52" in x for x in lines), lines
    assert any("on Task 2: not measured yet" in x for x in lines)
    _fake_result(results, tab1_run("ssd", "task1", 2).name, "task1", 0, 0)
    _fake_result(results, tab1_run("n2m2", "task1", 2).name, "task1", 90, 0)
    t = build(results, [0, 1, 2])
    assert "| N²M² + SSD |" in markdown(t)  # 3 seeds: no count in the label
    assert any("on Task 1: **no**" in x for x in claims(t))
    write_report(results, tmp_path / "out", [0, 1, 2], notes="tuned nothing")
    assert (tmp_path / "out" / "curves.png").stat().st_size > 1000
    doc = json.loads((tmp_path / "out" / "tables.json").read_text())
    assert doc["tab1"]["N²M² + SSD"]["task1"]["config_sha256"][0] != doc["tab1"]["N²M² + SSD"]["task1"]["config_sha256"][1]
    assert "## Notes\n\ntuned nothing" in (tmp_path / "out" / "TABLES.md").read_text()
