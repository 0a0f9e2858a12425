"""`python -m hpd_rearrange.scenes {generate,show}`.

  generate --split {train,val} [--num N] [--seed S] [--out DIR]
      Write N scenes and their index.json (default: the shipped scene folder of the split).
  show --split {train,val} --index I --out DIR [--episode ID | --difficulty {easy,hard}]
      Write <scene>_map.png (top-down: rooms, walls, doorways, receptacles, free space, and an
      episode's objects, robot start and goal) and <scene>_view.png / <scene>_robot.png
      (rendered overview and robot's-eye view). The episode shown is --episode, else the first
      shipped episode of that scene (easy split, or hard with --difficulty hard).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

from .generator import DEFAULT_SCENE_COUNTS, generate_scene
from .spec import SCENE_SPLITS
from .store import SceneStore, scenes_dir, write_scene_set


def _cmd_generate(args) -> int:
    num = args.num if args.num is not None else DEFAULT_SCENE_COUNTS[args.split]
    out = Path(args.out) if args.out else scenes_dir(args.split)
    specs = [generate_scene(args.split, i, args.seed) for i in tqdm(range(num), desc=f"{args.split} scenes", unit="scene")]
    write_scene_set(specs, out)
    print(f"wrote {len(specs)} {args.split} scenes to {out}")
    return 0


def _find_episode(scene_id: str, episode_id: str | None, difficulty: str):
    from ..episodes.store import load_split

    splits = ["train", "easy", "hard"] if episode_id else (["train"] if scene_id.startswith("train") else [difficulty])
    for split in splits:
        try:
            ds = load_split(split)
        except Exception as e:  # noqa: BLE001 - a missing split only means no episode overlay
            print(f"note: no episode overlay from split {split!r}: {e}", file=sys.stderr)
            continue
        for ep in ds.episodes:
            if (episode_id and ep.episode_id == episode_id) or (not episode_id and ep.scene_id == scene_id):
                return ep
    if episode_id:
        raise SystemExit(f"episode {episode_id!r} not found in the shipped splits")
    return None


def _cmd_show(args) -> int:
    import imageio.v3 as iio

    from .topdown import draw_topdown

    store = SceneStore(Path(args.scenes_dir)) if args.scenes_dir else SceneStore()
    ids = sorted(store.scene_ids(args.split))
    if not 0 <= args.index < len(ids):
        raise SystemExit(f"--index {args.index} is out of range: split {args.split!r} has {len(ids)} scenes")
    spec = store.get(ids[args.index])
    episode = _find_episode(spec.scene_id, args.episode, args.difficulty)
    if episode is not None and episode.scene_id != spec.scene_id:
        spec = store.get(episode.scene_id, episode.scene_hash)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    map_path = out / f"{spec.scene_id}_map.png"
    draw_topdown(spec, str(map_path), episode=episode)
    written = [map_path]
    if not args.no_render:
        from .render_view import build_view_scene, render_overview, render_robot_view

        scene = build_view_scene(spec, episode)
        view_path = out / f"{spec.scene_id}_view.png"
        iio.imwrite(view_path, render_overview(scene, spec))
        written.append(view_path)
        if episode is not None:
            robot_path = out / f"{spec.scene_id}_robot.png"
            iio.imwrite(robot_path, render_robot_view(scene, episode))
            written.append(robot_path)
    for p in written:
        print(p)
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hpd_rearrange.scenes", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate", help="generate a scene set")
    g.add_argument("--split", choices=SCENE_SPLITS, required=True)
    g.add_argument("--num", type=int, default=None, help=f"number of scenes (default {DEFAULT_SCENE_COUNTS})")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--out", default=None, help="output folder (default: the shipped scenes/<split>/)")
    g.set_defaults(func=_cmd_generate)
    s = sub.add_parser("show", help="write a top-down map and rendered views of a scene")
    s.add_argument("--split", choices=SCENE_SPLITS, required=True)
    s.add_argument("--index", type=int, required=True, help="scene index within the split's shipped set")
    s.add_argument("--out", required=True)
    s.add_argument("--episode", default=None, help="episode id to overlay (default: first of this scene)")
    s.add_argument("--difficulty", choices=["easy", "hard"], default="easy")
    s.add_argument("--scenes-dir", default=None, help="scene root holding train/ and val/ (default: shipped)")
    s.add_argument("--no-render", action="store_true", help="only the top-down map (no Vulkan needed)")
    s.set_defaults(func=_cmd_show)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
