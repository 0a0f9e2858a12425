"""Fetch arm kinematics for the map-based system: batched FK and a damped-least-squares 6-D IK,
both on ManiSkill's Fetch URDF through pytorch_kinematics.

- The chain runs from `base_link` (on the floor, at the base centre) to `gripper_link`; the torso
  is fixed at `TORSO_HEIGHT` (fully up, as in the rearrangement benchmark) and the base's own
  virtual joint is held at 0, so the seven arm joints are the only variables.
- `FetchArm.solve` is a real iterative solver: damped least squares on pytorch_kinematics'
  geometric Jacobian (position and orientation), started from the arm's *current* joints, batched
  over environments, respecting the URDF's joint limits (the three roll joints are continuous).
- IK failure is N²M²'s rule: the reached gripper pose is more than `IK_POS_TOL` = 0.1 m from the
  desired one, or its rotation error 1 − ⟨q1, q2⟩² exceeds `IK_ROT_TOL` = 0.05. An approximate
  solution inside both tolerances is accepted (N²M² accepts the slack too and penalises the miss
  in the reward). The environment additionally rejects a solution whose arm links intersect an
  obstacle box (walls, desks, obstacles; see `arm_collision_points`), as a collision-aware IK would.
"""

from __future__ import annotations

import contextlib
import io
import math
from functools import lru_cache

import torch

from ..fetch_model import arm_joint_limits, fetch_urdf_bytes
from .geometry import matrix_to_quat, normalize, quat_conj, quat_log, quat_mul, rotation_error

ARM_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "upperarm_roll_joint", "elbow_flex_joint",
              "forearm_roll_joint", "wrist_flex_joint", "wrist_roll_joint")
TORSO_HEIGHT = 0.386  # torso_lift_joint, fixed
IK_POS_TOL = 0.1  # m   (N²M²)
IK_ROT_TOL = 0.05  # 1 − <q1,q2>²   (N²M²)
# The arm's start ("carry") pose: gripper in front of the robot at this base-frame position, level.
CARRY_POSITION = (0.75, 0.0, 0.95)
CARRY_SEED = (0.0, -0.6, 0.0, 1.8, 0.0, 0.4, 0.0)  # a folded seed the carry-pose IK starts from

# Collision spheres on the arm: (link, offset along the link's x axis in m, radius in m).
ARM_SPHERES = (("shoulder_lift_link", 0.0, 0.08), ("upperarm_roll_link", 0.07, 0.07),
               ("elbow_flex_link", 0.0, 0.07), ("elbow_flex_link", 0.1, 0.06), ("forearm_roll_link", 0.06, 0.06),
               ("wrist_flex_link", 0.0, 0.06), ("wrist_roll_link", 0.06, 0.055), ("gripper_link", -0.03, 0.05),
               ("gripper_link", 0.03, 0.04))


class FetchArm:
    """Batched FK / IK of Fetch's 7-DoF arm in the base frame (float32, CPU)."""

    def __init__(self, damping: float = 0.05, rot_weight: float = 0.5):
        import pytorch_kinematics as pk

        urdf = fetch_urdf_bytes()
        # pytorch_kinematics prints warnings about URDF tags it does not know; they are harmless.
        with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
            self.chain = pk.build_serial_chain_from_urdf(urdf, end_link_name="gripper_link", root_link_name="base_link")
            self.full_chain = pk.build_chain_from_urdf(urdf)
        names = self.chain.get_joint_parameter_names()
        self.names = names
        self._arm_cols = torch.tensor([names.index(j) for j in ARM_JOINTS])
        self._fixed = torch.zeros(len(names))
        self._fixed[names.index("torso_lift_joint")] = TORSO_HEIGHT
        self.lower, self.upper, continuous = arm_joint_limits(self.chain, ARM_JOINTS)
        self.continuous = continuous
        # Observation scale: half the range (π for the continuous joints).
        self.scale = torch.where(continuous, torch.full((7,), math.pi), (self.upper - self.lower) / 2)
        self.centre = torch.where(continuous, torch.zeros(7), (self.upper + self.lower) / 2)
        self.damping = damping
        self.rot_weight = rot_weight
        self._sphere_links = sorted({s[0] for s in ARM_SPHERES})
        self.sphere_radius = torch.tensor([s[2] for s in ARM_SPHERES])
        self._full_names = self.full_chain.get_joint_parameter_names()
        self._full_arm_cols = torch.tensor([self._full_names.index(j) for j in ARM_JOINTS])
        self._full_fixed = torch.zeros(len(self._full_names))
        self._full_fixed[self._full_names.index("torso_lift_joint")] = TORSO_HEIGHT
        self._carry: torch.Tensor | None = None

    def _full(self, q_arm: torch.Tensor) -> torch.Tensor:
        q = self._fixed.expand(q_arm.shape[0], -1).clone()
        q[:, self._arm_cols] = q_arm
        return q

    def fk(self, q_arm: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Gripper pose in the base frame: position (N, 3), quaternion wxyz (N, 4)."""
        m = self.chain.forward_kinematics(self._full(q_arm)).get_matrix()
        return m[:, :3, 3], matrix_to_quat(m[:, :3, :3])

    def arm_collision_points(self, q_arm: torch.Tensor) -> torch.Tensor:
        """Centres of the arm's collision spheres in the base frame, (N, len(ARM_SPHERES), 3);
        radii in `sphere_radius`."""
        q = self._full_fixed.expand(q_arm.shape[0], -1).clone()
        q[:, self._full_arm_cols] = q_arm
        frames = self.full_chain.forward_kinematics(q, frame_indices=None)
        pts = []
        for link, off, _ in ARM_SPHERES:
            m = frames[link].get_matrix()
            pts.append(m[:, :3, 3] + off * m[:, :3, 0])
        return torch.stack(pts, dim=1)

    def solve(self, target_pos: torch.Tensor, target_quat: torch.Tensor, q_arm: torch.Tensor,
              iters: int = 8, tol_pos: float = 1e-3, tol_rot: float = 1e-3):
        """Damped least squares from `q_arm` toward the target pose (base frame).

        Returns (q, pos_err (N,), rot_err (N,), ok (N,)) where rot_err is 1 − ⟨q1, q2⟩² and ok is
        N²M²'s acceptance (pos_err ≤ 0.1 m and rot_err ≤ 0.05).
        """
        q = q_arm.clone().float()
        target_quat = normalize(target_quat)
        lam2 = self.damping ** 2
        eye = torch.eye(6)
        w = torch.tensor([1.0, 1.0, 1.0, self.rot_weight, self.rot_weight, self.rot_weight])
        active = torch.ones(q.shape[0], dtype=torch.bool)
        for _ in range(iters):
            idx = active.nonzero().squeeze(1)
            if idx.numel() == 0:
                break
            full = self._full(q[idx])
            jac, pose = self.chain.jacobian(full, ret_eef_pose=True)
            pos, quat = pose[:, :3, 3], matrix_to_quat(pose[:, :3, :3])
            e_pos = target_pos[idx] - pos
            e_rot = quat_log(quat_mul(target_quat[idx], quat_conj(quat)))
            done = (e_pos.norm(dim=-1) < tol_pos) & (e_rot.norm(dim=-1) < tol_rot)
            err = torch.cat([e_pos, e_rot], dim=-1) * w
            j = jac[:, :, self._arm_cols] * w[None, :, None]
            jjt = j @ j.transpose(1, 2) + lam2 * eye
            dq = (j.transpose(1, 2) @ torch.linalg.solve(jjt, err.unsqueeze(-1))).squeeze(-1)
            dq = dq.clamp(-0.4, 0.4) * (~done).unsqueeze(1)
            q[idx] = torch.minimum(torch.maximum(q[idx] + dq, self.lower), self.upper)
            active[idx] = ~done
        pos, quat = self.fk(q)
        pos_err = (target_pos - pos).norm(dim=-1)
        rot_err = rotation_error(quat, target_quat)
        ok = (pos_err <= IK_POS_TOL) & (rot_err <= IK_ROT_TOL)
        return q, pos_err, rot_err, ok

    def carry_joints(self) -> torch.Tensor:
        """The arm's start joints (7,): the carry pose, solved once from `CARRY_SEED`."""
        if self._carry is None:
            seed = torch.tensor([CARRY_SEED])
            pos = torch.tensor([CARRY_POSITION])
            quat = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
            q, pe, re, ok = self.solve(pos, quat, seed, iters=200, tol_pos=1e-5, tol_rot=1e-5)
            if not bool(ok[0]) or float(pe[0]) > 1e-3:
                raise RuntimeError(f"carry pose not reachable: residual {float(pe[0]):.4f} m")
            self._carry = q[0]
        return self._carry.clone()

    def normalized_joints(self, q_arm: torch.Tensor) -> torch.Tensor:
        return (q_arm - self.centre) / self.scale


@lru_cache(maxsize=1)
def shared_arm() -> FetchArm:
    """One FetchArm per process (building the chains from the URDF takes ~0.1 s)."""
    return FetchArm()
