"""The env contract a user relies on: gymnasium's checker on every task and split, the registered
ids, seeded resets that repeat exactly whatever ran before, and clear errors for misuse."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch

from hpd_rearrange.contract import TASK_NAMES
from hpd_rearrange.envs import BATCHED_ENV_IDS, TASK_ENV_IDS, make_env

pytestmark = pytest.mark.sim


@pytest.mark.slow
@pytest.mark.parametrize("split", ["easy", "hard"])
@pytest.mark.parametrize("task", TASK_NAMES)
def test_gymnasium_env_checker_passes(task, split):
    from gymnasium.utils.env_checker import check_env

    env = make_env(task, episodes=split, obs_mode="state")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checker's advice on bounds and wrappers
        check_env(env, skip_render_check=True)
    env.close()


def _trajectory(env, seed, index, actions):
    obs, _ = env.reset(seed=seed, options={"episode_index": index})
    out = [obs]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append({**obs, "reward": np.float32(r), "dist_obj_goal": info["dist_obj_goal"],
                    "dist_ee_obj": info["dist_ee_obj"]})
    return out


def test_seeded_reset_repeats_exactly_after_other_episodes():
    """Easy main-task episodes drifted by ~2e-7 after other episodes had been pooled in the scene."""
    actions = np.random.default_rng(0).uniform(-1, 1, (8, 10)).astype(np.float32)
    env = make_env("main", episodes="easy")
    first = _trajectory(env, 123, 66, actions)
    repeat = _trajectory(env, 123, 66, actions)  # the same episode right after itself
    for k in (3, 40, 7):  # other apartments and objects in between, unseeded (through the pool)
        env.reset(options={"episode_index": k})
        env.step(actions[0])
    later = _trajectory(env, 123, 66, actions)
    for other in (repeat, later):
        for t, (a, b) in enumerate(zip(first, other, strict=True)):
            for key in a:
                assert np.array_equal(a[key], b[key]), f"step {t}, {key}: {np.abs(a[key] - b[key]).max()}"
    env.close()


def test_registered_id_is_the_make_env_env():
    env = gym.make(TASK_ENV_IDS["main"], episodes="easy", obs_mode="state", horizon=5)
    obs, _ = env.reset(seed=0)
    assert all(isinstance(v, np.ndarray) and v.dtype == np.float32 for v in obs.values())
    assert obs.keys() == env.observation_space.spaces.keys()
    truncs = []
    for _ in range(5):
        obs, r, term, trunc, info = env.step(np.zeros(10, np.float32))
        assert isinstance(r, float) and isinstance(trunc, bool)
        truncs.append(trunc)
    assert truncs == [False] * 4 + [True]
    env.close()


def test_batched_id_is_the_raw_maniskill_task_and_truncates_at_its_horizon():
    env = gym.make(BATCHED_ENV_IDS["pick"], episodes="easy", obs_mode="state", horizon=3,
                   sim_backend="physx_cpu", render_backend="cpu")
    assert env.unwrapped.spec.id == BATCHED_ENV_IDS["pick"]
    obs, _ = env.reset(seed=0)
    assert isinstance(obs["joint"], torch.Tensor) and obs["joint"].shape == (1, 7)
    truncs = [bool(env.step(torch.zeros(1, 10))[3]) for _ in range(3)]
    assert truncs == [False, False, True]
    env.close()


@pytest.fixture(scope="module")
def main_env():
    env = make_env("main", episodes="easy")
    yield env
    env.close()


@pytest.mark.parametrize("bad", [1.5, "3", True, [0.0]])
def test_episode_index_must_be_an_int(main_env, bad):
    with pytest.raises(TypeError, match="episode_index must be an int"):
        main_env.reset(options={"episode_index": bad})


def test_a_misspelt_reset_option_is_an_error(main_env):
    with pytest.raises(KeyError, match="unknown reset option.*episode_idx"):
        main_env.reset(options={"episode_idx": 3})
    main_env.reset(options={"episode_index": np.int64(3)})  # numpy integers are ints
    assert main_env.unwrapped.episode_ids == [3]


def test_step_and_reset_after_close_say_so():
    env = make_env("place", episodes="easy")
    env.reset(seed=0)
    env.unwrapped.close()
    with pytest.raises(RuntimeError, match=r"step\(\) after close"):
        env.unwrapped.step(np.zeros(10, np.float32))
    with pytest.raises(RuntimeError, match=r"reset\(\) after close"):
        env.unwrapped.reset()


@pytest.mark.parametrize("size", [0, -4, 2.5])
def test_camera_size_must_be_positive(size):
    with pytest.raises(ValueError, match="camera_size must be a positive"):
        make_env("main", episodes="easy", obs_mode="depth", camera_size=size)
