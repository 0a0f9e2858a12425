"""Configuration of the benchmark environments (one object travels from YAML to the env)."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..contract import SUBSKILLS, TASK_NAMES  # noqa: F401 - re-exported for the env modules


@dataclass
class EnvConfig:
    episodes: str = "train"  # a split name (train / easy / hard) or a path to an episode .json.gz
    difficulty: str | None = "easy"  # keep only "easy" or "hard" episodes; None keeps both
    obs_mode: str = "state"  # "state" (no images) | "depth" (head + arm depth images)
    camera_size: int = 128  # square depth images, pixels
    grasp_mode: str = "magic"  # "magic" | "physical"
    # How many environment instances run each task; a task with 0 instances is left out.
    tasks: dict[str, int] = field(default_factory=lambda: {"main": 2, "navigate": 1, "pick": 1, "place": 1, "open": 1})
    workers: int = 0  # CPU worker processes; 0 runs every instance in this process
    # Which slots each worker steps (slot indices, one list per worker); None deals them round-robin.
    # `envs.vector.balanced_slots` computes a partition from measured per-slot step times.
    worker_slots: list[list[int]] | None = None
    sim_backend: str = "cpu"  # "cpu" | "gpu" (ManiSkill batched GPU simulation)
    max_episode_steps: int | None = None  # None: each task's own budget (main task 1500)
    seed: int = 0
