"""The oracle expert: a scripted policy with privileged state, acting through the 10-dim action.

No teleporting: every motion is produced by the same actions a learned policy sends.
  * base: an A* path on the scene's occupancy grid (`scenes/occupancy.py`) to a standing cell in
    front of what is to be manipulated, followed by pure pursuit (turn toward a look-ahead point,
    drive when roughly facing it), then a turn to face the target;
  * arm: position IK (`arm_ik.py`, pytorch_kinematics) along straight Cartesian segments in the
    base frame — tucked → a ready pose high in front → in front of the target → the target —
    executed as joint-delta actions;
  * grasp: the magic grasp of the env (grasp action +1 / −1);
  * drawers: grasp the handle, back the base straight out along the drawer's axis;
  * fridge doors: grasp the handle and swing it along its arc with the arm while the base backs
    away, then push it further open from the inside of its free edge.
The script is a generator of actions; `act(obs)` returns its next action. Each sub-skill task is
solved by the part of the script that matches it.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ..envs.base import OPEN_FRACTION
from ..envs.frames import to_frame, wrap_angle
from ..envs.navigation import cell_centers, standing_cells
from ..envs.robot import ARM_REST
from ..scenes.builder import link_open_aabb
from ..scenes.occupancy import OccupancyGrid
from ..scenes.spec import local_rect_aabb
from .arm_ik import ArmIK, joint_step_action
from .arm_plan import LEVEL_SEED, WRIST_TO_GRIPPER, ArmPlanner, scene_boxes

READY = torch.tensor([0.30, 0.0, 1.10])  # gripper, base frame: high in front, clear of furniture tops
STAND_DIST = (0.55, 0.8)  # preferred base-centre → target distances when manipulating
MAX_ARM_STEPS = 60  # per arm segment
# Yaw-rate gains (rad/s per rad of heading error). The base follows its velocity command within a
# step, without overshoot even at 8: a 90° turn in place takes 14 steps at 6 (28 at 2.5).
TURN_GAIN = 6.0
TURN_GAIN_FOLLOW = 4.0
# Drives longer than this (m, to the standing cell) tuck the arm first; a shorter one keeps it
# unfolded (unless beside an open fridge door), as tucking and unfolding again cost ~140 steps of
# the arm's slow joints.
TUCK_DRIVE = 1.2
STUCK_MARGIN = 0.12  # m an open drawer/door grows by in each replan after the base got stuck
# Release when the object's centre is this close to the goal (m); the task's threshold is 0.15, the
# rest is margin for the object settling after release.
PLACE_TOL = 0.10
# Under a shelf board (anything this close above the object or goal, m) the gripper reaches in level,
# entering horizontally below the board: from above, the wrist does not fit into the gap.
LEVEL_CLEARANCE = 0.6
LEVEL_STANDOFF = 0.07  # a level gripper stops this far before the object's centre (grasp radius: 0.15)
LEVEL_ENTRY = 0.25  # the level entry starts this far before its end
LEVEL_LIFT = 0.04  # a level pick lifts the object this much before sliding it out


def _stand_distance(height: float) -> float:
    """Preferred base → target distance: closer for low and high targets, which the arm reaches less far."""
    return 0.5 if height < 0.6 or height > 1.15 else 0.62


def _action(arm=None, forward=0.0, turn=0.0, grasp=0.0) -> np.ndarray:
    a = np.zeros(10, np.float32)
    if arm is not None:
        a[:7] = arm
    a[7], a[8], a[9] = forward, turn, grasp
    return a


class OracleExpert:
    """Scripted expert for one single-env task (an `HPDGymEnv` from `make_env`)."""

    def __init__(self, env, ik: ArmIK | None = None):
        self.env = env
        self.ik = ik or ArmIK()
        self.planner = ArmPlanner(self.ik)
        # Ready pose: gripper high in front (upper arm raised), from a raised seed posture.
        raised = torch.tensor([[0.0, -0.9, 0.0, 1.4, 0.0, 1.0, 0.0]])
        self.ready_q, _ = self.planner.solve(READY.clone(), raised, raised)
        self._gen = None
        self.failure: str | None = None  # why the script gave up, if it did

    # -- policy interface --------------------------------------------------------------------
    def reset(self) -> None:
        self.failure = None
        self._gen = self._script()

    def act(self, obs=None) -> np.ndarray:
        if self._gen is None:
            self.reset()
        try:
            return next(self._gen)
        except StopIteration:
            self._gen = self._idle()
            return next(self._gen)

    def _idle(self):
        while True:
            yield _action(grasp=self._hold())

    # -- privileged state --------------------------------------------------------------------
    @property
    def u(self):
        return self.env.unwrapped

    @property
    def priv(self):
        """The privileged simulator state the expert plans with (`envs/privileged.py`)."""
        return self.u.privileged(0)

    def _base(self):
        p = self.u.agent.base_link.pose
        yaw = float(2 * math.atan2(float(p.q[0, 3]), float(p.q[0, 0])))
        return float(p.p[0, 0]), float(p.p[0, 1]), yaw

    def _arm_q(self) -> torch.Tensor:
        return self.priv.arm_qpos()

    def _tcp_base(self) -> torch.Tensor:
        return to_frame(self.u.agent.base_link.pose, self.u.agent.tcp.pose.p)[0]

    def _to_base(self, p_world) -> torch.Tensor:
        p = torch.as_tensor(p_world, dtype=torch.float32).reshape(1, 3)
        return to_frame(self.u.agent.base_link.pose, p)[0]

    def _holding(self) -> bool:
        return self.priv.held is not None

    def _hold(self) -> float:
        return 1.0 if self._holding() else 0.0

    def _grid(self, extra=()) -> OccupancyGrid:
        spec = self.priv.scene
        if not extra:
            return self.priv.grid()
        # An open container: its body stands where it stands, its open drawer/door is `extra`.
        c = self.priv.container
        body = {}
        if c is not None:
            rec = spec.receptacle(c["rid"])
            xs = [v for p in rec.parts for v in (p.center[0] - p.half_size[0], p.center[0] + p.half_size[0])]
            ys = [v for p in rec.parts for v in (p.center[1] - p.half_size[1], p.center[1] + p.half_size[1])]
            body[rec.id] = local_rect_aabb(rec.pose, (min(xs), min(ys), max(xs), max(ys)))
        return OccupancyGrid(spec, extra_obstacles=extra, footprints=body)

    # -- the script ----------------------------------------------------------------------------
    def _script(self):
        task = self.priv.task
        if task == "navigate":
            yield from self._navigate_to(self.priv.nav_target)
            return
        if task == "pick":
            yield from self._pick(at_start=True)
            return
        if task == "place":
            yield from self._place(at_start=True)
            return
        if task == "open":
            c = self.priv.container
            yield from self._open(c["rid"], c["link"])
            return
        ep = self.priv.episode
        if ep.container is not None:
            yield from self._open(ep.container.receptacle, ep.container.link)
            if self.failure:
                return
        yield from self._pick()
        if self.failure:
            return
        yield from self._place()

    # -- base motion ---------------------------------------------------------------------------
    def _stand_cell(self, point, extra=(), dist=STAND_DIST, normal=None, prefer=0.65):
        """A free standing cell near `point`, reachable from the base, preferring `prefer` m and `normal`."""
        grid = self._grid(extra)
        x, y, _ = self._base()
        label = grid.component(x, y)
        for lo, hi in (dist, (0.45, 0.95), (0.4, 1.3)):
            cells = standing_cells(grid, point, reach=hi, min_dist=lo)
            if label:
                cells = cells[grid.labels[cells[:, 0], cells[:, 1]] == label] if len(cells) else cells
            if len(cells):
                break
        else:
            return None
        c = cell_centers(grid, cells)
        d = np.hypot(c[:, 0] - point[0], c[:, 1] - point[1])
        cost = np.abs(d - prefer)
        if normal is not None:  # prefer standing squarely in front of the receptacle
            v = (c - np.asarray(point[:2])) / d[:, None]
            cost += 0.8 * (1.0 - v @ np.asarray(normal))
        return tuple(c[int(np.argmin(cost))]), grid

    def _distance_to_stand(self, point, extra=(), normal=None, prefer=0.65) -> float:
        """How far the base is from the standing cell it would drive to (inf if there is none)."""
        found = self._stand_cell(point, extra, normal=normal, prefer=prefer)
        if found is None:
            return math.inf
        x, y, _ = self._base()
        return math.hypot(found[0][0] - x, found[0][1] - y)

    def _navigate_to(self, point, extra=(), normal=None, face=True, prefer=0.65):
        """Drive to a standing cell near `point` (x, y) and face it.

        If the base gets stuck on the way (the tucked upper arm, which overhangs the base's
        footprint, catches an open door's edge), back off and plan again with the open
        drawer/door `extra` grown by STUCK_MARGIN per try."""
        for attempt in range(3):
            grow = attempt * STUCK_MARGIN
            grown = tuple((r[0] - grow, r[1] - grow, r[2] + grow, r[3] + grow) for r in extra)
            found = self._stand_cell(point, grown, normal=normal, prefer=prefer)
            if found is None:
                if attempt:  # the margin closed the way: keep to the last plan's failure
                    break
                self.failure = "no_standing_cell"
                return
            goal, grid = found
            x, y, _ = self._base()
            start = (x, y)
            if not grid.is_free(x, y):  # pressed against something: plan from the nearest free cell
                cells = grid.free_cells_in((x - 0.4, y - 0.4, x + 0.4, y + 0.4))
                if len(cells):
                    cc = cell_centers(grid, cells)
                    start = tuple(cc[int(np.argmin(np.hypot(cc[:, 0] - x, cc[:, 1] - y)))])
            path = grid.path(start, goal)
            if path is None:
                if attempt:
                    break
                self.failure = "no_path"
                return
            if (yield from self._follow(path)) != "stuck":
                break
            yield from self._drive(-0.15, speed=0.2)
        if face:
            yield from self._turn_to(math.atan2(point[1] - self._base()[1], point[0] - self._base()[0]))

    def _follow(self, path, lookahead=0.35, tol=0.08, max_steps=1200):
        """Pure pursuit along `path`; returns "stuck" if the base has not moved 3 cm in 30 steps."""
        pts = np.asarray(path)
        k = 0
        trail = []
        for _ in range(max_steps):
            x, y, yaw = self._base()
            d = np.hypot(pts[:, 0] - x, pts[:, 1] - y)
            k = max(k, int(np.argmin(d[k:])) + k)
            if d[-1] < tol:
                return "arrived"
            trail.append((x, y, yaw))
            if len(trail) > 30:
                x0, y0, yaw0 = trail[-31]
                if math.hypot(x - x0, y - y0) < 0.03 and abs(float(wrap_angle(torch.tensor(yaw - yaw0)))) < 0.1:
                    return "stuck"
            ahead = k
            while ahead < len(pts) - 1 and d[ahead] < lookahead:
                ahead += 1
            tx, ty = pts[ahead]
            err = float(wrap_angle(torch.tensor(math.atan2(ty - y, tx - x) - yaw)))
            turn = float(np.clip(TURN_GAIN_FOLLOW * err / math.pi, -1, 1))
            remaining = float(np.sum(np.hypot(*np.diff(pts[k:], axis=0).T))) if k < len(pts) - 1 else float(d[-1])
            # Fast on long straight stretches, slow when turning or arriving.
            fwd = float(np.clip(remaining * 1.2, 0.15, 1.0)) * max(0.0, 1.0 - abs(err) / 0.7)
            yield _action(arm=self._hold_arm(), forward=fwd, turn=turn, grasp=self._hold())
        self.failure = self.failure or "navigation_timeout"
        return "timeout"

    def _turn_to(self, yaw_goal, tol=0.04, max_steps=120):
        for _ in range(max_steps):
            err = float(wrap_angle(torch.tensor(yaw_goal - self._base()[2])))
            if abs(err) < tol:
                return
            yield _action(arm=self._hold_arm(), turn=float(np.clip(TURN_GAIN * err / math.pi, -1, 1)), grasp=self._hold())

    def _drive(self, distance, speed=0.25):
        """Straight line, backwards if negative (used to pull drawers)."""
        x0, y0, _ = self._base()
        for _ in range(int(abs(distance) / (speed * 0.05)) + 40):
            x, y, _ = self._base()
            if math.hypot(x - x0, y - y0) >= abs(distance) - 0.01:
                return
            yield _action(arm=self._hold_arm(), forward=math.copysign(speed, distance), grasp=self._hold())

    def _hold_arm(self):
        """Arm action that keeps the current joint targets (zero deltas)."""
        return np.zeros(7, np.float32)

    # -- arm motion ----------------------------------------------------------------------------
    def _arm_to_q(self, q_goal: torch.Tensor, grasp: float, tol=0.015, max_steps=MAX_ARM_STEPS):
        for _ in range(max_steps):
            q = self._arm_q()
            if float((q - q_goal).abs().max()) < tol:
                return True
            yield _action(arm=joint_step_action(q, q_goal)[0].numpy(), grasp=grasp)
        return False

    def _arm_follow(self, waypoints, grasp: float, tol: float = 0.05, max_steps: int = 8):
        """Through the waypoints; a tighter `tol` follows the path itself rather than cutting corners."""
        for q in waypoints[:-1]:
            yield from self._arm_to_q(q, grasp, tol=tol, max_steps=max_steps)
        if waypoints:
            yield from self._arm_to_q(waypoints[-1], grasp, tol=0.01, max_steps=40)

    def _joint_path(self, q_goal: torch.Tensor, n: int = 8):
        q0 = self._arm_q()
        return [q0 + (q_goal - q0) * (k / n) for k in range(1, n + 1)]

    def _unfold(self, grasp: float):
        """Arm to the ready pose (high in front) in joint space, if it is not there yet."""
        if float((self._arm_q() - self.ready_q).abs().max()) > 0.05:
            yield from self._arm_follow(self._joint_path(self.ready_q), grasp)

    def _tuck(self, grasp: float):
        """Arm to the tucked rest pose by way of the ready pose (a low reach never sweeps straight
        through the furniture); nothing to do if it is tucked already (the PD-driven arm turns only
        ~0.04 rad per step, so a needless unfold-and-tuck costs ~140 of the 1500 steps)."""
        rest = torch.tensor([ARM_REST])
        if float((self._arm_q() - rest).abs().max()) < 0.05:
            return
        yield from self._unfold(grasp)
        yield from self._arm_follow(self._joint_path(rest), grasp)

    def _boxes(self):
        return scene_boxes(self.priv.scene, self.priv.receptacle_qpos())

    def _reach(self, point_world, grasp: float, approach: float = 0.12, level: bool = False, standoff: float = 0.0):
        """Ready pose → a collision-checked approach (from the front, higher, or from above) → the point.

        `point_world` may be a callable (asked after the arm unfolded). `level`: first try a level
        gripper entering horizontally (under a shelf board), stopping `standoff` short of the point."""
        yield from self._unfold(grasp)
        where = point_world if callable(point_world) else (lambda: point_world)
        if level:  # unfolding can turn the base a little; a level entry must point at the target
            p = where()
            yield from self._turn_to(math.atan2(float(p[1]) - self._base()[1], float(p[0]) - self._base()[0]))
        target = self._to_base(where())
        horiz = target.clone()
        horiz[2] = 0.0
        d = horiz / max(float(torch.linalg.norm(horiz)), 1e-6)
        if level:
            target = target - standoff * d
        self._level_entry = None
        kind, path, entry = self._plan_reach(target, d, approach, level)
        self._last_path = path
        if kind == "level":
            self._level_entry = entry
            yield from self._arm_follow(path, grasp, tol=0.02, max_steps=20)
        else:
            yield from self._arm_follow(path, grasp)
        return float(torch.linalg.norm(self._tcp_base() - target)) < 0.06

    def _plan_reach(self, target, d, approach: float, level: bool):
        """The arm path of `_reach`: a level entry (if asked), else the best of three approaches.
        Planned with the roll joints held first (the expert's certified postures); only if neither
        succeeds, planned again with them free (ArmIK.bounds), e.g. for a high shelf board.
        Returns ("level" | "path", waypoints, level entry waypoints or None)."""
        lift = torch.tensor([0.0, 0.0, 1.0])
        options = [[target - approach * d + 0.06 * lift, target],
                   [target - approach * d + 0.16 * lift, target],
                   [target + 0.18 * lift, target]]
        q0, base, boxes = self._arm_q(), self._base(), self._boxes()
        first = None
        for free in (False, True):
            with self.planner.rolls_free(free):
                if level:
                    entry, inner, hits, res = self.planner.level_path(q0, target - LEVEL_ENTRY * d, target, base, boxes)
                    if hits == 0 and res < 0.03:
                        return "level", entry + inner, entry
                path, hits, res = self.planner.best_path(q0, options, base, boxes, [self.ready_q, self.ready_q * 0.5])
            if hits == 0 and res <= 0.03:
                return "path", path, None
            first = first or path
        return "path", first, None

    def _reach_closer(self, point_world, grasp: float, tol: float, measure=None, tries: int = 3, level=False,
                      standoff: float = 0.0):
        """Reach; if still farther than `tol` (gripper, or `measure()`), back out, step the base closer, retry.

        `point_world` may be a callable giving the current target: a ball in a drawer that has
        just been pulled out, or nudged by a first attempt, keeps rolling, and each attempt must
        aim where it is now."""
        where = point_world if callable(point_world) else (lambda: point_world)
        for attempt in range(tries):
            yield from self._reach(where, grasp, level=level, standoff=standoff)
            err = measure() if measure else float(torch.linalg.norm(self.u.agent.tcp.pose.p[0] - where()))
            if err <= tol or attempt == tries - 1:
                return err <= tol
            yield from self._retract(grasp)
            p = where()
            yield from self._turn_to(math.atan2(float(p[1]) - self._base()[1], float(p[0]) - self._base()[0]))
            yield from self._drive(min(0.15, err), speed=0.15)
        return False

    def _retract_level(self, grasp: float):
        """After a level pick: lift a little, slide straight out level, back the base until the held
        object is out from under the board (the arm cannot pull it that far), then back along the entry."""
        q = self._arm_q()
        grip = self.ik.forward(q)[0]
        back = self.planner.wrist_position(q) - grip
        back[2] = 0.0
        back = back / max(float(torch.linalg.norm(back)), 1e-6)
        up = grip + torch.tensor([0.0, 0.0, LEVEL_LIFT])
        scene = dict(base_pose=self._base(), boxes=self._boxes(), wrist_offset=WRIST_TO_GRIPPER * back)
        lift, _ = self.planner.line(q, up, LEVEL_SEED, **scene)
        slide, _ = self.planner.line(lift[-1], up + LEVEL_ENTRY * back, LEVEL_SEED, **scene)
        yield from self._arm_follow(lift + slide, grasp, tol=0.02, max_steps=20)
        x, y, yaw = self._base()
        out = self._exit_distance(self.priv.target_position(), (-math.cos(yaw), -math.sin(yaw)))
        if out > 0:
            yield from self._drive(-(out + 0.08), speed=0.2)
        # Raise the whole arm first, then fold to the ready pose: straight back along the entry the
        # gripper turns to point at the body and the held object jams against the torso.
        raised = self._arm_q().clone()
        raised[0, 1] = self.ready_q[0, 1]
        yield from self._arm_follow(self._joint_path(raised), grasp)
        yield from self._arm_follow(self._joint_path(self.ready_q), grasp)

    def _exit_distance(self, point_world, direction) -> float:
        """How far `point_world` must move along `direction` (unit, x-y) to leave the footprint of
        every box that covers it from above (0 if none does)."""
        p = np.asarray(point_world, dtype=np.float32)
        u = np.asarray(direction, dtype=np.float32)
        b = self._boxes()
        over = ((b[:, 0] <= p[0]) & (p[0] <= b[:, 3]) & (b[:, 1] <= p[1]) & (p[1] <= b[:, 4])
                & (b[:, 2] > p[2]) & (b[:, 2] < p[2] + LEVEL_CLEARANCE))
        dist = 0.0
        for box in b[over]:
            t = [((box[3 + k] if u[k] > 0 else box[k]) - p[k]) / u[k] for k in range(2) if abs(u[k]) > 1e-6]
            dist = max(dist, min(t))
        return dist

    def _retract(self, grasp: float):
        """Back along the last approach path to the ready pose."""
        path = getattr(self, "_last_path", None) or []
        yield from self._arm_follow(list(reversed(path))[::2] + [self.ready_q], grasp)

    # -- skills --------------------------------------------------------------------------------
    def _front_normal(self, rid):
        yaw = self.priv.scene.receptacle(rid).pose[2]
        return (math.cos(yaw), math.sin(yaw))

    def _pick(self, at_start: bool = False):
        obj = self.priv.target_position().clone()
        rid = self.priv.episode.target.receptacle
        rec = self.priv.scene.receptacle(rid)
        normal = self._front_normal(rid) if rec.access == "front" else None
        prefer = _stand_distance(float(obj[2]))
        open_parts = self._open_obstacles()
        gap = self._distance_to_stand(obj[:2].tolist(), open_parts, normal, prefer)
        if gap < 0.08:
            yield from self._turn_to(math.atan2(float(obj[1]) - self._base()[1], float(obj[0]) - self._base()[0]))
        else:
            # A real drive, or any move next to an open fridge door (an unfolded arm turning
            # in place sweeps into it), tucks the arm; other short ones keep it where it is.
            beside_door = rec.kind == "fridge" and bool(open_parts)
            if gap > TUCK_DRIVE or (gap > 0.6 and beside_door):
                yield from self._tuck(grasp=0.0)
            # Asked again: the tuck may have nudged the door.
            yield from self._navigate_to(obj[:2].tolist(), extra=self._open_obstacles(), normal=normal, prefer=prefer)
        if self.failure:
            return
        # Level under a board: just above the object's centre, LEVEL_STANDOFF short of it (no push).
        level = self._under_board(obj)
        above = torch.tensor([0.0, 0.0, 0.03 if level else 0.05])
        yield from self._reach_closer(lambda: self.priv.target_position() + above, grasp=0.0, tol=0.10, level=level,
                                      standoff=LEVEL_STANDOFF if level else 0.0)
        yield _action(grasp=1.0)
        held = self.priv.held
        if held is None or held.name != "target":
            self.failure = "grasp_missed"
            if held is not None:
                yield _action(grasp=-1.0)
            return
        if self._level_entry is not None:
            yield from self._retract_level(grasp=1.0)
            return
        up = self._tcp_base() + torch.tensor([0.0, 0.0, 0.10])
        path, _ = self.planner.line(self._arm_q(), up, self.ready_q)
        yield from self._arm_follow(path, grasp=1.0)
        yield from self._retract(grasp=1.0)

    def _under_board(self, point_world) -> bool:
        """Whether a board (any scene box) covers `point_world` within LEVEL_CLEARANCE above it."""
        p = np.asarray(point_world, dtype=np.float32)
        b = self._boxes()
        over = ((b[:, 0] <= p[0]) & (p[0] <= b[:, 3]) & (b[:, 1] <= p[1]) & (p[1] <= b[:, 4])
                & (b[:, 2] > p[2]) & (b[:, 2] < p[2] + LEVEL_CLEARANCE))
        return bool(over.any())

    def _place(self, at_start: bool = False):
        goal = torch.tensor(self.priv.episode.goal.position, dtype=torch.float32)
        rid = self.priv.episode.goal.receptacle
        rec = self.priv.scene.receptacle(rid)
        normal = self._front_normal(rid) if rec.access == "front" else None
        yield from self._unfold(grasp=1.0)
        yield from self._navigate_to(goal[:2].tolist(), extra=self._open_obstacles(), normal=normal,
                                     prefer=_stand_distance(float(goal[2])))
        if self.failure:
            return
        # Put the object's centre (not the gripper) at the goal: keep the current grasp offset.
        offset = self.u.agent.tcp.pose.p[0] - self.priv.target_position()
        yield from self._reach_closer(goal + offset + torch.tensor([0.0, 0.0, 0.02]), grasp=1.0, tol=PLACE_TOL,
                                      measure=lambda: float(torch.linalg.norm(self.priv.target_position() - goal)))
        yield _action(grasp=-1.0)
        for _ in range(10):  # let it settle before moving the arm away
            yield _action()
        yield from self._retract(grasp=0.0)

    def _open_obstacles(self):
        """The opened container's moving part, as an obstacle for base planning."""
        c = self.priv.container
        if c is None or self.priv.container_fraction() < 0.2:
            return ()
        rec = self.priv.scene.receptacle(c["rid"])
        q = self.priv.joint_position(c)
        return (link_open_aabb(rec, c["link"], q),)

    def _handle_world(self, rid, link):
        return self.priv.handle(rid, link).reference_point()

    def _joint_fraction(self, c) -> float:
        return self.priv.joint_position(c) / c["upper"]

    def _open(self, rid, link):
        rec = self.priv.scene.receptacle(rid)
        c = self.priv.joint(rid, link)
        normal = self._front_normal(rid)
        handle = self._handle_world(rid, link)
        yield from self._tuck(grasp=0.0)
        yield from self._navigate_to(handle[:2].tolist(), normal=normal)
        if self.failure:
            return
        # Face the receptacle squarely: the pull then runs along the robot's own axis.
        yield from self._turn_to(math.atan2(-normal[1], -normal[0]))
        yield from self._reach(handle, grasp=0.0, approach=0.10)
        yield _action(grasp=1.0)
        held = self.priv.held
        if held is None or held.kind != "handle":
            self.failure = "handle_missed"
            if held is not None:
                yield _action(grasp=-1.0)
            return
        if rec.kind == "drawer_cabinet":
            yield from self._drive(-(c["upper"] * 0.98))
        else:
            yield from self._swing_door(c)
        yield _action(grasp=-1.0)
        if rec.kind == "fridge":
            # The swing leaves the gripper pressed against the door's face: unfolding the arm in
            # joint space from there drives the wrist into the door. Back away from it first.
            yield from self._drive(-0.15, speed=0.2)
        if rec.kind == "fridge" and self._joint_fraction(c) < OPEN_FRACTION["fridge"]:
            yield from self._retract(grasp=0.0)
            yield from self._push_door_open(c)
        else:
            yield from self._unfold(grasp=0.0)
        if self._joint_fraction(c) < OPEN_FRACTION[rec.kind]:
            self.failure = "not_opened"

    def _swing_door(self, c, target_fraction: float = 0.9, speed: float = 0.3):
        """Carry the held handle round the hinge with the base: the gripper, a point ahead of the
        wheel axle, is steered along the arc (for a point at distance L ahead of a differential
        drive, v = ṗ·h and ω = ṗ·h⊥ / L make it follow any velocity ṗ)."""
        rec = self.priv.scene.receptacle(c["rid"])
        lk = rec.link(c["link"])
        hinge = np.asarray(rec.to_world(lk.joint.origin)[:2])
        sign = math.copysign(1.0, lk.joint.axis[2])
        g0 = self.u.agent.tcp.pose.p[0, :2].numpy() - hinge
        q0 = self.priv.joint_position(c)
        goal_q = target_fraction * c["upper"]
        best, since_best = q0, 0
        for _ in range(400):
            q = self.priv.joint_position(c)
            if q >= goal_q or not self._holding():
                return
            # Stop at the widest opening reached once the door stalls or starts swinging back: near
            # a wall, or with the gripper far off the base's axis, steering on would close it again.
            if q > best + 0.01:
                best, since_best = q, 0
            else:
                since_best += 1
            if best - q > 0.05 or since_best >= 20:
                return
            theta = sign * (min(q + 0.12, goal_q) - q0)  # a little ahead of the door along the arc
            cos, sin = math.cos(theta), math.sin(theta)
            want = hinge + np.array([cos * g0[0] - sin * g0[1], sin * g0[0] + cos * g0[1]])
            x, y, yaw = self._base()
            tcp = self.u.agent.tcp.pose.p[0, :2].numpy()
            vel = want - tcp
            n = float(np.linalg.norm(vel))
            vel = vel / n * min(speed, 3.0 * n) if n > 1e-6 else vel
            heading = np.array([math.cos(yaw), math.sin(yaw)])
            lateral = np.array([-math.sin(yaw), math.cos(yaw)])
            ahead = max(float(np.dot(tcp - np.array([x, y]), heading)), 0.3)
            v, w = float(vel @ heading), float(vel @ lateral) / ahead
            yield _action(forward=float(np.clip(v, -1, 1)), turn=float(np.clip(w / math.pi, -1, 1)), grasp=1.0)

    def _push_door_open(self, c):
        """With the door part open, push the inside of its free edge further round the hinge."""
        rec = self.priv.scene.receptacle(c["rid"])
        lk = rec.link(c["link"])
        hinge = np.asarray(rec.to_world(lk.joint.origin)[:2])
        sign = math.copysign(1.0, lk.joint.axis[2])
        for _ in range(3):
            if self._joint_fraction(c) >= OPEN_FRACTION["fridge"]:
                return
            handle = self._handle_world(c["rid"], c["link"]).numpy()
            radial = handle[:2] - hinge
            r = float(np.linalg.norm(radial))
            ang = math.atan2(radial[1], radial[0])
            # Stand beyond the door's free edge, on its inner side, and sweep toward the open side.
            inner = hinge + 0.75 * r * np.array([math.cos(ang - sign * 0.35), math.sin(ang - sign * 0.35)])
            goal = hinge + 0.75 * r * np.array([math.cos(ang + sign * 0.6), math.sin(ang + sign * 0.6)])
            yield from self._tuck(grasp=0.0)
            yield from self._navigate_to(inner.tolist(), extra=self._open_obstacles(), face=True)
            if self.failure:
                return
            yield from self._reach(torch.tensor([*inner, float(handle[2])]), grasp=0.0, approach=0.2)
            to_goal = self._to_base(torch.tensor([*goal, float(handle[2])]))
            path, _ = self.planner.line(self._arm_q(), to_goal, self.ready_q)
            yield from self._arm_follow(path, grasp=0.0)
            yield from self._retract(grasp=0.0)
