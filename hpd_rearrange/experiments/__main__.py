"""python -m hpd_rearrange.experiments {run,report,list,progress}

  run {tab1,tab2,tab4,all,ssd_state} [--seeds 3] [--parallel 1] [--resume] [--root runs/experiments]
      [--only RUN [RUN ...]] [--stop-at STEPS [--segments DIR]]
      Train and evaluate every run of the table (plan.py) that is not done yet (with --only: the
      named runs and the priors they fine-tune from, e.g. --only ssd_task1_s2): finished runs
      are never redone, stopped ones continue from their last checkpoint (--resume is the
      default behaviour and may be given for clarity). SIGINT / SIGTERM stop the trainings at a
      checkpoint; the same command continues. tab1, tab2 and tab4 are the map-based system's
      tables (results in eval/mapmm/results); all is the three as one queue, seed by seed (every
      cell gets its first seed before any cell its second; plan.py); ssd_state is issue 12's controls on the benchmark
      (state mode, reduced scale; results in eval/experiments/ssd_state/results).
      --stop-at STEPS: segments for machines whose session is shorter than a run — each training
      stops with a checkpoint at STEPS env steps and that checkpoint is scored into DIR/<run>/
      (default: eval/mapmm/segments/step<STEPS>; `report --results DIR --out DIR` makes its
      tables); the same command without --stop-at, or with a later step, goes on from there.
  report [mapmm|segments|ssd_state] [--seeds 3] [--out DIR]
      mapmm (the default): TABLES.md, tables.json and curves.png from the stored results, into
      eval/mapmm; eval/mapmm/table_notes.md, if present, becomes the Notes section.
      segments: Table II's fine-tunes at every scored segment (eval/mapmm/segments/step<N>/, step0/:
      the priors before fine-tuning): TRAJECTORY.md, trajectory.json and trajectory.png, into
      eval/mapmm/segments (segment_report.py).
      ssd_state: TABLE.md, table.json and curves.png into eval/experiments/ssd_state (its
      notes.md, if present, becomes the Notes section).
  list {tab1,tab2,tab4,all,ssd_state} [--seeds 3]
      The table's runs and their state (trained / evaluated / checkpoint step).
  progress {tab1,tab2,tab4,all,ssd_state} [--seeds 3] [--out eval/mapmm/progress]
      For the runs still training: the training curve so far into <out>/<run>_curve_in_progress.json
      (small enough for git) and one status line each; evaluated runs lose that file (their curve
      is in the results).

Bad arguments: one `error:` line, exit 2.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..io_utils import CliParser, cli_error, data_root, positive_int
from .plan import STATE_METHODS, TAB1_METHODS, TABLES, plan, select


def _results_root(table: str) -> Path:
    if table == "segments":
        return data_root() / "eval" / "mapmm" / "segments"
    if table == "ssd_state":
        return data_root() / "eval" / "experiments" / "ssd_state" / "results"
    return data_root() / "eval" / "mapmm" / "results"


def _labels(runs) -> dict[str, str]:
    """Row names stored with each run's evaluation (the report uses its own table labels)."""
    out = {}
    for r in runs:
        method = r.name.split("_")[0]
        if r.system == "bench":
            out[r.name] = STATE_METHODS[r.name.split("_")[1]][1]
        elif r.prior is not None or "_wo_" in r.name:
            out[r.name] = r.name
        else:
            out[r.name] = TAB1_METHODS.get(method, r.name)
    return out


def main(argv: list[str] | None = None) -> int:
    p = CliParser(prog="python -m hpd_rearrange.experiments", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("table", choices=TABLES)
    r.add_argument("--seeds", type=positive_int, default=3)
    r.add_argument("--parallel", type=positive_int, default=1,
                   help="jobs at once: trainings and scorings of trained runs (one per core)")
    r.add_argument("--threads", type=positive_int, default=None,
                   help="torch threads per training (default: the config's, 1); e.g. one run on two cores: "
                        "--parallel 1 --threads 2")
    r.add_argument("--resume", action="store_true", help="(the default) continue stopped runs")
    r.add_argument("--root", default="runs/experiments")
    r.add_argument("--results", default=None, help="default: eval/mapmm/results")
    r.add_argument("--only", nargs="+", default=None, metavar="RUN",
                   help="these runs of the table (and their priors) only; names as `list` prints them")
    r.add_argument("--stop-at", type=positive_int, default=None, metavar="STEPS",
                   help="stop each training at STEPS env steps and score that checkpoint (a segment)")
    r.add_argument("--segments", default=None, help="where segment scores go (default: eval/mapmm/segments/step<STEPS>)")
    rep = sub.add_parser("report")
    rep.add_argument("table", nargs="?", default="mapmm", choices=("mapmm", "segments", "ssd_state"))
    rep.add_argument("--seeds", type=positive_int, default=3)
    rep.add_argument("--out", default=None, help="default: eval/mapmm (segments: the segments folder)")
    rep.add_argument("--results", default=None)
    ls = sub.add_parser("list")
    ls.add_argument("table", choices=TABLES)
    ls.add_argument("--seeds", type=positive_int, default=3)
    ls.add_argument("--root", default="runs/experiments")
    ls.add_argument("--results", default=None)
    pr = sub.add_parser("progress")
    pr.add_argument("table", choices=TABLES)
    pr.add_argument("--seeds", type=positive_int, default=3)
    pr.add_argument("--root", default="runs/experiments")
    pr.add_argument("--results", default=None)
    pr.add_argument("--out", default=None, help="default: the results folder's ../progress")
    args = p.parse_args(argv)
    results = Path(args.results) if args.results else _results_root(args.table)
    seeds = list(range(args.seeds))
    try:
        if args.cmd == "report" and args.table == "ssd_state":
            from .state_report import write_state_report

            out = Path(args.out) if args.out else results.parent
            notes_file = out / "notes.md"
            write_state_report(results, out, seeds, notes_file.read_text() if notes_file.is_file() else "")
            print(f"wrote {out / 'TABLE.md'}, {out / 'table.json'} and {out / 'curves.png'}")
            return 0
        if args.cmd == "report" and args.table == "segments":
            from .segment_report import write_segment_report

            out = Path(args.out) if args.out else results
            write_segment_report(results, out, seeds)
            print(f"wrote {out / 'TRAJECTORY.md'}, {out / 'trajectory.json'} and {out / 'trajectory.png'}")
            return 0
        if args.cmd == "report":
            from .report import FIGURES, REPORT_COMMAND, write_report

            out = Path(args.out) if args.out else results.parent
            notes_file = out / "table_notes.md"
            command = REPORT_COMMAND + (
                f" --seeds {args.seeds}" if args.seeds != 3 else "") + (
                f" --results {args.results}" if args.results else "") + (f" --out {args.out}" if args.out else "")
            write_report(results, out, seeds, notes_file.read_text() if notes_file.is_file() else "", command)
            drawn = [str(out / name) for name in FIGURES.values() if (out / name).is_file()]
            print(f"wrote {out / 'TABLES.md'}, {out / 'tables.json'}"
                  + (f" and {', '.join(drawn)}" if drawn else " (no training curves to draw)"))
            return 0
        from .queue import Paths, Queue, evaluated, trained, write_progress

        paths = Paths(Path(args.root), results)
        runs = plan(args.table, seeds)
        if args.cmd == "progress":
            out = Path(args.out) if args.out else results.parent / "progress"
            lines = write_progress(paths, runs, out)
            print("\n".join(lines) if lines else f"no run of {args.table} is training under {args.root}")
            return 0
        if args.cmd == "list":
            for run in runs:
                ck = paths.checkpoint(run)
                step = "-"
                if ck.is_file():
                    from ..train.checkpoint import load_checkpoint

                    step = str(load_checkpoint(ck)["step"])
                done, scored = trained(paths, run), evaluated(paths, run)
                note = "  (results kept; its training folder is not here)" if scored and not done else ""
                print(f"{run.name:36s} trained={done!s:5s} evaluated={scored!s:5s} step={step}{note}")
            return 0
        priors = {r.prior for r in runs if r.prior}  # of the whole plan, also under --only
        if args.only:
            runs = select(runs, args.only)
        segments = None
        if args.stop_at is not None and args.table == "ssd_state":
            raise ValueError(f"--stop-at {args.stop_at}: segments are for the map-based tables' SAC runs, not "
                             "ssd_state's PPO runs")
        if args.stop_at is not None:
            segments = Path(args.segments) if args.segments else results.parent / "segments" / f"step{args.stop_at}"
        elif args.segments:
            raise ValueError(f"--segments {args.segments}: only with --stop-at")
        return Queue(runs, paths, _labels(runs), parallel=args.parallel, priors=priors, stop_at=args.stop_at,
                     segments=segments, threads=args.threads).run()
    except ValueError as e:
        return cli_error(e)


if __name__ == "__main__":
    sys.exit(main())
