"""python -m hpd_rearrange.eval.alignment [--episodes-limit K] [--seeds S] [--workers N] [--out DIR]

Reward alignment: does each task's dense reward rank the oracle expert clearly above the random
policy? For the main task and every sub-skill, both policies are scored on the same evaluation
episodes (`evaluate()`, the sub-skill start states for sub-skills) and the table gives their mean
episode return and success side by side, with the return gap in units of the random policy's
return std. A task whose expert does not earn clearly more than chance has a reward that a learner
cannot be expected to follow. Writes `<out>/alignment.md` and `alignment.json`; every
evaluation's own results stay under `<out>/<policy>-<task>/`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..contract import TASK_NAMES
from ..io_utils import atomic_write_text, cli_error, non_negative_int, positive_int
from .metrics import mean_std
from .splits import EVAL_SPLITS


def _returns(doc: dict) -> list[float]:
    return [float(e["episode_return"]) for e in doc["episodes"]]


def _mean_std(xs: list[float]) -> tuple[float, float]:
    m = mean_std(xs)
    return m["mean"], m["std"] or 0.0  # one episode: no spread


def alignment_row(task: str, oracle: dict, random: dict) -> dict:
    (om, osd), (rm, rsd) = _mean_std(_returns(oracle)), _mean_std(_returns(random))
    return {"task": task, "episodes": len(oracle["episodes"]),
            "oracle_return": om, "oracle_return_std": osd, "random_return": rm, "random_return_std": rsd,
            # the evaluator's summaries are in percent
            "oracle_success": oracle["summary"]["all"]["success"]["mean"],
            "random_success": random["summary"]["all"]["success"]["mean"],
            "gap_in_random_std": (om - rm) / rsd if rsd > 0 else float("inf")}


def to_markdown(rows: list[dict], note: str) -> str:
    lines = ["# Reward alignment: oracle expert vs random policy", "", note, "",
             "| task | episodes | oracle return | random return | gap (random std) | oracle success % | random success % |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['task']} | {r['episodes']} | {r['oracle_return']:.2f} ± {r['oracle_return_std']:.2f} | "
                     f"{r['random_return']:.2f} ± {r['random_return_std']:.2f} | {r['gap_in_random_std']:.1f} | "
                     f"{r['oracle_success']:.1f} | {r['random_success']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hpd_rearrange.eval.alignment", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", nargs="+", default=list(TASK_NAMES), choices=TASK_NAMES)
    p.add_argument("--splits", nargs="+", default=list(EVAL_SPLITS), choices=EVAL_SPLITS)
    p.add_argument("--episodes-limit", type=positive_int, default=10, help="first K episodes per split (default 10)")
    p.add_argument("--seeds", type=positive_int, default=1)
    p.add_argument("--seed-offset", type=non_negative_int, default=0)
    p.add_argument("--workers", type=non_negative_int, default=2)
    p.add_argument("--out", default="eval/experiments/reward_alignment")
    args = p.parse_args(argv)
    from .evaluation import EvalConfig, evaluate

    out = Path(args.out)
    rows = []
    try:
        for task in args.tasks:
            docs = {}
            for policy in ("oracle", "random"):
                cfg = EvalConfig(policy=policy, task=task, splits=args.splits, seeds=args.seeds,
                                 seed_offset=args.seed_offset, episodes_limit=args.episodes_limit,
                                 workers=args.workers, out=str(out / f"{policy}-{task}"), progress=False)
                docs[policy] = evaluate(cfg)
            rows.append(alignment_row(task, docs["oracle"], docs["random"]))
            print(f"{task}: oracle {rows[-1]['oracle_return']:.2f}, random {rows[-1]['random_return']:.2f}",
                  file=sys.stderr)
    except ValueError as e:
        return cli_error(e)
    note = (f"Each policy on the first {args.episodes_limit} episodes of {' and '.join(args.splits)}, "
            f"{args.seeds} seed(s) from {args.seed_offset}; mean ± std of the episode return over those episodes "
            "(a reduced evaluation). Sub-skills start from their own start states on the same episodes.")
    atomic_write_text(out / "alignment.json", json.dumps({"note": note, "rows": rows}, indent=1))
    atomic_write_text(out / "alignment.md", to_markdown(rows, note))
    print(f"wrote {out}/alignment.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
