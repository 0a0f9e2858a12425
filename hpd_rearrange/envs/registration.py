"""The gymnasium ids of the five tasks, registered without loading the simulator.

Two ids per task:

- `HPDRearrange-v0`, `HPDNavigate-v0`, `HPDPick-v0`, `HPDPlace-v0`, `HPDOpen-v0`: the env users
  get from `make_env(task, ...)` — one CPU instance, numpy observations, truncation at the task's
  horizon (or `horizon=`), gymnasium's env checker on.
- `HPDRearrangeBatched-v0`, ...: the raw ManiSkill task (batch-first torch tensors, `num_envs`,
  `sim_backend`), for ManiSkill's wrappers and tools (RecordEpisode, trajectory replay). It
  truncates at the horizon itself; no time-limit wrapper is added (ManiSkill's own one, with no
  step limit, would overwrite that truncation with False).
"""

from __future__ import annotations

import gymnasium as gym

from ..contract import TASK_NAMES

_CLASS_NAMES = {"main": "MainTask", "navigate": "NavigateTask", "pick": "PickTask", "place": "PlaceTask",
                "open": "OpenTask"}
TASK_ENV_IDS = {"main": "HPDRearrange-v0", "navigate": "HPDNavigate-v0", "pick": "HPDPick-v0",
                "place": "HPDPlace-v0", "open": "HPDOpen-v0"}
BATCHED_ENV_IDS = {t: env_id.replace("-v0", "Batched-v0") for t, env_id in TASK_ENV_IDS.items()}


def register_task_ids() -> None:
    """Register both ids of every task with gymnasium (idempotent; entry points load lazily)."""
    assert set(TASK_ENV_IDS) == set(TASK_NAMES)
    for task in TASK_NAMES:
        if TASK_ENV_IDS[task] not in gym.registry:
            gym.register(TASK_ENV_IDS[task], entry_point="hpd_rearrange.envs.gym_env:make_env",
                         kwargs={"task": task})
        if BATCHED_ENV_IDS[task] not in gym.registry:
            gym.register(BATCHED_ENV_IDS[task], entry_point=f"hpd_rearrange.envs.tasks:{_CLASS_NAMES[task]}",
                         disable_env_checker=True)
