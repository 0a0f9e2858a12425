"""The map-based system's left-right mirror symmetry, for data augmentation of off-policy training.

The system is symmetric about the base's x–z plane: Fetch's arm sits on the base's centre line
and its chain mirrors exactly (a joint about a link's x or z axis changes sign, one about y keeps
it; `tests/test_mapmm_symmetry.py` checks the forward kinematics and the collision spheres), and
the motion generator, the IK, the door, the rewards and the failure rules are all built from
geometry. So the mirror image of a transition, in the base frame, is a transition of the mirrored
floor plan with the same reward — a swing-sign −1 door is a +1 door seen in a mirror. Every
observation entry mirrors by a sign flip, except the local map, whose columns (the robot's left
to right) reverse:

- joints: −, +, −, +, −, +, − (shoulder pan, shoulder lift, upper-arm roll, elbow flex, forearm
  roll, wrist flex, wrist roll; their observation scaling is symmetric about 0 for the flipped ones);
- poses (x, y, z, qw, qx, qy, qz): y, qx and qz flip (R ↦ M·R·M with M = diag(1, −1, 1));
- velocity (linear, then angular): the linear y flips; the angular velocity is a pseudovector, so
  its x and z flip and its y keeps;
- action (forward velocity, yaw rate[, 7 arm joint velocities]): the yaw rate flips, the arm's
  velocities as the joints.

`mirror_episode` mirrors a floor plan (y ↦ canvas height − y), which the tests use to check that
stepping the mirrored episode with mirrored actions gives the mirrored observations and the same
rewards.
"""

from __future__ import annotations

from dataclasses import replace

import torch

from .spec import Box, Door, GoalPose, MapEpisode, Room

JOINT_SIGNS = (-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0)
POSE_SIGNS = (1.0, -1.0, 1.0, 1.0, -1.0, 1.0, -1.0)
VELOCITY_SIGNS = (1.0, -1.0, 1.0, -1.0, 1.0, -1.0)
MAP_KEY = "local_map"


def action_signs(action_dim: int) -> tuple[float, ...]:
    """Sign flips of the action: (forward, yaw rate) or, End-to-End, the arm's joint velocities after them."""
    if action_dim == 2:
        return (1.0, -1.0)
    if action_dim == 9:
        return (1.0, -1.0, *JOINT_SIGNS)
    raise ValueError(f"mirror: no symmetry for an action of {action_dim} dims (expected 2 or 9)")


def observation_signs(action_dim: int, num_tasks: int) -> dict[str, tuple[float, ...]]:
    """Per vector observation key, the sign each entry takes under the mirror (the map is flipped instead)."""
    return {"joints": JOINT_SIGNS, "prev_action": action_signs(action_dim), "ee_pose": POSE_SIGNS,
            "ee_velocity": VELOCITY_SIGNS, "desired_pose": POSE_SIGNS, "goal_pose": POSE_SIGNS,
            "task_id": (1.0,) * num_tasks}


def mirror_observation(obs: dict[str, torch.Tensor], action_dim: int, num_tasks: int) -> dict[str, torch.Tensor]:
    """The mirror image of a batch of observations (a new dict)."""
    signs = observation_signs(action_dim, num_tasks)
    unknown = set(obs) - set(signs) - {MAP_KEY}
    if unknown:
        raise ValueError(f"mirror: no symmetry known for observation keys {sorted(unknown)}")
    out = {k: v * torch.tensor(signs[k], dtype=v.dtype) for k, v in obs.items() if k != MAP_KEY}
    if MAP_KEY in obs:
        out[MAP_KEY] = obs[MAP_KEY].flip(-1)  # columns run from the robot's left to its right
    return out


def mirror_action(action: torch.Tensor) -> torch.Tensor:
    return action * torch.tensor(action_signs(action.shape[-1]), dtype=action.dtype)


def _mirror_pose(p, height: float) -> tuple:
    x, y, z, qw, qx, qy, qz = p
    return (x, height - y, z, qw, -qx, qy, -qz)


def mirror_episode(ep: MapEpisode, suffix: str = "/mirror") -> MapEpisode:
    """The floor plan reflected about the canvas's horizontal mid-line (y ↦ height − y)."""
    h = ep.canvas[1]
    rooms = tuple(Room(r.name, (r.lo[0], h - r.hi[1]), (r.hi[0], h - r.lo[1])) for r in ep.rooms)
    boxes = tuple(Box(b.name, b.kind, (b.center[0], h - b.center[1]), b.half_size, b.height) for b in ep.boxes)
    door = None
    if ep.door is not None:
        d: Door = ep.door
        door = replace(d, hinge=(d.hinge[0], h - d.hinge[1]), closed_yaw=-d.closed_yaw, sign=-d.sign)
    x, y, yaw = ep.robot_start
    goals = tuple(GoalPose(g.name, _mirror_pose(g.pose, h), tuple(_mirror_pose(v, h) for v in g.via))
                  for g in ep.goals)
    return replace(ep, episode_id=ep.episode_id + suffix, rooms=rooms, boxes=boxes, door=door,
                   robot_start=(x, h - y, -yaw), goals=goals)


class FlatMirror:
    """The mirror on flat observation vectors (`policy.sac_nets.FlatLayout`'s order) and actions,
    as one sign vector and one column permutation, for replay batches."""

    def __init__(self, layout, action_dim: int, num_tasks: int):
        signs = observation_signs(action_dim, num_tasks)
        missing = [k for k in layout.vector_keys if k not in signs]
        if missing or (layout.map_key not in (None, MAP_KEY)):
            raise ValueError(f"mirror: no symmetry known for observation keys {missing or [layout.map_key]}")
        vec = []
        for k, n in zip(layout.vector_keys, layout.vector_sizes, strict=True):
            if len(signs[k]) != n:
                raise ValueError(f"mirror: observation {k!r} has {n} entries, its symmetry {len(signs[k])}")
            vec.extend(signs[k])
        self.obs_signs = torch.tensor(vec + [1.0] * layout.map_dim)
        index = torch.arange(layout.dim)
        if layout.map_key is not None:
            c, hh, w = layout.map_shape
            cells = torch.arange(layout.map_dim).reshape(c, hh, w).flip(-1).reshape(-1)
            index[layout.map_slice] = layout.vector_dim + cells
        self.obs_index = index
        self.action_signs = torch.tensor(action_signs(action_dim))

    def obs(self, x: torch.Tensor) -> torch.Tensor:
        return x[:, self.obs_index.to(x.device)] * self.obs_signs.to(x.device, x.dtype)

    def action(self, a: torch.Tensor) -> torch.Tensor:
        return a * self.action_signs.to(a.device, a.dtype)


__all__ = ["FlatMirror", "action_signs", "mirror_action", "mirror_episode", "mirror_observation",
           "observation_signs"]
