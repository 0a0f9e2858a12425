"""SAC: learns a continuous-control bandit; the `algo: sac` trainer and SPD from a SAC prior."""

from __future__ import annotations

import pytest
import torch

from hpd_rearrange.algos.sac import SAC, ReplayBuffer, SACConfig, squash_correction
from hpd_rearrange.config import load_config
from hpd_rearrange.train import TrainConfig, train
from hpd_rearrange.train.checkpoint import CheckpointError, load_checkpoint
from tests.toy_envs import ReachBanditVecEnv, one_thread


@pytest.fixture(autouse=True)
def _one_thread():
    with one_thread():
        yield


def test_squash_correction_is_log_one_minus_tanh_squared():
    u = torch.linspace(-6, 6, 25).view(-1, 1)
    torch.testing.assert_close(squash_correction(u), torch.log(1 - torch.tanh(u) ** 2 + 1e-12).sum(-1),
                               rtol=1e-4, atol=1e-4)


def test_sac_learns_a_reaching_bandit():
    torch.manual_seed(0)
    env = ReachBanditVecEnv(16)
    keys = sorted(env.single_observation_space.spaces)
    vec = lambda o: torch.cat([o[k] for k in keys], -1)  # noqa: E731
    obs = vec(env.reset(0))
    agent = SAC(obs.shape[1], 10, SACConfig(hidden=[64, 64], lr=1e-3, alpha=0.02, batch_size=128))
    buf = ReplayBuffer(10_000, agent.obs_dim, 10)
    rewards = []
    for _ in range(300):
        with torch.no_grad():
            action, _, _ = agent.actor.sample(obs)
        nxt, reward, term, _, info = env.step(action)
        buf.add(obs=obs, action=action, reward=reward, prior_reward=info["prior_reward"],
                next_obs=vec(info["final_obs"]), terminal=term.float())
        obs = vec(nxt)
        rewards.append(reward.mean().item())
        if buf.size >= 256:
            agent.update(buf.sample(128))
    assert sum(rewards[:10]) / 10 < -0.6  # a random reach misses by ~0.9
    assert sum(rewards[-20:]) / 20 > -0.3, rewards[-20:]


SAC_TINY = ["algo=sac", "env_kind=toy", "env.obs_mode=state", "env.tasks={navigate: 4}", "sac.hidden=[16]",
            "sac.batch_size=32", "sac.learning_starts=64", "sac.log_interval=20", "log.progress=false",
            "log.tensorboard=false", "total_steps=160"]


def test_sac_trainer_and_spd_from_a_sac_prior(tmp_path):
    prior_run = tmp_path / "prior"
    summary = train(load_config(TrainConfig, None, [*SAC_TINY, f"log.run_dir={prior_run}"]))
    assert summary["steps"] == 160 and summary["updates"] == 2
    prior_ckpt = prior_run / "checkpoints" / "last.pt"
    prior = load_checkpoint(prior_ckpt)
    assert prior["algo"] == "sac" and prior["buffer"]["size"] == 160
    # Before any update (total_steps = learning_starts) π̂ is π; after updates π̂ has moved and
    # the frozen prior has not.
    start = tmp_path / "spd_start"
    train(load_config(TrainConfig, None, [*SAC_TINY, f"log.run_dir={start}", "finetune.method=spd",
                                          f"finetune.prior={prior_ckpt}", "total_steps=60"]))
    at_start = load_checkpoint(start / "checkpoints" / "last.pt")
    assert at_start["agent"]["updates"] == 0
    run = tmp_path / "spd"
    train(load_config(TrainConfig, None, [*SAC_TINY, f"log.run_dir={run}", "finetune.method=spd",
                                          f"finetune.prior={prior_ckpt}", "sac.lr=1e-2"]))
    spd = load_checkpoint(run / "checkpoints" / "last.pt")
    assert spd["agent"]["updates"] > 0
    moved = []
    for name, tensor in prior["agent"]["actor"].items():
        assert torch.equal(tensor, at_start["agent"]["actor"][name])
        assert torch.equal(tensor, spd["agent"]["prior"][name])
        moved.append(not torch.equal(tensor, spd["agent"]["actor"][name]))
    assert all(moved)
    with pytest.raises(CheckpointError, match="hidden"):
        train(load_config(TrainConfig, None, [*SAC_TINY, f"log.run_dir={tmp_path / 'x'}", "finetune.method=spd",
                                              f"finetune.prior={prior_ckpt}", "sac.hidden=[8]"]))


def test_sac_resume_reproduces_the_run(tmp_path):
    a = tmp_path / "a"
    train(load_config(TrainConfig, None, [*SAC_TINY, f"log.run_dir={a}", "log.checkpoint_every=1",
                                          "total_steps=80"]))
    mid = load_checkpoint(a / "checkpoints" / "last.pt")
    full_run = tmp_path / "full"
    train(load_config(TrainConfig, None, [*SAC_TINY, f"log.run_dir={full_run}", "log.checkpoint_every=1"]))
    b = tmp_path / "b"
    cfg = load_config(TrainConfig, None, [f"log.run_dir={b}", "total_steps=160"], base=mid["config"])
    train(cfg, resume=str(a / "checkpoints" / "last.pt"))
    full, resumed = load_checkpoint(full_run / "checkpoints" / "last.pt"), load_checkpoint(b / "checkpoints" / "last.pt")
    for name, tensor in full["agent"]["actor"].items():
        assert torch.equal(tensor, resumed["agent"]["actor"][name]), name
    assert torch.equal(full["buffer"]["data"]["obs"], resumed["buffer"]["data"]["obs"])


def test_sac_spd_trainer_learns_with_the_prior_frozen(tmp_path):
    """The trainer's SPD path at a real learning rate: π̂ moves, the prior π does not."""
    prior_run = tmp_path / "prior"
    train(load_config(TrainConfig, None, [*SAC_TINY, f"log.run_dir={prior_run}"]))
    prior = load_checkpoint(prior_run / "checkpoints" / "last.pt")
    run = tmp_path / "spd"
    train(load_config(TrainConfig, None, [*SAC_TINY, f"log.run_dir={run}", "finetune.method=spd",
                                          f"finetune.prior={prior_run / 'checkpoints' / 'last.pt'}",
                                          "sac.lr=1e-2", "sac.learning_starts=32"]))
    spd = load_checkpoint(run / "checkpoints" / "last.pt")
    assert spd["agent"]["updates"] > 0
    moved = [name for name, t in prior["agent"]["actor"].items() if not torch.equal(t, spd["agent"]["actor"][name])]
    assert moved, "the new actor never moved"
    for name, tensor in prior["agent"]["actor"].items():
        assert torch.equal(tensor, spd["agent"]["prior"][name]), f"prior weight {name} changed"
