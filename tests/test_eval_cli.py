"""`python -m hpd_rearrange.eval` end to end on tiny runs (a few episodes, a short --max-steps), the
error cases (missing / corrupt checkpoint, split hash, observation spec: clear message, nothing
written), split pinning, videos, and the leaderboard regeneration."""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import pytest

from hpd_rearrange.config import load_config
from hpd_rearrange.eval import leaderboard
from hpd_rearrange.eval.__main__ import main
from hpd_rearrange.eval.report import oracle_source_sha256, read_result, write_result
from hpd_rearrange.eval.splits import SplitHashError, check_split, file_sha256, pin_splits, read_pins
from hpd_rearrange.train import TrainConfig, train
from hpd_rearrange.train.checkpoint import load_checkpoint, save_checkpoint
from tests.test_eval_checkpoint import TINY
from tests.test_eval_metrics import grid, make_doc
from tests.toy_envs import one_thread

REPO = Path(__file__).resolve().parents[1]
TINY_RUN = ["--episodes-limit", "1", "--seeds", "1", "--max-steps", "4", "--workers", "0", "--no-progress"]


@pytest.fixture
def root(tmp_path, monkeypatch):
    """A data root with the shipped scenes, copies of the evaluation splits and their pins."""
    r = tmp_path / "root"
    (r / "episodes").mkdir(parents=True)
    (r / "eval").mkdir()
    (r / "scenes").symlink_to(REPO / "scenes")
    for s in ("easy", "hard"):
        shutil.copy(REPO / "episodes" / f"{s}.json.gz", r / "episodes" / f"{s}.json.gz")
    shutil.copy(REPO / "eval" / "splits.json", r / "eval" / "splits.json")
    monkeypatch.setenv("HPD_DATA_ROOT", str(r))
    return r


def test_the_shipped_splits_match_their_pins():
    # If this fails, a split was regenerated: pin it (python -m hpd_rearrange.eval --pin-splits)
    # and re-run the published rows (python -m hpd_rearrange.eval.leaderboard).
    pins = read_pins(REPO / "eval" / "splits.json")
    for s in ("easy", "hard"):
        assert pins[s]["sha256"] == file_sha256(REPO / "episodes" / f"{s}.json.gz"), s
    assert (pins["easy"]["episodes"], pins["hard"]["episodes"]) == (100, 200)


def test_a_split_file_that_fails_its_hash_is_an_error(root):
    path = root / "episodes" / "hard.json.gz"
    path.write_bytes(gzip.compress(gzip.decompress(path.read_bytes()), compresslevel=1))  # same JSON, other bytes
    with pytest.raises(SplitHashError, match=rf"{path}: sha256 [0-9a-f]{{64}} differs from the pinned"):
        check_split("hard")
    assert check_split("easy").num_episodes == 100
    pin_splits()  # pinning the new file makes it the leaderboard's split
    assert check_split("hard").sha256 == file_sha256(path)
    (root / "eval" / "splits.json").unlink()
    with pytest.raises(SplitHashError, match="--pin-splits"):
        check_split("easy")


@pytest.mark.sim
def test_random_policy_tiny_run_writes_the_table_and_a_valid_json(root, tmp_path, capsys):
    out = tmp_path / "out"
    rc = main(["--policy", "random", "--episodes-limit", "2", "--seeds", "2", "--max-steps", "5", "--workers", "0",
               "--no-progress", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    doc = read_result(out / "results.json")  # validates the schema and re-derives the summary
    assert doc["policy"] == {"kind": "random", "checkpoint": None}
    assert doc["config"]["seeds"] == [0, 1] and doc["config"]["horizon"] == 5
    assert [(e["split"], e["episode_index"], e["seed"]) for e in doc["episodes"]] == [
        (s, k, seed) for s in ("easy", "hard") for seed in (0, 1) for k in (0, 1)]
    assert all(e["steps"] == 5 and not e["success"] for e in doc["episodes"])
    assert {e["difficulty"] for e in doc["episodes"] if e["split"] == "hard"} == {"hard"}
    assert doc["splits"]["easy"]["sha256"] == file_sha256(root / "episodes" / "easy.json.gz")
    assert doc["splits"]["hard"] | {"evaluated": 2} == doc["splits"]["hard"] and doc["splits"]["hard"]["num_hard"] == 200
    assert doc["summary"]["all"]["episodes"] == 4 and doc["summary"]["all"]["success"]["mean"] == 0.0
    assert doc["run"]["standard"] is False and "horizon 5 steps (standard: 1500)" in doc["run"]["reduced"]
    assert len(doc["code"]["git_commit"] or "") == 40
    md = (out / "results.md").read_text()
    assert "| random | 0.0 ± 0.0 | 0.0 ± 0.0 | 0.0 ± 0.0 |" in md and "**Reduced run**" in md
    # Same seeds, same numbers: the random policy and the physics are seeded per episode.
    again = tmp_path / "again"
    assert main(["--policy", "random", "--splits", "hard", "--episodes-limit", "2", "--seeds", "2", "--max-steps",
                 "5", "--workers", "0", "--no-progress", "--out", str(again)]) == 0
    hard = [e for e in doc["episodes"] if e["split"] == "hard"]
    assert [e["episode_return"] for e in read_result(again / "results.json")["episodes"]] == [
        e["episode_return"] for e in hard]


def test_a_stopped_evaluation_resumes_with_the_episodes_it_finished(root, tmp_path, monkeypatch):
    from hpd_rearrange.eval import evaluation

    args = ["--policy", "random", "--episodes-limit", "2", "--seeds", "1", "--max-steps", "5", "--workers", "0",
            "--no-progress"]
    whole = tmp_path / "whole"
    assert main([*args, "--out", str(whole)]) == 0
    real, ran = evaluation.run_jobs, []

    def stopped_after_two(settings, jobs, workers, progress=None):
        def each(rec):
            progress(rec)
            ran.append(rec)
            if len(ran) == 2:
                raise KeyboardInterrupt  # as Ctrl-C after the second episode

        return real(settings, jobs, workers, each)

    out = tmp_path / "out"
    monkeypatch.setattr(evaluation, "run_jobs", stopped_after_two)
    assert main([*args, "--out", str(out)]) == 130
    partial = out / evaluation.PARTIAL
    assert len(partial.read_text().splitlines()) == 1 + 2 and not (out / "results.json").exists()
    asked = []
    monkeypatch.setattr(evaluation, "run_jobs", lambda s, jobs, w, p=None: asked.append(list(jobs)) or real(s, jobs, w, p))
    assert main([*args, "--out", str(out)]) == 0
    assert len(asked[0]) == 2 and not partial.exists()  # only the two episodes the stopped run had not finished
    key = [(e["split"], e["episode_index"], e["episode_return"]) for e in read_result(whole / "results.json")["episodes"]]
    assert [(e["split"], e["episode_index"], e["episode_return"]) for e in read_result(out / "results.json")["episodes"]] == key
    # records made with other settings are not reused
    partial.write_text(json.dumps({"settings_digest": "another"}) + "\n" + "{}\n")
    asked.clear()
    assert main([*args, "--out", str(out)]) == 0 and len(asked[0]) == 4


@pytest.mark.sim
def test_subskill_evaluation_scores_the_oracle_on_pick_start_states(root, tmp_path, capsys):
    out = tmp_path / "pick"
    rc = main(["--policy", "oracle", "--task", "pick", "--splits", "easy", "--episodes-limit", "2", "--seeds", "1",
               "--workers", "0", "--no-progress", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    doc = read_result(out / "results.json")
    assert doc["name"] == "oracle-pick" and doc["config"]["task"] == "pick" and doc["config"]["horizon"] == 300
    assert all(e["steps"] <= 300 for e in doc["episodes"])
    assert doc["summary"]["all"]["success"]["mean"] > 0  # the expert picks from the pick skill's start states
    assert "horizon" not in " ".join(doc["run"]["reduced"])  # 300 is the pick skill's standard budget
    assert "sub-skill `pick`" in (out / "results.md").read_text()
    with pytest.raises(SystemExit) as exit_info:
        main(["--policy", "random", "--task", "fly", "--no-progress"])
    assert exit_info.value.code == 2


@pytest.mark.sim
def test_oracle_runs_through_its_reset_act_interface(root, tmp_path, capsys):
    pytest.importorskip("hpd_rearrange.oracle.expert")
    out = tmp_path / "out"
    assert main(["--policy", "oracle", "--splits", "hard", *TINY_RUN, "--out", str(out)]) == 0, capsys.readouterr().err
    doc = read_result(out / "results.json")
    assert doc["policy"]["kind"] == "oracle" and doc["policy"]["source_sha256"] == oracle_source_sha256()
    (ep,) = doc["episodes"]
    assert ep["split"] == "hard" and ep["steps"] == 4 and "failure" in ep


def test_the_oracle_source_digest_covers_the_expert_files_only(tmp_path, monkeypatch):
    import hpd_rearrange.oracle as oracle_pkg
    from hpd_rearrange.oracle.certify import expert_digest

    names = {p.name for p in oracle_pkg.EXPERT_SOURCES}
    assert {"expert.py", "arm_plan.py", "arm_ik.py", "fetch_model.py"} <= names and "demos.py" not in names
    copies = []
    for src in oracle_pkg.EXPERT_SOURCES:
        dst = tmp_path / src.name
        dst.write_bytes(src.read_bytes())
        copies.append(dst)
    monkeypatch.setattr(oracle_pkg, "EXPERT_SOURCES", tuple(copies))
    monkeypatch.setattr("hpd_rearrange.oracle.certify.EXPERT_SOURCES", tuple(copies))
    before = (oracle_source_sha256(), expert_digest())
    copies[0].write_text(copies[0].read_text() + "\n# an edit of the expert\n")
    after = (oracle_source_sha256(), expert_digest())
    assert before[0] != after[0] and before[1] != after[1]


@pytest.mark.sim
@pytest.mark.slow
def test_two_workers_give_the_in_process_results(root, tmp_path):
    from hpd_rearrange.eval.policies import PolicySpec
    from hpd_rearrange.eval.runner import Job, RunSettings, run_jobs

    settings = RunSettings(PolicySpec("random"), horizon=4)
    jobs = [Job("hard", 1, 0), Job("easy", 1, 3)]
    seen = []
    par = run_jobs(settings, jobs, workers=2, progress=seen.append)
    seq = run_jobs(settings, jobs, workers=0)
    assert [(r.split, r.episode_index, r.seed) for r in par] == [(j.split, j.episode_index, j.seed) for j in jobs]
    assert [r.episode_return for r in par] == [r.episode_return for r in seq]
    assert len(seen) == 2


@pytest.mark.sim
def test_trained_checkpoint_runs_on_the_main_task(root, tmp_path, capsys):
    run = tmp_path / "toy_run"
    with one_thread():
        train(load_config(TrainConfig, None, [*TINY, f"log.run_dir={run}"]))
    ckpt = run / "checkpoints" / "last.pt"
    out = tmp_path / "out"
    rc = main(["--checkpoint", str(ckpt), "--splits", "easy", *TINY_RUN, "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    doc = read_result(out / "results.json")
    assert doc["name"] == "toy_run"  # the run folder names the row
    ck = doc["policy"]["checkpoint"]
    assert doc["policy"]["kind"] == "checkpoint" and ck["sha256"] == file_sha256(ckpt) and ck["algo"] == "ppo"
    assert ck["step"] == load_checkpoint(ckpt)["step"] and ck["config"]["policy"]["hidden_size"] == 16
    assert doc["config"]["splits"] == ["easy"] and len(doc["episodes"]) == 1 and doc["episodes"][0]["steps"] == 4


def _assert_nothing_written(out: Path):
    assert not out.exists() or not any(out.rglob("*"))


@pytest.mark.sim
def test_bad_input_is_a_clear_error_and_writes_nothing(root, tmp_path, capsys):
    out = tmp_path / "out"
    # a missing checkpoint
    assert main(["--checkpoint", str(tmp_path / "missing.pt"), *TINY_RUN, "--out", str(out)]) == 2
    assert f"{tmp_path / 'missing.pt'}: checkpoint not found" in capsys.readouterr().err
    # a corrupt one
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    assert main(["--checkpoint", str(bad), *TINY_RUN, "--out", str(out)]) == 2
    assert f"{bad}: not a readable checkpoint" in capsys.readouterr().err
    # an observation spec that differs from the env's: a depth checkpoint whose cameras are 16 px,
    # claimed to have been trained in state mode
    run = tmp_path / "toy_depth"
    with one_thread():
        train(load_config(TrainConfig, None, [*TINY, f"log.run_dir={run}", "env.obs_mode=depth", "env.camera_size=16"]))
    ck = load_checkpoint(run / "checkpoints" / "last.pt")
    ck["config"]["env"]["obs_mode"] = "state"
    lying = tmp_path / "lying.pt"
    save_checkpoint(lying, {k: v for k, v in ck.items() if k not in ("format", "version")})
    assert main(["--checkpoint", str(lying), *TINY_RUN, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{lying}: the checkpoint's observation spec differs from the evaluation env's" in err
    assert "image_shape: checkpoint has [1, 16, 16], the env has []" in err
    # a split that fails its hash
    easy = root / "episodes" / "easy.json.gz"
    easy.write_bytes(gzip.compress(gzip.decompress(easy.read_bytes()), compresslevel=1))
    assert main(["--policy", "random", *TINY_RUN, "--out", str(out)]) == 2
    assert f"{easy}: sha256" in capsys.readouterr().err
    # a split whose scene does not match its hash (SpecError from the episode loader)
    data = json.loads(gzip.decompress(easy.read_bytes()))
    data["episodes"][0]["scene_hash"] = "0" * 16
    easy.write_bytes(gzip.compress(json.dumps(data).encode()))
    pins = json.loads((root / "eval" / "splits.json").read_text())
    pins["splits"]["easy"]["sha256"] = file_sha256(easy)  # pinned, so the scene check is what fails
    (root / "eval" / "splits.json").write_text(json.dumps(pins))
    assert main(["--policy", "random", *TINY_RUN, "--out", str(out)]) == 2
    assert "field 'scene_hash'" in capsys.readouterr().err
    # options
    assert main(["--policy", "oracle", "--checkpoint", str(lying), "--out", str(out)]) == 2
    assert "--checkpoint is only for --policy checkpoint" in capsys.readouterr().err
    _assert_nothing_written(out)


@pytest.mark.sim
@pytest.mark.render
def test_video_records_head_arm_and_third_person_views(root, tmp_path, capsys):
    import imageio

    out = tmp_path / "out"
    rc = main(["--policy", "random", "--splits", "easy", *TINY_RUN, "--video", "1", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    doc = read_result(out / "results.json")
    assert doc["videos"] == [{"split": "easy", "episode_index": 0, "seed": 0, "path": "videos/easy_000_seed0.mp4",
                              "steps": 4, "success": False}]
    frames = imageio.mimread(out / "videos" / "easy_000_seed0.mp4")
    assert len(frames) == 5 and frames[0].shape == (256, 768, 3)  # three 256-px panels side by side
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # the temporary folder is gone
    assert "videos/easy_000_seed0.mp4" in (out / "results.md").read_text()


def test_leaderboard_table_from_stored_results_and_staleness(root, monkeypatch):
    (root / "eval" / "leaderboard.yaml").write_text(
        "rows:\n"
        "  - {id: oracle, name: Oracle, policy: oracle}\n"
        "  - {id: random, name: Random policy, policy: random, seeds: 1, note: one seed}\n"
        "  - {id: ssd, name: SSD (Easy), policy: checkpoint, checkpoint: runs/ssd/last.pt}\n")
    pins = read_pins()
    doc = make_doc(grid({("easy", 0): 1}, seeds=(0,)), seeds=(0,))
    for s in ("easy", "hard"):
        doc["splits"][s]["sha256"] = pins[s]["sha256"]
    write_result(root / "eval" / "results" / "random", doc)
    called = []

    def fake_evaluate_row(row, workers, progress=True):  # stands in for a full evaluation
        called.append(row.id)
        d = make_doc(policy={"kind": row.policy, "checkpoint": None, "source_sha256": oracle_source_sha256()})
        for s in ("easy", "hard"):
            d["splits"][s]["sha256"] = pins[s]["sha256"]
        write_result(leaderboard.result_path(row).parent, d)
        return d

    monkeypatch.setattr(leaderboard, "evaluate_row", fake_evaluate_row)
    table, status = leaderboard.regenerate(rerun="none")
    assert called == [] and status["random"] == "current" and status["oracle"] == "no result"
    md = table.read_text()
    assert "| Random policy | none | 0.3 | 1.0 | 0.0 | reduced (1 seed (standard: 3)): easy 100/100, hard 200/200 " in md
    assert "| Oracle | – | – | – | – | not evaluated yet (no result) |" in md
    assert "| SSD (Easy) + SPD (Hard) | 52 ± 1 | 76 ± 1 | 40 ± 2 |" in md  # the paper's rows, for reference
    # Re-running: the missing oracle row is evaluated, the current random row is not, the
    # checkpoint row is skipped (its file does not exist).
    table, status = leaderboard.regenerate(rerun="stale")
    assert called == ["oracle"] and status["oracle"] == "current"
    assert status["ssd"] == "checkpoint runs/ssd/last.pt not found"
    assert "| Oracle | privileged simulator state (scripted) | 52.0 ± 1.0 | 76.0 ± 1.0 | 40.0 ± 1.0 | standard: easy 100/100" in table.read_text()
    assert leaderboard.regenerate(rerun="stale")[1]["oracle"] == "current" and called == ["oracle"]
    # A result on other split files is stale.
    doc["splits"]["hard"]["sha256"] = "f" * 64
    write_result(root / "eval" / "results" / "random", doc)
    _, status = leaderboard.regenerate(rerun="none")
    assert status["random"].startswith("stale: split hard sha256 ffffffffffff")
    row = leaderboard.LeaderboardRow(id="random", name="R", policy="random", seeds=3)
    assert "seeds [0] (row: 3)" in leaderboard.stale_reasons(row, doc, pins)
    # The Observations column of checkpoint rows comes from the evaluated env's config.
    ck = {"policy": {"kind": "checkpoint"}, "config": {"obs_mode": "state", "camera_size": 128, "waypoint_obs": True}}
    assert leaderboard.observations(ck) == "state: privileged positions + path waypoint"
    ck["config"].update(obs_mode="depth", waypoint_obs=False)
    assert leaderboard.observations(ck).startswith("depth (head + arm, 128²)")
