"""scripts/ensure_cpu_vulkan.sh: the apt-sources edit that adds bookworm-backports.

Runs only `--edit-sources-only` against copies of apt files in a temp dir (APT_SOURCES_DIR,
APT_SOURCES_LIST): no apt-get, nothing outside the temp dir is touched.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "ensure_cpu_vulkan.sh"

pytestmark = pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")

# Debian 12's stock deb822 file (mirror host replaced by a placeholder).
DEBIAN_SOURCES = """\
Types: deb
# http://snapshot.invalid/archive/debian/20250520T000000Z
URIs: http://mirror.invalid/debian
Suites: bookworm bookworm-updates
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg

Types: deb
# http://snapshot.invalid/archive/debian-security/20250520T000000Z
URIs: http://mirror.invalid/debian-security
Suites: bookworm-security
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
"""

# One-line format, with entries that must NOT get a backports line.
SOURCES_LIST = """\
# a comment
deb http://mirror.invalid/debian bookworm main contrib
deb [arch=amd64 signed-by=/usr/share/keyrings/debian-archive-keyring.gpg] http://other.invalid/debian/ bookworm main
deb-src http://mirror.invalid/debian bookworm main
deb http://mirror.invalid/debian-security bookworm-security main
deb http://mirror.invalid/debian bookworm-updates main
deb https://thirdparty.invalid/linux/debian bookworm stable
"""


def run_edit(root: Path) -> subprocess.CompletedProcess[str]:
    env = dict(
        os.environ,
        APT_SOURCES_DIR=str(root / "sources.list.d"),
        APT_SOURCES_LIST=str(root / "sources.list"),
    )
    return subprocess.run(
        ["bash", str(SCRIPT), "--edit-sources-only"], env=env, capture_output=True, text=True, timeout=60
    )


def snapshot(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): p.read_text() for p in sorted(root.rglob("*")) if p.is_file()}


def make_root(tmp_path: Path, sources: str | None = None, sources_list: str | None = None) -> Path:
    (tmp_path / "sources.list.d").mkdir()
    if sources is not None:
        (tmp_path / "sources.list.d" / "debian.sources").write_text(sources)
    if sources_list is not None:
        (tmp_path / "sources.list").write_text(sources_list)
    return tmp_path


def test_deb822_appends_backports_to_main_archive_stanza_only(tmp_path):
    root = make_root(tmp_path, sources=DEBIAN_SOURCES)
    result = run_edit(root)
    assert result.returncode == 0, result.stdout + result.stderr

    expected = DEBIAN_SOURCES.replace(
        "Suites: bookworm bookworm-updates\n", "Suites: bookworm bookworm-updates bookworm-backports\n"
    )
    assert (root / "sources.list.d" / "debian.sources").read_text() == expected
    assert sorted(os.listdir(root / "sources.list.d")) == ["debian.sources"]  # no extra file


def test_one_line_format_gets_matching_backports_lines(tmp_path):
    root = make_root(tmp_path, sources_list=SOURCES_LIST)
    result = run_edit(root)
    assert result.returncode == 0, result.stdout + result.stderr

    assert (root / "sources.list").read_text() == SOURCES_LIST  # the original is left as it was
    added = (root / "sources.list.d" / "bookworm-backports.list").read_text().splitlines()
    assert [line for line in added if not line.startswith("#")] == [
        "deb http://mirror.invalid/debian bookworm-backports main contrib",
        "deb [arch=amd64 signed-by=/usr/share/keyrings/debian-archive-keyring.gpg] "
        "http://other.invalid/debian/ bookworm-backports main",
    ]


@pytest.mark.parametrize("fmt", ["deb822", "one-line", "both"])
def test_second_run_changes_nothing(tmp_path, fmt):
    root = make_root(
        tmp_path,
        sources=DEBIAN_SOURCES if fmt in ("deb822", "both") else None,
        sources_list=SOURCES_LIST if fmt in ("one-line", "both") else None,
    )
    assert run_edit(root).returncode == 0
    after_first = snapshot(root)
    second = run_edit(root)
    assert second.returncode == 0, second.stdout + second.stderr
    assert "already configured" in second.stdout
    assert snapshot(root) == after_first


def test_backports_already_present_is_left_alone(tmp_path):
    # What this machine has after the manual fix: the suite is already there.
    done = DEBIAN_SOURCES.replace("bookworm bookworm-updates", "bookworm bookworm-updates bookworm-backports")
    root = make_root(tmp_path, sources=done, sources_list=SOURCES_LIST)
    before = snapshot(root)
    result = run_edit(root)
    assert result.returncode == 0
    assert "already configured" in result.stdout
    assert snapshot(root) == before


def test_disabled_and_foreign_stanzas_are_not_edited(tmp_path):
    sources = (
        "Types: deb\nURIs: http://mirror.invalid/debian\nSuites: bookworm\nComponents: main\nEnabled: no\n\n"
        "Types: deb\nURIs: https://thirdparty.invalid/linux/debian\nSuites: bookworm\nComponents: stable\n"
    )
    root = make_root(tmp_path, sources=sources)
    result = run_edit(root)
    assert result.returncode == 2, result.stdout + result.stderr  # nothing suitable: says so
    assert "found no bookworm entry" in result.stdout
    assert (root / "sources.list.d" / "debian.sources").read_text() == sources


def test_script_is_valid_bash():
    subprocess.run(["bash", "-n", str(SCRIPT)], check=True)
