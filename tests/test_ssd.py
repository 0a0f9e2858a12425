"""Sub-Skill Distillation: the KL term of Eq. 4 on hand-built numbers and on the policy."""

from __future__ import annotations

import math

import pytest
import torch

from hpd_rearrange.algos.ssd import SSDConfig, distillation_loss, ssd_term
from hpd_rearrange.policy import distributions as D
from tests.toy_envs import obs_space, one_thread, random_obs, small_policy


@pytest.fixture(autouse=True)
def _one_thread():
    with one_thread():
        yield


def gaussian_kl_1d(mu_p, sd_p, mu_q, sd_q):
    return math.log(sd_q / sd_p) + (sd_p**2 + (mu_p - mu_q) ** 2) / (2 * sd_q**2) - 0.5


def test_kl_is_the_closed_form_gaussian_kl():
    # KL(N(0,1) ‖ N(1,2²)) = log 2 + (1 + 1)/8 − 1/2
    got = D.kl(torch.tensor([0.0]), torch.tensor([0.0]), torch.tensor([1.0]), torch.tensor([math.log(2.0)]))
    assert got.item() == pytest.approx(math.log(2) + 0.25 - 0.5, abs=1e-6)
    # Diagonal: the sum over dimensions; and it agrees with torch.distributions.
    mp, sp, mq, sq = torch.tensor([0.3, -1.0]), torch.tensor([0.5, 1.5]), torch.tensor([-0.2, 0.4]), torch.tensor([1.0, 0.7])
    ref = sum(gaussian_kl_1d(*map(float, (mp[i], sp[i], mq[i], sq[i]))) for i in range(2))
    assert D.kl(mp, sp.log(), mq, sq.log()).item() == pytest.approx(ref, abs=1e-6)
    td = torch.distributions
    lib = td.kl_divergence(td.Independent(td.Normal(mp, sp), 1), td.Independent(td.Normal(mq, sq), 1))
    assert D.kl(mp, sp.log(), mq, sq.log()).item() == pytest.approx(lib.item(), abs=1e-6)


def hand_batch():
    """T=1, B=2 main samples, K=2 sub-skills, A=1: every KL known in closed form."""
    s_mean = torch.tensor([[[0.0], [1.0]]])
    s_log_std = torch.zeros(1, 2, 1)
    t_mean = torch.tensor([[[[1.0], [1.0]], [[0.0], [3.0]]]])  # (T, K, B, A)
    t_log_std = torch.log(torch.tensor([[[[2.0], [1.0]], [[1.0], [1.0]]]]))
    w = torch.tensor([[[1.0, 0.0], [1.0, 1.0]]])  # (T, B, K): sample 0 → skill 0; sample 1 → both
    kl_00 = gaussian_kl_1d(0, 1, 1, 2)  # sample 0, skill 0
    kl_01 = gaussian_kl_1d(1, 1, 1, 1)  # sample 1, skill 0 (= 0)
    kl_11 = gaussian_kl_1d(1, 1, 3, 1)  # sample 1, skill 1 (= 2)
    return (s_mean, s_log_std, t_mean, t_log_std, w), (kl_00, kl_01, kl_11)


def test_distillation_loss_weights_and_normalisations():
    args, (kl_00, kl_01, kl_11) = hand_batch()
    loss, kl_sum, counts = distillation_loss(*args, normalize="sum")
    assert loss.item() == pytest.approx(kl_00 + kl_01 + kl_11, abs=1e-6)
    assert kl_sum.tolist() == pytest.approx([kl_00 + kl_01, kl_11], abs=1e-6)
    assert counts.tolist() == [2.0, 1.0]
    loss, _, _ = distillation_loss(*args, normalize="main_samples")
    assert loss.item() == pytest.approx((kl_00 + kl_01 + kl_11) / 2, abs=1e-6)
    loss, _, _ = distillation_loss(*args, normalize="per_subskill")
    assert loss.item() == pytest.approx((kl_00 + kl_01) / 2 + kl_11 / 1, abs=1e-6)


def test_distillation_loss_is_zero_without_relevance():
    args, _ = hand_batch()
    s_mean = args[0].clone().requires_grad_(True)
    loss, kl_sum, counts = distillation_loss(s_mean, *args[1:4], torch.zeros_like(args[4]))
    assert loss.item() == 0.0 and counts.sum().item() == 0
    loss.backward()
    assert s_mean.grad.abs().sum().item() == 0.0


def minibatch(seed=0):
    g = torch.Generator().manual_seed(seed)
    space = obs_space()
    seq = random_obs(space, 4, 5, generator=g)
    tasks = torch.tensor([0, 2, 0, 4, 1])
    starts = torch.zeros(4, 5, dtype=torch.bool)
    starts[2, 0] = True
    h0 = tuple(torch.randn(2, 5, 16, generator=g) for _ in range(2))
    rel = torch.nn.functional.one_hot(torch.randint(0, 4, (4, 5), generator=g), 4).float()
    return seq, tasks, starts, h0, rel


def test_ssd_term_uses_main_task_rows_only_whatever_the_relevance_says():
    pol = small_policy()
    cfg = SSDConfig()
    seq, tasks, starts, h0, rel = minibatch()
    out = pol.evaluate(seq, h0, starts, tasks)
    loss, kl_sum, counts, n_main = ssd_term(pol, cfg, out.mean, out.log_std, out.features, h0, starts, None, tasks, rel)
    assert n_main == 4 * 2
    # The same term from the main columns alone.
    main = torch.tensor([0, 2])
    sub = {k: v[:, main] for k, v in seq.items()}
    h_sub = tuple(h[:, main] for h in h0)
    out_m = pol.evaluate(sub, h_sub, starts[:, main], tasks[main])
    loss_m, _, _, _ = ssd_term(pol, cfg, out_m.mean, out_m.log_std, out_m.features, h_sub, starts[:, main], None,
                               tasks[main], rel[:, main])
    torch.testing.assert_close(loss, loss_m)
    # Non-main rows' relevance does not matter.
    rel2 = rel.clone()
    rel2[:, [1, 3, 4]] = 1.0
    loss2, _, _, _ = ssd_term(pol, cfg, out.mean, out.log_std, out.features, h0, starts, None, tasks, rel2)
    torch.testing.assert_close(loss, loss2)
    # And by hand: λ · mean over main samples of Σ_i w_i KL(π(·|T0) ‖ π(·|Ti)), teachers by separate calls.
    manual = torch.zeros(())
    for j, task in enumerate([1, 2, 3, 4]):
        teacher = pol.evaluate(sub, h_sub, starts[:, main], torch.full((2,), task))
        kl = D.kl(out_m.mean, out_m.log_std, teacher.mean, teacher.log_std)
        manual = manual + (rel[:, main, j] * kl).sum()
    torch.testing.assert_close(loss, cfg.coef * manual / 8, rtol=1e-5, atol=1e-7)


def test_ssd_term_is_zero_on_a_batch_without_main_task():
    pol = small_policy()
    seq, tasks, starts, h0, rel = minibatch()
    tasks = torch.tensor([1, 2, 3, 4, 1])
    out = pol.evaluate(seq, h0, starts, tasks)
    loss, _, counts, n_main = ssd_term(pol, SSDConfig(), out.mean, out.log_std, out.features, h0, starts, None,
                                       tasks, rel)
    assert loss.item() == 0.0 and n_main == 0 and counts.sum().item() == 0


@pytest.mark.parametrize("encoding", ["onehot", "embedding"])
def test_ssd_gradient_reaches_the_main_task_branch_only(encoding):
    pol = small_policy(task_encoding=encoding)
    seq, tasks, starts, h0, rel = minibatch(3)
    tasks = torch.zeros(5, dtype=torch.long)
    out = pol.evaluate(seq, h0, starts, tasks)
    loss, _, _, _ = ssd_term(pol, SSDConfig(), out.mean, out.log_std, out.features, h0, starts, None, tasks, rel)
    assert loss.item() > 0
    pol.zero_grad()
    loss.backward()
    if encoding == "onehot":
        f = pol.encoder.out_dim
        task_cols = pol.lstm.weight_ih_l0.grad[:, f:f + 5]  # the LSTM's one-hot task inputs
        head_cols = pol.mean_head.weight.grad[:, 16:16 + 5]  # the actor head's task inputs
        for g in (task_cols, head_cols):
            assert g[:, 0].abs().sum() > 0
            assert g[:, 1:].abs().sum() == 0  # teachers (tasks 1..4) get no gradient
    else:
        rows = pol.task_embed.weight.grad
        assert rows[0].abs().sum() > 0 and rows[1:].abs().sum() == 0
    # The value head is not part of the distillation.
    assert pol.value_head.weight.grad is None


def test_subskill_selection_and_config_errors():
    pol = small_policy()
    seq, tasks, starts, h0, rel = minibatch()
    out = pol.evaluate(seq, h0, starts, tasks)
    only_pick = SSDConfig(subskills=["pick"], normalize="sum")
    loss, kl_sum, counts, _ = ssd_term(pol, only_pick, out.mean, out.log_std, out.features, h0, starts, None, tasks, rel)
    main = tasks == 0
    assert counts.tolist() == [rel[:, main, 1].sum().item()]  # column 1 of relevance is "pick"
    teacher = pol.evaluate(seq, h0, starts, torch.full((5,), 2))  # task id 2 is "pick"
    kl = D.kl(out.mean, out.log_std, teacher.mean, teacher.log_std)
    torch.testing.assert_close(loss, only_pick.coef * (rel[:, main, 1] * kl[:, main]).sum(), rtol=1e-5, atol=1e-7)
    with pytest.raises(ValueError, match="ssd.subskills"):
        SSDConfig(subskills=["fly"])
    with pytest.raises(ValueError, match="ssd.normalize"):
        SSDConfig(normalize="max")
