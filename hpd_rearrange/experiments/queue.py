"""A resumable queue of training and evaluation runs (`python -m hpd_rearrange.experiments run`).

Each run of the plan goes through two steps, each skipped when its output exists:
1. train — `python -m hpd_rearrange.train --config C overrides` in <root>/<run>; a folder with a
   checkpoint continues with `--resume` (a killed run goes on from its last checkpoint); a run
   whose summary says it reached total_steps is never trained again;
2. evaluate — `python -m hpd_rearrange.mapmm eval` of its last checkpoint on each evaluation task
   (benchmark runs: `python -m hpd_rearrange.eval` on the easy split, `BENCH_EPISODES` episodes,
   1 seed), into <results>/<run>/<task>.json, plus <results>/<run>/curve.json (the training curve, small):
   the results folder (eval/mapmm/results) is what the report reads and what the repository keeps;
   checkpoints stay in <root>.
The results folder is what a new machine has of a finished run: a run with stored results and
no training folder is done. A run that others fine-tune from (Table II's priors) also leaves its
policy file there (<results>/<run>/policy.pt: the actor alone, ~1 MB, `save_policy_file`), and
its fine-tunes start from its checkpoint where that is here, else from the policy file; only a
prior with neither (one finished before policy files were kept) is trained again (same config
and seed), its new checkpoint scored beside the kept results into <results>/<run>/reproduction.json
(the kept records are not overwritten).
Runs with a prior (Table II) start once the prior's training is done; runs stopped part-way (a
checkpoint in their folder) go on before runs that start from zero. Up to `parallel` jobs run
at once — a training (its own process, one torch thread unless `threads` says more) or a scoring (its `eval` processes,
watched from a thread), so a run being scored neither stalls the others' trainings nor keeps a
free slot from the next run. A run being trained or scored holds
an exclusive lock on <root>/<run>/queue.lock (inherited by its training process, so it outlives a
killed queue): a second queue over the same runs skips it, and the runs that need it as a prior,
and says so, instead of training it twice into one folder. SIGINT / SIGTERM are passed to the
running trainings, which write a final checkpoint, and to the scorings, which stop (their records
are written only once complete, so a stopped scoring is done again); the queue then stops (exit
130 / 143), and the next `run` continues where it stopped. SIGUSR1 is passed on too: each training writes a checkpoint
and goes on (before a machine may be paused or lost).

Segments (`stop_at`, the CLI's `--stop-at N`): where a run's budget does not fit one session of
the machine, each training started stops with a checkpoint once it reaches N env steps, and that
checkpoint is scored on the run's evaluation tasks into <segments>/<run>/ (the results' layout:
the report reads it like the results, as the tables at N steps of the protocol's runs). A run
whose checkpoint is already at or past N is scored, not trained; the runs that fine-tune from a
run that stopped short of its budget wait for a later queue.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from ..io_utils import atomic_write_text
from ..mapmm.metrics import metrics_line
from .plan import PLAN_WINS_ON_RESUME, RunSpec


@dataclass
class Paths:
    root: Path  # training folders (checkpoints; not kept in git)
    results: Path  # evaluation records and curves (kept in git)

    def run_dir(self, run: RunSpec) -> Path:
        return self.root / run.name

    def checkpoint(self, run: RunSpec) -> Path:
        return self.run_dir(run) / "checkpoints" / "last.pt"

    def result(self, run: RunSpec, task: str) -> Path:
        return self.results / run.name / f"{task}.json"

    def curve(self, run: RunSpec) -> Path:
        return self.results / run.name / "curve.json"

    def checkpoint_of(self, name: str) -> Path:
        return self.root / name / "checkpoints" / "last.pt"

    def policy_of(self, name: str) -> Path:
        """The policy file of a finished fine-tuning prior, kept with its results."""
        return self.results / name / "policy.pt"

    def prior_of(self, name: str) -> Path:
        """What a fine-tune of `name` starts from: its finished checkpoint where it is here, else its
        policy file where that is kept, else the checkpoint's path (for the error that it is missing)."""
        if _trained_at(self, name) or not self.policy_of(name).is_file():
            return self.checkpoint_of(name)
        return self.policy_of(name)


def trained(paths: Paths, run: RunSpec) -> bool:
    return _trained_at(paths, run.name)


def _trained_at(paths: Paths, name: str) -> bool:
    """Whether the training of run `name` has reached its budget (and left its checkpoint)."""
    summary, checkpoint = paths.root / name / "summary.json", paths.checkpoint_of(name)
    if not summary.is_file() or not checkpoint.is_file():
        return False
    try:
        s = json.loads(summary.read_text())
    except json.JSONDecodeError:
        return False
    if s.get("interrupted"):
        return False
    if "total_steps" in s:  # written by the SAC trainer; spares loading a ~200 MB checkpoint
        return int(s["steps"]) >= int(s["total_steps"])
    from ..train.checkpoint import load_checkpoint

    ckpt = load_checkpoint(checkpoint)
    return int(ckpt["step"]) >= int(ckpt["config"]["total_steps"])


def evaluated(paths: Paths, run: RunSpec) -> bool:
    return all(paths.result(run, t).is_file() for t in run.eval_tasks) and paths.curve(run).is_file()


def train_command(paths: Paths, run: RunSpec, python: str = sys.executable, stop_at: int | None = None,
                  threads: int | None = None) -> list[str]:
    """The training's command line: a new run from its config, or a resume of its checkpoint.
    `threads`: torch threads of the training (None: the config's, 1), an execution setting that
    may change from one resume to the next (the report does not tell runs apart by it)."""
    prior = str(paths.prior_of(run.prior)) if run.prior else None
    over = run.train_overrides(str(paths.run_dir(run)), prior)
    segment = ["--stop-at", str(stop_at)] if stop_at is not None else []
    execution = [f"torch_threads={threads}"] if threads is not None else []
    if paths.checkpoint(run).is_file():
        # the checkpoint's own config; the run folder, progress bar and the plan's resume settings as
        # this queue wants them
        keep = [o for o in over if o.startswith(("log.run_dir=", "log.progress=", *PLAN_WINS_ON_RESUME))]
        return [python, "-m", "hpd_rearrange.train", "--resume", str(paths.checkpoint(run)), *segment, *keep,
                *execution]
    return [python, "-m", "hpd_rearrange.train", "--config", run.config, *segment, *over, *execution]


def checkpoint_step(paths: Paths, run: RunSpec) -> int:
    """The env step of the run's last checkpoint (0 without one)."""
    if not paths.checkpoint(run).is_file():
        return 0
    from ..train.checkpoint import load_checkpoint

    return int(load_checkpoint(paths.checkpoint(run))["step"])



def compact_curve(run_dir: Path) -> dict:
    """step, per-task recent success and return, and the env's episode stats of the main task."""
    return compact_history(json.loads((run_dir / "history.json").read_text()))


def compact_history(hist: list[dict]) -> dict:
    """`compact_curve` of an already read history.json."""
    out: dict = {"step": [], "success": {}, "return": {}, "episode_stats": {}}
    for h in hist:
        out["step"].append(h["step"])
        for key in ("success", "return"):
            for task, v in (h.get(key) or {}).items():
                out[key].setdefault(task, []).append(None if v is None else round(float(v), 4))
        for name, v in ((h.get("episode_stats") or {}).get("main") or {}).items():
            out["episode_stats"].setdefault(name, []).append([h["step"], round(float(v), 4)])
    return out


def write_progress(paths: Paths, runs: list[RunSpec], out: Path) -> list[str]:
    """For each run that has begun training but is not evaluated yet, write its compact curve so far
    to <out>/<run>_curve_in_progress.json (small, for git; the finished curve goes to the results);
    remove that file for runs that are evaluated. Returns one status line per run that has begun
    (with the hours left to its budget at its last logged speed, once a session of it has ended)."""
    lines = []
    for run in runs:
        in_progress = out / f"{run.name}_curve_in_progress.json"
        hist = paths.run_dir(run) / "history.json"
        # An evaluated run with an unfinished training here is being trained again for its
        # checkpoint (a fine-tuning prior; its results are kept): its curve is in progress too.
        scored = evaluated(paths, run)
        retraining = scored and hist.is_file() and not trained(paths, run)
        if scored and not retraining:
            in_progress.unlink(missing_ok=True)
            continue
        if not hist.is_file():
            continue
        try:
            rows = json.loads(hist.read_text())
            curve = compact_history(rows)
        except (json.JSONDecodeError, KeyError) as e:
            raise ValueError(f"{hist}: not a training history ({e})") from e
        if not curve["step"]:
            continue
        atomic_write_text(in_progress, json.dumps(curve) + "\n")
        last = rows[-1]
        rates = " ".join(f"{t} {v[-1]:.2f}" for t, v in curve["success"].items() if v and v[-1] is not None)
        speed = last.get("steps_per_s")
        left = ""
        summary = paths.run_dir(run) / "summary.json"  # the budget, as the run's last session wrote it
        total = json.loads(summary.read_text()).get("total_steps") if summary.is_file() else None
        if speed and total and total > curve["step"][-1]:
            left = f" (~{(total - curve['step'][-1]) / speed / 3600:.1f} h to {total} at that speed)"
        lines.append(f"{run.name}{' (trained again for its checkpoint)' if retraining else ''}: step "
                     f"{curve['step'][-1]}, success {rates or '–'}"
                     + (f", {speed:.0f} steps/s{left}" if speed else "") + f" → {in_progress}")
    return lines


def evaluate(paths: Paths, run: RunSpec, label: str, python: str = sys.executable, num: int | None = None,
             max_steps: int | None = None, started: Callable[[subprocess.Popen], None] | None = None) -> None:
    """Score the run's last checkpoint on each evaluation task (all episodes, or the first `num`;
    `max_steps` shortens a benchmark episode: tests). `started` is given each evaluation process
    (the queue stops them with itself)."""
    out = paths.results / run.name
    for task in run.eval_tasks:
        if paths.result(run, task).is_file():
            continue
        cmd = _eval_command(paths, run, task, label, python, num, max_steps)
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
        if started is not None:
            started(proc)
        if proc.wait() != 0:
            raise RuntimeError(f"evaluation of {run.name} on {task} failed (exit {proc.returncode}): {' '.join(cmd)}")
        if run.system == "bench":
            folder = _bench_eval_dir(paths, run, task)
            (folder / "results.json").replace(paths.result(run, task))
            shutil.rmtree(folder)  # results.md: the report writes the tables
        md = out / f"{task}.md"
        if md.exists():
            md.unlink()  # the report writes the tables; keep the records only
    atomic_write_text(paths.curve(run), json.dumps(compact_curve(paths.run_dir(run))) + "\n")


BENCH_EPISODES = 50  # first episodes of the easy split a benchmark run is scored on


def _bench_eval_dir(paths: Paths, run: RunSpec, task: str) -> Path:
    """Where `python -m hpd_rearrange.eval` writes (and resumes) a benchmark run's evaluation."""
    return paths.results / run.name / f"{task}_eval"


def _eval_command(paths: Paths, run: RunSpec, task: str, label: str, python: str, num: int | None,
                  max_steps: int | None = None) -> list[str]:
    if run.system == "mapmm":
        return [python, "-m", "hpd_rearrange.mapmm", "eval", "--task", task, "--checkpoint", str(paths.checkpoint(run)),
                "--name", label, "--out-dir", str(paths.results / run.name), *(["--num", str(num)] if num else [])]
    # the evaluator resumes from <folder>/.partial.jsonl, so a stopped queue keeps finished episodes
    return [python, "-m", "hpd_rearrange.eval", "--task", task, "--checkpoint", str(paths.checkpoint(run)),
            "--name", label, "--splits", "easy", "--seeds", "1", "--episodes-limit", str(num or BENCH_EPISODES),
            "--workers", "2", "--no-progress", "--out", str(_bench_eval_dir(paths, run, task)),
            *(["--max-steps", str(max_steps)] if max_steps else [])]


def lock_run(paths: Paths, run: RunSpec) -> int | None:
    """A file descriptor holding the exclusive lock on <run dir>/queue.lock, or None when another
    process holds it."""
    paths.run_dir(run).mkdir(parents=True, exist_ok=True)
    fd = os.open(paths.run_dir(run) / "queue.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def _named(runs: list[RunSpec], name: str) -> RunSpec:
    for r in runs:
        if r.name == name:
            return r
    raise ValueError(f"run {name!r} is not in the plan")


@dataclass
class Queue:
    runs: list[RunSpec]
    paths: Paths
    labels: dict[str, str]
    parallel: int = 1
    eval_num: int | None = None  # evaluate on the first N episodes only (tests)
    eval_max_steps: int | None = None  # benchmark runs: a shorter episode horizon (tests)
    # Names of the runs some run fine-tunes from, in the whole plan (a queue restricted by --only
    # may not hold the fine-tunes): each keeps its policy file once trained. None: from `runs`.
    priors: set[str] | None = None
    stop_at: int | None = None  # segments: stop each training at this env step and score it there
    threads: int | None = None  # torch threads per training (None: the config's, 1)
    segments: Path | None = None  # where segment scores go (needed with stop_at)
    log: object = sys.stderr
    _procs: dict[str, subprocess.Popen] = field(default_factory=dict)  # trainings
    _scoring: dict[str, Future] = field(default_factory=dict)  # scorings, each in a thread of _pool
    _evals: set[subprocess.Popen] = field(default_factory=set)  # their evaluation processes
    _pool: ThreadPoolExecutor | None = None
    _locks: dict[str, int] = field(default_factory=dict)
    _stop: int | None = None
    _retrained: set[str] = field(default_factory=set)  # evaluated runs trained again for their checkpoint

    def __post_init__(self) -> None:
        if self.priors is None:
            self.priors = {r.prior for r in self.runs if r.prior}
        if self.stop_at is not None and self.segments is None:
            raise ValueError("a queue that stops its trainings at a step needs the folder for their scores (segments)")

    def _say(self, msg: str) -> None:
        print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=self.log, flush=True)

    def _handler(self, signum, frame) -> None:
        self._stop = signum
        for p in [*self._procs.values(), *self._evals]:  # a copy: a scoring thread may add one meanwhile
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)

    def _forward_checkpoint(self, signum, frame) -> None:
        for p in self._procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGUSR1)

    def run(self) -> int:
        old = {s: signal.signal(s, self._handler) for s in (signal.SIGINT, signal.SIGTERM)}
        old[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, self._forward_checkpoint)
        self._pool = ThreadPoolExecutor(max_workers=self.parallel, thread_name_prefix="scoring")
        try:
            return self._loop()
        finally:
            self._pool.shutdown(wait=True)
            for name in list(self._locks):
                self._release(name)
            for s, h in old.items():
                signal.signal(s, h)

    def _needed_as_prior(self, run: RunSpec) -> bool:
        """Whether a run of the plan that is not evaluated yet fine-tunes from `run`'s checkpoint."""
        return any(r.prior == run.name and not evaluated(self.paths, r) for r in self.runs)

    def _jobs(self) -> int:
        return len(self._procs) + len(self._scoring)

    def _score_later(self, run: RunSpec, segment: bool) -> None:
        """Score a trained run (or one at the segment's end) in a thread; it keeps its lock and a
        slot until `_collect_scorings` sees it done."""
        def job() -> str:
            if segment:
                self._score_segment(run)
                return "stopped"
            self._evaluate(run)
            self._keep_policy(run)
            return "done"

        self._scoring[run.name] = self._pool.submit(job)

    def _collect_scorings(self, done: set[str], stopped: set[str], failed: set[str]) -> None:
        for name, future in list(self._scoring.items()):
            if not future.done():
                continue
            del self._scoring[name]
            self._release(name)
            try:
                outcome = future.result()
            except RuntimeError as e:  # an evaluation process that failed (or was stopped with the queue)
                if self._stop is None:
                    failed.add(name)
                    self._say(f"{name}: {e}")
                continue
            (stopped if outcome == "stopped" else done).add(name)

    def _watch(self, proc: subprocess.Popen) -> None:
        self._evals.add(proc)
        if self._stop is not None and proc.poll() is None:  # started just as the queue was stopped
            proc.send_signal(signal.SIGTERM)

    def _release(self, name: str) -> None:
        fd = self._locks.pop(name, None)
        if fd is not None:
            os.close(fd)

    def _loop(self) -> int:
        pending = []
        done: set[str] = set()
        for r in self.runs:
            if not evaluated(self.paths, r):
                pending.append(r)
            elif trained(self.paths, r):
                done.add(r.name)
                self._say(f"{r.name}: trained and evaluated before; skipped")
                self._keep_policy(r)
            elif self._needed_as_prior(r):
                if self.paths.policy_of(r.name).is_file():
                    done.add(r.name)
                    self._say(f"{r.name}: evaluated before (its training folder is not here); its fine-tunes "
                              f"start from its policy file {self.paths.policy_of(r.name)}")
                    continue
                # Its results are kept (in git), its policy is not (it finished before policy files
                # were kept, and this is a new machine): train it again, with the same config and seed.
                pending.append(r)
                self._retrained.add(r.name)
                self._say(f"{r.name}: evaluated before, but neither its finished checkpoint (a fine-tuning prior) "
                          f"is in {self.paths.run_dir(r)} nor its policy file in {self.paths.policy_of(r.name)}; "
                          "training it again" + (" (continuing from its last checkpoint)"
                                                 if self.paths.checkpoint(r).is_file() else ""))
            else:
                done.add(r.name)
                self._say(f"{r.name}: evaluated before (its training folder is not here); skipped")
        failed: set[str] = set()
        busy: set[str] = set()  # held by another queue (and the runs that need them as priors)
        stopped: set[str] = set()  # trained to the segment's end (stop_at), short of their budget
        waiting: set[str] = set()  # their prior is one of those
        while pending or self._procs or self._scoring:
            if self._stop is not None:
                for p in self._procs.values():
                    p.wait()
                for future in self._scoring.values():
                    future.exception()  # waits; a stopped scoring ends with an error, redone next time
                self._say(f"stopped by signal {self._stop}; run the same command to continue")
                return 128 + int(self._stop)
            self._collect_scorings(done, stopped, failed)
            for name, p in list(self._procs.items()):
                if p.poll() is None:
                    continue
                del self._procs[name]
                run = next(r for r in self.runs if r.name == name)
                if self._stop is not None:
                    continue
                if p.returncode == 0 and self._stopped_here(run):
                    self._score_later(run, segment=True)
                    continue
                if p.returncode != 0 or not trained(self.paths, run):
                    failed.add(name)
                    self._release(name)
                    self._say(f"{name}: training exited {p.returncode}; see {self.paths.run_dir(run)}/train.log")
                    continue
                self._score_later(run, segment=False)
            for run in self._start_order(pending):
                if run.prior in stopped:  # its prior is short of its budget: a later queue goes on
                    pending.remove(run)
                    waiting.add(run.name)
                    continue
                if run.prior in failed or run.prior in busy:  # its prior could not be trained here
                    pending.remove(run)
                    (failed if run.prior in failed else busy).add(run.name)
                    continue
                if self._jobs() >= self.parallel or self._stop is not None:
                    continue
                # A prior in the plan is in `done` once trained (and scored); it is listed before its
                # dependants, so this pass has already moved it along if it could be.
                if run.prior and run.prior not in done:
                    _named(self.runs, run.prior)  # a prior outside the plan is an error, not a wait
                    continue
                pending.remove(run)
                fd = lock_run(self.paths, run)
                if fd is None:
                    busy.add(run.name)
                    self._say(f"{run.name}: held by another queue ({self.paths.run_dir(run)}/queue.lock); skipped")
                    continue
                self._locks[run.name] = fd
                if trained(self.paths, run):
                    self._score_later(run, segment=False)
                elif self.stop_at is not None and checkpoint_step(self.paths, run) >= self.stop_at:
                    self._score_later(run, segment=True)  # already at the segment's end (an earlier queue)
                else:
                    self._start(run)
            if self._procs or self._scoring:
                time.sleep(2.0)
        if stopped:
            self._say(f"stopped at step {self.stop_at} and scored in {self.segments}: {', '.join(sorted(stopped))}; "
                      "run the same command without --stop-at (or with a later step) to continue")
        if waiting:
            self._say(f"waiting for their prior to finish its budget: {', '.join(sorted(waiting))}")
        if busy:
            self._say(f"not done here (another queue holds them or their prior): {', '.join(sorted(busy))}")
        if failed:
            self._say(f"failed: {', '.join(sorted(failed))}")
        return 1 if failed or busy else 0

    def _start_order(self, pending: list[RunSpec]) -> list[RunSpec]:
        """The pending runs in plan order, those stopped part-way (a checkpoint in their folder)
        first: work in progress finishes, and its results are stored, before new runs take the
        slots (a queue restarted with fewer slots than it stopped with would otherwise leave a
        half-trained run waiting behind fresh ones)."""
        return sorted(pending, key=lambda r: not self.paths.checkpoint(r).is_file())

    def _stopped_here(self, run: RunSpec) -> bool:
        """Whether the run's training ended its session at this queue's segment end (--stop-at)."""
        if self.stop_at is None:
            return False
        summary = self.paths.run_dir(run) / "summary.json"
        try:
            return json.loads(summary.read_text()).get("stopped_at") is not None
        except (OSError, json.JSONDecodeError):
            return False

    def _score_segment(self, run: RunSpec) -> None:
        """Score the run's checkpoint at the segment's end into <segments>/<run>/ (once)."""
        seg = Paths(self.paths.root, self.segments)  # the results' layout, in the segments folder
        if evaluated(seg, run):
            return
        self._say(f"{run.name}: at the segment's end (step {self.stop_at} or past it); evaluating on "
                  f"{', '.join(run.eval_tasks)} into {self.segments / run.name} (the records give the step)")
        evaluate(seg, run, self.labels.get(run.name, run.name), num=self.eval_num, max_steps=self.eval_max_steps,
                 started=self._watch)

    def _start(self, run: RunSpec) -> None:
        cmd = train_command(self.paths, run, stop_at=self.stop_at, threads=self.threads)
        self.paths.run_dir(run).mkdir(parents=True, exist_ok=True)
        log = open(self.paths.run_dir(run) / "train.log", "a")  # noqa: SIM115 (closed with the process)
        self._say(f"{run.name}: {'resume' if '--resume' in cmd else 'start'}: {' '.join(cmd[1:])}")
        # The training inherits the lock: it stays held while the training runs, even if this queue dies.
        self._procs[run.name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                                 start_new_session=True, pass_fds=(self._locks[run.name],))

    def _keep_policy(self, run: RunSpec) -> None:
        """A trained run that others in the plan fine-tune from: write its policy file beside its
        results, once (the fine-tunes that started from it keep pointing at the same weights)."""
        out = self.paths.policy_of(run.name)
        if out.is_file() or run.name not in self.priors:
            return
        from ..train.checkpoint import save_policy_file

        out.parent.mkdir(parents=True, exist_ok=True)
        save_policy_file(out, self.paths.checkpoint(run))
        self._say(f"{run.name}: policy file for its fine-tunes kept in {out}")

    def _evaluate(self, run: RunSpec) -> None:
        if evaluated(self.paths, run):
            if run.name in self._retrained:
                self._check_reproduction(run)
            return
        self._say(f"{run.name}: evaluating on {', '.join(run.eval_tasks)}")
        evaluate(self.paths, run, self.labels.get(run.name, run.name), num=self.eval_num,
                 max_steps=self.eval_max_steps, started=self._watch)

    def _check_reproduction(self, run: RunSpec) -> None:
        """A run trained again for its checkpoint (its results were kept): score the new checkpoint
        beside the kept results and write both per task to <results>/<run>/reproduction.json (an
        earlier retraining's scores kept under "earlier"), so a fine-tuning prior that differs from
        the one in the tables is seen, not assumed away."""
        again = Paths(self.paths.root, self.paths.run_dir(run) / "reproduction")
        self._say(f"{run.name}: scoring the retrained checkpoint beside its kept results")
        evaluate(again, run, self.labels.get(run.name, run.name), num=self.eval_num, max_steps=self.eval_max_steps,
                 started=self._watch)
        report = {}
        for task in run.eval_tasks:
            kept, new = (_run_metrics(p.result(run, task)) for p in (self.paths, again))
            report[task] = {"kept": kept, "retrained": new, "same_episodes": kept["completed"] == new["completed"]}
            self._say(f"{run.name} on {task}: kept {metrics_line(kept['metrics'])}; retrained "
                      f"{metrics_line(new['metrics'])}; "
                      f"{'the same' if report[task]['same_episodes'] else 'DIFFERENT'} episodes completed")
        out = self.paths.results / run.name / "reproduction.json"
        if out.is_file():  # an earlier retraining (another machine): keep its scores, newest last
            old = json.loads(out.read_text())
            report["earlier"] = [*old.pop("earlier", []), old]
        atomic_write_text(out, json.dumps(report, indent=1) + "\n")


def _run_metrics(path: Path) -> dict:
    """The metrics of a mapmm evaluation record and which episodes it completed."""
    rec = json.loads(path.read_text())
    first = rec["runs"][0]
    return {"metrics": first["metrics"], "step": first.get("step"),
            "completed": [e["episode_id"] for e in first["episodes"] if e["completed"]]}

