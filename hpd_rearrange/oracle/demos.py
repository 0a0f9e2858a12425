"""Oracle demonstrations in ManiSkill's trajectory format.

    python -m hpd_rearrange.oracle demos --split train --task pick --num 100 --obs-mode state --out demos/pick

The expert plays attempts k = 0, 1, 2, … (episode index k mod the split's size, reset seed
`seed + k`); only successful episodes are kept. Recording is ManiSkill's own `RecordEpisode`
wrapper around the raw task (so `python -m mani_skill.trajectory.replay_trajectory` and users'
loaders read the files): per trajectory `actions`, `obs`, `rewards`, `terminated`, `truncated`,
`success`, `fail` (and `env_states` when the scene's state dict is consistent), and in the JSON
`env_info` (env id and kwargs) and per episode `reset_kwargs` (seed and `episode_index`), so an
episode can be replayed from its start state. We add two datasets per trajectory: `stage_flags`
(T, 5: reached_object, opened, picked, reached_goal, placed, latched) and `relevance` (T, 4: the
stage oracle's w_i over navigate, pick, place, open; zero outside the main task), each for the
state after the step.

**Expert takeover (DAgger's data aggregation with a scripted expert).** With `learner` (a
training checkpoint), each attempt lets the learner act deterministically for the first k steps
(k uniform in [0, `takeover_max`], drawn per attempt from (seed, attempt)) and the expert, reset
where the learner left the robot, finish the episode. The expert is a script that plans from the
current state, so it labels the states the learner's own mistakes lead to — what DAgger asks of
its expert — by acting from them. The per-step dataset `expert_steps` (T,) says which actions are
the expert's; cloning fits only those (`train/demo_data.py`), the learner's steps before them
being the recurrent state's context. Expert-only demos have `expert_steps` all true.

Attempts are grouped in chunks of `chunk` (default 10); each chunk is one `chunk_NNNNN.h5` /
`.json` pair written under a temporary name and renamed when complete, so an interrupted run
loses at most the chunks in progress and `demos` run again continues after the last complete
chunk. Chunks run in `workers` processes (spawned). Whole chunks are recorded, so a run may keep
a few more than `num` demos; `meta.json` says how many, and how many attempts they took.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..io_utils import atomic_write_text

STAGE_FLAGS = ("reached_object", "opened", "picked", "reached_goal", "placed")
META = "meta.json"


@dataclass(frozen=True)
class DemoConfig:
    split: str = "train"
    task: str = "main"
    num: int = 100
    obs_mode: str = "state"
    out: str = "demos"
    workers: int = 1
    seed: int = 0
    chunk: int = 10
    waypoint_obs: bool = False  # also record the privileged waypoint observation (for state-mode policies)
    max_attempts: int | None = None  # default: 3·num + 2 chunks
    learner: str | None = None  # a checkpoint that acts before the expert takes over (expert takeover)
    takeover_max: int = 100  # the learner acts for k ~ U{0..takeover_max} steps

    def __post_init__(self) -> None:
        if self.takeover_max < 0:
            raise ValueError(f"--takeover-max: must be >= 0, got {self.takeover_max}")
        if self.learner is not None and not Path(self.learner).is_file():
            raise ValueError(f"--learner: {self.learner}: no such checkpoint file")

    @property
    def attempt_cap(self) -> int:
        return self.max_attempts or 3 * self.num + 2 * self.chunk


def chunk_name(c: int) -> str:
    return f"chunk_{c:05d}"


def is_kept(attempt: dict) -> bool:
    """Whether an attempt's trajectory is in its chunk (chunks from before `kept` existed: its success)."""
    return attempt.get("kept", attempt["success"])


def recording_env(task: str, split: str, obs_mode: str, waypoint_obs: bool, out: Path, c: int, source_desc: str):
    """(raw task, RecordEpisode around it) writing chunk c under its temporary name in `out`."""
    import gymnasium as gym
    from mani_skill.utils.wrappers.record import RecordEpisode

    from ..envs.registration import BATCHED_ENV_IDS

    raw = gym.make(BATCHED_ENV_IDS[task], episodes=split, obs_mode=obs_mode, episode_order="sequential",
                   waypoint_obs=waypoint_obs, sim_backend="physx_cpu", render_backend="cpu").unwrapped
    rec = RecordEpisode(raw, str(out), save_trajectory=True, trajectory_name=f".{chunk_name(c)}.tmp", save_video=False,
                        save_on_reset=False, record_env_state=True, source_type="motionplanning",
                        source_desc=source_desc)
    return raw, rec


def add_step_datasets(rec, datasets: dict[str, np.ndarray]) -> None:
    """Our per-step datasets, added to the trajectory `rec` has just saved (RecordEpisode names the
    group after its episode counter)."""
    group = rec._h5_file[f"traj_{rec._episode_id}"]
    for name, data in datasets.items():
        group.create_dataset(name, data=data)


def finish_chunk(out: Path, c: int, ours: dict) -> None:
    """Chunk c is complete: add our block to ManiSkill's JSON, then rename both files into place."""
    tmp = f".{chunk_name(c)}.tmp"
    meta_path = out / f"{tmp}.json"
    data = json.loads(meta_path.read_text())
    data["hpd_rearrange"] = ours
    atomic_write_text(meta_path, json.dumps(data, indent=1, default=str))
    (out / f"{tmp}.h5").replace(out / f"{chunk_name(c)}.h5")
    meta_path.replace(out / f"{chunk_name(c)}.json")


def clear_unfinished_chunks(out: Path) -> None:
    for stale in out.glob(".chunk_*.tmp.*"):
        stale.unlink()  # chunks in progress when a previous run stopped


def record_chunk(cfg: DemoConfig, c: int) -> dict:
    """Record chunk c's attempts; returns its summary (written into the chunk's JSON too)."""
    import torch

    from ..envs.gym_env import HPDGymEnv
    from .expert import OracleExpert

    torch.set_num_threads(1)
    out = Path(cfg.out)
    raw, rec = recording_env(cfg.task, cfg.split, cfg.obs_mode, cfg.waypoint_obs, out, c,
                             "hpd_rearrange oracle expert (privileged, scripted)")
    env = HPDGymEnv(rec)
    expert = OracleExpert(env)
    learner = None
    if cfg.learner is not None:
        from ..contract import ACTION_DIM
        from ..train.checkpoint import load_acting_policy

        learner = load_acting_policy(cfg.learner, env.observation_space, ACTION_DIM, task=cfg.task)
    n_eps = len(raw.episodes)
    kept, attempts, t0 = [], [], time.perf_counter()
    try:
        for k in range(c * cfg.chunk, (c + 1) * cfg.chunk):
            index, seed = k % n_eps, cfg.seed + k
            obs, info = env.reset(seed=seed, options={"episode_index": index})
            takeover = 0  # the step the expert starts on
            if learner is not None:
                learner.reset()
                takeover = int(np.random.default_rng([cfg.seed, k]).integers(0, cfg.takeover_max + 1))
            flags, rel, by_expert = [], [], []
            term = trunc = False
            while not (term or trunc):
                t = len(flags)
                if t == takeover:
                    expert.reset()  # it plans from where the robot is (the start, or where the learner left it)
                action = expert.act(obs) if t >= takeover else learner.act(obs)
                obs, _, term, trunc, info = env.step(action)
                flags.append([bool(info[f]) for f in STAGE_FLAGS])
                rel.append(np.asarray(info["relevance"], dtype=np.float32).reshape(-1))
                by_expert.append(t >= takeover)
            success = bool(info["success"])
            keep = success and any(by_expert)  # a learner success alone has no expert label
            attempts.append({"attempt": k, "episode_index": index, "seed": seed, "success": success, "kept": keep,
                             "steps": len(flags), "takeover": takeover,
                             "failure": None if success else (expert.failure if any(by_expert) else "learner")})
            rec.flush_trajectory(save=keep)
            if keep:
                add_step_datasets(rec, {"stage_flags": np.asarray(flags, dtype=bool), "relevance": np.stack(rel),
                                        "expert_steps": np.asarray(by_expert, dtype=bool)})
                kept.append(k)
    finally:
        env.close()
    seconds = round(time.perf_counter() - t0, 1)
    finish_chunk(out, c, {"chunk": c, "config": asdict(cfg), "attempts": attempts, "seconds": seconds})
    return {"chunk": c, "kept": len(kept), "attempts": len(attempts), "seconds": seconds}


def _chunk_summary(path: Path) -> dict:
    d = json.loads(path.read_text())["hpd_rearrange"]
    kept = sum(is_kept(a) for a in d["attempts"])
    return {"chunk": d["chunk"], "kept": kept, "attempts": len(d["attempts"]), "seconds": d["seconds"],
            "config": d["config"]}


def existing_chunks(out: Path, cfg: DemoConfig) -> dict[int, dict]:
    """Complete chunks already in `out`; a chunk recorded with other settings is an error."""
    done = {}
    for p in sorted(out.glob("chunk_*.json")):
        s = _chunk_summary(p)
        keys = ("split", "task", "obs_mode", "seed", "chunk", "waypoint_obs", "learner", "takeover_max")
        defaults = {"waypoint_obs": False, "learner": None, "takeover_max": DemoConfig.takeover_max}
        theirs = {k: s["config"].get(k, defaults.get(k)) for k in keys}
        ours = {k: getattr(cfg, k) for k in theirs}
        if theirs != ours:
            diff = ", ".join(f"{k}: {theirs[k]!r} there, {ours[k]!r} asked" for k in theirs if theirs[k] != ours[k])
            raise ValueError(f"{p}: recorded with other settings ({diff}); use another --out")
        done[s["chunk"]] = s
    return done


def generate_demos(cfg: DemoConfig, progress: bool = True) -> dict:
    from tqdm import tqdm

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    clear_unfinished_chunks(out)
    done = existing_chunks(out, cfg)
    kept = sum(s["kept"] for s in done.values())
    bar = tqdm(total=cfg.num, initial=min(kept, cfg.num), desc=f"demos {cfg.task}", disable=not progress)
    c = 0
    max_chunks = -(-cfg.attempt_cap // cfg.chunk)
    ctx = mp.get_context("spawn")
    with ctx.Pool(cfg.workers) if cfg.workers > 1 else _InProcess() as pool:
        while kept < cfg.num and c < max_chunks:
            batch = []
            while len(batch) < cfg.workers and c < max_chunks:
                if c not in done:
                    batch.append(c)
                c += 1
            for s in pool.starmap(record_chunk, [(cfg, b) for b in batch]):
                done[s["chunk"]] = s
                kept += s["kept"]
                bar.update(min(s["kept"], max(0, cfg.num - bar.n)))
    bar.close()
    meta = summarize(out)
    meta["requested"] = cfg.num
    meta["complete"] = meta["demos"] >= cfg.num
    atomic_write_text(out / META, json.dumps(meta, indent=1) + "\n")
    return meta


class _InProcess:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    @staticmethod
    def starmap(fn, args):
        return [fn(*a) for a in args]


def summarize(out: Path) -> dict:
    """`stats`: demos, attempts, success rate, steps, seconds, per-chunk files, failure classes."""
    chunks = sorted(out.glob("chunk_*.json"))
    if not chunks:
        raise ValueError(f"{out}: no demo chunks (chunk_*.json) here")
    attempts, seconds, files = [], 0.0, []
    for p in chunks:
        d = json.loads(p.read_text())
        if "hpd_rearrange" not in d or "episodes" not in d:
            raise ValueError(f"{p}: not a demo chunk of this tool (fields 'episodes' / 'hpd_rearrange' missing)")
        attempts += d["hpd_rearrange"]["attempts"]
        seconds += d["hpd_rearrange"]["seconds"]
        files.append(p.with_suffix(".h5").name)
    ok = [a for a in attempts if is_kept(a)]  # a learner-only success is not kept
    failures: dict[str, int] = {}
    for a in attempts:
        if not a["success"]:
            failures[a["failure"] or "timeout"] = failures.get(a["failure"] or "timeout", 0) + 1
    cfg = json.loads(chunks[0].read_text())["hpd_rearrange"]["config"]
    return {"task": cfg["task"], "split": cfg["split"], "obs_mode": cfg["obs_mode"], "demos": len(ok),
            "attempts": len(attempts), "expert_success": round(len(ok) / len(attempts), 4),
            "mean_steps": round(float(np.mean([a["steps"] for a in ok])), 1) if ok else None,
            "seconds": round(seconds, 1),
            "seconds_per_100_demos": round(100 * seconds / len(ok), 1) if ok else None,
            "failures": failures, "files": files}
