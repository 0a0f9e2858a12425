"""Where and how a SAC checkpoint fails the opening sub-skill of the map-based system.

    python scripts/mapmm_open_pull.py CKPT [CKPT ...] [--reactive L] [--num 100] [--seed 2001] --out FILE.json
           [--draw K [K ...] --png FILE.png]
    python scripts/mapmm_open_pull.py --pool FILE.json [FILE.json ...] --out FILE.json

Plays each checkpoint deterministically (tanh of the mean) on `--num` freshly generated `open`
episodes (seed 2001 by default; training draws seed 0) on open rows, as `mapmm eval --task open`
does, and records per episode: the outcome (goals reached, how it ended, the largest door angle),
the start geometry (door swing sign, distance and bearing from the start pose to the handle,
obstacle count) and, during the pull (`door_open`), the commanded forward speed and yaw rate and
where the desired gripper pose is relative to the base (distance, bearing off the base heading),
averaged over the whole pull of a success and over the 10 steps before the first IK failure of the
pull of a failure. Writes per checkpoint a summary (success, grasp rate, success by sign, the pull
statistics) and the records. `--reactive L` adds the reactive reference (look-ahead L steps, A* on
the privileged grid; `mapmm reference --reactive`) played through the same measurement, to show
what a pull that works looks like. `--draw K ...` also draws those episodes (indices) as played by
the last checkpoint given, top-down in a grid (base and gripper paths, IK failures, the leaf where
it stopped), into `--png`.

`--pool FILE.json [...]` plays nothing: it pools the records of every checkpoint in earlier outputs
of this script (not the reactive reference's, not hand-over files, whose pulls are not the
checkpoint's own) and writes one summary of them, with `pull_failure_endings`: per way a grasped
pull failed, how many, and the median largest door angle and IK failures — a stall with the door
all but open and no IK failure missed only the goal's tolerance. The same 100 episodes played by
several checkpoints count once per checkpoint.

`--hand-over pull` lets each checkpoint reach and grasp the handle and the reactive reference
(look-ahead `--reactive`, default 1) pull the door from wherever the checkpoint grasped it;
`--hand-over grasp` the other way round (the reference reaches and grasps, the checkpoint pulls).
Which half of the skill limits the checkpoint: its approach (where it holds the handle when the
pull starts) or its pull.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import torch

from hpd_rearrange.io_utils import atomic_write_text
from hpd_rearrange.mapmm.env import GOAL_NAMES
from hpd_rearrange.mapmm.evaluate import CheckpointPolicy, play_episodes
from hpd_rearrange.mapmm.generator import generate_episode
from hpd_rearrange.mapmm.spec import SUBSKILL_EVAL_SEED
from hpd_rearrange.mapmm.tasks import FAILURE_LIMIT

OPEN = GOAL_NAMES.index("door_open")
BEFORE = 10  # steps before the first failure of the pull that describe a failing pull


def _ended(rec: dict) -> str:
    if rec["completed"]:
        return "success"
    if rec["ik_failures"] >= FAILURE_LIMIT:
        return "ik_limit"
    if rec["base_collisions"] >= FAILURE_LIMIT:
        return "collision_limit"
    return "truncated" if rec["truncated"] else "stalled"


class HandOver:
    """`play_episodes`' policy: `grasp` acts until the handle is held, `pull` from then on. Both are
    asked every step, so that a reactive one keeps its per-row state in step with the episode."""

    def __init__(self, grasp, pull):
        self.grasp, self.pull = grasp, pull
        self.env_overrides = {**getattr(grasp, "env_overrides", {}), **getattr(pull, "env_overrides", {})}

    def __call__(self, obs, env):
        a_grasp, a_pull = self.grasp(obs, env), self.pull(obs, env)
        rows = torch.arange(env.num_envs)
        goal = env.goal_codes[rows, env.goal_index.clamp(max=env.goal_codes.shape[1] - 1)]
        return torch.where((goal == OPEN).unsqueeze(1), a_pull, a_grasp)


def with_reference(checkpoint: CheckpointPolicy, hand_over: str | None, lookahead: int):
    """The checkpoint alone (`hand_over` None), or sharing the skill with the reactive reference:
    "pull" (the reference pulls) or "grasp" (the reference reaches and grasps)."""
    if hand_over is None:
        return checkpoint
    from hpd_rearrange.mapmm.reference import _ReactiveOnEnv

    if hand_over == "pull":
        return HandOver(checkpoint, _ReactiveOnEnv(lookahead))
    if hand_over == "grasp":
        return HandOver(_ReactiveOnEnv(lookahead), checkpoint)
    raise ValueError(f"hand_over: expected 'pull' or 'grasp', got {hand_over!r}")


def play(ckpt: str | int, num: int, seed: int, hand_over: str | None = None,
         lookahead: int = 1) -> tuple[list[dict], int | None]:
    """(records, the checkpoint's training step); an int instead of a path: the reactive reference
    with that look-ahead. `hand_over` ("pull" or "grasp"): the reactive reference (`lookahead`)
    does that half of the skill, the checkpoint the other."""
    if isinstance(ckpt, int):
        from hpd_rearrange.mapmm.reference import _ReactiveOnEnv

        pol, step = _ReactiveOnEnv(ckpt), None
    else:
        checkpoint = CheckpointPolicy(ckpt)
        pol, step = with_reference(checkpoint, hand_over, lookahead), int(checkpoint.info["step"])
    eps = [generate_episode("open", i, seed) for i in range(num)]
    pull: list[list[tuple]] = [[] for _ in range(num)]  # (v, w, distance, bearing, ik_failure) per pull step

    def on_step(start, obs, action, goal, info, live):
        # the desired gripper pose in the base frame, as the policy observed it before acting
        desired = obs["desired_pose"]
        for r in (live & (goal == OPEN)).nonzero().flatten().tolist():
            dx, dy = float(desired[r, 0]), float(desired[r, 1])
            pull[start + r].append((float(action[r, 0]), float(action[r, 1]), math.hypot(dx, dy),
                                    math.atan2(dy, dx), bool(info["ik_failure"][r])))

    played = play_episodes(eps, "task2", pol, on_step=on_step)
    records = []
    for i, (ep, rec) in enumerate(zip(eps, played, strict=True)):
        d = ep.door
        hx = d.hinge[0] + d.handle_offset * math.cos(d.closed_yaw)
        hy = d.hinge[1] + d.handle_offset * math.sin(d.closed_yaw)
        sx, sy, syaw = ep.robot_start
        first = next((k for k, p in enumerate(pull[i]) if p[4]), None)
        records.append({"episode_id": ep.episode_id, "ended": _ended(rec), "goals_reached": rec["goals_reached"],
                        "ik_failures": rec["ik_failures"], "max_door_angle": rec["max_door_angle"], "sign": d.sign,
                        "start_distance": round(math.hypot(hx - sx, hy - sy), 3),
                        "start_bearing": round(math.remainder(math.atan2(hy - sy, hx - sx) - syaw, math.tau), 3),
                        "obstacles": sum(b.kind == "obstacle" for b in ep.boxes),
                        "pull_steps": len(pull[i]), "first_pull_failure": first,
                        # the first pull step's desired pose is the handle where it was grasped
                        "handle_at_pull_start": None if not pull[i] else {
                            "distance": round(pull[i][0][2], 3), "bearing_deg": round(math.degrees(pull[i][0][3]), 1)},
                        "pull": _pull_stats(pull[i] if rec["completed"] else
                                            pull[i][max(0, (first or 0) - BEFORE):first or 0])})
    return records, step


def _pull_stats(steps: list[tuple]) -> dict | None:
    if not steps:
        return None
    h = np.asarray(steps, dtype=float)
    return {"abs_v": round(float(np.abs(h[:, 0]).mean()), 3), "v": round(float(h[:, 0].mean()), 3),
            "abs_w": round(float(np.abs(h[:, 1]).mean()), 3), "saturated": round(float((np.abs(h[:, :2]) > 0.95).mean()), 3),
            "distance": round(float(h[:, 2].mean()), 3), "bearing_deg": round(float(np.degrees(np.abs(h[:, 3])).mean()), 1)}


def summarize(records: list[dict]) -> dict:
    grasped = [r for r in records if r["goals_reached"] >= 1]

    def rate(rs):
        return f"{sum(r['ended'] == 'success' for r in rs)}/{len(rs)}"

    def mean_pull(rs):
        stats = [r["pull"] for r in rs if r["pull"]]
        return {k: round(float(np.mean([s[k] for s in stats])), 3) for k in stats[0]} if stats else None

    succ = [r for r in records if r["ended"] == "success"]
    fail = [r for r in grasped if r["ended"] != "success"]
    return {"success": rate(records), "grasped": len(grasped), "success_given_grasp": rate(grasped),
            "grasped_success_by_sign": {str(s): rate([r for r in grasped if r["sign"] == s]) for s in (-1.0, 1.0)},
            "pull_failures_ended": {k: sum(r["ended"] == k for r in fail) for k in sorted({r["ended"] for r in fail})},
            "pull_of_successes": mean_pull(succ), "pull_before_first_failure": mean_pull(fail),
            "median_max_door_angle_of_pull_failures": (round(float(np.median([r["max_door_angle"] for r in fail])), 3)
                                                       if fail else None),
            "pull_failure_endings": endings(records)}


def endings(records: list[dict]) -> dict:
    """The grasped pulls that failed, by how they ended: count, median largest door angle (rad) and
    median IK failures of each kind."""
    fail = [r for r in records if r["goals_reached"] >= 1 and r["ended"] != "success"]
    out = {}
    for kind in sorted({r["ended"] for r in fail}):
        rs = [r for r in fail if r["ended"] == kind]
        out[kind] = {"count": len(rs),
                     "median_max_door_angle": round(float(np.median([r["max_door_angle"] for r in rs])), 3),
                     "median_ik_failures": float(np.median([r["ik_failures"] for r in rs]))}
    return out


def pool(paths: list[str]) -> dict:
    """One summary over the checkpoints' records in earlier outputs of this script (see the module
    docstring); a file that is not such an output is an error naming it."""
    records, pooled, skipped = [], [], []
    for path in paths:
        try:
            doc = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"--pool: {path}: cannot be read as JSON ({e})") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("checkpoints"), list):
            raise ValueError(f"--pool: {path}: no 'checkpoints' list; not an output of this script")
        if "hand_over" in doc:
            skipped.append(f"{path} (hand-over)")
            continue
        for k, c in enumerate(doc["checkpoints"]):
            if not isinstance(c, dict) or not isinstance(c.get("records"), list):
                raise ValueError(f"--pool: {path}: checkpoints[{k}] has no 'records' list")
            if c.get("step") is None:
                skipped.append(f"{path}: {c.get('checkpoint')}")
                continue
            records += c["records"]
            pooled.append(f"{path}: {c.get('checkpoint')} (step {c['step']})")
    if not records:
        raise ValueError("--pool: no checkpoint's records in " + ", ".join(paths))
    return {"pooled": pooled, "skipped": skipped, "plays": len(records), "summary": summarize(records)}


def draw(ckpt: str, indices: list[int], seed: int, out: Path, hand_over: str | None = None, lookahead: int = 1) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hpd_rearrange.mapmm.draw import Trace, draw_episode

    eps = [generate_episode("open", i, seed) for i in indices]
    traces = {k: Trace() for k in range(len(eps))}
    recs = play_episodes(eps, "task2", with_reference(CheckpointPolicy(ckpt), hand_over, lookahead), traces=traces)
    cols = min(3, len(eps))
    rows = (len(eps) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 5 * rows), squeeze=False)
    for k, (ep, rec) in enumerate(zip(eps, recs, strict=True)):
        ax = axes[k // cols][k % cols]
        tr = traces[k]
        draw_episode(ax, ep, tr, door_angle=tr.door_angle[-1] if tr.door_angle else None)
        hx, hy = ep.door.hinge
        ax.set_xlim(hx - 3.0, hx + 1.0)
        ax.set_ylim(hy - 2.5, hy + 2.5)
        ax.set_title(f"{ep.episode_id} (sign {ep.door.sign:+.0f}): {'completed' if rec['completed'] else 'failed'}, "
                     f"door {rec['max_door_angle']:.2f} of {ep.door.open_angle:.2f} rad, IK failures {rec['ik_failures']}",
                     fontsize=8)
    for k in range(len(eps), rows * cols):
        axes[k // cols][k % cols].axis("off")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    print(f"wrote {out}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoints", nargs="*")
    p.add_argument("--reactive", type=int, default=None, metavar="L")
    p.add_argument("--num", type=int, default=100)
    p.add_argument("--seed", type=int, default=SUBSKILL_EVAL_SEED)
    p.add_argument("--out", required=True)
    p.add_argument("--draw", type=int, nargs="+", default=None, metavar="K")
    p.add_argument("--png", default=None)
    p.add_argument("--hand-over", choices=("pull", "grasp"), default=None)
    p.add_argument("--pool", nargs="+", default=None, metavar="FILE")
    args = p.parse_args()
    if args.pool:
        if args.checkpoints or args.reactive or args.hand_over or args.draw:
            p.error("--pool reads earlier outputs only: no checkpoints, --reactive, --hand-over or --draw with it")
        try:
            doc = pool(args.pool)
        except ValueError as e:
            p.error(str(e))
        atomic_write_text(Path(args.out), json.dumps(doc, indent=1) + "\n")
        print(json.dumps({"plays": doc["plays"], **doc["summary"]}))
        return
    if args.hand_over and not args.checkpoints:
        p.error("--hand-over needs at least one checkpoint")
    if args.draw and not (args.png and args.checkpoints):
        p.error("--draw needs --png and at least one checkpoint")
    torch.set_num_threads(1)
    doc = {"episodes": f"generated open episodes 0–{args.num - 1}, seed {args.seed}", "checkpoints": []}
    if args.hand_over:
        doc["hand_over"] = (f"the reactive reference (look-ahead {args.reactive or 1}) "
                            + ("pulls once the checkpoint holds the handle" if args.hand_over == "pull"
                               else "reaches and grasps, the checkpoint pulls"))
    players = [*args.checkpoints, *([args.reactive] if args.reactive and not args.hand_over else [])]
    for c in players:
        recs, step = play(c, args.num, args.seed, args.hand_over, args.reactive or 1)
        name = c if isinstance(c, str) else f"reactive reference, look-ahead {c}"
        doc["checkpoints"].append({"checkpoint": name, "step": step, "summary": summarize(recs), "records": recs})
        print(f"{name} (step {step}): {json.dumps(doc['checkpoints'][-1]['summary'])}")
    atomic_write_text(Path(args.out), json.dumps(doc, indent=1) + "\n")
    if args.draw:
        draw(args.checkpoints[-1], args.draw, args.seed, Path(args.png), args.hand_over, args.reactive or 1)


if __name__ == "__main__":
    main()
