"""`python -m hpd_rearrange.experiments report segments`: Table II's fine-tunes across their segments.

Table II's question is what fine-tuning on a new task does to the task the prior was trained on, and
that is a curve, not one number: the same checkpoints scored at several steps show when RL
fine-tuning forgets and whether SPD keeps the original task while it learns the new one.

Reads `<segments>/step<N>/<run>/<task>.json` for every segment N (written by `run --stop-at N`) and,
as step 0 of each fine-tune, its prior scored before any fine-tuning:
`<segments>/step0/<prior>/<task>.json` (`mapmm eval` of the prior's policy on both tasks). Runs of
one row are pooled over seeds with the same checks as the tables (`report.cell`). Writes
`<out>/TRAJECTORY.md` (TCR / PSR per row and step, one table per evaluation task, beside the
paper's 1e6-step numbers; then the paper's forgetting claim answered at each step against the
prior's own score), `<out>/trajectory.json` (all four metrics, the runs and seeds per point)
and `<out>/trajectory.png` (TCR and PSR against env steps, one panel per evaluation task).

`<segments>/diverged.json`, if present, names runs whose training diverged (written by hand from
their logs: {run: {"step": N, "evidence": text}}). A point scored at or after its run's divergence
is marked †, and the forgetting claim is not answered there: a collapsed control says nothing
about forgetting. An entry may add `"rerun": {"from": F, "change": text, "archived": folder}`: the
run was trained again from its checkpoint at step F < N with that change, its scores after F in
the step folders are the rerun's (marked ‡, and they answer the claim), and the diverged run's
own scores were moved to `<segments>/<folder>` (kept, not read).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from ..io_utils import atomic_write_text, save_figure
from .plan import FINETUNE, OTHER, TASKS, tab1_run, tab2_run
from .report import PAPER_TAB2, SEEDS_PER_CELL, cell, forgetting_holds, nothing_to_forget, task_label

COMMAND = "python -m hpd_rearrange.experiments report segments"
STEP_DIR = re.compile(r"step(\d+)")


DIVERGED = "diverged.json"


def load_diverged(segments: Path) -> dict[str, dict]:
    """{run: {"step": int, "evidence": str}} from `<segments>/diverged.json`; {} without one."""
    path = segments / DIVERGED
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected an object {{run: {{\"step\": N, \"evidence\": text}}}}")
    for run, entry in data.items():
        if not isinstance(entry, dict) or not isinstance(entry.get("step"), int) or entry["step"] <= 0:
            raise ValueError(f"{path}: {run}.step: expected a positive integer, got "
                             f"{entry.get('step') if isinstance(entry, dict) else entry!r}")
        if not isinstance(entry.get("evidence"), str) or not entry["evidence"].strip():
            raise ValueError(f"{path}: {run}.evidence: expected the text that shows the divergence")
        if "rerun" in entry:
            _check_rerun(path, run, entry["rerun"], entry["step"], segments)
    return data


def _check_rerun(path: Path, run: str, rerun, step: int, segments: Path) -> None:
    if not isinstance(rerun, dict):
        raise ValueError(f"{path}: {run}.rerun: expected {{\"from\": F, \"change\": text, \"archived\": folder}}, "
                         f"got {rerun!r}")
    start = rerun.get("from")
    if isinstance(start, bool) or not isinstance(start, int) or not 0 <= start < step:
        raise ValueError(f"{path}: {run}.rerun.from: expected a step in [0, {step}) (before the divergence), "
                         f"got {start!r}")
    if not isinstance(rerun.get("change"), str) or not rerun["change"].strip():
        raise ValueError(f"{path}: {run}.rerun.change: expected the text of what the rerun changed")
    folder = rerun.get("archived")
    if not isinstance(folder, str) or not folder.strip() or not (segments / folder).is_dir():
        raise ValueError(f"{path}: {run}.rerun.archived: expected a folder under {segments} holding the diverged "
                         f"run's scores, got {folder!r}")


def diverged_before(c: dict, n: int, diverged: dict[str, dict]) -> list[str]:
    """The runs pooled in point c (scored at step n) whose training had diverged by then (a run
    trained again from before its divergence has no diverged point: those were archived)."""
    return [r for r in c["runs"] if r in diverged and "rerun" not in diverged[r] and diverged[r]["step"] <= n]


def rerun_before(c: dict, n: int, diverged: dict[str, dict]) -> list[str]:
    """The runs pooled in point c (scored at step n) scored on their rerun (after its start)."""
    return [r for r in c["runs"] if r in diverged and "rerun" in diverged[r] and diverged[r]["rerun"]["from"] < n]


def segment_steps(segments: Path) -> list[int]:
    """The N of every `step<N>/` folder under `segments`, ascending."""
    if not segments.is_dir():
        raise ValueError(f"{segments}: no such segments folder (`run --stop-at N` writes step<N>/ there)")
    return sorted(int(m.group(1)) for p in segments.iterdir() if p.is_dir() and (m := STEP_DIR.fullmatch(p.name)))


def row_label(method: str, source: str) -> str:
    return f"N²M² + SSD ({task_label(source)}) + {FINETUNE[method]} ({task_label(OTHER[source])})"


def _point(c: dict) -> dict:
    keep = ("summary", "runs", "seeds", "by_seed", "config_sha256")
    return {k: c[k] for k in keep}


def build(segments: Path, seeds: list[int]) -> dict:
    """{row label: {"prior": prior run names, "points": {task: {step: pooled cell}}}} for every
    Table II row with at least one scored point; step 0 is the prior's own score."""
    steps = segment_steps(segments)
    out: dict = {}
    for source in TASKS:
        priors = [tab1_run("ssd", source, s) for s in seeds]
        for method in FINETUNE:
            runs = [tab2_run(method, source, s) for s in seeds]
            points: dict = {t: {} for t in TASKS}
            for n in steps:
                specs = priors if n == 0 else runs
                for task in TASKS:
                    c = cell(segments / f"step{n}", specs, task)
                    if c is not None:
                        points[task][n] = _point(c)
            if any(n > 0 for per in points.values() for n in per):  # a prior alone is no trajectory
                out[row_label(method, source)] = {"prior": [r.name for r in priors], "points": points}
    return out


def _marked(c: dict | None, n: int, diverged: dict[str, dict]) -> str:
    text = _fmt(c)
    if c is not None and diverged_before(c, n, diverged):
        text += " †"
    if c is not None and rerun_before(c, n, diverged):
        text += " ‡"
    return text


def _fmt(c: dict | None) -> str:
    if c is None:
        return "–"
    s = c["summary"]
    if c["seeds"] > 1:
        return f"{s['TCR']['mean']:.0f} ± {s['TCR']['std']:.0f} / {s['PSR']['mean']:.0f} ± {s['PSR']['std']:.0f}"
    return f"{s['TCR']['mean']:.0f} / {s['PSR']['mean']:.0f}"


def _kstep(n: int) -> str:
    return "prior (0)" if n == 0 else f"{n // 1000}k"


def claim(t: dict, source: str, diverged: dict[str, dict] | None = None) -> str | None:
    """Table II's claim on the source task, answered at every step where the prior (step 0), SPD and
    RL fine-tuning are all scored on it: SPD within 5 TCR points of the prior, RL ≥ 10 below it;
    not answered at a step where either's run had diverged, nor at all where the prior has no 10
    points to lose (`nothing_to_forget`). None when no step has all three."""
    diverged = diverged or {}
    rows = {m: t.get(row_label(m, source)) for m in ("spd", "rl")}
    if not all(rows.values()):
        return None
    spd, rl = (rows[m]["points"][source] for m in ("spd", "rl"))
    if 0 not in spd:
        return None

    def tcr(c: dict) -> float:
        return c["summary"]["TCR"]["mean"]

    steps = sorted(set(spd) & set(rl) - {0})
    if not steps:
        return None
    prior = tcr(spd[0])
    if nothing_to_forget(prior):
        return (f"- SPD keeps {task_label(source)}'s TCR within 5 points of the prior ({prior:.0f}) while RL "
                "fine-tuning loses ≥ 10: not testable — RL fine-tuning has no 10 points to lose.")
    parts = []
    for n in steps:
        mark = {m: " ‡" if rerun_before(c, n, diverged) else "" for m, c in (("spd", spd[n]), ("rl", rl[n]))}
        scores = f"SPD {tcr(spd[n]):.0f}{mark['spd']}, RL {tcr(rl[n]):.0f}{mark['rl']}"
        gone = diverged_before(spd[n], n, diverged) + diverged_before(rl[n], n, diverged)
        if gone:
            parts.append(f"{_kstep(n)} **not answered** ({scores}; diverged: {', '.join(gone)})")
            continue
        ok = forgetting_holds(prior, tcr(spd[n]), tcr(rl[n]))
        parts.append(f"{_kstep(n)} {'**yes**' if ok else '**no**'} ({scores})")
    return (f"- SPD keeps {task_label(source)}'s TCR within 5 points of the prior ({prior:.0f}) while RL fine-tuning "
            f"loses ≥ 10: " + "; ".join(parts) + ".")


def markdown(t: dict, diverged: dict[str, dict] | None = None) -> str:
    diverged = diverged or {}
    steps = sorted({n for row in t.values() for per in row["points"].values() for n in per})
    seeds = sorted({c["seeds"] for row in t.values() for per in row["points"].values() for c in per.values()})
    lines = ["# Map-based system: Table II's fine-tunes across their segments", "",
             "TCR / PSR (%) of each fine-tune on the pinned evaluation sets (100 episodes per task, deterministic "
             "actions) at the env steps it was scored at; `prior (0)` is the N²M²+SSD policy it starts from, before "
             "any fine-tuning. Mid-training numbers of runs whose budget is 1e6 steps; the paper's column is its "
             f"1e6-step result (Husky + UR5 in Gazebo, for reference). Seeds per point: "
             f"{'/'.join(map(str, seeds)) or '–'} (the protocol has {SEEDS_PER_CELL}). Regenerate with `{COMMAND}`.",
             ""]
    for task in TASKS:
        lines += [f"## Scored on {task_label(task)}", "",
                  "| Fine-tune | " + " | ".join(_kstep(n) for n in steps) + " | paper, 1e6 |",
                  "|---|" + "---|" * (len(steps) + 1)]
        for label, row in t.items():
            paper = PAPER_TAB2.get(label, {}).get(task)
            ptxt = "–" if paper is None else f"{paper[2]:.0f} / {paper[3]:.0f}"
            lines.append(f"| {label} | " + " | ".join(_marked(row["points"][task].get(n), n, diverged)
                                                     for n in steps) + f" | {ptxt} |")
        lines.append("")
    runs = {r for row in t.values() for per in row["points"].values() for c in per.values() for r in c["runs"]}
    notes = [_divergence_note(run, e) for run, e in sorted(diverged.items()) if run in runs]
    if notes:
        lines += ["Runs whose training diverged (`diverged.json`); † a point scored at or after the divergence, "
                  "‡ a point scored on the run's rerun from before it:", "", *notes, ""]
    verdicts = [c for source in TASKS if (c := claim(t, source, diverged))]
    if verdicts:
        lines += ["## The paper's forgetting claim, step by step", "",
                  "Against the prior's own score (step 0), the policy each fine-tune starts from; seed counts "
                  "as above. Mid-training answers, not the table's.", "", *verdicts, ""]
    return "\n".join(lines)


def _divergence_note(run: str, e: dict) -> str:
    note = f"- {run}: diverged at step {e['step']:,}. {e['evidence']}"
    if "rerun" in e:
        r = e["rerun"]
        note += (f" Rerun from its checkpoint at step {r['from']:,} with {r['change']}: its points after "
                 f"{_kstep(r['from'])} are the rerun's (‡); the diverged run's scores are kept in `{r['archived']}`.")
    return note


def plot(t: dict, path: Path, diverged: dict[str, dict] | None = None) -> bool:
    """TCR (solid) and PSR (dashed) against env steps per evaluation task; the paper's 1e6-step TCR
    as a dotted line in the row's colour; a black × on a point scored after its run diverged, a
    black ring on one scored on a rerun.
    False if there is nothing to draw."""
    if not t:
        return False
    diverged = diverged or {}
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    fig, axes = plt.subplots(1, len(TASKS), figsize=(5.6 * len(TASKS), 4.2), squeeze=False)
    for j, task in enumerate(TASKS):
        ax = axes[0][j]
        for i, (label, row) in enumerate(t.items()):
            per = row["points"][task]
            xs = sorted(per)
            if not xs:
                continue
            colour = f"C{i}"
            tcr = [per[n]["summary"]["TCR"]["mean"] for n in xs]
            psr = [per[n]["summary"]["PSR"]["mean"] for n in xs]
            ax.plot(xs, tcr, "o-", color=colour, label=label)
            ax.plot(xs, psr, "s--", color=colour, alpha=0.6, markersize=4)
            gone = [(n, v) for n, v in zip(xs, tcr, strict=True) if diverged_before(per[n], n, diverged)]
            if gone:
                ax.plot(*zip(*gone, strict=True), "x", color="black", markersize=9, label=f"{label}: after divergence")
            again = [(n, v) for n, v in zip(xs, tcr, strict=True) if rerun_before(per[n], n, diverged)]
            if again:
                ax.plot(*zip(*again, strict=True), "o", markerfacecolor="none", markeredgecolor="black", markersize=10,
                        label=f"{label}: rerun (‡)")
            paper = PAPER_TAB2.get(label, {}).get(task)
            if paper is not None:
                ax.axhline(paper[2], color=colour, linestyle=":", linewidth=1)
        ax.set_title(f"scored on {task_label(task)} (solid TCR, dashed PSR; dotted: paper at 1e6)", fontsize=9)
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1000:.0f}k"))
        ax.set_xlabel("fine-tuning env steps (0: the prior)")
        ax.set_ylabel("%")
        ax.set_ylim(-2, 102)
        if ax.get_legend_handles_labels()[0]:  # a panel with no scored run has nothing to name
            ax.legend(fontsize=7, loc="best")
    save_figure(fig, path, dpi=100)
    return True


def write_segment_report(segments: Path, out: Path, seeds: list[int]) -> dict:
    t = build(segments, seeds)
    if not t:
        raise ValueError(f"{segments}: no Table II fine-tune is scored in any step<N>/ folder (seeds {seeds})")
    diverged = load_diverged(segments)
    atomic_write_text(out / "TRAJECTORY.md", markdown(t, diverged))
    plain = {label: {"prior": row["prior"],
                     "points": {task: {str(n): c for n, c in per.items()} for task, per in row["points"].items()}}
             for label, row in t.items()}
    atomic_write_text(out / "trajectory.json", json.dumps(plain, indent=1) + "\n")
    plot(t, out / "trajectory.png", diverged)
    return t
