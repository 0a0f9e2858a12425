"""`MapMMVecEnv`: the paper's map-based mobile-manipulation system as a batched, kinematic,
pure-torch (CPU) multi-task vector env, with the contract of `hpd_rearrange.toy_envs`.

The policy drives only Fetch's base: action (N, 2) in [-1, 1] = (forward velocity, yaw rate)
(`action_mode: joint`, the End-to-End baseline: (N, 9), the 7 arm joint velocities after them,
no IK; see `MapMMConfig`),
scaled by `base_speed` (0.2 m/s) and `base_yaw_rate` (1.0 rad/s), N²M²'s diff-drive ranges; the
base pose is integrated over `dt` = 0.1 s. Each step the end-effector motion generator
(`motion.py`) moves the desired gripper pose toward the current goal (after a head start of
`head_start_steps` = 20 steps in which it waits, as N²M²'s planner does; the length is ours), and the batched IK
(`kinematics.py`) solves the arm for it from the current joints. IK failure (N²M²): no solution
within 0.1 m / 1 − ⟨q1,q2⟩² ≤ 0.05, or a solution whose arm spheres intersect a wall, desk or
obstacle box (not the door leaf, whose handle the gripper holds); the arm then keeps its previous joints and the failure is counted.
A base collision is a step in which the footprint disc (radius 0.3 m, sampled at the 0.05 m
grid's spacing) covers an occupied cell of the episode's occupancy grid, or comes within
half the leaf's thickness of the door leaf; the base is not stopped (N²M²: nothing blocks it).
Door opening: while the current goal is `door_open` and the IK succeeds, the leaf follows the
gripper (its angle is the gripper's angle about the hinge, clamped to [0, open_angle]); the leaf
enters the local map and the collision check at its current angle.

Observations (batch-first float32 tensors, a gymnasium Dict per env):
`joints` (7, scaled to [-1, 1] by the joint ranges, ±π for the roll joints), `prev_action` (2),
`ee_pose` (7: achieved gripper position + quaternion wxyz in the base frame), `ee_velocity` (6:
the desired pose's linear and angular velocity, base frame; in m/s and rad/s, or as shares of the
motion generator's limits with `scaled_velocity_obs`), `desired_pose` (7, base frame),
`goal_pose` (7: the current goal's pose, base frame), `task_id` (one-hot over MAPMM_TASK_NAMES)
and `local_map` (1, 30, 30; see `local_map.py`).

As in the toy envs, `step` auto-resets finished rows in the same call; `info` describes the state
after the step (for a finished row: its last state) and carries `final_obs`. Info keys: `success`,
`relevance` (N, 5), `prior_reward`, `episode_return`, `episode_length`, `episode_success`, and
`ik_failures`, `base_collisions` (the episode's counts including this step), `ik_failure`,
`base_collision` (this step), `perfect` (success with zero failures of either kind), `goal_index`,
`door_angle`.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import gymnasium as gym
import numpy as np
import torch

from .config import MapMMConfig
from .generator import GENERATED_TASKS, generate_episode
from .geometry import points_base_to_world, quat_from_yaw, rotation_error, world_to_base, wrap_angle
from .kinematics import CARRY_POSITION, IK_POS_TOL, IK_ROT_TOL, shared_arm
from .local_map import MAP_CELLS, LocalMapper
from .motion import MotionGenerator
from .occupancy import BASE_RADIUS, GRID_RES, grid_shape, static_grid
from .spec import CANVAS, GOAL_NAMES, MapEpisode
from .tasks import FAILURE_LIMIT, MAPMM_TASK_NAMES, STALL_STEPS

MAX_BOXES = 32
GOAL_REACHED_POS = 0.02  # m: achieved gripper within this of the goal pose ...
GOAL_REACHED_ROT = 0.005  # ... and rotation error 1 − <q1,q2>² below this (≈ 8°)
STATE_KEYS = {"joints": 7, "prev_action": 2, "ee_pose": 7, "ee_velocity": 6, "desired_pose": 7, "goal_pose": 7}


def _footprint_offsets(radius: float = BASE_RADIUS, spacing: float = GRID_RES) -> torch.Tensor:
    k = int(math.ceil(radius / spacing))
    g = torch.arange(-k, k + 1, dtype=torch.float32) * spacing
    gx, gy = torch.meshgrid(g, g, indexing="ij")
    pts = torch.stack([gx.flatten(), gy.flatten()], dim=1)
    return pts[pts.norm(dim=1) <= radius]


class _Prepared:
    """Per-episode tensors, cached by episode id."""

    def __init__(self, ep: MapEpisode, arm_carry_world_z: float):
        occ = static_grid(ep)
        self.free = torch.from_numpy(~occ)
        k = len(ep.boxes)
        if k > MAX_BOXES:
            raise ValueError(f"episode {ep.episode_id}: {k} boxes, at most {MAX_BOXES}")
        boxes = torch.tensor([[1e4, 1e4, 0.01, 0.01, 0.01]]).repeat(MAX_BOXES, 1)
        boxes[:k] = torch.tensor([[b.center[0], b.center[1], b.half_size[0], b.half_size[1], b.height] for b in ep.boxes])
        self.boxes = boxes
        self.obstacle = torch.zeros(MAX_BOXES, dtype=torch.bool)
        self.obstacle[:k] = torch.tensor([b.kind == "obstacle" for b in ep.boxes])
        wps, goal_of = [], []
        for gi, g in enumerate(ep.goals):
            for p in (*g.via, g.pose):
                wps.append(p)
                goal_of.append(gi)
        self.waypoints = torch.tensor(wps, dtype=torch.float32)
        self.goal_of = torch.tensor(goal_of, dtype=torch.long)
        self.goal_codes = torch.tensor([GOAL_NAMES.index(g.name) for g in ep.goals], dtype=torch.long)
        self.goal_poses = torch.tensor([g.pose for g in ep.goals], dtype=torch.float32)
        # Where the stage oracle measures "near": the nominal base placement (pick/place) or the handle.
        from .generator import placement

        near = [placement(g)[:2] if g.name in ("pick", "place") else g.pose[:2] for g in ep.goals]
        self.near_points = torch.tensor(near, dtype=torch.float32)
        x, y, yaw = ep.robot_start
        self.start = torch.tensor([x, y, yaw], dtype=torch.float32)
        start_grip = np.array([x + CARRY_POSITION[0] * math.cos(yaw), y + CARRY_POSITION[0] * math.sin(yaw), CARRY_POSITION[2]])
        pts = np.concatenate([start_grip[None], np.asarray(wps)[:, :3]])
        self.path_length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
        d = ep.door
        self.has_door = d is not None
        self.door = torch.tensor([d.hinge[0], d.hinge[1], d.width, d.thickness, d.closed_yaw, d.sign, d.open_angle,
                                  d.handle_offset, d.grasp_offset] if d else [1e4, 1e4, 0.01, 0.01, 0.0, 1.0, 0.0, 0.5, 0.1],
                                 dtype=torch.float32)


class MapMMVecEnv:
    """See the module docstring. `episodes`: play these (all rows must be main rows); row k plays
    episodes k, k + N, k + 2N, … in turn. Without it, rows draw generated episodes."""

    # info entries a trainer averages over finished episodes (per task) for its logs
    episode_stats = ("ik_failures", "base_collisions", "perfect")

    def __init__(self, cfg: MapMMConfig | None = None, episodes: list[MapEpisode] | None = None):
        self.cfg = cfg = cfg or MapMMConfig()
        self.task_names = MAPMM_TASK_NAMES
        index = [MAPMM_TASK_NAMES.index(t) for t in MAPMM_TASK_NAMES for _ in range(cfg.tasks.get(t, 0))]
        self.task_index = torch.tensor(index, dtype=torch.long)
        self.num_envs = n = len(index)
        self.num_subskills = len(MAPMM_TASK_NAMES) - 1
        self._row_task = [cfg.main_task if i == 0 else MAPMM_TASK_NAMES[i] for i in index]
        self.fixed_episodes = list(episodes) if episodes is not None else None
        if self.fixed_episodes is not None:
            if not self.fixed_episodes:
                raise ValueError("episodes: an empty list")
            if len(set(self._row_task)) != 1:
                raise ValueError("episodes: a fixed episode list plays on the rows of one task only, "
                                 f"not on {sorted(set(self._row_task))}")
            bad = [e.episode_id for e in self.fixed_episodes if e.task != self._row_task[0]]
            if bad:
                raise ValueError(f"episodes: {bad[0]!r} is not a {self._row_task[0]} episode")
        spaces = {k: gym.spaces.Box(-np.inf, np.inf, (d,), np.float32) for k, d in STATE_KEYS.items()}
        spaces["task_id"] = gym.spaces.Box(0.0, 1.0, (len(MAPMM_TASK_NAMES),), np.float32)
        spaces["local_map"] = gym.spaces.Box(0.0, 1.0, (1, MAP_CELLS, MAP_CELLS), np.float32)
        self.single_observation_space = gym.spaces.Dict(spaces)
        self.action_dim = 2 if cfg.action_mode == "ee" else 9
        spaces["prev_action"] = gym.spaces.Box(-np.inf, np.inf, (self.action_dim,), np.float32)
        self.single_observation_space = gym.spaces.Dict(spaces)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32)
        self.arm = shared_arm()
        self.q_carry = self.arm.carry_joints()
        self.mapper = LocalMapper(CANVAS)
        self._footprint = _footprint_offsets()
        h, w = grid_shape(CANVAS)
        self._grid_hw = (h, w)
        self.free = torch.zeros(n, 1, h, w)
        self.boxes = torch.zeros(n, MAX_BOXES, 5)
        self.obstacle = torch.zeros(n, MAX_BOXES, dtype=torch.bool)
        self.door = torch.zeros(n, 9)
        self.has_door = torch.zeros(n, dtype=torch.bool)
        self.door_angle = torch.zeros(n)
        g = 8
        self.goal_codes = torch.zeros(n, g, dtype=torch.long)
        self.goal_poses = torch.zeros(n, g, 7)
        self.near_points = torch.zeros(n, g, 2)
        self.goal_count = torch.ones(n, dtype=torch.long)
        self.goal_index = torch.zeros(n, dtype=torch.long)
        self.base = torch.zeros(n, 3)
        self.q = self.q_carry.expand(n, -1).clone()
        self.prev_action = torch.zeros(n, self.action_dim)
        self.ik_failures = torch.zeros(n, dtype=torch.long)
        self.base_collisions = torch.zeros(n, dtype=torch.long)
        self.stall = torch.zeros(n, dtype=torch.long)
        self.t = torch.zeros(n, dtype=torch.long)
        self.horizon = torch.zeros(n, dtype=torch.long)
        self.ep_return = torch.zeros(n)
        self.task_onehot = torch.eye(len(MAPMM_TASK_NAMES))[self.task_index]
        self.motion = MotionGenerator(n, 64, cfg.ee_speed, cfg.ee_angular_speed, cfg.dt)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.episodes: list[MapEpisode | None] = [None] * n
        self._plays = [0] * n
        self._episode_cache: OrderedDict[tuple, MapEpisode] = OrderedDict()
        self._prepared: OrderedDict[str, _Prepared] = OrderedDict()
        self._closed = False
        self._achieved = torch.zeros(n, 7)

    # -- episodes -------------------------------------------------------------------------------
    def _draw_episode(self, row: int) -> MapEpisode:
        if self.fixed_episodes is not None:
            eps = self.fixed_episodes
            ep = eps[(row + self.num_envs * self._plays[row]) % len(eps)]
            self._plays[row] += 1
            return ep
        task = self._row_task[row]
        idx = int(torch.randint(self.cfg.episode_pool, (1,), generator=self.gen))
        key = (task, idx)
        ep = self._episode_cache.get(key)
        if ep is None:
            ep = generate_episode(task, idx, self.cfg.episode_seed)
            self._episode_cache[key] = ep
            if len(self._episode_cache) > 4096:
                self._episode_cache.popitem(last=False)
        return ep

    def _prepare(self, ep: MapEpisode) -> _Prepared:
        p = self._prepared.get(ep.episode_id)
        if p is None:
            p = _Prepared(ep, CARRY_POSITION[2])
            self._prepared[ep.episode_id] = p
            if len(self._prepared) > 256:
                self._prepared.popitem(last=False)
        else:
            self._prepared.move_to_end(ep.episode_id)
        return p

    def _reset_rows(self, rows: torch.Tensor) -> None:
        for r in rows.nonzero().flatten().tolist():
            ep = self._draw_episode(r)
            self.episodes[r] = ep
            p = self._prepare(ep)
            self.free[r, 0] = p.free
            self.boxes[r] = p.boxes
            self.obstacle[r] = p.obstacle
            self.door[r] = p.door
            self.has_door[r] = p.has_door
            k = p.goal_codes.shape[0]
            if k > self.goal_codes.shape[1]:
                raise ValueError(f"episode {ep.episode_id}: {k} goals, at most {self.goal_codes.shape[1]}")
            self.goal_codes[r, :k] = p.goal_codes
            self.goal_poses[r, :k] = p.goal_poses
            self.near_points[r, :k] = p.near_points
            self.goal_count[r] = k
            self.base[r] = p.start
            self.q[r] = self.q_carry
            steps = self.cfg.max_episode_steps or int(math.ceil(p.path_length / (self.cfg.ee_speed * self.cfg.dt))) + 300 + self.cfg.head_start_steps
            self.horizon[r] = steps
        self.goal_index[rows] = 0
        self.door_angle[rows] = 0.0
        self.prev_action[rows] = 0.0
        self.ik_failures[rows] = 0
        self.base_collisions[rows] = 0
        self.stall[rows] = 0
        self.t[rows] = 0
        self.ep_return[rows] = 0.0
        # The desired pose starts at the achieved carry pose.
        pos, quat = self.arm.fk(self.q_carry[None])
        start_b = torch.cat([pos, quat], dim=-1)
        for r in rows.nonzero().flatten().tolist():
            p = self._prepare(self.episodes[r])
            start_w = self._to_world(self.base[r:r + 1], start_b)[0]
            self.motion.load(r, p.waypoints, p.goal_of, start_w)
        if self.cfg.open_from_grasp > 0:  # no draw otherwise: runs without it stay bit-identical
            for r in rows.nonzero().flatten().tolist():
                if self._row_task[r] == "open" and float(torch.rand(1, generator=self.gen)) < self.cfg.open_from_grasp:
                    self._start_at_grasp(r)
        self._update_achieved()

    def _start_at_grasp(self, r: int, tries: int = 20) -> bool:
        """Start open row `r` at its door_grasp goal: the gripper on the handle (door closed), the
        base where the arm reaches it comfortably — the gripper 0.6–0.8 m away, within ±30° of the
        heading, its yaw within ±25° of the base's — clear of the map and the leaf, the arm solved
        by the IK from the carry joints to well inside tolerance and free of collision. The
        episode then has its door_open goal left (the grasp bonus is not paid). False (the usual
        start kept) when no draw of `tries` works."""
        from .geometry import quat_to_matrix

        grasp = self.goal_poses[r, 0]
        rot = quat_to_matrix(grasp[None, 3:])[0]
        yaw = math.atan2(float(rot[1, 0]), float(rot[0, 0]))  # the gripper's heading (x axis) in the plane
        keep_base, keep_q = self.base[r].clone(), self.q[r].clone()
        for _ in range(tries):
            d, a, rho = (lo + (hi - lo) * float(torch.rand(1, generator=self.gen))
                         for lo, hi in ((0.6, 0.8), (-0.52, 0.52), (-0.44, 0.44)))
            heading = math.atan2(math.sin(yaw - rho), math.cos(yaw - rho))
            self.base[r] = torch.tensor([float(grasp[0]) - d * math.cos(heading + a),
                                         float(grasp[1]) - d * math.sin(heading + a), heading])
            if bool(self._base_collides()[r]):
                continue
            want = world_to_base(self.base[r:r + 1], grasp[None])
            q, pos_err, rot_err, _ = self.arm.solve(want[:, :3], want[:, 3:], self.q_carry[None], iters=40,
                                                    tol_pos=1e-4, tol_rot=1e-4)
            if float(pos_err[0]) > 0.005 or float(rot_err[0]) > 1e-3:
                continue
            q_all = self.q.clone()
            q_all[r] = q[0]
            if bool(self._arm_collides(q_all)[r]):
                continue
            self.q[r] = q[0]
            self.goal_index[r] = 1
            m = self.motion
            m.cursor[r] = int((m.goal_of[r] == 1).nonzero()[0])
            m.desired[r] = grasp
            m.velocity[r] = 0.0
            return True
        self.base[r], self.q[r] = keep_base, keep_q
        return False

    @staticmethod
    def _to_world(base, pose_b):
        from .geometry import base_to_world

        return base_to_world(base, pose_b)

    def _update_achieved(self) -> None:
        pos, quat = self.arm.fk(self.q)
        self._achieved = torch.cat([pos, quat], dim=-1)  # base frame

    # -- the interface -----------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> dict[str, torch.Tensor]:
        self._check_open()
        if seed is not None:
            self.gen.manual_seed(seed)
            self._plays = [0] * self.num_envs
        self._reset_rows(torch.ones(self.num_envs, dtype=torch.bool))
        return self._observe()

    def step(self, action):
        self._check_open()
        action = torch.as_tensor(action, dtype=torch.float32)
        if action.shape != (self.num_envs, self.action_dim):
            raise ValueError(f"step(): action shape {tuple(action.shape)}, expected {(self.num_envs, self.action_dim)}")
        if not torch.isfinite(action).all():
            env, dim = torch.nonzero(~torch.isfinite(action))[0].tolist()
            name = ("forward velocity", "yaw rate", *(f"arm joint {k} velocity" for k in range(7)))[dim]
            raise ValueError(f"step(): non-finite action {float(action[env, dim])} at env {env}, dim {dim} ({name})")
        a = action.clamp(-1.0, 1.0)
        cfg, rc = self.cfg, self.cfg.reward
        n = self.num_envs
        rows = torch.arange(n)

        # 1. Base: integrate the command (midpoint heading).
        v, w = a[:, 0] * cfg.base_speed, a[:, 1] * cfg.base_yaw_rate
        mid = self.base[:, 2] + 0.5 * w * cfg.dt
        self.base = torch.stack([self.base[:, 0] + v * mid.cos() * cfg.dt, self.base[:, 1] + v * mid.sin() * cfg.dt,
                                 wrap_angle(self.base[:, 2] + w * cfg.dt)], dim=1)
        # 2. End-effector motion generator.
        goal_before = self.goal_index.clone()
        self.motion.step(active=self.t >= cfg.head_start_steps)
        desired_b = world_to_base(self.base, self.motion.desired)
        # 3. IK from the current joints; reject solutions in collision.
        if cfg.action_mode == "ee":
            q_new, _, _, ok = self.arm.solve(desired_b[:, :3], desired_b[:, 3:], self.q, iters=cfg.ik_iters)
        else:  # End-to-End: the policy's joint velocities, within the joint limits
            q_new = (self.q + a[:, 2:] * cfg.joint_speed * cfg.dt).clamp(self.arm.lower, self.arm.upper)
            ok = torch.ones(n, dtype=torch.bool)
        arm_hit = self._arm_collides(q_new)
        accept = ok & ~arm_hit
        self.q = torch.where(accept.unsqueeze(1), q_new, self.q)
        self._update_achieved()
        miss_d = (self._achieved[:, :3] - desired_b[:, :3]).norm(dim=-1)
        miss_r = rotation_error(self._achieved[:, 3:], desired_b[:, 3:])
        if cfg.action_mode == "joint":  # the same tolerance the IK's failure rule uses
            accept = accept & (miss_d <= IK_POS_TOL) & (miss_r <= IK_ROT_TOL)
        ik_failure = ~accept
        # 4. The door follows the gripper while it is being opened.
        code = self.goal_codes[rows, self.goal_index]
        opening = self.has_door & (code == GOAL_NAMES.index("door_open")) & accept
        if opening.any():
            self._follow_door(opening)
        # 5. Base collision: footprint over occupied cells or the door leaf.
        base_hit = self._base_collides()
        # 6. Goals.
        at_goal = self.motion.at_goal_waypoint()
        reached = at_goal & accept & (miss_d < GOAL_REACHED_POS) & (miss_r < GOAL_REACHED_ROT)
        self.goal_index = self.goal_index + reached.long()
        success = self.goal_index >= self.goal_count
        self.motion.advance(reached & ~success)
        self.stall = torch.where(at_goal & ~reached, self.stall + 1, torch.zeros_like(self.stall))
        self.goal_index = self.goal_index.clamp(max=self.goal_count - 1) * (~success) + self.goal_count * success
        # 7. Counters, reward, termination.
        self.ik_failures += ik_failure.long()
        self.base_collisions += base_hit.long()
        ik_pen = (rc.ik_scale * ((miss_d / rc.ik_pos_norm) ** 2 + (miss_r / rc.ik_rot_norm) ** 2)).clamp(max=rc.ik_cap)
        smooth = rc.smoothness * (a - self.prev_action).square().sum(-1)
        door_goal = torch.isin(self.goal_codes[rows, goal_before.clamp(max=self.goal_codes.shape[1] - 1)],
                               torch.tensor([GOAL_NAMES.index("door_grasp"), GOAL_NAMES.index("door_open")]))
        goal_bonus = rc.goal * reached.float()
        base_r = -rc.collision * base_hit.float() - ik_pen - smooth + rc.success * success.float()
        reward = base_r + goal_bonus
        # SPD's R: Task 1's reward function, which pays nothing for a door — neither a door goal's
        # bonus nor the success that completes one (the open sub-skill's) — on every row; what the
        # door adds is R⁺. Rows without door goals (Task 1, navigate, avoid, pick, place): R = reward.
        door_pay = (goal_bonus + rc.success * success.float()) * door_goal.float()
        prior_reward = reward - door_pay
        terminated = success | (self.ik_failures >= FAILURE_LIMIT) | (self.base_collisions >= FAILURE_LIMIT) | (self.stall >= STALL_STEPS)
        self.t += 1
        self.ep_return += reward
        truncated = (self.t >= self.horizon) & ~terminated
        done = terminated | truncated
        self.prev_action = a.clone()
        info = {
            "success": success.clone(), "relevance": self.stage_relevance(), "prior_reward": prior_reward,
            "episode_return": self.ep_return.clone(), "episode_length": self.t.clone(),
            "episode_success": success.clone(),
            "ik_failures": self.ik_failures.clone(), "base_collisions": self.base_collisions.clone(),
            "ik_failure": ik_failure, "base_collision": base_hit,
            "perfect": success & (self.ik_failures == 0) & (self.base_collisions == 0),
            "goal_index": self.goal_index.clone(), "door_angle": self.door_angle.clone(),
        }
        if done.any():
            info["final_obs"] = self._observe()
            self._reset_rows(done)
        return self._observe(), reward, terminated, truncated, info

    def close(self) -> None:
        self._closed = True

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("MapMMVecEnv: step()/reset() after close()")

    # -- pieces -----------------------------------------------------------------------------------
    def _arm_collides(self, q: torch.Tensor) -> torch.Tensor:
        pts_b = self.arm.arm_collision_points(q)  # (N, S, 3)
        pts = points_base_to_world(self.base, pts_b)
        rad = self.arm.sphere_radius  # (S,)
        b = self.boxes  # (N, K, 5)
        d = (pts[:, :, None, :2] - b[:, None, :, :2]).abs() - b[:, None, :, 2:4]
        dxy = d.clamp_min(0.0)
        dz = (pts[:, :, None, 2] - b[:, None, :, 4]).clamp_min(0.0)
        dist = (dxy.square().sum(-1) + dz.square()).sqrt()  # (N, S, K)
        # The door leaf is not an obstacle box: the gripper holds its handle, and the leaf is
        # checked against the base and drawn into the map only.
        return (dist < rad[None, :, None]).any(-1).any(-1)

    def _leaf_segments(self) -> torch.Tensor:
        d = self.door
        yaw = d[:, 4] + d[:, 5] * self.door_angle
        x0, y0 = d[:, 0], d[:, 1]
        return torch.stack([x0, y0, x0 + d[:, 2] * yaw.cos(), y0 + d[:, 2] * yaw.sin()], dim=1)

    def _follow_door(self, rows: torch.Tensor) -> None:
        d = self.door
        grip = points_base_to_world(self.base, self._achieved[:, None, :3])[:, 0]
        polar = torch.atan2(grip[:, 1] - d[:, 1], grip[:, 0] - d[:, 0])
        offset = torch.atan2(d[:, 8], d[:, 7])
        angle = wrap_angle(d[:, 5] * (polar - d[:, 4])) - offset
        angle = torch.minimum(angle.clamp_min(0.0), d[:, 6])
        self.door_angle = torch.where(rows, angle, self.door_angle)

    def _base_collides(self) -> torch.Tensor:
        h, w = self._grid_hw
        pts = self.base[:, None, :2] + self._footprint[None]  # (N, P, 2)
        ix = (pts[..., 0] / GRID_RES).floor().long()
        iy = (pts[..., 1] / GRID_RES).floor().long()
        inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        flat = self.free.view(self.num_envs, -1)
        idx = (iy.clamp(0, h - 1) * w + ix.clamp(0, w - 1))
        free = flat.gather(1, idx) > 0.5
        hit = (~(free & inside)).any(-1)
        if self.has_door.any():
            seg = self._leaf_segments()
            dl = _point_segment_distance(self.base[:, None, 0], self.base[:, None, 1], seg)[:, 0]
            hit |= self.has_door & (dl < BASE_RADIUS + self.door[:, 3] / 2)
        return hit

    def stage_relevance(self) -> torch.Tensor:
        """The stage oracle w_i(s) (N, sub-skills), one-hot on main rows, zero on sub-skill rows (privileged)."""
        rows = torch.arange(self.num_envs)
        gi = self.goal_index.clamp(max=self.goal_count - 1)
        code = self.goal_codes[rows, gi]
        near_pt = self.near_points[rows, gi]
        dist = (self.base[:, :2] - near_pt).norm(dim=-1)
        b = self.boxes
        dxy = ((self.base[:, None, :2] - b[..., :2]).abs() - b[..., 2:4]).clamp_min(0).norm(dim=-1)
        obstacle_near = ((dxy < 1.0) & self.obstacle).any(-1)
        names = list(MAPMM_TASK_NAMES[1:])
        nav = torch.where(obstacle_near, names.index("avoid"), names.index("navigate"))
        is_door = (code == GOAL_NAMES.index("door_grasp")) | (code == GOAL_NAMES.index("door_open"))
        stage = torch.where(is_door, torch.where(dist < 2.5, names.index("open"), nav),
                            torch.where(dist < 1.6, torch.where(code == GOAL_NAMES.index("place"), names.index("place"),
                                                                names.index("pick")), nav))
        rel = torch.nn.functional.one_hot(stage, self.num_subskills).float()
        return rel * (self.task_index == 0).unsqueeze(1)

    def _observe(self) -> dict[str, torch.Tensor]:
        rows = torch.arange(self.num_envs)
        desired_b = world_to_base(self.base, self.motion.desired)
        gi = self.goal_index.clamp(max=self.goal_count - 1)
        goal_b = world_to_base(self.base, self.goal_poses[rows, gi])
        c, s = self.base[:, 2].cos(), self.base[:, 2].sin()
        vel = self.motion.velocity
        if self.cfg.scaled_velocity_obs:
            vel = torch.cat([vel[:, :3] / self.cfg.ee_speed, vel[:, 3:] / self.cfg.ee_angular_speed], dim=1)

        def rot(v):
            return torch.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]], dim=1)

        if self.has_door.any():
            leaf = torch.where(self.has_door.unsqueeze(1), self._leaf_segments(), torch.full((self.num_envs, 4), 1e4))
            local = self.mapper(self.free, self.base, leaf, self.door[:, 3] / 2)
        else:
            local = self.mapper(self.free, self.base)
        return {
            "joints": self.arm.normalized_joints(self.q),
            "prev_action": self.prev_action.clone(),
            "ee_pose": _std_quat(self._achieved.clone()),
            "ee_velocity": torch.cat([rot(vel[:, :3]), rot(vel[:, 3:])], dim=1),
            "desired_pose": _std_quat(desired_b),
            "goal_pose": _std_quat(goal_b),
            "task_id": self.task_onehot.clone(),
            "local_map": local,
        }

    def flat_mirror(self, layout):
        """The left-right mirror on flat observations of `layout` and on actions (`symmetry.py`),
        for SAC's mirror augmentation."""
        from .symmetry import FlatMirror

        return FlatMirror(layout, self.action_dim, len(MAPMM_TASK_NAMES))

    # -- for the reference policy, pictures and tests (privileged) ----------------------------------
    def desired_world(self) -> torch.Tensor:
        return self.motion.desired.clone()

    def achieved_world(self) -> torch.Tensor:
        from .geometry import base_to_world

        return base_to_world(self.base, self._achieved)


def _std_quat(pose: torch.Tensor) -> torch.Tensor:
    q = pose[:, 3:7]
    pose[:, 3:7] = torch.where(q[:, :1] < 0, -q, q)
    return pose


def _point_segment_distance(px: torch.Tensor, py: torch.Tensor, seg: torch.Tensor) -> torch.Tensor:
    """px, py: (N, P); seg: (N, 4) → (N, P)."""
    x0, y0, x1, y1 = (seg[:, k, None] for k in range(4))
    dx, dy = x1 - x0, y1 - y0
    t = (((px - x0) * dx + (py - y0) * dy) / (dx * dx + dy * dy).clamp_min(1e-12)).clamp(0, 1)
    return torch.hypot(px - (x0 + t * dx), py - (y0 + t * dy))


def make_mapmm_env(cfg: MapMMConfig | None = None, episodes: list[MapEpisode] | None = None) -> MapMMVecEnv:
    return MapMMVecEnv(cfg, episodes)


__all__ = ["MapMMConfig", "MapMMVecEnv", "make_mapmm_env", "STATE_KEYS", "GENERATED_TASKS", "quat_from_yaw"]
