"""Behaviour cloning from oracle demos: the loss falls on the shipped pick demo, the checkpoint is
scored like a PPO one, resume is exact, bad demo folders are clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from hpd_rearrange.config import load_config
from hpd_rearrange.train import TrainConfig, train
from hpd_rearrange.train.checkpoint import load_acting_policy, load_checkpoint
from tests.toy_envs import one_thread

SAMPLE = Path(__file__).parent / "data" / "demos_pick"
TINY = ["algo=bc", f"bc.demos=[{SAMPLE}]", "bc.seq_len=16", "bc.batch_sequences=8", "bc.lr=3e-3",
        "bc.log_interval=10", "bc.val_fraction=0.0", "policy.hidden_size=32", "policy.num_layers=1",
        "policy.state_mlp=[64]", "log.progress=false", "log.tensorboard=false", "log.checkpoint_every=1"]


@pytest.fixture(autouse=True)
def _one_thread():
    with one_thread():
        yield


def test_bc_fits_the_demo_and_acts_like_the_expert(tmp_path):
    run = tmp_path / "bc"
    summary = train(load_config(TrainConfig, None, [*TINY, f"log.run_dir={run}", "bc.loss=mse",
                                                    "total_steps=25600"]))  # 200 updates of 8 × 16
    hist = load_checkpoint(run / "checkpoints" / "last.pt")["history"]
    assert summary["updates"] == 200 and hist[-1]["train_loss"] < 0.2 * hist[0]["train_loss"], hist
    import h5py

    from hpd_rearrange.envs.gym_env import observation_space

    policy = load_acting_policy(run / "checkpoints" / "last.pt", observation_space("state", 128), task="pick")
    from hpd_rearrange.train.demo_data import Trajectory, relabel_grasp

    with h5py.File(SAMPLE / "chunk_00000.h5") as f:
        obs = {k: f[f"traj_0/obs/{k}"][:] for k in f["traj_0/obs"]}
        actions = relabel_grasp(Trajectory(obs, f["traj_0/actions"][:], 0, "sample"), "hindsight").actions
    policy.reset()
    acted = np.stack([policy.act({k: v[t] for k, v in obs.items()}) for t in range(40)])
    err_trained = np.abs(acted - actions[:40]).mean()
    assert err_trained < 0.5 * np.abs(actions[:40]).mean(), err_trained


def test_bc_resume_is_exact_and_bad_demos_are_clear_errors(tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    train(load_config(TrainConfig, None, [*TINY, f"log.run_dir={full}", "total_steps=2560"]))
    train(load_config(TrainConfig, None, [*TINY, f"log.run_dir={part}", "total_steps=1280"]))
    ckpt = part / "checkpoints" / "last.pt"
    cfg = load_config(TrainConfig, None, [f"log.run_dir={part}", "total_steps=2560"],
                      base=load_checkpoint(ckpt)["config"])
    train(cfg, resume=str(ckpt))
    a, b = load_checkpoint(full / "checkpoints" / "last.pt"), load_checkpoint(ckpt)
    assert a["update"] == b["update"] == 20
    for k, v in a["model"].items():
        torch.testing.assert_close(v, b["model"][k], msg=k)
    with pytest.raises(ValueError, match="no demo chunks"):
        train(load_config(TrainConfig, None, [*TINY, f"log.run_dir={tmp_path / 'x'}", f"bc.demos=[{tmp_path}]"]))
    with pytest.raises(ValueError, match="observation 'waypoint' is missing"):
        train(load_config(TrainConfig, None, [*TINY, f"log.run_dir={tmp_path / 'y'}", "env.waypoint_obs=true"]))
    with pytest.raises(ValueError, match="bc.demos"):
        train(load_config(TrainConfig, None, ["algo=bc", f"log.run_dir={tmp_path / 'z'}"]))


def test_init_from_starts_ppo_from_a_bc_checkpoint(tmp_path):
    from hpd_rearrange.config import ConfigError

    bc = tmp_path / "bc"
    train(load_config(TrainConfig, None, [*TINY, f"log.run_dir={bc}", "total_steps=1280"]))
    bc_model = load_checkpoint(bc / "checkpoints" / "last.pt")["model"]
    from hpd_rearrange.train import make_trainer

    ppo = ["algo=ppo", "env_kind=toy", "env.obs_mode=state", "env.tasks={pick: 2}", "policy.hidden_size=32",
           "policy.num_layers=1", "policy.state_mlp=[64]", "ssd.enabled=false", "log.progress=false",
           "log.tensorboard=false", f"log.run_dir={tmp_path / 'ppo'}", f"init_from={bc / 'checkpoints' / 'last.pt'}"]
    trainer = make_trainer(load_config(TrainConfig, None, ppo))
    for k, v in trainer.policy.state_dict().items():
        torch.testing.assert_close(v, bc_model[k], msg=k)
    trainer.env.close()
    with pytest.raises(Exception, match="architecture"):
        make_trainer(load_config(TrainConfig, None, [*ppo, "policy.hidden_size=16"]))
    with pytest.raises(ConfigError, match="init_from and finetune"):
        load_config(TrainConfig, None, [*ppo, "finetune.method=rl", "finetune.prior=x.pt"])


def test_bc_loss_dimension_weights():
    from hpd_rearrange.algos.bc import bc_loss
    from hpd_rearrange.envs.gym_env import observation_space
    from hpd_rearrange.policy import PolicyConfig, RecurrentActorCritic
    from hpd_rearrange.train.demo_data import DemoWindows, load_demos

    space = observation_space("state", 128)
    policy = RecurrentActorCritic(PolicyConfig(hidden_size=16, num_layers=1, state_mlp=[16]), space, 10, 5)
    w = DemoWindows(load_demos([SAMPLE], space, 10), 8, full_episodes=True).sample(2)
    assert w.actions.shape[0] == 177 and bool(w.episode_starts[0].all()) and not bool(w.episode_starts[1:].any())
    for loss in ("nll", "mse"):
        base = bc_loss(policy, w, loss)
        torch.testing.assert_close(bc_loss(policy, w, loss, [1.0] * 10), base)
        assert float(bc_loss(policy, w, loss, [0.0] * 10).detach()) == 0.0
        grasp_only = bc_loss(policy, w, loss, [0.0] * 9 + [1.0])
        rest = bc_loss(policy, w, loss, [1.0] * 9 + [0.0])
        torch.testing.assert_close(grasp_only + rest, base)
    with pytest.raises(ValueError, match="dim_weights"):
        bc_loss(policy, w, "mse", [1.0] * 3)


def _grasp_trajectory():
    """Eight steps: the gripper closes in on the target (0.30 → 0.05 m), the expert grasps on step 4
    and holds; a handle-like second grasp far from the target's start at steps 6-7 after a release."""
    dist = np.array([0.30, 0.20, 0.14, 0.10, 0.05, 0.05, 0.40, 0.40, 0.40])
    held = np.array([0, 0, 0, 0, 0, 1, 0, 0, 1], np.float32)  # after step t: held[t + 1]
    obs = {"is_holding": held[:, None], "obj_start": np.concatenate([np.zeros((9, 3)), dist[:, None],
                                                                     np.zeros((9, 2))], 1).astype(np.float32)}
    actions = np.zeros((8, 10), np.float32)
    actions[4, 9], actions[5, 9], actions[7, 9] = 1.0, -1.0, 1.0
    from hpd_rearrange.train.demo_data import Trajectory

    return Trajectory(obs, actions, 2, "synthetic")


def test_grasp_labels_latch_the_held_state_and_widen_the_grasp_in_hindsight():
    from hpd_rearrange.train.demo_data import relabel_grasp

    traj = _grasp_trajectory()
    assert relabel_grasp(traj, "expert") is traj
    latched = relabel_grasp(traj, "latched").actions[:, 9]
    np.testing.assert_array_equal(latched, [-1, -1, -1, -1, 1, -1, -1, 1])
    hind = relabel_grasp(traj, "hindsight", radius=0.12).actions[:, 9]
    # steps 3 (0.10 m) and 4 lie within 0.12 m before the grasp; step 2 (0.14 m) does not; the
    # second grasp happens 0.40 m from the target's start, so only its latched label counts
    np.testing.assert_array_equal(hind, [-1, -1, -1, 1, 1, -1, -1, 1])
    # the default radius (0.25 m) takes steps 1 (0.20 m) and 2 as well, never step 0 (0.30 m)
    np.testing.assert_array_equal(relabel_grasp(traj, "hindsight").actions[:, 9], [-1, 1, 1, 1, 1, -1, -1, 1])
    np.testing.assert_array_equal(relabel_grasp(traj, "hindsight").actions[:, :9], traj.actions[:, :9])
    with pytest.raises(ValueError, match="bc.grasp_labels"):
        relabel_grasp(traj, "sticky")


def test_max_demos_per_folder_keeps_the_first_in_recording_order(tmp_path):
    import shutil

    from hpd_rearrange.envs.gym_env import observation_space
    from hpd_rearrange.train.demo_data import load_demos

    for c in (0, 1):
        for ext in ("h5", "json"):
            shutil.copy(SAMPLE / f"chunk_00000.{ext}", tmp_path / f"chunk_0000{c}.{ext}")
    space = observation_space("state", 128)
    both = load_demos([tmp_path], space, 10)
    first = load_demos([tmp_path], space, 10, max_per_folder=1)
    assert len(both) == 2 and len(first) == 1 and first[0].source == both[0].source
    assert "chunk_00000" in first[0].source
