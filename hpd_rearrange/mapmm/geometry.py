"""Small batched rigid-body helpers for the map-based system (torch, quaternions `w, x, y, z`).

Poses are `(x, y, z, qw, qx, qy, qz)`; the base pose is planar `(x, y, yaw)`. Everything is
batched over the leading dimension and differentiable-free (no autograd is needed anywhere).
"""

from __future__ import annotations

import math

import torch


def normalize(q: torch.Tensor) -> torch.Tensor:
    return q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack([aw * bw - ax * bx - ay * by - az * bz,
                        aw * bx + ax * bw + ay * bz - az * by,
                        aw * by - ax * bz + ay * bw + az * bx,
                        aw * bz + ax * by - ay * bx + az * bw], dim=-1)


def quat_conj(q: torch.Tensor) -> torch.Tensor:
    return q * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=q.dtype, device=q.device)


def quat_from_yaw(yaw: torch.Tensor) -> torch.Tensor:
    h = 0.5 * yaw
    z = torch.zeros_like(yaw)
    return torch.stack([h.cos(), z, z, h.sin()], dim=-1)


def quat_from_yaw_pitch(yaw: torch.Tensor, pitch: torch.Tensor) -> torch.Tensor:
    """Rotation Rz(yaw)·Ry(pitch): the gripper's x axis points along `yaw`, tilted down by `pitch` > 0."""
    qy = torch.stack([(0.5 * pitch).cos(), torch.zeros_like(pitch), (0.5 * pitch).sin(), torch.zeros_like(pitch)], -1)
    return quat_mul(quat_from_yaw(yaw), qy)


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    w, x, y, z = normalize(q).unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], dim=-1).reshape(*q.shape[:-1], 3, 3)


def matrix_to_quat(m: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) → unit quaternions with w ≥ 0."""
    from pytorch_kinematics.transforms import matrix_to_quaternion

    q = matrix_to_quaternion(m)
    return torch.where(q[..., :1] < 0, -q, q)


def quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    return (quat_to_matrix(q) @ v.unsqueeze(-1)).squeeze(-1)


def rotation_error(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """N²M²'s rotation distance 1 − ⟨q1, q2⟩² (0 for equal rotations, 1 for 180° apart)."""
    return 1.0 - (normalize(q1) * normalize(q2)).sum(-1).square()


def quat_angle(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Angle (rad) of the rotation between q1 and q2, in [0, π]."""
    d = (normalize(q1) * normalize(q2)).sum(-1).abs().clamp(max=1.0)
    return 2.0 * torch.acos(d)


def quat_slerp(q1: torch.Tensor, q2: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Spherical interpolation along the shortest arc; t (...,) in [0, 1]."""
    q1, q2 = normalize(q1), normalize(q2)
    dot = (q1 * q2).sum(-1, keepdim=True)
    q2 = torch.where(dot < 0, -q2, q2)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    s = torch.sin(theta)
    t = t.unsqueeze(-1)
    small = s < 1e-6
    w1 = torch.where(small, 1.0 - t, torch.sin((1.0 - t) * theta) / s.clamp_min(1e-12))
    w2 = torch.where(small, t, torch.sin(t * theta) / s.clamp_min(1e-12))
    return normalize(w1 * q1 + w2 * q2)


def quat_log(q: torch.Tensor) -> torch.Tensor:
    """Rotation vector (axis · angle) of q, shortest representation."""
    q = normalize(q)
    q = torch.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    sin_half = v.norm(dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(sin_half, q[..., :1])
    scale = torch.where(sin_half > 1e-8, angle / sin_half.clamp_min(1e-12), torch.full_like(sin_half, 2.0))
    return v * scale


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


def world_to_base(base: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """World pose(s) (N, 7) expressed in the planar base frame `base` (N, 3: x, y, yaw)."""
    c, s = base[:, 2].cos(), base[:, 2].sin()
    dx, dy = pose[:, 0] - base[:, 0], pose[:, 1] - base[:, 1]
    pos = torch.stack([c * dx + s * dy, -s * dx + c * dy, pose[:, 2]], dim=-1)
    quat = quat_mul(quat_from_yaw(-base[:, 2]), pose[:, 3:7])
    return torch.cat([pos, quat], dim=-1)


def base_to_world(base: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    c, s = base[:, 2].cos(), base[:, 2].sin()
    x, y = pose[:, 0], pose[:, 1]
    pos = torch.stack([base[:, 0] + c * x - s * y, base[:, 1] + s * x + c * y, pose[:, 2]], dim=-1)
    quat = quat_mul(quat_from_yaw(base[:, 2]), pose[:, 3:7])
    return torch.cat([pos, quat], dim=-1)


def points_base_to_world(base: torch.Tensor, pts: torch.Tensor) -> torch.Tensor:
    """Points (N, K, 3) in the base frame → world."""
    c, s = base[:, 2].cos()[:, None], base[:, 2].sin()[:, None]
    x, y = pts[..., 0], pts[..., 1]
    return torch.stack([base[:, 0, None] + c * x - s * y, base[:, 1, None] + s * x + c * y, pts[..., 2]], dim=-1)
