"""The throughput benchmark runs and writes its table and JSON; timings are never asserted.

Also: the fast paths it measures (simplified meshes, CPU controllers, depth read) match the
generic ones.

The run below is one row (`ours`, which also times the raw floor) at a few steps, so the test stays
short; the summary and the table are checked on synthetic rows covering every configuration.
"""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from hpd_rearrange.bench import GOALS, _summarise, format_table


@pytest.mark.sim
@pytest.mark.render
@pytest.mark.slow
def test_bench_runs_and_writes_its_fields(tmp_path):
    out = tmp_path / "bench"
    proc = subprocess.run([sys.executable, "-m", "hpd_rearrange.bench", "--steps", "6", "--out", str(out), "--only", "ours"],
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads((out / "bench.json").read_text())
    assert {"machine", "rows", "goals", "steps", "load_average_before", "load_average_after", "wall_seconds"} <= set(result)
    assert {"cpu", "cores", "mani_skill", "sapien"} <= set(result["machine"])
    rows = {r["row"]: r for r in result["rows"]}
    assert set(rows) == {"floor", "ours"}
    for r in rows.values():
        assert {"steps", "seconds", "steps_per_s", "ms_per_step", "cpu_ms_per_step", "x_stock", "x_floor_time",
                "peak_rss_mb"} <= set(r)
        assert r["steps"] == 6 and r["steps_per_s"] > 0 and r["peak_rss_mb"] > 0
    assert rows["floor"]["x_floor_time"] == pytest.approx(1.0)
    assert {"physics", "render_wait", "render_submit", "python"} <= set(rows["ours"]["profile_ms_per_step"])
    assert set(result["goals"]) == {"time_vs_floor"}
    assert "| ours |" in (out / "bench.md").read_text()


def _row(name, steps_per_s, **extra):
    return {"row": name, "steps": 100, "seconds": 100 / steps_per_s, "peak_rss_mb": 900.0, **extra}


def test_summary_and_table_cover_every_goal():
    rows = [_row("stock", 20.0), _row("floor", 400.0), _row("ours", 200.0, resets=1,
                                                             profile_ms_per_step={"physics": 0.5, "python": 3.0}),
            _row("ours-state", 300.0), _row("vec-state-1w", 100.0, slot_tasks=["main", "place"],
                                             balance_costs_ms=[1.5, 4.0], worker_slots=[[0, 1]]),
            _row("vec-state-2w", 190.0, worker_slots=[[0], [1]]), _row("vec-state-2w-balanced", 150.0, worker_slots=[[0], [1]]),
            _row("vec-depth-1w", 80.0), _row("vec-depth-2w", 120.0),
            {"row": "fidelity", "frames": 4, "tolerance_m": 0.02, "agree_fraction": 0.99, "max_qpos_gap": 0.0,
             "head": {"agree_fraction": 1.0, "robot_silhouette_changed": 0.0, "robot_agree_fraction": 1.0},
             "arm": {"agree_fraction": 0.98, "robot_silhouette_changed": 0.01, "robot_agree_fraction": 0.9}}]
    goals = _summarise(rows)
    assert goals["speedup_vs_stock"]["value"] == pytest.approx(10.0) and goals["speedup_vs_stock"]["met"]
    assert goals["time_vs_floor"]["value"] == pytest.approx(2.0) and not goals["time_vs_floor"]["met"]
    assert goals["vec_state_2w_vs_1w"]["met"] and not goals["vec_depth_2w_vs_1w"]["met"]
    assert goals["vec_state_2w_balanced_vs_1w"]["value"] == pytest.approx(1.5) and not goals["vec_state_2w_balanced_vs_1w"]["met"]
    assert "vec_depth_2w_balanced_vs_1w" not in goals  # no such row
    assert goals["fidelity_fraction"]["target"] == GOALS["fidelity_fraction"] and goals["fidelity_fraction"]["met"]
    table = format_table(rows, goals)
    assert "| ours | 100 | 1 | 200.0 | 5.00 | – | 10.0 | 2.00 | 900 |" in table
    assert "| vec-state-2w | 100 | 0 | 190.0 |" in table
    assert "vec-state: slot ms per step in the 1-worker warm-up (main 1.50, place 4.00); worker slots 2w [[0], [1]]" in table
    assert "Depth fidelity (4 frames" in table and "| time_vs_floor | 2.000 | ≤ 1.5 | NO |" in table
    # the map system: the env rows make its goal; the SAC-loop row only reports where the time goes
    sac = _row("mapmm-sac-task2_ssd", 9.0, updates_per_vector_step=8,
               part_share={"env_step": 0.1, "update": 0.9}, part_ms_per_vector_step={"env_step": 700.0, "update": 6300.0})
    more = [_row("mapmm-64envs", 1200.0), sac]
    goals = _summarise(more)
    assert set(goals) == {"mapmm_steps_per_s"} and goals["mapmm_steps_per_s"]["value"] == pytest.approx(1200.0)
    assert ("mapmm-sac-task2_ssd: share of a training iteration (one vector step, 8 updates): env_step 10.0% (700 ms), "
            "update 90.0% (6300 ms)") in format_table(more, goals)


def test_the_sac_loop_row_times_every_part_of_the_training_iteration():
    from hpd_rearrange.bench_learner import SAC_PARTS, run_mapmm_sac

    small = ("mapmm.tasks={main: 2, open: 1}", "ssd.subskills=[open]", "sac.hidden=[16]", "sac.map_channels=[2, 2, 2]",
             "sac.map_features=8", "sac.batch_size=16", "sac.buffer_size=100")
    r = run_mapmm_sac(2, overrides=small)
    assert r["row"] == "mapmm-sac-task2_ssd" and r["steps"] == 2 * 3 and r["updates_per_vector_step"] == 8
    assert set(r["part_share"]) == set(SAC_PARTS) and sum(r["part_share"].values()) == pytest.approx(1.0)
    assert all(v > 0 for v in r["part_ms_per_vector_step"].values())
    assert 2 * sum(r["part_ms_per_vector_step"].values()) == pytest.approx(1000.0 * r["seconds"])


# ----------------------------------------------------------------------------------------------
# The fast paths the benchmark measures give what the generic ManiSkill paths give.


def test_simplified_render_meshes_are_generated_within_budget(tmp_path, monkeypatch):
    import trimesh

    from hpd_rearrange.envs.render_assets import fetch_render_urdf

    monkeypatch.setenv("HPD_RENDER_CACHE", str(tmp_path))
    urdf = Path(fetch_render_urdf("decimated", 200))
    assert urdf.exists() and urdf.with_suffix(".srdf").exists()  # the self-collision filter travels along
    assert fetch_render_urdf("decimated", 200) == str(urdf)  # cached: the second call generates nothing
    root = ET.parse(urdf).getroot()
    visuals = [m.get("filename") for m in root.iter("mesh") if m.get("filename").startswith("meshes/")]
    collisions = [m.get("filename") for m in root.findall(".//collision/geometry/mesh")]
    assert visuals and collisions
    faces = [len(trimesh.load(urdf.parent / name, force="mesh", process=False).faces) for name in visuals]
    # The budget is a target: a mesh whose decimation stalls may end a little above it.
    assert max(faces) <= 3 * 200 and sum(faces) < 128_000 / 15  # Fetch's full visual meshes: ~128k faces
    for name in collisions:  # physics keeps ManiSkill's own collision meshes
        assert Path(name).is_absolute() and Path(name).exists()
    assert not list(tmp_path.glob("*.tmp*"))  # the temporary folder was renamed into place


@pytest.mark.sim
def test_cpu_controller_fast_path_sets_maniskill_drive_targets():
    import torch

    from hpd_rearrange.envs import make_env
    from hpd_rearrange.envs.robot import Fetch

    env = make_env("main", episodes="easy", obs_mode="state")
    env.reset(seed=0)
    agent = env.unwrapped.agent
    assert agent._cpu_controls() is not None
    joints = agent.robot._objs[0].get_active_joints()

    def targets():
        return np.array([[j.drive_target[0], j.drive_velocity_target[0]] for j in joints])

    rng = np.random.default_rng(0)
    for _ in range(10):
        env.step(rng.uniform(-1, 1, 10).astype(np.float32))
        a = torch.from_numpy(rng.uniform(-1.2, 1.2, (1, 10)).astype(np.float32))
        agent.set_action(a)
        fast = targets()
        Fetch.set_action(agent, a)  # ManiSkill's controllers
        assert np.array_equal(fast, targets())
    env.close()


@pytest.mark.sim
@pytest.mark.render
def test_depth_fast_path_equals_maniskill_sensor_path():
    import torch

    from hpd_rearrange.envs import make_env
    from hpd_rearrange.envs.robot import CAMERA_FAR, CAMERA_NEAR

    env = make_env("main", episodes="easy", obs_mode="depth")
    u = env.unwrapped

    def assert_generic_path_agrees(obs):
        images = u._get_obs_sensor_data()  # ManiSkill's generic sensor path on the same state
        for key, cam in (("head_depth", "fetch_head"), ("arm_depth", "fetch_hand")):
            d = images[cam]["depth"].float() / 1000.0
            d = torch.where(d <= 0, torch.full_like(d, CAMERA_FAR), d).clamp(CAMERA_NEAR, CAMERA_FAR)
            assert np.array_equal(obs[key], d.permute(0, 3, 1, 2)[0].numpy())

    obs, _ = env.reset(seed=0)
    assert_generic_path_agrees(obs)  # the first observation (rendered during the reset)
    obs, _ = env.reset(options={"episode_index": 3})  # a pooled reset into another apartment
    assert_generic_path_agrees(obs)
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs, *_ = env.step(rng.uniform(-1, 1, 10).astype(np.float32))
    assert_generic_path_agrees(obs)
    env.close()


@pytest.mark.sim
@pytest.mark.render
def test_depth_only_shader_matches_the_minimal_shader():
    from hpd_rearrange.envs import make_env

    frames = []
    for shader in ("depth", "minimal"):
        env = make_env("main", episodes="easy", obs_mode="depth", camera_shader=shader)
        env.reset(seed=3)
        rng = np.random.default_rng(3)
        for _ in range(4):
            obs, *_ = env.step(rng.uniform(-1, 1, 10).astype(np.float32))
        frames.append(np.stack([obs["head_depth"], obs["arm_depth"]]))
        env.close()
    assert np.array_equal(frames[0], frames[1])
