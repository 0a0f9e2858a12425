"""The benchmark environments: ManiSkill tasks on Fetch, their gymnasium wrapper, the multi-task vector env.

`EnvConfig`, `TASK_NAMES` and `SUBSKILLS` import without the simulator (the trainer and the
algorithms use them); everything else loads ManiSkill on first use. Loading `tasks` registers the
five tasks with gymnasium (HPDRearrange-v0, HPDNavigate-v0, HPDPick-v0, HPDPlace-v0, HPDOpen-v0).
"""

from __future__ import annotations

import importlib

from .config import SUBSKILLS, TASK_NAMES, EnvConfig

_LAZY = {
    "make_env": ".gym_env",
    "TASK_CLASSES": ".tasks",
    "TASK_ENV_IDS": ".tasks",
    "MultiTaskVecEnv": ".vector",
    "make_vector_env": ".vector",
}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["EnvConfig", "MultiTaskVecEnv", "SUBSKILLS", "TASK_CLASSES", "TASK_ENV_IDS", "TASK_NAMES", "make_env",
           "make_vector_env"]
