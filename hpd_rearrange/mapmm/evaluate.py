"""Scoring base policies of the map-based system on its pinned evaluation sets, in Table I's layout.

A policy is anything with `act(obs, env) -> (N, 2) action tensor` for a `MapMMVecEnv` playing
fixed episodes: main-task episodes on main rows, or a sub-skill's generated episodes on that
sub-skill's rows (the policy then observes the sub-skill's task id, as in training). `play_episodes` plays every episode once (rows run in parallel,
`num_envs` at a time) and returns one record per episode: episode id, IK failures, base
collisions, completed, length and return — the input of `metrics.episode_metrics` — and, to see
where a policy fails, the number of goals reached and the IK failures per goal it was working on
(`ik_failures_by_goal`, e.g. {"door_open": 17, "pick": 3}), and in episodes with a door the
largest angle it was opened to (`max_door_angle`, rad; its goal is `door.open_angle`), and whether
it ended by the step limit (`truncated`). A diagnostic that needs more than the records passes
`on_step`, called after every step with what the policy saw and did (see `play_episodes`).

Checkpoints (SAC, `env_kind: mapmm`) act deterministically with tanh of the actor's mean under the
main task's id (`--stochastic` samples instead; `--teachers`: under the id of the sub-skill the
stage oracle names, i.e. the composed teachers of SSD, a privileged diagnostic). The env and a
deterministic policy are deterministic, so the spread of a Table I cell comes from training seeds: pass one checkpoint
per seed and the cell is mean ± std over them (population std, as `metrics.summarize_runs`).
Checkpoints load with `weights_only=True` and are checked against the env's observation layout
before any weight is read. The env is the evaluation protocol's (speeds, IK, head start, rewards at
their defaults) except for the interface a checkpoint was trained with (`INTERFACE_FIELDS`:
End-to-End's joint actions, the scaling of the observed gripper velocity), which a policy names in
its `env_overrides`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import torch

from .config import MapMMConfig
from .env import MapMMVecEnv
from .spec import GOAL_NAMES, MapEpisode

Policy = Callable[[dict[str, torch.Tensor], MapMMVecEnv], torch.Tensor]
# on_step(first episode index of the chunk, obs acted on, action, goal code per row, step info, live rows)
StepHook = Callable[[int, dict[str, torch.Tensor], torch.Tensor, torch.Tensor, dict, torch.Tensor], None]
# The MapMMConfig fields that are the policy's interface (what it outputs and observes) rather than
# the evaluation protocol.
INTERFACE_FIELDS = ("action_mode", "joint_speed", "scaled_velocity_obs")


class CheckpointPolicy:
    """A SAC checkpoint's actor acting on the main task (task id 0 is what the env observes on main rows)."""

    def __init__(self, path: str | Path, stochastic: bool = False, seed: int = 0, teachers: bool = False):
        from ..train.checkpoint import describe, load_checkpoint, load_sac_actor

        self.path = Path(path)
        ckpt = load_checkpoint(self.path)
        trained = ckpt.get("config", {}).get("mapmm", {}) if isinstance(ckpt.get("config"), dict) else {}
        self.env_overrides = {k: trained[k] for k in INTERFACE_FIELDS if k in trained}
        probe = MapMMVecEnv(MapMMConfig(tasks={"main": 1}, **self.env_overrides))
        self.actor, self.layout = load_sac_actor(self.path, probe.single_observation_space, probe.action_dim, ckpt)
        self.info = describe(self.path, ckpt)
        self.stochastic = stochastic
        self.teachers = teachers
        self.generator = torch.Generator().manual_seed(seed)

    @torch.no_grad()
    def __call__(self, obs: dict[str, torch.Tensor], env: MapMMVecEnv) -> torch.Tensor:
        if self.teachers:
            obs = {**obs, "task_id": stage_task_ids(env)}
        mean, log_std = self.actor.dist(self.layout.flatten(obs))
        if not self.stochastic:
            return torch.tanh(mean)
        noise = torch.randn(mean.shape, generator=self.generator)
        return torch.tanh(mean + log_std.exp() * noise)


def stage_task_ids(env: MapMMVecEnv) -> torch.Tensor:
    """(N, tasks) one-hot task ids of the sub-skill the stage oracle names on each main row: acting
    under them plays the sub-skill teachers SSD distils from, composed by the (privileged) oracle."""
    rel = env.stage_relevance()
    if not bool((rel.sum(1) == 1).all()):
        raise ValueError("stage_task_ids: every row must be a main row with exactly one relevant sub-skill")
    return torch.cat([torch.zeros(env.num_envs, 1), rel], dim=1)


def play_episodes(episodes: Sequence[MapEpisode], main_task: str, policy: Policy, num_envs: int | None = None,
                  progress: bool = False, desc: str = "eval", traces: dict | None = None,
                  on_step: StepHook | None = None) -> list[dict]:
    """Every episode once; records in the episodes' order. `traces`: {episode index: draw.Trace}
    to fill with those episodes' base path, gripper, failures and local maps (for pictures).
    `on_step(start, obs, action, goal, info, live)`: called after each step of a chunk of episodes
    `start`, `start + 1`, ... with the observation the policy acted on, its action, the goal code
    each row was working on, the step's info and the rows that were still live (rows that had
    already ended stepped with a zero action; ignore them)."""
    traces = traces if traces is not None else {}
    if not episodes:
        raise ValueError("play_episodes: no episodes")
    records: list[dict | None] = [None] * len(episodes)
    num_envs = min(num_envs or len(episodes), len(episodes))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(episodes), desc=desc, dynamic_ncols=True)
    overrides = dict(getattr(policy, "env_overrides", {}))
    if set(overrides) - set(INTERFACE_FIELDS):
        raise ValueError(f"policy env_overrides {sorted(set(overrides) - set(INTERFACE_FIELDS))}: only {INTERFACE_FIELDS} "
                         "may differ from the evaluation env")
    task = episodes[0].task
    rows_of = "main" if task == main_task else task  # a sub-skill's episodes play on its own rows
    for start in range(0, len(episodes), num_envs):
        chunk = list(episodes[start:start + num_envs])
        env = MapMMVecEnv(MapMMConfig(main_task=main_task, tasks={rows_of: len(chunk)}, **overrides), episodes=chunk)
        obs = env.reset(seed=0)
        live = torch.ones(len(chunk), dtype=torch.bool)
        rows = torch.arange(len(chunk))
        by_goal: list[dict[str, int]] = [{} for _ in chunk]  # IK failures per goal the row was working on
        door_max = torch.zeros(len(chunk))
        while live.any():
            goal = env.goal_codes[rows, env.goal_index.clamp(max=env.goal_codes.shape[1] - 1)]
            seen_obs = obs
            action = policy(obs, env)
            if action.shape != (len(chunk), env.action_dim):
                raise ValueError(f"policy returned an action of shape {tuple(action.shape)}, expected "
                                 f"{(len(chunk), env.action_dim)}")
            for r, tr in ((r, traces.get(start + r)) for r in range(len(chunk))):
                if tr is not None and live[r]:
                    tr.base.append(env.base[r].tolist())
                    tr.grip.append(env.achieved_world()[r, :2].tolist())
            obs, _, term, trunc, info = env.step(torch.where(live.unsqueeze(1), action, torch.zeros_like(action)))
            done = (term | trunc) & live
            if on_step is not None:
                on_step(start, seen_obs, action, goal, info, live)
            door_max = torch.where(live, torch.maximum(door_max, info["door_angle"]), door_max)
            for r in (info["ik_failure"] & live).nonzero().flatten().tolist():
                name = GOAL_NAMES[int(goal[r])]
                by_goal[r][name] = by_goal[r].get(name, 0) + 1
            for r, tr in ((r, traces.get(start + r)) for r in range(len(chunk))):
                if tr is not None and live[r]:
                    seen = info["final_obs"] if bool(done[r]) else obs
                    tr.ik_failure.append(bool(info["ik_failure"][r]))
                    tr.base_collision.append(bool(info["base_collision"][r]))
                    tr.door_angle.append(float(info["door_angle"][r]))
                    tr.local_maps.append(seen["local_map"][r, 0].numpy().copy())
                    if bool(done[r]):
                        tr.success = bool(info["success"][r])
            for r in done.nonzero().flatten().tolist():
                records[start + r] = {"episode_id": chunk[r].episode_id, "ik_failures": int(info["ik_failures"][r]),
                                      "base_collisions": int(info["base_collisions"][r]),
                                      "completed": bool(info["success"][r]),
                                      "length": int(info["episode_length"][r]),
                                      "return": round(float(info["episode_return"][r]), 4),
                                      "truncated": bool(trunc[r]),
                                      "goals_reached": int(info["goal_index"][r]),
                                      "ik_failures_by_goal": by_goal[r]}
                if chunk[r].door is not None:
                    records[start + r]["max_door_angle"] = round(float(door_max[r]), 4)
                if bar is not None:
                    bar.update(1)
            live &= ~done
        env.close()
    if bar is not None:
        bar.close()
    return [r for r in records if r is not None]
