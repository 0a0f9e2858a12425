"""Reward design: every shaping term is potential-based or paid at most once per episode, the
main task's base-level terms are geodesic, and the privileged waypoint observation leads there."""

from __future__ import annotations

import numpy as np
import pytest

from hpd_rearrange.envs import make_env
from hpd_rearrange.envs.navigation import GeodesicField, grid_graph, standing_cells
from hpd_rearrange.oracle.expert import OracleExpert

pytestmark = pytest.mark.sim


def _run_until(env, expert, obs, cond, limit=600):
    for _ in range(limit):
        obs, r, term, trunc, info = env.step(expert.act(obs))
        if cond(info):
            return obs, info
        assert not (term or trunc)
    raise AssertionError("condition never met")


def _grasp_action(value: float) -> np.ndarray:
    a = np.zeros(10, np.float32)
    a[9] = value
    return a


@pytest.mark.parametrize("task, item, split", [("open", "handle", "hard"), ("pick", "grasp", "easy")])
def test_grasp_bonus_is_paid_once_per_episode(task, item, split):
    """Grasp, release, grasp again on the spot: only the first grasp pays (no farming loop)."""
    env = make_env(task, episodes=split)
    obs, _ = env.reset(seed=1, options={"episode_index": 4})
    expert = OracleExpert(env)
    expert.reset()
    obs, info = _run_until(env, expert, obs, lambda i: bool(i["is_holding"]))
    assert info["reward_terms"][item] == pytest.approx(2.0)
    paid = []
    for value in (-1.0, 1.0, -1.0, 1.0):
        obs, r, term, trunc, info = env.step(_grasp_action(value))
        if term or trunc:
            break
        paid.append(float(info["reward_terms"][item]))
    assert len(paid) >= 2 and all(v == 0.0 for v in paid), paid
    env.close()


def test_grasp_dead_zone_keeps_the_state():
    env = make_env("place", episodes="easy")
    env.reset(seed=0)
    for value in (0.49, -0.49, 0.0, -0.3):
        *_, info = env.step(_grasp_action(value))
        assert bool(info["is_holding"]), value  # |command| <= 0.5 changes nothing
    *_, info = env.step(_grasp_action(-0.51))
    assert not bool(info["is_holding"])
    env.close()


def test_geodesic_waypoints_descend_to_the_goal_cells():
    env = make_env("main", episodes="easy")
    env.reset(seed=0, options={"episode_index": 0})
    u = env.unwrapped
    spec = u.spec[0]
    grid = u.grid(spec)
    field = GeodesicField(grid, standing_cells(grid, u.ep[0].target.pose[:2]), grid_graph(grid))
    x, y, _ = u.ep[0].robot_start
    dists = []
    for _ in range(60):
        wx, wy, d = field.waypoint(x, y)
        dists.append(d)
        if d == 0:
            break
        assert grid.free[grid.cell(wx, wy)]  # every waypoint is a free cell
        x, y = wx, wy
    assert dists[-1] == 0 and len(dists) > 2
    steps = -np.diff(dists)
    # ~16 grid moves of 0.05-0.07 m each; the last one stops at a goal cell
    assert (steps[:-1] > 0.5).all() and (steps < 1.2).all() and steps[-1] > 0, dists
    env.close()


def test_waypoint_observation_is_in_the_base_frame_and_follows_the_stage():
    env = make_env("place", episodes="easy", waypoint_obs=True)
    obs, _ = env.reset(seed=0)
    assert env.observation_space["waypoint"].contains(obs["waypoint"])
    u = env.unwrapped
    s = u._last_state
    x, y = s["base_xy"][0].tolist()
    # Holding the target: the base heads for the goal (the place start stands within reach of it).
    wx, wy, d = u.target_field(0, "goal").waypoint(x, y)
    yaw = float(s["base_yaw"][0])
    expect = [np.cos(yaw) * (wx - x) + np.sin(yaw) * (wy - y), -np.sin(yaw) * (wx - x) + np.cos(yaw) * (wy - y), d]
    np.testing.assert_allclose(obs["waypoint"], expect, atol=1e-5)
    env.close()
    main = make_env("main", episodes="easy", waypoint_obs=True)
    obs, _ = main.reset(seed=0, options={"episode_index": 3})
    u = main.unwrapped
    x, y = u._last_state["base_xy"][0].tolist()
    # Not holding: the object where it lies (here, apart from the goal).
    to_object, to_goal = u.target_field(0, "object").waypoint(x, y)[2], u.target_field(0, "goal").waypoint(x, y)[2]
    assert obs["waypoint"][2] == pytest.approx(to_object, abs=1e-5) and abs(to_object - to_goal) > 0.5
    main.close()
    nav = make_env("navigate", episodes="easy", waypoint_obs=True)
    obs, _ = nav.reset(seed=3)
    assert obs["waypoint"].shape == (3,) and obs["waypoint"][2] > 0
    nav.close()


def test_main_task_shaping_is_geodesic():
    env = make_env("main", episodes="easy")
    env.reset(seed=0, options={"episode_index": 0})
    u = env.unwrapped
    s = u._last_state
    x, y = s["base_xy"][0].tolist()
    geo = u.target_field(0, "object").distance(x, y)
    assert float(s["reach_obj"][0]) == pytest.approx(geo + float(s["d_ee_obj"][0]), rel=1e-5)
    straight = float(np.hypot(*(np.array(u.ep[0].target.pose[:2]) - [x, y])))
    assert geo > straight - 1.0  # geodesic to a standing cell, not through walls
    env.close()
