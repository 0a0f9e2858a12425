"""MapMMVecEnv: IK-failure and collision counting, the local map's rotation and crop, the door
leaf in the map, determinism, bad actions, the contract keys."""

from __future__ import annotations

import math

import pytest
import torch
from test_mapmm_helpers import far_goal, obstacle, one_room

from hpd_rearrange.mapmm.env import MapMMConfig, MapMMVecEnv
from hpd_rearrange.mapmm.generator import generate_episode
from hpd_rearrange.mapmm.tasks import FAILURE_LIMIT

torch.set_num_threads(1)


def _env(ep, **kw):
    cfg = MapMMConfig(main_task=ep.task, tasks={"main": 1}, head_start_steps=0, **kw)
    env = MapMMVecEnv(cfg, episodes=[ep])
    return env, env.reset(seed=0)


def test_ik_failures_are_counted_and_keep_the_joints():
    # The gripper goal is 3.5 m ahead; the base stands still, so the desired pose leaves the arm's reach.
    ep = one_room(start=(2.0, 4.0, 0.0), goals=(far_goal(6.5, 4.0),))
    env, _ = _env(ep)
    fails, kept = [], []
    for _ in range(200):
        q_before = env.q.clone()
        _, _, term, trunc, info = env.step(torch.zeros(1, 2))
        if bool((term | trunc)[0]):
            fails.append(int(info["ik_failures"][0]))
            break
        if bool(info["ik_failure"][0]):
            fails.append(int(info["ik_failures"][0]))
            kept.append(torch.equal(env.q, q_before))  # the arm keeps its previous joints
    q_at_fail = kept
    assert fails == list(range(1, FAILURE_LIMIT + 1)), fails  # one per failed step, ends at exactly 20
    assert bool(term[0]) and not bool(info["success"][0])
    assert q_at_fail and all(q_at_fail)


def test_base_collisions_are_counted_and_end_the_episode():
    # A long low obstacle starting 0.4 m ahead of the base centre; the base drives at the gripper's
    # speed (0.1 m/s) so the arm keeps its pose while the footprint runs into the obstacle.
    ep = one_room(boxes=(obstacle("o", 4.4, 4.0, hx=1.0, hy=0.2, h=0.5),), start=(3.0, 4.0, 0.0),
                  goals=(far_goal(6.8, 4.0),))
    env, _ = _env(ep, base_speed=0.1)
    first_hit = None
    for k in range(200):
        _, _, term, trunc, info = env.step(torch.tensor([[1.0, 0.0]]))
        if bool(info["base_collision"][0]) and first_hit is None:
            first_hit = k
            # the footprint's front edge reached the obstacle's face (x = 3.4)
            assert float(env.base[0, 0]) + 0.3 >= 3.4 - 0.06
            assert int(info["ik_failures"][0]) == 0
        if bool((term | trunc)[0]):
            break
    assert first_hit is not None and first_hit >= 2  # free at the start
    assert int(info["base_collisions"][0]) == FAILURE_LIMIT and bool(term[0])


def test_no_collision_in_free_space():
    ep = one_room(start=(3.0, 4.0, 0.0))
    env, _ = _env(ep)
    _, _, _, _, info = env.step(torch.zeros(1, 2))
    assert not bool(info["base_collision"][0])
    assert int(info["base_collisions"][0]) == 0


def _cells(m):
    return {tuple(ix) for ix in (m[0, 0] > 0.5).nonzero().tolist()}


def test_local_map_rotation_and_crop():
    # A 0.4 m obstacle centred 1.0 m east of the robot.
    ep = one_room(boxes=(obstacle("o", 5.0, 4.0),), start=(4.0, 4.0, 0.0))
    env, obs = _env(ep)
    m = obs["local_map"]
    assert m.shape == (1, 1, 30, 30)
    occ = _cells(m)
    # Facing east (yaw 0): the obstacle is ahead, i.e. above the centre (rows 14.5 - 10 ± 2), centred columns.
    rows = sorted({r for r, _ in occ})
    cols = sorted({c for _, c in occ})
    assert rows[0] >= 2 and rows[-1] <= 7, rows
    assert cols[0] >= 12 and cols[-1] <= 17, cols
    # Turn the robot by +90° (facing north): the obstacle is now on its right → right of centre, middle rows.
    env.base[0, 2] = math.pi / 2
    occ2 = _cells(env._observe()["local_map"])
    rows2 = sorted({r for r, _ in occ2})
    cols2 = sorted({c for _, c in occ2})
    assert rows2[0] >= 12 and rows2[-1] <= 17, rows2
    assert cols2[0] >= 22 and cols2[-1] <= 27, cols2
    # the crop is 3 m: an obstacle 2 m away is outside it
    env.base[0, :3] = torch.tensor([3.0, 4.0, math.pi])  # facing west, obstacle 2 m behind
    occ3 = {c for c in _cells(env._observe()["local_map"]) if 2 <= c[0] <= 27 and 2 <= c[1] <= 27}
    assert not occ3


def test_door_leaf_enters_the_map_as_it_swings():
    ep = generate_episode("task2", 3, 0)
    env, _ = _env(ep)
    d = ep.door
    # Put the robot 1.2 m in front of the doorway centre (pull side), facing the door.
    hinge = torch.tensor(d.hinge)
    yaw0 = d.closed_yaw
    centre = hinge + 0.5 * d.width * torch.tensor([math.cos(yaw0), math.sin(yaw0)])
    n = torch.tensor([-math.sin(yaw0), math.cos(yaw0)]) * d.sign  # pull side at angle 0
    pos = centre + 1.2 * n
    env.base[0] = torch.tensor([float(pos[0]), float(pos[1]), math.atan2(-float(n[1]), -float(n[0]))])
    closed = env._observe()["local_map"]
    env.door_angle[0] = d.open_angle
    opened = env._observe()["local_map"]
    env.door_angle[0] = d.open_angle / 2
    half = env._observe()["local_map"]
    diff_open = (opened - closed).abs().sum()
    diff_half = (half - closed).abs().sum()
    assert diff_open > 3 and diff_half > 3  # the leaf moved in the map
    # swung toward the robot: the open leaf occupies cells nearer the map centre than the closed one
    def mean_dist(m):
        idx = (m[0, 0] > 0.5).nonzero().float()
        return ((idx - 14.5) ** 2).sum(1).sqrt().min()
    assert mean_dist(opened) < mean_dist(closed)


def test_determinism_with_a_seed():
    cfg = MapMMConfig(main_task="task1", tasks={"main": 3, "pick": 2, "avoid": 1}, seed=7)
    runs = []
    for _ in range(2):
        env = MapMMVecEnv(cfg)
        obs = env.reset(seed=11)
        g = torch.Generator().manual_seed(3)
        trace = [obs["local_map"].sum().item(), obs["joints"].sum().item()]
        for _ in range(25):
            obs, r, term, trunc, info = env.step(torch.rand(6, 2, generator=g) * 2 - 1)
            trace += [r.sum().item(), obs["ee_pose"].sum().item(), int(info["ik_failures"].sum())]
        runs.append(trace)
    assert runs[0] == runs[1]
    env = MapMMVecEnv(cfg)
    obs = env.reset(seed=12)
    assert obs["local_map"].sum().item() != runs[0][0]


def test_scaled_velocity_obs_is_the_velocity_as_shares_of_the_motion_limits():
    runs = {}
    for scaled in (False, True):
        cfg = MapMMConfig(main_task="task2", tasks={"main": 2, "open": 2}, seed=5, head_start_steps=0,
                          scaled_velocity_obs=scaled)
        env = MapMMVecEnv(cfg)
        obs = env.reset(seed=1)
        g = torch.Generator().manual_seed(0)
        seen = []
        for _ in range(15):
            obs, *_ = env.step(torch.rand(4, 2, generator=g) * 2 - 1)
            seen.append(obs)
        runs[scaled] = seen
    limits = torch.tensor([cfg.ee_speed] * 3 + [cfg.ee_angular_speed] * 3)
    moving = torch.stack([o["ee_velocity"] for o in runs[False]]).abs().amax(dim=(0, 1))
    assert moving[:2].min() > 0.02  # the desired pose moves, so the comparison means something
    for raw, scaled in zip(runs[False], runs[True], strict=True):
        torch.testing.assert_close(scaled["ee_velocity"], raw["ee_velocity"] / limits)
        assert scaled["ee_velocity"].abs().max() <= 1.0 + 1e-5
        for key in raw.keys() - {"ee_velocity"}:  # nothing else changes
            assert torch.equal(raw[key], scaled[key]), key
    with pytest.raises(ValueError, match="scaled_velocity_obs"):
        MapMMConfig(scaled_velocity_obs="yes")


def test_nan_action_names_the_dimension():
    env = MapMMVecEnv(MapMMConfig(tasks={"main": 2}))
    env.reset(seed=0)
    bad = torch.zeros(2, 2)
    bad[1, 1] = float("nan")
    with pytest.raises(ValueError, match=r"env 1, dim 1 \(yaw rate\)"):
        env.step(bad)
    with pytest.raises(ValueError, match="action shape"):
        env.step(torch.zeros(2, 10))


def test_config_errors():
    with pytest.raises(ValueError, match="main_task"):
        MapMMConfig(main_task="task3")
    with pytest.raises(ValueError, match="unknown task names"):
        MapMMConfig(tasks={"main": 1, "fly": 1})
    with pytest.raises(ValueError, match="'open' is a Task 2 sub-skill"):
        MapMMConfig(main_task="task1", tasks={"open": 1})


def test_contract_keys_spaces_relevance_and_auto_reset():
    env = MapMMVecEnv(MapMMConfig(main_task="task2", tasks={"main": 2, "open": 1, "pick": 1}))
    obs = env.reset(seed=0)
    for k, space in env.single_observation_space.spaces.items():
        assert obs[k].shape == (env.num_envs, *space.shape), k
        assert obs[k].dtype == torch.float32
    assert env.single_action_space.shape == (2,)
    assert env.task_index.tolist() == [0, 0, 3, 5]
    _, _, _, _, info = env.step(torch.zeros(4, 2))
    for k in ("success", "relevance", "prior_reward", "episode_return", "episode_length", "episode_success",
              "ik_failures", "base_collisions"):
        assert k in info, k
    rel = info["relevance"]
    assert rel.shape == (4, 5)
    assert torch.equal(rel[:2].sum(1), torch.ones(2)) and torch.equal(rel[2:].sum(1), torch.zeros(2))
    # force an episode end: 20 collisions' worth of counter
    env.base_collisions[1] = 19
    env.base[1, :2] = torch.tensor([0.05, 0.05])  # outside the rooms: occupied
    _, _, term, _, info = env.step(torch.zeros(4, 2))
    assert bool(term[1]) and "final_obs" in info
    assert int(info["base_collisions"][1]) == 20 and int(env.base_collisions[1]) == 0 and int(env.t[1]) == 0
    env.close()
    with pytest.raises(RuntimeError, match="after close"):
        env.step(torch.zeros(4, 2))


def test_end_to_end_mode_moves_the_arm_by_the_action_and_counts_tracking_misses():
    ep = one_room(start=(2.0, 4.0, 0.0), goals=(far_goal(6.5, 4.0),))
    env, obs = _env(ep, action_mode="joint")
    assert env.single_action_space.shape == (9,) and obs["prev_action"].shape == (1, 9)
    q0 = env.q.clone()
    a = torch.zeros(1, 9)
    a[0, 2 + 3] = 0.5  # forearm roll at half speed
    _, _, _, _, info = env.step(a)
    expected = q0.clone()
    expected[0, 3] += 0.5 * env.cfg.joint_speed * env.cfg.dt
    torch.testing.assert_close(env.q, expected)
    # a still arm and base: the desired pose runs away and every step past the tolerance fails
    fails = []
    for _ in range(300):
        _, _, term, trunc, info = env.step(torch.zeros(1, 9))
        fails.append(bool(info["ik_failure"][0]))
        if bool((term | trunc)[0]):
            break
    assert sum(fails) == FAILURE_LIMIT and fails[-1] and not fails[0]
    with pytest.raises(ValueError, match="arm joint 2 velocity"):
        bad = torch.zeros(1, 9)
        bad[0, 4] = float("nan")
        env.step(bad)
    with pytest.raises(ValueError, match="action_mode"):
        MapMMConfig(action_mode="torque")


def test_open_episodes_can_start_holding_the_handle():
    from hpd_rearrange.mapmm.geometry import world_to_base

    cfg = MapMMConfig(main_task="task2", tasks={"open": 4, "pick": 1}, open_from_grasp=1.0, seed=3)
    env = MapMMVecEnv(cfg)
    env.reset(seed=0)
    rows = torch.tensor([r for r, t in enumerate(env._row_task) if t == "open"])
    assert len(rows) == 4 and env._row_task[0] == "pick"
    assert env.goal_index[rows].tolist() == [1] * 4 and env.goal_index[0] == 0  # the pick row starts as usual
    grasp_b = world_to_base(env.base, env.goal_poses[torch.arange(5), 0])[rows]
    assert (env._achieved[rows, :3] - grasp_b[:, :3]).norm(dim=-1).max() < 0.005  # on the handle
    assert grasp_b[:, :2].norm(dim=-1).min() >= 0.6 - 1e-4 and grasp_b[:, :2].norm(dim=-1).max() <= 0.8 + 1e-4
    assert not env._base_collides()[rows].any() and (env.door_angle == 0).all()
    # The pull begins after the head start: the leaf follows the gripper, the arm keeps up while
    # the base stands still for the first few waypoints.
    fails = torch.zeros(5)
    for _ in range(cfg.head_start_steps + 15):
        _, _, term, trunc, info = env.step(torch.zeros(5, 2))
        fails += info["ik_failure"].float()
        assert not (term | trunc)[rows].any()
    assert fails[rows].sum() == 0 and (env.door_angle[rows] > 0.05).all()
    # Off by default: the same resets as a config without the field, bit for bit.
    plain = MapMMVecEnv(MapMMConfig(main_task="task2", tasks={"open": 4, "pick": 1}, seed=3))
    plain.reset(seed=0)
    shared = MapMMVecEnv(MapMMConfig(main_task="task2", tasks={"open": 4, "pick": 1}, seed=3, open_from_grasp=0.0))
    shared.reset(seed=0)
    assert torch.equal(plain.base, shared.base) and torch.equal(plain.q, shared.q) and (plain.goal_index == 0).all()
    with pytest.raises(ValueError, match="open_from_grasp"):
        MapMMConfig(main_task="task2", open_from_grasp=1.5)
