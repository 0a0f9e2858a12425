"""The leaderboard: `python -m hpd_rearrange.eval` scores a policy (a training checkpoint, the
oracle expert or the random policy) on the easy and hard evaluation splits over several seeds,
and `python -m hpd_rearrange.eval.leaderboard` regenerates the published table in `eval/`.

`metrics`, `report` and `splits` are pure (no simulator); the runner builds the envs.
"""

from .evaluate import EvalConfig, evaluate
from .metrics import EpisodeRecord, aggregate
from .report import read_result, to_markdown, validate_result

__all__ = ["EpisodeRecord", "EvalConfig", "aggregate", "evaluate", "read_result", "to_markdown", "validate_result"]
