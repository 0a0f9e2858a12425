"""The end-effector motion generator (N²M²'s linear planner, batched).

Each environment holds a list of waypoint poses (world frame): for every goal its via poses, then
the goal pose itself (door opening: the handle's arc as a sequence of poses; see generator.py).
Every step the *desired* gripper pose moves from its previous value (not from the achieved one,
as in N²M²) toward the current waypoint: the position by at most `speed·dt` (0.1 m/s × 0.1 s),
the orientation by slerp so that it arrives together with the position, capped at
`angular_speed·dt` (0.3 rad/s). A via waypoint, once reached, hands over to the next one; the
step's unused length is not carried over (at most one step's length lost per waypoint). At a
goal's last waypoint the desired pose waits until the environment declares the goal reached
(`advance`). N²M²'s linear planner slerps by the fraction of the distance covered; here the
rotation is proportional to the step's share of the remaining distance, which is the same path
for a straight segment, and is also capped by the angular speed (the brief's bounded speeds).
"""

from __future__ import annotations

import torch

from .geometry import normalize, quat_angle, quat_log, quat_slerp


class MotionGenerator:
    def __init__(self, num_envs: int, max_waypoints: int, speed: float = 0.1, angular_speed: float = 0.3,
                 dt: float = 0.1):
        self.n = num_envs
        self.speed, self.angular_speed, self.dt = speed, angular_speed, dt
        self.waypoints = torch.zeros(num_envs, max_waypoints, 7)
        self.waypoints[..., 3] = 1.0
        self.goal_of = torch.zeros(num_envs, max_waypoints, dtype=torch.long)  # goal index of each waypoint
        self.is_goal = torch.zeros(num_envs, max_waypoints, dtype=torch.bool)  # last waypoint of its goal
        self.count = torch.ones(num_envs, dtype=torch.long)
        self.cursor = torch.zeros(num_envs, dtype=torch.long)
        self.desired = torch.zeros(num_envs, 7)
        self.desired[:, 3] = 1.0
        self.velocity = torch.zeros(num_envs, 6)  # world-frame linear (m/s) and angular (rad/s) velocity

    def load(self, row: int, waypoints: torch.Tensor, goal_of: torch.Tensor, start_pose: torch.Tensor) -> None:
        k = waypoints.shape[0]
        if k > self.waypoints.shape[1]:
            grow = k - self.waypoints.shape[1]
            self.waypoints = torch.cat([self.waypoints, self.waypoints[:, -1:].expand(-1, grow, -1)], 1)
            self.goal_of = torch.cat([self.goal_of, self.goal_of[:, -1:].expand(-1, grow)], 1)
            self.is_goal = torch.cat([self.is_goal, torch.zeros(self.n, grow, dtype=torch.bool)], 1)
        self.waypoints[row] = waypoints[-1]
        self.waypoints[row, :k] = waypoints
        self.goal_of[row] = goal_of[-1]
        self.goal_of[row, :k] = goal_of
        self.is_goal[row] = False
        self.is_goal[row, :k] = torch.cat([goal_of[1:] != goal_of[:-1], torch.tensor([True])])
        self.count[row] = k
        self.cursor[row] = 0
        self.desired[row] = start_pose
        self.velocity[row] = 0.0

    def target(self) -> torch.Tensor:
        return self.waypoints[torch.arange(self.n), self.cursor]

    def current_goal(self) -> torch.Tensor:
        return self.goal_of[torch.arange(self.n), self.cursor]

    def at_goal_waypoint(self) -> torch.Tensor:
        """True where the desired pose has arrived at the current goal's final pose."""
        rows = torch.arange(self.n)
        tgt = self.waypoints[rows, self.cursor]
        arrived = ((tgt[:, :3] - self.desired[:, :3]).norm(dim=-1) < 1e-5) & (quat_angle(tgt[:, 3:], self.desired[:, 3:]) < 1e-3)
        return arrived & self.is_goal[rows, self.cursor]

    def step(self, active: torch.Tensor | None = None) -> None:
        """Advance every row's desired pose by one step (rows where `active` is False stay put)."""
        rows = torch.arange(self.n)
        prev = self.desired.clone()
        tgt = self.waypoints[rows, self.cursor]
        delta = tgt[:, :3] - self.desired[:, :3]
        dist = delta.norm(dim=-1)
        lin = torch.minimum(dist, torch.full_like(dist, self.speed * self.dt))
        pos = self.desired[:, :3] + delta / dist.clamp_min(1e-9).unsqueeze(1) * lin.unsqueeze(1)
        ang = quat_angle(self.desired[:, 3:], tgt[:, 3:])
        frac = torch.where(dist > 1e-9, lin / dist.clamp_min(1e-9), torch.ones_like(dist))
        ang_step = torch.minimum(ang * frac, torch.full_like(ang, self.angular_speed * self.dt))
        t = torch.where(ang > 1e-9, ang_step / ang.clamp_min(1e-9), torch.ones_like(ang))
        quat = quat_slerp(self.desired[:, 3:], tgt[:, 3:], t.clamp(0.0, 1.0))
        new = torch.cat([pos, normalize(quat)], dim=-1)
        if active is not None:
            new = torch.where(active.unsqueeze(1), new, self.desired)
        self.desired = new
        # A reached via waypoint hands over to the next one.
        arrived = ((tgt[:, :3] - pos).norm(dim=-1) < 1e-5) & (quat_angle(tgt[:, 3:], quat) < 1e-3)
        via = arrived & ~self.is_goal[rows, self.cursor] & (self.cursor < self.count - 1)
        if active is not None:
            via &= active
        self.cursor = self.cursor + via.long()
        self.velocity = torch.cat([(self.desired[:, :3] - prev[:, :3]) / self.dt,
                                   quat_log(_rel(prev[:, 3:], self.desired[:, 3:])) / self.dt], dim=-1)

    def advance(self, rows: torch.Tensor) -> None:
        """Goals reached on `rows` (bool): move on to the next goal's first waypoint."""
        self.cursor = torch.where(rows & (self.cursor < self.count - 1), self.cursor + 1, self.cursor)

    def remaining_length(self) -> torch.Tensor:
        """Path length (m) still to go: desired → current waypoint → … → last waypoint."""
        rows = torch.arange(self.n)
        seg = (self.waypoints[:, 1:, :3] - self.waypoints[:, :-1, :3]).norm(dim=-1)
        k = torch.arange(seg.shape[1]).unsqueeze(0)
        mask = (k >= self.cursor.unsqueeze(1)) & (k < (self.count - 1).unsqueeze(1))
        first = (self.waypoints[rows, self.cursor, :3] - self.desired[:, :3]).norm(dim=-1)
        return first + (seg * mask).sum(1)


def _rel(q_from: torch.Tensor, q_to: torch.Tensor) -> torch.Tensor:
    from .geometry import quat_conj, quat_mul

    return quat_mul(q_to, quat_conj(q_from))
