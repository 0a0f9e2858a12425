"""MultiTaskVecEnv: main-task and sub-skill instances side by side, stepped together.

The mix is `EnvConfig.tasks` (instances per task); slots are ordered by task id (main first), and
`task_index[k]` is slot k's task id. Returns batched torch tensors (see `make_vector_env`).

CPU: the instances are dealt into `workers` groups, each stepped in its own process
(multiprocessing `spawn` context: `fork` deadlocks SAPIEN's render workers); `workers=0` steps
them all in this process. Every vector step waits for the busiest worker, so the dealing matters:
by default round-robin (slot k to worker k mod K), so that the short-horizon sub-skills, whose
frequent resets dominate a worker's time, spread over the workers instead of all landing on the
last one; `worker_slots` gives the groups explicitly, e.g. from `balanced_slots` applied to the
per-slot step times this env measures (`mean_step_seconds`).

Episodes auto-reset on the same step: for a finished slot `obs` is the first observation of its
next episode and `info["final_obs"]` holds the last one of the finished episode; `info` values
other than `final_obs` are those of the step that ended it.
`info["step_seconds"]` is each slot's wall time for the step (its auto-reset included), which shows
what a vector step waits for.

GPU (`sim_backend="gpu"`): not implemented by this class yet. The task classes build one
sub-scene per environment (`set_scene_idxs`) and keep their state batch-first, which is what
ManiSkill's batched GPU simulation needs, but no GPU run has been made; see the README.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
import traceback

import numpy as np
import torch

from .config import SUBSKILLS, TASK_NAMES, EnvConfig

SCALAR_INFO = ("success", "fail", "reached_object", "opened", "picked", "reached_goal", "placed", "drops",
               "base_collisions", "arm_collisions", "is_holding", "prior_reward")


def expand_tasks(cfg: EnvConfig) -> list[str]:
    """The task of every slot, in task-id order."""
    unknown = set(cfg.tasks) - set(TASK_NAMES)
    if unknown:
        raise ValueError(f"env.tasks has unknown task(s) {sorted(unknown)}; tasks are {TASK_NAMES}")
    slots = [t for t in TASK_NAMES for _ in range(int(cfg.tasks.get(t, 0)))]
    if not slots:
        raise ValueError("env.tasks asks for no environment instances")
    return slots


def worker_groups(cfg: EnvConfig, num_envs: int) -> list[np.ndarray]:
    """The slots each worker process steps: `cfg.worker_slots` (checked) or round-robin."""
    if cfg.worker_slots is None:
        k = min(cfg.workers, num_envs)
        return [np.arange(w, num_envs, k) for w in range(k)]
    groups = [list(g) for g in cfg.worker_slots]
    if len(groups) != cfg.workers:
        raise ValueError(f"env.worker_slots has {len(groups)} groups, env.workers is {cfg.workers}: one group per worker")
    flat = sorted(k for g in groups for k in g)
    if flat != list(range(num_envs)) or not all(groups):
        raise ValueError(f"env.worker_slots={cfg.worker_slots}: every slot 0..{num_envs - 1} must be in exactly one "
                         "group, and no group may be empty")
    return [np.array(sorted(g)) for g in groups]


def balanced_slots(costs, workers: int) -> list[list[int]]:
    """Slots dealt over `workers` so that the busiest worker's summed cost is least.

    `costs[k]` is slot k's time per vector step (e.g. `MultiTaskVecEnv.mean_step_seconds()`). Exact
    (branch and bound over the slots, most costly first) for the mixes this env is run with; at
    most `workers` groups, each sorted, ordered by their first slot.
    """
    costs = [float(c) for c in costs]
    k = max(1, min(int(workers), len(costs)))
    order = sorted(range(len(costs)), key=lambda i: -costs[i])
    # Longest-first greedy: a good first bound, and the answer when the search is cut short.
    loads, assign = [0.0] * k, [0] * len(costs)
    for i in order:
        w = min(range(k), key=lambda j: loads[j])
        loads[w] += costs[i]
        assign[i] = w
    best = [max(loads), list(assign)]
    budget = [200_000]  # search nodes

    def search(pos: int, loads: list[float], assign: list[int]) -> None:
        if budget[0] <= 0:
            return
        budget[0] -= 1
        if pos == len(order):
            if max(loads) < best[0] - 1e-12:
                best[0], best[1] = max(loads), list(assign)
            return
        i, seen = order[pos], set()
        for w in range(k):
            if loads[w] in seen or loads[w] + costs[i] >= best[0] - 1e-12:
                continue  # equal loads are interchangeable; a bound no better than the best prunes
            seen.add(loads[w])
            loads[w] += costs[i]
            assign[i] = w
            search(pos + 1, loads, assign)
            loads[w] -= costs[i]

    search(0, [0.0] * k, [0] * len(costs))
    groups = [sorted(i for i in range(len(costs)) if best[1][i] == w) for w in range(k)]
    return sorted((g for g in groups if g), key=lambda g: g[0])


def _env_kwargs(cfg: EnvConfig) -> dict:
    return dict(episodes=cfg.episodes, difficulty=cfg.difficulty, obs_mode=cfg.obs_mode, grasp_mode=cfg.grasp_mode,
                camera_size=cfg.camera_size, horizon=cfg.max_episode_steps, waypoint_obs=cfg.waypoint_obs)


class EnvGroup:
    """Task instances stepped one after the other in one process, with same-step auto-reset."""

    def __init__(self, tasks: list[str], kwargs: dict):
        from .gym_env import make_env

        self.tasks = tasks
        self.envs = [make_env(t, **kwargs) for t in tasks]
        self._returns = np.zeros(len(tasks))
        self._lengths = np.zeros(len(tasks), dtype=np.int64)

    def reset(self, seeds):
        obs, infos = zip(*(env.reset(seed=s) for env, s in zip(self.envs, seeds, strict=True)), strict=True)
        self._returns[:] = 0
        self._lengths[:] = 0
        return _stack(obs), _pack_info(infos)

    def step(self, actions: np.ndarray):
        """One step of every instance. `info["final_obs"]` holds the last observations of the episodes
        that ended (rows `info["final_slots"]` of this group) only: elsewhere it equals `obs`, and
        leaving it out halves what a depth-mode worker sends (`MultiTaskVecEnv.step` fills it in)."""
        out_obs, final_obs, final_slots, rewards, terms, truncs, infos = [], [], [], [], [], [], []
        ep_ret = np.zeros(len(self.envs))
        ep_len = np.zeros(len(self.envs), dtype=np.int64)
        ep_success = np.zeros(len(self.envs), dtype=bool)
        seconds = np.zeros(len(self.envs))
        for k, env in enumerate(self.envs):
            t0 = time.perf_counter()
            obs, r, term, trunc, info = env.step(actions[k])
            self._returns[k] += r
            self._lengths[k] += 1
            if term or trunc:
                final_obs.append(obs)
                final_slots.append(k)
                ep_ret[k], ep_len[k], ep_success[k] = self._returns[k], self._lengths[k], bool(info["success"])
                self._returns[k], self._lengths[k] = 0.0, 0
                obs, _ = env.reset()
            seconds[k] = time.perf_counter() - t0
            out_obs.append(obs)
            rewards.append(r)
            terms.append(term)
            truncs.append(trunc)
            infos.append(info)
        info = _pack_info(infos)
        info.update(final_obs=_stack(final_obs) if final_obs else {}, final_slots=np.array(final_slots, dtype=np.int64),
                    episode_return=ep_ret, episode_length=ep_len, episode_success=ep_success, step_seconds=seconds)
        return _stack(out_obs), np.array(rewards, np.float32), np.array(terms), np.array(truncs), info

    def close(self):
        for env in self.envs:
            env.close()


def _stack(obs_list) -> dict:
    return {k: np.stack([o[k] for o in obs_list]) for k in obs_list[0]}


def _pack_info(infos) -> dict:
    out = {k: np.array([float(i.get(k, 0.0)) for i in infos], np.float32) for k in SCALAR_INFO}
    out["relevance"] = np.stack([np.asarray(i["relevance"], np.float32).reshape(len(SUBSKILLS)) for i in infos])
    return out


def lavapipe_threads(workers: int) -> int:
    """Rasteriser threads of Mesa's lavapipe per worker: the machine's cores shared out among the workers.

    A worker submits its depth renders right after physics and reads them after the reward, so
    its lavapipe threads draw while its Python runs; more threads than the worker's share of the
    cores only make the workers preempt each other. `LP_NUM_THREADS` set by the user wins.
    """
    return max(1, (os.cpu_count() or 1) // max(1, workers))


def _worker(conn, tasks, kwargs, lp_threads=1):
    os.environ.setdefault("LP_NUM_THREADS", str(lp_threads))
    # Per-step tensors are tiny: torch's intra-op threads would only compete with the other workers.
    torch.set_num_threads(1)
    try:
        group = EnvGroup(tasks, kwargs)
        conn.send(("ready", None))
    except Exception:  # noqa: BLE001 - report any start-up failure to the parent
        conn.send(("error", traceback.format_exc()))
        return
    while True:
        cmd, arg = conn.recv()
        try:
            if cmd == "reset":
                conn.send(("ok", group.reset(arg)))
            elif cmd == "step":
                conn.send(("ok", group.step(arg)))
            elif cmd == "close":
                group.close()
                conn.send(("ok", None))
                return
        except Exception:  # noqa: BLE001
            conn.send(("error", traceback.format_exc()))


class _Remote:
    def __init__(self, ctx, tasks, kwargs, lp_threads=1):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, args=(child, tasks, kwargs, lp_threads), daemon=True)
        self.proc.start()
        self.n = len(tasks)

    def call(self, cmd, arg=None):
        self.conn.send((cmd, arg))
        return self

    def result(self):
        status, value = self.conn.recv()
        if status == "error":
            raise RuntimeError(f"environment worker failed:\n{value}")
        return value


class MultiTaskVecEnv:
    def __init__(self, cfg: EnvConfig):
        if cfg.sim_backend != "cpu":
            raise ValueError(
                f"env.sim_backend={cfg.sim_backend!r}: the multi-task vector env runs the CPU backend only so far; "
                "GPU batched simulation is not wired up (see hpd_rearrange/envs/vector.py)")
        self.cfg = cfg
        self.slots = expand_tasks(cfg)
        self.task_names = TASK_NAMES
        self.num_envs = len(self.slots)
        self.task_index = torch.tensor([TASK_NAMES.index(t) for t in self.slots], dtype=torch.long)
        self._seconds, self._steps = np.zeros(self.num_envs), 0
        kwargs = _env_kwargs(cfg)
        from .gym_env import ACTION_SPACE, observation_space

        self.single_observation_space = observation_space(cfg.obs_mode, cfg.camera_size, cfg.waypoint_obs)
        self.single_action_space = ACTION_SPACE
        if cfg.workers <= 0:
            self._local = EnvGroup(self.slots, kwargs)
            self._remotes = []
        else:
            self._local = None
            ctx = mp.get_context("spawn")
            self._groups = worker_groups(cfg, self.num_envs)
            k_workers = len(self._groups)
            lp = lavapipe_threads(k_workers)
            self._remotes = [_Remote(ctx, [self.slots[k] for k in g], kwargs, lp) for g in self._groups]
            for r in self._remotes:
                if r.result() != None:  # noqa: E711 - the "ready" message carries None
                    raise RuntimeError("environment worker sent an unexpected start-up message")

    def _run(self, cmd, args_per_group):
        if self._local is not None:
            return [getattr(self._local, cmd)(args_per_group[0])]
        for r, a in zip(self._remotes, args_per_group, strict=True):
            r.call(cmd, a)
        return [r.result() for r in self._remotes]

    def _split(self, x):
        if self._local is not None:
            return [x]
        if isinstance(x, list):
            return [[x[k] for k in g] for g in self._groups]
        return [x[g] for g in self._groups]

    def _merge(self, parts):
        """Per-worker results (arrays or dicts of arrays) → one, in slot order."""
        if isinstance(parts[0], dict):
            return {k: self._merge([p[k] for p in parts]) for k in parts[0]}
        if self._local is not None:
            return parts[0]
        out = np.empty((self.num_envs, *parts[0].shape[1:]), dtype=parts[0].dtype)
        for g, part in zip(self._groups, parts, strict=True):
            out[g] = part
        return out

    def _final_obs(self, obs: dict, infos: list[dict]) -> dict:
        """The full `final_obs` batch: `obs`, with the rows of the episodes that ended replaced."""
        final = {k: v.copy() for k, v in obs.items()}
        groups = self._groups if self._local is None else [np.arange(self.num_envs)]
        for g, info in zip(groups, infos, strict=True):
            rows = g[info.pop("final_slots")]
            part = info.pop("final_obs")
            if len(rows):
                for k in final:
                    final[k][rows] = part[k]
        return final

    def mean_step_seconds(self) -> np.ndarray:
        """Each slot's mean wall time per step (auto-resets included) since the env was made."""
        return self._seconds / max(1, self._steps)

    def reset(self, seed: int | None = None) -> dict:
        seeds = [None if seed is None else seed + k for k in range(self.num_envs)]
        results = self._run("reset", self._split(seeds))
        return _torch(self._merge([r[0] for r in results]))

    def step(self, action):
        action = torch.as_tensor(action, dtype=torch.float32).detach().cpu().numpy()
        if action.shape != (self.num_envs, self.single_action_space.shape[0]):
            raise ValueError(f"action must have shape ({self.num_envs}, {self.single_action_space.shape[0]}), "
                             f"got {action.shape}")
        results = self._run("step", self._split(action))
        obs = self._merge([r[0] for r in results])
        final_obs = self._final_obs(obs, [r[4] for r in results])
        reward, term, trunc, info = (self._merge([r[i] for r in results]) for i in range(1, 5))
        info["final_obs"] = final_obs
        self._seconds += info["step_seconds"]
        self._steps += 1
        info = {k: _torch(v) for k, v in info.items()}
        info["task_index"] = self.task_index.clone()
        # The stage oracle only speaks for main-task slots.
        info["relevance"] = info["relevance"] * (self.task_index == 0).float()[:, None]
        for k in ("success", "fail", "episode_success"):
            info[k] = info[k].bool()
        return _torch(obs), torch.from_numpy(reward), torch.from_numpy(term), torch.from_numpy(trunc), info

    def close(self):
        if self._local is not None:
            self._local.close()
            self._local = None
        for r in self._remotes:
            try:
                r.call("close").result()
            except (EOFError, BrokenPipeError, RuntimeError):
                pass
            r.proc.join(timeout=10)
        self._remotes = []

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass


def _torch(x):
    if isinstance(x, dict):
        return {k: _torch(v) for k, v in x.items()}
    return torch.from_numpy(np.asarray(x))


def make_vector_env(cfg: EnvConfig) -> MultiTaskVecEnv:
    return MultiTaskVecEnv(cfg)
