"""`python -m hpd_rearrange.episodes {generate,stats,show}`.

  generate --split {train,easy,hard} [--num N] [--seed S] --out PATH [--workers K]
      Generate and physics-validate N episodes (defaults: the paper's split sizes, 11,791 train,
      100 easy, 200 hard). Work is done in chunks written atomically next to PATH, so an
      interrupted run resumes where it stopped; the final file is written atomically too.
  stats PATH
      Counts per difficulty, start/goal receptacle type and object kind, the cross-room share,
      and the generator's rejection counts.
  show {train,easy,hard,PATH} --out DIR [--episode ID | --index K | --scene SCENE_ID] [--no-render]
      Draw one episode over its scene: <episode>_map.png (top-down: rooms, walls, doorways,
      receptacles, free space, the episode's objects, robot start and goal) and <episode>_view.png /
      <episode>_robot.png (rendered overview and robot's-eye view). The episode is --episode, the
      --index-th of the file, the first one on --scene, else the file's first.

Bad arguments or a bad input file: one line `error: ...` on stderr, exit status 2, nothing written.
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

from ..io_utils import (
    CliParser,
    atomic_write_bytes,
    cli_error,
    gzip_bytes,
    non_negative_int,
    output_dir,
    output_file,
    positive_int,
)
from ..scenes.spec import SpecError, canonical_json
from ..scenes.store import SceneStore, default_store
from .generator import DEFAULT_EPISODE_COUNTS, generate_dataset
from .schema import EPISODE_SPLITS, SCENE_SPLIT_OF, EpisodeDataset, episode_from_dict, save_dataset
from .store import load_episodes, split_path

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


def _store(args) -> SceneStore:
    return SceneStore(Path(args.scenes_dir)) if args.scenes_dir else default_store()


def _cmd_generate(args) -> int:
    num = args.num if args.num is not None else DEFAULT_EPISODE_COUNTS[args.split]
    out = args.out
    store = _store(args)
    if not store.scene_ids(SCENE_SPLIT_OF[args.split]):  # fail now, not in a worker, if scenes are missing
        raise SpecError(f"{store.root}: no {SCENE_SPLIT_OF[args.split]} scenes to generate {args.split} episodes on")
    parts = out.parent / f".{out.name}.parts"
    made_parts = not parts.exists()
    parts.mkdir(parents=True, exist_ok=True)
    try:
        return _generate_into(args, num, out, parts)
    finally:
        if made_parts and parts.is_dir() and not any(parts.iterdir()):
            parts.rmdir()  # nothing to resume from: leave no empty folder behind


def _generate_into(args, num: int, out: Path, parts: Path) -> int:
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
    workers = args.workers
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
    store = _store(args)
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


def _episode_file(text: str) -> Path:
    """A split name means the shipped file of that split; anything else is a path."""
    return split_path(text) if text in EPISODE_SPLITS else Path(text)


def _cmd_show(args) -> int:
    import imageio.v3 as iio

    from ..scenes.topdown import draw_topdown

    store = _store(args)
    path = _episode_file(args.episodes)
    ds = load_episodes(path, store)
    if args.episode is not None:
        found = [e for e in ds.episodes if e.episode_id == args.episode]
        if not found:
            return cli_error(f"{path}: no episode {args.episode!r} (ids run {ds.episodes[0].episode_id} .. "
                             f"{ds.episodes[-1].episode_id})")
        ep = found[0]
    elif args.index is not None:
        if args.index >= len(ds.episodes):
            return cli_error(f"{path}: --index {args.index} is out of range: the file has {len(ds.episodes)} episodes")
        ep = ds.episodes[args.index]
    elif args.scene is not None:
        found = [e for e in ds.episodes if e.scene_id == args.scene]
        if not found:
            scenes = sorted({e.scene_id for e in ds.episodes})
            return cli_error(f"{path}: no episode on scene {args.scene!r} (its episodes use {', '.join(scenes)})")
        ep = found[0]
    else:
        ep = ds.episodes[0]
    spec = store.get(ep.scene_id, ep.scene_hash)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    map_path = out / f"{ep.episode_id}_map.png"
    draw_topdown(spec, str(map_path), episode=ep)
    written = [map_path]
    if not args.no_render:
        from ..scenes.render_view import build_view_scene, render_overview, render_robot_view

        scene = build_view_scene(spec, ep)
        for name, img in (("view", render_overview(scene, spec)), ("robot", render_robot_view(scene, ep))):
            written.append(out / f"{ep.episode_id}_{name}.png")
            iio.imwrite(written[-1], img)
    for p in written:
        print(p)
    return 0


def main(argv=None) -> int:
    parser = CliParser(prog="python -m hpd_rearrange.episodes", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate", help="generate and validate an episode split")
    g.add_argument("--split", choices=EPISODE_SPLITS, required=True)
    g.add_argument("--num", type=positive_int, default=None, help=f"episodes (default {DEFAULT_EPISODE_COUNTS})")
    g.add_argument("--seed", type=non_negative_int, default=0)
    g.add_argument("--out", type=output_file, required=True)
    g.add_argument("--workers", type=positive_int, default=1, help="worker processes, one chunk at a time each")
    g.add_argument("--chunk", type=positive_int, default=DEFAULT_CHUNK, help="episodes per resumable chunk")
    g.add_argument("--scenes-dir", default=None, help="scene root holding train/ and val/ (default: shipped)")
    g.add_argument("--no-validate", action="store_true", help="skip the physics validation (debug only)")
    g.set_defaults(func=_cmd_generate)
    s = sub.add_parser("stats", help="print split statistics")
    s.add_argument("path")
    s.add_argument("--scenes-dir", default=None)
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=_cmd_stats)
    v = sub.add_parser("show", help="draw an episode over its scene (top-down map and rendered views)")
    v.add_argument("episodes", help=f"a split ({', '.join(EPISODE_SPLITS)}: the shipped file) or an episode file")
    v.add_argument("--out", type=output_dir, required=True)
    which = v.add_mutually_exclusive_group()
    which.add_argument("--episode", default=None, help="episode id")
    which.add_argument("--index", type=non_negative_int, default=None, help="position of the episode in the file")
    which.add_argument("--scene", default=None, help="the first episode on this scene (e.g. val_0003)")
    v.add_argument("--scenes-dir", default=None, help="scene root holding train/ and val/ (default: shipped)")
    v.add_argument("--no-render", action="store_true", help="only the top-down map (no Vulkan needed)")
    v.set_defaults(func=_cmd_show)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except SpecError as e:
        return cli_error(e)


if __name__ == "__main__":
    sys.exit(main())
