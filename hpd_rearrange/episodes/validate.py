"""Physics validation of episodes, in a bare SAPIEN physics scene (no renderer, no robot).

A proposed episode is kept only when, with the receptacles that carry its objects built from the
SceneSpec and every object spawned at its stored pose:
  * nothing interpenetrates at spawn (no contact deeper than `max_penetration`), and
  * every object settles: it moves less than `max_settle_motion` over `settle_seconds`,
  * in a hard episode the container is closed at spawn and stays closed.
The robot start is checked geometrically by the generator (its base disc is free on the
occupancy grid, with a path to both receptacles), since the robot stands on the bare floor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien

from ..scenes.builder import build_object, build_structure
from ..scenes.objects import OBJECT_KINDS
from ..scenes.spec import SceneSpec
from .schema import EpisodeSpec


@dataclass(frozen=True)
class ValidationConfig:
    timestep: float = 1 / 200
    settle_seconds: float = 1.0
    max_settle_motion: float = 0.02  # metres
    max_penetration: float = 0.005  # metres
    max_container_drift: float = 0.01  # metres (drawer) or radians (door)


class SimValidator:
    def __init__(self, cfg: ValidationConfig | None = None):
        self.cfg = cfg or ValidationConfig()

    def _new_scene(self) -> sapien.Scene:
        scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
        scene.set_timestep(self.cfg.timestep)
        return scene

    def check(self, spec: SceneSpec, ep: EpisodeSpec) -> str | None:
        """None if the episode is physically sound, else the rejection reason."""
        scene = self._new_scene()
        holders = {o.receptacle for o in ep.objects}
        built = build_structure(scene, spec, floor=True, receptacles=holders, visual=False)
        actors = []
        for obj in ep.objects:
            p = obj.pose
            actors.append(build_object(scene, OBJECT_KINDS[obj.kind], obj.name, sapien.Pose(list(p[:3]), list(p[3:])),
                                       visual=False))
        start = np.array([a.pose.p for a in actors])
        joint_idx = None
        if ep.container is not None:
            art = built.articulations[ep.container.receptacle]
            names = [j.name for j in art.get_active_joints()]
            joint_idx = names.index(ep.container.joint)
            if abs(float(art.get_qpos()[joint_idx])) > 1e-6:
                return "container_open"
        scene.step()
        object_bodies = {a.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent) for a in actors}
        for contact in scene.get_contacts():
            if not (set(contact.bodies) & object_bodies):
                continue
            if any(pt.separation < -self.cfg.max_penetration for pt in contact.points):
                return "penetration"
        for _ in range(int(round(self.cfg.settle_seconds / self.cfg.timestep)) - 1):
            scene.step()
        end = np.array([a.pose.p for a in actors])
        if np.any(np.linalg.norm(end - start, axis=1) > self.cfg.max_settle_motion):
            return "unsettled"
        if joint_idx is not None:
            q = float(built.articulations[ep.container.receptacle].get_qpos()[joint_idx])
            if abs(q) > self.cfg.max_container_drift:
                return "container_drift"
        return None
