"""python -m hpd_rearrange.train.compare RUN_DIR[=LABEL] ... --out PNG [--json JSON] [--max-steps N]

Success and return curves of several training runs side by side, from each run's `history.json`
(written by the trainer at every update): one column per task found in the runs, success on top,
mean episode return below, x = environment steps. `--json` also writes the curves as numbers.
Runs of unequal length are drawn as they are; `--max-steps N` cuts every run at N steps, to
compare them at equal steps.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..io_utils import atomic_write_text, cli_error, save_figure


def read_history(run: Path) -> list[dict]:
    path = run / "history.json"
    try:
        rows = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"{path}: no history (is {run} a training run folder?)") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(rows, list) or not all(isinstance(r, dict) and "step" in r for r in rows):
        raise ValueError(f"{path}: expected a list of per-update records with a 'step' field")
    return rows


def _number(value) -> float:
    return float("nan") if value is None else float(value)  # None: no episode of the task had ended yet


def curves(rows: list[dict], max_steps: int | None = None) -> dict[str, dict[str, list[float]]]:
    """{task: {"step": [...], "success": [...], "return": [...]}} from a run's history (the records
    up to `max_steps` environment steps, if given)."""
    out: dict[str, dict[str, list[float]]] = {}
    for r in rows:
        if max_steps is not None and r["step"] > max_steps:
            break
        for task, value in (r.get("success") or {}).items():
            c = out.setdefault(task, {"step": [], "success": [], "return": []})
            c["step"].append(float(r["step"]))
            c["success"].append(_number(value))
            c["return"].append(_number((r.get("return") or {}).get(task)))
    return out


def plot(runs: dict[str, dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    tasks = sorted({t for c in runs.values() for t in c})
    fig, axes = plt.subplots(2, len(tasks), figsize=(4.2 * len(tasks), 6.4), squeeze=False)
    for j, task in enumerate(tasks):
        for label, c in runs.items():
            if task in c:
                axes[0][j].plot(c[task]["step"], c[task]["success"], label=label)
                axes[1][j].plot(c[task]["step"], c[task]["return"], label=label)
        axes[0][j].set_title(task)
        axes[0][j].set_ylim(-0.02, 1.02)
        axes[0][j].set_ylabel("success (last 100 episodes)")
        axes[1][j].set_ylabel("mean episode return")
        axes[1][j].set_xlabel("environment steps")
        for ax in (axes[0][j], axes[1][j]):
            ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1000:.0f}k"))
        axes[0][j].legend(fontsize=8)
    save_figure(fig, out, dpi=110)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hpd_rearrange.train.compare", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="run folders, each optionally =LABEL")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--json", help="also write the curves as JSON here")
    p.add_argument("--max-steps", type=int, help="cut every run at this many environment steps")
    args = p.parse_args(argv)
    runs = {}
    try:
        for spec in args.runs:
            path, _, label = spec.partition("=")
            runs[label or Path(path).name] = curves(read_history(Path(path)), args.max_steps)
    except ValueError as e:
        return cli_error(e)
    plot(runs, Path(args.out))
    if args.json:  # NaN (no episode yet) as null: strict JSON
        plain = {r: {t: {k: [None if v != v else v for v in vs] for k, vs in c.items()} for t, c in tasks.items()}
                 for r, tasks in runs.items()}
        atomic_write_text(args.json, json.dumps(plain, indent=1))
    print(f"wrote {args.out}" + (f" and {args.json}" if args.json else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
