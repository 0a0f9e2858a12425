"""Per-episode records and their aggregation into the leaderboard's numbers (pure, no simulator).

Groups: `all` pools every evaluated episode of every split (Table III's "All Episodes": 76% of
100 easy and 40% of 200 hard episodes give 52%, not the 58% of averaging the two rates), and one
group per split. For each group and each seed a rate is computed over that seed's episodes;
the table shows the mean and the sample standard deviation (ddof = 1) of those per-seed values
(no std with a single seed). Rates are in percent.

- success: the episode ended in success (object within 15 cm of its goal, released).
- stage progress: the share of episodes that reached each latched stage — reached (the base
  stood within reach of the object), opened (hard episodes only: the container was opened),
  picked, reached_goal (carried the object to within reach of its goal), placed (= success).
- steps of successful episodes: the mean step count over every successful episode of the group,
  pooled over seeds (with the count it is taken over).
- collisions and drops: mean per episode of `base_collisions` and `arm_collisions` (steps with
  a robot contact) and `drops` (target released away from the goal).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

STAGES = ("reached_object", "opened", "picked", "reached_goal", "placed")
COUNTS = ("base_collisions", "arm_collisions", "drops")


@dataclass(frozen=True)
class EpisodeRecord:
    """The outcome of one (split, episode, seed) evaluation."""

    split: str
    episode_index: int
    episode_id: str
    difficulty: str  # "easy" | "hard"
    seed: int
    success: bool
    steps: int
    episode_return: float
    reached_object: bool
    opened: bool
    picked: bool
    reached_goal: bool
    placed: bool
    base_collisions: int
    arm_collisions: int
    drops: int
    final_dist_obj_goal: float | None = None  # metres, target centre to goal at the episode's end
    failure: str | None = None  # the oracle's reason for giving up, if any
    wall_s: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> EpisodeRecord:
        names = {f.name for f in fields(cls)}
        optional = ("final_dist_obj_goal", "failure", "wall_s")
        missing = [n for n in names if n not in d and n not in optional]
        if missing:
            raise ValueError(f"episode record {d.get('episode_id', '?')!r}: missing fields {sorted(missing)}")
        return cls(**{k: v for k, v in d.items() if k in names})


class AggregationError(ValueError):
    """Records that do not form a complete (split × episode × seed) grid."""


def mean_std(values: list[float]) -> dict:
    """{"mean", "std" (sample, ddof=1; None for one value), "per_seed"}; None entries are skipped."""
    vals = [v for v in values if v is not None]
    if not vals:
        return {"mean": None, "std": None, "per_seed": list(values)}
    m = sum(vals) / len(vals)
    std = math.sqrt(sum((v - m) ** 2 for v in vals) / (len(vals) - 1)) if len(vals) > 1 else None
    return {"mean": m, "std": std, "per_seed": list(values)}


def _pct(rows: list[EpisodeRecord], key: str) -> float | None:
    if not rows:
        return None
    return 100.0 * sum(bool(getattr(r, key)) for r in rows) / len(rows)


def _avg(rows: list[EpisodeRecord], key: str) -> float | None:
    return sum(getattr(r, key) for r in rows) / len(rows) if rows else None


def check_grid(records: list[EpisodeRecord], splits: tuple[str, ...], seeds: tuple[int, ...]) -> None:
    """Every seed must have evaluated the same episodes of each split, each exactly once."""
    seen: dict[tuple[str, int, int], int] = {}
    for r in records:
        if r.split not in splits:
            raise AggregationError(f"record of split {r.split!r} ({r.episode_id}), expected splits {list(splits)}")
        if r.seed not in seeds:
            raise AggregationError(f"record of seed {r.seed} ({r.episode_id}), expected seeds {list(seeds)}")
        key = (r.split, r.episode_index, r.seed)
        seen[key] = seen.get(key, 0) + 1
        if seen[key] > 1:
            raise AggregationError(f"episode {r.split}[{r.episode_index}] seed {r.seed} recorded twice")
    for split in splits:
        per_seed = {s: {k for (sp, k, ss) in seen if sp == split and ss == s} for s in seeds}
        union = set().union(*per_seed.values())
        if not union:
            raise AggregationError(f"no records for split {split!r}")
        for s, got in per_seed.items():
            if got != union:
                missing = sorted(union - got)
                raise AggregationError(f"split {split!r} seed {s}: {len(missing)} episode(s) missing, "
                                       f"e.g. index {missing[:5]}")


def aggregate(records: list[EpisodeRecord], splits: tuple[str, ...], seeds: tuple[int, ...]) -> dict:
    """The summary block of a result: per group ("all", then each split) every metric above."""
    check_grid(records, splits, seeds)
    groups = {"all": set(splits), **{s: {s} for s in splits}}
    out = {}
    for group, members in groups.items():
        rows = [r for r in records if r.split in members]
        by_seed = [[r for r in rows if r.seed == s] for s in seeds]
        hard_by_seed = [[r for r in rs if r.difficulty == "hard"] for rs in by_seed]
        successes = [r for r in rows if r.success]
        out[group] = {
            "episodes": len(by_seed[0]),
            "success": mean_std([_pct(rs, "success") for rs in by_seed]),
            "stages": {
                stage: mean_std([_pct(hs if stage == "opened" else rs, stage)
                                 for rs, hs in zip(by_seed, hard_by_seed, strict=True)])
                for stage in STAGES
            },
            "steps_success": {"mean": _avg(successes, "steps"), "count": len(successes)},
            "per_episode": {key: mean_std([_avg(rs, key) for rs in by_seed]) for key in COUNTS},
        }
    return out
