"""Oracle demonstrations: ManiSkill's trajectory format, replay from the recorded start state,
resumable chunks, stats. The shipped sample (tests/data/demos_pick: one pick demo, recorded with
`python -m hpd_rearrange.oracle demos --task pick --num 2 --chunk 2`) keeps the replay test fast."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
import pytest

from hpd_rearrange.oracle.__main__ import main as oracle_main
from hpd_rearrange.oracle.demos import STAGE_FLAGS, DemoConfig, existing_chunks, summarize

SAMPLE = Path(__file__).parent / "data" / "demos_pick"


def test_sample_is_in_maniskill_trajectory_format():
    meta = json.loads((SAMPLE / "chunk_00000.json").read_text())
    assert meta["env_info"]["env_id"] == "HPDPickBatched-v0" and meta["source_type"] == "motionplanning"
    ep = meta["episodes"][0]
    assert set(ep) >= {"episode_id", "reset_kwargs", "control_mode", "elapsed_steps", "success"}
    with h5py.File(SAMPLE / "chunk_00000.h5") as f:
        g = f[f"traj_{ep['episode_id']}"]
        t = ep["elapsed_steps"]
        assert g["actions"].shape == (t, 10) and g["obs/joint"].shape == (t + 1, 7)
        assert g["success"][-1] and not g["success"][0] and g["terminated"][-1]
        assert g["stage_flags"].shape == (t, len(STAGE_FLAGS)) and g["relevance"].shape == (t, 4)
        assert g["stage_flags"][-1, STAGE_FLAGS.index("picked")]  # a pick demo ends holding the object
        assert "env_states" in g


def test_replaying_the_actions_from_the_start_state_reaches_the_recorded_success():
    import hpd_rearrange.envs  # noqa: F401  (registers the env ids named in the JSON)
    from hpd_rearrange.envs.gym_env import HPDGymEnv

    meta = json.loads((SAMPLE / "chunk_00000.json").read_text())
    ep = meta["episodes"][0]
    env = HPDGymEnv(gym.make(meta["env_info"]["env_id"], **meta["env_info"]["env_kwargs"]).unwrapped)
    with h5py.File(SAMPLE / "chunk_00000.h5") as f:
        g = f[f"traj_{ep['episode_id']}"]
        actions, recorded_obs = g["actions"][:], g["obs/joint"][:]
        success = g["success"][:]
    obs, _ = env.reset(**ep["reset_kwargs"])
    np.testing.assert_allclose(obs["joint"], recorded_obs[0], atol=1e-5)
    for t, a in enumerate(actions):
        obs, _, term, trunc, info = env.step(a)
        assert bool(info["success"]) == bool(success[t]), t
    assert bool(info["success"]) and term
    np.testing.assert_allclose(obs["joint"], recorded_obs[-1], atol=1e-3)
    env.close()


def test_demos_resume_after_the_last_complete_chunk_and_refuse_other_settings(tmp_path, capsys):
    out = tmp_path / "demos"
    out.mkdir()
    for name in ("chunk_00000.h5", "chunk_00000.json"):
        shutil.copy(SAMPLE / name, out / name)
    (out / ".chunk_00001.tmp.h5").write_bytes(b"partial")  # a chunk in progress when a run stopped
    before = (out / "chunk_00000.h5").stat().st_mtime_ns
    # The sample's chunk (2 attempts, 1 demo) counts; asking for 1 demo records nothing new.
    assert oracle_main(["demos", "--task", "pick", "--num", "1", "--chunk", "2", "--out", str(out),
                        "--no-progress"]) == 0
    assert (out / "chunk_00000.h5").stat().st_mtime_ns == before and not (out / ".chunk_00001.tmp.h5").exists()
    assert not (out / "chunk_00001.h5").exists()
    meta = json.loads((out / "meta.json").read_text())
    assert meta["demos"] == 1 and meta["attempts"] == 2 and meta["complete"]
    with pytest.raises(ValueError, match="task: 'pick' there, 'place' asked"):
        existing_chunks(out, DemoConfig(task="place", chunk=2, out=str(out)))
    capsys.readouterr()
    assert oracle_main(["demos", "--task", "place", "--num", "1", "--chunk", "2", "--out", str(out)]) == 2
    assert capsys.readouterr().err.startswith("error:")
    s = summarize(out)
    assert s["expert_success"] == 0.5 and s["files"] == ["chunk_00000.h5"]
    assert oracle_main(["stats", str(out)]) == 0
    assert oracle_main(["stats", str(tmp_path)]) == 2


def test_demos_record_new_chunks_until_enough_successes(tmp_path):
    """One chunk per attempt (--chunk 1) until two are kept. Which attempts the expert misses differs
    between CPUs (episode 0 is a miss on the Xeon machines here, a success on an AMD EPYC), so the
    counts are checked against the chunks' own attempt records rather than fixed."""
    out = tmp_path / "new"
    args = ["demos", "--task", "pick", "--num", "2", "--chunk", "1", "--out", str(out), "--no-progress"]
    assert oracle_main(args) == 0
    meta = json.loads((out / "meta.json").read_text())
    n = meta["attempts"]
    assert meta["demos"] == 2 and n >= 2 and meta["files"] == [f"chunk_{k:05d}.h5" for k in range(n)]
    records = [json.loads((out / f"chunk_{k:05d}.json").read_text())["hpd_rearrange"]["attempts"] for k in range(n)]
    assert [len(r) for r in records] == [1] * n and [r[0]["attempt"] for r in records] == list(range(n))
    kept = [r[0]["kept"] for r in records]
    assert sum(kept) == 2 and kept[-1]  # it stops at the second kept demo
    assert all(r[0]["kept"] == r[0]["success"] for r in records) and meta["expert_success"] == pytest.approx(2 / n)
    for k in range(n):  # only kept attempts leave a trajectory
        with h5py.File(out / f"chunk_{k:05d}.h5") as f:
            assert len([g for g in f if g.startswith("traj_")]) == int(kept[k])
    assert not list(out.glob(".chunk_*"))
    # the same attempt recorded again on this machine gives the same actions (a missing chunk is redone)
    last = out / f"chunk_{n - 1:05d}.h5"
    with h5py.File(last) as f:
        first_actions = f["traj_0/actions"][:]
    last.unlink()
    last.with_suffix(".json").unlink()
    assert oracle_main(args) == 0
    with h5py.File(last) as f:
        np.testing.assert_array_equal(f["traj_0/actions"][:], first_actions)
    assert json.loads((out / "meta.json").read_text())["attempts"] == n


def test_expert_takeover_records_which_steps_are_the_experts(tmp_path):
    """DAgger-style data: a (barely trained) BC learner acts first, the expert finishes from there;
    `expert_steps` marks the expert's actions and cloning masks the learner's."""
    from hpd_rearrange.config import load_config
    from hpd_rearrange.envs.gym_env import observation_space
    from hpd_rearrange.oracle.demos import record_chunk
    from hpd_rearrange.train import TrainConfig, train
    from hpd_rearrange.train.demo_data import DemoWindows, load_demos

    run = tmp_path / "bc"
    train(load_config(TrainConfig, None, ["algo=bc", f"bc.demos=[{SAMPLE}]", "bc.seq_len=16", "bc.batch_sequences=4",
                                          "bc.val_fraction=0.0", "policy.hidden_size=16", "policy.num_layers=1",
                                          "policy.state_mlp=[16]", "log.progress=false", "log.tensorboard=false",
                                          "total_steps=640", f"log.run_dir={run}"]))
    with pytest.raises(ValueError, match="--learner: .*no such checkpoint"):
        DemoConfig(task="pick", learner=str(tmp_path / "missing.pt"))
    out = tmp_path / "takeover"
    out.mkdir()
    cfg = DemoConfig(task="pick", chunk=1, out=str(out), learner=str(run / "checkpoints" / "last.pt"), takeover_max=4)
    record_chunk(cfg, 1)  # attempt 1: the sample demo's start state, which the expert solves
    attempt = json.loads((out / "chunk_00001.json").read_text())["hpd_rearrange"]["attempts"][0]
    k = attempt["takeover"]
    assert 0 <= k <= 4 and attempt["success"] and attempt["kept"], attempt
    with h5py.File(out / "chunk_00001.h5") as f:
        steps = f["traj_0/expert_steps"][:]
    assert steps.dtype == bool and not steps[:k].any() and steps[k:].all()
    # the same settings resume; another learner is refused
    assert existing_chunks(out, cfg).keys() == {1}
    with pytest.raises(ValueError, match="learner"):
        existing_chunks(out, DemoConfig(task="pick", chunk=1, out=str(out)))
    (traj,) = load_demos([out], observation_space("state", 128), 10)
    np.testing.assert_array_equal(traj.labelled, steps.astype(np.float32))
    w = DemoWindows([traj], seq_len=8).window(np.array([[0, 0]]))
    np.testing.assert_array_equal(w.mask[:, 0].numpy(), steps[:8].astype(np.float32))


def test_render_replays_state_demos_as_depth_demos_and_resumes(tmp_path, capsys):
    from hpd_rearrange.contract import ACTION_DIM
    from hpd_rearrange.envs.gym_env import observation_space
    from hpd_rearrange.train.demo_data import load_demos

    out = tmp_path / "depth"
    assert oracle_main(["render", str(SAMPLE), "--obs-mode", "depth", "--out", str(out), "--no-progress"]) == 0
    meta = json.loads(capsys.readouterr().out)
    assert meta["obs_mode"] == "depth" and meta["demos"] == 1 and meta["diverged"] == 0
    assert meta["max_state_error"] <= 1e-4
    src_meta = json.loads((SAMPLE / "chunk_00000.json").read_text())
    new_meta = json.loads((out / "chunk_00000.json").read_text())
    assert new_meta["env_info"]["env_kwargs"]["obs_mode"] == "depth"
    attempts = new_meta["hpd_rearrange"]["attempts"]
    assert [{k: v for k, v in a.items() if k != "kept"} for a in attempts] == src_meta["hpd_rearrange"]["attempts"]
    assert [a.get("kept", a["success"]) for a in attempts] == [False, True]
    (src_ep,), (new_ep,) = src_meta["episodes"], new_meta["episodes"]
    with h5py.File(SAMPLE / "chunk_00000.h5") as f, h5py.File(out / "chunk_00000.h5") as g:
        a, b = f[f"traj_{src_ep['episode_id']}"], g[f"traj_{new_ep['episode_id']}"]
        t = src_ep["elapsed_steps"]
        assert b["obs/head_depth"].shape == (t + 1, 1, 128, 128) and b["obs/arm_depth"].shape == (t + 1, 1, 128, 128)
        assert float(np.asarray(b["obs/head_depth"]).std()) > 0.01  # real images, not a constant
        np.testing.assert_array_equal(a["actions"][:], b["actions"][:])
        np.testing.assert_allclose(a["obs/joint"][:], b["obs/joint"][:], atol=1e-4)
        for d in ("stage_flags", "relevance"):
            np.testing.assert_array_equal(a[d][:], b[d][:])
    # the depth policy's loader reads the rendered folder
    (traj,) = load_demos([out], observation_space("depth", 128), ACTION_DIM)
    assert traj.obs["head_depth"].shape == (t + 1, 1, 128, 128)
    # a second run renders nothing new; other modes or sources are refused
    before = (out / "chunk_00000.h5").stat().st_mtime_ns
    assert oracle_main(["render", str(SAMPLE), "--obs-mode", "depth", "--out", str(out), "--no-progress"]) == 0
    assert (out / "chunk_00000.h5").stat().st_mtime_ns == before
    capsys.readouterr()
    assert oracle_main(["render", str(SAMPLE), "--obs-mode", "state", "--out", str(tmp_path / "s")]) == 2
    assert "already recorded in obs_mode 'state'" in capsys.readouterr().err
    other = tmp_path / "other"
    shutil.copytree(SAMPLE, other)
    assert oracle_main(["render", str(other), "--obs-mode", "depth", "--out", str(out)]) == 2
    assert "rendered from" in capsys.readouterr().err
