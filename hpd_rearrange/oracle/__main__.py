"""`python -m hpd_rearrange.oracle certify --split {easy,hard} [--workers K] [--limit N] [--out DIR]`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .certify import DEFAULT_OUT, certify


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hpd_rearrange.oracle", description=__doc__)
    sub = parser.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("certify", help="run the oracle on every episode of an evaluation split")
    c.add_argument("--split", choices=("easy", "hard", "train"), required=True)
    c.add_argument("--workers", type=int, default=2)
    c.add_argument("--limit", type=int, default=None, help="only the first N episodes (a reduced run)")
    c.add_argument("--out", default=str(DEFAULT_OUT))
    args = parser.parse_args(argv)
    summary = certify(args.split, Path(args.out), args.workers, args.limit)
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
