"""Issue 12's controls on the benchmark (`experiments run ssd_state`): SSD against the same loop
with λ = 0 and end-to-end PPO, state mode, reduced scale.

`write_state_report(results, out, seeds)` reads each run's evaluation (`<run>/main.json`, the
evaluator's results.json on the easy split) and training curve (`<run>/curve.json`) and writes
`TABLE.md`, `table.json` (per method the per-seed numbers, with each run's checkpoint, config and
code hashes) and `curves.png` (mean ± std over seeds of the main task's training success and
return and of the sub-skills' training success) into `out`.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..eval.metrics import mean_std
from ..io_utils import atomic_write_text, save_figure
from .plan import STATE_METHODS, state_run
from .report import config_hash

LABEL = "state mode (privileged positions, no images), reduced scale"
STAGES = ("reached_object", "picked", "reached_goal", "placed")  # easy episodes open nothing
SUBSKILLS = ("navigate", "pick", "place", "open")
# training success and return at the end of a run: the mean of its last TAIL log points
TAIL = 10


def _read(path: Path) -> dict | None:
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from None


def _tail(values: list | None) -> float | None:
    vals = [v for v in (values or [])[-TAIL:] if v is not None]
    return sum(vals) / len(vals) if vals else None


def _seed_record(results: Path, name: str) -> dict | None:
    doc, curve = _read(results / name / "main.json"), _read(results / name / "curve.json")
    if doc is None or curve is None:
        return None
    try:
        easy = doc["summary"]["easy"]
        ck = doc["policy"]["checkpoint"]
    except (KeyError, TypeError):
        raise ValueError(f"{results / name / 'main.json'}: not an evaluation of a checkpoint on the easy split") from None
    per_ep = easy["per_episode"]
    return {
        "run": name,
        "episodes": easy["episodes"],
        "success": easy["success"]["mean"],
        **{s: easy["stages"][s]["mean"] for s in STAGES},
        "base_collisions": per_ep["base_collisions"]["mean"],
        "arm_collisions": per_ep["arm_collisions"]["mean"],
        "step": ck["step"],
        "checkpoint_sha256": ck["sha256"],
        "config_sha256": config_hash(ck["config"]),
        "code": doc["code"],
        "train_success_end": {t: _tail(curve["success"].get(t)) for t in ("main", *SUBSKILLS)},
        "train_return_end": {t: _tail(curve["return"].get(t)) for t in ("main", *SUBSKILLS)},
    }


NUMBERS = ("success", *STAGES, "base_collisions", "arm_collisions")


def build(results: Path, seeds: list[int]) -> dict:
    """{method: {"label", "seeds": [per-seed records], <number>: mean_std, ...}} for the methods with a result."""
    out = {}
    for m, (_, label) in STATE_METHODS.items():
        recs = [r for r in (_seed_record(results, state_run(m, s).name) for s in seeds) if r is not None]
        if not recs:
            continue
        row = {"label": label, "seeds": recs}
        for k in NUMBERS:
            row[k] = mean_std([r[k] for r in recs])
        row["train_success_end"] = {t: mean_std([r["train_success_end"][t] for r in recs])
                                    for t in ("main", *SUBSKILLS)}
        row["train_return_end"] = {"main": mean_std([r["train_return_end"]["main"] for r in recs])}
        out[m] = row
    return out


def _fmt(ms: dict, digits: int = 1) -> str:
    if ms["mean"] is None:
        return "–"
    text = f"{ms['mean']:.{digits}f}"
    return text + (f" ± {ms['std']:.{digits}f}" if ms["std"] is not None else "")


def markdown(t: dict, seeds: list[int], notes: str = "") -> str:
    steps = sorted({r["step"] for row in t.values() for r in row["seeds"]})
    eps = sorted({r["episodes"] for row in t.values() for r in row["seeds"]})
    lines = [
        "# SSD against its controls on the benchmark",
        "",
        f"**{LABEL[0].upper() + LABEL[1:]}.** Main-task success on the first {', '.join(map(str, eps)) or '–'} "
        f"episodes of the easy evaluation split (deterministic actions, 1 evaluation seed), mean ± std over "
        f"training seeds; each run trained for {', '.join(f'{s:,}' for s in steps) or '–'} environment steps "
        f"on the easy training episodes. Regenerate with `python -m hpd_rearrange.experiments report ssd_state` "
        f"(runs: `python -m hpd_rearrange.experiments run ssd_state --seeds {len(seeds)}`).",
        "",
        "| Method | seeds | success % | reached object % | picked % | reached goal % | placed % | base collisions / ep "
        "| arm collisions / ep |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in t.values():
        cells = [_fmt(row[k]) for k in NUMBERS]
        lines.append(f"| {row['label']} | {len(row['seeds'])} | " + " | ".join(cells) + " |")
    lines += ["", f"Training, the mean of the last {TAIL} log points (each the last 100 episodes of a task): "
              "success of each task trained and the main task's episode return.", "",
              "| Method | main success | main return | navigate | pick | place | open |",
              "|---|---|---|---|---|---|---|"]
    for row in t.values():
        s = row["train_success_end"]
        lines.append(f"| {row['label']} | {_fmt(s['main'], 2)} | {_fmt(row['train_return_end']['main'], 2)} | "
                     + " | ".join(_fmt(s[k], 2) for k in SUBSKILLS) + " |")
    lines += ["", "![training curves](curves.png)", ""]
    if notes:
        lines += ["## Notes", "", notes.strip(), ""]
    return "\n".join(lines)


def _stack(curves: list[dict], key: str, task: str):
    import numpy as np

    series = [c[key].get(task) for c in curves]
    series = [s for s in series if s]
    if not series:
        return None, None
    n = min(len(s) for s in series)
    steps = np.asarray(curves[0]["step"][:n], dtype=float)
    vals = np.asarray([[np.nan if v is None else v for v in s[:n]] for s in series], dtype=float)
    seen = ~np.isnan(vals).all(0)
    return steps[seen], vals[:, seen]


def plot(results: Path, seeds: list[int], path: Path) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.ticker import FuncFormatter

    panels = [("success", "main", "main task: success"), ("return", "main", "main task: episode return"),
              *[("success", t, f"{t}: success") for t in SUBSKILLS]]
    fig, axes = plt.subplots(2, 3, figsize=(15, 7.6))
    drawn = False
    for i, (m, (_, label)) in enumerate(STATE_METHODS.items()):
        curves = [c for c in (_read(results / state_run(m, s).name / "curve.json") for s in seeds) if c]
        if not curves:
            continue
        drawn = True
        for ax, (key, task, _) in zip(axes.flat, panels, strict=True):
            steps, vals = _stack(curves, key, task)
            if steps is None:
                continue
            mu = np.nanmean(vals, 0)
            sd = np.nanstd(vals, 0)
            ax.plot(steps, mu, color=f"C{i}", label=f"{label} ({len(curves)} seed{'s' if len(curves) > 1 else ''})")
            ax.fill_between(steps, mu - sd, mu + sd, color=f"C{i}", alpha=0.2)
    if not drawn:
        plt.close(fig)
        return False
    for ax, (key, _, title) in zip(axes.flat, panels, strict=True):
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1000:g}k"))
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("environment steps")
        ax.set_ylabel("last 100 episodes" if key == "success" else "mean of last 100 episodes")
        if key == "success":
            ax.set_ylim(-0.02, 1.02)
    axes.flat[0].legend(fontsize=8)
    fig.suptitle(f"SSD and its controls on the benchmark, training curves — {LABEL}; mean ± std over seeds",
                 fontsize=11)
    save_figure(fig, path, dpi=90)
    return True


def write_state_report(results: Path, out: Path, seeds: list[int], notes: str = "") -> dict:
    t = build(results, seeds)
    atomic_write_text(out / "TABLE.md", markdown(t, seeds, notes))
    atomic_write_text(out / "table.json", json.dumps({"label": LABEL, "methods": t}, indent=1) + "\n")
    plot(results, seeds, out / "curves.png")
    return t
