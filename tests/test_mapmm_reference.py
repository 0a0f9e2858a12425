"""The scripted reference solves short episodes, and the CLI's bad-input convention."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch

from hpd_rearrange.mapmm.generator import generate_episode
from hpd_rearrange.mapmm.reference import PLAN_VARIANTS, astar, run_reference, single_plan_records

torch.set_num_threads(1)


def test_reference_solves_a_sample():
    # The main task's structure with a short horizon: "pick" sub-skill layouts, played as Task 1 episodes.
    eps = []
    for i in range(2):
        e = generate_episode("pick", i, 21)
        eps.append(type(e)(**{**e.__dict__, "task": "task1"}))
    recs, traces = run_reference(eps, "task1", trace_rows=(0,))
    assert [r["completed"] for r in recs] == [True, True], recs
    assert all(r["base_collisions"] <= 2 for r in recs)
    assert len(traces[0].base) == recs[0]["length"]
    assert [r["goals_reached"] for r in recs] == [len(e.goals) for e in eps]  # every goal
    assert all(sum(r["ik_failures_by_goal"].values()) == r["ik_failures"] for r in recs)


def test_records_say_at_which_goal_a_policy_fails():
    from hpd_rearrange.mapmm.evaluate import play_episodes

    e = generate_episode("pick", 0, 21)
    ep = type(e)(**{**e.__dict__, "task": "task1"})

    def stand_still(obs, env):  # the arm alone cannot reach the object from the start
        return torch.zeros(env.num_envs, env.action_dim)

    (rec,) = play_episodes([ep], "task1", stand_still)
    assert not rec["completed"] and rec["goals_reached"] == 0
    assert rec["ik_failures"] > 0 and rec["ik_failures_by_goal"] == {"pick": rec["ik_failures"]}


def test_reactive_reference_solves_a_sample_and_writes_its_row(tmp_path):
    import json

    from hpd_rearrange.mapmm.__main__ import main
    from hpd_rearrange.mapmm.reference import run_reactive

    eps = []
    for i in range(2):
        e = generate_episode("pick", i, 21)
        eps.append(type(e)(**{**e.__dict__, "task": "task1"}))
    recs = run_reactive(eps, "task1", lookahead=1)
    assert [r["completed"] for r in recs] == [True, True], recs
    assert main(["reference", "--reactive", "12", "--task", "task1", "--num", "1", "--out-dir", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "reactive_L12.json").read_text())
    assert doc["task1"]["lookahead"] == 12 and len(doc["task1"]["episodes"]) == 1
    assert "| reactive reference, look-ahead 12 |" in (tmp_path / "reactive_L12.md").read_text()


def test_astar_goes_around_a_wall():
    import numpy as np

    clear = np.ones((40, 40))
    clear[:30, 20] = 0.0  # a wall from the bottom, gap at the top
    path = astar(clear, (0.5, 0.5), (3.5, 0.5), need=0.5)
    assert path is not None and max(y for _, y in path) > 2.9  # through the gap
    assert astar(np.zeros((10, 10)), (0.1, 0.1), (0.5, 0.5), need=0.5) is None


def test_cli_bad_input_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "x.json.gz"
    bad.write_bytes(b"not gzip")
    r = subprocess.run([sys.executable, "-m", "hpd_rearrange.mapmm", "stats", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.startswith("error: ") and len(r.stderr.strip().splitlines()) == 1
    assert "x.json.gz" in r.stderr
    r = subprocess.run([sys.executable, "-m", "hpd_rearrange.mapmm", "bench", "--envs", "0"], capture_output=True, text=True)
    assert r.returncode == 2 and "positive integer" in r.stderr
    r = subprocess.run([sys.executable, "-m", "hpd_rearrange.mapmm", "reference", "--episodes", str(bad)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "--out-dir" in r.stderr
    r = subprocess.run([sys.executable, "-m", "hpd_rearrange.mapmm", "reference", "--reactive", "1"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "--reactive needs --out-dir" in r.stderr
    r = subprocess.run([sys.executable, "-m", "hpd_rearrange.mapmm", "reference", "--variants", "99"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "--variants 99" in r.stderr


def test_run_reference_plays_the_next_plan_variant_only_where_the_previous_ones_failed(monkeypatch):
    # Selection logic with a stand-in for the env: episode e completes with variant v when (e, v)
    # is in `wins`; every play is recorded.
    from hpd_rearrange.mapmm import evaluate

    class Ep:
        def __init__(self, i):
            self.episode_id = f"e{i}"

    wins = {("e0", 0), ("e1", 2), ("e2", 1), ("e2", 2)}
    played = []

    def fake_play(eps, task, policy, num_envs=None, progress=False, desc="", traces=None):
        v = PLAN_VARIANTS.index(policy.weights)
        played.append((v, [e.episode_id for e in eps]))
        return [{"episode_id": e.episode_id, "completed": (e.episode_id, v) in wins, "ik_failures": 10 * v + 1,
                 "base_collisions": v, "length": 5, "return": 0.0} for e in eps]

    monkeypatch.setattr(evaluate, "play_episodes", fake_play)
    recs, _ = run_reference([Ep(i) for i in range(4)], "task1")
    assert played == [(0, ["e0", "e1", "e2", "e3"]), (1, ["e1", "e2", "e3"]), (2, ["e1", "e3"]), (3, ["e3"])]
    assert [r["plan_variant"] for r in recs] == [0, 2, 1, 0]
    assert [r["plays"] for r in recs] == [1, 3, 2, 4]
    assert [r["completed"] for r in recs] == [True, True, True, False]
    assert recs[1]["ik_failures"] == 21 and recs[1]["first_play"] == {"ik_failures": 1, "base_collisions": 0,
                                                                       "completed": False}
    single = single_plan_records(recs)
    assert [r["completed"] for r in single] == [True, False, False, False]
    assert [r["ik_failures"] for r in single] == [1, 1, 1, 1]
    recs1, _ = run_reference([Ep(i) for i in range(4)], "task1", variants=PLAN_VARIANTS[:1])
    assert [r["completed"] for r in recs1] == [True, False, False, False] and len(played) == 5


def test_spd_prior_reward_is_task1s_reward_function_on_every_row():
    """SPD's R (`info["prior_reward"]`) is Task 1's reward function on every row: it pays nothing
    for a door. Played by the reference: on open rows R⁺ = reward − R over an episode is the two
    door goals' bonuses and the success that completes the door; on Task 2 main rows the door
    goals' bonuses alone (the success is the place's, which Task 1 pays too); on pick rows 0."""
    from hpd_rearrange.mapmm.evaluate import play_episodes
    from hpd_rearrange.mapmm.reference import _ReferenceOnEnv
    from hpd_rearrange.mapmm.tasks import RewardConfig

    rc = RewardConfig()
    for task, n, r_plus in (("open", 2, 2 * rc.goal + rc.success), ("pick", 2, 0.0), ("task2", 1, 2 * rc.goal)):
        eps = [generate_episode(task, i, 21) for i in range(n)]
        prior_return = torch.zeros(len(eps), dtype=torch.float64)

        def add(start, obs, action, goal, info, live, acc=prior_return):
            acc[start:start + len(live)] += torch.where(live, info["prior_reward"], 0.0).double()

        recs = play_episodes(eps, "task2", _ReferenceOnEnv(PLAN_VARIANTS[0]), on_step=add)
        assert all(r["completed"] for r in recs), (task, recs)
        got = [r["return"] - float(p) for r, p in zip(recs, prior_return, strict=True)]
        assert got == [pytest.approx(r_plus, abs=1e-3)] * len(eps), (task, got)
