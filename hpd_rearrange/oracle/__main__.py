"""`python -m hpd_rearrange.oracle {certify,demos,render,stats}`

  certify {--split {easy,hard,train} | --episodes FILE} [--workers K] [--limit N] [--out DIR]
      Run the expert on every episode of a split (eval/certification/<split>.json) or of an
      episode file (<out>/<file name without .json.gz>.json), e.g. freshly generated episodes.
  demos --split train --task {main,navigate,pick,place,open} --num N --obs-mode {state,depth} --out DIR
        [--workers K] [--seed S] [--chunk C] [--waypoint-obs] [--learner CKPT [--takeover-max K]]
      Successful expert rollouts in ManiSkill's trajectory format (see oracle/demos.py);
      resumable: run it again to continue. --learner: a trained checkpoint acts for the first
      U{0..K} steps of each attempt and the expert takes over from there (DAgger-style data).
  render SRC --obs-mode {state,depth} --out DIR [--workers K]
      The demos of folder SRC replayed from their start states in another observation mode (e.g.
      depth images for state demos; see oracle/demo_render.py): checked against the recorded
      states, resumable, same format. Much faster than recording them again.
  stats DIR
      Demos, attempts, the expert's success rate, steps and generation time of a demo folder.

Bad arguments or a bad split file: one line `error: ...` on stderr, exit status 2, nothing written.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..contract import TASK_NAMES
from ..io_utils import CliParser, cli_error, non_negative_int, output_dir, positive_int
from ..scenes.spec import SpecError
from .certify import DEFAULT_OUT, certify


def main(argv=None) -> int:
    parser = CliParser(prog="python -m hpd_rearrange.oracle", description=__doc__)
    sub = parser.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("certify", help="run the oracle on every episode of an evaluation split")
    which = c.add_mutually_exclusive_group(required=True)
    which.add_argument("--split", choices=("easy", "hard", "train"))
    which.add_argument("--episodes", metavar="FILE",
                       help="an episode file (e.g. fresh episodes from `episodes generate --seed …`); "
                            "results are named after it")
    c.add_argument("--workers", type=positive_int, default=2)
    c.add_argument("--limit", type=positive_int, default=None, help="only the first N episodes (a reduced run)")
    c.add_argument("--out", type=output_dir, default=DEFAULT_OUT)
    d = sub.add_parser("demos", help="record successful expert rollouts (ManiSkill trajectory format)")
    d.add_argument("--split", choices=("train", "easy", "hard"), default="train")
    d.add_argument("--task", choices=TASK_NAMES, default="main")
    d.add_argument("--num", type=positive_int, required=True)
    d.add_argument("--obs-mode", choices=("state", "depth"), default="state")
    d.add_argument("--out", type=output_dir, required=True)
    d.add_argument("--workers", type=positive_int, default=1)
    d.add_argument("--seed", type=non_negative_int, default=0)
    d.add_argument("--chunk", type=positive_int, default=10)
    d.add_argument("--waypoint-obs", action="store_true", help="also record the privileged waypoint observation")
    d.add_argument("--learner", metavar="CKPT", default=None,
                   help="a checkpoint that acts first; the expert takes over after U{0..--takeover-max} steps")
    d.add_argument("--takeover-max", type=non_negative_int, default=100)
    d.add_argument("--no-progress", action="store_true")
    r = sub.add_parser("render", help="replay a demo folder in another observation mode")
    r.add_argument("src")
    r.add_argument("--obs-mode", choices=("state", "depth"), required=True)
    r.add_argument("--out", type=output_dir, required=True)
    r.add_argument("--workers", type=positive_int, default=1)
    r.add_argument("--no-progress", action="store_true")
    st = sub.add_parser("stats", help="summarise a demo folder")
    st.add_argument("dir")
    args = parser.parse_args(argv)
    try:
        if args.cmd == "demos":
            from .demos import DemoConfig, generate_demos

            cfg = DemoConfig(split=args.split, task=args.task, num=args.num, obs_mode=args.obs_mode, out=str(args.out),
                             workers=args.workers, seed=args.seed, chunk=args.chunk, waypoint_obs=args.waypoint_obs,
                             learner=args.learner, takeover_max=args.takeover_max)
            summary = generate_demos(cfg, progress=not args.no_progress)
        elif args.cmd == "render":
            from .demo_render import render_demos

            summary = render_demos(args.src, args.out, args.obs_mode, args.workers, progress=not args.no_progress)
        elif args.cmd == "stats":
            from .demos import summarize

            summary = summarize(Path(args.dir))
        else:
            summary = certify(args.split or args.episodes, args.out, args.workers, args.limit)
    except (SpecError, ValueError) as e:
        return cli_error(e)
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
