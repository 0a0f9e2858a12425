"""Oracle demonstrations (`python -m hpd_rearrange.oracle demos`) as training data.

`load_demos(folders, obs_space)` reads every chunk's trajectories — observations (T + 1 per key;
depth images as float16),
actions (T, 10), the task id — checking each observation key and shape against the policy's
observation space (a mismatch names the file, the trajectory and the key). `DemoWindows` samples
minibatches of windows: `seq_len` consecutive steps of one trajectory, time-major, with the
recurrent state zeroed at each window's first step (`episode_starts`); windows are drawn
uniformly over every (trajectory, start) pair, and a window shorter than `seq_len` at a
trajectory's end is padded and masked.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from ..algos.bc import GRASP_LABELS, HINDSIGHT_RADIUS
from ..contract import GRASP_DIM, TASK_NAMES


@dataclass
class Trajectory:
    obs: dict[str, np.ndarray]  # (T + 1, ...) per key
    actions: np.ndarray  # (T, A)
    task_id: int
    source: str
    # (T,) 1 where the action is the expert's; 0 for a learner's steps before an expert takeover
    # (`oracle demos --learner`), which only give the recurrent state its context. None: all 1.
    labelled: np.ndarray | None = None

    @property
    def length(self) -> int:
        return int(self.actions.shape[0])


def load_demos(folders: list[str | Path], obs_space: gym.spaces.Dict, action_dim: int,
               max_per_folder: int | None = None) -> list[Trajectory]:
    """Every trajectory of every folder, in recording order (chunk by chunk); `max_per_folder`
    keeps the first N of each folder."""
    import h5py

    trajs: list[Trajectory] = []
    for folder in folders:
        first = len(trajs)
        chunks = sorted(Path(folder).glob("chunk_*.json"))
        if not chunks:
            raise ValueError(f"bc.demos: {folder}: no demo chunks (chunk_*.json); record them with "
                             "`python -m hpd_rearrange.oracle demos`")
        for meta_path in chunks:
            meta = json.loads(meta_path.read_text())
            task = meta.get("hpd_rearrange", {}).get("config", {}).get("task")
            if task not in TASK_NAMES:
                raise ValueError(f"{meta_path}: field hpd_rearrange.config.task is {task!r}, expected one of "
                                 f"{TASK_NAMES}")
            with h5py.File(meta_path.with_suffix(".h5"), "r") as f:
                for ep in meta["episodes"]:
                    if max_per_folder is not None and len(trajs) - first >= max_per_folder:
                        break
                    name = f"traj_{ep['episode_id']}"
                    where = f"{meta_path.with_suffix('.h5')}: {name}"
                    if name not in f:
                        raise ValueError(f"{where}: listed in the JSON but missing in the HDF5 file")
                    g = f[name]
                    actions = np.asarray(g["actions"], dtype=np.float32)
                    if actions.ndim != 2 or actions.shape[1] != action_dim:
                        raise ValueError(f"{where}: actions have shape {actions.shape}, expected (T, {action_dim})")
                    obs = {}
                    for key, space in obs_space.spaces.items():
                        if f"obs/{key}" not in g:
                            raise ValueError(f"{where}: observation {key!r} is missing (the demos were recorded "
                                             "with another obs_mode?)")
                        # Depth images are kept as float16 (half the memory; ~1 mm at 2 m), state as float32.
                        arr = np.asarray(g[f"obs/{key}"], dtype=np.float16 if len(space.shape) >= 2 else np.float32)
                        if arr.shape != (actions.shape[0] + 1, *space.shape):
                            raise ValueError(f"{where}: observation {key!r} has shape {arr.shape}, expected "
                                             f"({actions.shape[0] + 1}, {', '.join(map(str, space.shape))})")
                        if not np.isfinite(arr).all():
                            raise ValueError(f"{where}: observation {key!r} has non-finite values")
                        obs[key] = arr
                    labelled = None
                    if "expert_steps" in g:
                        labelled = np.asarray(g["expert_steps"], dtype=np.float32)
                        if labelled.shape != (actions.shape[0],):
                            raise ValueError(f"{where}: expert_steps has shape {labelled.shape}, expected "
                                             f"({actions.shape[0]},)")
                    trajs.append(Trajectory(obs, actions, TASK_NAMES.index(task), where, labelled))
    if not trajs:
        raise ValueError(f"bc.demos: no trajectories in {[str(f) for f in folders]}")
    return trajs


def relabel_grasp(traj: Trajectory, mode: str, radius: float = HINDSIGHT_RADIUS) -> Trajectory:
    """The grasp dimension's targets for cloning (`bc.grasp_labels`).

    The expert commands the grasp on the one step it closes and 0 ("no change") otherwise, so a
    cloned policy must hit the +0.5 threshold on one step in ~200 (measured: it never did).
    - `expert`: the recorded commands unchanged.
    - `latched`: +1 on every step after which the gripper holds something (object or handle),
      −1 on every other step: the state the expert keeps, which the env's hysteresis turns into
      the same grasps and releases.
    - `hindsight`: `latched`, and the steps just before the expert grasps the target at its start
      position on which the gripper was already within `radius` of it are +1 too. A grasp command
      holds while it stays above +0.5 and attaches the target once the gripper comes within the
      magic grasp's 0.15 m (`envs/grasp.py`), so grasping early on the final approach does what
      the expert's one-step grasp does, and the label need not fall on one exact step.
    """
    if mode == "expert":
        return traj
    if mode not in GRASP_LABELS:
        raise ValueError(f"bc.grasp_labels: expected one of {GRASP_LABELS}, got {mode!r}")
    held = traj.obs["is_holding"][:, 0] > 0.5
    labels = np.where(held[1:], 1.0, -1.0).astype(np.float32)
    if mode == "hindsight":
        dist = np.linalg.norm(traj.obs["obj_start"][:, 3:6], axis=1)  # target start in the gripper frame
        for onset in np.nonzero(held[1:] & ~held[:-1])[0]:
            if dist[onset] >= radius:
                continue  # a handle, or the object after it moved: only the latched label
            t = onset - 1
            while t >= 0 and not held[t] and dist[t] < radius:
                labels[t] = 1.0
                t -= 1
    actions = traj.actions.copy()
    actions[:, GRASP_DIM] = labels
    return Trajectory(traj.obs, actions, traj.task_id, traj.source, traj.labelled)


@dataclass
class Window:
    obs: dict[str, torch.Tensor]  # (L, B, ...)
    actions: torch.Tensor  # (L, B, A)
    mask: torch.Tensor  # (L, B) 1 where the step exists
    episode_starts: torch.Tensor  # (L, B) bool
    task_ids: torch.Tensor  # (B,)
    prev_actions: torch.Tensor  # (L, B, A) the demo's previous action (0 at the trajectory's start)


def _first_window(t: Trajectory, seq_len: int) -> int:
    if t.labelled is None or not t.labelled.any():
        return 0
    return max(0, int(np.argmax(t.labelled > 0)) - seq_len + 1)


class DemoWindows:
    """Windows of `seq_len` steps from random steps, or (`full_episodes`) whole trajectories from
    their first step, `seq_len` then being the longest trajectory's length."""

    def __init__(self, trajs: list[Trajectory], seq_len: int, seed: int = 0, full_episodes: bool = False):
        self.trajs = trajs
        self.seq_len = max(t.length for t in trajs) if full_episodes else seq_len
        if full_episodes:
            self.starts = np.stack([np.arange(len(trajs)), np.zeros(len(trajs), dtype=np.int64)], 1)
        else:
            # windows that hold at least one labelled step (the learner's prefix is context only)
            per_traj = []
            for i, t in enumerate(trajs):
                steps = np.arange(_first_window(t, seq_len), t.length)
                per_traj.append(np.stack([np.full(len(steps), i), steps], 1))
            self.starts = np.concatenate(per_traj)
        self._transitions = sum(t.length for t in trajs)
        self.rng = np.random.default_rng(seed)

    @property
    def transitions(self) -> int:
        return int(self._transitions)

    def sample(self, batch: int) -> Window:
        picks = self.starts[self.rng.integers(0, len(self.starts), batch)]
        return self.window(picks)

    def window(self, picks: np.ndarray) -> Window:
        L, B = self.seq_len, len(picks)
        t0 = self.trajs[0]
        obs = {k: np.zeros((L, B, *v.shape[1:]), np.float32) for k, v in t0.obs.items()}
        act = np.zeros((L, B, t0.actions.shape[1]), np.float32)
        prev = np.zeros_like(act)
        mask = np.zeros((L, B), np.float32)
        starts = np.zeros((L, B), bool)
        starts[0] = True
        tasks = np.zeros(B, np.int64)
        for b, (i, s) in enumerate(picks):
            t = self.trajs[int(i)]
            n = min(L, t.length - int(s))
            for k in obs:
                obs[k][:n, b] = t.obs[k][s:s + n]
            act[:n, b] = t.actions[s:s + n]
            if s > 0:
                prev[0, b] = t.actions[s - 1]
            prev[1:n, b] = t.actions[s:s + n - 1]
            mask[:n, b] = 1.0 if t.labelled is None else t.labelled[s:s + n]
            tasks[b] = t.task_id
        return Window({k: torch.from_numpy(v) for k, v in obs.items()}, torch.from_numpy(act),
                      torch.from_numpy(mask), torch.from_numpy(starts), torch.from_numpy(tasks), torch.from_numpy(prev))

    def all_states(self) -> dict[str, torch.Tensor]:
        """Every recorded state vector (for the observation normaliser, which leaves images alone)."""
        keys = [k for k, v in self.trajs[0].obs.items() if v.ndim == 2]
        return {k: torch.from_numpy(np.concatenate([t.obs[k] for t in self.trajs])) for k in keys}
