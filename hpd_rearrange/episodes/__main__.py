"""`python -m hpd_rearrange.episodes {generate,stats}`.

  generate --split {train,easy,hard} [--num N] [--seed S] --out PATH [--workers K]
      Generate and physics-validate N episodes (defaults: the paper's split sizes, 11,791 train,
      100 easy, 200 hard). Work is done in chunks written atomically next to PATH, so an
      interrupted run resumes where it stopped; the final file is written atomically too.
  stats PATH
      Counts per difficulty, start/goal receptacle type and object kind, the cross-room share,
      and the generator's rejection counts.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from tqdm import tqdm

from ..io_utils import atomic_write_bytes, gzip_bytes
from ..scenes.spec import canonical_json
from ..scenes.store import SceneStore, default_store
from .generator import DEFAULT_EPISODE_COUNTS, generate_dataset
from .schema import EPISODE_SPLITS, SCENE_SPLIT_OF, EpisodeDataset, episode_from_dict, save_dataset
from .store import load_episodes

DEFAULT_CHUNK = 250


def _chunk_job(job) -> tuple[int, bytes, dict]:
    split, seed, start, num, scenes_root, validate = job
    from .validate import SimValidator

    store = SceneStore(Path(scenes_root)) if scenes_root else default_store()
    ds = generate_dataset(split, num, seed, store, validator=SimValidator() if validate else None,
                          progress=False, start=start)
    return start, gzip_bytes(canonical_json(ds.to_dict()).encode()), ds.stats


def _load_chunk(path: Path, split: str, seed: int, start: int, num: int, validate: bool):
    import gzip

    try:
        data = json.loads(gzip.decompress(path.read_bytes()))
        eps = [episode_from_dict(e, str(path), k) for k, e in enumerate(data["episodes"])]
    except Exception:  # noqa: BLE001 - an unreadable chunk is simply regenerated
        return None
    if data.get("split") != split or data.get("seed") != seed or [e.index for e in eps] != list(range(start, start + num)):
        return None
    if data.get("generator", {}).get("validated") != validate:
        return None
    return data


def _cmd_generate(args) -> int:
    num = args.num if args.num is not None else DEFAULT_EPISODE_COUNTS[args.split]
    out = Path(args.out)
    parts = out.parent / f".{out.name}.parts"
    parts.mkdir(parents=True, exist_ok=True)
    store = SceneStore(Path(args.scenes_dir)) if args.scenes_dir else default_store()
    store.scene_ids(SCENE_SPLIT_OF[args.split])  # fail now, not in a worker, if the scenes are missing
    jobs, done = [], {}
    chunk = args.chunk
    for start in range(0, num, chunk):
        n = min(chunk, num - start)
        path = parts / f"chunk_{start:06d}_{n}.json.gz"
        data = _load_chunk(path, args.split, args.seed, start, n, not args.no_validate) if path.exists() else None
        if data is not None:
            done[start] = data
        else:
            jobs.append((args.split, args.seed, start, n, args.scenes_dir, not args.no_validate))
    if done:
        print(f"resuming: {len(done)} chunk(s) already in {parts}")
    t0 = time.time()
    bar = tqdm(total=num, initial=sum(len(d["episodes"]) for d in done.values()), desc=f"{args.split} episodes", unit="ep")
    workers = max(1, args.workers)
    pool = ProcessPoolExecutor(workers) if workers > 1 and len(jobs) > 1 else None
    results = pool.map(_chunk_job, jobs) if pool else map(_chunk_job, jobs)
    import gzip

    for start, blob, _stats in results:
        n = min(chunk, num - start)
        atomic_write_bytes(parts / f"chunk_{start:06d}_{n}.json.gz", blob)
        done[start] = json.loads(gzip.decompress(blob))
        bar.update(n)
    bar.close()
    if pool:
        pool.shutdown()
    episodes, rejections, proposals = [], Counter(), 0
    for start in sorted(done):
        d = done[start]
        episodes += [episode_from_dict(e, str(parts), k) for k, e in enumerate(d["episodes"])]
        rejections.update(d["stats"]["rejections"])
        proposals += d["stats"]["proposals"]
    first = done[min(done)]
    stats = {"kept": len(episodes), "proposals": proposals, "rejections": dict(sorted(rejections.items())),
             "rejection_rate": round(sum(rejections.values()) / max(proposals, 1), 4)}
    ds = EpisodeDataset(args.split, args.seed, first["scene_split"], episodes, first["generator"], stats)
    save_dataset(ds, out)
    shutil.rmtree(parts, ignore_errors=True)
    dt = time.time() - t0
    made = sum(job[3] for job in jobs)
    print(f"wrote {len(episodes)} {args.split} episodes to {out}; generated {made} now in {dt:.1f}s "
          f"({100 * dt / max(made, 1):.2f}s per 100 with {workers} worker(s)); "
          f"{proposals} proposals, rejections {dict(rejections) or 'none'}")
    return 0


def dataset_stats(ds: EpisodeDataset, store: SceneStore) -> dict:
    def kind_of(scene_id, rid):
        return store.get(scene_id).receptacle(rid).kind

    eps = ds.episodes
    return {
        "split": ds.split,
        "episodes": len(eps),
        "scenes": len({e.scene_id for e in eps}),
        "difficulty": dict(sorted(Counter(e.difficulty for e in eps).items())),
        "start_receptacle": dict(sorted(Counter(kind_of(e.scene_id, e.target.receptacle) for e in eps).items())),
        "goal_receptacle": dict(sorted(Counter(kind_of(e.scene_id, e.goal.receptacle) for e in eps).items())),
        "container": dict(sorted(Counter(e.container.kind for e in eps if e.container).items())),
        "object_kind": dict(sorted(Counter(e.target.kind for e in eps).items())),
        "cross_room_share": round(sum(e.cross_room for e in eps) / max(len(eps), 1), 3),
        "distractors_mean": round(sum(len(e.distractors) for e in eps) / max(len(eps), 1), 2),
        "generator": ds.stats,
    }


def _cmd_stats(args) -> int:
    store = SceneStore(Path(args.scenes_dir)) if args.scenes_dir else default_store()
    ds = load_episodes(args.path, store)
    st = dataset_stats(ds, store)
    if args.json:
        print(json.dumps(st, indent=1))
        return 0
    print(f"{args.path}: {st['episodes']} {st['split']} episodes on {st['scenes']} scenes")
    for key in ("difficulty", "container", "start_receptacle", "goal_receptacle", "object_kind"):
        print(f"  {key}:")
        for k, v in st[key].items():
            print(f"    {k:18s} {v:6d}  ({100 * v / max(st['episodes'], 1):5.1f}%)")
    print(f"  cross-room share: {100 * st['cross_room_share']:.1f}%   distractors per episode: {st['distractors_mean']}")
    g = st["generator"]
    if g:
        print(f"  generator: {g.get('kept')} kept of {g.get('proposals')} proposals, "
              f"rejection rate {100 * g.get('rejection_rate', 0):.2f}%, by reason {g.get('rejections') or 'none'}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hpd_rearrange.episodes", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate", help="generate and validate an episode split")
    g.add_argument("--split", choices=EPISODE_SPLITS, required=True)
    g.add_argument("--num", type=int, default=None, help=f"episodes (default {DEFAULT_EPISODE_COUNTS})")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--out", required=True)
    g.add_argument("--workers", type=int, default=1, help="worker processes, one chunk at a time each")
    g.add_argument("--chunk", type=int, default=DEFAULT_CHUNK, help="episodes per resumable chunk")
    g.add_argument("--scenes-dir", default=None, help="scene root holding train/ and val/ (default: shipped)")
    g.add_argument("--no-validate", action="store_true", help="skip the physics validation (debug only)")
    g.set_defaults(func=_cmd_generate)
    s = sub.add_parser("stats", help="print split statistics")
    s.add_argument("path")
    s.add_argument("--scenes-dir", default=None)
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=_cmd_stats)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
