"""The benchmark environments: ManiSkill tasks on Fetch, their gymnasium wrapper, the multi-task vector env.

`EnvConfig`, `TASK_NAMES` and `SUBSKILLS` import without the simulator; everything else loads
ManiSkill on first use. Importing this package registers the tasks' gymnasium ids (see
`registration.py`): `gym.make("HPDRearrange-v0", ...)` is `make_env("main", ...)`, and
`HPDRearrangeBatched-v0` etc. are the raw batched ManiSkill tasks.
"""

from __future__ import annotations

import importlib

from .config import SUBSKILLS, TASK_NAMES, EnvConfig
from .registration import BATCHED_ENV_IDS, TASK_ENV_IDS, register_task_ids

register_task_ids()

_LAZY = {
    "make_env": ".gym_env",
    "TASK_CLASSES": ".tasks",
    "MultiTaskVecEnv": ".vector",
    "make_vector_env": ".vector",
}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["BATCHED_ENV_IDS", "EnvConfig", "MultiTaskVecEnv", "SUBSKILLS", "TASK_CLASSES", "TASK_ENV_IDS", "TASK_NAMES", "make_env",
           "make_vector_env"]
