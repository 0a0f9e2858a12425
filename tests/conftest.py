"""Shared test set-up: skip `render` tests where SAPIEN cannot render (checked once, in a subprocess)."""

from __future__ import annotations

import functools
import subprocess
import sys

import pytest


@functools.lru_cache(maxsize=1)
def _can_render() -> tuple[bool, str]:
    # A subprocess, because a failed Vulkan device creation can crash the interpreter at exit.
    proc = subprocess.run([sys.executable, "-m", "hpd_rearrange.render_check"], capture_output=True, text=True)
    lines = (proc.stdout + proc.stderr).strip().splitlines()
    return proc.returncode == 0, lines[0] if lines else f"render check exited {proc.returncode}"


def pytest_collection_modifyitems(config, items):
    render_items = [it for it in items if it.get_closest_marker("render")]
    if not render_items:
        return
    ok, msg = _can_render()
    if ok:
        return
    skip = pytest.mark.skip(reason=f"SAPIEN cannot render here: {msg}")
    for it in render_items:
        it.add_marker(skip)
