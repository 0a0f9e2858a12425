"""Rendered pictures of a scene (raw SAPIEN, no ManiSkill env): an overview and a robot's-eye view.

Used by `python -m hpd_rearrange.scenes show` to look at what the generator made. An episode, if
given, adds its objects (target, distractors), a translucent goal marker and the Fetch robot at
its start pose, with every articulated receptacle closed as the episode starts.
"""

from __future__ import annotations

import math

import numpy as np
import sapien

from ..fetch_model import fetch_urdf_path
from .builder import build_object, build_structure, yaw_quat
from .objects import OBJECT_KINDS
from .spec import SceneSpec


def look_at(eye, target) -> sapien.Pose:
    """Camera pose at `eye` looking at `target` (SAPIEN cameras look along their +x, z up)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    fwd = target - eye
    fwd /= np.linalg.norm(fwd)
    left = np.cross([0.0, 0.0, 1.0], fwd)
    if np.linalg.norm(left) < 1e-6:
        left = np.array([0.0, 1.0, 0.0])
    left /= np.linalg.norm(left)
    up = np.cross(fwd, left)
    m = np.eye(4)
    m[:3, :3] = np.stack([fwd, left, up], axis=1)
    m[:3, 3] = eye
    return sapien.Pose(m)


# Fetch's rest configuration after the three virtual base joints (ManiSkill's "rest" keyframe).
FETCH_REST_QPOS = [0.386, 0, -0.370, 0.562, -1.032, 0.695, 0.955, -0.1, 2.077, 0, 0.015, 0.015]


def build_view_scene(spec: SceneSpec, episode=None) -> sapien.Scene:
    scene = sapien.Scene()
    build_structure(scene, spec)
    scene.set_ambient_light([0.45, 0.45, 0.45])
    scene.add_directional_light([0.4, 0.6, -1.0], [0.75, 0.75, 0.72], shadow=False)
    scene.add_point_light([(spec.bounds[0] + spec.bounds[2]) / 2, (spec.bounds[1] + spec.bounds[3]) / 2, 2.3],
                          [1.5, 1.5, 1.4])
    if episode is not None:
        for obj in episode.objects:
            p = obj.pose
            build_object(scene, OBJECT_KINDS[obj.kind], obj.name, sapien.Pose(list(p[:3]), list(p[3:])), body_type="kinematic")
        b = scene.create_actor_builder()
        b.add_sphere_visual(radius=0.06, material=sapien.render.RenderMaterial(base_color=[0.1, 0.9, 0.2, 0.55]))
        b.set_initial_pose(sapien.Pose(list(episode.goal.position)))
        b.build_kinematic("goal_marker")
        loader = scene.create_urdf_loader()
        loader.fix_root_link = True
        robot = loader.load(str(fetch_urdf_path()))
        x, y, yaw = episode.robot_start
        qpos = robot.get_qpos()
        qpos[:3] = [x, y, yaw]
        qpos[3:] = FETCH_REST_QPOS[: len(qpos) - 3]
        robot.set_qpos(qpos)
    return scene


def _snap(scene, pose: sapien.Pose, width: int, height: int, fov_deg: float) -> np.ndarray:
    cam = scene.add_camera("view", width, height, math.radians(fov_deg), 0.05, 60.0)
    cam.entity.set_pose(pose)
    scene.update_render()
    cam.take_picture()
    rgb = cam.get_picture("Color")[..., :3]
    scene.remove_entity(cam.entity)
    return (np.clip(rgb, 0, 1) * 255).astype(np.uint8)


def render_overview(scene, spec: SceneSpec, width=1024, height=768) -> np.ndarray:
    x0, y0, x1, y1 = spec.bounds
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    span = max(x1 - x0, (y1 - y0) * width / height)
    eye = (cx, cy - 0.22 * span, 0.95 * span + 2.0)
    return _snap(scene, look_at(eye, (cx, cy, 0.0)), width, height, 58)


def render_robot_view(scene, episode, width=640, height=480) -> np.ndarray:
    """From the robot's head (just in front of it, at 1.3 m) toward the target object."""
    x, y, _ = episode.robot_start
    tx, ty, tz = episode.target.pose[:3]
    d = math.hypot(tx - x, ty - y)
    ux, uy = ((tx - x) / d, (ty - y) / d) if d > 1e-6 else (1.0, 0.0)
    eye = (x + 0.3 * ux, y + 0.3 * uy, 1.3)
    return _snap(scene, look_at(eye, (tx, ty, tz)), width, height, 70)


__all__ = ["build_view_scene", "render_overview", "render_robot_view", "look_at", "yaw_quat"]
