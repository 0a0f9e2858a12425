"""`python -m hpd_rearrange.mapmm {generate,stats,reference,draw,bench,eval}` — the map-based system.

  generate --task {task1,task2} [--num 100] [--seed S] [--out PATH] [--pin]
      Generate an evaluation set (default: the shipped one, eval/mapmm/episodes/<task>.json.gz,
      seeds 1001 / 1002, distinct from training's). --pin records the SHA-256 of both shipped sets
      in eval/mapmm/pins.json (loading then checks it).
  stats {task1,task2,PATH}
      Counts of rooms, boxes by kind, goals, gripper path lengths.
  reference [--task task1 task2 | --episodes PATH ...] [--num N] [--out-dir eval/mapmm] [--envs K]
            [--variants V] [--reactive L]
      Run the scripted reference (reference.py) on the pinned evaluation sets (or on episode files,
      e.g. freshly generated ones; then --out-dir is required); writes reference.json (per-episode
      records + metrics) and reference.md (Table I layout). Each episode is played with the plan
      variants in turn until one completes (--variants 1: the first plan only). --reactive L plays the
      reactive A* reference instead, looking L steps ahead on the gripper's plan (L = 1: no further
      than a policy observes), into <out-dir>/reactive_L<L>.{json,md} (--out-dir required).
  draw {task1,task2,PATH} --out DIR [--index K] [--rollout] [--mp4] [--checkpoint CKPT]
      <episode>_map.png (top-down), <episode>_local.png (the 30 × 30 map at the start);
      --rollout plays the reference (or --checkpoint's policy) and draws its base path and
      failures; --mp4 also writes a video.
  bench [--envs 32 64 128 256] [--steps 200] [--task task1] [--threads 1]
      Env steps/s of MapMMVecEnv in one process with uniform random actions.
  eval --task {task1,task2,navigate,avoid,pick,place,open} --checkpoint A.pt [B.pt ...] [--name NAME]
       [--num N] [--seed S] [--stochastic] [--teachers] [--out-dir DIR]
      Score SAC checkpoints (one per training seed) on the pinned evaluation set: AIKF, ABC, TCR,
      PSR per checkpoint and mean ± std over them, in Table I's layout; writes <DIR>/<task>.json
      (records, metrics, each checkpoint's step and config, code version) and <DIR>/<task>.md.
      A sub-skill is scored on N freshly generated episodes of it (default 100, seed S, default
      2001; training draws seed 0) under its own task id.
      Default DIR: runs/eval/mapmm/<name>. --teachers: act under the task id of the sub-skill the
      (privileged) stage oracle names at each step instead of the main task's: the SSD teachers
      composed by the oracle, to tell a weak teacher from a weak distillation.

Bad arguments or input files: one line `error: ...` on stderr, exit status 2.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ..contract import MAPMM_SUBSKILLS
from ..io_utils import (
    CliParser,
    atomic_write_text,
    cli_error,
    non_negative_int,
    output_dir,
    output_file,
    positive_int,
)
from ..scenes.spec import SpecError
from .spec import (
    EVAL_SEEDS,
    MAIN_TASKS,
    SUBSKILL_EVAL_SEED,
    MapDataset,
    eval_dir,
    eval_set_path,
    load_dataset,
    load_eval_set,
)


def _load(arg: str) -> MapDataset:
    return load_eval_set(arg) if arg in MAIN_TASKS else load_dataset(arg)


def _cmd_generate(args) -> int:
    from .generator import generate_dataset
    from .spec import save_dataset, write_pins

    seed = EVAL_SEEDS[args.task] if args.seed is None else args.seed
    if args.seed is not None and args.seed in (0,):
        return cli_error("generate: seed 0 is the training episodes' seed; evaluation sets use other seeds")
    out = args.out or eval_set_path(args.task)
    ds = generate_dataset(args.task, args.num, seed)
    save_dataset(ds, out)
    print(f"wrote {len(ds.episodes)} {args.task} episodes (seed {seed}) to {out}")
    if args.pin:
        sets = write_pins()
        print(json.dumps(sets, indent=1))
    return 0


def _cmd_stats(args) -> int:
    import numpy as np

    from .generator import ee_path_points

    ds = _load(args.source)
    kinds: dict[str, list[int]] = {}
    lengths = []
    for ep in ds.episodes:
        for k in ("wall", "desk", "obstacle"):
            kinds.setdefault(k, []).append(sum(b.kind == k for b in ep.boxes))
        lengths.append(sum(float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) for _, p in ee_path_points(ep)))
    print(f"{args.source}: {len(ds.episodes)} {ds.task} episodes, seed {ds.seed}")
    for k, v in kinds.items():
        print(f"  {k}s per episode: mean {np.mean(v):.2f}, min {min(v)}, max {max(v)}")
    print(f"  goals per episode: {sorted({len(e.goals) for e in ds.episodes})}; door: {sum(e.door is not None for e in ds.episodes)}")
    print(f"  gripper path length (m): mean {np.mean(lengths):.2f}, min {min(lengths):.2f}, max {max(lengths):.2f} "
          f"(≈ {np.mean(lengths) / 0.01:.0f} steps at 0.1 m/s)")
    return 0


def reference_markdown(results: dict, notes: str = "") -> str:
    """reference.md from the results of `reference` (per task: metrics, seconds, episode records)."""
    from .metrics import summarize_runs, table_markdown
    from .reference import single_plan_records

    table = {t: summarize_runs([r["episodes"]]) for t, r in results.items()}
    single = {t: summarize_runs([single_plan_records(r["episodes"])]) for t, r in results.items()}
    variants = max(r.get("variants", 1) for r in results.values())
    sets = ", ".join(f"`{r['set']}`" for r in results.values())
    secs = sum(r["seconds"] for r in results.values())
    per_task = ", ".join(f"{t} {r['seconds']:.0f} s" for t, r in results.items())
    lines = ["# Map-based system: scripted reference on the evaluation sets", "", f"Episode sets: {sets}.", "",
             "The planned reference (`ReferencePolicy`, `hpd_rearrange/mapmm/reference.py`): the base trajectory is "
             "planned offline per episode (`planner.py`: dynamic programming over base poses relative to the gripper "
             "from which the env's own IK reaches each upcoming desired gripper pose, clear of the map and the door "
             "leaf), then tracked; the env, its motion generator, IK and failure rules are unchanged. The reference "
             "and the env are deterministic, so a run is the same for every seed: one run, std 0. "
             f"Plan, verify, select: an episode the first plan does not complete is played again with the next of "
             f"{variants} plan variants (`reference.PLAN_VARIANTS`, different cost weights) until one completes; the "
             "row \"first plan only\" is the reference without that selection.", "",
             f"Command: `python -m hpd_rearrange.mapmm reference` ({', '.join(results)}; "
             f"{', '.join(str(r['metrics']['episodes']) for r in results.values())} episodes; one torch thread). "
             f"Wall time {secs / 60:.1f} min ({per_task}). "
             "Per-episode records: `reference.json`.", "",
             table_markdown({"Scripted reference (planned)": table, "first plan only": single},
                            tuple(results)).rstrip(), ""]
    goal = [f"{t.replace('task', 'Task ')} {'met' if r['metrics']['TCR'] >= 98 else '**not met**'} "
            f"({r['metrics']['TCR']:.0f}%)" for t, r in results.items()]
    lines += [f"**Goal (TCR ≥ 98% on both sets):** {', '.join(goal)}.", ""]
    for t, r in results.items():
        name = t.replace("task", "Task ")
        missed = [f"#{k} ({e['ik_failures']} IK failures, {e['base_collisions']} base collisions, {e['length']} steps)"
                  for k, e in enumerate(r["episodes"]) if not e["completed"]]
        flawed = [f"#{k}" for k, e in enumerate(r["episodes"])
                  if e["completed"] and (e["ik_failures"] or e["base_collisions"])]
        chosen = [f"#{k} (variant {e['plan_variant']})" for k, e in enumerate(r["episodes"]) if e.get("plan_variant")]
        lines.append(f"- {name}: not completed: {', '.join(missed) or 'none'}; completed with failures: "
                     f"{', '.join(flawed) or 'none'}; completed by a later plan variant: {', '.join(chosen) or 'none'}.")
    if notes:
        lines += ["", notes.strip()]
    return "\n".join(lines) + "\n"


def _cmd_reference(args) -> int:
    import torch

    from .metrics import episode_metrics, metrics_line
    from .reference import PLAN_VARIANTS, run_reference

    torch.set_num_threads(args.threads)
    if args.episodes and not args.out_dir:
        return cli_error("reference: --episodes needs --out-dir (the default folder holds the pinned sets' results)")
    if args.reactive is not None:
        return _reactive(args)
    args.variants = args.variants or len(PLAN_VARIANTS)
    if args.variants > len(PLAN_VARIANTS):
        return cli_error(f"reference: --variants {args.variants} is more than the {len(PLAN_VARIANTS)} plan variants")
    out = Path(args.out_dir) if args.out_dir else eval_dir()
    sources = _reference_sources(args)
    tasks = [ds.task for ds, _ in sources]
    if len(set(tasks)) < len(tasks):
        return cli_error(f"reference: two episode files of the same task ({tasks}); run them one at a time")
    results = {}
    for ds, where in sources:
        task = ds.task
        eps = ds.episodes[:args.num] if args.num else ds.episodes
        t0 = time.time()
        recs, _ = run_reference(eps, task, num_envs=args.envs, progress=True, variants=PLAN_VARIANTS[:args.variants])
        m = episode_metrics(recs)
        results[task] = {"metrics": m, "seconds": round(time.time() - t0, 1), "episodes": recs,
                         "set": where, "seed": ds.seed, "variants": args.variants}
        print(f"{task}: {metrics_line(m)}  "
              f"({m['episodes']} episodes, {time.time() - t0:.0f} s)")
    notes_file = eval_dir() / "reference_notes.md"
    notes = notes_file.read_text() if notes_file.is_file() and not args.episodes else ""
    md = reference_markdown(results, notes)
    atomic_write_text(out / "reference.json", json.dumps(results, indent=1) + "\n")
    atomic_write_text(out / "reference.md", md)
    print(md)
    return 0


def _reference_sources(args) -> list:
    """(dataset, where) for `reference`: the --episodes files, else the pinned sets of --task."""
    if args.episodes:
        return [(load_dataset(p), str(p)) for p in args.episodes]
    return [(load_eval_set(t), str(eval_set_path(t).relative_to(eval_dir().parents[1]))) for t in args.task]


def _reactive(args) -> int:
    """`reference --reactive L`: the reactive reference (a diagnostic row, not the pinned reference)."""
    from .metrics import episode_metrics, metrics_line, summarize_runs, table_markdown
    from .reference import run_reactive

    if not args.out_dir:
        return cli_error("reference: --reactive needs --out-dir (eval/mapmm/reference.* hold the planned reference)")
    results, rows = {}, {}
    for ds, where in _reference_sources(args):
        eps = ds.episodes[:args.num] if args.num else ds.episodes
        t0 = time.time()
        recs = run_reactive(eps, ds.task, args.reactive, num_envs=args.envs, progress=True)
        m = episode_metrics(recs)
        results[ds.task] = {"metrics": m, "seconds": round(time.time() - t0, 1), "episodes": recs, "set": where,
                            "lookahead": args.reactive}
        rows[ds.task] = summarize_runs([recs])
        print(f"{ds.task}: {metrics_line(m)}")
    name = f"reactive_L{args.reactive}"
    md = (f"# Map-based system: the reactive reference, look-ahead {args.reactive}\n\n"
          f"`AStarReferencePolicy` (reference.py): base placement {args.reactive} step(s) ahead on the gripper's "
          "plan, A* on the (privileged) occupancy grid; sets: "
          + ", ".join(f"`{r['set']}` ({r['metrics']['episodes']} episodes)" for r in results.values()) + ".\n\n"
          + table_markdown({f"reactive reference, look-ahead {args.reactive}": rows}, tuple(rows)))
    out = Path(args.out_dir)
    atomic_write_text(out / f"{name}.json", json.dumps(results, indent=1) + "\n")
    atomic_write_text(out / f"{name}.md", md)
    print(md)
    return 0


def _cmd_draw(args) -> int:
    import torch

    from .draw import episode_png, local_map_png, rollout_mp4
    from .env import MapMMConfig, MapMMVecEnv
    from .reference import run_reference

    ds = _load(args.source)
    if args.index >= len(ds.episodes):
        return cli_error(f"draw: --index {args.index} is out of range ({len(ds.episodes)} episodes)")
    ep = ds.episodes[args.index]
    out = Path(args.out)
    env = MapMMVecEnv(MapMMConfig(main_task=ds.task, tasks={"main": 1}), episodes=[ep])
    obs = env.reset(seed=0)
    local_map_png(obs["local_map"][0, 0].numpy(), out / f"{ep.episode_id}_local.png",
                  f"{ep.episode_id}: local map at the start")
    trace = None
    if args.rollout or args.mp4:
        torch.set_num_threads(1)
        if args.checkpoint:
            from .draw import Trace
            from .evaluate import CheckpointPolicy, play_episodes

            trace = Trace()
            recs = play_episodes([ep], ds.task, CheckpointPolicy(args.checkpoint), traces={0: trace})
        else:
            recs, traces = run_reference([ep], ds.task, trace_rows=(0,))
            trace = traces[0]
        print(json.dumps(recs[0]))
    episode_png(ep, out / f"{ep.episode_id}_map.png", trace)
    if args.mp4:
        n = rollout_mp4(ep, trace, out / f"{ep.episode_id}_rollout.mp4")
        print(f"wrote {out / f'{ep.episode_id}_rollout.mp4'} ({n} frames)")
    print(f"wrote {out / f'{ep.episode_id}_map.png'} and {out / f'{ep.episode_id}_local.png'}")
    return 0


def bench(envs=(32, 64, 128, 256), steps: int = 200, task: str = "task1", warmup: int = 20, seed: int = 0) -> list[dict]:
    """Env steps/s of MapMMVecEnv (main rows of `task`, uniform random actions) in this process."""
    import torch

    from .env import MapMMConfig, MapMMVecEnv

    rows = []
    for n in envs:
        env = MapMMVecEnv(MapMMConfig(main_task=task, tasks={"main": n}, seed=seed))
        env.reset(seed=seed)
        g = torch.Generator().manual_seed(seed)
        for _ in range(warmup):
            env.step(torch.rand(n, 2, generator=g) * 2 - 1)
        resets = 0
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, term, trunc, _ = env.step(torch.rand(n, 2, generator=g) * 2 - 1)
            resets += int((term | trunc).sum())
        dt = time.perf_counter() - t0
        rows.append({"num_envs": n, "steps": steps * n, "seconds": round(dt, 3), "env_steps_per_s": round(steps * n / dt, 1),
                     "resets": resets, "task": task})
    return rows


def _cmd_bench(args) -> int:
    import torch

    torch.set_num_threads(args.threads)
    rows = bench(tuple(args.envs), args.steps, args.task)
    print(f"MapMMVecEnv ({args.task}, random actions, {args.threads} torch thread(s)):")
    for r in rows:
        print(f"  {r['num_envs']:4d} envs: {r['env_steps_per_s']:8.0f} env steps/s  ({r['resets']} auto-resets in "
              f"{r['steps']} steps)")
    return 0


def _cmd_eval(args) -> int:
    import torch

    from ..eval.report import code_version
    from ..train.checkpoint import CheckpointError
    from .evaluate import CheckpointPolicy, play_episodes
    from .metrics import episode_metrics, metrics_line, summarize_runs, table_markdown

    torch.set_num_threads(args.threads)
    name = args.name or Path(args.checkpoint[0]).resolve().parent.parent.name
    out = Path(args.out_dir) if args.out_dir else Path("runs/eval/mapmm") / name.replace(" ", "_").replace("/", "_")
    try:
        policies = [CheckpointPolicy(c, stochastic=args.stochastic, seed=k, teachers=args.teachers)
                    for k, c in enumerate(args.checkpoint)]
    except CheckpointError as e:
        return cli_error(e)
    if args.task in MAPMM_SUBSKILLS:
        from .generator import generate_episode

        if args.teachers:
            return cli_error("eval: --teachers composes sub-skills on main-task episodes; "
                             f"{args.task!r} episodes already play under their own task id")
        seed = SUBSKILL_EVAL_SEED if args.seed is None else args.seed
        eps = [generate_episode(args.task, i, seed) for i in range(args.num or 100)]
        main_task, reduced = ("task2" if args.task == "open" else "task1"), False
        set_name = f"generated {args.task} episodes 0–{len(eps) - 1}, seed {seed}"
    else:
        if args.seed is not None:
            return cli_error(f"eval: --seed generates sub-skill episodes; {args.task} has a pinned set")
        ds = load_eval_set(args.task)
        eps = ds.episodes[:args.num] if args.num else ds.episodes
        main_task, reduced = args.task, bool(args.num) and len(eps) < len(ds.episodes)
        set_name = str(eval_set_path(args.task))
    runs, per = [], []
    t0 = time.time()
    for path, pol in zip(args.checkpoint, policies, strict=True):
        recs = play_episodes(eps, main_task, pol, num_envs=args.envs, progress=True, desc=Path(path).name)
        m = episode_metrics(recs)
        runs.append(recs)
        per.append({"checkpoint": str(path), "step": pol.info["step"], "metrics": m, "episodes": recs,
                    "config": pol.info["config"]})
        print(f"{path}: {metrics_line(m)}")
    summary = summarize_runs(runs)
    doc = {"name": name, "task": args.task, "set": set_name, "episodes": len(eps),
           "reduced": reduced, "stochastic": args.stochastic, "teachers": args.teachers,
           "seconds": round(time.time() - t0, 1),
           "summary": summary, "runs": per, "code": code_version()}
    label = name + (f" ({len(runs)} seed{'s' if len(runs) != 1 else ''})" if len(runs) != 3 else "")
    md = (f"# Map-based system: {name} on {args.task}\n\n"
          + (f"{len(eps)} episodes of the pinned {args.task} set{' (reduced)' if reduced else ''}, "
             if args.task in MAIN_TASKS else f"{len(eps)} {set_name} (under the {args.task} task id), ")
          + f"{'stochastic' if args.stochastic else 'deterministic'} actions"
          f"{' under the stage oracle’s sub-skill task ids (composed teachers)' if args.teachers else ''}, "
          f"mean ± std over {len(runs)} checkpoint(s) (training seeds).\n\n"
          + table_markdown({label: {args.task: summary}}, (args.task,)))
    atomic_write_text(out / f"{args.task}.json", json.dumps(doc, indent=1) + "\n")
    atomic_write_text(out / f"{args.task}.md", md)
    print(md)
    print(f"wrote {out / f'{args.task}.json'} and {out / f'{args.task}.md'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = CliParser(prog="python -m hpd_rearrange.mapmm", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate", help="generate an evaluation set")
    g.add_argument("--task", choices=MAIN_TASKS, required=True)
    g.add_argument("--num", type=positive_int, default=100)
    g.add_argument("--seed", type=non_negative_int, default=None)
    g.add_argument("--out", type=output_file, default=None)
    g.add_argument("--pin", action="store_true")
    s = sub.add_parser("stats", help="statistics of an episode set")
    s.add_argument("source")
    r = sub.add_parser("reference", help="run the scripted reference on the evaluation sets")
    r.add_argument("--task", nargs="+", choices=MAIN_TASKS, default=list(MAIN_TASKS))
    r.add_argument("--episodes", nargs="+", default=None, help="episode files instead of the pinned sets")
    r.add_argument("--variants", type=positive_int, default=None,
                   help="how many plan variants to try (default: all; 1: the first plan only)")
    r.add_argument("--reactive", type=positive_int, default=None, metavar="L",
                   help="play the reactive reference looking L steps ahead instead (needs --out-dir)")
    r.add_argument("--num", type=positive_int, default=None)
    r.add_argument("--envs", type=positive_int, default=50)
    r.add_argument("--out-dir", type=output_dir, default=None)
    r.add_argument("--threads", type=positive_int, default=1)
    d = sub.add_parser("draw", help="pictures of an episode")
    d.add_argument("source")
    d.add_argument("--out", type=output_dir, required=True)
    d.add_argument("--index", type=non_negative_int, default=0)
    d.add_argument("--rollout", action="store_true")
    d.add_argument("--mp4", action="store_true")
    d.add_argument("--checkpoint", default=None, help="roll out this SAC checkpoint instead of the reference")
    b = sub.add_parser("bench", help="env steps/s")
    b.add_argument("--envs", type=positive_int, nargs="+", default=[32, 64, 128, 256])
    b.add_argument("--steps", type=positive_int, default=200)
    b.add_argument("--task", choices=MAIN_TASKS, default="task1")
    b.add_argument("--threads", type=positive_int, default=1)
    e = sub.add_parser("eval", help="score SAC checkpoints on an evaluation set (Table I layout)")
    e.add_argument("--task", choices=(*MAIN_TASKS, *MAPMM_SUBSKILLS), required=True,
                   help="a main task (its pinned set) or a sub-skill (generated episodes, see --seed)")
    e.add_argument("--checkpoint", nargs="+", required=True, help="one checkpoint per training seed")
    e.add_argument("--name", default=None, help="row name (default: the first checkpoint's run folder)")
    e.add_argument("--num", type=positive_int, default=None,
                   help="only the first N episodes (a reduced run); a sub-skill: N episodes (default 100)")
    e.add_argument("--seed", type=non_negative_int, default=None,
                   help=f"a sub-skill's episode seed (default {SUBSKILL_EVAL_SEED}; training draws seed 0)")
    e.add_argument("--envs", type=positive_int, default=100)
    e.add_argument("--stochastic", action="store_true", help="sample actions instead of tanh(mean)")
    e.add_argument("--teachers", action="store_true",
                   help="act under the stage oracle's sub-skill task id (the composed SSD teachers; privileged)")
    e.add_argument("--out-dir", type=output_dir, default=None)
    e.add_argument("--threads", type=positive_int, default=1)
    args = p.parse_args(argv)
    try:
        return {"generate": _cmd_generate, "stats": _cmd_stats, "reference": _cmd_reference, "draw": _cmd_draw,
                "bench": _cmd_bench, "eval": _cmd_eval}[args.cmd](args)
    except (SpecError, ValueError) as e:
        return cli_error(e)


if __name__ == "__main__":
    sys.exit(main())
