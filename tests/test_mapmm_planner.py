"""The offline base planner of the scripted reference, and the planned reference on pinned episodes
that the reactive A* reference failed (task1 #12: 20 IK failures; #0: 20 IK failures), and on
Task 2 episodes the first planned reference failed (task2 #0: progress stuck at an in-place turn;
#71: the arm slid into another IK branch after close poses)."""

from __future__ import annotations

import numpy as np
import torch

from hpd_rearrange.mapmm.planner import (
    D_COARSE,
    JOINT_MARGIN,
    MAX_ANG,
    MAX_LIN,
    PlanWeights,
    gripper_progress,
    plan_base,
    reach_table,
)
from hpd_rearrange.mapmm.reference import run_reference
from hpd_rearrange.mapmm.spec import load_eval_set

torch.set_num_threads(1)


def test_reach_table_holds_the_carry_pose_and_not_far_poses():
    tab = reach_table()
    assert 0.2 < tab.mean() < 0.9
    d = list(D_COARSE)
    i75, i65, i85 = d.index(0.75), d.index(0.65), d.index(0.85)
    # around the carry pose (d 0.75 m, z 0.9–1.0, α 0, ρ 0) reachable; nothing at ρ ±120° with α ∓75°
    assert tab[2:, i75, 5, 6].all() and tab[1:3, i65:i85 + 1, 5, 6].all()
    assert not tab[:, :, 0, -1].any() and not tab[:, :, -1, 0].any()


def test_strict_reach_drops_poses_that_press_a_joint_limit():
    loose, strict = reach_table(), reach_table(JOINT_MARGIN)
    assert (strict <= loose).all() and strict.sum() < loose.sum()
    d = list(D_COARSE)
    # the carry pose keeps its margin; the cells that lose it are mostly close poses (the wrist
    # flex at its stop)
    assert strict[2:, d.index(0.75), 5, 6].all()
    dist = np.broadcast_to(D_COARSE[None, :, None, None], loose.shape)
    assert dist[loose & ~strict].mean() < dist[strict].mean() - 0.05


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


def test_task2_plan_pays_for_non_strict_states():
    # task2 #71 failed with 20 IK failures after the door: close poses earlier had slid the arm
    # into another branch. With a door, the plan avoids non-strict states where it can.
    ep = load_eval_set("task2").episodes[71]
    p = plan_base(ep)
    p0 = plan_base(ep, weights=PlanWeights(strict=0.0))
    assert p["bad_states"] == 0 and p["loose_states"] < p0["loose_states"], (p["loose_states"], p0["loose_states"])


def test_progress_follows_the_desired_pose_through_an_in_place_turn():
    # task2 #0: after the pick the path turns in place at the pre-pose; a position-only match
    # stuck there, the base stopped and the episode ended at 20 IK failures.
    from hpd_rearrange.mapmm.env import MapMMConfig, MapMMVecEnv
    from hpd_rearrange.mapmm.reference import ReferencePolicy

    ep = load_eval_set("task2").episodes[0]
    env = MapMMVecEnv(MapMMConfig(main_task="task2", tasks={"main": 1}), episodes=[ep])
    env.reset(seed=0)
    pol = ReferencePolicy(env)
    D = pol.plan(ep)["poses"]
    worst = 0.0
    for t in range(230):
        act = pol.act()
        if t >= env.cfg.head_start_steps:
            des = env.motion.desired[0].numpy()
            k = pol._k[0]
            worst = max(worst, float(np.linalg.norm(D[k, :3] - des[:3])), 1.0 - abs(float(D[k, 3:7] @ des[3:7])))
        _, _, term, trunc, info = env.step(act)
        assert not bool(term[0] | trunc[0]) and not bool(info["ik_failure"][0])
    assert int(info["goal_index"][0]) >= 1  # past the pick
    assert worst < 1e-3, worst


def test_replan_starts_at_the_given_pose_and_step():
    ep = load_eval_set("task1").episodes[12]
    p0 = plan_base(ep)
    k = 60
    start = tuple(float(v) for v in p0["base"][k] + np.array([0.03, -0.02, 0.1]))
    p = plan_base(ep, progress=p0["progress"], start=start, from_step=k)
    assert p["replan"] and p["keys"][0] == k + 6
    assert np.allclose(p["base"][:k + 1], np.array(start)[None], atol=1e-6)
    assert p["bad_states"] == 0
    # the first keyframe is reachable from the replanning pose within the base speeds
    lin = np.linalg.norm(p["key_base"][0, :2] - np.array(start[:2]))
    assert lin <= MAX_LIN * 6 + 1e-4, lin


def test_reference_replans_when_its_base_falls_off_the_plan():
    # task2 #57: the base fell behind its plan near a box and the arm failed 20 times (892 steps);
    # planning again from the actual pose (opt-in) completes it with no failure.
    from hpd_rearrange.mapmm.env import MapMMConfig, MapMMVecEnv
    from hpd_rearrange.mapmm.reference import ReferencePolicy

    ep = load_eval_set("task2").episodes[57]
    env = MapMMVecEnv(MapMMConfig(main_task="task2", tasks={"main": 1}), episodes=[ep])
    env.reset(seed=0)
    pol = ReferencePolicy(env, replan=True)
    for _ in range(3000):
        _, _, term, trunc, info = env.step(pol.act())
        if bool(term[0] | trunc[0]):
            break
    assert pol.replans >= 1
    assert bool(info["success"][0]) and int(info["ik_failures"][0]) == 0, (int(info["ik_failures"][0]), int(info["base_collisions"][0]))


def test_replanning_is_opt_in_and_idle_rows_are_not_planned():
    from hpd_rearrange.mapmm.env import MapMMConfig, MapMMVecEnv
    from hpd_rearrange.mapmm.reference import ReferencePolicy

    ep = load_eval_set("task1").episodes[12]
    counts = {}
    for replan in (False, True):
        env = MapMMVecEnv(MapMMConfig(main_task="task1", tasks={"main": 1}), episodes=[ep])
        env.reset(seed=0)
        pol = ReferencePolicy(env, replan=replan)
        for t in range(env.cfg.head_start_steps + 3):
            if t == env.cfg.head_start_steps:
                env.base[0, :2] += 0.3  # knock the base 0.4 m off its plan
            env.step(pol.act())
        counts[replan] = pol._last_replan[0] >= 0  # a replan was tried
    assert counts == {False: False, True: True}, counts
    env = MapMMVecEnv(MapMMConfig(main_task="task1", tasks={"main": 2}), episodes=[ep, load_eval_set("task1").episodes[0]])
    env.reset(seed=0)
    pol = ReferencePolicy(env)
    pol.idle[1] = True
    act = pol.act()
    assert float(act[1].abs().sum()) == 0.0 and set(pol._plans) == {ep.episode_id}


def _sideways(p: dict) -> float:
    """Sum over the plan's keyframe moves of their deviation from a constant-curvature arc (m)."""
    kb = p["key_base"]
    dx, dy = np.diff(kb[:, 0]), np.diff(kb[:, 1])
    c, s = np.cos(kb[:-1, 2]), np.sin(kb[:-1, 2])
    fx, ly = c * dx + s * dy, -s * dx + c * dy
    half = 0.5 * ((np.diff(kb[:, 2]) + np.pi) % (2 * np.pi) - np.pi)
    return float(np.abs(ly * np.cos(half) - fx * np.sin(half)).sum())


def test_a_stiffer_lateral_weight_plans_closer_to_what_a_diff_drive_follows():
    # task2 #93: the first plan slides the base 0.12-0.16 m sideways along its approach and the
    # base, which cannot slide, hits a box (20 collisions in 70 steps); reference variant 1
    # (lateral 3000) completes it.
    ep = load_eval_set("task2").episodes[93]
    p, stiff = plan_base(ep), plan_base(ep, weights=PlanWeights(lateral=3000.0))
    assert stiff["bad_states"] == 0
    assert _sideways(stiff) < 0.7 * _sideways(p), (_sideways(stiff), _sideways(p))  # measured 0.55 m against 0.92 m


def test_plan_weights_reject_bad_values_and_a_larger_margin_is_stricter():
    import pytest

    from hpd_rearrange.mapmm import planner

    with pytest.raises(ValueError, match="PlanWeights.lateral"):
        PlanWeights(lateral=-1.0)
    with pytest.raises(ValueError, match="PlanWeights.joint_margin"):
        PlanWeights(joint_margin=float("nan"))
    assert planner._states(0.2)["strict"].sum() < planner._states(JOINT_MARGIN)["strict"].sum()
