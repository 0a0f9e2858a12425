"""The map-based system's mirror symmetry (`mapmm/symmetry.py`) and SAC's mirror augmentation:
the arm mirrors exactly, a mirrored episode stepped with mirrored actions gives the mirrored
observations and the same rewards, the flat mirror matches the dict one, and the replay batch is
mirrored row by row with `sac.mirror_prob`."""

from __future__ import annotations

import math

import pytest
import torch
from test_mapmm_helpers import obstacle, one_room

from hpd_rearrange.algos.sac import SAC, Batch, SACConfig
from hpd_rearrange.config import load_config
from hpd_rearrange.contract import MAPMM_TASK_NAMES
from hpd_rearrange.mapmm.env import MapMMConfig, MapMMVecEnv
from hpd_rearrange.mapmm.generator import generate_episode
from hpd_rearrange.mapmm.kinematics import shared_arm
from hpd_rearrange.mapmm.reference import AStarReferencePolicy
from hpd_rearrange.mapmm.symmetry import (
    JOINT_SIGNS,
    mirror_action,
    mirror_episode,
    mirror_observation,
    observation_signs,
)
from hpd_rearrange.policy.sac_nets import FlatLayout
from hpd_rearrange.train import TrainConfig
from hpd_rearrange.train.sac_trainer import SACTrainer
from tests.toy_envs import one_thread

NT = len(MAPMM_TASK_NAMES)


@pytest.fixture(autouse=True)
def _one_thread():
    with one_thread():
        yield


def test_the_arm_mirrors_exactly():
    arm = shared_arm()
    g = torch.Generator().manual_seed(0)
    q = arm.lower + (arm.upper - arm.lower) * torch.rand(16, 7, generator=g)
    qm = q * torch.tensor(JOINT_SIGNS)
    p, quat = arm.fk(q)
    pm, quatm = arm.fk(qm)
    flip = torch.tensor([1.0, -1.0, 1.0])
    assert torch.allclose(pm, p * flip, atol=1e-5)
    qsign = torch.tensor([1.0, -1.0, 1.0, -1.0])
    same = torch.minimum((quatm - quat * qsign).abs().amax(1), (quatm + quat * qsign).abs().amax(1))
    assert float(same.max()) < 1e-5
    assert torch.allclose(arm.arm_collision_points(qm), arm.arm_collision_points(q) * flip, atol=1e-5)
    # the observation scaling is symmetric for the joints that flip
    assert torch.allclose(arm.normalized_joints(qm), arm.normalized_joints(q) * torch.tensor(JOINT_SIGNS), atol=1e-6)
    # and the start pose is its own mirror image
    assert torch.allclose(arm.carry_joints() * torch.tensor(JOINT_SIGNS), arm.carry_joints(), atol=1e-6)


def _play_both(ep, main_task, key, steps, actions=None):
    """Drive `ep` with `actions(t)` (default: the reactive reference) and its mirror image with the
    mirrored actions; returns the largest differences seen, how both ended and the count of IK
    failures and base collisions."""
    def make(e):
        env = MapMMVecEnv(MapMMConfig(main_task=main_task, tasks={key: 1}), episodes=[e])
        return env, env.reset(seed=0)

    a_env, oa = make(ep)
    b_env, ob = make(mirror_episode(ep))
    if actions is None:
        ref = AStarReferencePolicy(a_env, lookahead=1)
        actions = lambda t: ref.act()  # noqa: E731
    worst: dict[str, float] = {}
    events, ends = 0, None
    for t in range(steps):
        m = mirror_observation(oa, 2, NT)
        for k in m:
            d = (m[k] - ob[k]).abs()
            worst[k] = max(worst.get(k, 0.0), float(d.mean() if k == "local_map" else d.max()))
        act = actions(t)
        oa, ra, ta, tra, ia = a_env.step(act)
        ob, rb, tb, trb, ib = b_env.step(mirror_action(act))
        worst["reward"] = max(worst.get("reward", 0.0), float((ra - rb).abs().max()))
        events += int(ia["ik_failure"][0]) + int(ia["base_collision"][0])
        for name in ("ik_failure", "base_collision", "goal_index"):
            assert int(ia[name][0]) == int(ib[name][0]), name
        if bool((ta | tra)[0]) or bool((tb | trb)[0]):
            ends = (bool(ta[0]), bool(tb[0]), float(ia["episode_success"][0]), float(ib["episode_success"][0]))
            break
    return worst, ends, events


def test_a_mirrored_door_episode_is_the_mirror_image_step_for_step():
    # an opening episode: approach, grasp, pull the leaf along its arc (the swing sign flips)
    ep = generate_episode("open", 0, 2001)
    assert mirror_episode(ep).door.sign == -ep.door.sign
    worst, ends, _ = _play_both(ep, "task2", "open", 400)
    assert ends is not None and ends[0] and ends[1] and ends[2] == ends[3] == 1.0  # both completed
    for k in ("joints", "ee_pose", "ee_velocity", "desired_pose", "goal_pose", "reward"):
        assert worst[k] < 1e-3, (k, worst[k])
    assert worst["prev_action"] == 0.0 and worst["task_id"] == 0.0
    assert worst["local_map"] < 1e-3


def test_a_mirrored_room_with_obstacles_gives_the_same_failures():
    # off-centre obstacles and a weaving drive into one of them: the map, the base collisions and
    # the IK failures (the gripper goal falls behind) must mirror too, up to the episode's end
    ep = one_room(boxes=(obstacle("o1", 4.5, 4.6), obstacle("o2", 3.5, 3.0, 0.3, 0.2)), start=(2.5, 3.6, 0.4))
    worst, ends, events = _play_both(ep, "task1", "main", 300,
                                     lambda t: torch.tensor([[1.0, 0.3 * math.sin(t / 7.0)]]))
    assert ends is not None and ends[0] and ends[1] and events >= 20  # ended by its failures, both at once
    for k in ("joints", "ee_pose", "desired_pose", "goal_pose", "reward", "local_map"):
        assert worst[k] < 1e-3, (k, worst[k])


def test_flat_mirror_matches_the_dict_mirror_and_is_an_involution():
    env = MapMMVecEnv(MapMMConfig(main_task="task2", tasks={"main": 2, "open": 2}, seed=4))
    obs = env.reset(seed=1)
    for _ in range(30):
        obs, *_ = env.step(torch.rand(4, 2) * 2 - 1)
    layout = FlatLayout.from_space(env.single_observation_space)
    fm = env.flat_mirror(layout)
    flat = layout.flatten(obs)
    assert torch.equal(fm.obs(flat), layout.flatten(mirror_observation(obs, 2, NT)))
    assert torch.equal(fm.obs(fm.obs(flat)), flat)
    assert obs["local_map"].std() > 0 and not torch.equal(fm.obs(flat), flat)
    a = torch.rand(4, 2)
    assert torch.equal(fm.action(a), mirror_action(a)) and torch.equal(fm.action(fm.action(a)), a)
    assert set(observation_signs(2, NT)) | {"local_map"} == set(obs)
    with pytest.raises(ValueError, match="no symmetry known"):
        mirror_observation({**obs, "extra": obs["joints"]}, 2, NT)
    with pytest.raises(ValueError, match="no symmetry for an action of 3"):
        mirror_action(torch.zeros(1, 3))


def test_sac_mirrors_each_replay_sample_with_mirror_prob():
    env = MapMMVecEnv(MapMMConfig(main_task="task1", tasks={"main": 2}, seed=0))
    layout = FlatLayout.from_space(env.single_observation_space)
    fm = env.flat_mirror(layout)
    n = 4096
    g = torch.Generator().manual_seed(0)
    obs, nxt = torch.rand(n, layout.dim, generator=g), torch.rand(n, layout.dim, generator=g)
    batch = Batch(obs=obs, action=torch.rand(n, 2, generator=g) * 2 - 1, reward=torch.rand(n, generator=g),
                  prior_reward=torch.zeros(n), next_obs=nxt, terminal=torch.zeros(n))
    kw = {"hidden": [8], "map_channels": [2, 2, 2], "map_features": 4}
    torch.manual_seed(0)
    out = SAC(layout.dim, 2, SACConfig(mirror_prob=0.5, **kw), layout=layout, mirror=fm).mirrored(batch)
    flipped = (out.obs != obs).any(1)
    assert 0.45 < float(flipped.float().mean()) < 0.55
    # a row is mirrored as a whole: its observation, next observation and action together
    assert torch.equal(out.obs[flipped], fm.obs(obs[flipped])) and torch.equal(out.obs[~flipped], obs[~flipped])
    assert torch.equal(out.next_obs[flipped], fm.obs(nxt[flipped]))
    assert torch.equal(out.next_obs[~flipped], nxt[~flipped])
    assert torch.equal(out.action[flipped], fm.action(batch.action[flipped]))
    assert torch.equal(out.reward, batch.reward)
    assert SAC(layout.dim, 2, SACConfig(**kw), layout=layout, mirror=fm).mirror is None  # off by default
    with pytest.raises(ValueError, match="defines no mirror symmetry"):
        SAC(layout.dim, 2, SACConfig(mirror_prob=0.5, **kw), layout=layout)
    with pytest.raises(ValueError, match="sac.mirror_prob: must be in"):
        SACConfig(mirror_prob=1.5)


def test_the_trainer_builds_the_mirror_for_the_map_based_system_only(tmp_path):
    base = ["log.progress=false", "log.tensorboard=false", "sac.hidden=[8]", "sac.batch_size=8",
            "sac.mirror_prob=0.5", f"log.run_dir={tmp_path}"]
    trainer = SACTrainer(load_config(TrainConfig, None, [
        "algo=sac", "env_kind=mapmm", "mapmm.tasks={main: 1}", "ssd.enabled=false", "sac.map_channels=[2, 2, 2]",
        "sac.map_features=4", *base]))
    assert trainer.agent.mirror is not None
    batch = Batch(obs=torch.rand(8, trainer.agent.obs_dim), action=torch.rand(8, 2), reward=torch.rand(8),
                  prior_reward=torch.zeros(8), next_obs=torch.rand(8, trainer.agent.obs_dim),
                  terminal=torch.zeros(8))
    assert set(trainer.agent.update(batch)) >= {"loss/critic", "loss/actor"}
    with pytest.raises(ValueError, match="env_kind 'toy' defines no mirror symmetry"):
        SACTrainer(load_config(TrainConfig, None, ["algo=sac", "env_kind=toy", "env.tasks={navigate: 2}", *base]))
