"""Certification: run the oracle expert on every episode of an evaluation split (or of any
episode file, e.g. freshly generated episodes the expert was never tuned on).

    python -m hpd_rearrange.oracle certify --split easy [--workers 2] [--out eval/certification]
    python -m hpd_rearrange.oracle certify --episodes fresh/easy_s7.json.gz --out eval/certification/fresh

Writes `<out>/<split>.json`: per episode whether the oracle solved it within the 1500-step budget
(magic grasp), the steps it used, and, if not, why (the expert's failure class, or "timeout").
Results are appended to `<out>/.<split>.partial.jsonl` as episodes finish, so an interrupted run
resumes (only lines of the same episode file and the same expert source, `expert_digest`); the
final JSON is written atomically. The split file's sha256 is recorded.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import multiprocessing as mp
import signal
import sys
import threading
import time
from collections import Counter
from pathlib import Path

from tqdm import tqdm

from ..io_utils import atomic_write_text, data_relative
from . import EXPERT_SOURCES

DEFAULT_OUT = Path("eval/certification")


def run_episode(env, expert, index: int, seed: int = 0) -> dict:
    obs, info = env.reset(seed=seed, options={"episode_index": index})
    expert.reset()
    u = env.unwrapped
    steps, term, trunc = 0, False, False
    while not (term or trunc):
        obs, _, term, trunc, info = env.step(expert.act(obs))
        steps += 1
    ep = u.ep[0]
    solved = bool(info["success"])
    return {
        "index": index, "episode_id": ep.episode_id, "solved": solved, "steps": steps,
        "failure": None if solved else (expert.failure or ("dropped" if int(info["drops"]) else "timeout")),
        "object": ep.target.kind, "start_receptacle": u.spec[0].receptacle(ep.target.receptacle).kind,
        "goal_receptacle": u.spec[0].receptacle(ep.goal.receptacle).kind,
        "stages": {k: bool(info[k]) for k in ("reached_object", "opened", "picked", "reached_goal", "placed")},
        "base_collisions": int(info["base_collisions"]), "arm_collisions": int(info["arm_collisions"]),
    }


def expert_digest() -> str:
    """A digest of the expert's source: partial results of another version are not resumed."""
    h = hashlib.sha256()
    for path in EXPERT_SOURCES:
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _worker(args):
    split, indices, queue = args
    from ..envs import make_env
    from .expert import OracleExpert

    env = make_env("main", episodes=split)
    expert = OracleExpert(env)
    for k in indices:
        queue.put(run_episode(env, expert, k))
    env.close()


@contextlib.contextmanager
def _sigterm_as_exit():
    """SIGTERM raises SystemExit (status 143), so that the worker pool and the queue's manager are
    shut down on the way out: a parent killed outright leaves its spawned workers running."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def certify(split: str, out_dir: Path = DEFAULT_OUT, workers: int = 2, limit: int | None = None) -> dict:
    """`split`: a split name (train / easy / hard) or the path of an episode file; the results are
    named after the split, or after the file (its name without .json.gz)."""
    from ..envs.episode_source import EPISODE_SPLITS, resolve_episodes
    from ..episodes.store import load_episodes

    if limit is not None and limit < 1:
        raise ValueError(f"limit must be a positive number of episodes (or None for all), got {limit!r}")
    path = resolve_episodes(split)
    if not path.is_file():
        raise ValueError(f"episodes: no episode file at {path}")
    name = split if split in EPISODE_SPLITS else path.name.removesuffix(".gz").removesuffix(".json")
    ids = [ep.episode_id for ep in load_episodes(path).episodes]
    n = len(ids)
    indices = list(range(n if limit is None else min(limit, n)))
    out_dir.mkdir(parents=True, exist_ok=True)
    partial = out_dir / f".{name}.partial.jsonl"
    done = {}
    digest = expert_digest()
    if partial.exists():
        for line in partial.read_text().splitlines():
            try:
                r = json.loads(line)
                # not from another file of that name, nor from another version of the expert
                if 0 <= r["index"] < n and r["episode_id"] == ids[r["index"]] and r.get("expert") == digest:
                    done[r["index"]] = r
            except (json.JSONDecodeError, KeyError):
                continue  # a line cut by an interruption
    todo = [k for k in indices if k not in done]
    t0 = time.time()
    with partial.open("a") as log, tqdm(total=len(indices), initial=len(indices) - len(todo), desc=f"certify {name}") as bar:
        if todo:
            ctx = mp.get_context("spawn")
            chunks = [todo[w::max(1, workers)] for w in range(max(1, workers))]
            with _sigterm_as_exit(), ctx.Manager() as manager, ctx.Pool(len(chunks)) as pool:
                queue = manager.Queue()
                job = pool.map_async(_worker, [(str(path), c, queue) for c in chunks if c])
                for _ in range(len(todo)):
                    r = {**queue.get(), "expert": digest}
                    done[r["index"]] = r
                    log.write(json.dumps(r) + "\n")
                    log.flush()
                    bar.update(1)
                    bar.set_postfix(solved=f"{sum(d['solved'] for d in done.values())}/{len(done)}")
                job.get()
    results = [done[k] for k in indices]
    solved = [r for r in results if r["solved"]]
    summary = {
        "split": name, "source": data_relative(path), "episodes": len(results), "solved": len(solved),
        "rate": round(len(solved) / max(len(results), 1), 4),
        "mean_steps_solved": round(sum(r["steps"] for r in solved) / max(len(solved), 1), 1),
        "failures": dict(Counter(r["failure"] for r in results if not r["solved"]).most_common()),
        "split_sha256": hashlib.sha256(path.read_bytes()).hexdigest(), "expert": digest,
        "grasp_mode": "magic", "budget": 1500, "complete": limit is None or limit >= n,
        "wall_seconds_this_run": round(time.time() - t0, 1),
    }
    atomic_write_text(out_dir / f"{name}.json", json.dumps({"summary": summary, "episodes": results}, indent=1) + "\n")
    if summary["complete"]:
        partial.unlink(missing_ok=True)
    return summary
