"""python -m hpd_rearrange.eval --policy {random,oracle,checkpoint} [--checkpoint PATH] [options]

Scores a policy on the leaderboard's easy (100) and hard (200) episodes, every episode, over
--seeds seeds (default 3), in --workers CPU processes, and writes <out>/results.md (the paper's
Table III layout plus stage progress, steps of successful episodes and collisions) and
<out>/results.json (everything, with the checkpoint, split and code hashes). Default out:
runs/eval/<name>.

--task {navigate,pick,place,open} scores a sub-skill instead: its start states drawn from the same
episodes (the sub-skill's own budget and success rule), in the same tables.

Quick runs: --splits easy, --episodes-limit K (first K episodes per split), --seeds 1. Such a
run is labelled "reduced" in its outputs. --max-steps shortens the 1500-step horizon (tests).

  python -m hpd_rearrange.eval --policy random
  python -m hpd_rearrange.eval --policy oracle --video 1
  python -m hpd_rearrange.eval --policy oracle --task pick --seeds 1
  python -m hpd_rearrange.eval --checkpoint runs/ssd_easy/checkpoints/last.pt --name "SSD (Easy)"
  python -m hpd_rearrange.eval --pin-splits      # record the current split files' hashes in eval/splits.json

The map-based system's SAC checkpoints (`env_kind: mapmm`) are scored in Table I's layout by the
`mapmm` sub-command, the same as `python -m hpd_rearrange.mapmm eval` (see its --help):

  python -m hpd_rearrange.eval mapmm --task task1 --checkpoint runs/mapmm_task1_ssd/checkpoints/last.pt

A stopped evaluation resumes: finished episodes are appended to <out>/.partial.jsonl as they end,
and the same command again runs only the rest (records made with other settings are discarded).

Exit status: 0 done, 2 bad input (checkpoint, split, options; nothing written), 1 a failure
while running episodes (nothing written).
"""

from __future__ import annotations

import argparse
import os
import sys

from ..config import ConfigError
from ..contract import TASK_NAMES
from ..scenes.spec import SpecError
from ..train.checkpoint import CheckpointError
from .splits import EVAL_SPLITS, SplitHashError


def parse_args(argv: list[str] | None = None):
    p = argparse.ArgumentParser(prog="python -m hpd_rearrange.eval", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="main", choices=TASK_NAMES,
                   help="the main task (default) or a sub-skill, from the splits' episodes")
    p.add_argument("--policy", choices=("random", "oracle", "checkpoint"),
                   help="what to evaluate (default: checkpoint when --checkpoint is given)")
    p.add_argument("--checkpoint", help="a training checkpoint (python -m hpd_rearrange.train)")
    p.add_argument("--name", help="row name in the tables (default: the policy, or the checkpoint's run folder)")
    p.add_argument("--splits", nargs="+", default=list(EVAL_SPLITS), choices=EVAL_SPLITS)
    p.add_argument("--seeds", type=int, default=3, help="number of seeds (default 3)")
    p.add_argument("--seed-offset", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--episodes-limit", type=int, help="only the first K episodes of each split (reduced run)")
    p.add_argument("--max-steps", type=int, help="horizon override for tests and smoke runs (reduced run)")
    p.add_argument("--grasp-mode", default="magic", choices=("magic", "physical"))
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                   help="CPU worker processes (0: this process); default min(2, CPUs)")
    p.add_argument("--video", type=int, default=0, metavar="N", help="record N episodes per split as mp4")
    p.add_argument("--out", help="results folder (default runs/eval/<name>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--pin-splits", action="store_true",
                   help="write eval/splits.json with the current split files' hashes and exit")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["mapmm"]:
        from ..mapmm.__main__ import main as mapmm_main

        return mapmm_main(["eval", *argv[1:]])
    args = parse_args(argv)
    if args.pin_splits:
        from .splits import pin_splits, pins_path

        try:
            pins = pin_splits()
        except SpecError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        for name, pin in pins.items():
            print(f"{name}: {pin['file']} sha256 {pin['sha256']} ({pin['episodes']} episodes)")
        print(f"wrote {pins_path()}")
        return 0
    from .evaluation import EvalConfig, evaluate
    from .report import describe_run, fmt

    policy = args.policy or ("checkpoint" if args.checkpoint else "random")
    try:
        cfg = EvalConfig(policy=policy, task=args.task, checkpoint=args.checkpoint, name=args.name, splits=args.splits,
                         seeds=args.seeds, seed_offset=args.seed_offset, episodes_limit=args.episodes_limit,
                         max_steps=args.max_steps, grasp_mode=args.grasp_mode, workers=args.workers,
                         video=args.video, out=args.out, progress=not args.no_progress)
        doc = evaluate(cfg)
    except (ValueError, ConfigError, CheckpointError, SpecError, SplitHashError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: no results written; the finished episodes are kept in <out>/.partial.jsonl and the "
              "same command continues from them", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - an episode failed; say so plainly
        print(f"error while evaluating (nothing written): {e}", file=sys.stderr)
        return 1
    s = doc["summary"]
    print(f"{doc['name']} ({describe_run(doc)})")
    print("  success %: " + ", ".join(f"{g} {fmt(s[g]['success'])}" for g in s))
    print(f"  wrote {doc['out_dir']}/results.md and results.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
