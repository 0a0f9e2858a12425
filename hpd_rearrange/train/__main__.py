"""python -m hpd_rearrange.train [--config NAME|PATH] [--resume CHECKPOINT] [key.sub=value ...]

With no --config: configs/default.yaml, a few-minute SSD run in state mode on the simulator's
easy training episodes (`DEFAULT_CONFIG`). `--config ssd_easy` reads configs/ssd_easy.yaml;
`key.sub=value` overrides any field (`ppo.lr=1e-4 env.workers=2`). `--resume` continues a run
from its checkpoint with the checkpoint's config (overrides still apply on top).
Multi-process: `torchrun --nproc_per_node=K -m hpd_rearrange.train ...` (DD-PPO).

Exit status: 0 done (also: a resume of a run already at total_steps, which says so and writes
nothing); 2 bad input — a config value, a checkpoint, an episode file — reported as one
`error:` line, before anything is written; 130 / 143 stopped by SIGINT (Ctrl-C) / SIGTERM, after
writing a final checkpoint (at an update boundary: a rollout in progress is dropped) and the
summary; `--resume` that checkpoint to continue. SIGUSR1 writes a checkpoint at the next update
boundary and the run goes on. `--stop-at N` (SAC): end with a checkpoint once the run has reached
N env steps (exit 0; the summary says `stopped_at`), a segment of the budget that fits a machine's
session; `--resume` that checkpoint for the next one.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

from ..config import ConfigError, dump_yaml, load_config
from ..io_utils import data_root
from .checkpoint import CheckpointError, field, load_checkpoint, progress
from .config import TrainConfig

DEFAULT_CONFIG = "default"  # configs/default.yaml: what `make train` runs


def resolve_config(name: str) -> Path:
    """A path as given, or a bare name looked up as configs/<name>.yaml: in the working
    directory, else in the repository (or HPD_DATA_ROOT) the package belongs to."""
    path = Path(name)
    if path.suffix in (".yaml", ".yml") or path.exists() or "/" in name:
        return path
    candidates = [Path("configs"), Path(__file__).resolve().parents[2] / "configs", data_root() / "configs"]
    for folder in candidates:
        if (folder / f"{name}.yaml").is_file():
            return folder / f"{name}.yaml"
    return candidates[1] / f"{name}.yaml"  # not found: the error names the repository's configs folder


@dataclass
class Args:
    cfg: TrainConfig
    resume: str | None
    print_only: bool
    stop_at: int | None
    resumed_at: tuple[int, int] | None  # (step, update) of the --resume checkpoint


def parse_args(argv: list[str] | None = None) -> Args:
    parser = argparse.ArgumentParser(prog="python -m hpd_rearrange.train", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", help="configs/NAME.yaml or a YAML path (default: configs/default.yaml, a few-minute CPU SSD run)")
    parser.add_argument("--resume", help="checkpoint to continue from (its config is used)")
    parser.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    parser.add_argument("--stop-at", type=int, default=None, metavar="STEPS",
                        help="SAC: stop with a checkpoint once the run has reached STEPS env steps (resume it later)")
    parser.add_argument("overrides", nargs="*", help="key.sub=value overrides")
    args = parser.parse_args(argv)
    if args.resume and args.config:
        parser.error("--resume continues with the checkpoint's own config; pass overrides instead of --config")
    resumed_at = None
    if args.resume:
        ckpt = load_checkpoint(args.resume)
        resumed_at = progress(args.resume, ckpt)
        cfg = load_config(TrainConfig, None, args.overrides, base=field(args.resume, ckpt, "config"))
    else:
        cfg = load_config(TrainConfig, resolve_config(args.config or DEFAULT_CONFIG), args.overrides)
    from . import check_stop_at

    check_stop_at(cfg, args.stop_at, resumed_at[0] if resumed_at else 0)
    return Args(cfg, args.resume, args.print_config, args.stop_at, resumed_at)


def _error(e: BaseException) -> int:
    print("error: " + " ".join(str(e).splitlines()), file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    # SIGUSR1 means "checkpoint now" once the training loop runs; before that (while the env and
    # the networks are built) there is nothing new to save, and its default action would kill us.
    if threading.current_thread() is not threading.main_thread():
        return _main(argv)
    previous = signal.signal(signal.SIGUSR1, signal.SIG_IGN)
    try:
        return _main(argv)
    finally:
        signal.signal(signal.SIGUSR1, previous)


def _main(argv: list[str] | None) -> int:
    try:
        args = parse_args(argv)
    except (ConfigError, CheckpointError) as e:
        return _error(e)
    cfg = args.cfg
    if args.print_only:
        print(dump_yaml(cfg), end="")
        return 0
    from . import make_trainer
    from .trainer import EnvUnavailableError, already_complete_note

    if args.resumed_at is not None and args.resumed_at[0] >= cfg.total_steps:
        print(already_complete_note(args.resume, *args.resumed_at, cfg.total_steps), file=sys.stderr)
        return 0
    try:
        # Everything that reads input happens here: the env (and its episode file), the checkpoint
        # or prior, the networks. A ValueError here is bad input (episode files raise SpecError, a
        # ValueError), not a bug in the loop.
        trainer = make_trainer(cfg, args.resume)
    except (ConfigError, CheckpointError, EnvUnavailableError, ValueError) as e:
        return _error(e)
    except KeyboardInterrupt:
        print("interrupted while starting: nothing written", file=sys.stderr)
        return 130
    try:
        summary = trainer.run() if args.stop_at is None else trainer.run(stop_at=args.stop_at)
    except KeyboardInterrupt:
        print(f"interrupted again while stopping: no final checkpoint written (the last one, if any, is "
              f"{Path(cfg.log.run_dir) / 'checkpoints' / 'last.pt'})", file=sys.stderr)
        return 130
    main_rank = summary.get("rank", 0) == 0
    if summary.get("already_complete"):
        return 0
    if main_rank:
        print(json.dumps(summary, indent=1))
    if summary.get("interrupted"):
        name = summary["interrupted"]
        if main_rank:
            print(f"interrupted by {name}: wrote the final checkpoint {summary['checkpoint']} (update "
                  f"{summary['updates']}, step {summary['steps']}) and the summary; continue with: "
                  f"python -m hpd_rearrange.train --resume {summary['checkpoint']}", file=sys.stderr)
        return 128 + signal.Signals[name].value
    if summary.get("stopped_at") is not None and main_rank:
        print(f"stopped at step {summary['stopped_at']} (--stop-at {args.stop_at}): wrote the checkpoint "
              f"{summary['checkpoint']}; continue with: python -m hpd_rearrange.train --resume {summary['checkpoint']}",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
