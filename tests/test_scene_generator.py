"""The procedural apartment generator: determinism, layout rules, furniture, JSON round trip."""

from __future__ import annotations

import itertools
import json
import math

import pytest

from hpd_rearrange.scenes.furniture import DESIGNS, MAX_SURFACE_Z, MIN_SURFACE_Z
from hpd_rearrange.scenes.generator import generate_scene
from hpd_rearrange.scenes.occupancy import FETCH_BASE_RADIUS, OccupancyGrid
from hpd_rearrange.scenes.spec import ARTICULATED_KINDS, OPEN_KINDS, scene_from_dict

SAMPLE = [("train", i) for i in range(0, 48, 6)] + [("val", i) for i in range(12)]


@pytest.fixture(scope="module")
def scenes():
    return {(s, i): generate_scene(s, i) for s, i in SAMPLE}


def _overlap(a, b, gap=0.0):
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def test_same_arguments_give_identical_json():
    a, b = generate_scene("val", 4), generate_scene("val", 4)
    assert a.to_json() == b.to_json()
    assert generate_scene("val", 4, seed=1).to_json() != a.to_json()
    assert generate_scene("val", 5).to_json() != a.to_json()


def test_train_and_val_scenes_are_disjoint():
    train = {generate_scene("train", i).content_hash() for i in range(48)}
    val = [generate_scene("val", i) for i in range(12)]
    assert not train & {v.content_hash() for v in val}
    train_layouts = {json.dumps([r.rect for r in generate_scene("train", i).rooms]) for i in range(48)}
    assert not train_layouts & {json.dumps([r.rect for r in v.rooms]) for v in val}


def test_json_round_trip_is_exact(scenes):
    for spec in scenes.values():
        back = scene_from_dict(json.loads(spec.to_json()))
        assert back == spec
        assert back.content_hash() == spec.content_hash()


def test_rooms_doorways_and_walls(scenes):
    for spec in scenes.values():
        assert 2 <= len(spec.rooms) <= 4
        for room in spec.rooms:
            x0, y0, x1, y1 = room.rect
            assert min(x1 - x0, y1 - y0) >= 3.0 - 1e-9
        # A doorway per spanning-tree edge at least, each wide enough for Fetch (0.56 m).
        assert len(spec.doorways) >= len(spec.rooms) - 1
        for d in spec.doorways:
            assert d.width >= 1.0
            # No wall box covers the doorway centre.
            for w in spec.walls:
                inside = all(abs(d.center[k] - w.center[k]) < w.half_size[k] for k in range(2))
                assert not inside, (spec.scene_id, d.id, w.name)


def test_furniture_does_not_overlap_and_stays_in_its_room(scenes):
    for spec in scenes.values():
        rooms = {r.id: r for r in spec.rooms}
        for rec in spec.receptacles:
            fp = rec.footprint_aabb()
            x0, y0, x1, y1 = rooms[rec.room].rect
            assert fp[0] >= x0 and fp[1] >= y0 and fp[2] <= x1 and fp[3] <= y1, (spec.scene_id, rec.id)
        for a, b in itertools.combinations(spec.receptacles, 2):
            assert not _overlap(a.footprint_aabb(), b.footprint_aabb()), (spec.scene_id, a.id, b.id)
            # Neither piece stands in the free zone the other needs in front of it.
            for acc in a.access_rects():
                assert not _overlap(acc, b.footprint_aabb()), (spec.scene_id, a.id, b.id)


def test_every_receptacle_can_be_reached_by_the_base(scenes):
    for spec in scenes.values():
        grid = OccupancyGrid(spec)
        labels = None
        for rec in spec.receptacles:
            lab = set()
            for rect in rec.access_rects():
                lab |= {int(grid.labels[i, j]) for i, j in grid.free_cells_in(rect)}
            lab.discard(0)
            assert lab, (spec.scene_id, rec.id)
            labels = lab if labels is None else labels & lab
        assert labels, spec.scene_id


def test_scene_has_open_and_closed_receptacles(scenes):
    for spec in scenes.values():
        kinds = [r.kind for r in spec.receptacles]
        assert "fridge" in kinds and "drawer_cabinet" in kinds
        assert sum(k in OPEN_KINDS for k in kinds) >= 3
        assert any(s.enclosed for r in spec.receptacles for s in r.surfaces)


def test_articulations_have_limits_damping_friction_and_handles(scenes):
    seen = set()
    for spec in scenes.values():
        for rec in spec.receptacles:
            if rec.kind not in ARTICULATED_KINDS:
                assert not rec.links
                continue
            seen.add(rec.kind)
            assert rec.links
            for lk in rec.links:
                lo, hi = lk.joint.limits
                assert lo == 0.0 and hi > 0.2
                assert lk.joint.damping > 0 and lk.joint.friction > 0
                assert lk.handle in lk.parts
                expected = "revolute" if rec.kind == "fridge" else "prismatic"
                assert lk.joint.type == expected
                assert math.isclose(sum(a * a for a in lk.joint.axis), 1.0)
            # Every enclosed surface of a drawer rides on its drawer link.
            for s in rec.surfaces:
                if s.enclosed and rec.kind == "drawer_cabinet":
                    assert s.link in {lk.name for lk in rec.links}
    assert seen == set(ARTICULATED_KINDS)


def test_surfaces_are_at_reachable_heights():
    import numpy as np

    for kind, design in DESIGNS.items():
        for seed in range(20):
            rec = design(np.random.default_rng(seed))
            for s in rec.surfaces:
                # Drawer interiors may sit a little lower: the drawer comes out toward the robot.
                low = MIN_SURFACE_Z - (0.1 if s.link else 0.0)
                assert low <= s.center[2] <= MAX_SURFACE_Z, (kind, s.id, s.center)
                assert s.clearance > 0.1


def test_occupancy_path_avoids_obstacles(scenes):
    spec = scenes[("val", 3)]
    grid = OccupancyGrid(spec)
    free = [grid.center(i, j) for i, j in zip(*grid.free.nonzero(), strict=True)]
    a, b = free[0], free[-1]
    path = grid.path(a, b)
    assert path is not None and len(path) > 2
    for x, y in path:
        assert grid.is_free(x, y)
        # The base disc around every waypoint is clear of every wall and footprint.
        assert grid.clearance[grid.cell(x, y)] > FETCH_BASE_RADIUS
    assert grid.path(a, (spec.receptacles[0].pose[0], spec.receptacles[0].pose[1])) is None


def test_bad_split_and_index():
    with pytest.raises(ValueError, match="split"):
        generate_scene("test", 0)
    with pytest.raises(ValueError, match="index"):
        generate_scene("val", -1)
