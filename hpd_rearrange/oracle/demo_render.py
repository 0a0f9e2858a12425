"""Recorded demos in another observation mode, without running the expert again.

    python -m hpd_rearrange.oracle render demos/main --obs-mode depth --out demos/main_depth

Each trajectory of a demo folder (`oracle demos`) is replayed from its recorded start state
(`reset_kwargs`) with its recorded actions in an env of the new `obs_mode` (cameras do not take
part in the physics), inside ManiSkill's `RecordEpisode`, so the output is the same trajectory
format with the new observations. The replay is checked, not trusted: after every step the
observation keys both modes share (joints, gripper, goal, object start, ...) must equal the
recorded ones within `STATE_TOL`, and the episode must end in success where the recording did; a
trajectory that does not reproduce is dropped and counted (`diverged`). Our per-step datasets
(`stage_flags`, `relevance`, `expert_steps`) are copied over. Rendering costs a replay, not the
expert's planning (measured times: README, Demonstrations).

Output chunks mirror the source's (`chunk_NNNNN.h5` / `.json`, written under temporary names and
renamed when complete); running the command again renders only the chunks not yet there. A chunk
JSON's `hpd_rearrange` block keeps the source's attempts and config (with the new `obs_mode`) and
adds `rendered_from`, so `oracle stats` and the BC loader read rendered folders like recorded ones.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np

from ..io_utils import atomic_write_text
from .demos import (
    META,
    _InProcess,
    add_step_datasets,
    clear_unfinished_chunks,
    finish_chunk,
    is_kept,
    recording_env,
    summarize,
)

STATE_TOL = 1e-4  # max |replayed − recorded| over the shared observation keys
EXTRA_DATASETS = ("stage_flags", "relevance", "expert_steps")
OBS_MODES = ("state", "depth")


def source_chunks(src: Path) -> list[Path]:
    chunks = sorted(src.glob("chunk_*.json"))
    if not chunks:
        raise ValueError(f"{src}: no demo chunks (chunk_*.json); record them with `python -m hpd_rearrange.oracle demos`")
    for p in chunks:
        if not p.with_suffix(".h5").is_file():
            raise ValueError(f"{p.with_suffix('.h5')}: missing (its chunk JSON is there)")
    return chunks


def render_chunk(src_json: str, out: str, obs_mode: str) -> dict:
    """Replay one source chunk in `obs_mode` into `out`; returns its summary."""
    import h5py
    import torch

    from ..envs.gym_env import HPDGymEnv

    torch.set_num_threads(1)
    src_json, out = Path(src_json), Path(out)
    meta = json.loads(src_json.read_text())
    ours = meta.get("hpd_rearrange")
    if ours is None or "episodes" not in meta:
        raise ValueError(f"{src_json}: not a demo chunk of this tool (fields 'episodes' / 'hpd_rearrange' missing)")
    cfg = dict(ours["config"])
    c = int(ours["chunk"])
    _, rec = recording_env(cfg["task"], cfg["split"], obs_mode, bool(cfg.get("waypoint_obs", False)), out, c,
                           f"hpd_rearrange oracle expert (privileged, scripted), replayed in {obs_mode} "
                           f"from {src_json.parent.name}/{src_json.name}")
    env = HPDGymEnv(rec)
    rendered, diverged, worst, t0 = [], [], 0.0, time.perf_counter()
    try:
        with h5py.File(src_json.with_suffix(".h5"), "r") as f:
            for ep in meta["episodes"]:
                name = f"traj_{ep['episode_id']}"
                if name not in f:
                    raise ValueError(f"{src_json.with_suffix('.h5')}: {name} is listed in the JSON but missing")
                g = f[name]
                actions = np.asarray(g["actions"], dtype=np.float32)
                obs, _ = env.reset(**ep["reset_kwargs"])
                shared = [k for k in obs if f"obs/{k}" in g and obs[k].ndim == 1]
                recorded = {k: np.asarray(g[f"obs/{k}"], dtype=np.float32) for k in shared}
                err = max(float(np.abs(obs[k] - recorded[k][0]).max()) for k in shared)
                info = {}
                for t, a in enumerate(actions):
                    obs, _, _, _, info = env.step(a)
                    err = max(err, *(float(np.abs(obs[k] - recorded[k][t + 1]).max()) for k in shared))
                success = bool(info.get("success", False))
                keep = err <= STATE_TOL and success == bool(np.asarray(g["success"])[-1])
                worst = max(worst, err)
                rec.flush_trajectory(save=keep)
                if keep:
                    add_step_datasets(rec, {d: np.asarray(g[d]) for d in EXTRA_DATASETS if d in g})
                    rendered.append(ep["episode_id"])
                else:
                    diverged.append({"episode_id": ep["episode_id"], "max_state_error": err, "success": success})
    finally:
        env.close()
    # The source's kept attempts are its episodes, in order; one that did not reproduce is not kept here.
    attempts = [dict(a) for a in ours["attempts"]]
    for i, ep in zip([i for i, a in enumerate(attempts) if is_kept(a)], meta["episodes"], strict=False):
        attempts[i]["kept"] = ep["episode_id"] in rendered
    seconds = round(time.perf_counter() - t0, 1)
    finish_chunk(out, c, {"chunk": c, "config": {**cfg, "obs_mode": obs_mode}, "attempts": attempts,
                          "seconds": ours["seconds"],
                          "rendered_from": {"chunk": str(src_json), "seconds": seconds, "rendered": len(rendered),
                                            "diverged": diverged, "max_state_error": worst}})
    return {"chunk": c, "rendered": len(rendered), "diverged": len(diverged), "seconds": seconds,
            "max_state_error": worst}


def render_demos(src: str | Path, out: str | Path, obs_mode: str, workers: int = 1, progress: bool = True) -> dict:
    """Render every source chunk not yet in `out`; returns `oracle stats` of `out` plus the render totals."""
    from tqdm import tqdm

    if obs_mode not in OBS_MODES:
        raise ValueError(f"--obs-mode: expected one of {OBS_MODES}, got {obs_mode!r}")
    src, out = Path(src), Path(out)
    if src.resolve() == out.resolve():
        raise ValueError(f"--out: {out} is the source folder; render into another one")
    chunks = source_chunks(src)
    first = json.loads(chunks[0].read_text()).get("hpd_rearrange", {}).get("config", {})
    if first.get("obs_mode") == obs_mode:
        raise ValueError(f"{src}: already recorded in obs_mode {obs_mode!r}")
    out.mkdir(parents=True, exist_ok=True)
    clear_unfinished_chunks(out)
    for p in sorted(out.glob("chunk_*.json")):
        there = json.loads(p.read_text()).get("hpd_rearrange", {})
        if "rendered_from" not in there or there["config"].get("obs_mode") != obs_mode:
            raise ValueError(f"{p}: not rendered in {obs_mode!r} from demos; use another --out")
        if Path(there["rendered_from"]["chunk"]).parent.resolve() != src.resolve():
            raise ValueError(f"{p}: rendered from {Path(there['rendered_from']['chunk']).parent}, not {src}; "
                             "use another --out")
    todo = [p for p in chunks if not (out / p.name).is_file()]
    bar = tqdm(total=len(chunks), initial=len(chunks) - len(todo), desc=f"render {obs_mode}", unit="chunk",
               disable=not progress)
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers) if workers > 1 and len(todo) > 1 else _InProcess() as pool:
        for k in range(0, len(todo), workers):
            for _ in pool.starmap(render_chunk, [(str(p), str(out), obs_mode) for p in todo[k:k + workers]]):
                bar.update(1)
    bar.close()
    meta = summarize(out)
    renders = [json.loads(p.read_text())["hpd_rearrange"]["rendered_from"] for p in sorted(out.glob("chunk_*.json"))]
    meta["rendered_from"] = str(src)
    meta["render_seconds"] = round(sum(r["seconds"] for r in renders), 1)
    meta["diverged"] = sum(len(r["diverged"]) for r in renders)
    meta["max_state_error"] = max(r["max_state_error"] for r in renders)
    atomic_write_text(out / META, json.dumps(meta, indent=1) + "\n")
    return meta
