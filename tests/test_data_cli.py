"""The data command lines (`python -m hpd_rearrange.episodes`, `... .scenes`) on bad input: one line
`error: <message>` on stderr, exit status 2, no traceback, nothing left behind. And the layering of
the data packages (scenes below episodes; one dict → dataclass loader)."""

from __future__ import annotations

import ast
import gzip
import json
import subprocess
import sys
from pathlib import Path

import pytest

from hpd_rearrange.episodes.__main__ import main as episodes_main
from hpd_rearrange.episodes.store import split_path
from hpd_rearrange.scenes.__main__ import main as scenes_main

ROOT = Path(__file__).resolve().parents[1]
HARD = split_path("hard")


def _run(main, argv, capsys) -> tuple[int, str, list[str]]:
    """(exit status, stdout, stderr lines) of an in-process CLI call."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:  # argparse, or an old-style SystemExit("message") (status 1)
        rc = e.code if isinstance(e.code, int) else 1
    out, err = capsys.readouterr()
    return rc, out, err.splitlines()


def _assert_one_line_error(rc, err, *needles):
    assert rc == 2, err
    assert len(err) == 1 and err[0].startswith("error: "), err
    for n in needles:
        assert str(n) in err[0], (n, err[0])


def _hard_raw() -> dict:
    return json.loads(gzip.decompress(HARD.read_bytes()))


def _write(path: Path, data) -> Path:
    path.write_bytes(gzip.compress(json.dumps(data).encode()))  # json.dumps writes NaN / Infinity as is
    return path


def _nan_pose(raw):
    raw["episodes"][3]["target"]["pose"] = [float("nan")] * 7
    return ("hard_00003", "target.pose[0]", "nan")


def _inf_goal(raw):
    raw["episodes"][5]["goal"]["position"][2] = float("inf")
    return ("hard_00005", "goal.position[2]", "inf")


def _unknown_receptacle(raw):
    raw["episodes"][4]["goal"]["receptacle"] = "sofa_9"
    return ("hard_00004", "goal.receptacle", "'sofa_9'")


def _unknown_start_surface(raw):
    raw["episodes"][6]["target"]["surface"] = "roof"
    return ("hard_00006", "target.surface", "'roof'")


def _unknown_distractor_receptacle(raw):
    raw["episodes"][7]["distractors"][1]["receptacle"] = "piano_0"
    return ("hard_00007", "distractors[1].receptacle", "'piano_0'")


def _unknown_container_link(raw):
    raw["episodes"][8]["container"]["link"] = "lid"
    return ("hard_00008", "container.link", "'lid'")


def _robot_start_string(raw):
    raw["episodes"][2]["robot_start"] = "abc"
    return ("hard_00002", "robot_start", "'abc'")


def _zero_episodes(raw):
    raw["episodes"] = []
    return ("episodes", "empty")


def _unknown_scene_prefix(raw):
    raw["episodes"][1]["scene_id"] = "kitchen_7"
    return ("hard_00001", "'kitchen_7'")


BAD_FILES = [_nan_pose, _inf_goal, _unknown_receptacle, _unknown_start_surface, _unknown_distractor_receptacle,
             _unknown_container_link, _robot_start_string, _zero_episodes, _unknown_scene_prefix]


@pytest.mark.parametrize("spoil", BAD_FILES, ids=lambda f: f.__name__.lstrip("_"))
def test_stats_refuses_a_bad_file_in_one_line(spoil, tmp_path, capsys):
    raw = _hard_raw()
    needles = spoil(raw)
    path = _write(tmp_path / "bad.json.gz", raw)
    rc, out, err = _run(episodes_main, ["stats", path], capsys)
    _assert_one_line_error(rc, err, path, *needles)
    assert out == ""
    if spoil is _robot_start_string:
        assert "('a'" not in err[0]  # not the garbled tuple of characters


def test_stats_on_a_directory_or_missing_file(tmp_path, capsys):
    rc, _, err = _run(episodes_main, ["stats", tmp_path], capsys)
    _assert_one_line_error(rc, err, tmp_path, "directory")
    rc, _, err = _run(episodes_main, ["stats", tmp_path / "none.json.gz"], capsys)
    _assert_one_line_error(rc, err, "none.json.gz", "not found")
    cut = tmp_path / "cut.json.gz"
    cut.write_bytes(HARD.read_bytes()[:400])
    rc, _, err = _run(episodes_main, ["stats", cut], capsys)
    _assert_one_line_error(rc, err, cut, "truncated")


def test_the_real_entry_point_prints_no_traceback(tmp_path):
    res = subprocess.run([sys.executable, "-m", "hpd_rearrange.episodes", "stats", str(tmp_path)],
                         capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stderr.splitlines() == [f"error: {tmp_path}: is a directory, expected an episode file (<split>.json.gz)"]


@pytest.mark.parametrize("args", [["--num", "0"], ["--num", "-5"], ["--chunk", "0"], ["--chunk", "-1"],
                                  ["--num", "2", "--workers", "0"], ["--num", "2", "--seed", "-1"],
                                  ["--num", "two"]])
def test_generate_rejects_bad_numbers_before_any_work(args, tmp_path, capsys):
    out = tmp_path / "easy.json.gz"
    rc, _, err = _run(episodes_main, ["generate", "--split", "easy", "--out", out, *args], capsys)
    _assert_one_line_error(rc, err, args[-2], repr(args[-1]))
    assert list(tmp_path.iterdir()) == []  # no .easy.json.gz.parts/, no output


def test_generate_checks_out_and_scenes_up_front(tmp_path, capsys):
    folder = tmp_path / "a_folder"
    folder.mkdir()
    rc, _, err = _run(episodes_main, ["generate", "--split", "easy", "--num", "2", "--out", folder], capsys)
    _assert_one_line_error(rc, err, "--out", folder, "directory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_folder"] and not any(folder.iterdir())
    rc, _, err = _run(episodes_main, ["generate", "--split", "easy", "--num", "2", "--out", tmp_path / "e.json.gz",
                                      "--scenes-dir", tmp_path / "no_scenes"], capsys)
    _assert_one_line_error(rc, err, "no_scenes", "index.json", "not found")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_folder"]  # no .e.json.gz.parts/ left
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc, _, err = _run(episodes_main, ["generate", "--split", "easy", "--num", "2", "--out", blocker / "e.json.gz"],
                      capsys)
    _assert_one_line_error(rc, err, "--out", "is a file")


@pytest.mark.parametrize("num", ["0", "-5"])
def test_scenes_generate_rejects_a_non_positive_num(num, tmp_path, capsys):
    rc, _, err = _run(scenes_main, ["generate", "--split", "val", "--num", num, "--out", tmp_path / "val"], capsys)
    _assert_one_line_error(rc, err, "--num", repr(num))
    assert list(tmp_path.iterdir()) == []  # no (empty) index.json written


def test_scenes_generate_out_is_a_file(tmp_path, capsys):
    blocker = tmp_path / "val"
    blocker.write_text("x")
    rc, _, err = _run(scenes_main, ["generate", "--split", "val", "--num", "1", "--out", blocker], capsys)
    _assert_one_line_error(rc, err, "--out", blocker, "is a file")
    assert blocker.read_text() == "x"


def test_scenes_show_bad_index_and_scene_root(tmp_path, capsys):
    out = tmp_path / "show"
    rc, _, err = _run(scenes_main, ["show", "--split", "val", "--index", "99", "--out", out, "--no-render"], capsys)
    _assert_one_line_error(rc, err, "--index 99", "out of range")
    rc, _, err = _run(scenes_main, ["show", "--split", "val", "--index", "-1", "--out", out, "--no-render"], capsys)
    _assert_one_line_error(rc, err, "--index", "'-1'")
    rc, _, err = _run(scenes_main, ["show", "--split", "val", "--index", "0", "--out", out, "--no-render",
                                    "--scenes-dir", tmp_path / "nowhere"], capsys)
    _assert_one_line_error(rc, err, "nowhere", "not found")
    assert not out.exists()


def test_a_bad_scene_file_is_one_line_too(tmp_path, capsys):
    from hpd_rearrange.scenes.generator import generate_scene
    from hpd_rearrange.scenes.store import write_scene_set

    spec = generate_scene("val", 0)
    folder = write_scene_set([spec], tmp_path / "scenes" / "val")
    path = folder / f"{spec.scene_id}.json"
    data = json.loads(path.read_text())
    data["receptacles"][1]["pose"][2] = float("nan")
    path.write_text(json.dumps(data))
    rc, _, err = _run(scenes_main, ["show", "--split", "val", "--index", "0", "--out", tmp_path / "o", "--no-render",
                                    "--scenes-dir", tmp_path / "scenes"], capsys)
    _assert_one_line_error(rc, err, path, "val_0000", "receptacles[1].pose[2]", "nan")
    assert not (tmp_path / "o").exists()


# -- episodes show: an episode drawn over its scene (moved here from `scenes show`) ---------------

def test_episodes_show_draws_an_episode_map(tmp_path, capsys):
    import imageio.v3 as iio

    rc, out, err = _run(episodes_main, ["show", "hard", "--scene", "val_0003", "--out", tmp_path, "--no-render"], capsys)
    assert rc == 0, err
    assert out.split() == [str(tmp_path / "hard_00003_map.png")]
    img = iio.imread(tmp_path / "hard_00003_map.png")
    assert img.shape[0] > 200 and img.shape[1] > 200 and img.std() > 10
    rc, out, _ = _run(episodes_main, ["show", HARD, "--index", "7", "--out", tmp_path, "--no-render"], capsys)
    assert rc == 0 and out.split() == [str(tmp_path / "hard_00007_map.png")]
    rc, out, _ = _run(episodes_main, ["show", "easy", "--episode", "easy_00012", "--out", tmp_path, "--no-render"],
                      capsys)
    assert rc == 0 and out.split() == [str(tmp_path / "easy_00012_map.png")]


def test_episodes_show_bad_choice(tmp_path, capsys):
    out = tmp_path / "o"
    rc, _, err = _run(episodes_main, ["show", "hard", "--episode", "hard_99999", "--out", out, "--no-render"], capsys)
    _assert_one_line_error(rc, err, HARD, "'hard_99999'")
    rc, _, err = _run(episodes_main, ["show", "hard", "--index", "200", "--out", out, "--no-render"], capsys)
    _assert_one_line_error(rc, err, HARD, "--index 200", "200 episodes")
    rc, _, err = _run(episodes_main, ["show", "easy", "--scene", "train_0001", "--out", out, "--no-render"], capsys)
    _assert_one_line_error(rc, err, "'train_0001'")
    assert not out.exists()


@pytest.mark.render
def test_episodes_show_renders_overview_and_robot_view(tmp_path):
    import imageio.v3 as iio
    import numpy as np

    cmd = [sys.executable, "-m", "hpd_rearrange.episodes", "show", "hard", "--scene", "val_0003", "--out", str(tmp_path)]
    paths = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.split()
    assert [p.rsplit("/", 1)[-1] for p in paths] == ["hard_00003_map.png", "hard_00003_view.png", "hard_00003_robot.png"]
    view = iio.imread(paths[1])
    assert view.shape == (768, 1024, 3) and len(np.unique(view.reshape(-1, 3), axis=0)) > 200
    robot = iio.imread(paths[2])
    assert robot.shape == (480, 640, 3) and robot.std() > 5


# -- layering ---------------------------------------------------------------------------------------

def _imported_modules(path: Path, package: str) -> set[str]:
    """Absolute names of every module `path` imports (at any depth of the file, relative ones resolved)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                names.add(".".join([*base, node.module] if node.module else base))
            else:
                names.add(node.module)
    return names


def test_scenes_never_import_episodes():
    for path in sorted((ROOT / "hpd_rearrange" / "scenes").glob("*.py")):
        up = {m for m in _imported_modules(path, "hpd_rearrange.scenes") if m.startswith("hpd_rearrange.episodes")}
        assert not up, f"{path.name} imports {sorted(up)}: scenes are below episodes"


def test_one_dict_to_dataclass_loader():
    deps = _pyproject_dependencies()
    assert not [d for d in deps if d.lower().startswith("dacite")], deps
    for path in sorted((ROOT / "hpd_rearrange").rglob("*.py")):
        assert "dacite" not in {m.split(".")[0] for m in _imported_modules(path, "hpd_rearrange.x")}, path


def _pyproject_dependencies() -> list[str]:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
