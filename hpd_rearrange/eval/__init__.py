"""The leaderboard: `python -m hpd_rearrange.eval` scores a policy (a training checkpoint, the
oracle expert or the random policy) on the easy and hard evaluation splits over several seeds,
and `python -m hpd_rearrange.eval.leaderboard` regenerates the published table in `eval/`.

`metrics`, `report` and `splits` are pure (no simulator); `evaluate` and `EvalConfig` are
imported on first use, so reading results does not load ManiSkill.
"""

from .metrics import EpisodeRecord, aggregate
from .report import read_result, to_markdown, validate_result


def __getattr__(name: str):
    if name in ("EvalConfig", "evaluate"):
        from . import evaluation as _evaluation

        return getattr(_evaluation, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["EpisodeRecord", "EvalConfig", "aggregate", "evaluate", "read_result", "to_markdown", "validate_result"]
