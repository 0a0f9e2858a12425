"""`evaluate(EvalConfig)`: score a policy on the leaderboard splits and write its result.

Order of work, so that bad input fails before anything runs or is written: resolve the policy
(a checkpoint is loaded and its observation spec checked against the env's), hash and load
each split (pinned SHA-256, scene hashes), then run every (split, episode, seed) job, then
record the videos into a temporary folder, and only then write `results.md` and `results.json`
(atomically) and move the videos into place.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..contract import TASK_HORIZONS, TASK_NAMES
from .metrics import EpisodeRecord
from .policies import POLICY_KINDS, CheckpointPolicy, PolicySpec, checkpoint_env_settings, describe_checkpoint
from .report import build_result, oracle_source_sha256, write_result
from .runner import Job, RunSettings, run_jobs
from .splits import EVAL_SPLITS, check_split, read_pins


@dataclass
class EvalConfig:
    policy: str = "random"  # random | oracle | checkpoint
    task: str = "main"  # main | navigate | pick | place | open (sub-skills start from the splits' episodes)
    checkpoint: str | None = None  # path of a training checkpoint (policy=checkpoint)
    name: str | None = None  # row name in tables (default: the policy kind, or the checkpoint's run folder)
    splits: list[str] = field(default_factory=lambda: list(EVAL_SPLITS))
    seeds: int = 3  # seeds 0 .. seeds-1
    seed_offset: int = 0  # first seed
    episodes_limit: int | None = None  # evaluate only the first K episodes of each split (reduced run)
    max_steps: int | None = None  # horizon override, for tests and smoke runs (reduced run)
    grasp_mode: str = "magic"
    workers: int = 2  # 0: in this process
    video: int = 0  # record this many episodes per split as mp4 (seed = first seed)
    out: str | None = None  # results folder (default runs/eval/<name>)
    progress: bool = True

    def __post_init__(self) -> None:
        if self.task not in TASK_NAMES:
            raise ValueError(f"--task must be one of {TASK_NAMES}, got {self.task!r}")
        if self.policy not in POLICY_KINDS:
            raise ValueError(f"--policy must be one of {POLICY_KINDS}, got {self.policy!r}")
        if self.policy == "checkpoint" and not self.checkpoint:
            raise ValueError("--policy checkpoint needs --checkpoint PATH")
        if self.policy != "checkpoint" and self.checkpoint:
            raise ValueError(f"--checkpoint is only for --policy checkpoint (got --policy {self.policy})")
        bad = [s for s in self.splits if s not in EVAL_SPLITS]
        if bad or not self.splits or len(set(self.splits)) != len(self.splits):
            raise ValueError(f"--splits must name distinct splits of {EVAL_SPLITS}, got {self.splits}")
        self.splits = [s for s in EVAL_SPLITS if s in self.splits]  # table order
        for key in ("seeds", "episodes_limit", "max_steps"):
            v = getattr(self, key)
            if v is not None and v < 1:
                raise ValueError(f"--{key.replace('_', '-')} must be >= 1, got {v}")
        if self.workers < 0 or self.video < 0:
            raise ValueError("--workers and --video must be >= 0")

    @property
    def seed_list(self) -> list[int]:
        return list(range(self.seed_offset, self.seed_offset + self.seeds))

    def row_name(self) -> str:
        if self.name:
            return self.name
        if self.policy == "checkpoint":
            p = Path(self.checkpoint)
            base = p.parent.parent.name if p.parent.name == "checkpoints" and p.parent.parent.name else p.stem
        else:
            base = self.policy
        return base if self.task == "main" else f"{base}-{self.task}"


def _progress_bar(total: int, enabled: bool):
    from tqdm import tqdm

    bar = tqdm(total=total, desc="episodes", unit="ep", disable=not enabled, dynamic_ncols=True)
    count = {"done": 0, "success": 0}

    def update(rec) -> None:
        count["done"] += 1
        count["success"] += int(rec.success)
        bar.update(1)
        bar.set_postfix(success=f"{100.0 * count['success'] / count['done']:.0f}%",
                        last=f"{rec.split}[{rec.episode_index}]")

    return bar, update


class _ResetOnFirstAct:
    """Adapts a leaderboard policy to `record_episode`, which resets the env but not the policy."""

    def __init__(self, policy, seed_words):
        self.policy, self.seed_words, self.started = policy, seed_words, False

    def act(self, obs):
        if not self.started:
            self.policy.reset(self.seed_words)
            self.started = True
        return self.policy.act(obs)


def record_videos(cfg: EvalConfig, settings: RunSettings, folder: Path) -> list[dict]:
    """`cfg.video` episodes per split (the first ones, first seed), head | arm depth | third person."""
    from ..envs import make_env
    from ..envs.record import record_episode
    from .policies import build_policy
    from .runner import SPLIT_CODE

    out = []
    seed = cfg.seed_list[0]
    for split in cfg.splits:
        env = make_env(cfg.task, episodes=split, obs_mode="depth", camera_size=settings.camera_size,
                       grasp_mode=settings.grasp_mode, horizon=settings.horizon, render_mode="rgb_array",
                       waypoint_obs=settings.waypoint_obs)
        try:
            policy = build_policy(settings.policy, env, cfg.task)
            n = min(cfg.video, env.unwrapped.num_episodes, cfg.episodes_limit or cfg.video)
            for k in range(n):
                name = f"{split}_{k:03d}_seed{seed}.mp4"
                summary = record_episode(env, _ResetOnFirstAct(policy, (seed, SPLIT_CODE[split], k)), folder / name,
                                         seed=seed, options={"episode_index": k})
                out.append({"split": split, "episode_index": k, "seed": seed, "path": f"videos/{name}",
                            "steps": summary["steps"], "success": summary["success"]})
        finally:
            env.close()
    return out


PARTIAL = ".partial.jsonl"


def settings_digest(settings: RunSettings, oracle_source: str | None) -> str:
    """What the records of a stopped run must have been made with to be reused: the policy (and
    checkpoint hash), task, observations, grasp mode, horizon, split hashes and oracle source."""
    import hashlib

    same = dataclasses.replace(settings, torch_threads=0)  # the worker count may change between runs
    text = json.dumps({"settings": repr(same), "oracle_source": oracle_source}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


class PartialRecords:
    """Finished episodes of an evaluation in progress, one JSON line each after a header line with
    the settings digest, so a stopped evaluation resumes (`evaluate` keeps those whose digest
    matches and deletes the file once the results are written). A line cut by a kill is dropped."""

    def __init__(self, path: Path, digest: str):
        self.path, self.digest, self._fh = path, digest, None

    def load(self) -> dict:
        if not self.path.is_file():
            return {}
        lines = self.path.read_text().splitlines()
        try:
            header = json.loads(lines[0]) if lines else {}
        except json.JSONDecodeError:
            header = {}
        if header.get("settings_digest") != self.digest:
            self.path.unlink()  # another configuration's episodes: start over
            return {}
        out = {}
        for line in lines[1:]:
            try:
                rec = EpisodeRecord.from_dict(json.loads(line))
            except (json.JSONDecodeError, ValueError, TypeError):
                continue
            out[Job(rec.split, rec.episode_index, rec.seed)] = rec
        return out

    def append(self, rec) -> None:
        if self._fh is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            new = not self.path.is_file()
            self._fh = self.path.open("a")
            if new:
                self._fh.write(json.dumps({"settings_digest": self.digest}) + "\n")
        self._fh.write(json.dumps(rec.to_dict()) + "\n")
        self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def remove(self) -> None:
        self.close()
        self.path.unlink(missing_ok=True)


def evaluate(cfg: EvalConfig) -> dict:
    """Run the evaluation of `cfg`, write `<out>/results.{json,md}`, return the result document."""
    t_start = time.perf_counter()
    name = cfg.row_name()
    out_dir = Path(cfg.out) if cfg.out else Path("runs") / "eval" / name
    # 1. the policy (checkpoint loaded and checked against the env's observation space)
    obs_mode, camera_size, waypoint, ckpt_desc = "state", 128, False, None
    if cfg.policy == "checkpoint":
        from ..envs.gym_env import ACTION_SPACE, observation_space

        ckpt, ckpt_desc = describe_checkpoint(cfg.checkpoint)
        env_settings = checkpoint_env_settings(cfg.checkpoint, ckpt)
        obs_mode, camera_size = env_settings["obs_mode"], env_settings["camera_size"]
        waypoint = env_settings["waypoint_obs"]
        CheckpointPolicy(cfg.checkpoint, observation_space(obs_mode, camera_size, waypoint), ACTION_SPACE, ckpt=ckpt,
                         task=cfg.task)
    spec = PolicySpec(cfg.policy, cfg.checkpoint, ckpt_desc["sha256"] if ckpt_desc else None)
    # 2. the splits (pinned file hashes, scene hashes)
    pins = read_pins()
    infos = {s: check_split(s, pins) for s in cfg.splits}
    counts = {s: min(infos[s].num_episodes, cfg.episodes_limit or infos[s].num_episodes) for s in cfg.splits}
    seeds = cfg.seed_list
    horizon = cfg.max_steps or TASK_HORIZONS[cfg.task]
    settings = RunSettings(spec, cfg.task, obs_mode, camera_size, cfg.grasp_mode, cfg.max_steps,
                           tuple((s, infos[s].sha256) for s in cfg.splits), torch_threads=1 if cfg.workers else 0,
                           waypoint_obs=waypoint)
    # 3. the episodes; finished ones of a stopped run with the same settings are kept
    jobs = [Job(s, k, seed) for s in cfg.splits for seed in seeds for k in range(counts[s])]
    source = oracle_source_sha256() if cfg.policy == "oracle" else None
    partial = PartialRecords(out_dir / PARTIAL, settings_digest(settings, source))
    kept = partial.load()
    todo = [j for j in jobs if j not in kept]
    if kept and cfg.progress:
        print(f"resuming: {len(jobs) - len(todo)} of {len(jobs)} episodes done before ({partial.path})")
    bar, update = _progress_bar(len(todo), cfg.progress)

    def finished(rec) -> None:
        partial.append(rec)
        update(rec)

    try:
        fresh = run_jobs(settings, todo, cfg.workers, finished) if todo else []
    finally:
        bar.close()
        partial.close()
    by_job = {**kept, **{Job(r.split, r.episode_index, r.seed): r for r in fresh}}
    records = [by_job[j] for j in jobs]
    # 4. videos, into a temporary folder beside the results
    videos, tmp_videos = [], None
    if cfg.video:
        out_dir.mkdir(parents=True, exist_ok=True)
        tmp_videos = Path(tempfile.mkdtemp(prefix=".videos.", dir=out_dir))
    try:
        if tmp_videos is not None:
            videos = record_videos(cfg, settings, tmp_videos)
        split_block = {s: {**infos[s].to_dict(), "evaluated": counts[s]} for s in cfg.splits}
        policy = {"kind": cfg.policy, "checkpoint": ckpt_desc,
                  **({"source_sha256": oracle_source_sha256()} if cfg.policy == "oracle" else {})}
        config = {"task": cfg.task, "splits": cfg.splits, "seeds": seeds, "episodes_limit": cfg.episodes_limit,
                  "horizon": horizon, "waypoint_obs": waypoint,
                  "grasp_mode": cfg.grasp_mode, "obs_mode": obs_mode, "camera_size": camera_size,
                  "workers": cfg.workers, "video": cfg.video, "eval_config": asdict(cfg)}
        doc = build_result(name, policy, config, split_block, records, time.perf_counter() - t_start, videos)
        write_result(out_dir, doc)
        if tmp_videos is not None:
            final = out_dir / "videos"
            if final.exists():
                shutil.rmtree(final)
            tmp_videos.rename(final)
            tmp_videos = None
    finally:
        if tmp_videos is not None:
            shutil.rmtree(tmp_videos, ignore_errors=True)
    partial.remove()
    doc["out_dir"] = str(out_dir)
    return doc
