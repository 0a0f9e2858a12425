"""The offline base planner of the scripted reference, and the planned reference on pinned episodes
that the reactive A* reference failed (task1 #12: 20 IK failures; #0: 20 IK failures)."""

from __future__ import annotations

import numpy as np
import torch

from hpd_rearrange.mapmm.planner import MAX_ANG, MAX_LIN, gripper_progress, plan_base, reach_table
from hpd_rearrange.mapmm.reference import run_reference
from hpd_rearrange.mapmm.spec import load_eval_set

torch.set_num_threads(1)


def test_reach_table_holds_the_carry_pose_and_not_far_poses():
    tab = reach_table()
    assert 0.2 < tab.mean() < 0.9
    # around the carry pose (d 0.75 m, z 0.9–1.0, α 0, ρ 0) reachable; nothing at ρ ±120° with α ∓75°
    assert tab[2:, 3, 5, 6].all() and tab[1:3, 2:5, 5, 6].all()
    assert not tab[:, :, 0, -1].any() and not tab[:, :, -1, 0].any()


def test_progress_ends_at_the_last_goal_and_moves_at_most_one_step():
    ep = load_eval_set("task1").episodes[12]
    pr = gripper_progress(ep)
    d = np.linalg.norm(np.diff(pr["poses"][:, :3], axis=0), axis=1)
    assert d.max() <= 0.01 + 1e-5
    assert np.allclose(pr["poses"][-1, :3], ep.goals[-1].pose[:3], atol=1e-4)
    assert pr["goals"][0] == 0 and pr["goals"][-1] == len(ep.goals) - 1


def test_plan_is_clean_and_within_the_base_speeds():
    ep = load_eval_set("task1").episodes[12]
    p = plan_base(ep)
    assert p["bad_states"] == 0
    kb, keys = p["key_base"], p["keys"]
    steps = np.diff(keys)[:, None]
    lin = np.linalg.norm(np.diff(kb[:, :2], axis=0), axis=1)[:, None]
    ang = np.abs((np.diff(kb[:, 2]) + np.pi) % (2 * np.pi) - np.pi)[:, None]
    assert (lin <= MAX_LIN * steps + 1e-4).all() and (ang <= MAX_ANG * steps + 1e-4).all()


def test_planned_reference_solves_a_pinned_episode_the_astar_one_failed():
    ep = load_eval_set("task1").episodes[12]
    recs, _ = run_reference([ep], "task1")
    assert recs[0]["completed"] and recs[0]["ik_failures"] == 0 and recs[0]["base_collisions"] == 0, recs
