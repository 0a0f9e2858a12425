"""`python -m hpd_rearrange.oracle certify --split {easy,hard} [--workers K] [--limit N] [--out DIR]`.

Bad arguments or a bad split file: one line `error: ...` on stderr, exit status 2, nothing written.
"""

from __future__ import annotations

import json
import sys

from ..io_utils import CliParser, cli_error, output_dir, positive_int
from ..scenes.spec import SpecError
from .certify import DEFAULT_OUT, certify


def main(argv=None) -> int:
    parser = CliParser(prog="python -m hpd_rearrange.oracle", description=__doc__)
    sub = parser.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("certify", help="run the oracle on every episode of an evaluation split")
    c.add_argument("--split", choices=("easy", "hard", "train"), required=True)
    c.add_argument("--workers", type=positive_int, default=2)
    c.add_argument("--limit", type=positive_int, default=None, help="only the first N episodes (a reduced run)")
    c.add_argument("--out", type=output_dir, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    try:
        summary = certify(args.split, args.out, args.workers, args.limit)
    except SpecError as e:
        return cli_error(e)
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
