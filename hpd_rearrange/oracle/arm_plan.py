"""Collision-aware arm paths for the oracle: straight Cartesian segments, IK waypoints, box checks.

The arm is approximated by points sampled along its links (shoulder → gripper); the scene by the
axis-aligned boxes of the SceneSpec (walls, furniture parts, a container's moving part at its
current opening), inflated by the arm's radius. A candidate path — a list of IK waypoints along
segments — is kept if none of its arm points falls inside a box; among several approach options
the first collision-free one is used, else the one with the fewest collisions. The IK uses the
null space of the positional Jacobian to stay near a nominal posture (elbow up), which keeps the
forearm above table tops.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import sapien
import torch

from ..envs.robot import ARM_JOINTS
from ..scenes.builder import link_motion
from ..scenes.spec import SceneSpec
from .arm_ik import ArmIK

ARM_LINK_CHAIN = ("shoulder_lift_link", "upperarm_roll_link", "elbow_flex_link", "forearm_roll_link",
                  "wrist_flex_link", "wrist_roll_link", "gripper_link")
# Each arm joint's child link and its axis in that link's frame (Fetch's URDF).
JOINT_LINKS = ("shoulder_pan_link", "shoulder_lift_link", "upperarm_roll_link", "elbow_flex_link",
               "forearm_roll_link", "wrist_flex_link", "wrist_roll_link")
JOINT_AXES = torch.tensor([[0, 0, 1], [0, 1, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0]], dtype=torch.float32)
AVOID_MARGIN = 0.02  # pushed this far beyond the inflated box surface
AVOID_WEIGHT = 0.7  # weight of a collision-avoidance row against the position rows
WRIST_WEIGHT = 0.8  # weight of the wrist-position rows (a level gripper) against the gripper rows
# A level gripper low in front (shoulder lifted down, elbow and wrist bent back up): the IK seed and
# posture of level reaches (the roll joints stay at 0 in this chain).
LEVEL_SEED = torch.tensor([[0.0, 0.8, 0.0, 1.0, 0.0, -1.6, 0.0]])
WRIST_TO_GRIPPER = 0.305  # m, wrist-flex joint → gripper reference point (Fetch's URDF: 0.1385 + 0.16645)
ARM_RADIUS = 0.05
POINT_SPACING = 0.03


def scene_boxes(spec: SceneSpec, open_links: dict | None = None) -> np.ndarray:
    """(K, 6) world AABBs (x0, y0, z0, x1, y1, z1): walls and every receptacle part.

    `open_links` maps (receptacle id, link name) → joint position; those links' parts are placed
    at that opening (others closed).
    """
    boxes = []
    for w in spec.walls:
        c, h = np.asarray(w.center), np.asarray(w.half_size)
        boxes.append(np.concatenate([c - h, c + h]))
    for rec in spec.receptacles:
        x, y, yaw = rec.pose
        rot = sapien.Pose([x, y, 0.0], [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        parts = [(p, sapien.Pose()) for p in rec.parts]
        for lk in rec.links:
            move = link_motion(lk, (open_links or {}).get((rec.id, lk.name), 0.0))
            parts += [(p, move) for p in lk.parts]
        for part, move in parts:
            corners = []
            for sx in (-1, 1):
                for sy in (-1, 1):
                    for sz in (-1, 1):
                        local = [part.center[0] + sx * part.half_size[0], part.center[1] + sy * part.half_size[1],
                                 part.center[2] + sz * part.half_size[2]]
                        corners.append((rot * move * sapien.Pose(local)).p)
            corners = np.asarray(corners)
            boxes.append(np.concatenate([corners.min(0), corners.max(0)]))
    return np.asarray(boxes, dtype=np.float32)


class ArmPlanner:
    def __init__(self, ik: ArmIK | None = None):
        self.ik = ik or ArmIK()
        self.free_rolls = False  # solves hold the roll joints (ArmIK.bounds) unless a fallback frees them

    # -- kinematics ----------------------------------------------------------------------------
    def arm_points(self, q: torch.Tensor) -> torch.Tensor:
        """(P, 3) points along the arm's links in the base frame for one configuration (1, 7)."""
        fk = self.ik.chain.forward_kinematics(self.ik._full(q), end_only=False)
        origins = [fk[name].get_matrix()[0, :3, 3] for name in ARM_LINK_CHAIN]
        pts = []
        for a, b in zip(origins[:-1], origins[1:], strict=True):
            n = max(2, int(float(torch.linalg.norm(b - a)) / POINT_SPACING) + 1)
            t = torch.linspace(0, 1, n)[:, None]
            pts.append(a + t * (b - a))
        return torch.cat(pts)

    def _frames(self, q: torch.Tensor):
        """Base-frame joint origins (7, 3) and axes (7, 3), arm sample points with the index of the
        last joint that moves each, and the gripper position, for one configuration (1, 7)."""
        fk = self.ik.chain.forward_kinematics(self.ik._full(q), end_only=False)
        mats = [fk[name].get_matrix()[0] for name in JOINT_LINKS]
        origins = torch.stack([m[:3, 3] for m in mats])
        axes = torch.stack([m[:3, :3] @ JOINT_AXES[k] for k, m in enumerate(mats)])
        chain = [fk[name].get_matrix()[0, :3, 3] for name in ARM_LINK_CHAIN]
        pts, owner = [], []
        for seg, (a, b) in enumerate(zip(chain[:-1], chain[1:], strict=True)):
            n = max(2, int(float(torch.linalg.norm(b - a)) / POINT_SPACING) + 1)
            t = torch.linspace(0, 1, n)[:, None]
            pts.append(a + t * (b - a))
            owner += [seg + 1] * n  # segment `seg` rides on ARM_LINK_CHAIN[seg] = child of joint seg + 1
        end = fk["gripper_link"].get_matrix()[0, :3, 3]
        return origins, axes, torch.cat(pts), torch.tensor(owner), end

    def wrist_position(self, q: torch.Tensor) -> torch.Tensor:
        """The wrist-flex joint's position, base frame, for one configuration (1, 7)."""
        return self._frames(q)[0][5]

    @staticmethod
    def _push_out(points_world: np.ndarray, boxes: np.ndarray, radius: float):
        """For points inside inflated boxes: (point index, unit exit direction (world), depth)."""
        lo = boxes[None, :, :3] - radius
        hi = boxes[None, :, 3:] + radius
        p = points_world[:, None, :]
        inside = np.all((p > lo) & (p < hi), axis=-1)  # (P, K)
        out = []
        for i, k in zip(*np.nonzero(inside), strict=True):
            dists = np.concatenate([p[i, 0] - lo[0, k], hi[0, k] - p[i, 0]])  # distances to the 6 faces
            f = int(np.argmin(dists))
            direction = np.zeros(3)
            direction[f % 3] = -1.0 if f < 3 else 1.0
            out.append((int(i), direction, float(dists[f])))
        return out

    def solve(self, target: torch.Tensor, q: torch.Tensor, q_nominal: torch.Tensor | None = None,
              iters: int = 40, tol: float = 0.004, null_gain: float = 0.2, null_iters: int = 6,
              base_pose=None, boxes: np.ndarray | None = None, wrist: torch.Tensor | None = None):
        """Position IK from `q` (1, 7) to `target` (3,), base frame, pulled toward `q_nominal`.

        With `boxes` (world AABBs) and `base_pose` (x, y, yaw), arm points inside a box (inflated by
        the arm radius) become extra least-squares rows that push them out along the nearest face
        normal — collision avoidance inside the IK, which a posture bias alone did not give when
        reaching under a shelf board.

        With `wrist` (base frame), the wrist-flex joint is also pulled to that point: a wrist placed
        WRIST_TO_GRIPPER straight behind the gripper holds the gripper level, the pose that slides
        into the gap between two shelf boards."""
        if (boxes is not None and len(boxes)) or wrist is not None:
            boxes = np.zeros((0, 6), np.float32) if boxes is None else boxes
            return self._solve_avoiding(target, q, q_nominal, iters, tol, null_gain, null_iters, base_pose, boxes,
                                        wrist)
        ik = self.ik
        q = q.clone().float()
        lower, upper = ik.bounds(q, self.free_rolls)
        lam2 = ik.damping ** 2
        for it in range(iters):
            full = ik._full(q)
            err = target[None] - ik.chain.forward_kinematics(full).get_matrix()[:, :3, 3]
            if float(err.norm()) < tol:
                break
            jac = ik.chain.jacobian(full)[:, :3, ik._arm_cols]
            jinv = jac.transpose(1, 2) @ torch.linalg.inv(jac @ jac.transpose(1, 2) + lam2 * torch.eye(3))
            dq = (jinv @ err[..., None])[..., 0]
            # The posture term shapes the solution in the first iterations; the rest only close the
            # error (with damping, the null-space projection is approximate and would leave a residual).
            if q_nominal is not None and it < null_iters:
                null = torch.eye(7) - jinv @ jac
                dq = dq + (null @ (null_gain * (q_nominal - q))[..., None])[..., 0]
            q = torch.clamp(q + dq.clamp(-0.3, 0.3), lower, upper)
        res = float(torch.linalg.norm(target - ik.forward(q)[0]))
        return q, res

    def _solve_avoiding(self, target, q, q_nominal, iters, tol, null_gain, null_iters, base_pose, boxes, wrist=None):
        ik = self.ik
        q = q.clone().float()
        lower, upper = ik.bounds(q, self.free_rolls)
        x, y, yaw = base_pose
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        lam2 = ik.damping ** 2
        for it in range(iters):
            origins, axes, pts, owner, end = self._frames(q)
            err = target - end
            jac = torch.linalg.cross(axes, (end - origins)).T  # (3, 7) geometric Jacobian of the gripper
            world = (rot @ pts.numpy().T).T + np.array([x, y, 0.0])
            hits = self._push_out(world, boxes, ARM_RADIUS)
            wrist_err = None if wrist is None else wrist - origins[5]  # JOINT_LINKS[5]: the wrist-flex link
            if float(err.norm()) < tol and not hits and (wrist_err is None or float(wrist_err.norm()) < 2 * tol):
                break
            rows, rhs = [jac], [err]
            if wrist_err is not None:  # joints 0..4 move the wrist-flex origin
                jw = torch.zeros(3, 7)
                jw[:, :5] = torch.linalg.cross(axes[:5], origins[5] - origins[:5]).T
                rows.append(WRIST_WEIGHT * jw)
                rhs.append(WRIST_WEIGHT * wrist_err)
            for i, direction, depth in hits:
                d_base = torch.tensor(rot.T @ direction, dtype=torch.float32)
                m = int(owner[i])
                jp = torch.zeros(3, 7)
                jp[:, : m + 1] = torch.linalg.cross(axes[: m + 1], pts[i] - origins[: m + 1]).T
                rows.append(AVOID_WEIGHT * (d_base @ jp)[None])
                rhs.append(AVOID_WEIGHT * torch.tensor([depth + AVOID_MARGIN]))
            a = torch.cat(rows)
            b = torch.cat(rhs)
            dq = torch.linalg.solve(a.T @ a + lam2 * torch.eye(7), a.T @ b)
            if q_nominal is not None and it < null_iters:
                dq = dq + 0.3 * null_gain * (q_nominal[0] - q[0])
            q = torch.clamp(q + dq.clamp(-0.3, 0.3)[None], lower, upper)
        res = float(torch.linalg.norm(target - ik.forward(q)[0]))
        return q, res

    @contextlib.contextmanager
    def rolls_free(self, free: bool = True):
        """Solves inside the block may turn the roll joints (see ArmIK.bounds)."""
        before, self.free_rolls = self.free_rolls, free
        try:
            yield
        finally:
            self.free_rolls = before

    # -- collision ------------------------------------------------------------------------------
    @staticmethod
    def _hits(points_world: np.ndarray, boxes: np.ndarray, radius: float = ARM_RADIUS) -> int:
        if len(boxes) == 0:
            return 0
        lo = boxes[None, :, :3] - radius
        hi = boxes[None, :, 3:] + radius
        p = points_world[:, None, :]
        inside = np.all((p > lo) & (p < hi), axis=-1)
        return int(inside.any(axis=1).sum())

    def collisions(self, q: torch.Tensor, base_pose, boxes: np.ndarray) -> int:
        """Arm points of configuration q inside (inflated) scene boxes; base_pose = (x, y, yaw)."""
        pts = self.arm_points(q).numpy()
        x, y, yaw = base_pose
        c, s = math.cos(yaw), math.sin(yaw)
        world = np.stack([x + c * pts[:, 0] - s * pts[:, 1], y + s * pts[:, 0] + c * pts[:, 1], pts[:, 2]], axis=1)
        return self._hits(world, boxes)

    # -- paths ----------------------------------------------------------------------------------
    def line(self, q0: torch.Tensor, p_to: torch.Tensor, q_nominal, step: float = 0.04, base_pose=None,
             boxes=None, wrist_offset: torch.Tensor | None = None):
        """IK waypoints along the straight gripper segment from FK(q0) to p_to, and the residual (m)
        of the last one (beyond the arm's reach the path ends as close as the arm gets).
        `wrist_offset` (base frame): keep the wrist-flex joint at gripper + offset all along."""
        p_from = self.ik.forward(q0)[0]
        n = max(1, int(math.ceil(float(torch.linalg.norm(p_to - p_from)) / step)))
        qs, q, res = [], q0, 0.0
        for k in range(1, n + 1):
            p = p_from + (p_to - p_from) * (k / n)
            wrist = None if wrist_offset is None else p + wrist_offset
            q, res = self.solve(p, q, q_nominal, base_pose=base_pose, boxes=boxes, wrist=wrist)
            qs.append(q)
        return qs, res

    def best_path(self, q0, segments_options, base_pose, boxes, q_nominals, reach_tol: float = 0.03):
        """Among options (lists of gripper points, base frame) × nominal postures: the first path that
        reaches its end (within `reach_tol`) without collision; else the best by (reaches, collisions,
        residual). Returns (waypoints, collisions, residual)."""
        best, best_key = None, None
        for q_nom in q_nominals:
            for points in segments_options:
                qs, q, res = [], q0, 0.0
                for p in points:
                    seg, res = self.line(q, p, q_nom, base_pose=base_pose, boxes=boxes)
                    qs += seg
                    q = seg[-1]
                hits = sum(self.collisions(qq, base_pose, boxes) for qq in qs)
                key = (res > reach_tol, hits, res)
                if key[0] is False and hits == 0:
                    return qs, 0, res
                if best_key is None or key < best_key:
                    best, best_key = qs, key
        return best, best_key[1], best_key[2]

    def level_path(self, q0, pre, target, base_pose, boxes):
        """A gripper held level, entering horizontally from `pre` to `target` (base frame, same
        height), the wrist straight behind it: a joint-space move from `q0` to the level pose at
        `pre` (solved from LEVEL_SEED: a Cartesian line from the ready pose swings the arm through
        odd postures on the way), then straight in. Returns (entry waypoints, inner waypoints,
        collisions, residual)."""
        d = target - pre
        d[2] = 0.0
        back = -WRIST_TO_GRIPPER * d / max(float(torch.linalg.norm(d)), 1e-6)
        q_pre, res_pre = self.solve(pre, LEVEL_SEED, LEVEL_SEED, iters=80, base_pose=base_pose, boxes=boxes,
                                    wrist=pre + back)
        entry = [q0 + (q_pre - q0) * (k / 10) for k in range(1, 11)]
        inner, res = self.line(q_pre, target, LEVEL_SEED, base_pose=base_pose, boxes=boxes, wrist_offset=back)
        hits = sum(self.collisions(q, base_pose, boxes) for q in entry + inner)
        return entry, inner, hits, max(res, res_pre)


__all__ = ["ArmPlanner", "scene_boxes", "ARM_JOINTS"]
