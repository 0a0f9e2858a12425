"""Episode splits: shipped files are exactly what the generator makes; semantics of easy / hard."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from hpd_rearrange.episodes import load_split
from hpd_rearrange.episodes.generator import (
    DEFAULT_EPISODE_COUNTS,
    EpisodeGenConfig,
    EpisodeSampler,
    generate_dataset,
    generate_episode,
)
from hpd_rearrange.episodes.schema import dataset_to_bytes
from hpd_rearrange.scenes.occupancy import OccupancyGrid
from hpd_rearrange.scenes.spec import canonical_json
from hpd_rearrange.scenes.store import SceneStore

pytestmark = pytest.mark.sim


@pytest.fixture(scope="module")
def store():
    return SceneStore()


@pytest.fixture(scope="module")
def splits(store):
    return {s: load_split(s, store) for s in ("train", "easy", "hard")}


def test_shipped_split_sizes(splits):
    assert len(splits["easy"].episodes) == DEFAULT_EPISODE_COUNTS["easy"] == 100
    assert len(splits["hard"].episodes) == DEFAULT_EPISODE_COUNTS["hard"] == 200
    assert len(splits["train"].episodes) == DEFAULT_EPISODE_COUNTS["train"] == 11_791
    for ds in splits.values():
        assert ds.generator["validated"] is True


def test_regenerated_sample_is_byte_identical(splits, store):
    from hpd_rearrange.episodes.validate import SimValidator

    validator = SimValidator()
    for split, indices in (("easy", range(0, 100, 9)), ("hard", range(0, 200, 17)), ("train", range(0, 11_791, 997))):
        sampler = EpisodeSampler(split, 0, store, EpisodeGenConfig())
        shipped = splits[split].episodes
        for i in indices:
            ep = generate_episode(sampler, i, validator)
            assert canonical_json(_asdict(ep)) == canonical_json(_asdict(shipped[i])), (split, i)


def test_whole_easy_file_regenerates_byte_identically(store, tmp_path):
    from hpd_rearrange.episodes.store import split_path
    from hpd_rearrange.episodes.validate import SimValidator

    ds = generate_dataset("easy", 100, 0, store, validator=SimValidator(), progress=False)
    assert dataset_to_bytes(ds) == split_path("easy").read_bytes()


def _asdict(ep):
    from dataclasses import asdict

    return asdict(ep)


def test_train_holds_both_difficulties_on_training_scenes(splits):
    train = splits["train"]
    hard = train.select("hard")
    easy = train.select("easy")
    assert 0.4 < len(hard) / len(train.episodes) < 0.6 and len(easy) + len(hard) == len(train.episodes)
    assert all(e.scene_id.startswith("train_") for e in train.episodes)
    assert all(e.scene_id.startswith("val_") for s in ("easy", "hard") for e in splits[s].episodes)


def test_easy_and_hard_semantics(splits, store):
    for name in ("easy", "hard"):
        for ep in splits[name].episodes:
            spec = store.get(ep.scene_id, ep.scene_hash)
            start_rec = spec.receptacle(ep.target.receptacle)
            start_surface = start_rec.surface(ep.target.surface)
            goal_rec = spec.receptacle(ep.goal.receptacle)
            assert ep.difficulty == name
            assert not goal_rec.surface(ep.goal.surface).enclosed
            if name == "easy":
                assert not start_surface.enclosed and ep.container is None
            else:
                assert start_surface.enclosed and start_rec.articulated
                assert ep.container.receptacle == start_rec.id
                link = start_rec.link(ep.container.link)
                assert ep.container.joint == f"{start_rec.id}_{link.name}_joint"
            assert math.dist(ep.target.pose[:3], ep.goal.position) >= 1.0
            assert spec.room_of(*ep.goal.position[:2]) == ep.goal_room
            assert ep.cross_room == (ep.start_room != ep.goal_room)


def test_receptacle_and_object_variety(splits, store):
    for name in ("easy", "hard"):
        eps = splits[name].episodes
        kinds = {e.target.kind for e in eps}
        starts = {store.get(e.scene_id).receptacle(e.target.receptacle).kind for e in eps}
        assert len(kinds) >= 10
        assert len(starts) >= (4 if name == "easy" else 2)
        share = sum(e.cross_room for e in eps) / len(eps)
        assert 0.25 <= share <= 0.75
    containers = {e.container.kind for e in splits["hard"].episodes}
    assert containers == {"drawer_cabinet", "fridge"}


def test_robot_start_is_free_and_connected_to_both_receptacles(splits, store):
    sampler = EpisodeSampler("hard", 0, store, EpisodeGenConfig())
    for ep in splits["hard"].episodes[:60]:
        spec = store.get(ep.scene_id)
        grid = OccupancyGrid(spec)
        x, y, _ = ep.robot_start
        assert grid.is_free(x, y)
        assert grid.clearance[grid.cell(x, y)] >= EpisodeGenConfig().start_clearance - grid.resolution
        label = grid.component(x, y)
        from hpd_rearrange.episodes.generator import _Slot

        for rid, sid, pos in ((ep.target.receptacle, ep.target.surface, ep.target.pose),
                              (ep.goal.receptacle, ep.goal.surface, ep.goal.position)):
            rec = spec.receptacle(rid)
            cells = sampler.standing_cells(spec, _Slot(rec, rec.surface(sid)), pos)
            assert any(grid.labels[i, j] == label for i, j in cells), (ep.episode_id, rid)
            # And the A* planner finds the path the labels promise.
            i, j = next((i, j) for i, j in cells if grid.labels[i, j] == label)
            assert grid.path((x, y), grid.center(i, j)) is not None


def test_validator_rejects_floating_sunk_and_open(splits, store):
    from dataclasses import replace

    from hpd_rearrange.episodes.validate import SimValidator

    v = SimValidator()
    ep = splits["hard"].episodes[0]
    spec = store.get(ep.scene_id)
    assert v.check(spec, ep) is None
    p = ep.target.pose

    def moved(dz):
        return replace(ep, target=replace(ep.target, pose=(p[0], p[1], p[2] + dz, *p[3:])))

    assert v.check(spec, moved(0.08)) == "unsettled"
    assert v.check(spec, moved(-0.02)) == "penetration"
    e = splits["easy"].episodes[0]
    q = e.target.pose
    off = replace(e, target=replace(e.target, pose=(q[0] + 3.0, q[1] + 3.0, q[2], *q[3:])))
    assert v.check(store.get(e.scene_id), off) in {"unsettled", "penetration"}


def test_stats_cli_reports_counts():
    out = subprocess.run([sys.executable, "-m", "hpd_rearrange.episodes", "stats", "episodes/hard.json.gz"],
                         capture_output=True, text=True, check=True).stdout
    assert "200 hard episodes" in out
    assert "fridge" in out and "drawer_cabinet" in out and "cross-room share" in out


def test_generate_cli_resumes_from_chunks(tmp_path):
    out = tmp_path / "easy.json.gz"
    cmd = [sys.executable, "-m", "hpd_rearrange.episodes", "generate", "--split", "easy", "--num", "30",
           "--chunk", "10", "--out", str(out)]
    subprocess.run(cmd, capture_output=True, text=True, check=True)
    whole = out.read_bytes()
    # Simulate an interrupted run: two chunks on disk, no final file.
    out.unlink()
    parts = tmp_path / ".easy.json.gz.parts"
    parts.mkdir()
    from hpd_rearrange.episodes.__main__ import _chunk_job
    from hpd_rearrange.io_utils import atomic_write_bytes

    for start in (0, 10):
        _, blob, _ = _chunk_job(("easy", 0, start, 10, None, True))
        atomic_write_bytes(parts / f"chunk_{start:06d}_10.json.gz", blob)
    res = subprocess.run(cmd, capture_output=True, text=True, check=True)
    assert "resuming: 2 chunk(s)" in res.stdout
    assert out.read_bytes() == whole
    assert not parts.exists()
