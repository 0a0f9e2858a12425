"""SAC: learns a continuous-control bandit; the `algo: sac` trainer and SPD from a SAC prior."""

from __future__ import annotations

import pytest
import torch

from hpd_rearrange.algos import FinetuneConfig
from hpd_rearrange.algos.sac import SAC, Batch, ReplayBuffer, SACConfig, squash_correction
from hpd_rearrange.config import load_config
from hpd_rearrange.policy import distributions as D
from hpd_rearrange.policy.sac_nets import SquashedGaussianActor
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


def _spd_pull(omega_prime: float, updates: int = 150):
    """SAC with SPD at lr 1e-2 from a prior π (mean-head bias 0.8, log-std bias −1.2: std ≈ 0.3) and
    π̂ displaced from it (biases 0.2 and −0.6). Q_{R⁺} ≡ 0 exactly: the critics' output layers are zero, γ = 0 and
    R⁺ = reward − ω·prior_reward = 0, so the critic target and gradient are 0 and the actor's
    loss (Eq. 8) is E_{a∼π̂}[α̂·log π̂(a|o) − ω'·log π(a|o)] — with ω' = α̂, α̂·KL(π̂ ‖ π).
    Returns KL(π̂ ‖ π) on the batch before and after, the first and last updates' stats, and
    whether the critic stayed at its start."""
    torch.manual_seed(0)
    prior = SquashedGaussianActor(3, 2, [16], -5.0, 2.0)
    with torch.no_grad():
        prior.mean.bias.fill_(0.8)
        prior.log_std.bias.fill_(-1.2)
    ft = FinetuneConfig(method="spd", prior="prior.pt", omega=1.0, omega_prime=omega_prime, alpha_hat=1.0)
    agent = SAC(3, 2, SACConfig(hidden=[16], lr=1e-2, gamma=0.0), ft, prior)
    with torch.no_grad():
        for net in (agent.critic, agent.critic_target):
            for q in (net.q1, net.q2):
                q[-1].weight.zero_()
                q[-1].bias.zero_()
        agent.actor.mean.bias.add_(-0.6)
        agent.actor.log_std.bias.add_(0.6)
    critic_before = {k: v.clone() for k, v in agent.critic.state_dict().items()}
    g = torch.Generator().manual_seed(1)
    obs = torch.randn(64, 3, generator=g)
    reward = torch.randn(64, generator=g)
    batch = Batch(obs=obs, action=torch.rand(64, 2, generator=g) * 2 - 1, reward=reward, prior_reward=reward,
                  next_obs=torch.randn(64, 3, generator=g), terminal=torch.zeros(64))

    def kl() -> float:
        with torch.no_grad():
            return float(D.kl(*agent.actor.dist(obs), *prior.dist(obs)).mean())

    kl_start = kl()
    stats = [agent.update(batch) for _ in range(updates)]
    critic_still = all(torch.equal(v, agent.critic.state_dict()[k]) for k, v in critic_before.items())
    return kl_start, kl(), stats[0], stats[-1], critic_still


def test_sac_spd_term_pulls_the_new_actor_to_the_prior():
    """Eq. 8's ω'·log π term at a real learning rate: it is what moves π̂ back to the prior π.
    Without it (ω' = 0, or the term dropped) the actor only maximises its entropy and drifts
    away from π."""
    kl_start, kl_end, first, last, critic_still = _spd_pull(omega_prime=1.0)
    assert critic_still  # Q_{R⁺} stayed 0: the actor's updates came from the entropy and prior terms only
    assert kl_start > 1.0
    assert kl_end < 0.05 * kl_start, (kl_start, kl_end)
    # The logged SPD term: log π of π̂'s actions rises as π̂ approaches the prior.
    assert last["spd/prior_log_prob"] > first["spd/prior_log_prob"] + 3.0, (first, last)
    # Control: the same run without the prior term moves π̂ further away.
    kl_start0, kl_end0, *_ = _spd_pull(omega_prime=0.0)
    assert kl_start0 == pytest.approx(kl_start)
    assert kl_end0 > kl_start0, (kl_start0, kl_end0)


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
    train(load_config(TrainConfig, None, [*SAC_TINY, f"log.run_dir={full_run}", "log.checkpoint_every=1",
                                          "log.keep_all_checkpoints=true"]))
    kept = sorted(p.name for p in (full_run / "checkpoints").glob("update_*.pt"))
    assert kept == ["update_000001.pt", "update_000002.pt"]  # one per checkpoint, the last as last.pt
    assert load_checkpoint(full_run / "checkpoints" / kept[0])["step"] == 80
    assert (full_run / "checkpoints" / kept[-1]).read_bytes() == (full_run / "checkpoints" / "last.pt").read_bytes()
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


def test_actor_stats_show_the_pre_squash_gaussian_and_its_bounds():
    """The actor's logged stats report the largest |μ| and the share of log σ at a bound: the
    signs of a run whose means run off into tanh's tails or whose stds pile up at a clamp."""
    torch.manual_seed(0)
    agent = SAC(6, 2, SACConfig(hidden=[16, 16], min_log_std=-5.0, max_log_std=2.0))
    obs = torch.randn(32, 6)
    _, free, _ = agent.actor_loss(obs)
    assert free["sac/log_std_at_bound"] == 0.0
    with torch.no_grad():
        agent.actor.mean.bias.fill_(50.0)
        agent.actor.log_std.bias.fill_(-100.0)  # every log σ clamped at the lower bound
    _, pinned, _ = agent.actor_loss(obs)
    assert pinned["sac/log_std_at_bound"] == 1.0
    assert pinned["sac/log_std_mean"] == pytest.approx(-5.0)
    assert pinned["sac/mean_abs_max"] > 40.0 > free["sac/mean_abs_max"]


def test_a_mean_bound_clamps_only_beyond_it_and_counts_the_means_it_holds():
    """sac.max_abs_mean: below the bound the actor is the unbounded one, to the bit (so runs whose
    means stay inside train exactly as without it); beyond it μ is held at ±bound, and the share of
    means held there is logged."""
    torch.manual_seed(0)
    free = SquashedGaussianActor(6, 2, [16], -5.0, 2.0)
    bounded = SquashedGaussianActor(6, 2, [16], -5.0, 2.0, max_abs_mean=5.0)
    bounded.load_state_dict(free.state_dict())
    obs = torch.randn(64, 6)
    assert float(free.dist(obs)[0].detach().abs().max()) < 5.0
    for a, b in zip(free.dist(obs), bounded.dist(obs), strict=True):
        assert torch.equal(a, b)
    with torch.no_grad():
        for net in (free, bounded):
            net.mean.weight[0].fill_(30.0)  # action 0's mean far beyond the bound, of either sign
        mean_free, mean_bounded = free.dist(obs)[0], bounded.dist(obs)[0]
    assert float(mean_free[:, 0].abs().max()) > 50.0
    assert float(mean_bounded[:, 0].abs().max()) == 5.0
    assert torch.equal(mean_bounded[:, 1], mean_free[:, 1])
    agent = SAC(6, 2, SACConfig(hidden=[16], max_abs_mean=5.0))
    agent.actor.load_state_dict(bounded.state_dict())
    _, stats, _ = agent.actor_loss(obs)
    held = float((mean_free.abs() >= 5.0).float().mean())
    assert 0.3 < held <= 0.5  # about every action-0 mean, none of action 1's
    assert stats["sac/mean_at_bound"] == pytest.approx(held)
    assert stats["sac/mean_abs_max"] == 5.0
    assert SAC(6, 2, SACConfig(hidden=[16])).actor_loss(obs)[1]["sac/mean_at_bound"] == 0.0
    with pytest.raises(ValueError, match="sac.max_abs_mean: must be > 0 or null, got 0"):
        SACConfig(max_abs_mean=0)


def test_a_mean_bound_is_carried_by_checkpoint_prior_resume_and_acting_policy(tmp_path, capsys):
    """The bound is part of the actor: in the checkpoint's architecture (only when set, so unbounded
    checkpoints keep their signature), used by the acting policy; a fine-tune reads its prior with the
    tighter of the two bounds, so it starts equal to it; a resume may set one on an unbounded run and
    says so."""
    from hpd_rearrange.train.checkpoint import load_sac_actor

    plain = tmp_path / "plain"
    train(load_config(TrainConfig, None, [*SAC_TINY, f"log.run_dir={plain}", "log.checkpoint_every=1",
                                          "total_steps=80"]))
    plain_ckpt = load_checkpoint(plain / "checkpoints" / "last.pt")
    assert "max_abs_mean" not in plain_ckpt["architecture"]
    # resumed with a bound: the note, then a bounded run from the unbounded weights
    capsys.readouterr()
    resumed = tmp_path / "resumed"
    train(load_config(TrainConfig, None, [f"log.run_dir={resumed}", "total_steps=160", "sac.max_abs_mean=0.5"],
                      base=plain_ckpt["config"]), resume=str(plain / "checkpoints" / "last.pt"))
    assert "changes from none to ±0.5 at step 80; the weights are the checkpoint's" in capsys.readouterr().err
    bounded_ckpt = load_checkpoint(resumed / "checkpoints" / "last.pt")
    assert bounded_ckpt["architecture"]["max_abs_mean"] == 0.5
    # fine-tuning with a bound from the unbounded prior: the prior is read under the run's bound too,
    # so where the prior's mean is past the bound the fine-tune still starts equal to it (SPD's log π
    # and RL&KL's KL see no gap at step 0; read unbounded, the prior would put log π ≈ −1e4 there)
    from hpd_rearrange.policy import distributions as D
    from hpd_rearrange.train.sac_trainer import SACTrainer, tighter_bound

    assert [tighter_bound(*b) for b in ((None, None), (None, 5.0), (3.0, None), (3.0, 5.0))] == [None, 5.0, 3.0, 3.0]
    for method in ("spd", "rl_kl"):
        trainer = SACTrainer(load_config(TrainConfig, None, [*SAC_TINY, f"log.run_dir={tmp_path / method}",
                                                             f"finetune.method={method}", "sac.max_abs_mean=0.5",
                                                             f"finetune.prior={plain / 'checkpoints' / 'last.pt'}"]))
        prior, new = trainer.agent.prior, trainer.agent.actor
        assert prior.max_abs_mean == 0.5 and new.max_abs_mean == 0.5
        with torch.no_grad():
            for net in (prior, new):  # a prior saturated in tanh's tails (mean 9, σ ≈ 0.14 in every state)
                net.mean.weight.zero_()
                net.mean.bias.fill_(9.0)
                net.log_std.weight.zero_()
                net.log_std.bias.fill_(-2.0)
            obs = torch.zeros(64, new.encoder.layout.dim)
            _, u, log_new = new.sample(obs)
            assert torch.allclose(prior.log_prob_pre_squash(obs, u), log_new)
            assert float(D.kl(*new.dist(obs), *prior.dist(obs)).abs().max()) == 0.0
            prior.max_abs_mean = None  # read as it was trained: the fine-tune's own actions are far off
            assert float(prior.log_prob_pre_squash(obs, u).max()) < -100.0
    # the acting policy of the bounded checkpoint acts with its bound
    space, action_dim = trainer.env.single_observation_space, trainer.action_dim
    actor, _ = load_sac_actor(resumed / "checkpoints" / "last.pt", space, action_dim)
    assert actor.max_abs_mean == 0.5
    with torch.no_grad():
        actor.mean.bias.fill_(9.0)
    assert float(actor.dist(torch.zeros(1, actor.encoder.layout.dim))[0].max()) == 0.5
    # a corrupt bound in a checkpoint is an error naming the file and the field
    from hpd_rearrange.train.checkpoint import save_checkpoint

    bad = dict(bounded_ckpt, architecture={**bounded_ckpt["architecture"], "max_abs_mean": "five"})
    save_checkpoint(tmp_path / "bad.pt", bad)
    with pytest.raises(CheckpointError, match=r"bad.pt: architecture field 'max_abs_mean' is 'five'"):
        load_sac_actor(tmp_path / "bad.pt", space, action_dim)
