"""The learner benchmark's sb3-contrib adapter speaks SB3's VecEnv protocol over our vector-env contract."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hpd_rearrange.bench_learner import _sb3_vec_env, _TimedEnv
from hpd_rearrange.envs.config import EnvConfig
from hpd_rearrange.toy_envs import ToyEnvConfig, make_toy_env


def _toy(steps=4):
    return make_toy_env(EnvConfig(tasks={"main": 2, "pick": 1}, max_episode_steps=steps), ToyEnvConfig())


def test_adapter_returns_numpy_and_terminal_observations():
    pytest.importorskip("sb3_contrib")
    venv = _sb3_vec_env(_toy(steps=3))
    obs = venv.reset()
    assert isinstance(obs["joint"], np.ndarray) and obs["joint"].shape == (3, 7)
    for _ in range(3):
        obs, reward, done, infos = venv.step(np.zeros((3, 10), np.float32))
        assert reward.dtype == np.float32 and done.shape == (3,)
    assert done.all()  # the horizon of 3 steps
    assert all("terminal_observation" in i and i["TimeLimit.truncated"] for i in infos)
    assert infos[0]["terminal_observation"]["joint"].shape == (7,)
    assert venv.get_attr("num_envs") == [3, 3, 3]
    assert venv.env_method("state_dict", indices=[0, 2])[0].keys() == venv.env_method("state_dict")[1].keys()
    assert len(venv.env_method("state_dict", indices=[0, 2])) == 2
    venv.set_attr("bench_marker", 7)
    assert venv.get_attr("bench_marker") == [7, 7, 7]


def test_sb3_recurrent_ppo_trains_on_the_adapter():
    sb3 = pytest.importorskip("sb3_contrib")
    torch.manual_seed(0)
    venv = _sb3_vec_env(_toy(steps=5))
    model = sb3.RecurrentPPO("MultiInputLstmPolicy", venv, n_steps=8, batch_size=12, n_epochs=1, device="cpu",
                             seed=0, policy_kwargs={"lstm_hidden_size": 8, "shared_lstm": True,
                                                    "enable_critic_lstm": False, "net_arch": []})
    model.learn(total_timesteps=48)
    assert model.num_timesteps >= 48


def test_timed_env_adds_up_step_time_and_passes_everything_else():
    env = _toy()
    timed = _TimedEnv(env)
    timed.reset(seed=0)
    timed.step(torch.zeros(3, 10))
    assert timed.seconds > 0 and timed.num_envs == 3 and timed.task_index is env.task_index


def test_the_map_based_system_bench_row_times_both_batch_sizes(tmp_path):
    from hpd_rearrange.bench import _child, _summarise

    rows = _child("mapmm", 60, tmp_path)
    assert [r["row"] for r in rows] == ["mapmm-64envs", "mapmm-256envs"]
    assert rows[0]["steps"] == 64 * 20 and rows[1]["steps"] == 256 * 20 and all(r["seconds"] > 0 for r in rows)
    goals = _summarise(rows)
    assert goals["mapmm_steps_per_s"]["value"] == max(r["steps_per_s"] for r in rows)
