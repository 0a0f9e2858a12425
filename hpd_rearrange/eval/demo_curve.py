"""Success against the number of demonstrations, from evaluations of behaviour-cloning checkpoints.

    python -m hpd_rearrange.eval.demo_curve runs/eval/bc_n25/results.json runs/eval/bc_n50/results.json ... \
        --out eval/experiments/bc_pick/demo_curve.png --json eval/experiments/bc_pick/demo_curve.json

Each results.json (of `python -m hpd_rearrange.eval --checkpoint` on a BC checkpoint) gives one
point: x = the demos the checkpoint was cloned from (training + held-out trajectories, from the
result's `policy.checkpoint.demos`, or from the checkpoint file itself for results written before
that field existed), y = the success rate (%) per split and pooled. Points that share a demo count
(several training seeds) are drawn each, with a line through their mean; the JSON keeps every
point with its source.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..io_utils import atomic_write_text, cli_error
from .report import read_result


def point(path: Path) -> dict:
    doc = read_result(path)
    ck = doc["policy"].get("checkpoint")
    if not ck or ck.get("algo") != "bc":
        raise ValueError(f"{path}: policy.checkpoint is not a BC checkpoint (algo {ck and ck.get('algo')!r})")
    demos = ck.get("demos")
    if demos is None:
        from ..train.checkpoint import load_checkpoint

        demos = load_checkpoint(ck["path"]).get("demos")
        if demos is None:
            raise ValueError(f"{path}: neither the result nor {ck['path']} records the demo counts")
    summary = doc["summary"]
    return {"source": str(path), "name": doc["name"], "task": doc["config"].get("task", "main"),
            "demos": int(demos["train"]) + int(demos["val"]), "train_demos": int(demos["train"]),
            "success": {k: summary[k]["success"]["mean"] for k in summary}, "run": doc["run"]}


def plot(points: list[dict], out: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for split, (marker, line) in (("all", ("o", "-")), ("easy", ("s", "--")), ("hard", ("^", ":"))):
        pts = [(p["demos"], p["success"][split]) for p in points if split in p["success"]]
        if not pts:
            continue
        xs = sorted({x for x, _ in pts})
        means = [sum(y for x2, y in pts if x2 == x) / sum(1 for x2, _ in pts if x2 == x) for x in xs]
        (handle,) = ax.plot(xs, means, line, label=split)
        ax.scatter([x for x, _ in pts], [y for _, y in pts], marker=marker, color=handle.get_color(), s=18)
    ax.set_xlabel("demonstrations")
    ax.set_ylabel("success (%)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hpd_rearrange.eval.demo_curve", description=__doc__.split("\n")[0])
    p.add_argument("results", nargs="+", help="results.json files of BC checkpoints")
    p.add_argument("--out", required=True, help="PNG")
    p.add_argument("--json", default=None, help="the points (default: the PNG's name with .json)")
    p.add_argument("--title", default="behaviour cloning: success against demonstrations")
    args = p.parse_args(argv)
    try:
        points = sorted((point(Path(r)) for r in args.results), key=lambda q: q["demos"])
        tasks = {q["task"] for q in points}
        if len(tasks) > 1:
            raise ValueError(f"the results score different tasks {sorted(tasks)}; one curve is one task")
    except (OSError, ValueError) as e:
        return cli_error(e)
    out = Path(args.out)
    plot(points, out, args.title)
    js = Path(args.json) if args.json else out.with_suffix(".json")
    atomic_write_text(js, json.dumps({"task": points[0]["task"], "points": points}, indent=1) + "\n")
    for q in points:
        print(f"{q['demos']:5d} demos  success all {q['success']['all']:.1f}%  ({q['name']})")
    print(f"wrote {out} and {js}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
