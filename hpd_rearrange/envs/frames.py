"""Frame maths on batched poses: yaw of quaternions, angle wrapping, world points in a body frame.

Small torch functions that run several times per env step; `rotation_matrices` takes a numpy
shortcut for the few quaternions of one CPU env.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from mani_skill.utils.structs import Pose


def yaw_of(q: torch.Tensor) -> torch.Tensor:
    """Yaw of (N, 4) wxyz quaternions."""
    w, x, y, z = q.unbind(-1)
    return torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to [-pi, pi)."""
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


def _rotation_entries(w, x, y, z, stack):
    return stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ])


def rotation_matrices(q: torch.Tensor) -> torch.Tensor:
    """(N, 3, 3) rotation matrices of (N, 4) unit wxyz quaternions."""
    if q.device.type == "cpu" and not q.requires_grad:
        # A few quaternions: numpy's per-op cost is a fraction of torch's (two dozen ops per call).
        qn = q.detach().numpy().reshape(-1, 4)
        m = _rotation_entries(*qn.T, stack=lambda e: np.stack(e, axis=-1))
        return torch.from_numpy(np.ascontiguousarray(m, dtype=np.float32)).reshape(*q.shape[:-1], 3, 3)
    return _rotation_entries(*q.unbind(-1), stack=lambda e: torch.stack(e, dim=-1)).reshape(*q.shape[:-1], 3, 3)


def to_frame(frame: Pose, points: torch.Tensor) -> torch.Tensor:
    """World points (N, 3) expressed in the frames `frame` (N poses).

    One rotation matrix per frame instead of ManiSkill's Pose inverse + product (a dozen small
    quaternion ops).
    """
    points = points.reshape(-1, 3)
    return ((points - frame.p).unsqueeze(-2) @ rotation_matrices(frame.q)).squeeze(-2)


def to_frame_many(frame: Pose, points: torch.Tensor) -> torch.Tensor:
    """World points (N, K, 3) expressed in the frames `frame` (N poses), K points per frame."""
    return (points - frame.p.unsqueeze(-2)) @ rotation_matrices(frame.q)
