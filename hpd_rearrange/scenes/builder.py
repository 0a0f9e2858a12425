"""SceneSpec → SAPIEN bodies. Works with a raw `sapien.Scene` and with ManiSkill's `ManiSkillScene`.

The builder interprets the spec and nothing more: every box it creates is listed in the spec.
Walls and open furniture become one static actor each, drawer cabinets and fridges become
fixed-root articulations (body + drawers/door with limited, damped, frictional joints), and
objects become dynamic actors. All geometry is boxes, cylinders and spheres, which SAPIEN renders
with a handful of triangles each (rendering cost grows with triangle count; see DESIGN.md).
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass, field

import numpy as np
import sapien

from .objects import ObjectKind, Primitive
from .spec import Box, Link, Receptacle, SceneSpec, local_rect_aabb

FURNITURE_FRICTION = (0.6, 0.5)  # static, dynamic
OBJECT_FRICTION = (0.9, 0.8)
# PhysX has no rolling resistance: a sphere nudged in a drawer rolls between its walls for many
# seconds. Angular damping (1/s) stands in for it: a ball rolling at 0.5 m/s slows to a third of
# that in 2 s and stops within 0.9 m (tests/test_builder.py), as real fruit and balls do.
OBJECT_ANGULAR_DAMPING = 2.0
FLOOR_COLOR = (0.62, 0.58, 0.52)


def yaw_quat(yaw: float) -> list[float]:
    """Quaternion (w, x, y, z) of a rotation about world z."""
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def quat_mul(a, b) -> list[float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return [
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ]


def quat_from_x_to(axis) -> list[float]:
    """Shortest rotation taking +x onto `axis` (SAPIEN joints act along their frame's +x)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    x = np.array([1.0, 0.0, 0.0])
    d = float(x @ a)
    if d > 1 - 1e-9:
        return [1.0, 0.0, 0.0, 0.0]
    if d < -1 + 1e-9:
        return [0.0, 0.0, 0.0, 1.0]  # 180° about z
    c = np.cross(x, a)
    q = np.array([1.0 + d, *c])
    return list(q / np.linalg.norm(q))


def _material(scene, friction):
    return sapien.physx.PhysxMaterial(static_friction=friction[0], dynamic_friction=friction[1], restitution=0.0)


def _render_material(color):
    return sapien.render.RenderMaterial(base_color=[*color, 1.0], roughness=0.8)


def add_box(builder, box: Box, material, offset: sapien.Pose | None = None, visual=True, collision=True) -> None:
    pose = sapien.Pose(list(box.center))
    if offset is not None:
        pose = offset * pose
    if collision:
        builder.add_box_collision(pose, half_size=list(box.half_size), material=material)
    if visual:
        builder.add_box_visual(pose, half_size=list(box.half_size), material=_render_material(box.color))


def add_primitive(builder, p: Primitive, material, color, visual: bool = True) -> None:
    q = quat_mul(yaw_quat(p.yaw), [math.cos(p.tilt / 2), 0.0, math.sin(p.tilt / 2), 0.0])
    pose = sapien.Pose(list(p.center), q)
    rmat = _render_material(color) if visual else None
    if p.shape == "box":
        builder.add_box_collision(pose, half_size=list(p.size), material=material)
        if visual:
            builder.add_box_visual(pose, half_size=list(p.size), material=rmat)
    elif p.shape == "cylinder":
        # SAPIEN cylinders run along their local x; ours run along z.
        pose = pose * sapien.Pose(q=[math.cos(-math.pi / 4), 0.0, math.sin(-math.pi / 4), 0.0])
        builder.add_cylinder_collision(pose, radius=p.size[0], half_length=p.size[2], material=material)
        if visual:
            builder.add_cylinder_visual(pose, radius=p.size[0], half_length=p.size[2], material=rmat)
    elif p.shape == "sphere":
        builder.add_sphere_collision(pose, radius=p.size[0], material=material)
        if visual:
            builder.add_sphere_visual(pose, radius=p.size[0], material=rmat)
    else:
        raise ValueError(f"unknown primitive shape {p.shape!r}")


def receptacle_pose(rec: Receptacle) -> sapien.Pose:
    x, y, yaw = rec.pose
    return sapien.Pose([x, y, 0.0], yaw_quat(yaw))


def joint_frame(link: Link) -> sapien.Pose:
    """Pose of the joint frame (at q = 0) in the receptacle frame; its +x is the joint axis."""
    return sapien.Pose(list(link.joint.origin), quat_from_x_to(link.joint.axis))


def link_motion(link: Link, q: float) -> sapien.Pose:
    """Rigid motion (receptacle frame) taking a link's parts from q = 0 to joint position q."""
    frame = joint_frame(link)
    if link.joint.type == "prismatic":
        motion = sapien.Pose([q, 0.0, 0.0])
    else:  # revolute, about the joint frame's +x
        motion = sapien.Pose(q=[math.cos(q / 2), math.sin(q / 2), 0.0, 0.0])
    return frame * motion * frame.inv()


def link_open_aabb(rec: Receptacle, link_name: str, q: float):
    """World AABB (x0, y0, x1, y1) of a link's parts with its joint at q (an opened drawer or door
    as an obstacle for the base)."""
    link = rec.link(link_name)
    move = link_motion(link, q)
    xs, ys = [], []
    for part in link.parts:
        for sx in (-1, 1):
            for sy in (-1, 1):
                corner = [part.center[0] + sx * part.half_size[0], part.center[1] + sy * part.half_size[1], part.center[2]]
                p = (move * sapien.Pose(corner)).p
                xs.append(p[0])
                ys.append(p[1])
    return local_rect_aabb(rec.pose, (min(xs), min(ys), max(xs), max(ys)))


def _build_articulation(art_builder, name: str):
    """ManiSkill's builder takes a name; SAPIEN's has none, so name the result afterwards."""
    if "name" in inspect.signature(art_builder.build).parameters:
        art = art_builder.build(name=name, fix_root_link=True)
    else:
        art = art_builder.build(fix_root_link=True)
        art.name = name
    # Child links are created at the origin; setting q = 0 moves them onto their joints now
    # rather than at the first physics step (which a renderer or contact query may precede).
    art.set_qpos(art.get_qpos() * 0)
    return art


@dataclass
class BuiltScene:
    spec: SceneSpec
    static: dict = field(default_factory=dict)  # name → actor (walls, floor, open receptacles)
    articulations: dict = field(default_factory=dict)  # receptacle id → articulation
    objects: dict = field(default_factory=dict)  # object name → actor


def _restrict(builder, scene_idxs):
    """ManiSkill builders can target a subset of parallel sub-scenes (GPU simulation)."""
    if scene_idxs is not None:
        builder.set_scene_idxs(scene_idxs)
    return builder


def build_receptacle(scene, rec: Receptacle, name_prefix: str = "", visual: bool = True, scene_idxs=None):
    """Build one receptacle: a static actor (open kinds) or a fixed-root articulation."""
    mat = _material(scene, FURNITURE_FRICTION)
    if not rec.articulated:
        b = _restrict(scene.create_actor_builder(), scene_idxs)
        for part in rec.parts:
            add_box(b, part, mat, visual=visual)
        b.set_initial_pose(receptacle_pose(rec))
        return b.build_static(name_prefix + rec.id)
    ab = _restrict(scene.create_articulation_builder(), scene_idxs)
    root = ab.create_link_builder()
    root.set_name(f"{rec.id}_body")
    for part in rec.parts:
        add_box(root, part, mat, visual=visual)
    for lk in rec.links:
        child = ab.create_link_builder(root)
        child.set_name(f"{rec.id}_{lk.name}")
        child.set_joint_name(f"{rec.id}_{lk.name}_joint")
        frame = joint_frame(lk)
        inv = frame.inv()
        for part in lk.parts:
            add_box(child, part, mat, offset=inv, visual=visual)
        child.set_joint_properties(
            lk.joint.type, limits=[list(lk.joint.limits)], pose_in_parent=frame, pose_in_child=sapien.Pose(),
            friction=lk.joint.friction, damping=lk.joint.damping,
        )
    ab.set_initial_pose(receptacle_pose(rec))
    return _build_articulation(ab, name_prefix + rec.id)


def build_object(scene, kind: ObjectKind, name: str, pose: sapien.Pose, body_type: str = "dynamic",
                 visual: bool = True, scene_idxs=None):
    b = _restrict(scene.create_actor_builder(), scene_idxs)
    mat = _material(scene, OBJECT_FRICTION)
    for p in kind.parts:
        add_primitive(b, p, mat, kind.color, visual=visual)
    # Mass from the catalogue; PhysX derives the inertia from the shapes, which we rescale to it.
    b.set_initial_pose(pose)
    actor = getattr(b, f"build_{body_type}" if body_type != "dynamic" else "build")(name)
    _set_mass(actor, kind.mass)
    _set_angular_damping(actor, OBJECT_ANGULAR_DAMPING)
    return actor


def _dynamic_bodies(actor):
    comps = getattr(actor, "_bodies", None)  # ManiSkill Actor: one physx body per sub-scene
    if comps is None:
        comps = [actor.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)]
    return [c for c in comps if c is not None and not getattr(c, "kinematic", False)]


def _set_angular_damping(actor, damping: float) -> None:
    for c in _dynamic_bodies(actor):
        c.angular_damping = damping


def _set_mass(actor, mass: float) -> None:
    for c in _dynamic_bodies(actor):
        scale = mass / c.mass
        c.mass = mass
        c.inertia = list(np.asarray(c.inertia) * scale)


def build_structure(scene, spec: SceneSpec, name_prefix: str = "", floor: bool = True, receptacles=None,
                    visual: bool = True, scene_idxs=None) -> BuiltScene:
    """Walls, floor and receptacles (all, or only the ids in `receptacles`).

    `visual=False` builds collision shapes only, for scenes without a render system.
    """
    built = BuiltScene(spec)
    mat = _material(scene, FURNITURE_FRICTION)
    if floor:
        x0, y0, x1, y1 = spec.bounds
        b = _restrict(scene.create_actor_builder(), scene_idxs)
        fl = Box("floor", ((x0 + x1) / 2, (y0 + y1) / 2, -0.05), ((x1 - x0) / 2, (y1 - y0) / 2, 0.05), FLOOR_COLOR)
        add_box(b, fl, mat, visual=visual)
        b.set_initial_pose(sapien.Pose())
        built.static["floor"] = b.build_static(name_prefix + "floor")
    if spec.walls:
        b = _restrict(scene.create_actor_builder(), scene_idxs)
        for w in spec.walls:
            add_box(b, w, mat, visual=visual)
        b.set_initial_pose(sapien.Pose())
        built.static["walls"] = b.build_static(name_prefix + "walls")
    for rec in spec.receptacles:
        if receptacles is not None and rec.id not in receptacles:
            continue
        handle = build_receptacle(scene, rec, name_prefix, visual=visual, scene_idxs=scene_idxs)
        (built.articulations if rec.articulated else built.static)[rec.id] = handle
    return built
