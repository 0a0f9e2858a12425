"""Small I/O helpers shared by every module that writes files: atomic writes and the data root,
and the command-line convention for bad input (`CliParser`, `cli_error`): one line
`error: <message>` on stderr and exit status 2, no traceback, before any work is done."""

from __future__ import annotations

import argparse
import gzip
import io
import os
import sys
import tempfile
from pathlib import Path

USAGE_ERROR = 2  # exit status for bad arguments or bad input files (argparse's own)


def flatten_dict(d, prefix: str = "") -> dict:
    """Nested dicts as one dict of dotted keys ({"a": {"b": 1}} → {"a.b": 1})."""
    if isinstance(d, dict):
        out: dict = {}
        for k, v in d.items():
            out.update(flatten_dict(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): d}


def data_root() -> Path:
    """Folder holding the shipped `scenes/` and `episodes/` (the repository root by default).

    Override with the environment variable HPD_DATA_ROOT.
    """
    env = os.environ.get("HPD_DATA_ROOT")
    return Path(env) if env else Path(__file__).resolve().parents[1]


def data_relative(path: Path | str) -> str:
    """`path` relative to `data_root()` when inside it (how committed records name shipped files)."""
    try:
        return str(Path(path).resolve().relative_to(data_root().resolve()))
    except ValueError:
        return str(path)


def atomic_write_bytes(path: Path | str, data: bytes) -> None:
    """Write to a temporary file in the same folder, fsync, then rename over `path`.

    A crash leaves either the old file or the new one, never a truncated mix.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def save_figure(fig, path: Path | str, dpi: int = 100) -> None:
    """Write a matplotlib figure as PNG atomically (tight layout) and close it."""
    import io

    import matplotlib.pyplot as plt

    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def atomic_write_text(path: Path | str, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def gzip_bytes(data: bytes) -> bytes:
    """Deterministic gzip: no file name and a zero timestamp in the header."""
    buf = io.BytesIO()
    with gzip.GzipFile(filename="", mode="wb", fileobj=buf, mtime=0, compresslevel=9) as gz:
        gz.write(data)
    return buf.getvalue()


# -- command lines ---------------------------------------------------------------------------------

def cli_error(message: object) -> int:
    """Print `error: <message>` (one line) on stderr; returns the exit status USAGE_ERROR."""
    text = " ".join(str(message).split())
    print(f"error: {text}", file=sys.stderr)
    return USAGE_ERROR


class CliParser(argparse.ArgumentParser):
    """argparse with one-line errors: `error: <command>: <what is wrong>` and exit status 2.

    Sub-command parsers made with `add_subparsers` are of this class too.
    """

    def error(self, message: str):
        sys.exit(cli_error(f"{self.prog}: {message} (see --help)"))


def _int_at_least(text: str, minimum: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < minimum:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer ≥ 1."""
    return _int_at_least(text, 1, "a positive integer")


def non_negative_int(text: str) -> int:
    """argparse type: an integer ≥ 0 (seeds)."""
    return _int_at_least(text, 0, "an integer ≥ 0")


def output_file(text: str) -> Path:
    """argparse type: a path a file can be written to (not a folder; no file where a folder belongs)."""
    path = Path(text)
    if not text or path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a directory, expected a file path")
    _check_parents(path.parent, text)
    return path


def output_dir(text: str) -> Path:
    """argparse type: a folder to write into (it may not exist yet, but it must not be a file)."""
    path = Path(text)
    if not text:
        raise argparse.ArgumentTypeError("expected a folder path, got ''")
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a file, expected a folder")
    _check_parents(path.parent, text)
    return path


def _check_parents(folder: Path, text: str) -> None:
    for p in (folder, *folder.parents):
        if p.exists():
            if not p.is_dir():
                raise argparse.ArgumentTypeError(f"{text!r}: {str(p)!r} is a file, not a folder")
            if not os.access(p, os.W_OK):
                raise argparse.ArgumentTypeError(f"{text!r}: folder {str(p)!r} is not writable")
            return
