"""Self-boosting Policy Distillation: Eq. 6 and Eq. 8 by hand, in SAC and in the PPO form."""

from __future__ import annotations

import copy
import math

import pytest
import torch

from hpd_rearrange.algos import FinetuneConfig, PPOConfig, RecurrentPPO, RolloutCollector, RolloutStorage
from hpd_rearrange.algos.sac import SAC, Batch, SACConfig, SquashedGaussianActor
from hpd_rearrange.algos.spd import residual_reward, spd_policy_loss, spd_ppo_reward, spd_q_target
from hpd_rearrange.envs.config import EnvConfig
from hpd_rearrange.policy import distributions as D
from hpd_rearrange.toy_envs import ToyEnvConfig, make_toy_env
from tests.toy_envs import one_thread, small_policy


@pytest.fixture(autouse=True)
def _one_thread():
    with one_thread():
        yield


def test_q_target_is_eq6_by_hand():
    r_plus = torch.tensor([1.0, -0.5])
    not_done = torch.tensor([1.0, 0.0])
    q_next, lp_prior, lp_new = torch.tensor([2.0, 3.0]), torch.tensor([-1.0, -2.0]), torch.tensor([-0.5, -1.5])
    got = spd_q_target(r_plus, not_done, 0.9, q_next, lp_prior, lp_new, omega_prime=1.0, alpha_hat=1.0)
    assert got.tolist() == pytest.approx([1.0 + 0.9 * (2.0 - 1.0 + 0.5), -0.5])
    got = spd_q_target(r_plus, not_done, 0.9, q_next, lp_prior, lp_new, omega_prime=0.5, alpha_hat=2.0)
    assert got[0].item() == pytest.approx(1.0 + 0.9 * (2.0 + 0.5 * -1.0 - 2.0 * -0.5))


def test_policy_loss_is_eq8_by_hand():
    q, lp_new, lp_prior = torch.tensor([1.0, 2.0]), torch.tensor([-1.0, -2.0]), torch.tensor([-0.5, -3.0])
    got = spd_policy_loss(q, lp_new, lp_prior, omega_prime=1.0, alpha_hat=1.0)
    assert got.item() == pytest.approx(((-1.0 - 1.0 + 0.5) + (-2.0 - 2.0 + 3.0)) / 2)
    got = spd_policy_loss(q, lp_new, lp_prior, omega_prime=2.0, alpha_hat=0.5)
    assert got.item() == pytest.approx(((-0.5 - 1.0 + 1.0) + (-1.0 - 2.0 + 6.0)) / 2)


def tanh_gaussian_log_prob(actor, obs, action):
    """log π(a|o) of a tanh-squashed Gaussian from torch.distributions, independently of our code."""
    td = torch.distributions
    mean, log_std = actor.dist(obs)
    dist = td.TransformedDistribution(td.Normal(mean, log_std.exp()), [td.TanhTransform()])
    return dist.log_prob(action).sum(-1)


def spd_agent(seed=0):
    torch.manual_seed(seed)
    prior = SquashedGaussianActor(3, 2, [8], -5.0, 2.0)
    for p in prior.parameters():  # keep actions away from ±1 so the reference's atanh is accurate
        p.data.mul_(0.3)
    ft = FinetuneConfig(method="spd", prior="prior.pt", omega=0.5, omega_prime=0.7, alpha_hat=0.3)
    agent = SAC(3, 2, SACConfig(hidden=[8], gamma=0.9), ft, prior)
    with torch.no_grad():  # π̂ has moved away from π since it was initialised from it
        for p in agent.actor.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return agent, ft


def test_sac_spd_target_and_policy_loss_equal_eq6_and_eq8_on_a_tiny_example():
    agent, ft = spd_agent()
    g = torch.Generator().manual_seed(1)
    batch = Batch(obs=torch.randn(4, 3, generator=g), action=torch.rand(4, 2, generator=g) - 0.5,
                  reward=torch.tensor([1.0, 0.0, -1.0, 2.0]), prior_reward=torch.tensor([0.5, 1.0, 0.0, 2.0]),
                  next_obs=torch.randn(4, 3, generator=g), terminal=torch.tensor([0.0, 0.0, 1.0, 0.0]))
    torch.manual_seed(5)
    target = agent.q_target(batch)
    torch.manual_seed(5)  # the same a' ∼ π̂(·|o'), now by hand
    with torch.no_grad():
        mean, log_std = agent.actor.dist(batch.next_obs)
        a_next = torch.tanh(mean + log_std.exp() * torch.randn(mean.shape))
        q_next = torch.min(*agent.critic_target(batch.next_obs, a_next))
        r_plus = batch.reward - ft.omega * batch.prior_reward
        soft = (q_next + ft.omega_prime * tanh_gaussian_log_prob(agent.prior, batch.next_obs, a_next)
                - ft.alpha_hat * tanh_gaussian_log_prob(agent.actor, batch.next_obs, a_next))
        expected = r_plus + 0.9 * (1.0 - batch.terminal) * soft
    torch.testing.assert_close(target, expected, rtol=1e-4, atol=1e-4)
    assert target[2].item() == pytest.approx(r_plus[2].item())  # no bootstrap past a terminal state

    torch.manual_seed(6)
    loss, _, _ = agent.actor_loss(batch.obs)
    torch.manual_seed(6)
    with torch.no_grad():
        mean, log_std = agent.actor.dist(batch.obs)
        a = torch.tanh(mean + log_std.exp() * torch.randn(mean.shape))
        q = torch.min(*agent.critic(batch.obs, a))
        expected = (ft.alpha_hat * tanh_gaussian_log_prob(agent.actor, batch.obs, a) - q
                    - ft.omega_prime * tanh_gaussian_log_prob(agent.prior, batch.obs, a)).mean()
    assert loss.item() == pytest.approx(expected.item(), abs=1e-4)


def test_sac_spd_update_moves_critic_and_actor_but_never_the_prior():
    agent, _ = spd_agent()
    prior_before = copy.deepcopy(agent.prior.state_dict())
    actor_before = copy.deepcopy(agent.actor.state_dict())
    batch = Batch(obs=torch.randn(8, 3), action=torch.rand(8, 2) - 0.5, reward=torch.randn(8),
                  prior_reward=torch.randn(8), next_obs=torch.randn(8, 3), terminal=torch.zeros(8))
    stats = agent.update(batch)
    assert math.isfinite(stats["loss/critic"])
    assert all(torch.equal(v, agent.prior.state_dict()[k]) for k, v in prior_before.items())
    assert any(not torch.equal(v, agent.actor.state_dict()[k]) for k, v in actor_before.items())
    assert not any(p.requires_grad for p in agent.prior.parameters())


def test_ppo_form_reward_by_hand_and_zero_at_initialisation():
    reward, prior_reward = torch.tensor([3.0, 1.0]), torch.tensor([2.0, 1.0])
    lp_prior, lp_new = torch.tensor([-1.0, -4.0]), torch.tensor([-2.0, -3.0])
    got = spd_ppo_reward(reward, prior_reward, lp_prior, lp_new, omega=0.5, omega_prime=0.8, alpha_hat=0.6)
    assert got.tolist() == pytest.approx([(3 - 1) + 0.8 * -1 - 0.6 * -2, (1 - 0.5) + 0.8 * -4 - 0.6 * -3])
    bonus = spd_ppo_reward(reward, prior_reward, lp_prior, lp_new, 0.5, 0.8, 0.6, entropy_in_reward=False)
    assert bonus.tolist() == pytest.approx([(3 - 1) + 0.8 * -1, (1 - 0.5) + 0.8 * -4])
    # π̂ = π and ω' = α̂: the per-step prior and entropy terms cancel exactly, r̃ = R⁺.
    same = spd_ppo_reward(reward, prior_reward, lp_new, lp_new, 1.0, 1.0, 1.0)
    torch.testing.assert_close(same, residual_reward(reward, prior_reward, 1.0))


class Recording:
    def __init__(self, env):
        self.env, self.log = env, []

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, seed=None):
        return self.env.reset(seed=seed)

    def step(self, action):
        self.log.append((action.clone(), self.env.step(action)))
        return self.log[-1][1]


def test_ppo_spd_rollout_stores_r_tilde_with_the_prior_own_recurrent_state():
    env = Recording(make_toy_env(EnvConfig(tasks={"main": 3, "pick": 1}, difficulty="hard"), ToyEnvConfig()))
    policy = small_policy()
    prior = small_policy(seed=1).requires_grad_(False)  # a different prior: log π ≠ log π̂
    ft = FinetuneConfig(method="spd", prior="p.pt", omega=1.0, omega_prime=0.5, alpha_hat=0.25, tasks=["main"])
    st = RolloutStorage(6, 4, env.single_observation_space, (2, 16), 10, 4, env.task_index)
    col = RolloutCollector(env, policy, st, torch.full((4,), 0.99), prior, ft)
    col.start(seed=0)
    col.collect(0.95)
    hidden = prior.initial_state(4)
    main = env.task_index == 0
    for t, (action, (_, reward, _term, trunc, info)) in enumerate(env.log):
        assert torch.equal(action, st.actions[t].clamp(-1.0, 1.0))  # the env got the clipped sample
        assert not trunc.any()  # (no time-limit bootstrap inside these six steps)
        obs = {k: v[t] for k, v in st.obs.items()}
        out = prior.step(obs, hidden, st.episode_starts[t], env.task_index)
        hidden = out.hidden
        lp_prior = D.log_prob(out.mean, out.log_std, st.actions[t])
        expected = (reward - info["prior_reward"]) + 0.5 * lp_prior - 0.25 * st.log_probs[t]
        expected = torch.where(main, expected, reward)  # SPD applies to the listed tasks only
        torch.testing.assert_close(st.rewards[t], expected, rtol=1e-5, atol=1e-5)


def test_rl_kl_adds_the_kl_to_the_prior_and_rl_does_not():
    env = make_toy_env(EnvConfig(tasks={"main": 2, "pick": 2}), ToyEnvConfig())
    policy = small_policy()
    prior = small_policy(seed=3).requires_grad_(False)
    losses = {}
    for method in ("rl", "rl_kl"):
        torch.manual_seed(0)
        ft = FinetuneConfig(method=method, prior="p.pt", kl_coef=0.3)
        st = RolloutStorage(4, 4, env.single_observation_space, (2, 16), 10, 4, env.task_index,
                            store_prior_dist=True)
        col = RolloutCollector(env, policy, st, torch.full((4,), 0.99), prior, ft)
        col.start(seed=0)
        col.collect(0.95)
        ppo = RecurrentPPO(policy, PPOConfig(num_minibatches=1), finetune=ft)
        mb = next(st.minibatches(1, 0, st.advantages, torch.Generator().manual_seed(0)))
        losses[method] = ppo._minibatch_loss(mb)[0].item()
        out = policy.evaluate(mb.obs, mb.hidden, mb.episode_starts, mb.task_ids)
        kl = D.kl(out.mean, out.log_std, mb.prior_mean, mb.prior_log_std)
        per_task = [kl[:, mb.task_ids == t].mean() for t in (0, 2)]
    assert losses["rl_kl"] - losses["rl"] == pytest.approx(0.3 * sum(per_task).item() / 2, rel=1e-4)
