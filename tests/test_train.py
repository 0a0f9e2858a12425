"""`python -m hpd_rearrange.train` on the toy envs: artifacts, exact resume, architecture
checks, fine-tuning from a prior checkpoint, and the shipped configs."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest
import torch

from hpd_rearrange.config import load_config
from hpd_rearrange.train import TrainConfig, train
from hpd_rearrange.train.__main__ import main, resolve_config
from hpd_rearrange.train.checkpoint import CheckpointError, load_checkpoint
from tests.toy_envs import one_thread

CONFIGS = Path(__file__).resolve().parents[1] / "configs"

TINY = ["env_kind=toy", "policy.hidden_size=16", "policy.num_layers=1", "policy.state_mlp=[16]",
        "ppo.rollout_steps=8", "env.tasks={main: 2, pick: 1, open: 1}", "log.progress=false",
        "log.tensorboard=false", "env.waypoint_obs=false"]  # the CLI's default.yaml observes the waypoint


@pytest.fixture(autouse=True)
def _one_thread():
    with one_thread():
        yield


def tiny(run_dir, *extra) -> TrainConfig:
    return load_config(TrainConfig, None, [*TINY, f"log.run_dir={run_dir}", *extra])


def assert_same_run(a, b, where: str = "checkpoint") -> None:
    """Two checkpoints hold the same run state: every tensor (bit for bit), number, string and
    key equal — model, learner, RNGs, env state, rollout carry, logs — except the run folder and
    the measured speeds."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), (where, set(a) ^ set(b))
        for k in a:
            if k not in ("run_dir", "steps_per_s"):
                assert_same_run(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list | tuple):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_run(x, y, f"{where}[{i}]")
    else:
        assert a == b, (where, a, b)


def test_cli_run_writes_checkpoint_logs_and_success_curves(tmp_path, capsys):
    run = tmp_path / "run"
    rc = main([*TINY, "log.tensorboard=true", f"log.run_dir={run}", "total_steps=96"])
    assert rc == 0
    printed = capsys.readouterr().out
    summary = json.loads((run / "summary.json").read_text())
    assert json.loads(printed[printed.index("{"):])["steps"] == summary["steps"]
    assert summary["steps"] == 96 and summary["updates"] == 3  # 8 steps × 4 envs per update
    assert set(summary["success"]) == {"main", "pick", "open"}
    assert list((run / "tb").glob("events.out.tfevents.*"))
    assert (run / "success_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    history = json.loads((run / "history.json").read_text())
    assert [h["step"] for h in history] == [32, 64, 96]
    ckpt = load_checkpoint(run / "checkpoints" / "last.pt")
    assert {"model", "learner", "rank_states", "config", "architecture", "step"} <= set(ckpt)
    assert ckpt["step"] == 96 and ckpt["config"]["log"]["run_dir"] == str(run)
    assert {"optimizer", "scheduler", "generator"} <= set(ckpt["learner"])
    assert {"torch", "numpy", "python"} <= set(ckpt["rank_states"][0]["rng"])


def test_resume_reproduces_the_next_update(tmp_path):
    a = tmp_path / "a"
    train(tiny(a, "total_steps=96", "log.checkpoint_every=1", "log.keep_all_checkpoints=true"))
    b = tmp_path / "b"
    rc = main(["--resume", str(a / "checkpoints" / "update_000002.pt"), f"log.run_dir={b}"])
    assert rc == 0
    full = load_checkpoint(a / "checkpoints" / "update_000003.pt")
    resumed = load_checkpoint(b / "checkpoints" / "last.pt")
    assert resumed["update"] == 3 and resumed["step"] == full["step"]
    assert_same_run(full, resumed)  # weights, optimiser, RNGs, env state, rollout carry, logs: all of it
    for name, tensor in full["model"].items():
        assert torch.equal(tensor, resumed["model"][name]), name
    for pid, state in full["learner"]["optimizer"]["state"].items():
        assert torch.equal(state["exp_avg"], resumed["learner"]["optimizer"]["state"][pid]["exp_avg"])
    assert [h["success"] for h in full["logger"]["history"]] == [h["success"] for h in resumed["logger"]["history"]]
    # ... and the update after the checkpoint really changed the weights.
    before = load_checkpoint(a / "checkpoints" / "update_000002.pt")["model"]
    assert any(not torch.equal(before[k], full["model"][k]) for k in before)


def test_the_trainer_decays_the_learning_rate_over_the_run(tmp_path):
    """Each update's checkpoint holds the rate of the configured linear decay ppo.lr → ppo.lr_final
    over the run's updates (total_steps / (rollout_steps × envs)), computed here from the config."""
    run = tmp_path / "run"
    cfg = tiny(run, "total_steps=96", "ppo.lr=1e-3", "ppo.lr_final=1e-4", "log.checkpoint_every=1",
               "log.keep_all_checkpoints=true")
    summary = train(cfg)
    total = math.ceil(cfg.total_steps / (cfg.ppo.rollout_steps * sum(cfg.env.tasks.values())))
    assert summary["updates"] == total > 1
    lrs = [load_checkpoint(run / "checkpoints" / f"update_{u:06d}.pt")["learner"]["optimizer"]["param_groups"][0]["lr"]
           for u in range(1, total + 1)]
    expected = [cfg.ppo.lr + (cfg.ppo.lr_final - cfg.ppo.lr) * u / total for u in range(1, total + 1)]
    assert lrs == pytest.approx(expected, rel=1e-9)


def test_loading_a_checkpoint_of_another_architecture_is_a_clear_error(tmp_path):
    a = tmp_path / "a"
    train(tiny(a, "total_steps=32"))
    ckpt = a / "checkpoints" / "last.pt"
    with pytest.raises(CheckpointError, match=r"last\.pt: checkpoint of another architecture.*policy\.hidden_size: "
                                              r"checkpoint has 16, this run has 32"):
        train(load_config(TrainConfig, None, ["policy.hidden_size=32"], base=load_checkpoint(ckpt)["config"]),
              resume=str(ckpt))
    with pytest.raises(CheckpointError, match="policy.num_layers"):
        train(tiny(tmp_path / "b", "policy.num_layers=2", "finetune.method=spd", f"finetune.prior={ckpt}"))
    with pytest.raises(CheckpointError, match="checkpoint not found"):
        train(tiny(tmp_path / "c", "finetune.method=rl", f"finetune.prior={tmp_path / 'missing.pt'}"))
    assert main(["--resume", str(tmp_path / "missing.pt")]) == 2


@pytest.mark.parametrize("method", ["spd", "rl", "rl_kl"])
def test_finetuning_starts_from_the_prior(tmp_path, method):
    prior = tmp_path / "prior"
    train(tiny(prior, "total_steps=32"))
    prior_model = load_checkpoint(prior / "checkpoints" / "last.pt")["model"]
    run = tmp_path / method
    # lr 0: the weights after one update are those the run started from.
    summary = train(tiny(run, "total_steps=32", "env.difficulty=hard", f"finetune.method={method}",
                         f"finetune.prior={prior / 'checkpoints' / 'last.pt'}", "ppo.lr=0.0"))
    assert summary["steps"] == 32
    ckpt = load_checkpoint(run / "checkpoints" / "last.pt")
    for name, tensor in prior_model.items():
        assert torch.equal(tensor, ckpt["prior_model"][name])  # the prior is frozen, statistics included
        if ".state_norm." in name:  # observation statistics keep running on the new task's data
            if name.endswith(".count"):
                assert float(ckpt["model"][name]) > float(tensor)
            continue
        same = torch.equal(tensor, ckpt["model"][name])
        assert same != (method == "spd" and name.startswith("value_head.")), name  # SPD's value function is new


def test_shipped_configs_load_and_never_train_on_evaluation_splits():
    names = sorted(p.stem for p in CONFIGS.glob("*.yaml"))
    for required in ("ssd_easy", "spd_easy_to_hard", "ppo_end_to_end", "rl_finetune", "rl_kl_finetune", "paper_scale"):
        assert required in names
    for name in names:
        cfg = load_config(TrainConfig, resolve_config(name))
        assert cfg.env.episodes == "train", name  # (unused by env_kind mapmm: see below)
    cfg = {n: load_config(TrainConfig, resolve_config(n)) for n in names}
    assert cfg["ssd_easy"].env.difficulty == "easy" and cfg["ssd_easy"].ssd.enabled
    assert cfg["ssd_easy"].env.obs_mode == "depth" and cfg["ssd_easy"].policy.hidden_size == 512
    assert cfg["spd_easy_to_hard"].env.difficulty == "hard" and cfg["spd_easy_to_hard"].finetune.method == "spd"
    assert cfg["spd_easy_to_hard"].finetune.prior.startswith(cfg["ssd_easy"].log.run_dir)
    assert set(cfg["ppo_end_to_end"].env.tasks) == {"main"} and not cfg["ppo_end_to_end"].ssd.enabled
    assert cfg["rl_finetune"].finetune.method == "rl" and cfg["rl_kl_finetune"].finetune.method == "rl_kl"
    paper = cfg["paper_scale"]
    assert paper.policy.resnet == "resnet50" and paper.total_steps == 475_000_000
    assert (paper.ppo.lr, paper.ppo.lr_final, paper.ppo.lr_schedule) == (3e-4, 0.0, "linear")
    assert (paper.policy.hidden_size, paper.policy.num_layers) == (512, 2)
    # The map-based system's Table I configs: one SAC setting and budget for every method of a task
    # (Task 2's differs from Task 1's only in its update ratio), training episodes of another seed
    # family than the pinned evaluation sets'.
    from hpd_rearrange.mapmm.spec import EVAL_SEEDS

    mapmm = {n: c for n, c in cfg.items() if c.env_kind == "mapmm"}
    assert {"mapmm_task1_ssd", "mapmm_task1_n2m2", "mapmm_task1_e2e", "mapmm_task2_ssd", "mapmm_task2_n2m2",
            "mapmm_task2_e2e"} <= set(mapmm)
    for n, c in mapmm.items():
        assert c.mapmm.episode_seed not in EVAL_SEEDS.values(), n
        assert c.sac == mapmm[f"mapmm_{n.split('_')[1]}_ssd"].sac and c.total_steps == 1_000_000, n
        assert sum(c.mapmm.tasks.values()) == 64 and c.mapmm.main_task == n.split("_")[1], n
        assert c.ssd.enabled == n.endswith("_ssd") and (c.mapmm.action_mode == "joint") == n.endswith("_e2e"), n
    assert (mapmm["mapmm_task1_ssd"].sac.lr, mapmm["mapmm_task1_ssd"].sac.lr_final) == (1e-4, 1e-6)
    t1, t2 = mapmm["mapmm_task1_ssd"].sac, mapmm["mapmm_task2_ssd"].sac
    assert (t1.updates_per_step, t2.updates_per_step) == (4.0, 8.0)
    assert dataclasses.replace(t2, updates_per_step=t1.updates_per_step) == t1
    assert mapmm["mapmm_task1_ssd"].ssd.coef == 0.05 and mapmm["mapmm_task1_ssd"].sac.batch_size == 256
    # The no-argument run: SSD in state mode, a few minutes on a CPU.
    default = TrainConfig()
    assert default.ssd.enabled and default.env.obs_mode == "state" and default.env_kind == "maniskill"


def test_depth_mode_trains_with_the_resnet_encoder(tmp_path):
    run = tmp_path / "depth"
    summary = train(load_config(TrainConfig, None, [
        *TINY, f"log.run_dir={run}", "env.obs_mode=depth", "env.camera_size=32", "policy.resnet=resnet18",
        "policy.visual_dim=16", "policy.compressed_features=64", "ppo.rollout_steps=4", "total_steps=16"]))
    assert summary["steps"] == 16
    ckpt = load_checkpoint(run / "checkpoints" / "last.pt")
    assert ckpt["architecture"]["obs"]["image_keys"] == ["head_depth", "arm_depth"]
    assert ckpt["model"]["encoder.trunk.0.weight"].shape[1] == 2  # conv1 over the two stacked depth images


def test_the_default_env_kind_builds_the_simulator_vector_env(tmp_path, monkeypatch):
    """env_kind=maniskill (the default) calls hpd_rearrange.envs.make_vector_env(cfg.env)."""
    import hpd_rearrange.envs as envs
    from hpd_rearrange.toy_envs import ToyEnvConfig, make_toy_env

    calls = []

    def fake_make_vector_env(env_cfg):
        calls.append(env_cfg)
        return make_toy_env(env_cfg, ToyEnvConfig())

    monkeypatch.setattr(envs, "make_vector_env", fake_make_vector_env, raising=False)
    cfg = load_config(TrainConfig, None, [o for o in TINY if not o.startswith("env_kind")] +
                      [f"log.run_dir={tmp_path}", "total_steps=32", "env.seed=7"])
    assert cfg.env_kind == "maniskill"
    assert train(cfg)["steps"] == 32
    assert len(calls) == 1 and calls[0].tasks == {"main": 2, "pick": 1, "open": 1} and calls[0].seed == 7
