"""The recurrent actor-critic: shapes, recurrence bookkeeping, task conditioning, teachers."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from hpd_rearrange.policy import PolicyConfig, RecurrentActorCritic
from tests.toy_envs import obs_space, one_thread, random_obs, small_policy

TASKS = torch.tensor([0, 0, 1, 2, 3, 4])


@pytest.fixture(autouse=True)
def _one_thread():
    with one_thread():
        yield


def test_state_policy_shapes_and_no_image_encoder():
    pol = small_policy()
    obs = random_obs(obs_space(), 6)
    out = pol.step(obs, pol.initial_state(6), torch.zeros(6, dtype=torch.bool), TASKS)
    assert out.mean.shape == (6, 10) and out.log_std.shape == (6, 10) and out.value.shape == (6,)
    assert out.hidden[0].shape == (2, 6, 16)
    assert not any(isinstance(m, nn.Conv2d) for m in pol.modules())
    assert bool((out.mean.abs() <= 1).all())  # tanh mean stays in the action box


def test_depth_policy_uses_a_torchvision_resnet_on_stacked_depth():
    space = obs_space(depth=32)
    pol = small_policy(space)
    conv1 = pol.encoder.trunk[0]
    assert conv1.in_channels == 2  # head + arm depth stacked as channels
    assert any(isinstance(m, nn.GroupNorm) for m in pol.encoder.trunk.modules())
    seq = random_obs(space, 3, 4)
    out = pol.evaluate(seq, pol.initial_state(4), torch.zeros(3, 4, dtype=torch.bool), TASKS[:4])
    assert out.mean.shape == (3, 4, 10) and out.features.shape[:2] == (3, 4)
    # Depth beyond max_depth is clipped: 20 m and 50 m look the same.
    far = {k: v.clone() for k, v in seq.items()}
    farther = {k: v.clone() for k, v in seq.items()}
    far["head_depth"][:] = 20.0
    farther["head_depth"][:] = 50.0
    a = pol.evaluate(far, pol.initial_state(4), torch.zeros(3, 4, dtype=torch.bool), TASKS[:4]).mean
    b = pol.evaluate(farther, pol.initial_state(4), torch.zeros(3, 4, dtype=torch.bool), TASKS[:4]).mean
    torch.testing.assert_close(a, b)


def test_sequence_evaluation_equals_step_by_step_with_episode_resets():
    pol = small_policy()
    g = torch.Generator().manual_seed(1)
    seq = random_obs(obs_space(), 7, 6, generator=g)
    starts = torch.zeros(7, 6, dtype=torch.bool)
    starts[0, 1] = starts[3, 0] = starts[3, 4] = starts[5, 2] = True
    h0 = tuple(torch.randn(2, 6, 16, generator=g) for _ in range(2))
    full = pol.evaluate(seq, h0, starts, TASKS)
    hidden = h0
    for t in range(7):
        out = pol.step({k: v[t] for k, v in seq.items()}, hidden, starts[t], TASKS)
        torch.testing.assert_close(out.mean, full.mean[t])
        torch.testing.assert_close(out.value, full.value[t])
        hidden = out.hidden
    # An episode start forgets the past: same output as from a zero state.
    fresh = pol.step({k: v[3] for k, v in seq.items()}, pol.initial_state(6), torch.zeros(6, dtype=torch.bool), TASKS)
    torch.testing.assert_close(full.mean[3, 0], fresh.mean[0])
    assert not torch.allclose(full.mean[3, 1], fresh.mean[1])


def test_task_id_observation_is_not_policy_input():
    pol = small_policy()
    obs = random_obs(obs_space(), 6)
    other = dict(obs, task_id=torch.roll(obs["task_id"], 1, dims=0))
    h = pol.initial_state(6)
    s = torch.zeros(6, dtype=torch.bool)
    torch.testing.assert_close(pol.step(obs, h, s, TASKS).mean, pol.step(other, h, s, TASKS).mean)
    # ... while the task id argument does change the output.
    assert not torch.allclose(pol.step(obs, h, s, TASKS).mean, pol.step(obs, h, s, torch.zeros(6, dtype=torch.long)).mean)


@pytest.mark.parametrize("encoding", ["onehot", "embedding"])
def test_teachers_in_one_batch_equal_separate_evaluations(encoding):
    pol = small_policy(task_encoding=encoding, prev_action=True)
    g = torch.Generator().manual_seed(2)
    seq = random_obs(obs_space(), 5, 3, generator=g)
    starts = torch.zeros(5, 3, dtype=torch.bool)
    starts[2, 1] = True
    prev = torch.rand(5, 3, 10, generator=g)
    h0 = tuple(torch.randn(2, 3, 16, generator=g) for _ in range(2))
    main = torch.zeros(3, dtype=torch.long)
    student = pol.evaluate(seq, h0, starts, main, prev)
    teachers = torch.tensor([1, 2, 3, 4])
    t_mean, t_log_std = pol.evaluate_under_tasks(student.features, h0, starts, teachers, prev)
    assert t_mean.shape == (5, 4, 3, 10)
    for j, task in enumerate(teachers.tolist()):
        ref = pol.evaluate(seq, h0, starts, torch.full((3,), task), prev)
        torch.testing.assert_close(t_mean[:, j], ref.mean)
        torch.testing.assert_close(t_log_std[:, j], ref.log_std)


def test_per_task_value_head_selects_the_task_column():
    pol = small_policy()
    obs = random_obs(obs_space(), 6)
    out = pol.step(obs, pol.initial_state(6), torch.zeros(6, dtype=torch.bool), TASKS)
    core, _ = pol.unroll(pol.encode(obs).unsqueeze(0), TASKS, pol.initial_state(6), torch.zeros(1, 6, dtype=torch.bool))
    z = torch.cat([core[0], pol.encode_task(TASKS)], dim=-1)
    all_values = pol.value_head(z)
    assert all_values.shape == (6, 5)
    torch.testing.assert_close(out.value, all_values[torch.arange(6), TASKS])
    shared = small_policy(per_task_value=False)
    assert shared.value_head.out_features == 1


def test_std_param_mode_is_per_task_and_bad_choices_are_errors():
    pol = small_policy(std="param", log_std_init=-1.0)
    obs = random_obs(obs_space(), 6)
    out = pol.step(obs, pol.initial_state(6), torch.zeros(6, dtype=torch.bool), TASKS)
    torch.testing.assert_close(out.log_std, torch.full((6, 10), -1.0))
    with pytest.raises(ValueError, match="policy.resnet"):
        PolicyConfig(resnet="resnet9")
    with pytest.raises(ValueError, match="no depth images"):
        RecurrentActorCritic(PolicyConfig(encoder="resnet"), obs_space(), 10, 5)

