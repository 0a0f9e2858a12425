"""The runs behind Tables I, II and IV on the map-based system (paper section V-A (1), V-B, V-C).

Every run is a training config from `configs/` plus seed and run-folder overrides, and the
evaluation tasks it is scored on. Seeds set both the learner (`seed`) and the env's episode draw
(`mapmm.seed`); every method of a table uses the same seeds and the same 1e6-step budget.

- **tab1**: End-to-End, N²M²-style and N²M²+SSD trained on Task 1 and on Task 2, each scored on
  the task it was trained on.
- **tab2**: from N²M²+SSD trained on task A (tab1's run with the same seed) train on task B with
  SAC fine-tuning ("RL"), fine-tuning plus KL to the prior ("RL&KL") or SPD (Eq. 5–8), all in
  task B's SSD task mix (Algorithm 1 runs SSD beside SPD; the baselines get the same mix so only
  the fine-tuning rule differs), scored on both tasks. The "task-specific" row is tab1's SSD runs.
- **tab4**: N²M²+SSD on Task 2 without one sub-skill at a time — its envs go to the main task (64
  envs stay 64) and it is dropped from the distillation — scored on Task 2; "all sub-skills" is
  tab1's Task 2 SSD run.

- **all**: the three tables' runs as one queue, seed by seed — for each seed Table I's SSD and
  N²M² runs, then Table II's fine-tunes, then Table IV's ablations, then Table I's End-to-End runs
  (the least informative: it fails on Task 1) — so that with too little machine time for three
  seeds, every cell has its first seed before any cell gets a second. Each run once.

And one table on the benchmark itself (issue 12's controls, state mode, reduced scale):

- **ssd_state**: SSD (λ = 0.05), the same multi-task loop with λ = 0, and end-to-end PPO on the
  main task alone (`configs/ssd_state*.yaml`, one budget), scored on the main task's easy split
  by `python -m hpd_rearrange.eval`.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..contract import MAPMM_SUBSKILLS

# Table II's fine-tunes bound the actor's pre-squash mean (sac.max_abs_mean): the RL fine-tune of
# seed 0 diverged at ~465k without it, its means running off into tanh's tails (eval/mapmm/
# table_notes.md). All three methods get the same bound (seed 0: RL from its 448k checkpoint,
# RL&KL and SPD from their 608k ones; later seeds from the start).
FINETUNE_OVERRIDES = ("sac.max_abs_mean=5",)
# Settings a run takes from its plan even when it continues from a checkpoint (whose own config it
# otherwise keeps), so that a bound introduced mid-run holds for every later segment.
PLAN_WINS_ON_RESUME = ("sac.max_abs_mean=",)

MAP_TABLES = ("tab1", "tab2", "tab4")
TABLES = (*MAP_TABLES, "all", "ssd_state")
TASKS = ("task1", "task2")
OTHER = {"task1": "task2", "task2": "task1"}
FINETUNE = {"rl": "RL", "rl_kl": "RL&KL", "spd": "SPD"}
TAB1_METHODS = {"e2e": "End-to-End MM", "n2m2": "N²M²", "ssd": "N²M² + SSD"}
STATE_METHODS = {"ssd": ("ssd_state", "SSD, λ = 0.05"), "lambda0": ("ssd_state_lambda0", "Multi-task, λ = 0"),
                 "e2e": ("ssd_state_e2e", "End-to-end PPO (main task only)")}
SUBSKILL_LABELS = {"navigate": "navigation", "avoid": "obstacle avoidance", "pick": "picking", "place": "placing",
                   "open": "opening"}


@dataclass(frozen=True)
class RunSpec:
    name: str  # folder name, unique over all tables
    config: str  # configs/<config>.yaml
    overrides: tuple[str, ...]
    seed: int
    eval_tasks: tuple[str, ...]
    prior: str | None = None  # name of the run whose last checkpoint is the fine-tuning prior
    system: str = "mapmm"  # "mapmm": scored by `mapmm eval`; "bench": by `python -m hpd_rearrange.eval`

    def train_overrides(self, run_dir: str, prior_checkpoint: str | None) -> list[str]:
        env_seed = "mapmm.seed" if self.system == "mapmm" else "env.seed"
        out = [*self.overrides, f"seed={self.seed}", f"{env_seed}={self.seed}", f"log.run_dir={run_dir}",
               "log.progress=false"]
        if self.prior is not None:
            if prior_checkpoint is None:
                raise ValueError(f"run {self.name}: its prior {self.prior} has no checkpoint")
            out.append(f"finetune.prior={prior_checkpoint}")
        return out


def tab1_run(method: str, task: str, seed: int) -> RunSpec:
    return RunSpec(f"{method}_{task}_s{seed}", f"mapmm_{task}_{method}", (), seed, (task,))


def tab2_run(method: str, source: str, seed: int) -> RunSpec:
    target = OTHER[source]
    return RunSpec(f"ssd_{source}_{method}_{target}_s{seed}", f"mapmm_{target}_ssd",
                   (f"finetune.method={method}", *FINETUNE_OVERRIDES), seed, TASKS,
                   prior=tab1_run("ssd", source, seed).name)


def tab4_run(dropped: str, seed: int) -> RunSpec:
    from ..config import load_config
    from ..train.__main__ import resolve_config
    from ..train.config import TrainConfig

    base = load_config(TrainConfig, resolve_config("mapmm_task2_ssd"))
    tasks = dict(base.mapmm.tasks)
    tasks["main"] += tasks.pop(dropped)
    keep = [s for s in base.ssd.subskills if s != dropped]
    mix = "{" + ", ".join(f"{k}: {v}" for k, v in tasks.items()) + "}"
    return RunSpec(f"ssd_task2_wo_{dropped}_s{seed}", "mapmm_task2_ssd",
                   (f"mapmm.tasks={mix}", f"ssd.subskills=[{', '.join(keep)}]"), seed, ("task2",))


def state_run(method: str, seed: int) -> RunSpec:
    return RunSpec(f"state_{method}_s{seed}", STATE_METHODS[method][0], (), seed, ("main",), system="bench")


def plan(table: str, seeds: list[int]) -> list[RunSpec]:
    """The table's runs (with the runs they depend on first), in a useful order: seed by seed, so
    that a stopped queue has whole rows of early seeds."""
    if table not in TABLES:
        raise ValueError(f"unknown table {table!r} (known: {', '.join(TABLES)})")
    runs: list[RunSpec] = []
    for s in seeds:
        if table == "all":
            seed_runs = [tab1_run(m, t, s) for t in TASKS for m in ("ssd", "n2m2")]
            seed_runs += [r for tab in ("tab2", "tab4") for r in plan(tab, [s])]
            seed_runs += [tab1_run("e2e", t, s) for t in TASKS]
            names = {r.name for r in runs}
            for r in seed_runs:  # tab2 and tab4 list tab1's SSD runs again, as their priors
                if r.name not in names:
                    runs.append(r)
                    names.add(r.name)
        elif table == "tab1":
            runs += [tab1_run(m, t, s) for t in TASKS for m in ("ssd", "n2m2", "e2e")]
        elif table == "ssd_state":
            runs += [state_run(m, s) for m in STATE_METHODS]
        elif table == "tab2":
            runs += [tab1_run("ssd", t, s) for t in TASKS]
            runs += [tab2_run(m, src, s) for src in TASKS for m in FINETUNE]
        else:
            runs.append(tab1_run("ssd", "task2", s))
            runs += [tab4_run(d, s) for d in MAPMM_SUBSKILLS]
    return runs


def select(runs: list[RunSpec], names: list[str]) -> list[RunSpec]:
    """The named runs of a plan and, before them, the priors they fine-tune from (transitively), in
    the plan's order — so a queue over the selection trains a missing prior instead of failing."""
    by_name = {r.name: r for r in runs}
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise ValueError(f"--only: {', '.join(map(repr, unknown))} not in this plan "
                         f"(its runs: {', '.join(by_name)})")
    keep: set[str] = set()
    for name in names:
        while name is not None and name not in keep:
            keep.add(name)
            name = by_name[name].prior
    return [r for r in runs if r.name in keep]
