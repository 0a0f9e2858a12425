"""The paper's metrics of the map-based system over episode records, and Table I's layout.

An episode record is a dict with at least `ik_failures` (int), `base_collisions` (int) and
`completed` (bool: the last goal was reached). Over a set of episodes:

- AIKF: average IK failures per episode;  ABC: average base collisions per episode;
- TCR (%): completed with at most `FAILURE_LIMIT` (20) of each failure kind — the env ends an
  episode at 20 of either, so a completed episode always qualifies, but records from elsewhere are
  checked too;
- PSR (%): completed with zero IK failures and zero base collisions.

Runs (e.g. 3 seeds × 100 episodes) are summarised as mean ± std over runs (population std, as a
spread of the 3 runs; `ddof` selectable).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

from .tasks import FAILURE_LIMIT

METRICS = ("AIKF", "ABC", "TCR", "PSR")


def _check(rec: Mapping, k: int) -> tuple[int, int, bool]:
    try:
        ik, bc, done = rec["ik_failures"], rec["base_collisions"], rec["completed"]
    except KeyError as e:
        raise ValueError(f"episode record {k}: missing field {e.args[0]!r}") from None
    for name, v in (("ik_failures", ik), ("base_collisions", bc)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"episode record {k}: field {name!r} is {v!r}, expected an integer ≥ 0")
    if not isinstance(done, bool):
        raise ValueError(f"episode record {k}: field 'completed' is {done!r}, expected true/false")
    return ik, bc, done


def episode_metrics(records: Sequence[Mapping]) -> dict[str, float]:
    if not records:
        raise ValueError("episode_metrics: no episode records")
    rows = [_check(r, k) for k, r in enumerate(records)]
    n = len(rows)
    tc = sum(done and ik <= FAILURE_LIMIT and bc <= FAILURE_LIMIT for ik, bc, done in rows)
    ps = sum(done and ik == 0 and bc == 0 for ik, bc, done in rows)
    return {"AIKF": sum(r[0] for r in rows) / n, "ABC": sum(r[1] for r in rows) / n,
            "TCR": 100.0 * tc / n, "PSR": 100.0 * ps / n, "episodes": n}


def metrics_line(m: Mapping) -> str:
    """One line of an episode set's metrics, as the CLI prints it."""
    return f"AIKF {m['AIKF']:.2f}  ABC {m['ABC']:.2f}  TCR {m['TCR']:.0f}%  PSR {m['PSR']:.0f}%"


def summarize_runs(runs: Iterable[Sequence[Mapping]], ddof: int = 0) -> dict[str, dict[str, float]]:
    """mean and std of each metric over runs (each run: a list of episode records)."""
    per = [episode_metrics(r) for r in runs]
    if not per:
        raise ValueError("summarize_runs: no runs")
    out = {}
    for m in METRICS:
        vals = [p[m] for p in per]
        mean = sum(vals) / len(vals)
        var = sum((v - mean) ** 2 for v in vals) / max(len(vals) - ddof, 1)
        out[m] = {"mean": mean, "std": math.sqrt(var)}
    out["runs"] = len(per)
    return out


def _fmt(s: Mapping, m: str) -> str:
    if m in ("TCR", "PSR"):
        return f"{s[m]['mean']:.0f} ± {s[m]['std']:.0f}"
    return f"{s[m]['mean']:.2f} ± {s[m]['std']:.2f}"


def table_markdown(rows: Mapping[str, Mapping[str, Mapping]], tasks: Sequence[str] = ("task1", "task2")) -> str:
    """Table I's layout: one row per method, AIKF↓ ABC↓ TCR↑ PSR↑ per task.

    rows: {method: {task: summarize_runs(...) output}}; a missing task prints "–"."""
    head = "| Method | " + " | ".join(f"{t.replace('task', 'Task ')} {m}{'↓' if m in ('AIKF', 'ABC') else '↑'}"
                                     for t in tasks for m in METRICS) + " |"
    sep = "|---|" + "---|" * (len(tasks) * len(METRICS))
    lines = [head, sep]
    for method, per_task in rows.items():
        cells = []
        for t in tasks:
            s = per_task.get(t)
            cells += [_fmt(s, m) if s else "–" for m in METRICS]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
