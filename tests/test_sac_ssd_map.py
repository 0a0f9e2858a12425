"""SAC with a map observation and with SSD: the flat layout, the uint8 map columns of the replay
buffer, Eq. 4's term in the actor loss, the lr schedule and fractional update ratio, and the
map-based system's training / evaluation path end to end (tiny sizes)."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from hpd_rearrange.algos.sac import SAC, Batch, ReplayBuffer, SACConfig
from hpd_rearrange.algos.ssd import SSDConfig
from hpd_rearrange.config import load_config
from hpd_rearrange.contract import MAPMM_TASK_NAMES
from hpd_rearrange.policy import distributions as D
from hpd_rearrange.policy.sac_nets import FlatLayout
from hpd_rearrange.train import TrainConfig, train
from hpd_rearrange.train.checkpoint import CheckpointError, load_checkpoint
from tests.toy_envs import one_thread


@pytest.fixture(autouse=True)
def _one_thread():
    with one_thread():
        yield


def _space(map_high: float = 1.0, maps: int = 1) -> gym.spaces.Dict:
    s = {"b_vec": gym.spaces.Box(-1, 1, (3,), np.float32), "task_id": gym.spaces.Box(0, 1, (6,), np.float32),
         "a_vec": gym.spaces.Box(-1, 1, (2,), np.float32)}
    for k in range(maps):
        s[f"map{k}"] = gym.spaces.Box(0.0, map_high, (1, 8, 8), np.float32)
    return gym.spaces.Dict(s)


def test_flat_layout_orders_vectors_then_the_map():
    lay = FlatLayout.from_space(_space())
    assert lay.vector_keys == ("a_vec", "b_vec", "task_id") and lay.dim == 2 + 3 + 6 + 64
    assert lay.map_slice == slice(11, 75) and lay.task_slice == slice(5, 11)
    obs = {"a_vec": torch.tensor([[1.0, 2.0]]), "b_vec": torch.tensor([[3.0, 4.0, 5.0]]),
           "task_id": torch.eye(6)[[2]], "map0": torch.arange(64.0).view(1, 1, 8, 8) / 64}
    flat = lay.flatten(obs)
    assert flat[0, :5].tolist() == [1, 2, 3, 4, 5] and flat[0, 5:11].tolist() == [0, 0, 1, 0, 0, 0]
    torch.testing.assert_close(flat[0, 11:], torch.arange(64.0) / 64)
    with pytest.raises(ValueError, match="at most one map"):
        FlatLayout.from_space(_space(maps=2))
    with pytest.raises(ValueError, match=r"values in \[0, 1\]"):
        FlatLayout.from_space(_space(map_high=5.0))


def test_replay_buffer_stores_the_map_as_uint8_and_the_relevance():
    lay = FlatLayout.from_space(_space())
    buf = ReplayBuffer(10, lay.dim, 2, map_slice=lay.map_slice, relevance_dim=5)
    assert buf.data["obs_map"].dtype == torch.uint8 and buf.data["obs"].shape == (10, 11)
    obs = torch.rand(4, lay.dim)
    rel = torch.eye(5)[[0, 1, 2, 3]]
    buf.add(obs=obs, action=torch.zeros(4, 2), reward=torch.arange(4.0), prior_reward=torch.zeros(4),
            next_obs=obs + 0.0, terminal=torch.zeros(4), relevance=rel)
    b = buf.sample(64)
    idx = b.reward.long()
    torch.testing.assert_close(b.obs[:, :11], obs[idx, :11])  # vectors exact
    assert (b.obs[:, 11:] - obs[idx, 11:]).abs().max() <= 0.5 / 255 + 1e-6  # the map to 1/255
    torch.testing.assert_close(b.relevance, rel[idx])
    state = buf.state_dict()
    other = ReplayBuffer(10, lay.dim, 2, map_slice=lay.map_slice, relevance_dim=5)
    other.load_state_dict(state)
    assert torch.equal(other.data["obs_map"], buf.data["obs_map"])
    with pytest.raises(ValueError, match="lacks"):
        ReplayBuffer(10, lay.dim, 2, map_slice=lay.map_slice, relevance_dim=0).load_state_dict(
            {**state, "data": {k: v for k, v in state["data"].items() if k != "obs_map"}})


def _agent(coef: float = 0.05, subskills=("navigate", "pick"), **sac) -> tuple[SAC, FlatLayout]:
    lay = FlatLayout.from_space(_space())
    cfg = SACConfig(hidden=[32], map_channels=[4, 4, 4], map_features=16, batch_size=8, **sac)
    agent = SAC(lay.dim, 2, cfg, layout=lay, ssd=SSDConfig(coef=coef, subskills=list(subskills)),
                task_names=MAPMM_TASK_NAMES)
    return agent, lay


def _batch(lay: FlatLayout, tasks: list[int], relevance: torch.Tensor) -> Batch:
    n = len(tasks)
    obs = torch.rand(n, lay.dim)
    obs[:, lay.task_slice] = torch.eye(6)[tasks]
    return Batch(obs, torch.rand(n, 2) * 2 - 1, torch.zeros(n), torch.zeros(n), obs.clone(), torch.zeros(n), relevance)


def test_ssd_term_is_eq4_on_main_samples_only():
    torch.manual_seed(0)
    agent, lay = _agent(coef=1.0)
    # rows 0-2 main (task 0), row 3 a navigate row; relevance columns: navigate 0, avoid 1, pick 2, ...
    rel = torch.tensor([[1.0, 0, 0, 0, 0], [0, 0, 1, 0, 0], [0, 1, 0, 0, 0], [1, 0, 1, 0, 0]])
    b = _batch(lay, [0, 0, 0, 1], rel)
    x = agent.actor.encoder(b.obs)
    mean, log_std = agent.actor.heads(x)
    loss, stats = agent.ssd_loss(x, b.obs, mean, log_std, b.relevance)
    with torch.no_grad():
        t_mean, t_std = agent.actor.dist_under_tasks(b.obs, [1, 3])  # navigate, pick teachers
    kl = lambda i, k: D.kl(mean[i:i + 1], log_std[i:i + 1], t_mean[k, i:i + 1], t_std[k, i:i + 1]).sum()  # noqa: E731
    # row 0: navigate relevant; row 1: pick relevant; row 2: only "avoid", which is not distilled
    expected = (kl(0, 0) + kl(1, 1)) / 3
    torch.testing.assert_close(loss, expected)
    assert stats["ssd/active_navigate"] == pytest.approx(1 / 3) and stats["ssd/main_fraction"] == 0.75
    # the sub-skill row's relevance is ignored, and the teachers carry no gradient
    b.relevance[3] = torch.tensor([1.0, 1, 1, 1, 1])
    loss2, _ = agent.ssd_loss(x, b.obs, mean, log_std, b.relevance)
    torch.testing.assert_close(loss2, expected)
    loss2.backward()
    assert t_mean.grad_fn is None


def test_ssd_pulls_the_main_branch_toward_the_teacher():
    """Only the first layer's main-task input column learns (the teacher's outputs, which see a 0
    there, stay fixed): the SSD term alone must bring the main branch to the teacher."""
    torch.manual_seed(1)
    agent, lay = _agent(coef=1.0, subskills=("navigate",))
    first_layer = agent.actor.trunk[0][0]
    main_col = lay.task_slice.start
    mask = torch.zeros_like(first_layer.weight)
    mask[:, main_col] = 1.0
    first_layer.weight.register_hook(lambda g: g * mask)
    opt = torch.optim.Adam([first_layer.weight], lr=1e-2)
    b = _batch(lay, [0] * 16, torch.tensor([[1.0, 0, 0, 0, 0]]).repeat(16, 1))

    def ssd() -> torch.Tensor:
        x = agent.actor.encoder(b.obs)
        mean, log_std = agent.actor.heads(x)
        return agent.ssd_loss(x, b.obs, mean, log_std, b.relevance)[0]

    with torch.no_grad():
        first_layer.weight[:, main_col] += 1.0  # make the main branch differ from the teacher
        teacher_before = agent.actor.dist_under_tasks(b.obs, [1])[0]
    first = float(ssd().detach())
    for _ in range(200):
        opt.zero_grad()
        ssd().backward()
        opt.step()
    with torch.no_grad():
        torch.testing.assert_close(agent.actor.dist_under_tasks(b.obs, [1])[0], teacher_before)
    assert first > 0.01 and float(ssd().detach()) < 0.1 * first


def test_lr_decays_linearly_and_fractional_update_ratios_accumulate(tmp_path):
    agent, _ = _agent(lr=1e-3, lr_final=1e-5)
    assert agent.set_progress(0.0) == pytest.approx(1e-3)
    assert agent.set_progress(0.5) == pytest.approx(0.5 * (1e-3 + 1e-5))
    assert agent.set_progress(2.0) == pytest.approx(1e-5)
    assert agent.critic_opt.param_groups[0]["lr"] == pytest.approx(1e-5)
    # the toy navigate env, 4 envs, 0.25 updates per vector step: one update per 4 vector steps
    run = tmp_path / "frac"
    summary = train(load_config(TrainConfig, None, [
        "algo=sac", "env_kind=toy", "env.tasks={navigate: 4}", "sac.hidden=[16]", "sac.batch_size=16",
        "sac.learning_starts=16", "sac.log_interval=10", "sac.updates_per_step=0.25", "sac.lr_final=0.0",
        "log.progress=false", "log.tensorboard=false", "total_steps=160", f"log.run_dir={run}"]))
    ckpt = load_checkpoint(run / "checkpoints" / "last.pt")
    # 40 vector steps, learning from the 4th (16 env steps): 37 steps × 0.25 → 9 updates
    assert ckpt["agent"]["updates"] == 9, ckpt["agent"]["updates"]
    assert summary["steps"] == 160


MAPMM_TINY = ["--config", "mapmm_task1_ssd", "mapmm.tasks={main: 2, navigate: 1, pick: 1}",
              "ssd.subskills=[navigate, pick]", "sac.hidden=[16]", "sac.map_channels=[2, 2, 2]",
              "sac.map_features=8", "sac.batch_size=16", "sac.learning_starts=32", "sac.updates_per_step=0.5",
              "sac.log_interval=8", "sac.buffer_size=1000", "log.progress=false", "log.tensorboard=false",
              "total_steps=96", "log.checkpoint_every=1"]


def test_mapmm_training_resume_and_evaluation(tmp_path, capsys):
    from hpd_rearrange.mapmm.__main__ import main as mapmm_main
    from hpd_rearrange.train.__main__ import main as train_main

    run = tmp_path / "run"
    assert train_main([*MAPMM_TINY, f"log.run_dir={run}", "total_steps=64"]) == 0
    ckpt = load_checkpoint(run / "checkpoints" / "last.pt")
    assert ckpt["architecture"]["map"] == {"key": "local_map", "shape": [1, 30, 30]}
    assert ckpt["buffer"]["data"]["obs_map"].dtype == torch.uint8 and "relevance" in ckpt["buffer"]["data"]
    assert train_main(["--resume", str(run / "checkpoints" / "last.pt"), "total_steps=96"]) == 0
    assert load_checkpoint(run / "checkpoints" / "last.pt")["step"] == 96
    hist = json.loads((run / "history.json").read_text())
    assert [h["step"] for h in hist][-1] == 96

    out = tmp_path / "eval"
    from hpd_rearrange.eval.__main__ import main as eval_main  # `python -m hpd_rearrange.eval mapmm …`

    assert eval_main(["mapmm", "--task", "task1", "--checkpoint", str(run / "checkpoints" / "last.pt"),
                      "--num", "2", "--out-dir", str(out), "--name", "tiny"]) == 0
    doc = json.loads((out / "task1.json").read_text())
    assert doc["episodes"] == 2 and doc["reduced"] and len(doc["runs"][0]["episodes"]) == 2
    assert set(doc["summary"]) >= {"AIKF", "ABC", "TCR", "PSR"} and doc["runs"][0]["step"] == 96
    assert "| tiny (1 seed) |" in (out / "task1.md").read_text() and doc["teachers"] is False
    assert eval_main(["mapmm", "--task", "task1", "--checkpoint", str(run / "checkpoints" / "last.pt"),
                      "--num", "1", "--out-dir", str(tmp_path / "teachers"), "--teachers"]) == 0
    assert json.loads((tmp_path / "teachers" / "task1.json").read_text())["teachers"] is True
    assert "composed teachers" in (tmp_path / "teachers" / "task1.md").read_text()
    # the top-down picture of a checkpoint's rollout
    assert mapmm_main(["draw", "task1", "--index", "0", "--out", str(tmp_path / "draw"), "--rollout",
                       "--checkpoint", str(run / "checkpoints" / "last.pt")]) == 0
    assert (tmp_path / "draw" / "task1-s1001-000000_map.png").stat().st_size > 5000

    # End-to-End (joint actions, 9-D): scored in its own action interface, the protocol unchanged
    e2e = tmp_path / "e2e"
    assert train_main([*MAPMM_TINY, f"log.run_dir={e2e}", "total_steps=32", "mapmm.action_mode=joint"]) == 0
    from hpd_rearrange.mapmm.evaluate import CheckpointPolicy

    assert CheckpointPolicy(e2e / "checkpoints" / "last.pt").env_overrides["action_mode"] == "joint"
    assert eval_main(["mapmm", "--task", "task1", "--checkpoint", str(e2e / "checkpoints" / "last.pt"),
                      "--num", "1", "--out-dir", str(tmp_path / "e2e_eval")]) == 0
    assert len(json.loads((tmp_path / "e2e_eval" / "task1.json").read_text())["runs"][0]["episodes"]) == 1

    # a checkpoint with another map encoder, and a foreign (rearrangement) checkpoint: one error line
    capsys.readouterr()
    other = tmp_path / "other"
    assert train_main([*MAPMM_TINY, f"log.run_dir={other}", "total_steps=32", "sac.map_channels=[3, 2, 2]"]) == 0
    with pytest.raises(CheckpointError, match="map_encoder|weights do not fit"):
        from hpd_rearrange.mapmm.evaluate import CheckpointPolicy

        ck = load_checkpoint(other / "checkpoints" / "last.pt")
        ck["architecture"]["map_encoder"]["channels"] = [2, 2, 2]
        torch.save(ck, tmp_path / "lying.pt")
        CheckpointPolicy(tmp_path / "lying.pt")
    toy = tmp_path / "toy"
    train(load_config(TrainConfig, None, ["algo=sac", "env_kind=toy", "env.tasks={navigate: 2}", "sac.hidden=[8]",
                                          "sac.batch_size=8", "sac.learning_starts=8", "sac.log_interval=4",
                                          "log.progress=false", "log.tensorboard=false", "total_steps=16",
                                          f"log.run_dir={toy}"]))
    capsys.readouterr()
    assert mapmm_main(["eval", "--task", "task1", "--checkpoint", str(toy / "checkpoints" / "last.pt"),
                       "--num", "1", "--out-dir", str(tmp_path / "e2")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "observation spec" in err[0]
    assert not (tmp_path / "e2").exists()


def test_teachers_evaluation_acts_under_the_stage_oracles_subskill(tmp_path):
    """`mapmm eval --teachers`: the actor sees the task id of the sub-skill the stage oracle names."""
    from hpd_rearrange.mapmm.config import MapMMConfig
    from hpd_rearrange.mapmm.env import MapMMVecEnv
    from hpd_rearrange.mapmm.evaluate import CheckpointPolicy, stage_task_ids
    from hpd_rearrange.mapmm.spec import load_eval_set
    from hpd_rearrange.train.__main__ import main as train_main

    run = tmp_path / "run"
    assert train_main([*MAPMM_TINY, f"log.run_dir={run}", "total_steps=32"]) == 0
    pol = CheckpointPolicy(run / "checkpoints" / "last.pt", teachers=True)
    env = MapMMVecEnv(MapMMConfig(main_task="task1", tasks={"main": 3}), episodes=load_eval_set("task1").episodes[:3])
    obs = env.reset(seed=0)
    seen, dist = [], pol.actor.dist
    pol.actor.dist = lambda x: (seen.append(x[:, pol.layout.task_slice].clone()), dist(x))[1]
    stages = set()
    for _ in range(40):
        ids = stage_task_ids(env)
        action = pol(obs, env)
        assert torch.equal(seen[-1], ids) and not bool(ids[:, 0].any())
        assert torch.equal(ids[:, 1:], env.stage_relevance())
        stages |= set(ids.argmax(1).tolist())
        obs = env.step(action)[0]
    assert stages and 0 not in stages
    # without --teachers the actor sees the main task's id
    plain = CheckpointPolicy(run / "checkpoints" / "last.pt")
    plain.actor.dist = lambda x: (seen.append(x[:, plain.layout.task_slice].clone()), dist(x))[1]
    plain(obs, env)
    assert bool((seen[-1][:, 0] == 1).all())
    # sub-skill rows have no stage: a clear error
    mixed = MapMMVecEnv(MapMMConfig(main_task="task1", tasks={"main": 1, "navigate": 1}))
    mixed.reset(seed=0)
    with pytest.raises(ValueError, match="main row"):
        stage_task_ids(mixed)


def test_mapmm_config_errors_name_the_field():
    from hpd_rearrange.config import ConfigError

    with pytest.raises(ConfigError, match="algo=sac"):
        load_config(TrainConfig, None, ["env_kind=mapmm", "algo=ppo"])
    with pytest.raises(ConfigError, match="mapmm.tasks"):
        load_config(TrainConfig, None, ["env_kind=mapmm", "algo=sac", "mapmm.tasks={main: 2, juggle: 1}"])
    with pytest.raises(ConfigError, match="sac.updates_per_step"):
        load_config(TrainConfig, None, ["algo=sac", "sac.updates_per_step=0"])


def test_subskill_evaluation_plays_generated_episodes_under_the_subskills_task_id(tmp_path, capsys, monkeypatch):
    """`mapmm eval --task open`: generated episodes of the sub-skill (not the training seed), played
    on that sub-skill's rows, so the actor sees its task id; records carry the door's largest angle."""
    from hpd_rearrange.contract import MAPMM_TASK_NAMES
    from hpd_rearrange.mapmm.__main__ import main as mapmm_main
    from hpd_rearrange.mapmm.evaluate import CheckpointPolicy
    from hpd_rearrange.mapmm.generator import generate_episode
    from hpd_rearrange.train.__main__ import main as train_main

    run = tmp_path / "run"
    assert train_main([*MAPMM_TINY, f"log.run_dir={run}", "total_steps=32"]) == 0
    ckpt = str(run / "checkpoints" / "last.pt")
    seen = []
    act = CheckpointPolicy.__call__

    def spy(self, obs, env):
        seen.append(obs["task_id"].argmax(1).unique().tolist())
        return act(self, obs, env)

    monkeypatch.setattr(CheckpointPolicy, "__call__", spy)
    assert mapmm_main(["eval", "--task", "open", "--checkpoint", ckpt, "--num", "2", "--seed", "5",
                       "--out-dir", str(tmp_path / "open")]) == 0
    monkeypatch.undo()
    assert seen and all(s == [MAPMM_TASK_NAMES.index("open")] for s in seen)
    doc = json.loads((tmp_path / "open" / "open.json").read_text())
    recs = doc["runs"][0]["episodes"]
    assert [r["episode_id"] for r in recs] == [generate_episode("open", i, 5).episode_id for i in range(2)]
    assert doc["set"] == "generated open episodes 0–1, seed 5" and not doc["reduced"]
    for r in recs:
        assert 0.0 <= r["max_door_angle"] <= generate_episode("open", 0, 5).door.open_angle + 1e-6
        assert r["goals_reached"] <= 2
    assert "| Method | open AIKF↓ |" in (tmp_path / "open" / "open.md").read_text()
    # play_episodes' on_step hook sees every step of every episode once, while it is live
    from hpd_rearrange.mapmm.evaluate import play_episodes

    eps = [generate_episode("open", i, 5) for i in range(2)]
    live_steps = [0, 0]

    def count(start, obs, action, goal, info, live):
        assert obs["desired_pose"].shape == (len(eps), 7) and action.shape == (len(eps), 2)
        for r in live.nonzero().flatten().tolist():
            live_steps[start + r] += 1

    hooked = play_episodes(eps, "task2", CheckpointPolicy(ckpt), on_step=count)
    assert hooked == recs and live_steps == [r["length"] for r in recs]
    for r in recs:  # the step limit ends an episode only when nothing else did
        assert isinstance(r["truncated"], bool)
        assert not r["truncated"] or (not r["completed"] and r["ik_failures"] < 20 and r["base_collisions"] < 20)
    # scripts/mapmm_open_pull.py measures the same episodes the same way, and adds the pull
    pull = _script("mapmm_open_pull")
    mine, step = pull.play(ckpt, 2, 5)
    assert step == 32 and [r["episode_id"] for r in mine] == [r["episode_id"] for r in recs]
    for a, b in zip(mine, recs, strict=True):
        assert a["max_door_angle"] == b["max_door_angle"] and (a["ended"] == "success") == b["completed"]
        assert a["goals_reached"] == b["goals_reached"] and 0 <= a["pull_steps"] <= b["length"]
    summary = pull.summarize(mine)
    assert summary["success"] == f"{sum(r['completed'] for r in recs)}/2"
    assert summary["grasped"] == sum(r["goals_reached"] >= 1 for r in recs)
    for r in mine:  # where the handle was when the pull began: only for episodes that began one
        assert (r["handle_at_pull_start"] is None) == (r["pull_steps"] == 0)
    # --hand-over: one policy until the handle is held, the other from then on
    from hpd_rearrange.mapmm.config import MapMMConfig
    from hpd_rearrange.mapmm.env import GOAL_NAMES, MapMMVecEnv

    def const(value):
        return lambda obs, env: torch.full((env.num_envs, 2), value)

    env = MapMMVecEnv(MapMMConfig(main_task="task2", tasks={"open": 2}))
    obs = env.reset(seed=0)
    rows = torch.arange(2)
    assert (env.goal_codes[rows, env.goal_index] == GOAL_NAMES.index("door_grasp")).all()
    env.goal_index[1] += 1  # row 1 now holds the handle: its goal is door_open
    assert int(env.goal_codes[1, env.goal_index[1]]) == GOAL_NAMES.index("door_open")
    acted = pull.HandOver(const(0.5), const(-0.25))(obs, env)
    assert acted[0].tolist() == [0.5, 0.5] and acted[1].tolist() == [-0.25, -0.25]
    with pytest.raises(ValueError, match="hand_over"):
        pull.play(ckpt, 1, 5, hand_over="push")
    # scripts/mapmm_pull_critic.py: on a pull row the puller acts, and both actions are scored by the
    # checkpoint's own critic (min of its twin Q heads)
    critic_probe = _script("mapmm_pull_critic")
    policy = CheckpointPolicy(ckpt)
    critic = critic_probe.load_critic(ckpt, policy)
    saved = load_checkpoint(Path(ckpt))["agent"]["critic"]
    assert all(torch.equal(v, saved[k]) for k, v in critic.state_dict().items())
    scored = critic_probe.ScoredPull(policy, critic, "reference")
    acted = scored(obs, env)
    is_pull, q_actor, q_ref, a_actor, a_ref, best_q, best_a, two_peaks = scored.last
    assert torch.equal(best_q, q_actor) and torch.equal(best_a, a_actor)  # no grid: the actor's own
    assert not two_peaks.any()
    assert is_pull.tolist() == [False, True]
    assert torch.equal(acted[0], a_actor[0]) and torch.equal(acted[1], a_ref[1]) and not torch.equal(a_actor, a_ref)
    features = critic.encoder(policy.layout.flatten(obs))
    assert torch.allclose(q_ref, torch.minimum(*critic.heads(features, a_ref)))
    assert torch.allclose(q_actor, torch.minimum(*critic.heads(features, a_actor)))
    with pytest.raises(ValueError, match="puller"):
        critic_probe.ScoredPull(policy, critic, "door")
    # --grid: on pull rows the best of a 5 × 5 grid of actions, by the same critic; elsewhere the actor's own
    gridded = critic_probe.ScoredPull(policy, critic, "checkpoint", grid=5)
    gridded(obs, env)
    best_q, best_a, two_peaks = gridded.last[5:]
    assert float(best_q[0]) == float(q_actor[0]) and torch.equal(best_a[0], a_actor[0]) and not bool(two_peaks[0])
    axis = torch.linspace(-1.0, 1.0, 5)  # yaw columns -1, -0.5, 0, 0.5, 1
    for r in (1,):
        qs = torch.tensor([[float(torch.minimum(*critic.heads(features[r : r + 1], torch.tensor([[v, w]]))))
                            for w in axis] for v in axis])
        assert float(best_q[r]) == pytest.approx(float(qs.max()), abs=1e-5)
        assert bool(torch.isin(best_a[r], axis).all())
        left, straight, right = qs[:, 3:].max(), qs[:, 2].max(), qs[:, :2].max()
        assert bool(two_peaks[r]) == bool(left > straight and right > straight)
    # with the checkpoint pulling, the episodes are the actor's own (as the evaluation played them)
    doc = critic_probe.probe(ckpt, 2, 5, "checkpoint")
    assert doc["completed"] == f"{sum(r['completed'] for r in recs)}/2" and doc["step"] == 32
    parts = [doc[k]["steps"] if doc[k] else 0 for k in ("completed_episodes", "failed_episodes")]
    assert doc["pull_steps"] == sum(parts) == (doc["all"]["steps"] if doc["all"] else 0)
    # nonsense combinations: one error line each, nothing written
    capsys.readouterr()
    assert mapmm_main(["eval", "--task", "open", "--checkpoint", ckpt, "--teachers", "--num", "1",
                       "--out-dir", str(tmp_path / "t")]) == 2
    assert mapmm_main(["eval", "--task", "task1", "--checkpoint", ckpt, "--seed", "3", "--num", "1",
                       "--out-dir", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(e.startswith("error:") for e in err)
    assert "--teachers" in err[0] and "pinned set" in err[1]
    assert not (tmp_path / "t").exists() and not (tmp_path / "s").exists()


def _script(name: str):
    """scripts/<name>.py as a module."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, Path(__file__).parents[1] / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_open_pull_pool_counts_how_the_grasped_pulls_failed(tmp_path, capsys):
    pull = _script("mapmm_open_pull")

    def rec(ended, grasped=True, angle=0.5, ik=0, sign=1.0):
        return {"episode_id": "x", "ended": ended, "goals_reached": 2 if ended == "success" else int(grasped),
                "ik_failures": ik, "max_door_angle": angle, "sign": sign, "pull": None}

    a = [rec("success", angle=1.309), rec("stalled", angle=1.29), rec("stalled", angle=1.27),
         rec("ik_limit", angle=0.8, ik=20), rec("stalled", grasped=False, angle=0.0)]
    b = [rec("ik_limit", angle=1.0, ik=20, sign=-1.0), rec("collision_limit", angle=0.3, ik=2)]
    ends = pull.endings(a)
    # the ungrasped stall is not a pull; the medians are per kind
    assert ends == {"ik_limit": {"count": 1, "median_max_door_angle": 0.8, "median_ik_failures": 20.0},
                    "stalled": {"count": 2, "median_max_door_angle": 1.28, "median_ik_failures": 0.0}}
    assert pull.summarize(a)["pull_failure_endings"] == ends
    first = {"episodes": "e", "checkpoints": [{"checkpoint": "c1", "step": 10, "summary": {}, "records": a},
                                              {"checkpoint": "reactive reference, look-ahead 1", "step": None,
                                               "summary": {}, "records": [rec("success")] * 3}]}
    second = {"episodes": "e", "checkpoints": [{"checkpoint": "c2", "step": 20, "summary": {}, "records": b}]}
    handover = {"episodes": "e", "hand_over": "h", "checkpoints": [{"checkpoint": "c3", "step": 30, "summary": {},
                                                                    "records": [rec("success")] * 4}]}
    paths = []
    for name, doc in (("a", first), ("b", second), ("h", handover)):
        paths.append(tmp_path / f"{name}.json")
        paths[-1].write_text(json.dumps(doc))
    out = tmp_path / "pooled.json"
    import sys

    argv = sys.argv
    try:
        sys.argv = ["mapmm_open_pull.py", "--pool", *map(str, paths), "--out", str(out)]
        pull.main()
    finally:
        sys.argv = argv
    doc = json.loads(out.read_text())
    # only the checkpoints' own records: not the reference's, not a hand-over file's
    assert doc["plays"] == 7 and len(doc["pooled"]) == 2 and len(doc["skipped"]) == 2
    s = doc["summary"]
    assert s["success"] == "1/7" and s["grasped"] == 6 and s["success_given_grasp"] == "1/6"
    assert s["pull_failures_ended"] == {"collision_limit": 1, "ik_limit": 2, "stalled": 2}
    assert s["pull_failure_endings"]["ik_limit"] == {"count": 2, "median_max_door_angle": 0.9, "median_ik_failures": 20.0}
    assert s["grasped_success_by_sign"] == {"-1.0": "0/1", "1.0": "1/5"}
    # a file that is not this script's output: one error naming it, nothing written
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"runs": []}))
    with pytest.raises(ValueError, match=r"bad\.json: no 'checkpoints' list"):
        pull.pool([str(paths[0]), str(bad)])
    bad.write_text("{")
    with pytest.raises(ValueError, match=r"bad\.json: cannot be read as JSON"):
        pull.pool([str(bad)])
    with pytest.raises(ValueError, match="no checkpoint's records"):
        pull.pool([str(paths[2])])
    capsys.readouterr()
    try:
        sys.argv = ["mapmm_open_pull.py", "--pool", str(bad), "--out", str(tmp_path / "none.json")]
        with pytest.raises(SystemExit) as exit_info:
            pull.main()
    finally:
        sys.argv = argv
    assert exit_info.value.code == 2 and "bad.json" in capsys.readouterr().err
    assert not (tmp_path / "none.json").exists()
