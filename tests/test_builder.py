"""SceneSpec → SAPIEN: articulations behave (limits, stay where left), objects get catalogue masses."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sapien

from hpd_rearrange.scenes.builder import build_object, build_structure
from hpd_rearrange.scenes.objects import OBJECT_KINDS
from hpd_rearrange.scenes.store import SceneStore

pytestmark = pytest.mark.sim


def _physics_scene():
    scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
    scene.set_timestep(1 / 200)
    return scene


def _object_on_ground(name):
    """A physics scene with a ground plane and the catalogue object `name` resting on it."""
    kind = OBJECT_KINDS[name]
    scene = _physics_scene()
    b = scene.create_actor_builder()
    b.add_plane_collision(sapien.Pose(q=[0.7071068, 0, -0.7071068, 0]))
    b.build_static("ground")
    actor = build_object(scene, kind, name, sapien.Pose([0, 0, kind.half_height]), visual=False)
    return kind, scene, actor, actor.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)


def test_articulations_match_spec_and_stay_where_left():
    spec = SceneStore().get("val_0002")
    scene = _physics_scene()
    built = build_structure(scene, spec, visual=False)
    assert set(built.articulations) == {r.id for r in spec.receptacles if r.articulated}
    for rid, art in built.articulations.items():
        rec = spec.receptacle(rid)
        joints = art.get_active_joints()
        assert [j.name for j in joints] == [f"{rid}_{lk.name}_joint" for lk in rec.links]
        for j, lk in zip(joints, rec.links, strict=True):
            assert np.allclose(j.get_limits()[0], lk.joint.limits, atol=1e-5)
        # Open every joint half way, let physics run 1 s: friction and damping hold them there.
        half = np.array([lk.joint.limits[1] / 2 for lk in rec.links])
        art.set_qpos(half)
    for _ in range(200):
        scene.step()
    for rid, art in built.articulations.items():
        rec = spec.receptacle(rid)
        half = np.array([lk.joint.limits[1] / 2 for lk in rec.links])
        assert np.allclose(art.get_qpos(), half, atol=0.01), rid


def test_drawer_link_carries_its_surface():
    spec = SceneStore().get("val_0002")
    rec = next(r for r in spec.receptacles if r.kind == "drawer_cabinet")
    scene = _physics_scene()
    built = build_structure(scene, spec, visual=False, receptacles={rec.id})
    art = built.articulations[rec.id]
    surf = next(s for s in rec.surfaces if s.link)
    link = next(lk for lk in art.get_links() if lk.name == f"{rec.id}_{surf.link}")
    before = np.array(link.entity_pose.p)
    q = art.get_qpos()
    k = [lk.name for lk in rec.links].index(surf.link)
    q[k] = 0.2
    art.set_qpos(q)
    after = np.array(link.entity_pose.p)
    # The drawer slides 0.2 m along the receptacle's front (+x local) direction.
    yaw = rec.pose[2]
    assert np.allclose(after - before, [0.2 * math.cos(yaw), 0.2 * math.sin(yaw), 0.0], atol=1e-4)


@pytest.mark.parametrize("name", ["mug", "bowl", "tomato_soup_can", "cracker_box"])
def test_object_mass_and_rest_height(name):
    kind, scene, actor, body = _object_on_ground(name)
    assert body.mass == pytest.approx(kind.mass, rel=1e-5)
    for _ in range(200):
        scene.step()
    # Resting upright at its bounding-box centre height: the half extents are right.
    assert actor.pose.p[2] == pytest.approx(kind.half_height, abs=0.006)
    assert np.linalg.norm(actor.pose.p[:2]) < 0.01


@pytest.mark.parametrize("name", ["orange", "tennis_ball"])
def test_rolling_ball_comes_to_rest(name):
    """PhysX has no rolling resistance: undamped, a ball set rolling at 0.5 m/s still rolls at 0.5 m/s
    after 2 s, 1 m further. The objects' angular damping (2/s, of which a rolling ball feels 2/7)
    must have slowed it to under 0.2 m/s by then, and it stops within 0.9 m in all."""
    kind, scene, actor, body = _object_on_ground(name)
    r = kind.half_height
    body.set_linear_velocity([0.5, 0.0, 0.0])
    body.set_angular_velocity([0.0, 0.5 / r, 0.0])  # rolling without slipping
    for _ in range(400):
        scene.step()
    assert np.linalg.norm(body.get_linear_velocity()) < 0.2
    assert 0.3 < actor.pose.p[0] < 0.65
