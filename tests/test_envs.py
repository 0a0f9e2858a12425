"""The benchmark tasks: spaces, the success rule, start states, the stage oracle, seeding, bad input,
a scripted magic-grasp pick, gymnasium's env checker, and the multi-task vector env."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch

from hpd_rearrange.envs import EnvConfig, make_env, make_vector_env
from hpd_rearrange.envs.base import SUCCESS_RADIUS
from hpd_rearrange.envs.frames import to_frame
from hpd_rearrange.envs.stage import NAVIGATE, OPEN, PICK, PLACE, stage_relevance
from hpd_rearrange.envs.tasks import MainTask, PlaceTask

pytestmark = pytest.mark.sim

TASKS = ("main", "navigate", "pick", "place", "open")


@pytest.fixture(scope="module")
def main_env():
    env = make_env("main", episodes="hard")
    yield env
    env.close()


# --- spaces ------------------------------------------------------------------------------------

def test_spaces_and_observation_contents(main_env):
    assert main_env.action_space.shape == (10,)
    assert np.all(main_env.action_space.low == -1) and np.all(main_env.action_space.high == 1)
    obs, info = main_env.reset(seed=0)
    assert set(obs) == {"joint", "ee_pos", "is_holding", "obj_start", "goal", "task_id"}
    assert main_env.observation_space.contains(obs)
    assert obs["task_id"].tolist() == [1, 0, 0, 0, 0]
    assert "relevance" not in obs  # privileged, info only
    u = main_env.unwrapped
    # The goal entries are the episode goal expressed in the base frame.
    goal_base = to_frame(u.agent.base_link.pose, u.goal_pos)[0].numpy()
    assert np.allclose(obs["goal"][:3], goal_base, atol=1e-4)
    obs, r, term, trunc, info = main_env.step(main_env.action_space.sample())
    assert main_env.observation_space.contains(obs)
    assert isinstance(r, float) and not term and not trunc
    assert set(info["reward_terms"]) >= {"approach", "carry", "pick", "drop", "success", "open_progress", "slack"}
    assert math.isclose(r, sum(float(v) for v in info["reward_terms"].values()), rel_tol=1e-5, abs_tol=1e-6)


@pytest.mark.render
def test_depth_observations():
    env = make_env("pick", episodes="easy", obs_mode="depth", camera_size=64)
    obs, _ = env.reset(seed=0)
    for key in ("head_depth", "arm_depth"):
        d = obs[key]
        assert d.shape == (1, 64, 64) and d.dtype == np.float32
        assert 0.01 <= d.min() and d.max() <= 10.0
        assert d.std() > 0.05  # the scene has structure, not a constant image
    assert env.observation_space.contains(obs)
    env.close()


# --- the success rule -------------------------------------------------------------------------

def _rule(task_cls, dist, held):
    s = {"d_obj_goal": torch.tensor([dist]), "holding_target": torch.tensor([held])}
    success, fail = task_cls._success_fail(None, s)
    return bool(success[0]), bool(fail[0])


def test_success_rule():
    assert SUCCESS_RADIUS == 0.15
    assert _rule(MainTask, 0.14, False) == (True, False)
    assert _rule(MainTask, 0.16, False) == (False, False)
    assert _rule(MainTask, 0.14, True) == (False, False)
    # The place skill fails (and ends) when the object is released away from the goal.
    assert _rule(PlaceTask, 0.14, False) == (True, False)
    assert _rule(PlaceTask, 0.16, False) == (False, True)
    assert _rule(PlaceTask, 0.16, True) == (False, False)


def test_object_resting_at_goal_succeeds_in_physics(main_env):
    import sapien

    main_env.reset(seed=1)
    u = main_env.unwrapped
    target = u._objects[0]["target"]
    goal = u.ep[0].goal.position
    target.set_pose(sapien.Pose(list(goal), list(u.ep[0].target.pose[3:])))
    target.set_linear_velocity(torch.zeros(3))
    obs, r, term, trunc, info = main_env.step(np.zeros(10, np.float32))
    assert info["success"] and term
    assert info["reward_terms"]["success"] == pytest.approx(10.0)


# --- start states -----------------------------------------------------------------------------

def test_hard_start_object_inside_closed_container(main_env):
    for seed in range(4):
        main_env.reset(seed=seed)
        u = main_env.unwrapped
        ep, spec = u.ep[0], u.spec[0]
        rec = spec.receptacle(ep.container.receptacle)
        assert float(u.container_fraction()[0]) == pytest.approx(0.0, abs=1e-4)
        assert rec.surface(ep.target.surface).enclosed
        p = u.target.pose.p[0].numpy()
        x0, y0, x1, y1 = rec.footprint_aabb()
        top = max(part.center[2] + part.half_size[2] for part in rec.parts)
        assert x0 < p[0] < x1 and y0 < p[1] < y1 and p[2] < top
        assert u.grid(spec).is_free(*ep.robot_start[:2])


def test_easy_start_object_on_open_surface():
    env = make_env("main", episodes="easy")
    for seed in range(3):
        env.reset(seed=seed)
        u = env.unwrapped
        ep, spec = u.ep[0], u.spec[0]
        assert ep.container is None
        assert not spec.receptacle(ep.target.receptacle).surface(ep.target.surface).enclosed
        assert np.allclose(u.target.pose.p[0].numpy(), ep.target.pose[:3], atol=1e-4)
    env.close()


def test_subskill_start_states():
    pick = make_env("pick", episodes="hard")
    pick.reset(seed=0)
    u = pick.unwrapped
    assert float(u.container_fraction()[0]) == pytest.approx(1.0, abs=1e-3)  # opened for the pick skill
    base_xy = u.agent.base_link.pose.p[0, :2]
    assert float(torch.linalg.norm(base_xy - u.target.pose.p[0, :2])) <= 1.5
    pick.close()
    place = make_env("place", episodes="easy")
    _, info = place.reset(seed=0)
    assert info["is_holding"]
    obs, *_ , info = place.step(np.zeros(10, np.float32))  # grasp 0 keeps holding
    assert obs["is_holding"][0] == 1.0
    place.close()
    opener = make_env("open", episodes="easy")
    opener.reset(seed=0)
    c = opener.unwrapped._container[0]
    assert c is not None and float(opener.unwrapped.container_fraction()[0]) == pytest.approx(0.0, abs=1e-4)
    opener.close()


# --- the stage oracle -------------------------------------------------------------------------

def _w(holding, near_obj, near_goal, needs_open, near_container):
    t = lambda v: torch.tensor([v])  # noqa: E731
    return stage_relevance(t(holding), t(near_obj), t(near_goal), t(needs_open), t(near_container))[0].tolist()


def test_stage_oracle_on_hand_set_states():
    onehot = lambda k: [1.0 if i == k else 0.0 for i in range(4)]  # noqa: E731
    assert _w(True, False, True, False, False) == onehot(PLACE)
    assert _w(True, True, False, False, False) == onehot(NAVIGATE)
    assert _w(False, True, False, True, True) == onehot(OPEN)
    assert _w(False, True, False, True, False) == onehot(NAVIGATE)
    assert _w(False, True, False, False, False) == onehot(PICK)
    assert _w(False, False, False, False, True) == onehot(NAVIGATE)


def test_oracle_in_info_main_only(main_env):
    _, info = main_env.reset(seed=0)
    assert info["relevance"].shape == (1, 4) or np.asarray(info["relevance"]).size == 4
    assert np.asarray(info["relevance"]).sum() == 1.0
    env = make_env("pick", episodes="easy")
    _, info = env.reset(seed=0)
    assert np.asarray(info["relevance"]).sum() == 0.0
    env.close()


# --- seeding, bad input -----------------------------------------------------------------------

@pytest.mark.parametrize("task", ["main", "navigate", "open"])
def test_reset_is_deterministic_with_a_seed(task):
    env = make_env(task, episodes="train")
    a, _ = env.reset(seed=7)
    ep_a = env.unwrapped.ep[0].episode_id
    env.reset(seed=8)
    b, _ = env.reset(seed=7)
    assert env.unwrapped.ep[0].episode_id == ep_a
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    c, _ = env.reset(seed=9)
    assert any(not np.array_equal(a[k], c[k]) for k in a)
    env.close()


def test_nan_action_is_a_clear_error(main_env):
    main_env.reset(seed=0)
    a = np.zeros(10, np.float32)
    a[4] = np.nan
    with pytest.raises(ValueError, match=r"non-finite value nan at env 0, dimension 4"):
        main_env.step(a)
    a[4] = np.inf
    with pytest.raises(ValueError, match="dimension 4"):
        main_env.step(a)
    with pytest.raises(ValueError, match="shape"):
        main_env.step(np.zeros(9, np.float32))


def test_episode_index_out_of_range(main_env):
    n = main_env.unwrapped.num_episodes
    assert n == 200
    main_env.reset(options={"episode_index": n - 1})
    assert main_env.unwrapped.ep[0].index == 199
    with pytest.raises(IndexError, match=r"episode_index 200 is out of range: .*hard\.json\.gz holds 200"):
        main_env.reset(options={"episode_index": n})


# --- a scripted magic-grasp pick ----------------------------------------------------------------

def test_scripted_magic_grasp_pick_lifts_the_object():
    """Move the arm with IK above the object, grasp (magic), lift: the object rises with the gripper."""
    from hpd_rearrange.oracle.arm_ik import ArmIK, joint_step_action

    ik = ArmIK()
    env = make_env("pick", episodes="easy")
    u = env.unwrapped

    def arm_q():
        return u.agent.robot.get_qpos()[:, u._arm_qidx]

    def go(q_goal, steps, grasp=0.0):
        info = None
        for _ in range(steps):
            a = np.zeros(10, np.float32)
            a[:7] = joint_step_action(arm_q(), q_goal)[0].numpy()
            a[9] = grasp
            _, _, term, _, info = env.step(a)
            if float((arm_q() - q_goal).abs().max()) < 0.02 or term:
                break
        return info

    env.reset(seed=5)  # an episode whose object stands on a counter with room to reach over it
    obj = u.target.pose.p.clone()
    raised = torch.tensor([[0.0, -0.9, 0.0, 1.4, 0.0, 1.0, 0.0]])
    go(raised, 40)
    base = u.agent.base_link.pose
    q_above, res = ik.solve(to_frame(base, obj + torch.tensor([0.0, 0.0, 0.12])), raised.clone())
    assert float(res) < 0.01
    go(q_above, 60)
    q_low, _ = ik.solve(to_frame(base, obj + torch.tensor([0.0, 0.0, 0.03])), q_above)
    info = go(q_low, 30)
    assert float(info["dist_ee_obj"]) < 0.15
    _, _, _, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, 0, 0, 0, 1.0], np.float32))
    assert info["is_holding"] and info["picked"]
    q_up, _ = ik.solve(to_frame(base, obj + torch.tensor([0.0, 0.0, 0.25])), q_low)
    info = go(q_up, 40, grasp=1.0)
    assert float(u.target.pose.p[0, 2] - obj[0, 2]) > 0.05  # lifted by the physics, not teleported
    assert info["success"]
    env.close()


# --- gymnasium's checker ----------------------------------------------------------------------

@pytest.mark.parametrize("task", TASKS)
def test_gymnasium_env_checker(task):
    from gymnasium.utils.env_checker import check_env

    env = make_env(task, episodes="hard")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # The render check is skipped: rendering is covered by the `render` tests and `record`.
        check_env(env, skip_render_check=True)
    env.close()


# --- the multi-task vector env ----------------------------------------------------------------

def test_vector_env_in_process():
    cfg = EnvConfig(episodes="train", difficulty="easy", tasks={"main": 2, "pick": 1, "place": 1}, workers=0)
    venv = make_vector_env(cfg)
    assert venv.task_index.tolist() == [0, 0, 2, 3]
    obs = venv.reset(seed=3)
    assert obs["joint"].shape == (4, 7) and obs["task_id"].argmax(-1).tolist() == [0, 0, 2, 3]
    ended = 0
    for _ in range(5):
        a = torch.zeros(4, 10)
        a[:, 9] = -1.0  # release: the place slot fails at once and auto-resets
        obs, r, term, trunc, info = venv.step(a)
        ended += int((term | trunc).sum())
        assert r.shape == (4,) and info["relevance"].shape == (4, 4)
        assert info["relevance"][:2].sum(-1).tolist() == [1.0, 1.0]
        assert info["relevance"][2:].abs().sum() == 0
        assert info["final_obs"]["joint"].shape == (4, 7)
        done = term | trunc
        for k in obs:  # final_obs is the observation itself wherever no episode ended
            assert torch.equal(info["final_obs"][k][~done], obs[k][~done]), k
        if done[3]:  # place let go: its last observation holds nothing, its next episode starts holding
            assert info["final_obs"]["is_holding"][3] == 0 and obs["is_holding"][3] == 1
    assert ended >= 1  # place released its object: failure, auto-reset
    assert bool(info["episode_length"].max() >= 1) or ended
    venv.close()


def test_vector_env_two_workers_matches_in_process():
    def run(workers, slots=None):
        cfg = EnvConfig(episodes="easy", difficulty="easy", tasks={"main": 1, "navigate": 1, "place": 1}, workers=workers,
                        worker_slots=slots)
        venv = make_vector_env(cfg)
        venv.reset(seed=11)
        g = torch.Generator().manual_seed(0)
        total = []
        for _ in range(8):
            obs, r, term, trunc, info = venv.step(torch.rand(3, 10, generator=g) * 2 - 1)
            total.append(torch.cat([r, info["final_obs"]["is_holding"][:, 0], info["final_obs"]["ee_pos"].flatten()]))
        secs = venv.mean_step_seconds()
        venv.close()
        return torch.stack(total), obs, secs

    r0, o0, _ = run(0)
    r2, o2, _ = run(2)
    assert torch.allclose(r0, r2)
    assert all(torch.equal(o0[k], o2[k]) for k in o0)
    # Explicit groups (here: place alone, as `balanced_slots` may deal it) change nothing but the dealing.
    rb, ob, secs = run(2, [[0, 1], [2]])
    assert torch.allclose(r0, rb)
    assert all(torch.equal(o0[k], ob[k]) for k in o0)
    assert secs.shape == (3,) and (secs > 0).all()


def test_worker_slots_are_checked():
    from hpd_rearrange.envs.vector import worker_groups

    cfg = EnvConfig(tasks={"main": 2, "pick": 1}, workers=2)
    assert [g.tolist() for g in worker_groups(cfg, 3)] == [[0, 2], [1]]  # round-robin
    for slots, match in (([[0, 1, 2]], "1 groups, env.workers is 2"), ([[0, 1], [1, 2]], "exactly one group"),
                         ([[0, 1], [3]], "exactly one group"), ([[0, 1, 2], []], "no group may be empty")):
        with pytest.raises(ValueError, match=match):
            worker_groups(EnvConfig(tasks=cfg.tasks, workers=2, worker_slots=slots), 3)


def test_balanced_slots_is_the_best_partition():
    import itertools

    from hpd_rearrange.envs.vector import balanced_slots

    # The default mix with random actions, measured (ms): place's frequent resets make it the costliest.
    costs = [1.92, 1.81, 2.41, 2.15, 4.66, 2.37]
    assert balanced_slots(costs, 2) == [[0, 1, 3, 5], [2, 4]]
    rng = np.random.default_rng(0)
    for _ in range(30):
        n, k = int(rng.integers(1, 8)), int(rng.integers(1, 4))
        c = rng.uniform(0.1, 5.0, n).tolist()
        groups = balanced_slots(c, k)
        assert sorted(i for g in groups for i in g) == list(range(n)) and len(groups) <= k
        best = min(max(sum(c[i] for i in range(n) if a[i] == w) for w in range(k))
                   for a in itertools.product(range(k), repeat=n))
        assert max(sum(c[i] for i in g) for g in groups) == pytest.approx(best)


def test_episode_truncates_at_its_horizon():
    env = make_env("pick", episodes="easy", horizon=4)
    env.reset(seed=0)
    flags = [env.step(np.zeros(10, np.float32))[3] for _ in range(4)]
    assert flags == [False, False, False, True]
    env.close()
    cfg = EnvConfig(episodes="easy", difficulty="easy", tasks={"main": 1, "pick": 1}, workers=0, max_episode_steps=3)
    venv = make_vector_env(cfg)
    venv.reset(seed=0)
    truncs = [venv.step(torch.zeros(2, 10))[3].tolist() for _ in range(3)]
    assert truncs == [[False, False], [False, False], [True, True]]
    obs, r, term, trunc, info = venv.step(torch.zeros(2, 10))
    assert info["episode_length"].tolist() == [0, 0]  # both restarted on the truncating step
    venv.close()


def test_envs_package_imports_without_the_simulator():
    import subprocess
    import sys

    code = ("import sys; from hpd_rearrange.envs import EnvConfig, TASK_NAMES; "
            "import hpd_rearrange.policy, hpd_rearrange.algos; "
            "assert 'mani_skill' not in sys.modules and 'sapien' not in sys.modules, 'simulator imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_learners_do_not_import_the_simulator_package_nor_torchvision():
    """algos/ and policy/ depend on the simulator-free contract, never on hpd_rearrange.envs; and
    torchvision (seconds at every process start) is imported only when a depth encoder is built, so
    neither the learners nor the train and map-based evaluation modules import it (one process)."""
    import subprocess
    import sys

    code = ("import sys; import hpd_rearrange.algos, hpd_rearrange.policy, hpd_rearrange.algos.sac; "
            "bad = sorted(m for m in sys.modules if m.startswith('hpd_rearrange.envs')); "
            "assert not bad, bad; import hpd_rearrange.train, hpd_rearrange.mapmm.evaluate; "
            "assert 'torchvision' not in sys.modules, 'torchvision imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_speed_vec_cli_reports_slot_costs_and_a_balanced_dealing(capsys):
    import json

    from hpd_rearrange.envs.__main__ import main

    assert main(["speed-vec", "--workers", "0", "--steps", "3", "--episodes", "easy"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["slot_tasks"] == ["main", "main", "navigate", "pick", "place", "open"]
    assert len(out["slot_ms"]) == 6 and min(out["slot_ms"]) > 0
    assert out["balanced_worker_slots"] == [[0, 1, 2, 3, 4, 5]]  # one worker: every slot
    assert out["env_steps"] == 18 and out["env_steps_per_s"] > 0
