"""python -m hpd_rearrange.eval.leaderboard [--rerun {stale,all,none}] [--only ID ...] [--workers N]

Regenerates the published leaderboard, `eval/LEADERBOARD.md`, from the rows listed in
`eval/leaderboard.yaml`. Each row's result lives in `eval/results/<id>/results.{json,md}`. A row
is (re-)evaluated when its result is missing or stale — it was run with another configuration
than the row asks for (policy, seeds, splits, episode limit, horizon), on split files whose
hashes are not the pinned ones, with a checkpoint file that has changed since, or (oracle rows)
with other expert source files (`oracle.EXPERT_SOURCES`). `--rerun none` only rebuilds the table from the stored results;
`--rerun all` evaluates every row again.

Row fields (`LeaderboardRow`): id, name, policy (random | oracle | checkpoint), checkpoint,
seeds (default 3), episodes_limit (null: every episode), splits, note.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..config import ConfigError, from_dict
from ..io_utils import atomic_write_text, data_root
from .report import (
    STAGE_LABELS,
    STANDARD_HORIZON,
    ResultSchemaError,
    describe_run,
    fmt,
    oracle_source_sha256,
    read_result,
)
from .splits import EVAL_SPLITS, SplitHashError, file_sha256, read_pins

PAPER_TABLE_III = [  # success %, (All, Easy, Hard), Habitat 2.0 rearrangement episodes
    ("RL Curriculum", "0 ± 0", "0 ± 0", "0 ± 0"),
    ("M3", "25 ± 1", "56 ± 1", "9 ± 2"),
    ("M3 (Oracle)", "27 ± 0", "57 ± 2", "12 ± 1"),
    ("Galactic", "–", "37 ± 0", "–"),
    ("Skill Transformer", "25 ± 1", "44 ± 1", "16 ± 1"),
    ("AuxDistill", "49 ± 2", "74 ± 2", "36 ± 2"),
    ("SSD (Easy) + SPD (Hard)", "52 ± 1", "76 ± 1", "40 ± 2"),
    ("SSD (Hard) + SPD (Easy)", "53 ± 2", "78 ± 3", "37 ± 1"),
]


@dataclass
class LeaderboardRow:
    id: str
    name: str
    policy: str
    checkpoint: str | None = None
    seeds: int = 3
    episodes_limit: int | None = None
    splits: list[str] = field(default_factory=lambda: list(EVAL_SPLITS))
    note: str = ""

    def __post_init__(self) -> None:
        if not self.id or not all(c.isalnum() or c in "-_." for c in self.id):
            raise ValueError(f"id {self.id!r}: use letters, digits, '-', '_' or '.' (it names a folder)")
        if self.policy not in ("random", "oracle", "checkpoint"):
            raise ValueError(f"row {self.id}: policy must be random, oracle or checkpoint, got {self.policy!r}")
        if (self.policy == "checkpoint") != (self.checkpoint is not None):
            raise ValueError(f"row {self.id}: a checkpoint row needs `checkpoint`, and only it takes one")


@dataclass
class LeaderboardSpec:
    rows: list[LeaderboardRow] = field(default_factory=list)


def eval_dir() -> Path:
    return data_root() / "eval"


def load_spec(path: Path | None = None) -> LeaderboardSpec:
    path = path or eval_dir() / "leaderboard.yaml"
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: leaderboard file not found") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    spec = from_dict(LeaderboardSpec, data, str(path))
    ids = [r.id for r in spec.rows]
    dupes = sorted({i for i in ids if ids.count(i) > 1})
    if dupes:
        raise ConfigError(f"{path}: row ids {dupes} appear more than once")
    return spec


def result_path(row: LeaderboardRow) -> Path:
    return eval_dir() / "results" / row.id / "results.json"


def checkpoint_path(row: LeaderboardRow) -> Path:
    p = Path(row.checkpoint)
    return p if p.is_absolute() else data_root() / p


def stale_reasons(row: LeaderboardRow, doc: dict, pins: dict, oracle_sha: str | None = None) -> list[str]:
    """Why a stored result no longer answers what the row asks (empty: it is current)."""
    cfg, reasons = doc["config"], []
    if doc["policy"]["kind"] != row.policy:
        reasons.append(f"policy {doc['policy']['kind']} (row: {row.policy})")
    if cfg["seeds"] != list(range(row.seeds)):
        reasons.append(f"seeds {cfg['seeds']} (row: {row.seeds})")
    if cfg["splits"] != [s for s in EVAL_SPLITS if s in row.splits]:
        reasons.append(f"splits {cfg['splits']} (row: {row.splits})")
    if cfg.get("episodes_limit") != row.episodes_limit:
        reasons.append(f"episodes_limit {cfg.get('episodes_limit')} (row: {row.episodes_limit})")
    if cfg["horizon"] != STANDARD_HORIZON:
        reasons.append(f"horizon {cfg['horizon']} (standard {STANDARD_HORIZON})")
    for s in cfg["splits"]:
        pinned = pins.get(s, {}).get("sha256")
        if doc["splits"][s]["sha256"] != pinned:
            reasons.append(f"split {s} sha256 {doc['splits'][s]['sha256'][:12]}… (pinned {str(pinned)[:12]}…)")
    if row.policy == "checkpoint":
        ck = checkpoint_path(row)
        if ck.is_file() and doc["policy"]["checkpoint"]["sha256"] != file_sha256(ck):
            reasons.append(f"checkpoint {row.checkpoint} changed")
    if row.policy == "oracle" and oracle_sha is not None and doc["policy"].get("source_sha256") != oracle_sha:
        reasons.append("expert source files changed (oracle.EXPERT_SOURCES)")
    return reasons


def evaluate_row(row: LeaderboardRow, workers: int, progress: bool = True) -> dict:
    from .evaluation import EvalConfig, evaluate

    cfg = EvalConfig(policy=row.policy, checkpoint=str(checkpoint_path(row)) if row.checkpoint else None,
                     name=row.name, splits=row.splits, seeds=row.seeds, episodes_limit=row.episodes_limit,
                     workers=workers, out=str(result_path(row).parent), progress=progress)
    return evaluate(cfg)


def _md_link(path: Path) -> str:
    try:
        return str(path.relative_to(eval_dir()))
    except ValueError:
        return str(path)


def observations(doc: dict) -> str:
    """What the row's policy sees: the *Observations* column."""
    kind = doc["policy"]["kind"]
    if kind == "oracle":
        return "privileged simulator state (scripted)"
    if kind == "random":
        return "none"
    cfg = doc["config"]
    if cfg["obs_mode"] == "depth":
        return f"depth (head + arm, {cfg['camera_size']}²) + proprioception and goal"
    return "state: privileged positions" + (" + path waypoint" if cfg.get("waypoint_obs") else "")


def render_table(rows: list[LeaderboardRow], docs: dict[str, dict | None], status: dict[str, str]) -> str:
    lines = ["# Leaderboard", "",
             "Generated by `python -m hpd_rearrange.eval.leaderboard` from `eval/leaderboard.yaml` and "
             "`eval/results/<id>/results.json`; do not edit by hand.", "",
             "Main task (Fetch rearrangement, magic grasp, 1500-step budget) on this repository's evaluation "
             "splits: easy (100 episodes, object and goal on open receptacles) and hard (200, the object starts "
             "in a closed drawer or fridge). Success rate in %, mean ± std (sample, over seeds) in the layout of "
             "the paper's Table III; *All Episodes* pools the episodes of both splits (100 + 200). The *Run* "
             "column says what each number was measured on: **standard** is every episode of both splits over "
             "3 seeds; **reduced** rows name what was left out and are not directly comparable.", "",
             "| Method | Observations | All Episodes | Easy | Hard | Run |", "|---|---|---|---|---|---|"]
    for row in rows:
        doc = docs.get(row.id)
        if doc is None:
            lines.append(f"| {row.name} | – | – | – | – | not evaluated yet ({status[row.id]}) |")
            continue
        s = doc["summary"]
        cells = [fmt(s[g]["success"]) if g in s else "–" for g in ("all", "easy", "hard")]
        run = describe_run(doc) + (f" — **stale**: {status[row.id]}" if status[row.id].startswith("stale") else "")
        lines.append(f"| {row.name} | {observations(doc)} | " + " | ".join(cells) + f" | {run} |")
    lines += ["", "## Stage progress, steps and collisions (All Episodes)", "",
              "Share of episodes (%) that reached each stage; *opened* over hard episodes only. Average steps over "
              "successful episodes; collisions are steps with a robot contact, per episode.", "",
              "| Method | " + " | ".join(STAGE_LABELS.values()) + " | avg steps (successful) | base collisions / ep | "
              "arm collisions / ep |", "|---|" + "---|" * (len(STAGE_LABELS) + 3)]
    for row in rows:
        doc = docs.get(row.id)
        if doc is None:
            continue
        a = doc["summary"]["all"]
        steps = a["steps_success"]["mean"]
        lines.append(f"| {row.name} | " + " | ".join(fmt(a["stages"][k]) for k in STAGE_LABELS) + " | "
                     + ("–" if steps is None else f"{steps:.0f}") + " | "
                     + f"{fmt(a['per_episode']['base_collisions'], 2)} | {fmt(a['per_episode']['arm_collisions'], 2)} |")
    lines += ["", "## Where each row comes from", "",
              "| Method | result | policy | code (git commit) | created | note |", "|---|---|---|---|---|---|"]
    for row in rows:
        doc = docs.get(row.id)
        if doc is None:
            continue
        pol = doc["policy"]
        what = (f"checkpoint `{row.checkpoint}` sha256 `{pol['checkpoint']['sha256'][:16]}…`"
                if pol.get("checkpoint") else pol["kind"])
        if pol.get("source_sha256"):
            what += f" (source sha256 `{pol['source_sha256'][:16]}…`)"
        code = doc["code"]
        commit = (code.get("git_commit") or "unknown")[:12] + (" + local changes" if code.get("git_dirty") else "")
        lines.append(f"| {row.name} | [{_md_link(result_path(row).with_suffix('.md'))}]"
                     f"({_md_link(result_path(row).with_suffix('.md'))}) | {what} | `{commit}` | {doc['created']} | "
                     f"{row.note} |")
    any_doc = next((d for d in docs.values() if d is not None), None)
    if any_doc is not None:
        lines += ["", "Split files: " + "; ".join(f"{s} `{i['path']}` sha256 `{i['sha256']}`"
                                                  for s, i in any_doc["splits"].items()) + "."]
    lines += ["", "## For reference: the paper's Table III", "",
              "Reported by the LeGO-MM paper on Habitat 2.0's rearrangement episodes (a different simulator, robot "
              "model and episode set), so not comparable number for number with the rows above.", "",
              "| Method | All Episodes | Easy | Hard |", "|---|---|---|---|"]
    lines += [f"| {m} | {a} | {e} | {h} |" for m, a, e, h in PAPER_TABLE_III]
    return "\n".join(lines) + "\n"


def regenerate(rerun: str = "stale", only: list[str] | None = None, workers: int = 2, progress: bool = True,
               out: Path | None = None) -> tuple[Path, dict[str, str]]:
    """Evaluate what `rerun` asks for, then write the table. Returns its path and each row's status."""
    spec = load_spec()
    unknown = sorted(set(only or ()) - {r.id for r in spec.rows})
    if unknown:
        raise ConfigError(f"--only: no rows {unknown} in {eval_dir() / 'leaderboard.yaml'}")
    pins = read_pins()
    oracle_sha = oracle_source_sha256()
    docs: dict[str, dict | None] = {}
    status: dict[str, str] = {}
    for row in spec.rows:
        path = result_path(row)
        doc, reasons = None, ["no result"]
        if path.is_file():
            doc = read_result(path)
            reasons = stale_reasons(row, doc, pins, oracle_sha)
        selected = only is None or row.id in only
        wants = selected and (rerun == "all" or (rerun == "stale" and reasons))
        if wants and row.policy == "checkpoint" and not checkpoint_path(row).is_file():
            status[row.id] = f"checkpoint {row.checkpoint} not found"
            docs[row.id] = doc
            print(f"{row.id}: {status[row.id]}; keeping the stored result" if doc else
                  f"{row.id}: {status[row.id]}; skipped", file=sys.stderr)
            continue
        if wants:
            print(f"{row.id}: evaluating ({'; '.join(reasons) or 'rerun all'})", file=sys.stderr)
            doc = evaluate_row(row, workers, progress)
            reasons = []
        docs[row.id] = doc
        status[row.id] = ("stale: " + "; ".join(reasons)) if doc is not None and reasons else (
            "current" if doc is not None else "; ".join(reasons))
    table = out or eval_dir() / "LEADERBOARD.md"
    atomic_write_text(table, render_table(spec.rows, docs, status))
    return table, status


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hpd_rearrange.eval.leaderboard", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rerun", choices=("stale", "all", "none"), default="stale",
                   help="which rows to evaluate before writing the table (default: missing or stale ones)")
    p.add_argument("--only", nargs="+", metavar="ID", help="limit re-evaluation to these row ids")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    from ..scenes.spec import SpecError
    from ..train.checkpoint import CheckpointError

    try:
        table, status = regenerate(args.rerun, args.only, args.workers, not args.no_progress)
    except (ConfigError, ResultSchemaError, SplitHashError, SpecError, CheckpointError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for rid, st in status.items():
        print(f"{rid}: {st}")
    print(f"wrote {table}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
