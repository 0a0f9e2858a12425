"""python -m hpd_rearrange.train [--config NAME|PATH] [--resume CHECKPOINT] [key.sub=value ...]

With no arguments: the CPU-sized SSD run of `TrainConfig`'s defaults (state mode, the
simulator's easy training episodes). `--config ssd_easy` reads configs/ssd_easy.yaml;
`key.sub=value` overrides any field (`ppo.lr=1e-4 env.workers=2`). `--resume` continues a run
from its checkpoint with the checkpoint's config (overrides still apply on top).
Multi-process: `torchrun --nproc_per_node=K -m hpd_rearrange.train ...` (DD-PPO).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..config import ConfigError, dump_yaml, load_config
from ..io_utils import data_root
from .checkpoint import CheckpointError, load_checkpoint
from .config import TrainConfig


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


def parse_args(argv: list[str] | None = None) -> tuple[TrainConfig, str | None, bool]:
    parser = argparse.ArgumentParser(prog="python -m hpd_rearrange.train", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", help="configs/NAME.yaml or a YAML path (default: the built-in CPU SSD run)")
    parser.add_argument("--resume", help="checkpoint to continue from (its config is used)")
    parser.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    parser.add_argument("overrides", nargs="*", help="key.sub=value overrides")
    args = parser.parse_args(argv)
    if args.resume and args.config:
        parser.error("--resume continues with the checkpoint's own config; pass overrides instead of --config")
    if args.resume:
        ckpt = load_checkpoint(args.resume)
        cfg = load_config(TrainConfig, None, args.overrides, base=ckpt["config"])
    else:
        cfg = load_config(TrainConfig, resolve_config(args.config) if args.config else None, args.overrides)
    return cfg, args.resume, args.print_config


def main(argv: list[str] | None = None) -> int:
    try:
        cfg, resume, print_only = parse_args(argv)
    except (ConfigError, CheckpointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if print_only:
        print(dump_yaml(cfg), end="")
        return 0
    from . import train
    from .trainer import EnvUnavailableError

    try:
        summary = train(cfg, resume)
    except (ConfigError, CheckpointError, EnvUnavailableError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if summary.get("rank", 0) == 0:
        print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
