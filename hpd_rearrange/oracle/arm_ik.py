"""Position inverse kinematics for Fetch's arm, with pytorch_kinematics (shipped with ManiSkill).

The chain runs from `base_link` to `gripper_link` (the env's gripper reference point). The torso
is held at its fixed working height; the seven arm joints are solved by damped least squares on
the positional Jacobian, batched over environments, clamped to the URDF joint limits (the continuous roll joints to ±π).
"""

from __future__ import annotations

import contextlib
import io
import math

import torch

from ..envs.robot import ARM_DELTA, ARM_JOINTS, HEAD_TORSO_HOLD
from ..fetch_model import arm_joint_limits, fetch_urdf_bytes

ROLL_SNAP = 0.05  # rad: a roll joint this close to 0 is held at 0


class ArmIK:
    def __init__(self, damping: float = 0.05):
        import pytorch_kinematics as pk

        # pytorch_kinematics prints warnings about URDF tags it does not know; they are harmless.
        with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
            self.chain = pk.build_serial_chain_from_urdf(fetch_urdf_bytes(), end_link_name="gripper_link",
                                                         root_link_name="base_link")
        names = self.chain.get_joint_parameter_names()
        self._arm_cols = [names.index(j) for j in ARM_JOINTS]
        self._fixed = torch.zeros(len(names))
        self._fixed[names.index("torso_lift_joint")] = HEAD_TORSO_HOLD["torso_lift_joint"]
        # The three roll joints are continuous: ±π (any angle), not the (0, 0) pytorch_kinematics reports.
        self.lower, self.upper, self.continuous = arm_joint_limits(self.chain, ARM_JOINTS, continuous_range=math.pi)
        self.damping = damping

    def bounds(self, q_start: torch.Tensor, free_rolls: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """Joint bounds (N, 7) for a solve from `q_start` (N, 7). By default the roll joints are held
        where they are (snapped to 0 within ROLL_SNAP: the PD-tracked arm leaves them near their
        nominal 0), so the arm moves like a 4-DoF one and every path stays close to the postures the
        expert was certified with; `free_rolls` frees them (±π), the fallback for a reach the
        held rolls cannot make (objects on a high shelf board)."""
        n = q_start.shape[0]
        lo, hi = self.lower.expand(n, -1), self.upper.expand(n, -1)
        if free_rolls:
            return lo, hi
        held = torch.where(q_start.abs() < ROLL_SNAP, torch.zeros_like(q_start), q_start)
        return torch.where(self.continuous, held, lo), torch.where(self.continuous, held, hi)

    def _full(self, q_arm: torch.Tensor) -> torch.Tensor:
        q = self._fixed.expand(q_arm.shape[0], -1).clone()
        q[:, self._arm_cols] = q_arm
        return q

    def forward(self, q_arm: torch.Tensor) -> torch.Tensor:
        """Gripper position in the base frame, (N, 3)."""
        return self.chain.forward_kinematics(self._full(q_arm)).get_matrix()[:, :3, 3]

    def solve(self, target: torch.Tensor, q_arm: torch.Tensor, iters: int = 60, tol: float = 0.005,
              free_rolls: bool = False):
        """Arm joints reaching `target` (base frame, (N, 3)) from `q_arm`; returns (q, residual)."""
        q = q_arm.clone().float()
        lower, upper = self.bounds(q, free_rolls)
        lam2 = self.damping ** 2
        for _ in range(iters):
            full = self._full(q)
            err = target - self.chain.forward_kinematics(full).get_matrix()[:, :3, 3]
            if float(err.norm(dim=-1).max()) < tol:
                break
            jac = self.chain.jacobian(full)[:, :3, self._arm_cols]  # (N, 3, 7)
            jjt = jac @ jac.transpose(1, 2) + lam2 * torch.eye(3)
            dq = (jac.transpose(1, 2) @ torch.linalg.solve(jjt, err[..., None]))[..., 0]
            q = torch.clamp(q + dq.clamp(-0.3, 0.3), lower, upper)
        err = target - self.forward(q)
        return q, err.norm(dim=-1)


def joint_step_action(q_now: torch.Tensor, q_goal: torch.Tensor) -> torch.Tensor:
    """The env's arm action (7 values in [-1, 1]) moving toward q_goal by at most ARM_DELTA per joint."""
    return ((q_goal - q_now) / ARM_DELTA).clamp(-1.0, 1.0)
