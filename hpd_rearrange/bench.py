"""`python -m hpd_rearrange.bench`: env throughput side by side, in one run, with depth fidelity.

Each configuration runs in its own child process (one process tree), one after the other, so that
its peak RSS is its own and a first-frame shader compilation (~3.5 s) never lands in a timing:

| row | what runs |
|---|---|
| stock | ManiSkill's stock Fetch (`robot_uids="fetch"`, its two 128×128 depth cameras, full visual meshes, ManiSkill's generic observation) in a small box room, `depth` obs mode |
| floor | the raw floor: on the scene of the `ours` env, 5 physics substeps + `update_render` + both cameras' `take_picture` / `get_picture` straight through SAPIEN, no Python of ours or ManiSkill's |
| ours | `HPDRearrange-v0`, `depth` mode, both cameras 128×128 (`make_env`) |
| ours-state | the same task in `state` mode (no cameras) |
| learner-env, -ours, -sb3 | the `make train` setting (configs/default.yaml: state mode with the waypoint, 8 instances, one process): the vector env alone; our recurrent PPO loop, with the env's share of its wall time; sb3-contrib's RecurrentPPO on the same env (`bench_learner.py`) |
| mapmm-<N>envs | the map-based system's batched kinematic vector env (`hpd_rearrange/mapmm`), Task 1 main rows, N = 64 and 256 envs in one process, one torch thread, random base commands, auto-resets included |
| mapmm-sac-task2_ssd | the map-based system's N²M²+SSD training on Task 2 (`configs/mapmm_task2_ssd.yaml`, 64 envs, 8 SAC updates per vector step), one torch thread: the share of its time in each part of the loop — actor sample, env step, replay add, replay sample, SAC update (`bench_learner.run_mapmm_sac`) |
| vec-<mode>-1w, -2w, -2w-balanced | the multi-task vector env (default task mix, 6 instances) with 1 worker process, with 2 (slots dealt round-robin), and with 2 whose slots are dealt by `balanced_slots` on the step times measured in the 1-worker warm-up; the three alternate in rounds in one process (`--only vec-state` / `vec-depth`) |

`ours` and `floor` share one process and alternate in rounds, so that a change of machine load
hits both alike. Actions are uniform random in [-1, 1] (grasp included) from a fixed seed; episodes
that end are reset, and the reset time is part of the throughput. Fidelity: the `ours` render path
and a reference env with Fetch's full visual meshes are stepped with the same actions; their depth
images are compared on the pixels where the reference sees scene geometry other than the robot,
and the change of the robot's own silhouette is reported. A PNG of both (and their difference) is
written beside the JSON.

CPU ms/step is the CPU time of the row's processes (all threads, lavapipe's included) per step:
less sensitive than wall time to other jobs on the machine, which the load averages before and
after the run (in the JSON and below the table) tell about.

The table (Markdown) is printed and written with the JSON to `--out` (default `runs/bench`). Ratios
are computed only within this run. Options: `--steps` (single-env steps per row; vector rows use
2·steps/5 vector steps of 6 instances, after as many untimed ones), `--only` (a subset of rows), `--out`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .io_utils import atomic_write_text

DEFAULT_STEPS = 300
VECTOR_STEP_FRACTION = 0.4  # vector rows: 0.4 · steps vector steps of 6 instances (the noisiest rows)
ROUNDS = 5  # ours/floor alternate in this many rounds
ROWS = ("stock", "ours", "ours-state", "vec-state", "vec-depth", "fidelity", "learner", "mapmm", "mapmm-sac")  # vec-<mode>, learner: three rows each
PHYSICS_SUBSTEPS = 5  # 100 Hz physics / 20 Hz control
FIDELITY_TOLERANCE = 0.02  # metres
GOALS = {"speedup_vs_stock": 7.0, "time_vs_floor": 1.5, "vec_2w_vs_1w": 1.7, "fidelity_fraction": 0.95,
         "learner_overhead_share": 0.30, "train_speed_vs_sb3": 1.5, "mapmm_steps_per_s": 1000.0}
AT_MOST = ("time_vs_floor", "learner_overhead_share")  # goals met at or below their target


def _peak_rss_mb(pid: int | None = None) -> float:
    if pid is None:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (all its threads)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def _actions(n: int, seed: int = 0, num_envs: int | None = None) -> np.ndarray:
    rng = np.random.default_rng(seed)
    shape = (n, 10) if num_envs is None else (n, num_envs, 10)
    return rng.uniform(-1.0, 1.0, shape).astype(np.float32)


# ----------------------------------------------------------------------------------------------
# stock: ManiSkill's Fetch in a small box room


def _register_stock_env():
    import sapien
    import torch
    from mani_skill.agents.robots.fetch.fetch import (
        FETCH_BASE_COLLISION_BIT,
        FETCH_WHEELS_COLLISION_BIT,
        Fetch,
    )
    from mani_skill.envs.sapien_env import BaseEnv
    from mani_skill.utils.registration import register_env

    env_id = "HPDBenchStockFetch-v0"
    from mani_skill.utils.registration import REGISTERED_ENVS

    if env_id in REGISTERED_ENVS:
        return env_id

    @register_env(env_id, max_episode_steps=None)
    class StockFetchRoom(BaseEnv):
        """A 5 m × 5 m room with four walls and a table; ManiSkill's Fetch and its own cameras."""

        SUPPORTED_ROBOTS = ["fetch"]
        agent: Fetch

        def __init__(self, *args, robot_uids="fetch", **kwargs):
            super().__init__(*args, robot_uids=robot_uids, **kwargs)

        def _load_agent(self, options):
            super()._load_agent(options, sapien.Pose())

        def _load_scene(self, options):
            mat = sapien.render.RenderMaterial(base_color=[0.6, 0.6, 0.6, 1.0])
            boxes = [((0, 0, -0.05), (2.5, 2.5, 0.05))]  # floor, then walls and a table
            boxes += [((2.5, 0, 1.25), (0.05, 2.5, 1.25)), ((-2.5, 0, 1.25), (0.05, 2.5, 1.25)),
                      ((0, 2.5, 1.25), (2.5, 0.05, 1.25)), ((0, -2.5, 1.25), (2.5, 0.05, 1.25)),
                      ((1.3, 0, 0.37), (0.4, 0.6, 0.37))]
            for k, (c, h) in enumerate(boxes):
                b = self.scene.create_actor_builder()
                b.add_box_collision(sapien.Pose(list(c)), half_size=list(h))
                b.add_box_visual(sapien.Pose(list(c)), half_size=list(h), material=mat)
                b.set_initial_pose(sapien.Pose())
                actor = b.build_static(f"box{k}")
                if k == 0:  # Fetch's base slides only on a floor that ignores its bits
                    for bit in (FETCH_WHEELS_COLLISION_BIT, FETCH_BASE_COLLISION_BIT):
                        actor.set_collision_group_bit(group=2, bit_idx=bit, bit=1)

        def _initialize_episode(self, env_idx, options):
            qpos = torch.as_tensor(self.agent.keyframes["rest"].qpos, dtype=torch.float32)
            self.agent.reset(qpos[None].expand(len(env_idx), -1))
            self.agent.robot.set_pose(sapien.Pose())

        def evaluate(self):
            return {}

        def compute_dense_reward(self, obs, action, info):
            return torch.zeros(self.num_envs, device=self.device)

        def compute_normalized_dense_reward(self, obs, action, info):
            return self.compute_dense_reward(obs, action, info)

    return env_id


def run_stock(steps: int) -> dict:
    import gymnasium as gym

    env = gym.make(_register_stock_env(), obs_mode="depth", sim_backend="physx_cpu", render_backend="cpu",
                   control_mode="pd_joint_delta_pos")
    env.reset(seed=0)
    dim = env.action_space.shape[0]
    acts = np.random.default_rng(0).uniform(-1, 1, (steps + 3, dim)).astype(np.float32)
    for a in acts[:3]:  # warm-up: shader compilation and first allocations
        env.step(a)
    t0, c0 = time.perf_counter(), time.process_time()
    for a in acts[3:]:
        env.step(a)
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    env.close()
    return {"row": "stock", "steps": steps, "seconds": dt, "cpu_seconds": cpu, "peak_rss_mb": _peak_rss_mb()}


# ----------------------------------------------------------------------------------------------
# ours and the raw floor


def _make_ours(obs_mode: str, **kwargs):
    from .envs import make_env

    env = make_env("main", episodes="easy", obs_mode=obs_mode, **kwargs)
    env.reset(seed=0)
    return env


def _step_ours(env, acts) -> int:
    resets = 0
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
            resets += 1
    return resets


def _raw_floor_loop(u, n: int) -> None:
    """Physics substeps + both camera renders, straight through SAPIEN, on `u`'s scene."""
    scene = u.scene.sub_scenes[0]
    cams = u._depth_cams
    for _ in range(n):
        for _ in range(PHYSICS_SUBSTEPS):
            scene.step()
        scene.update_render()
        for c in cams:
            c.take_picture()
        for c in cams:
            c.get_picture("PositionSegmentation")


def _profile_ours(env, acts) -> dict:
    """Where a step's time goes (cProfile; its overhead inflates the Python share)."""
    import cProfile
    import pstats

    pr = cProfile.Profile()
    pr.enable()
    _step_ours(env, acts)
    pr.disable()
    stats = pstats.Stats(pr).stats
    total = sum(v[2] for v in stats.values())  # tottime over all functions = profiled wall time
    buckets = {"physics": ("step",), "render_wait": ("get_picture",),
               "render_submit": ("take_picture", "update_render")}
    out = {k: 0.0 for k in buckets}
    for (filename, _, name), v in stats.items():
        if not filename.startswith("~"):  # built-ins only: these are the SAPIEN calls
            continue
        for k, names in buckets.items():
            if any(name.endswith(f"{n}>") or name == n or f"method {n}" in name for n in names) and "sapien" in name:
                out[k] += v[2]
    out["python"] = total - sum(out.values())
    n = len(acts)
    return {k: round(v / n * 1000, 3) for k, v in out.items()} | {"profiled_ms_per_step": round(total / n * 1000, 3)}


def run_ours(steps: int) -> list[dict]:
    env = _make_ours("depth")
    u = env.unwrapped
    acts = _actions(steps + 3 + 100, seed=1)
    _step_ours(env, acts[:3])
    _raw_floor_loop(u, 3)
    t_ours = t_floor = c_ours = c_floor = 0.0
    resets = 0
    chunks = np.array_split(np.arange(steps), ROUNDS)
    for c in chunks:
        t0, c0 = time.perf_counter(), time.process_time()
        resets += _step_ours(env, acts[3 + c])
        t1, c1 = time.perf_counter(), time.process_time()
        _raw_floor_loop(u, len(c))
        t2, c2 = time.perf_counter(), time.process_time()
        t_ours += t1 - t0
        t_floor += t2 - t1
        c_ours += c1 - c0
        c_floor += c2 - c1
    profile = _profile_ours(env, acts[steps + 3:])
    rss = _peak_rss_mb()
    env.close()
    return [{"row": "floor", "steps": steps, "seconds": t_floor, "cpu_seconds": c_floor, "peak_rss_mb": rss},
            {"row": "ours", "steps": steps, "seconds": t_ours, "cpu_seconds": c_ours, "resets": resets, "peak_rss_mb": rss,
             "profile_ms_per_step": profile}]


def run_ours_state(steps: int) -> dict:
    env = _make_ours("state")
    acts = _actions(steps + 3, seed=1)
    _step_ours(env, acts[:3])
    t0, c0 = time.perf_counter(), time.process_time()
    resets = _step_ours(env, acts[3:])
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    env.close()
    return {"row": "ours-state", "steps": steps, "seconds": dt, "cpu_seconds": cpu, "resets": resets,
            "peak_rss_mb": _peak_rss_mb()}


# ----------------------------------------------------------------------------------------------
# vector env


def run_vector(obs_mode: str, vec_steps: int) -> list[dict]:
    """The vector env with 1 worker, 2 workers dealt round-robin, and 2 workers balanced on measured slot times.

    All three are made in this process and stepped with the same actions (so through the same
    episodes), in `ROUNDS` alternating rounds, so that a change of machine load hits them alike.
    Each first runs `vec_steps` untimed vector steps: the entity pools fill (training runs far
    longer than the apartments take to be built once) and, from the second half of the 1-worker
    warm-up, each slot's step time is measured; `balanced_slots` deals the slots over 2 workers
    by those times.
    """
    import torch

    from .envs.config import EnvConfig
    from .envs.vector import balanced_slots, make_vector_env

    cfg = EnvConfig(episodes="easy", obs_mode=obs_mode)
    acts = torch.from_numpy(_actions(2 * vec_steps, seed=2, num_envs=sum(cfg.tasks.values())))
    warm, timed = acts[:vec_steps], acts[vec_steps:]

    def make(**kw):
        venv = make_vector_env(dataclasses.replace(cfg, **kw))
        venv.reset(seed=0)
        return venv

    envs = {"1w": make(workers=1)}
    costs = np.zeros(envs["1w"].num_envs)
    for t, a in enumerate(warm):
        seconds = envs["1w"].step(a)[4]["step_seconds"].numpy()
        if t >= len(warm) // 2:
            costs += seconds
    slots = balanced_slots(costs, 2)
    envs["2w"] = make(workers=2)
    envs["2w-balanced"] = make(workers=len(slots), worker_slots=slots)
    for name in ("2w", "2w-balanced"):
        for a in warm:
            envs[name].step(a)
    stats = {name: {"seconds": 0.0, "cpu_seconds": 0.0, "resets": 0} for name in envs}
    for chunk in np.array_split(np.arange(len(timed)), ROUNDS):
        for name, venv in envs.items():
            pids = [r.proc.pid for r in venv._remotes]
            t0, c0, w0 = time.perf_counter(), time.process_time(), sum(_cpu_seconds(p) for p in pids)
            for i in chunk:
                _, _, term, trunc, _ = venv.step(timed[i])
                stats[name]["resets"] += int((term | trunc).sum())
            stats[name]["seconds"] += time.perf_counter() - t0
            stats[name]["cpu_seconds"] += time.process_time() - c0 + sum(_cpu_seconds(p) for p in pids) - w0
    rows = []
    for name, venv in envs.items():
        n = venv.num_envs
        rows.append({"row": f"vec-{obs_mode}-{name}", "steps": len(timed) * n, "vector_steps": len(timed),
                     "num_envs": n, "workers": len(venv._remotes), "slot_tasks": list(venv.slots),
                     "worker_slots": [g.tolist() for g in venv._groups],
                     "slot_ms": (1000.0 * venv.mean_step_seconds()).round(3).tolist(),
                     # the shared parent process counts in every row
                     "peak_rss_mb": _peak_rss_mb() + sum(_peak_rss_mb(r.proc.pid) for r in venv._remotes),
                     **stats[name]})
    rows[0]["balance_costs_ms"] = (1000.0 * costs / max(1, len(warm) - len(warm) // 2)).round(3).tolist()
    for venv in envs.values():
        venv.close()
    return rows


# ----------------------------------------------------------------------------------------------
# depth fidelity


def _robot_ids(u) -> set[int]:
    return {o.entity.per_scene_id for lk in u.agent.robot.links for o in lk._objs}


def run_fidelity(steps: int, out_dir: Path, episodes=(0, 1)) -> dict:
    from .envs.fast_scene import depth_from_position

    frames_ours, frames_ref = [], []
    qpos_gap = 0.0
    episodes = episodes[:max(1, min(len(episodes), steps // 100))]  # small --steps: one episode
    per_ep = max(20, steps // (2 * len(episodes)))
    for ep in episodes:
        envs = []
        for mesh in ("decimated", "full"):
            from .envs import make_env

            env = make_env("main", episodes="easy", obs_mode="depth", render_mesh=mesh, camera_shader="depth" if mesh == "decimated" else "minimal")
            env.reset(seed=0, options={"episode_index": ep})
            envs.append(env)
        acts = _actions(per_ep, seed=10 + ep)
        for t, a in enumerate(acts):
            for env in envs:
                env.step(a)
            if t % 10 == 9:  # sample frames along the rollout
                pair = []
                for env in envs:
                    u = env.unwrapped
                    pos = u._depth_images()
                    pair.append([(depth_from_position(p), np.isin(p[..., 3], list(_robot_ids(u)))) for p in pos])
                frames_ours.append(pair[0])
                frames_ref.append(pair[1])
                q = [env.unwrapped.agent.robot.get_qpos()[0].numpy() for env in envs]
                qpos_gap = max(qpos_gap, float(np.abs(q[0] - q[1]).max()))
        for env in envs:
            env.close()
    from .envs.robot import CAMERA_FAR

    result = {"frames": len(frames_ours), "tolerance_m": FIDELITY_TOLERANCE, "max_qpos_gap": qpos_gap}
    for cam_i, cam in enumerate(("head", "arm")):
        good = total = robot_ref = robot_ours = robot_changed = pixels = robot_both = robot_good = 0
        for fo, fr in zip(frames_ours, frames_ref, strict=True):
            (d_o, r_o), (d_r, r_r) = fo[cam_i], fr[cam_i]
            scene_px = (~r_r) & (d_r < CAMERA_FAR)
            total += int(scene_px.sum())
            good += int((np.abs(d_o - d_r)[scene_px] <= FIDELITY_TOLERANCE).sum())
            robot_ref += int(r_r.sum())
            robot_ours += int(r_o.sum())
            robot_changed += int((r_o != r_r).sum())
            both = r_o & r_r
            robot_both += int(both.sum())
            robot_good += int((np.abs(d_o - d_r)[both] <= FIDELITY_TOLERANCE).sum())
            pixels += r_r.size
        result[cam] = {"scene_pixels": total, "agree_fraction": good / max(total, 1),
                       "robot_pixels_ref": robot_ref / pixels, "robot_pixels_ours": robot_ours / pixels,
                       "robot_silhouette_changed": robot_changed / pixels,
                       "robot_agree_fraction": robot_good / robot_both if robot_both else None}
    tot = sum(result[c]["scene_pixels"] for c in ("head", "arm"))
    result["agree_fraction"] = sum(result[c]["agree_fraction"] * result[c]["scene_pixels"] for c in ("head", "arm")) / max(tot, 1)
    result["png"] = str(_fidelity_png(frames_ours, frames_ref, out_dir / "fidelity.png"))
    result["peak_rss_mb"] = _peak_rss_mb()
    return result


def _fidelity_png(frames_ours, frames_ref, path: Path) -> Path:
    """One row per camera of the frame where the robot fills the most pixels: ours | reference | |diff|."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = int(np.argmax([fr[0][1].sum() + fr[1][1].sum() for fr in frames_ref]))
    fig, axes = plt.subplots(2, 3, figsize=(9, 6))
    for row, cam in enumerate(("head", "arm")):
        d_o, d_r = frames_ours[k][row][0], frames_ref[k][row][0]
        vmax = float(np.percentile(d_r, 99))
        for col, (img, title, kw) in enumerate((
                (d_o, f"{cam}: ours (decimated)", dict(vmin=0, vmax=vmax)),
                (d_r, f"{cam}: reference (full meshes)", dict(vmin=0, vmax=vmax)),
                (np.abs(d_o - d_r), f"{cam}: |diff| (m, 0–0.05)", dict(vmin=0, vmax=0.05, cmap="magma")))):
            axes[row, col].imshow(img, **kw)
            axes[row, col].set_title(title, fontsize=9)
            axes[row, col].axis("off")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, path)
    return path


# ----------------------------------------------------------------------------------------------
# driver


def _child(row: str, steps: int, out_dir: Path) -> list[dict]:
    if row == "stock":
        return [run_stock(steps)]
    if row == "ours":
        return run_ours(steps)
    if row == "ours-state":
        return [run_ours_state(steps)]
    if row.startswith("vec-"):
        return run_vector(row.split("-")[1], max(2 * ROUNDS, int(steps * VECTOR_STEP_FRACTION)))
    if row == "fidelity":
        return [dict(row="fidelity", **run_fidelity(steps, out_dir))]
    if row == "learner":
        from .bench_learner import run_learner

        return run_learner(max(2, steps // 100))
    if row == "mapmm":
        import torch

        from .mapmm.__main__ import bench as mapmm_bench

        torch.set_num_threads(1)
        out = []
        for r in mapmm_bench(envs=(64, 256), steps=max(20, steps // 3)):
            out.append({"row": f"mapmm-{r['num_envs']}envs", "steps": r["steps"], "seconds": r["seconds"],
                        "resets": r["resets"], "peak_rss_mb": _peak_rss_mb()})
        return out
    if row == "mapmm-sac":
        from .bench_learner import run_mapmm_sac

        return [dict(run_mapmm_sac(max(2, steps // 30)), peak_rss_mb=_peak_rss_mb())]
    raise ValueError(f"unknown benchmark row {row!r}; rows are {ROWS}")


def _machine() -> dict:
    cpu = ""
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                   if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    from importlib.metadata import version

    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
            "mani_skill": version("mani-skill"), "sapien": version("sapien"),
            "LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS")}


def _summarise(rows: list[dict]) -> dict:
    by = {r["row"]: r for r in rows}
    for r in rows:
        if "seconds" in r:
            r["steps_per_s"] = r["steps"] / r["seconds"]
            r["ms_per_step"] = 1000.0 * r["seconds"] / r["steps"]
            if "cpu_seconds" in r:
                r["cpu_ms_per_step"] = 1000.0 * r["cpu_seconds"] / r["steps"]
    stock = by.get("stock", {}).get("steps_per_s")
    floor = by.get("floor", {}).get("ms_per_step")
    for r in rows:
        if "steps_per_s" in r:
            r["x_stock"] = r["steps_per_s"] / stock if stock else None
            single = not r["row"].startswith(("vec-", "learner-", "mapmm-"))
            r["x_floor_time"] = r["ms_per_step"] / floor if floor and single else None
    goals = {}
    if "ours" in by:
        if stock:
            goals["speedup_vs_stock"] = by["ours"]["x_stock"]
        if floor:
            goals["time_vs_floor"] = by["ours"]["x_floor_time"]
    for mode in ("state", "depth"):
        one = by.get(f"vec-{mode}-1w")
        for two in ("2w", "2w-balanced"):
            if one and f"vec-{mode}-{two}" in by:
                goals[f"vec_{mode}_{two.replace('-', '_')}_vs_1w"] = by[f"vec-{mode}-{two}"]["steps_per_s"] / one["steps_per_s"]
    if "fidelity" in by:
        goals["fidelity_fraction"] = by["fidelity"]["agree_fraction"]
    mapmm = [r["steps_per_s"] for r in rows if r["row"].startswith("mapmm-") and r["row"].endswith("envs")]
    if mapmm:
        goals["mapmm_steps_per_s"] = max(mapmm)
    if "learner-ours" in by:
        goals["learner_overhead_share"] = by["learner-ours"]["learner_share"]
        if "steps_per_s" in by.get("learner-sb3", {}):
            goals["train_speed_vs_sb3"] = by["learner-ours"]["steps_per_s"] / by["learner-sb3"]["steps_per_s"]
    met = {}
    for k, v in goals.items():
        target = GOALS["vec_2w_vs_1w" if k.startswith("vec_") else k]
        met[k] = {"value": v, "target": target, "met": v <= target if k in AT_MOST else v >= target}
    return met


def _pct(x) -> str:
    return "–" if x is None else f"{x * 100:.1f}%"


def format_table(rows: list[dict], goals: dict) -> str:
    lines = ["| row | steps | resets | steps/s | ms/step | CPU ms/step | × stock | time × floor | peak RSS (MB) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "steps_per_s" not in r:
            continue
        xs = f"{r['x_stock']:.1f}" if r.get("x_stock") else "–"
        xf = f"{r['x_floor_time']:.2f}" if r.get("x_floor_time") else "–"
        cpu = f"{r['cpu_ms_per_step']:.2f}" if "cpu_ms_per_step" in r else "–"
        lines.append(f"| {r['row']} | {r['steps']} | {r.get('resets', 0)} | {r['steps_per_s']:.1f} | {r['ms_per_step']:.2f} | "
                     f"{cpu} | {xs} | {xf} | "
                     f"{r['peak_rss_mb']:.0f} |")
    fid = next((r for r in rows if r["row"] == "fidelity"), None)
    if fid:
        lines.append("")
        lines.append(f"Depth fidelity ({fid['frames']} frames, tolerance {fid['tolerance_m'] * 100:.0f} cm): "
                     f"{fid['agree_fraction'] * 100:.2f}% of scene pixels agree "
                     f"(head {fid['head']['agree_fraction'] * 100:.2f}%, arm {fid['arm']['agree_fraction'] * 100:.2f}%); "
                     f"robot silhouette changed on {fid['head']['robot_silhouette_changed'] * 100:.2f}% (head) / "
                     f"{fid['arm']['robot_silhouette_changed'] * 100:.2f}% (arm) of all pixels; robot pixels within "
                     f"tolerance where both see it {_pct(fid['head']['robot_agree_fraction'])} (head) / "
                     f"{_pct(fid['arm']['robot_agree_fraction'])} (arm); "
                     f"max qpos gap {fid['max_qpos_gap']:.2e}")
    for r in rows:
        if "balance_costs_ms" in r:
            mode = r["row"].split("-")[1]
            cost = ", ".join(f"{t} {c:.2f}" for t, c in zip(r["slot_tasks"], r["balance_costs_ms"], strict=True))
            groups = {x["row"]: x["worker_slots"] for x in rows if x["row"].startswith(f"vec-{mode}-2w")}
            lines.append("")
            lines.append(f"vec-{mode}: slot ms per step in the 1-worker warm-up ({cost}); worker slots "
                         + "; ".join(f"{k[len(f'vec-{mode}-'):]} {v}" for k, v in groups.items()))
    learner = {r["row"]: r for r in rows if r["row"].startswith("learner-")}
    if "learner-ours" in learner:
        o = learner["learner-ours"]
        sb3 = learner.get("learner-sb3", {})
        lines.append("")
        lines.append(f"learner: our training loop spends {o['env_seconds']:.1f} of {o['seconds']:.1f} s in env.step "
                     f"(learner share {o['learner_share'] * 100:.1f}%); sb3-contrib RecurrentPPO: "
                     + (f"{sb3['steps_per_s']:.1f} steps/s" if "steps_per_s" in sb3 else sb3.get("skipped", "not run")))
    for r in rows:
        if "part_share" in r:
            lines.append("")
            lines.append(f"{r['row']}: share of a training iteration (one vector step, "
                         f"{r['updates_per_vector_step']} updates): "
                         + ", ".join(f"{k} {v * 100:.1f}% ({r['part_ms_per_vector_step'][k]:.0f} ms)"
                                     for k, v in r["part_share"].items()))
    ours = next((r for r in rows if r["row"] == "ours"), None)
    if ours and "profile_ms_per_step" in ours:
        p = ours["profile_ms_per_step"]
        lines.append("")
        lines.append("Profile of `ours` (cProfile, ms/step): " + ", ".join(f"{k} {v:.2f}" for k, v in p.items()))
    if goals:
        lines.append("")
        lines.append("| goal | value | target | met |")
        lines.append("|---|---|---|---|")
        for k, g in goals.items():
            op = "≤" if k in AT_MOST else "≥"
            lines.append(f"| {k} | {g['value']:.3f} | {op} {g['target']} | {'yes' if g['met'] else 'NO'} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hpd_rearrange.bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="single-env steps per row")
    parser.add_argument("--only", nargs="+", choices=ROWS, default=list(ROWS), help="rows to run")
    parser.add_argument("--out", default="runs/bench", help="folder for bench.json, bench.md, fidelity.png")
    parser.add_argument("--child", choices=ROWS, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    out_dir = Path(args.out)
    if args.steps < 1:
        parser.error("--steps must be at least 1")
    if args.child:  # one configuration, in its own process; result as the last line of stdout
        print(json.dumps(_child(args.child, args.steps, out_dir)))
        return 0
    t_start = time.perf_counter()
    load_before = os.getloadavg()
    rows: list[dict] = []
    for row in args.only:
        cmd = [sys.executable, "-m", "hpd_rearrange.bench", "--child", row, "--steps", str(args.steps), "--out", str(out_dir)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            sys.stderr.write(proc.stdout[-4000:] + proc.stderr[-4000:])
            raise SystemExit(f"benchmark row {row!r} failed (exit {proc.returncode})")
        got = json.loads(proc.stdout.strip().splitlines()[-1])
        rows.extend(got)
        print(f"  {row}: done ({time.perf_counter() - t_start:.0f} s)", file=sys.stderr)
    goals = _summarise(rows)
    result = {"machine": _machine(), "load_average_before": load_before, "load_average_after": os.getloadavg(),
              "steps": args.steps, "wall_seconds": time.perf_counter() - t_start, "rows": rows, "goals": goals}
    table = format_table(rows, goals)
    print(table)
    print(f"\nload average before {load_before[0]:.2f}, after {result['load_average_after'][0]:.2f} "
          f"({os.cpu_count()} cores); {result['wall_seconds']:.0f} s")
    atomic_write_text(out_dir / "bench.json", json.dumps(result, indent=2))
    atomic_write_text(out_dir / "bench.md", table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
