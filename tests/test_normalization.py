"""Observation normalisation (policy buffers), per-task reward scaling, per-dimension initial std."""

from __future__ import annotations

import pytest
import torch

from hpd_rearrange.algos import PPOConfig, RecurrentPPO
from hpd_rearrange.algos.reward_scaling import RewardScaler
from hpd_rearrange.policy import PolicyConfig, RecurrentActorCritic
from hpd_rearrange.policy.normalization import RunningNorm
from tests.test_ppo import _collected
from tests.toy_envs import obs_space, one_thread, random_obs


@pytest.fixture(autouse=True)
def _one_thread():
    with one_thread():
        yield


def test_running_norm_matches_the_batch_statistics_and_merges_ranks():
    g = torch.Generator().manual_seed(0)
    a = torch.randn(100, 3, generator=g) * torch.tensor([1.0, 5.0, 0.1]) + torch.tensor([2.0, -3.0, 10.0])
    b = torch.randn(40, 3, generator=g) * 2.0
    both = torch.cat([a, b])
    norm = RunningNorm(3)
    norm.update(a)
    norm.update(b)
    torch.testing.assert_close(norm.mean.float(), both.mean(0))
    torch.testing.assert_close(norm.var.float(), both.var(0, unbiased=False), rtol=1e-4, atol=1e-5)
    # Two ranks: each sees its half; the reducer sums their totals, so both get the pooled statistics.

    def reduce_as(rank_batch):
        def reduce(t):
            other = rank_batch
            return t + torch.cat([torch.tensor([float(other.shape[0])], dtype=torch.float64),
                                  other.double().sum(0), (other.double() ** 2).sum(0)])
        return reduce

    r0, r1 = RunningNorm(3), RunningNorm(3)
    r0.update(a, reduce_as(b))
    r1.update(b, reduce_as(a))
    for r in (r0, r1):
        torch.testing.assert_close(r.mean, norm.mean)
        torch.testing.assert_close(r.var, norm.var)
    z = norm(both)
    assert z.mean(0).abs().max() < 1e-4 and (z.std(0, unbiased=False) - 1).abs().max() < 1e-2


def test_observation_statistics_are_buffers_that_travel_with_the_weights():
    cfg = PolicyConfig(state_mlp=[16], hidden_size=16, num_layers=1)
    pol = RecurrentActorCritic(cfg, obs_space(), 10, 5)
    obs = random_obs(obs_space(), 8)
    pol.update_obs_stats({k: v * 50 + 3 for k, v in obs.items()})
    state = pol.state_dict()
    assert "encoder.state_norm.mean" in state and float(state["encoder.state_norm.count"]) == 8
    clone = RecurrentActorCritic(cfg, obs_space(), 10, 5)
    clone.load_state_dict(state)
    h = pol.initial_state(8)
    starts = torch.ones(8, dtype=torch.bool)
    tasks = torch.zeros(8, dtype=torch.long)
    torch.testing.assert_close(pol.step(obs, h, starts, tasks).mean, clone.step(obs, h, starts, tasks).mean)
    plain = RecurrentActorCritic(PolicyConfig(state_mlp=[16], hidden_size=16, num_layers=1, normalize_obs=False),
                                 obs_space(), 10, 5)
    assert not any("state_norm" in k for k in plain.state_dict())


def test_ppo_updates_the_statistics_after_its_update_not_before():
    pol, st = _collected({"main": 2, "pick": 1})
    ppo = RecurrentPPO(pol, PPOConfig(num_minibatches=1, epochs=1))
    norm = pol.encoder.state_norm
    assert float(norm.count) == 0
    stats = ppo.update(st)
    # The first minibatch saw the rollout's own normalisation: the ratio started at exactly 1.
    assert abs(stats["ppo/approx_kl"]) < 1e-6
    assert float(norm.count) == st.num_steps * st.num_envs


def test_reward_scaling_puts_tasks_of_different_scales_on_one_scale():
    tasks = torch.tensor([0, 0, 1, 1])
    gamma = torch.full((4,), 0.9)
    scaler = RewardScaler(tasks, 5, gamma)
    g = torch.Generator().manual_seed(1)
    out = []
    for t in range(400):
        raw = torch.randn(4, generator=g) * torch.tensor([1.0, 1.0, 100.0, 100.0])
        done = torch.full((4,), t % 20 == 19)
        out.append(scaler.scale(raw, done))
    out = torch.stack(out[100:])
    ratio = out[:, 2:].std() / out[:, :2].std()
    assert 0.7 < float(ratio) < 1.4, float(ratio)  # raw ratio: 100
    std = scaler.std()
    assert float(std[1] / std[0]) == pytest.approx(100, rel=0.3)
    assert float(std[3]) == pytest.approx(1.0)  # a task without samples keeps scale 1
    off = RewardScaler(tasks, 5, gamma, enabled=False)
    raw = torch.ones(4)
    assert torch.equal(off.scale(raw, torch.zeros(4, dtype=torch.bool)), raw)


def test_initial_log_std_per_dimension():
    cfg = PolicyConfig(state_mlp=[16], hidden_size=16, num_layers=1, log_std_init=[0.0] * 9 + [-1.5])
    pol = RecurrentActorCritic(cfg, obs_space(), 10, 5)
    out = pol.step(random_obs(obs_space(), 3), pol.initial_state(3), torch.ones(3, dtype=torch.bool), torch.zeros(3, dtype=torch.long))
    assert out.log_std[:, 9].mean().item() == pytest.approx(-1.5, abs=0.05)
    assert out.log_std[:, :9].abs().max().item() < 0.1
    with pytest.raises(ValueError, match="3 values for 10 action dimensions"):
        RecurrentActorCritic(PolicyConfig(log_std_init=[0.0, 0.0, 0.0]), obs_space(), 10, 5)
