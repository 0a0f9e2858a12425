"""The result of one evaluation: its JSON document (schema below), its Markdown, atomic writing.

JSON (`results.json`, format `hpd_rearrange.eval_result`, version 1):

    format, version, name, created (UTC ISO time), wall_s
    policy      {kind, checkpoint: null | {path, sha256, algo, step, update, architecture, config[, demos]}}
    config      {splits, seeds, episodes_limit, horizon, grasp_mode, obs_mode, camera_size, workers, video}
    run         {standard: bool, reduced: [reasons]}   standard = every episode of both splits,
                                                       >= 3 seeds, the task's own 1500-step horizon
    splits      {<split>: {path, sha256, num_episodes, num_easy, num_hard, evaluated}}
    code        {git_commit, git_dirty, package_version}
    summary     {all | <split>: {episodes, success, stages{reached_object, opened, picked,
                 reached_goal, placed}, steps_success{mean, count}, per_episode{base_collisions,
                 arm_collisions, drops}}}      every rate {mean, std, per_seed} in percent
    episodes    [EpisodeRecord...]             one per (split, episode, seed)
    videos      [{split, episode_index, seed, path, steps, success}]

`validate_result` checks a document against this schema and re-derives the summary from the
episode records, so a table can only be built from a consistent result.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import math
import subprocess
from pathlib import Path

from ..contract import TASK_HORIZONS
from ..io_utils import atomic_write_text
from .metrics import COUNTS, STAGES, EpisodeRecord, aggregate

RESULT_FORMAT = "hpd_rearrange.eval_result"
RESULT_VERSION = 1
STANDARD_SEEDS = 3
STANDARD_HORIZON = TASK_HORIZONS["main"]
STAGE_LABELS = {"reached_object": "reached", "opened": "opened", "picked": "picked",
                "reached_goal": "reached goal", "placed": "placed"}


class ResultSchemaError(ValueError):
    """A result document that does not follow the schema (names the file and field)."""


def code_version() -> dict:
    """The git commit of the package's checkout (None outside git) and whether tracked files differ."""
    from .. import __version__

    root = Path(__file__).resolve().parents[2]

    def git(*args: str) -> str | None:
        try:
            r = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=20)
        except (OSError, subprocess.SubprocessError):
            return None
        return r.stdout.strip() if r.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"git_commit": commit, "git_dirty": None if status is None else bool(status),
            "package_version": __version__}


def oracle_source_sha256() -> str:
    """SHA-256 over the expert's source files (`oracle.EXPERT_SOURCES`): an oracle result is only
    current for this expert."""
    from ..oracle import EXPERT_SOURCES

    h = hashlib.sha256()
    for p in EXPERT_SOURCES:
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def run_kind(splits: list[str], split_info: dict, seeds: list[int], horizon: int, task: str = "main") -> dict:
    reduced = []
    for name in ("easy", "hard"):
        if name not in splits:
            reduced.append(f"{name} split not evaluated")
        elif split_info[name]["evaluated"] < split_info[name]["num_episodes"]:
            reduced.append(f"{name}: first {split_info[name]['evaluated']} of {split_info[name]['num_episodes']} "
                           "episodes")
    if len(seeds) < STANDARD_SEEDS:
        reduced.append(f"{len(seeds)} seed{'s' if len(seeds) != 1 else ''} (standard: {STANDARD_SEEDS})")
    standard_horizon = TASK_HORIZONS[task]
    if horizon != standard_horizon:
        reduced.append(f"horizon {horizon} steps (standard: {standard_horizon})")
    return {"standard": not reduced, "reduced": reduced}


def build_result(name: str, policy: dict, config: dict, splits: dict, records: list[EpisodeRecord],
                 wall_s: float, videos: list[dict] | None = None, created: str | None = None) -> dict:
    """The result document of an evaluation (see the module docstring), validated.

    `config` needs at least splits (in table order), seeds and horizon; `splits` maps each split to
    its `SplitInfo.to_dict()` plus `evaluated` (how many of its episodes were run).
    """
    seeds, split_names = list(config["seeds"]), list(config["splits"])
    doc = {
        "format": RESULT_FORMAT, "version": RESULT_VERSION, "name": name,
        "created": created or dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "wall_s": round(float(wall_s), 1), "policy": policy, "config": config,
        "run": run_kind(split_names, splits, seeds, int(config["horizon"]), config.get("task", "main")),
        "splits": splits, "code": code_version(),
        "summary": aggregate(records, tuple(split_names), tuple(seeds)),
        "episodes": [r.to_dict() for r in records], "videos": videos or [],
    }
    validate_result(doc)
    return doc


# ------------------------------------------------------------------------------------ schema
def _need(doc: dict, key: str, types, where: str, source: str):
    if not isinstance(doc, dict) or key not in doc:
        raise ResultSchemaError(f"{source}: missing field {where}{key!r}")
    v = doc[key]
    if not isinstance(v, types) or (isinstance(v, bool) and bool not in (types if isinstance(types, tuple) else (types,))):
        raise ResultSchemaError(f"{source}: field {where}{key!r} has type {type(v).__name__}, value {v!r}")
    return v


def _same(a, b) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return a is not None and b is not None and math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def validate_result(doc: dict, source: str = "<result>") -> None:
    if not isinstance(doc, dict) or doc.get("format") != RESULT_FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise ResultSchemaError(f"{source}: field 'format' is {got!r}, expected {RESULT_FORMAT!r}")
    if doc.get("version") != RESULT_VERSION:
        raise ResultSchemaError(f"{source}: field 'version' is {doc.get('version')!r}, this code reads {RESULT_VERSION}")
    _need(doc, "name", str, "", source)
    _need(doc, "created", str, "", source)
    policy = _need(doc, "policy", dict, "", source)
    kind = _need(policy, "kind", str, "policy.", source)
    ck = policy.get("checkpoint")
    if kind == "checkpoint":
        if not isinstance(ck, dict):
            raise ResultSchemaError(f"{source}: field 'policy.checkpoint' must describe the checkpoint")
        _need(ck, "path", str, "policy.checkpoint.", source)
        _need(ck, "sha256", str, "policy.checkpoint.", source)
    cfg = _need(doc, "config", dict, "", source)
    splits = _need(cfg, "splits", list, "config.", source)
    seeds = _need(cfg, "seeds", list, "config.", source)
    _need(cfg, "horizon", int, "config.", source)
    if not splits or not seeds:
        raise ResultSchemaError(f"{source}: config.splits and config.seeds must not be empty")
    run = _need(doc, "run", dict, "", source)
    _need(run, "standard", bool, "run.", source)
    _need(run, "reduced", list, "run.", source)
    info = _need(doc, "splits", dict, "", source)
    for s in splits:
        si = _need(info, s, dict, "splits.", source)
        _need(si, "sha256", str, f"splits.{s}.", source)
        _need(si, "path", str, f"splits.{s}.", source)
        _need(si, "num_episodes", int, f"splits.{s}.", source)
        _need(si, "evaluated", int, f"splits.{s}.", source)
    code = _need(doc, "code", dict, "", source)
    if "git_commit" not in code:
        raise ResultSchemaError(f"{source}: missing field code.'git_commit'")
    raw = _need(doc, "episodes", list, "", source)
    try:
        records = [EpisodeRecord.from_dict(r) for r in raw]
    except (TypeError, ValueError) as e:
        raise ResultSchemaError(f"{source}: field 'episodes': {e}") from None
    for s in splits:
        n = len({r.episode_index for r in records if r.split == s})
        if n != info[s]["evaluated"]:
            raise ResultSchemaError(f"{source}: splits.{s}.evaluated is {info[s]['evaluated']}, the records hold {n}")
    summary = _need(doc, "summary", dict, "", source)
    try:
        derived = aggregate(records, tuple(splits), tuple(seeds))
    except ValueError as e:
        raise ResultSchemaError(f"{source}: field 'episodes': {e}") from None
    for group, block in derived.items():
        if not _same(summary.get(group), json.loads(json.dumps(block))):
            raise ResultSchemaError(f"{source}: field 'summary.{group}' does not match the episode records")


# ------------------------------------------------------------------------------------ Markdown
def fmt(stat: dict | None, digits: int = 1) -> str:
    if stat is None or stat.get("mean") is None:
        return "–"
    m = f"{stat['mean']:.{digits}f}"
    return m if stat.get("std") is None else f"{m} ± {stat['std']:.{digits}f}"


def _num(v, digits: int = 1) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def group_label(group: str) -> str:
    return "All Episodes" if group == "all" else group.capitalize()


def describe_run(doc: dict) -> str:
    cfg, run = doc["config"], doc["run"]
    n = ", ".join(f"{s} {doc['splits'][s]['evaluated']}/{doc['splits'][s]['num_episodes']}" for s in cfg["splits"])
    seeds = ",".join(str(s) for s in cfg["seeds"])
    kind = "standard" if run["standard"] else f"reduced ({'; '.join(run['reduced'])})"
    return f"{kind}: {n} episodes × seeds {seeds}, horizon {cfg['horizon']}"


def to_markdown(doc: dict) -> str:
    cfg, summary = doc["config"], doc["summary"]
    groups = ["all", *cfg["splits"]]
    seeds = cfg["seeds"]
    task = cfg.get("task", "main")
    lines = [f"# Evaluation: {doc['name']}" + ("" if task == "main" else f" — sub-skill `{task}`"), ""]
    if task != "main":
        lines += [f"Sub-skill **{task}**: its start states drawn from the evaluation splits' episodes, "
                  f"{TASK_HORIZONS[task]}-step budget, the sub-skill's own success rule.", ""]
    if not doc["run"]["standard"]:
        lines += [f"**Reduced run** ({'; '.join(doc['run']['reduced'])}): not comparable with standard rows.", ""]
    lines += ["Success rate (%) in the layout of the paper's Table III, mean ± std over "
              f"{len(seeds)} seed{'s' if len(seeds) != 1 else ''} ({', '.join(map(str, seeds))}). "
              f"All Episodes pools the {summary['all']['episodes']} episodes of "
              f"{' and '.join(cfg['splits'])}.", "",
              "| Method | " + " | ".join(group_label(g) for g in groups) + " |",
              "|---|" + "---|" * len(groups),
              f"| {doc['name']} | " + " | ".join(fmt(summary[g]["success"]) for g in groups) + " |", "",
              "## Stage progress (%)", "",
              "Share of episodes that reached each stage (latched within the episode); *opened* counts hard "
              "episodes only.", "",
              "| Episodes | " + " | ".join(STAGE_LABELS[s] for s in STAGES) + " |",
              "|---|" + "---|" * len(STAGES)]
    for g in groups:
        lines.append(f"| {group_label(g)} | " + " | ".join(fmt(summary[g]["stages"][s]) for s in STAGES) + " |")
    lines += ["", "## Steps and collisions", "",
              "Average steps over the successful episodes (all seeds pooled); collisions are steps with a robot "
              "contact, per episode; drops are releases of the target away from its goal, per episode.", "",
              "| Episodes | evaluated | successes | avg steps (successful) | "
              + " | ".join(f"{c.replace('_', ' ')} / ep" for c in COUNTS) + " |",
              "|---|---|---|---|" + "---|" * len(COUNTS)]
    for g in groups:
        b = summary[g]
        lines.append(f"| {group_label(g)} | {b['episodes']} × {len(seeds)} | {b['steps_success']['count']} | "
                     f"{_num(b['steps_success']['mean'])} | "
                     + " | ".join(fmt(b["per_episode"][c], 2) for c in COUNTS) + " |")
    failures: dict[str, int] = {}
    for r in doc["episodes"]:
        if r.get("failure") and not r["success"]:
            failures[r["failure"]] = failures.get(r["failure"], 0) + 1
    if failures:
        lines += ["", "Oracle failure reasons (unsuccessful episodes): "
                  + ", ".join(f"{k} {v}" for k, v in sorted(failures.items(), key=lambda kv: -kv[1])) + "."]
    pol, code = doc["policy"], doc["code"]
    lines += ["", "## Configuration", "", f"- run: {describe_run(doc)}"]
    if pol.get("checkpoint"):
        ck = pol["checkpoint"]
        lines.append(f"- policy: checkpoint `{ck['path']}` (sha256 `{ck['sha256']}`, algo {ck.get('algo')}, "
                     f"step {ck.get('step')})")
    else:
        lines.append(f"- policy: {pol['kind']}")
    for s in cfg["splits"]:
        si = doc["splits"][s]
        lines.append(f"- split {s}: `{si['path']}` sha256 `{si['sha256']}` ({si['num_episodes']} episodes)")
    lines += [f"- env: main task, grasp {cfg['grasp_mode']}, observations {cfg['obs_mode']}",
              f"- code: commit `{code.get('git_commit')}`{' (with uncommitted changes)' if code.get('git_dirty') else ''}, "
              f"package {code.get('package_version')}",
              f"- created {doc['created']}, {doc['wall_s']:.0f} s with {cfg['workers']} worker(s)"]
    if doc.get("videos"):
        lines += ["", "## Videos", ""] + [f"- {v['split']}[{v['episode_index']}] seed {v['seed']}: `{v['path']}` "
                                          f"({v['steps']} steps, {'success' if v['success'] else 'no success'})"
                                          for v in doc["videos"]]
    return "\n".join(lines) + "\n"


def write_result(out_dir: Path | str, doc: dict) -> tuple[Path, Path]:
    """Validate, then write `results.md` and `results.json` atomically (the JSON last)."""
    out_dir = Path(out_dir)
    validate_result(doc)
    md, js = out_dir / "results.md", out_dir / "results.json"
    atomic_write_text(md, to_markdown(doc))
    atomic_write_text(js, json.dumps(doc, indent=1) + "\n")
    return md, js


def read_result(path: Path | str) -> dict:
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ResultSchemaError(f"{path}: result file not found") from None
    except json.JSONDecodeError as e:
        raise ResultSchemaError(f"{path}: invalid JSON ({e})") from None
    validate_result(doc, str(path))
    return doc
