"""`python -m hpd_rearrange.envs {record,speed}`.

  record --task {main,navigate,pick,place,open,all} [--episodes SPLIT|PATH] [--policy random|idle]
         [--num N] [--steps T] [--seed S] --out DIR
      Write N rollout videos per task (head depth | arm depth | third-person view).
  speed [--steps T] [--obs-mode state|depth] [--task TASK]
      Env steps per second of one task instance in this process (random actions).
  speed-vec [--workers K] [--steps T] [--obs-mode state|depth]
      Env steps per second of the multi-task vector env (default task mix, K worker processes).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from .config import TASK_NAMES


def _cmd_record(args) -> int:
    from .record import record

    tasks = TASK_NAMES if args.task == "all" else (args.task,)
    for task in tasks:
        for res in record(task, args.episodes, Path(args.out), args.policy, args.num, args.seed, args.steps):
            print(json.dumps(res))
    return 0


def _cmd_speed(args) -> int:
    from .gym_env import make_env

    env = make_env(args.task, episodes=args.episodes, obs_mode=args.obs_mode)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    steps, resets = 0, 0
    t0 = time.perf_counter()
    while steps < args.steps:
        a = rng.uniform(-1, 1, 10).astype(np.float32)
        a[9] = 1.0  # keep holding: random releases would end sub-skill episodes every few steps
        _, _, term, trunc, _ = env.step(a)
        steps += 1
        if term or trunc:
            env.reset()
            resets += 1
    dt = time.perf_counter() - t0
    print(json.dumps({"task": args.task, "obs_mode": args.obs_mode, "steps": steps, "resets": resets,
                      "seconds": round(dt, 2), "steps_per_s": round(steps / dt, 1)}))
    env.close()
    return 0


def _cmd_speed_vec(args) -> int:
    import torch

    from .config import EnvConfig
    from .vector import balanced_slots, make_vector_env

    cfg = EnvConfig(episodes=args.episodes, difficulty=None, obs_mode=args.obs_mode, workers=args.workers)
    venv = make_vector_env(cfg)
    venv.reset(seed=0)
    g = torch.Generator().manual_seed(0)
    venv.step(torch.zeros(venv.num_envs, 10))  # warm-up
    t0 = time.perf_counter()
    for _ in range(args.steps):
        a = torch.rand(venv.num_envs, 10, generator=g) * 2 - 1
        a[:, 9] = 1.0  # keep holding, as in `speed`
        venv.step(a)
    dt = time.perf_counter() - t0
    slot_seconds = venv.mean_step_seconds()
    print(json.dumps({"vector": True, "workers": args.workers, "num_envs": venv.num_envs, "obs_mode": args.obs_mode,
                      "env_steps": args.steps * venv.num_envs, "seconds": round(dt, 2),
                      "env_steps_per_s": round(args.steps * venv.num_envs / dt, 1),
                      # per-slot cost and the dealing that balances it (`env.worker_slots`)
                      "slot_tasks": venv.slots, "slot_ms": [round(1000 * float(x), 3) for x in slot_seconds],
                      "balanced_worker_slots": balanced_slots(slot_seconds, max(1, args.workers))}))
    venv.close()
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hpd_rearrange.envs", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="write rollout videos")
    r.add_argument("--task", choices=(*TASK_NAMES, "all"), default="all")
    r.add_argument("--episodes", default="easy")
    r.add_argument("--policy", choices=("random", "idle"), default="random")
    r.add_argument("--num", type=int, default=1)
    r.add_argument("--steps", type=int, default=None, help="cap on steps per video (default: the task budget)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--out", required=True)
    r.set_defaults(func=_cmd_record)
    s = sub.add_parser("speed", help="steps per second of one env")
    s.add_argument("--task", choices=TASK_NAMES, default="main")
    s.add_argument("--episodes", default="easy")
    s.add_argument("--obs-mode", choices=("state", "depth"), default="state")
    s.add_argument("--steps", type=int, default=500)
    s.set_defaults(func=_cmd_speed)
    v = sub.add_parser("speed-vec", help="env steps per second of the multi-task vector env (default mix)")
    v.add_argument("--workers", type=int, default=2)
    v.add_argument("--episodes", default="train")
    v.add_argument("--obs-mode", choices=("state", "depth"), default="state")
    v.add_argument("--steps", type=int, default=200, help="vector steps")
    v.set_defaults(func=_cmd_speed_vec)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
