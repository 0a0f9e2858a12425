"""`python -m hpd_rearrange.scenes {generate,show}`.

  generate --split {train,val} [--num N] [--seed S] [--out DIR]
      Write N scenes and their index.json (default: the shipped scene folder of the split).
  show --split {train,val} --index I --out DIR [--no-render]
      Write <scene>_map.png (top-down: rooms, walls, doorways, receptacles, free space) and
      <scene>_view.png (rendered overview). To draw an episode over its scene (objects, robot
      start, goal, robot's-eye view) use `python -m hpd_rearrange.episodes show`.

Bad arguments or a bad input file: one line `error: ...` on stderr, exit status 2, nothing written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

from ..io_utils import CliParser, cli_error, non_negative_int, output_dir, positive_int
from .generator import DEFAULT_SCENE_COUNTS, generate_scene
from .spec import SCENE_SPLITS, SpecError
from .store import SceneStore, scenes_dir, write_scene_set


def _cmd_generate(args) -> int:
    num = args.num if args.num is not None else DEFAULT_SCENE_COUNTS[args.split]
    out = args.out if args.out is not None else scenes_dir(args.split)
    specs = [generate_scene(args.split, i, args.seed) for i in tqdm(range(num), desc=f"{args.split} scenes", unit="scene")]
    write_scene_set(specs, out)
    print(f"wrote {len(specs)} {args.split} scenes to {out}")
    return 0


def _cmd_show(args) -> int:
    import imageio.v3 as iio

    from .topdown import draw_topdown

    store = SceneStore(Path(args.scenes_dir)) if args.scenes_dir else SceneStore()
    ids = sorted(store.scene_ids(args.split))
    if not 0 <= args.index < len(ids):
        return cli_error(f"--index {args.index} is out of range: split {args.split!r} in {store.root} "
                         f"has {len(ids)} scenes")
    spec = store.get(ids[args.index])
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    map_path = out / f"{spec.scene_id}_map.png"
    draw_topdown(spec, str(map_path))
    written = [map_path]
    if not args.no_render:
        from .render_view import build_view_scene, render_overview

        view_path = out / f"{spec.scene_id}_view.png"
        iio.imwrite(view_path, render_overview(build_view_scene(spec), spec))
        written.append(view_path)
    for p in written:
        print(p)
    return 0


def main(argv=None) -> int:
    parser = CliParser(prog="python -m hpd_rearrange.scenes", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate", help="generate a scene set")
    g.add_argument("--split", choices=SCENE_SPLITS, required=True)
    g.add_argument("--num", type=positive_int, default=None, help=f"number of scenes (default {DEFAULT_SCENE_COUNTS})")
    g.add_argument("--seed", type=non_negative_int, default=0)
    g.add_argument("--out", type=output_dir, default=None, help="output folder (default: the shipped scenes/<split>/)")
    g.set_defaults(func=_cmd_generate)
    s = sub.add_parser("show", help="write a top-down map and a rendered overview of a scene")
    s.add_argument("--split", choices=SCENE_SPLITS, required=True)
    s.add_argument("--index", type=non_negative_int, required=True, help="scene index within the split's shipped set")
    s.add_argument("--out", type=output_dir, required=True)
    s.add_argument("--scenes-dir", default=None, help="scene root holding train/ and val/ (default: shipped)")
    s.add_argument("--no-render", action="store_true", help="only the top-down map (no Vulkan needed)")
    s.set_defaults(func=_cmd_show)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except SpecError as e:
        return cli_error(e)


if __name__ == "__main__":
    sys.exit(main())
