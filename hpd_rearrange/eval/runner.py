"""Running evaluation episodes: one (split, episode, seed) job at a time, in-process or in workers.

Each job resets the env with `env.reset(seed=seed, options={"episode_index": k})`, resets the
policy with seed words (seed, split, k), and steps until the episode ends (success, or the
horizon: 1500 steps on the main task). Workers are `spawn` processes (forking a process that
has a renderer deadlocks), each with one env per split and the policy built for it; jobs come
from a shared queue, so a slow episode does not hold up the others. A worker that raises sends
its traceback back; the evaluation stops with it and nothing is written.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import time
import traceback
from dataclasses import dataclass

from .metrics import EpisodeRecord
from .policies import PolicySpec, build_policy
from .splits import EVAL_SPLITS, file_sha256

SPLIT_CODE = {name: i for i, name in enumerate(EVAL_SPLITS)}


@dataclass(frozen=True)
class Job:
    split: str
    episode_index: int
    seed: int


@dataclass(frozen=True)
class RunSettings:
    """What every worker needs to build its envs and policy (picklable)."""

    policy: PolicySpec
    task: str = "main"  # the main task or a sub-skill, started from the split's episodes
    obs_mode: str = "state"
    camera_size: int = 128
    grasp_mode: str = "magic"
    horizon: int | None = None  # None: the task's own (1500); smaller only for tests and smoke runs
    split_sha256: tuple[tuple[str, str], ...] = ()  # (split, sha256) the files must still have
    torch_threads: int = 0  # 0: leave torch's default
    waypoint_obs: bool = False  # the privileged waypoint observation (checkpoints trained with it)


class EvalWorkerError(RuntimeError):
    """An episode raised in a worker (the message holds the worker's traceback)."""


class EpisodeRunner:
    """One env per split (built on first use) and the policy for it; runs jobs."""

    def __init__(self, settings: RunSettings):
        self.settings = settings
        self._envs: dict[str, tuple[object, object]] = {}
        if settings.torch_threads:
            import torch

            torch.set_num_threads(settings.torch_threads)

    def _env(self, split: str):
        if split not in self._envs:
            from ..envs import make_env
            from ..episodes.store import split_path

            s = self.settings
            pinned = dict(s.split_sha256).get(split)
            if pinned is not None and file_sha256(split_path(split)) != pinned:
                raise RuntimeError(f"{split_path(split)}: the split file changed during the evaluation "
                                   f"(sha256 no longer {pinned})")
            env = make_env(s.task, episodes=split, obs_mode=s.obs_mode, camera_size=s.camera_size,
                           grasp_mode=s.grasp_mode, horizon=s.horizon, episode_order="sequential",
                           waypoint_obs=s.waypoint_obs)
            self._envs[split] = (env, build_policy(s.policy, env, s.task))
        return self._envs[split]

    def run(self, job: Job) -> EpisodeRecord:
        env, policy = self._env(job.split)
        t0 = time.perf_counter()
        obs, info = env.reset(seed=job.seed, options={"episode_index": job.episode_index})
        policy.reset((job.seed, SPLIT_CODE[job.split], job.episode_index))
        ep = env.unwrapped.ep[0]
        horizon = env.unwrapped.horizon
        steps, total, terminated, truncated = 0, 0.0, False, False
        while not (terminated or truncated):
            obs, reward, terminated, truncated, info = env.step(policy.act(obs))
            total += reward
            steps += 1
            # The budget is also enforced here, so an env whose truncation flag is lost (ManiSkill's
            # registration wrapper used to force it to False) cannot run an episode forever.
            truncated = truncated or steps >= horizon
        return EpisodeRecord(
            split=job.split, episode_index=job.episode_index, episode_id=ep.episode_id, difficulty=ep.difficulty,
            seed=job.seed, success=bool(info["success"]), steps=steps, episode_return=float(total),
            reached_object=bool(info["reached_object"]), opened=bool(info["opened"]), picked=bool(info["picked"]),
            reached_goal=bool(info["reached_goal"]), placed=bool(info["placed"]),
            base_collisions=int(info["base_collisions"]), arm_collisions=int(info["arm_collisions"]),
            drops=int(info["drops"]), final_dist_obj_goal=round(float(info["dist_obj_goal"]), 4),
            failure=getattr(policy, "failure", None),
            wall_s=round(time.perf_counter() - t0, 3))

    def close(self) -> None:
        for env, _ in self._envs.values():
            env.close()
        self._envs.clear()


def _worker(settings: RunSettings, jobs, results) -> None:
    runner = None
    try:
        runner = EpisodeRunner(settings)
        while True:
            job = jobs.get()
            if job is None:
                break
            try:
                results.put(("ok", runner.run(job)))
            except Exception:  # noqa: BLE001 - sent to the parent, which stops the evaluation
                results.put(("error", job, traceback.format_exc()))
                break
    except Exception:  # noqa: BLE001 - e.g. the env or the policy cannot be built
        results.put(("error", None, traceback.format_exc()))
    finally:
        if runner is not None:
            runner.close()


def run_jobs(settings: RunSettings, jobs: list[Job], workers: int, progress=None) -> list[EpisodeRecord]:
    """Every job's record (in job order). `progress(record)` is called as each one finishes."""
    if workers <= 0:
        runner = EpisodeRunner(settings)
        out = []
        try:
            for job in jobs:
                try:
                    out.append(runner.run(job))
                except Exception as e:  # noqa: BLE001 - the same error type as from a worker
                    raise EvalWorkerError(f"episode {job} failed: {type(e).__name__}: {e}") from e
                if progress:
                    progress(out[-1])
        finally:
            runner.close()
        return out
    ctx = mp.get_context("spawn")
    job_q, res_q = ctx.Queue(), ctx.Queue()
    for job in jobs:
        job_q.put(job)
    workers = min(workers, len(jobs))
    for _ in range(workers):
        job_q.put(None)
    procs = [ctx.Process(target=_worker, args=(settings, job_q, res_q), daemon=True) for _ in range(workers)]
    for p in procs:
        p.start()
    done: dict[Job, EpisodeRecord] = {}
    try:
        while len(done) < len(jobs):
            try:
                msg = res_q.get(timeout=2.0)
            except queue.Empty:
                dead = [p for p in procs if not p.is_alive() and p.exitcode not in (0, None)]
                if dead or not any(p.is_alive() for p in procs):
                    codes = [p.exitcode for p in procs]
                    raise EvalWorkerError(f"evaluation worker(s) died (exit codes {codes}) with "
                                          f"{len(jobs) - len(done)} episode(s) left") from None
                continue
            if msg[0] == "error":
                where = "while starting" if msg[1] is None else f"on {msg[1]}"
                raise EvalWorkerError(f"evaluation worker failed {where}:\n{msg[2]}")
            rec: EpisodeRecord = msg[1]
            done[Job(rec.split, rec.episode_index, rec.seed)] = rec
            if progress:
                progress(rec)
    finally:
        for p in procs:
            if p.is_alive() and len(done) < len(jobs):
                p.terminate()
        for p in procs:
            p.join(timeout=10)
        job_q.close()
        res_q.close()
    return [done[j] for j in jobs]
