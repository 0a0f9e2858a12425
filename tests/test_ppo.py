"""Recurrent PPO: GAE, the per-task loss mean, minibatches, truncation bootstrap, and learning
a memory task that needs the LSTM."""

from __future__ import annotations

import pytest
import torch

from hpd_rearrange.algos import PPOConfig, RecurrentPPO, RolloutCollector, RolloutStorage
from hpd_rearrange.algos.ppo import linear_schedule, task_mean
from hpd_rearrange.algos.storage import Minibatch
from hpd_rearrange.envs.config import EnvConfig
from hpd_rearrange.toy_envs import ToyEnvConfig, make_toy_env
from tests.toy_envs import obs_space, one_thread, random_obs, small_policy


@pytest.fixture(autouse=True)
def _one_thread():
    with one_thread():
        yield


def make_storage(num_steps, tasks, hidden=(2, 16)):
    return RolloutStorage(num_steps, len(tasks), obs_space(), hidden, 10, 4, torch.tensor(tasks))


def test_gae_matches_a_hand_computation_and_cuts_at_episode_ends():
    st = make_storage(3, [0])
    st.rewards[:, 0] = torch.tensor([1.0, 2.0, 3.0])
    st.values[:3, 0] = torch.tensor([0.5, 0.25, 0.75])
    st.dones[:, 0] = torch.tensor([False, True, False])
    g, lam, v_last = 0.9, 0.8, 2.0
    st.compute_returns(torch.tensor([v_last]), torch.tensor([g]), lam)
    d2 = 3.0 + g * v_last - 0.75
    d1 = 2.0 - 0.25  # episode ended at t=1: no bootstrap
    d0 = 1.0 + g * 0.25 - 0.5
    expected = [d0 + g * lam * d1, d1, d2]
    assert st.advantages[:, 0].tolist() == pytest.approx(expected, abs=1e-6)
    assert st.returns[:, 0].tolist() == pytest.approx([e + v for e, v in zip(expected, [0.5, 0.25, 0.75], strict=True)], abs=1e-6)


def test_rl_loss_is_the_mean_of_per_task_means():
    values = torch.tensor([[1.0, 2.0, 3.0, 10.0]])  # task 0 has three samples, task 3 one
    tasks = torch.tensor([0, 0, 0, 3])
    assert task_mean(values, tasks, 5).item() == pytest.approx((2.0 + 10.0) / 2)


def test_minibatches_cover_every_sequence_once_and_spread_tasks():
    tasks = [0, 0, 0, 0, 1, 1, 2, 2]
    st = make_storage(8, tasks)
    st.hidden_h.copy_(torch.arange(9).view(9, 1, 1, 1).float().expand_as(st.hidden_h))
    seen = []
    for mb in st.minibatches(2, 4, st.advantages, torch.Generator().manual_seed(0)):
        assert sorted(set(mb.task_ids.tolist())) == [0, 1, 2]  # every task in every minibatch
        assert mb.obs["joint"].shape[:2] == (4, mb.task_ids.numel())
        starts = mb.hidden[0][0, :, 0]  # the stored state at each sequence's start time
        seen += [(int(t), int(s)) for t, s in zip(mb.task_ids, starts, strict=True)]
    assert len(seen) == 8 * 2  # 8 columns × 2 chunks of 4 steps
    assert sorted(s for _, s in seen) == [0] * 8 + [4] * 8


def test_learning_rate_decays_linearly_to_zero():
    sched = linear_schedule(PPOConfig(lr=3e-4, lr_final=0.0), total_updates=10)
    assert [sched(u) for u in (0, 5, 10, 20)] == pytest.approx([1.0, 0.5, 0.0, 0.0])
    pol = small_policy()
    ppo = RecurrentPPO(pol, PPOConfig(lr=3e-4), total_updates=4)
    lrs = []
    for _ in range(4):
        lrs.append(ppo.optimizer.param_groups[0]["lr"])
        ppo.optimizer.step()
        ppo.scheduler.step()
    assert lrs == pytest.approx([3e-4, 2.25e-4, 1.5e-4, 0.75e-4])


class RecordingEnv:
    """Wraps a toy env and remembers what its last step returned."""

    def __init__(self, env):
        self.env = env
        self.log = []

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, seed=None):
        return self.env.reset(seed=seed)

    def step(self, action):
        out = self.env.step(action)
        self.log.append(out)
        return out


def test_time_limit_truncation_is_bootstrapped_with_the_final_observation():
    env = RecordingEnv(make_toy_env(EnvConfig(tasks={"main": 2, "navigate": 2}, max_episode_steps=3),
                                    ToyEnvConfig(kind="rearrange")))
    pol = small_policy()
    cfg = PPOConfig(rollout_steps=5)
    st = RolloutStorage(5, env.num_envs, env.single_observation_space, (2, 16), 10, 4, env.task_index)
    gamma = cfg.gammas(env.task_index)
    col = RolloutCollector(env, pol, st, gamma)
    col.start(seed=0)
    col.collect(cfg.gae_lambda)
    t = 2  # every episode is cut at its third step
    _, reward, terminated, truncated, info = env.log[t]
    rows = truncated & ~terminated
    assert rows.any()
    with torch.no_grad():
        h = (st.hidden_h[t + 1].transpose(0, 1), st.hidden_c[t + 1].transpose(0, 1))
        # hidden[t+1] is the state after consuming obs[t]: the state the final obs follows.
        v = pol.step(info["final_obs"], h, torch.zeros(env.num_envs, dtype=torch.bool), env.task_index).value
    expected = torch.where(rows, reward + gamma * v, reward)
    torch.testing.assert_close(st.rewards[t], expected)
    assert bool(st.dones[t].all()) and bool(st.episode_starts[t + 1].all())


def test_non_finite_rewards_are_a_clear_error():
    class NaNEnv(RecordingEnv):
        def step(self, action):
            obs, r, te, tr, info = self.env.step(action)
            return obs, r * float("nan"), te, tr, info

    env = NaNEnv(make_toy_env(EnvConfig(tasks={"main": 2}), ToyEnvConfig(kind="memory")))
    st = RolloutStorage(4, 2, env.single_observation_space, (2, 16), 10, 4, env.task_index)
    col = RolloutCollector(env, small_policy(), st, torch.full((2,), 0.99))
    col.start(seed=0)
    with pytest.raises(FloatingPointError, match="reward"):
        col.collect(0.95)


def test_the_memory_task_cannot_be_solved_without_memory():
    """At the decision step the observation is the same whatever the cue was."""
    env = make_toy_env(EnvConfig(tasks={"main": 64}), ToyEnvConfig(kind="memory", memory_length=4))
    obs = env.reset(seed=0)
    cue = env.cue.clone()
    assert (obs["goal"][:, 0] == cue).all() and set(cue.tolist()) == {-1.0, 1.0}
    for _ in range(4):
        obs, *_ = env.step(torch.zeros(64, 10))
    for key, value in obs.items():
        assert torch.equal(value[cue > 0][:1].expand(int((cue < 0).sum()), *value.shape[1:]), value[cue < 0]), key


def test_recurrent_ppo_learns_the_memory_task():
    torch.manual_seed(0)
    env = make_toy_env(EnvConfig(tasks={"main": 32}, seed=0), ToyEnvConfig(kind="memory", memory_length=4))
    pol = small_policy(hidden_size=32, num_layers=1, state_mlp=[32], log_std_init=-0.5)
    cfg = PPOConfig(rollout_steps=16, epochs=4, num_minibatches=2, lr=3e-3, lr_schedule="constant",
                    entropy_coef=0.0, max_grad_norm=0.5)
    st = RolloutStorage(cfg.rollout_steps, env.num_envs, env.single_observation_space, (1, 32), 10, 4, env.task_index)
    ppo = RecurrentPPO(pol, cfg, total_updates=60)
    col = RolloutCollector(env, pol, st, cfg.gammas(env.task_index))
    col.start(seed=0)
    history, value_error = [], []
    for _ in range(60):
        episodes, _ = col.collect(cfg.gae_lambda)
        value_error.append(float((st.returns - st.values[:-1]).abs().mean()))
        ppo.update(st)
        history.append(sum(e.success for e in episodes) / len(episodes))
    assert sum(history[:3]) / 3 < 0.7  # starts at chance
    assert sum(history[-5:]) / 5 >= 0.95, history
    # The critic learned the returns too: with the value loss zeroed its error stays where it began.
    assert sum(value_error[-5:]) / 5 < 0.3 * sum(value_error[:3]) / 3, value_error


def test_stage_oracle_is_stored_with_the_observation_it_describes():
    env = RecordingEnv(make_toy_env(EnvConfig(tasks={"main": 3, "pick": 1}, max_episode_steps=4),
                                    ToyEnvConfig(kind="rearrange")))
    st = RolloutStorage(6, env.num_envs, env.single_observation_space, (2, 16), 10, 4, env.task_index)
    col = RolloutCollector(env, small_policy(), st, torch.full((4,), 0.99))
    col.start(seed=0)
    col.collect(0.95)
    assert st.relevance[0].abs().sum() == 0  # no oracle reading for a reset state
    for t, (_, _, term, trunc, info) in enumerate(env.log):
        done = (term | trunc).unsqueeze(-1)
        # info of step t speaks of the state after it, obs[t+1]; a fresh episode's first state reads 0.
        torch.testing.assert_close(st.relevance[t + 1], torch.where(done, 0.0, info["relevance"]))
    main_rows = st.relevance[1:4, :3]
    assert torch.equal(main_rows.sum(-1), torch.ones(3, 3))  # exactly one stage relevant on main rows
    assert st.relevance[:, 3].abs().sum() == 0  # and none on the pick row


def _collected(tasks: dict[str, int], rollout: int = 8):
    env = make_toy_env(EnvConfig(tasks=tasks, max_episode_steps=6, seed=0), ToyEnvConfig(kind="rearrange"))
    pol = small_policy()
    st = RolloutStorage(rollout, env.num_envs, env.single_observation_space, (2, 16), 10, 4, env.task_index)
    col = RolloutCollector(env, pol, st, PPOConfig().gammas(env.task_index))
    col.start(seed=0)
    col.collect(0.95)
    return pol, st


def test_update_loss_is_the_mean_of_per_task_means_with_unequal_env_counts():
    """Three main-task envs and one navigate env: a plain sample mean would weigh main 3:1."""
    pol, st = _collected({"main": 3, "navigate": 1})
    for weighting, expect_task_mean in (("task_mean", True), ("sample_mean", False)):
        ppo = RecurrentPPO(pol, PPOConfig(num_minibatches=1, task_weighting=weighting))
        adv = st.advantages.clone()
        mb = next(iter(st.minibatches(1, 0, adv, torch.Generator().manual_seed(0))))
        _, stats, *_ = ppo._minibatch_loss(mb)
        per_task = [stats["loss_task/main"], stats["loss_task/navigate"]]
        assert abs(per_task[0] - per_task[1]) > 1e-4  # the two weightings differ on this batch
        task_avg = sum(per_task) / 2
        sample_avg = (3 * per_task[0] + per_task[1]) / 4
        assert stats["loss/rl"] == pytest.approx(task_avg if expect_task_mean else sample_avg, rel=1e-5)


def test_each_update_steps_the_learning_rate_schedule():
    """The rate each update's optimizer steps use follows the configured linear decay
    lr → lr_final over total_updates (then stays at lr_final), computed here from the config."""
    pol, st = _collected({"main": 2, "pick": 1})
    cfg = PPOConfig(lr=1e-3, lr_final=2e-4, num_minibatches=1, epochs=1)
    total = 4
    ppo = RecurrentPPO(pol, cfg, total_updates=total)

    def scheduled(u):  # the rate after u updates
        return cfg.lr + (cfg.lr_final - cfg.lr) * min(u, total) / total

    used, reported = [], []
    for _ in range(total + 2):
        used.append(ppo.optimizer.param_groups[0]["lr"])  # the rate this update's steps take
        reported.append(ppo.update(st)["lr"])
    assert used == pytest.approx([scheduled(u) for u in range(total + 2)], rel=1e-9)
    assert reported == pytest.approx([scheduled(u) for u in range(1, total + 3)], rel=1e-9)
    assert ppo.optimizer.param_groups[0]["lr"] == pytest.approx(cfg.lr_final, rel=1e-9)
    assert ppo.scheduler.last_epoch == ppo.updates == total + 2
    # A constant schedule keeps cfg.lr.
    const = PPOConfig(lr=1e-3, lr_final=2e-4, lr_schedule="constant", num_minibatches=1, epochs=1)
    ppo = RecurrentPPO(pol, const, total_updates=total)
    assert [ppo.update(st)["lr"] for _ in range(2)] == pytest.approx([const.lr] * 2, rel=1e-9)


def test_minibatch_loss_by_hand_weighs_each_task_equally_not_each_sample():
    """PPO's loss on a hand-made minibatch of three main-task columns and one navigate column
    (9 against 3 samples), computed here from the policy's outputs with torch.distributions:
    Eq. 4's first term is the mean over tasks of each task's sample mean; a plain sample mean
    (main weighed 3:1) is a different number on this batch."""
    torch.manual_seed(0)
    pol = small_policy()
    cfg = PPOConfig(clip=0.2, value_coef=0.5, entropy_coef=0.01, clip_value_loss=True)
    ppo = RecurrentPPO(pol, cfg)  # SSD off: the loss is the RL loss alone
    g = torch.Generator().manual_seed(0)
    length, tasks = 3, torch.tensor([0, 0, 0, 1])
    b = tasks.numel()
    obs = random_obs(obs_space(), length, b, generator=g)
    hidden = tuple(0.1 * torch.randn(2, b, 16, generator=g) for _ in range(2))
    starts = torch.zeros(length, b, dtype=torch.bool)
    starts[0] = True
    with torch.no_grad():
        out = pol.evaluate(obs, hidden, starts, tasks)
    dist = torch.distributions.Normal(out.mean, out.log_std.exp())
    actions = dist.sample()
    log_prob = dist.log_prob(actions).sum(-1)
    old_log_probs = log_prob + (torch.rand(length, b, generator=g) - 0.5)  # ratios in ~[0.6, 1.6]: some clipped
    old_values = out.value + (torch.rand(length, b, generator=g) - 0.5)  # some value predictions clipped
    returns = torch.randn(length, b, generator=g)
    advantages = torch.where(tasks == 0, 1.0, -2.0).expand(length, b) + 0.1 * torch.randn(length, b, generator=g)
    mb = Minibatch(obs=obs, hidden=hidden, episode_starts=starts, prev_actions=torch.zeros(length, b, 10),
                   task_ids=tasks, actions=actions, old_log_probs=old_log_probs, old_values=old_values,
                   advantages=advantages, returns=returns, relevance=torch.zeros(length, b, 4),
                   prior_mean=None, prior_log_std=None)
    loss, stats, *_ = ppo._minibatch_loss(mb)

    ratio = (log_prob - old_log_probs).exp()
    assert bool(((ratio - 1).abs() > cfg.clip).any()) and bool(((ratio - 1).abs() < cfg.clip).any())
    surrogate = torch.min(ratio * advantages, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * advantages)
    v_clip = old_values + (out.value - old_values).clamp(-cfg.clip, cfg.clip)
    value_loss = 0.5 * torch.max((out.value - returns) ** 2, (v_clip - returns) ** 2)
    per_sample = -surrogate + cfg.value_coef * value_loss - cfg.entropy_coef * dist.entropy().sum(-1)
    task_means = [per_sample[:, tasks == t].mean() for t in (0, 1)]
    expected = float(sum(task_means) / 2)
    sample_mean = float(per_sample.mean())
    assert abs(expected - sample_mean) > 0.2  # the two weightings are far apart on this batch
    assert loss.item() == pytest.approx(expected, rel=1e-5, abs=1e-6)
    assert stats["loss/rl"] == pytest.approx(expected, rel=1e-5, abs=1e-6)
    assert [stats["loss_task/main"], stats["loss_task/navigate"]] == pytest.approx(
        [float(m) for m in task_means], rel=1e-5, abs=1e-6)
