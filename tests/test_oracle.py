"""The oracle expert: its arm planner's pieces, and whole episodes solved through the action interface."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from hpd_rearrange.oracle.arm_ik import ArmIK, joint_step_action
from hpd_rearrange.oracle.arm_plan import ArmPlanner, scene_boxes
from hpd_rearrange.scenes.store import SceneStore


@pytest.fixture(scope="module")
def planner():
    return ArmPlanner(ArmIK())


def test_ik_reaches_a_point_and_actions_are_bounded(planner):
    q0 = torch.tensor([[0.0, -0.9, 0.0, 1.4, 0.0, 1.0, 0.0]])
    target = torch.tensor([0.6, 0.1, 0.9])
    q, res = planner.solve(target, q0, q0)
    assert res < 0.005
    assert torch.allclose(planner.ik.forward(q)[0], target, atol=0.005)
    a = joint_step_action(q0, q)
    assert a.abs().max() <= 1.0


def test_roll_joints_are_held_unless_freed(planner):
    """Fetch's three roll joints are continuous; pytorch_kinematics reports (0, 0) for them. A solve
    holds them where they are (near 0: at 0) unless the planner frees them (±π)."""
    ik = planner.ik
    assert ik.continuous.tolist() == [False, False, True, False, True, False, True]
    assert torch.allclose(ik.upper[ik.continuous], torch.full((3,), np.pi))
    q0 = torch.tensor([[0.0, -0.9, 0.02, 1.4, 0.5, 1.0, 0.0]])
    lo, hi = ik.bounds(q0)
    assert lo[0, 2] == hi[0, 2] == 0.0 and lo[0, 4] == hi[0, 4] == 0.5  # snapped to 0 / held at 0.5
    assert lo[0, 1] == ik.lower[1] and hi[0, 3] == ik.upper[3]  # bounded joints keep their limits
    flo, fhi = ik.bounds(q0, free_rolls=True)
    assert torch.equal(flo[0], ik.lower) and torch.equal(fhi[0], ik.upper)
    target = torch.tensor([0.45, 0.35, 1.1])
    q_held, _ = planner.solve(target, q0, q0)
    assert float(q_held[0, 2]) == 0.0 and float(q_held[0, 4]) == 0.5 and float(q_held[0, 6]) == 0.0
    with planner.rolls_free():
        q_free, res = planner.solve(target, q0, q0)
    assert not planner.free_rolls  # the block restores the default
    assert res < 0.005 and float((q_free[0, [2, 4, 6]] - q0[0, [2, 4, 6]]).abs().max()) > 0.01


def test_collision_check_sees_a_box_in_the_arms_way(planner):
    q = torch.tensor([[0.0, -0.9, 0.0, 1.4, 0.0, 1.0, 0.0]])
    pts = planner.arm_points(q).numpy()
    centre = pts[len(pts) // 2]
    box = np.array([[*(centre - 0.02), *(centre + 0.02)]], dtype=np.float32)
    assert planner.collisions(q, (0.0, 0.0, 0.0), box) > 0
    far = box + np.array([5.0, 5.0, 0.0, 5.0, 5.0, 0.0], dtype=np.float32)
    assert planner.collisions(q, (0.0, 0.0, 0.0), far) == 0
    # The same box in a rotated base frame: rotating the base by 90° moves the arm away from it.
    assert planner.collisions(q, (0.0, 0.0, np.pi / 2), box) == 0


def test_scene_boxes_cover_walls_and_open_drawers():
    spec = SceneStore().get("val_0002")
    closed = scene_boxes(spec)
    rec = next(r for r in spec.receptacles if r.kind == "drawer_cabinet")
    lk = rec.links[0]
    opened = scene_boxes(spec, {(rec.id, lk.name): lk.joint.limits[1]})
    assert len(closed) == len(opened) == len(spec.walls) + sum(len(r.parts) + sum(len(k.parts) for k in r.links)
                                                               for r in spec.receptacles)
    moved = np.abs(opened - closed).max(axis=1) > 1e-6
    assert moved.sum() == len(lk.parts)  # exactly the opened drawer's boxes moved


@pytest.mark.sim
@pytest.mark.parametrize("split,index", [("easy", 0), ("hard", 2), ("easy", 22), ("easy", 34)])
def test_oracle_solves_episodes_through_actions(split, index):
    """easy_00000 (counter → drawer-cabinet top), hard_00002 (object inside a drawer), easy_00022
    (object on a lower shelf board, under the next board: the level pick) and easy_00034 (a box on a
    shelf's top board, 1.3 m: reachable only with the roll joints free, the planner's fallback)."""
    from hpd_rearrange.envs import make_env
    from hpd_rearrange.oracle.certify import run_episode
    from hpd_rearrange.oracle.expert import OracleExpert

    env = make_env("main", episodes=split)
    result = run_episode(env, OracleExpert(env), index)
    env.close()
    assert result["solved"], result
    assert result["steps"] <= 1500
    assert result["stages"]["picked"] and result["stages"]["placed"]
    if split == "hard":
        assert result["stages"]["opened"]
    json.dumps(result)  # the certification record is plain JSON


@pytest.mark.parametrize("limit", ["0", "-3"])
def test_certify_rejects_a_non_positive_limit_before_any_work(limit, tmp_path, capsys):
    from hpd_rearrange.oracle.__main__ import main

    out = tmp_path / "cert"
    with pytest.raises(SystemExit) as e:
        main(["certify", "--split", "easy", "--limit", limit, "--out", str(out)])
    assert e.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "--limit" in err[0] and repr(limit) in err[0]
    assert not out.exists()  # no 0-episode certification written


def test_certify_an_episode_file_is_named_after_it_and_resumes(tmp_path):
    # Fresh episodes (`episodes generate --seed …`) are certified from their file. A finished
    # partial log resumes without running anything; lines of another file's episodes or of
    # another version of the expert are not reused.
    import dataclasses

    from hpd_rearrange.episodes.schema import save_dataset
    from hpd_rearrange.episodes.store import load_split
    from hpd_rearrange.oracle.certify import certify, expert_digest

    ds = load_split("easy")
    sub = dataclasses.replace(ds, episodes=ds.episodes[:2])
    path = tmp_path / "fresh_easy_s7.json.gz"
    save_dataset(sub, path)
    out = tmp_path / "cert"
    out.mkdir()
    recs = [{"index": k, "episode_id": ep.episode_id, "solved": k == 0, "steps": 400 + k,
             "failure": None if k == 0 else "timeout", "expert": expert_digest()} for k, ep in enumerate(sub.episodes)]
    stale = {**recs[1], "episode_id": "another_file_00001", "solved": True}
    older = {**recs[1], "expert": "an-older-expert", "solved": True}
    lines = (*recs, stale, older)  # a later line for an index would win if it were reused
    (out / ".fresh_easy_s7.partial.jsonl").write_text("\n".join(json.dumps(r) for r in lines) + "\n")
    summary = certify(str(path), out, workers=1)
    assert summary["split"] == "fresh_easy_s7" and summary["source"] == str(path)
    assert summary["episodes"] == 2 and summary["solved"] == 1 and summary["failures"] == {"timeout": 1}
    saved = json.loads((out / "fresh_easy_s7.json").read_text())
    assert [r["episode_id"] for r in saved["episodes"]] == [ep.episode_id for ep in sub.episodes]
    assert not (out / ".fresh_easy_s7.partial.jsonl").exists()


def test_certify_names_a_missing_episode_file(tmp_path, capsys):
    from hpd_rearrange.oracle.__main__ import main

    assert main(["certify", "--episodes", str(tmp_path / "none.json.gz"), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "none.json.gz" in err[0]


def test_a_terminated_certification_leaves_no_workers(tmp_path):
    # SIGTERM to `certify` (a queue or a scheduler stopping it) must take its spawned pool
    # workers down too; the partial log keeps what finished, for the resume.
    import os
    import signal
    import subprocess
    import sys
    import time

    def children(pid):
        out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
        return [int(p) for p in out.split()]

    p = subprocess.Popen([sys.executable, "-m", "hpd_rearrange.oracle", "certify", "--split", "easy", "--limit", "4",
                          "--workers", "2", "--out", str(tmp_path / "cert")],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={**os.environ, "PYTHONPATH": os.getcwd()})
    deadline = time.time() + 120
    kids = []
    while time.time() < deadline and len(kids) < 3:  # the manager and two pool workers
        time.sleep(0.5)
        kids = children(p.pid)
    assert len(kids) >= 3, kids
    time.sleep(2.0)
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=60) == 143
    time.sleep(1.0)
    alive = [k for k in kids if os.path.exists(f"/proc/{k}") and "zombie" not in open(f"/proc/{k}/status").read()]
    assert not alive, alive
