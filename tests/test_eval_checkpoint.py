"""`CheckpointPolicy`: a trainer checkpoint acting deterministically on the main task, its recurrent
state reset per episode, and clear errors for checkpoints that do not fit the evaluation env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from hpd_rearrange.algos.sac import SquashedGaussianActor
from hpd_rearrange.config import load_config, to_dict
from hpd_rearrange.envs.gym_env import ACTION_SPACE, observation_space
from hpd_rearrange.eval.policies import CheckpointPolicy, checkpoint_env_settings
from hpd_rearrange.policy import PolicyConfig, RecurrentActorCritic
from hpd_rearrange.train import TrainConfig, train
from hpd_rearrange.train.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from tests.toy_envs import one_thread

TINY = ["env_kind=toy", "policy.hidden_size=16", "policy.num_layers=1", "policy.state_mlp=[16]",
        "ppo.rollout_steps=4", "env.tasks={main: 1, pick: 1}", "log.progress=false", "log.tensorboard=false",
        "total_steps=8"]


@pytest.fixture(autouse=True)
def _one_thread():
    with one_thread():
        yield


@pytest.fixture(scope="module")
def toy_checkpoint(tmp_path_factory):
    """A real checkpoint of the trainer: one PPO update on the toy env (same observation keys as the simulator)."""
    run = tmp_path_factory.mktemp("toy_run")
    with one_thread():
        train(load_config(TrainConfig, None, [*TINY, f"log.run_dir={run}"]))
    return run / "checkpoints" / "last.pt"


def env_obs(space: gym.spaces.Dict, rng: np.random.Generator) -> dict:
    return {k: rng.uniform(-1, 1, sp.shape).astype(np.float32) for k, sp in space.spaces.items()}


def test_acts_with_the_mean_action_and_resets_its_lstm_per_episode(toy_checkpoint):
    space = observation_space("state", 128)
    pol = CheckpointPolicy(toy_checkpoint, space, ACTION_SPACE)
    assert pol.algo == "ppo" and checkpoint_env_settings(toy_checkpoint, load_checkpoint(toy_checkpoint)) == {
        "obs_mode": "state", "camera_size": 128, "waypoint_obs": False}
    rng = np.random.default_rng(0)
    seq = [env_obs(space, rng) for _ in range(4)]
    pol.reset()
    first = [pol.act(o) for o in seq]
    pol.reset()
    second = [pol.act(o) for o in seq]
    np.testing.assert_array_equal(np.stack(first), np.stack(second))  # deterministic, state reset
    assert all(a.shape == (10,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1) for a in first)
    # The same numbers as the network's mean over the whole sequence under the main task's id.
    net = pol.net
    obs_seq = {k: torch.as_tensor(np.stack([o[k] for o in seq]))[:, None] for k in seq[0]}
    starts = torch.tensor([[True], [False], [False], [False]])
    out = net.evaluate(obs_seq, net.initial_state(1), starts, torch.tensor([0]))
    np.testing.assert_allclose(np.stack(first), out.mean[:, 0].clamp(-1, 1).detach().numpy(), rtol=1e-5, atol=1e-6)
    # Without the reset the recurrent state carries on and the actions differ.
    carried = [pol.act(o) for o in seq]
    assert not np.allclose(np.stack(carried), np.stack(first))


def test_an_observation_spec_that_differs_from_the_env_is_a_clear_error(tmp_path, toy_checkpoint):
    # A checkpoint trained when `goal` had 3 numbers (base frame only).
    old = observation_space("state", 128)
    old.spaces["goal"] = gym.spaces.Box(-30, 30, (3,), np.float32)
    net = RecurrentActorCritic(PolicyConfig(hidden_size=16, num_layers=1, state_mlp=[16]), old, 10, 5)
    ckpt = load_checkpoint(toy_checkpoint)
    path = tmp_path / "old.pt"
    save_checkpoint(path, {**{k: v for k, v in ckpt.items() if k not in ("format", "version")},
                           "architecture": net.signature(), "model": net.state_dict()})
    with pytest.raises(CheckpointError) as e:
        CheckpointPolicy(path, observation_space("state", 128), ACTION_SPACE)
    msg = str(e.value)
    assert str(path) in msg and "observation spec" in msg
    assert "state_dims: checkpoint has [3, 3, 1, 7, 6], the env has [3, 6, 1, 7, 6]" in msg
    # Depth checkpoint against a state env: the image keys differ.
    with pytest.raises(CheckpointError, match=r"image_keys: checkpoint has \[\], the env has \['head_depth', "
                                              r"'arm_depth'\]"):
        CheckpointPolicy(toy_checkpoint, observation_space("depth", 32), ACTION_SPACE)


def test_missing_corrupt_and_foreign_checkpoints(tmp_path, toy_checkpoint):
    space = observation_space("state", 128)
    with pytest.raises(CheckpointError, match=r"nope\.pt: checkpoint not found"):
        CheckpointPolicy(tmp_path / "nope.pt", space)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x80\x04garbage")
    with pytest.raises(CheckpointError, match=r"bad\.pt: not a readable checkpoint"):
        CheckpointPolicy(bad, space)
    trunc = tmp_path / "trunc.pt"
    trunc.write_bytes(toy_checkpoint.read_bytes()[:2000])
    with pytest.raises(CheckpointError, match=r"trunc\.pt: not a readable checkpoint"):
        CheckpointPolicy(trunc, space)
    ckpt = load_checkpoint(toy_checkpoint)
    no_cfg = tmp_path / "no_cfg.pt"
    save_checkpoint(no_cfg, {k: v for k, v in ckpt.items() if k not in ("format", "version", "config")})
    with pytest.raises(CheckpointError, match=r"no_cfg\.pt: checkpoint has no field 'config'"):
        checkpoint_env_settings(no_cfg, load_checkpoint(no_cfg))
    weird = tmp_path / "weird.pt"
    save_checkpoint(weird, {**{k: v for k, v in ckpt.items() if k not in ("format", "version")}, "algo": "dqn"})
    with pytest.raises(CheckpointError, match="field 'algo' is 'dqn'"):
        CheckpointPolicy(weird, space)
    wrong_weights = tmp_path / "wrong_weights.pt"
    model = dict(ckpt["model"])
    model.pop(next(iter(model)))
    save_checkpoint(wrong_weights, {**{k: v for k, v in ckpt.items() if k not in ("format", "version")},
                                    "model": model})
    with pytest.raises(CheckpointError, match="weights do not fit this model"):
        CheckpointPolicy(wrong_weights, space)


def test_sac_checkpoints_act_with_tanh_of_the_actor_mean(tmp_path):
    space = observation_space("state", 128)
    keys = sorted(space.spaces)
    obs_dim = sum(space[k].shape[0] for k in keys)
    torch.manual_seed(0)
    actor = SquashedGaussianActor(obs_dim, 10, [32], -5.0, 2.0)
    path = tmp_path / "sac.pt"
    cfg = to_dict(TrainConfig(algo="sac"))
    save_checkpoint(path, {"algo": "sac", "architecture": {"algo": "sac", "obs_keys": keys, "obs_dim": obs_dim,
                                                           "action_dim": 10, "hidden": [32], "log_std": [-5.0, 2.0]},
                           "agent": {"actor": actor.state_dict()}, "config": cfg, "step": 7})
    pol = CheckpointPolicy(path, space, ACTION_SPACE)
    obs = env_obs(space, np.random.default_rng(1))
    pol.reset()
    a = pol.act(obs)
    with torch.no_grad():
        mean, _ = actor.dist(torch.cat([torch.as_tensor(obs[k]) for k in keys])[None])
    np.testing.assert_allclose(a, torch.tanh(mean)[0].numpy(), rtol=1e-6)
    with pytest.raises(CheckpointError, match=r"obs_keys: checkpoint has .*'task_id'\], the env has .*'obj_start'"):
        small = gym.spaces.Dict({k: v for k, v in space.spaces.items() if k != "task_id"})
        CheckpointPolicy(path, small, ACTION_SPACE)


def test_the_checkpoint_module_owns_the_format_and_builds_the_acting_policy(toy_checkpoint):
    """`hpd_rearrange.train.checkpoint.load_acting_policy` is what `CheckpointPolicy` acts with;
    the evaluator's policy module reads no checkpoint field itself, and the checkpoint module
    does not import the simulator."""
    import inspect
    import subprocess
    import sys

    import hpd_rearrange.eval.policies as policies
    from hpd_rearrange.train.checkpoint import load_acting_policy

    space = observation_space("state", 128)
    acting = load_acting_policy(toy_checkpoint, space, 10)
    pol = CheckpointPolicy(toy_checkpoint, space, ACTION_SPACE)
    assert acting.algo == pol.algo == "ppo" and acting.step == pol.step_count == load_checkpoint(toy_checkpoint)["step"]
    obs = [env_obs(space, np.random.default_rng(2)) for _ in range(3)]
    acting.reset()
    pol.reset()
    np.testing.assert_array_equal(np.stack([acting.act(o) for o in obs]), np.stack([pol.act(o) for o in obs]))
    source = inspect.getsource(policies)
    for key in ('"architecture"', '"model"', '"agent"', '"actor"', '"policy"', "ckpt["):
        assert key not in source, key
    code = ("import sys, hpd_rearrange.train.checkpoint; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('mani_skill', 'sapien')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_acts_under_the_task_it_is_asked_for(toy_checkpoint):
    """Sub-skill evaluation: the same checkpoint acts under the pick task's id."""
    space = observation_space("state", 128)
    main = CheckpointPolicy(toy_checkpoint, space, ACTION_SPACE)
    pick = CheckpointPolicy(toy_checkpoint, space, ACTION_SPACE, task="pick")
    assert int(main.policy.task) == 0 and int(pick.policy.task) == 2
    obs = env_obs(space, np.random.default_rng(1))
    assert not np.array_equal(main.act(obs), pick.act(obs))


def test_a_ppo_policy_file_acts_like_its_checkpoint_and_cannot_resume(tmp_path, toy_checkpoint):
    from hpd_rearrange.train.checkpoint import load_for_resume, load_prior, save_policy_file

    path = tmp_path / "policy.pt"
    save_policy_file(path, toy_checkpoint)
    small, full = load_checkpoint(path), load_checkpoint(toy_checkpoint)
    assert small["policy_only"] and small["algo"] == "ppo" and not {"learner", "rank_states", "logger"} & set(small)
    space = observation_space("state", 128)
    a, b = CheckpointPolicy(toy_checkpoint, space, ACTION_SPACE), CheckpointPolicy(path, space, ACTION_SPACE)
    rng = np.random.default_rng(1)
    for o in [env_obs(space, rng) for _ in range(3)]:
        np.testing.assert_array_equal(a.act(o), b.act(o))
    weights = load_prior(path, "ppo", full["architecture"])
    assert all(torch.equal(weights[k], v) for k, v in full["model"].items())
    with pytest.raises(CheckpointError, match="policy file .* cannot resume a run"):
        load_for_resume(path, "ppo")
    with pytest.raises(CheckpointError, match="checkpoint not found"):
        save_policy_file(tmp_path / "x.pt", tmp_path / "missing.pt")
