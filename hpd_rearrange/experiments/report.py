"""`python -m hpd_rearrange.experiments report`: Tables I, II and IV from the stored results.

Reads only <results> (eval/mapmm/results/<run>/<task>.json and curve.json, written by the queue),
so the tables regenerate without any checkpoint. Writes <out>/TABLES.md (the paper's layout, our
rows beside the paper's, which come from a different robot — Husky + UR5 — and simulator —
Gazebo), <out>/tables.json (per cell: the summary, the seeds and runs it pools, each run's config
hash and code version), <out>/curves.png (Table I's methods: main-task training success and IK
failures per episode, mean ± std over seeds) and <out>/curves_tab2.png (Table II's fine-tunes:
the new task's training success and return). A cell with fewer than 3 seeds says how many.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from ..io_utils import atomic_write_text, flatten_dict, save_figure
from ..mapmm.metrics import METRICS, episode_metrics, summarize_runs
from .plan import FINETUNE, OTHER, SUBSKILL_LABELS, TAB1_METHODS, TASKS, RunSpec, tab1_run, tab2_run, tab4_run

# The paper's numbers (Tables I, II, IV): (AIKF, ABC, TCR, PSR) means per task; None: not reported.
PAPER_TAB1 = {
    "End-to-End MM": {"task1": (None, None, 0, 0), "task2": (None, None, 0, 0)},
    "BHyRL": {"task1": (6.46, 0.93, 47, 36), "task2": (12.06, 2.77, 21, 19)},
    "N²M²": {"task1": (5.96, 0.88, 56, 48), "task2": (11.29, 2.16, 29, 17)},
    "N²M² + SSD": {"task1": (3.37, 0.26, 83, 77), "task2": (8.78, 1.27, 57, 42)},
}
PAPER_TAB2 = {
    "N²M² + SSD (Task-specific)": {"task1": (3.37, 0.26, 83, 77), "task2": (8.78, 1.27, 57, 42)},
    "N²M² + SSD (Task 1) + RL (Task 2)": {"task1": (8.94, 2.15, 44, 31), "task2": (8.72, 1.36, 56, 38)},
    "N²M² + SSD (Task 2) + RL (Task 1)": {"task1": (4.36, 0.46, 80, 74), "task2": (11.80, 2.39, 36, 29)},
    "N²M² + SSD (Task 1) + RL&KL (Task 2)": {"task1": (4.57, 0.82, 72, 63), "task2": (12.79, 2.46, 31, 19)},
    "N²M² + SSD (Task 2) + RL&KL (Task 1)": {"task1": (7.25, 1.14, 50, 39), "task2": (9.14, 1.98, 45, 38)},
    "N²M² + SSD (Task 1) + SPD (Task 2)": {"task1": (3.17, 0.07, 85, 78), "task2": (11.43, 1.58, 37, 30)},
    "N²M² + SSD (Task 2) + SPD (Task 1)": {"task1": (5.85, 0.78, 58, 43), "task2": (8.85, 0.76, 58, 45)},
}
PAPER_TAB4 = {
    "w/o navigation": (8.69, 1.30, 56, 41), "w/o obstacle avoidance": (9.57, 1.84, 52, 37),
    "w/o picking": (8.80, 1.39, 56, 40), "w/o placing": (8.94, 1.40, 55, 39), "w/o opening": (9.92, 1.33, 54, 38),
    "all sub-skills": (8.78, 1.27, 57, 42),
}
SEEDS_PER_CELL = 3
REPORT_COMMAND = "python -m hpd_rearrange.experiments report"  # TABLES.md names how to regenerate it
IK_WINDOW = 50  # log points the IK-failure curves are averaged over


def task_label(t: str) -> str:
    return t.replace("task", "Task ")


def config_hash(cfg: dict) -> str:
    """Short digest of a run's training config, stored with each table cell."""
    return hashlib.sha256(json.dumps(cfg, sort_keys=True).encode()).hexdigest()[:16]


def _load(results: Path, run: str, task: str) -> dict | None:
    path = results / run / f"{task}.json"
    if not path.is_file():
        return None
    doc = json.loads(path.read_text())
    if "runs" not in doc or not doc["runs"]:
        raise ValueError(f"{path}: field 'runs' is missing or empty")
    return doc


# Config fields that differ between the seeds of one cell by design.
PER_SEED_FIELDS = ("seed", "mapmm.seed", "env.seed", "finetune.prior")
# Where and how a run was executed, not what was trained: they may differ between the seeds of a
# cell, and between the resumes of one run (`experiments run --threads`). Like a change of CPU,
# they change floating-point paths, not the experiment.
EXECUTION_FIELDS = ("torch_threads", "device")


def config_differences(a: dict, b: dict) -> list[tuple[str, object, object]]:
    """(dotted field, value in a, value in b) for the fields set in both training configs to
    different values, apart from the per-seed ones, the execution ones and `log.*` (a field only one
    has was added to the code between the runs)."""
    fa, fb = flatten_dict(a), flatten_dict(b)
    ignored = PER_SEED_FIELDS + EXECUTION_FIELDS
    return [(k, fa[k], fb[k]) for k in sorted(fa.keys() & fb.keys())
            if fa[k] != fb[k] and k not in ignored and not k.startswith("log.")]


def cell(results: Path, specs: list[RunSpec], task: str) -> dict | None:
    """Pool the runs (one per seed, as planned) that have an evaluation on `task`; they must have been trained
    with the same config but for the seed (a stale result of an older setting is an error)."""
    found = [(r.name, d) for r in specs if (d := _load(results, r.name, task)) is not None]
    seed_of = {r.name: r.seed for r in specs}
    if not found:
        return None
    per_run = [d["runs"][0] for _, d in found]
    for (name, _), r in zip(found[1:], per_run[1:], strict=True):
        diff = config_differences(per_run[0].get("config", {}), r.get("config", {}))
        if diff:
            shown = ", ".join(f"{k} ({va!r} vs {vb!r})" for k, va, vb in diff[:5])
            raise ValueError(f"{results / found[0][0] / (task + '.json')} and {results / name / (task + '.json')}: "
                             f"one table cell pools runs trained with different configs: {shown}; retrain or "
                             f"move the stale one out of {results}")
    summary = summarize_runs([r["episodes"] for r in per_run])
    by_seed = {seed_of[n]: episode_metrics(r["episodes"]) for (n, _), r in zip(found, per_run, strict=True)}
    return {"summary": summary, "runs": [n for n, _ in found], "seeds": len(found), "by_seed": by_seed,
            "steps": [r["step"] for r in per_run],
            "total_steps": [(r.get("config") or {}).get("total_steps") for r in per_run],
            "config_sha256": [config_hash(r["config"]) for r in per_run],
            "code": [d.get("code") for _, d in found], "episodes": found[0][1]["episodes"]}


def _fmt(c: dict | None, m: str) -> str:
    if c is None:
        return "–"
    s = c["summary"][m]
    return f"{s['mean']:.0f} ± {s['std']:.0f}" if m in ("TCR", "PSR") else f"{s['mean']:.2f} ± {s['std']:.2f}"


def _paper(vals) -> list[str]:
    return ["–" if v is None else (f"{v:.0f}" if i >= 2 else f"{v:.2f}") for i, v in enumerate(vals)]


def _short_of_budget(cells: list[dict | None]) -> list[int]:
    """The steps of the row's checkpoints that were scored before their run's budget (mid-training)."""
    return sorted({st for c in cells if c for st, total in zip(c["steps"], c.get("total_steps") or [], strict=False)
                   if total is not None and st < total})


def _row_label(label: str, cells: list[dict | None]) -> str:
    seeds = sorted({c["seeds"] for c in cells if c})
    if not seeds:
        return label
    low = [s for s in seeds if s < SEEDS_PER_CELL]
    notes = [f"{'/'.join(map(str, seeds))} seed{'s' if max(seeds) > 1 else ''}"] if low else []
    short = _short_of_budget(cells)
    if short:
        notes.append("at " + "/".join(f"{st // 1000}k" for st in short) + " steps, mid-training")
    return label + (f" ({'; '.join(notes)})" if notes else "")


def _head(tasks) -> list[str]:
    return ["| Method | " + " | ".join(f"{task_label(t)} {m}{'↓' if m in ('AIKF', 'ABC') else '↑'}" for t in tasks
                                        for m in METRICS) + " |",
            "|---|" + "---|" * (len(tasks) * len(METRICS))]


def build(results: Path, seeds: list[int]) -> dict:
    """{table: {row label: {task: cell or None}}} for the three tables, and under "priors" {task:
    {seed: metrics of Table II's prior of that seed}} (see prior_scores)."""
    out: dict = {"tab1": {}, "tab2": {}, "tab4": {}}
    for m, label in TAB1_METHODS.items():
        out["tab1"][label] = {t: cell(results, [tab1_run(m, t, s) for s in seeds], t) for t in TASKS}
    out["tab2"]["N²M² + SSD (Task-specific)"] = {t: cell(results, [tab1_run("ssd", t, s) for s in seeds], t)
                                                 for t in TASKS}
    out["priors"] = {t: prior_scores(results, t, out["tab2"]["N²M² + SSD (Task-specific)"][t]) for t in TASKS}
    for m, mlabel in FINETUNE.items():
        for src in TASKS:
            label = f"N²M² + SSD ({task_label(src)}) + {mlabel} ({task_label(OTHER[src])})"
            out["tab2"][label] = {t: cell(results, [tab2_run(m, src, s) for s in seeds], t) for t in TASKS}
    from ..contract import MAPMM_SUBSKILLS

    for d in MAPMM_SUBSKILLS:
        out["tab4"][f"w/o {SUBSKILL_LABELS[d]}"] = {"task2": cell(results, [tab4_run(d, s) for s in seeds],
                                                                  "task2")}
    out["tab4"]["all sub-skills"] = {"task2": cell(results, [tab1_run("ssd", "task2", s) for s in seeds], "task2")}
    return out


def _mean(c: dict | None, m: str) -> float | None:
    return None if c is None else c["summary"][m]["mean"]


def _seeds(*cells: dict | None) -> str:
    """How many seeds the compared cells pool, e.g. " (seeds: 3, 3)"; a verdict on one seed is weak."""
    return f" (seeds: {', '.join(str(c['seeds']) for c in cells if c)})"


def _spread(a: dict, b: dict, m: str) -> str:
    """Whether the gap between two cells' means exceeds the larger seed std (only with ≥ 2 seeds each)."""
    if min(a["seeds"], b["seeds"]) < 2:
        return ""
    gap = abs(_mean(a, m) - _mean(b, m))
    std = max(a["summary"][m]["std"], b["summary"][m]["std"])
    return f"; {m} gap {gap:.0f} {'>' if gap > std else '≤'} the larger seed std {std:.0f}"


def _by_seed(a: dict, b: dict) -> str:
    """The two cells' TCR / PSR seed by seed, where both have the seed (a mean over two or three
    seeds can hide a seed on which the order is reversed); empty under two shared seeds."""
    sa, sb = a["by_seed"], b["by_seed"]
    shared = sorted(sa.keys() & sb.keys())
    if len(shared) < 2:
        return ""
    pairs = ", ".join(f"seed {k} {sa[k]['TCR']:.0f}/{sa[k]['PSR']:.0f} vs {sb[k]['TCR']:.0f}/{sb[k]['PSR']:.0f}"
                      for k in shared)
    ahead = sum(sa[k]["TCR"] > sb[k]["TCR"] and sa[k]["PSR"] > sb[k]["PSR"] for k in shared)
    return f"; TCR/PSR by seed: {pairs} (ahead on both in {ahead} of {len(shared)})"


def nothing_to_forget(prior_tcr: float) -> bool:
    """A prior below 10 TCR leaves RL fine-tuning no 10 points to lose: Table II's forgetting claim
    is not testable on it (neither yes nor no)."""
    return prior_tcr < 10


def forgetting_holds(prior_tcr: float, spd_tcr: float, rl_tcr: float) -> bool:
    """Table II's claim on the prior's task: SPD within 5 TCR points of the prior, RL ≥ 10 below it."""
    return prior_tcr - spd_tcr <= 5 and prior_tcr - rl_tcr >= 10


def prior_scores(results: Path, src: str, own: dict | None) -> dict[int, dict]:
    """Per seed of the task-specific cell `own` on `src`, the metrics of the weights Table II's
    fine-tunes of that seed start from, with where they come from. A run trained again for its
    checkpoint keeps its first results in Table I (the cell's), while its fine-tunes read the
    retraining's policy file: its score is the retraining's, from reproduction.json."""
    out = {}
    for s, kept in (own["by_seed"] if own else {}).items():
        name = tab1_run("ssd", src, s).name
        rep = results / name / "reproduction.json"
        if rep.is_file() and src in (doc := json.loads(rep.read_text())):
            metrics = (doc[src].get("retrained") or {}).get("metrics") if isinstance(doc[src], dict) else None
            if not isinstance(metrics, dict) or "TCR" not in metrics:
                raise ValueError(f"{rep}: field '{src}.retrained.metrics.TCR' is missing")
            out[s] = {**metrics, "from": f"{name}/reproduction.json (retrained)"}
        else:
            out[s] = {**kept, "from": f"{name}/{src}.json"}
    return out


def prior_on_seeds(priors: dict[int, dict], *finetunes: dict) -> tuple[float | None, list[int]]:
    """The mean TCR of the priors of the seeds the fine-tunes share, and those seeds; None where a
    prior is not scored."""
    seeds = sorted(set.intersection(*(set(c["by_seed"]) for c in finetunes)))
    if not seeds or any(s not in priors for s in seeds):
        return None, seeds
    return sum(priors[s]["TCR"] for s in seeds) / len(seeds), seeds


def claims(t: dict) -> list[str]:
    """The paper's claims, answered by our numbers where they exist, with the seeds behind each."""
    lines = []

    def answer(ok: bool | str | None, text: str, detail: str) -> None:
        # a str is a verdict of its own, e.g. why the claim cannot be tested on these numbers
        verdict = ok if isinstance(ok, str) else "not measured yet" if ok is None else ("**yes**" if ok else "**no**")
        lines.append(f"- {text}: {verdict}{' — ' + detail if detail else ''}")

    for task in TASKS:
        ssd, base = t["tab1"]["N²M² + SSD"][task], t["tab1"]["N²M²"][task]
        ok = None
        detail = ""
        if ssd and base:
            ok = _mean(ssd, "TCR") > _mean(base, "TCR") and _mean(ssd, "PSR") > _mean(base, "PSR")
            detail = (f"TCR {_mean(ssd, 'TCR'):.0f} vs {_mean(base, 'TCR'):.0f}, PSR {_mean(ssd, 'PSR'):.0f} vs "
                      f"{_mean(base, 'PSR'):.0f}{_spread(ssd, base, 'TCR')}{_by_seed(ssd, base)}{_seeds(ssd, base)}")
        answer(ok, f"SSD beats the N²M²-style baseline on TCR and PSR on {task_label(task)}", detail)
    e2e = [t["tab1"]["End-to-End MM"][k] for k in TASKS]
    ok = None if not all(e2e) else all(_mean(c, "TCR") < 5 for c in e2e)
    answer(ok, "End-to-End fails (TCR < 5 on both tasks)",
           ", ".join(f"{task_label(k)} TCR {_mean(c, 'TCR'):.0f}" for k, c in zip(TASKS, e2e, strict=True) if c)
           + (_seeds(*e2e) if any(e2e) else ""))
    for src in TASKS:
        own = t["tab2"]["N²M² + SSD (Task-specific)"][src]
        spd = t["tab2"][f"N²M² + SSD ({task_label(src)}) + SPD ({task_label(OTHER[src])})"][src]
        rl = t["tab2"][f"N²M² + SSD ({task_label(src)}) + RL ({task_label(OTHER[src])})"][src]
        ok, detail = None, ""
        # held to the weights the fine-tunes started from (their seeds' priors), not to Table I's cell
        prior, prior_seeds = prior_on_seeds(t["priors"][src], spd, rl) if own and spd and rl else (None, [])
        of_seeds = ""
        if prior is None:
            prior = _mean(own, "TCR")  # None without a task-specific cell
        elif prior_seeds != sorted(own["by_seed"]) or round(prior) != round(_mean(own, "TCR")):
            plural = "s" if len(prior_seeds) > 1 else ""
            of_seeds = (f" (the fine-tunes' prior{plural}, seed{plural} {', '.join(map(str, prior_seeds))}; "
                        f"Table I's cell: {_mean(own, 'TCR'):.0f})")
        if own and nothing_to_forget(prior):
            ok = "not testable"
            detail = (f"the task-specific policy's {task_label(src)} TCR is {prior:.0f}{of_seeds}, so RL "
                      f"fine-tuning has no 10 points to lose{_seeds(own)}")
        elif own and spd and rl:
            ok = forgetting_holds(prior, _mean(spd, "TCR"), _mean(rl, "TCR"))
            detail = (f"{task_label(src)} TCR: task-specific {prior:.0f}{of_seeds}, after SPD "
                      f"{_mean(spd, 'TCR'):.0f}, after RL {_mean(rl, 'TCR'):.0f}{_seeds(own, spd, rl)}")
        answer(ok, f"SPD keeps {task_label(src)}'s TCR within 5 points while RL fine-tuning loses ≥ 10", detail)
    allc = t["tab4"]["all sub-skills"]["task2"]
    for row, metric in (("w/o obstacle avoidance", "ABC"), ("w/o opening", "AIKF")):
        c = t["tab4"][row]["task2"]
        ok = None if not (c and allc) else _mean(c, metric) > _mean(allc, metric)
        answer(ok, f"removing {row[4:]} raises {metric} on Task 2",
               f"{_mean(c, metric):.2f} vs {_mean(allc, metric):.2f}{_seeds(c, allc)}" if c and allc else "")
    return lines


def markdown(t: dict, notes: str = "", command: str = REPORT_COMMAND, figures: dict[str, str] | None = None) -> str:
    """figures: {table heading's key ("tab1", "tab2"): file name of its training-curve figure}."""
    figures = figures or {}

    def figure(tab: str) -> list[str]:
        return [f"Training curves: [{figures[tab]}]({figures[tab]}).", ""] if tab in figures else []

    lines = ["# Map-based system: Tables I, II and IV", "",
             "Ours: Fetch in our kinematic map-based system (`hpd_rearrange/mapmm`), 100 episodes of the pinned "
             "evaluation set per task, deterministic actions, mean ± std over training seeds (a row with fewer than "
             f"{SEEDS_PER_CELL} seeds says how many). Paper: Husky + UR5 in Gazebo/ROS — a different robot and "
             "simulator, shown for reference only. A row scored before its runs' budget says at which step "
             f"(mid-training). Regenerate with `{command}`.", ""]
    lines += ["## Table I — SSD against its baselines", "", *figure("tab1"), *_head(TASKS)]
    for label, cells in t["tab1"].items():
        lines.append(f"| {_row_label(label, list(cells.values()))} | "
                     + " | ".join(_fmt(cells[k], m) for k in TASKS for m in METRICS) + " |")
    for label, per in PAPER_TAB1.items():
        lines.append(f"| *paper: {label}* | " + " | ".join(x for k in TASKS for x in _paper(per[k])) + " |")
    lines += ["", "## Table II — SPD against RL fine-tuning and RL&KL", "", *figure("tab2"), *_head(TASKS)]
    for label, cells in t["tab2"].items():
        lines.append(f"| {_row_label(label, list(cells.values()))} | "
                     + " | ".join(_fmt(cells[k], m) for k in TASKS for m in METRICS) + " |")
    for label, per in PAPER_TAB2.items():
        lines.append(f"| *paper: {label}* | " + " | ".join(x for k in TASKS for x in _paper(per[k])) + " |")
    lines += ["", "## Table IV — sub-skill ablation (Task 2)", "", *_head(("task2",))]
    for label, cells in t["tab4"].items():
        lines.append(f"| {_row_label(label, list(cells.values()))} | "
                     + " | ".join(_fmt(cells["task2"], m) for m in METRICS) + " |")
    for label, vals in PAPER_TAB4.items():
        lines.append(f"| *paper: {label}* | " + " | ".join(_paper(vals)) + " |")
    lines += ["", "## The paper's claims, tested", "", *claims(t), ""]
    if notes:
        lines += ["## Notes", "", notes.strip(), ""]
    return "\n".join(lines)


def _curves(results: Path, names: list[str]) -> list[dict]:
    out = []
    for n in names:
        p = results / n / "curve.json"
        if p.is_file():
            out.append(json.loads(p.read_text()))
    return out


def mean_curve(cs: list[dict], field: str, key: str = "main"):
    """(steps, mean, std) of one training-curve series ("success" or "return" of one task) over
    seeds, cut to the shortest run and without the points where no seed has a value yet (before the
    first finished episode there is no rate)."""
    import numpy as np

    n = min(len(c["step"]) for c in cs)
    steps = np.asarray(cs[0]["step"][:n], dtype=float)
    vals = np.asarray([[np.nan if v is None else v for v in (c[field].get(key) or [None] * n)[:n]] for c in cs],
                      dtype=float)
    seen = ~np.isnan(vals).all(0)
    steps, vals = steps[seen], vals[:, seen]
    if not vals.size:
        return steps, steps, steps
    return steps, np.nanmean(vals, 0), np.nanstd(vals, 0)


def _band(ax, cs: list[dict], field: str, colour: str, label: str, **line) -> None:
    steps, mu, sd = mean_curve(cs, field)
    ax.plot(steps, mu, color=colour, label=f"{label} ({len(cs)} seed{'s' if len(cs) > 1 else ''})", **line)
    ax.fill_between(steps, mu - sd, mu + sd, color=colour, alpha=0.2)


def _finish(fig, axes, drawn: bool, path: Path) -> bool:
    """Legends on the top row's panels that have lines; save the figure if anything was drawn."""
    import matplotlib.pyplot as plt

    for ax in axes[0]:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    if not drawn:
        plt.close(fig)
        return False
    save_figure(fig, path, dpi=100)
    return True


def plot_curves(results: Path, seeds: list[int], path: Path) -> bool:
    """Main-task success (top) and IK failures per episode (bottom) of Table I's methods; False if
    there is nothing to draw."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(2, len(TASKS), figsize=(5.2 * len(TASKS), 6.6), squeeze=False)
    # one colour per method in every panel, whichever methods a panel has yet
    colour = {m: f"C{i}" for i, m in enumerate(TAB1_METHODS)}
    drawn = False
    for j, task in enumerate(TASKS):
        for m, label in TAB1_METHODS.items():
            cs = _curves(results, [tab1_run(m, task, s).name for s in seeds])
            if not cs:
                continue
            drawn = True
            _band(axes[0][j], cs, "success", colour[m], label)
            ik = [np.asarray(c["episode_stats"].get("ik_failures", []), dtype=float) for c in cs]
            ik = [a for a in ik if a.size]
            if ik:
                k = min(len(a) for a in ik)
                # each point is the mean over the few episodes finished in one log interval:
                # smooth over IK_WINDOW points (~32k steps with the shipped configs)
                w = min(IK_WINDOW, k)
                vals = np.stack([np.convolve(a[:k, 1], np.ones(w) / w, mode="valid") for a in ik])
                axes[1][j].plot(ik[0][w - 1:k, 0], vals.mean(0), color=colour[m], label=label)
        axes[0][j].set_title(f"{task_label(task)}: main-task success while training")
        axes[0][j].set_ylim(-0.02, 1.02)
        axes[0][j].set_ylabel("success (last 100 episodes)")
        axes[1][j].set_ylabel(f"IK failures per episode (mean of {IK_WINDOW} log points)")
        axes[1][j].set_xlabel("environment steps")
    return _finish(fig, axes, drawn, path)


def plot_finetune_curves(results: Path, seeds: list[int], path: Path) -> bool:
    """Table II's fine-tunes while training, one column per direction: the new task's main-task
    success (top) and return (bottom) for RL, RL&KL and SPD, beside N²M²+SSD trained on the new
    task from scratch (dashed); False if there is nothing to draw. How much of the old task each
    keeps is in the table: training curves only see the task being trained."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(TASKS), figsize=(5.2 * len(TASKS), 6.6), squeeze=False)
    colour = {m: f"C{i + 3}" for i, m in enumerate(FINETUNE)}
    drawn = False
    for j, source in enumerate(TASKS):
        target = OTHER[source]
        lines = [(FINETUNE[m], colour[m], [tab2_run(m, source, s).name for s in seeds], {}) for m in FINETUNE]
        lines.append((f"{TAB1_METHODS['ssd']} from scratch", "C2", [tab1_run("ssd", target, s).name for s in seeds],
                      {"linestyle": "--"}))
        tuned = False
        for label, col, names, style in lines:
            cs = _curves(results, names)
            if not cs:
                continue
            tuned |= style == {}
            for i, field in enumerate(("success", "return")):
                _band(axes[i][j], cs, field, col, label, **style)
        drawn |= tuned  # a panel with only the from-scratch reference is not a fine-tune figure
        axes[0][j].set_title(f"prior trained on {task_label(source)}, fine-tuned on {task_label(target)}",
                             fontsize=10)
        axes[0][j].set_ylim(-0.02, 1.02)
        axes[0][j].set_ylabel(f"{task_label(target)} success (last 100 episodes)")
        axes[1][j].set_ylabel(f"{task_label(target)} return (recent episodes)")
        axes[1][j].set_xlabel("environment steps of the fine-tune")
    return _finish(fig, axes, drawn, path)


# The training-curve figure of each table that has one, written beside TABLES.md.
FIGURES = {"tab1": "curves.png", "tab2": "curves_tab2.png"}


def write_report(results: Path, out: Path, seeds: list[int], notes: str = "",
                 command: str = REPORT_COMMAND) -> dict:
    t = build(results, seeds)
    figures = {}
    for tab, draw in (("tab1", plot_curves), ("tab2", plot_finetune_curves)):
        path = out / FIGURES[tab]
        if draw(results, seeds, path):
            figures[tab] = FIGURES[tab]
        else:
            path.unlink(missing_ok=True)  # an earlier report's figure would not match these tables
    atomic_write_text(out / "TABLES.md", markdown(t, notes, command, figures))
    plain = {tab: {row: {task: c for task, c in cells.items()} for row, cells in rows.items()}
             for tab, rows in t.items()}
    atomic_write_text(out / "tables.json", json.dumps(plain, indent=1) + "\n")
    return t
