"""The scripted reference: privileged base placement with the same env, motion generator and IK.

It reads the env's privileged state (the gripper plan, the occupancy grid, the door) and outputs
the same 2-D base command a policy would, so IK failures and base collisions are counted exactly
as for a learned policy. Every step, per env:

1. Look ahead: the desired gripper pose `lookahead` steps ahead on the motion generator's plan.
2. Placement: the base pose that holds that gripper pose `REACH` (0.7 m) straight ahead, facing
   its yaw; if that pose is not clear of obstacles (inflated by the base radius + 0.08 m), the
   best clear pose on a ring of candidates around the gripper (0.55–0.9 m, ±75°).
3. Route: if the straight segment from the base to the placement is clear, go there directly;
   otherwise follow an A* path (8-connected, 0.1 m grid, clearance-weighted cost) on the
   inflated occupancy map with the door leaf at its current angle, toward a carrot 0.5 m ahead.
4. Drive: go-to-point (turn toward, then forward; reverse for short moves behind) when far, pose
   tracking (forward error, lateral error and heading) when near; limits ±0.2 m/s, ±1 rad/s.

(That is `AStarReferencePolicy`, the first, reactive reference. `ReferencePolicy` tracks a plan of
`planner.plan_base`, and `run_reference` plays each episode with the plan variants of
`PLAN_VARIANTS` in turn until one completes: plan, verify, select.)
"""

from __future__ import annotations

import heapq
import math

import numpy as np
import torch
from scipy import ndimage

from .env import MapMMVecEnv
from .geometry import quat_to_matrix
from .motion import MotionGenerator
from .occupancy import BASE_RADIUS, GRID_RES, rasterize_leaf, static_grid
from .planner import KEY_STEPS, PlanWeights, plan_base
from .spec import MapEpisode

REACH = 0.7
COARSE = 0.1  # m per A* cell
MARGIN = 0.08  # clearance beyond the base radius the reference keeps
# The plan variants `run_reference` tries, in this order, on an episode the previous ones did not
# complete (each fixed a Task 2 miss of the first one, measured 2026-12-16: #93's sideways slide
# into a box with `lateral` 3000, #57's arm sliding into another IK branch after the door with a
# joint margin of 0.2 rad, #34 with both a stiff `lateral` and cheaper unreachable states).
PLAN_VARIANTS = (
    PlanWeights(),
    PlanWeights(lateral=3000.0),
    PlanWeights(joint_margin=0.2),
    PlanWeights(lateral=3000.0, unreachable=30.0),
)


class _Plan:
    def __init__(self, ep: MapEpisode):
        self.occ = static_grid(ep)  # 0.05 m
        self.ep = ep
        self._leaf_angle = None
        self._clear = None
        self._coarse = None

    def clearance(self, door_angle: float) -> tuple[np.ndarray, np.ndarray]:
        """(fine clearance at 0.05 m, coarse clearance at 0.1 m for A*), both conservative (m)."""
        if self._clear is None or (self.ep.door is not None and abs(door_angle - self._leaf_angle) > 0.03):
            occ = self.occ
            if self.ep.door is not None:
                occ = rasterize_leaf(occ, self.ep.door, door_angle)
            fine = np.maximum(ndimage.distance_transform_edt(~occ) * GRID_RES - GRID_RES * 0.75, 0.0)
            h, w = fine.shape[0] // 2, fine.shape[1] // 2
            self._clear = fine
            self._coarse = fine[:2 * h, :2 * w].reshape(h, 2, w, 2).min(axis=(1, 3))
            self._leaf_angle = door_angle
        return self._clear, self._coarse


def _cell(x, y, shape):
    return min(max(int(y / COARSE), 0), shape[0] - 1), min(max(int(x / COARSE), 0), shape[1] - 1)


def astar(clear: np.ndarray, start: tuple[float, float], goal: tuple[float, float], need: float) -> list | None:
    """8-connected A* on cells with clearance ≥ need; cost = length · (1 + 2·max(0, 0.6 − clearance)).
    Returns world (x, y) points from start to goal, or None."""
    shape = clear.shape
    s, g = _cell(*start, shape), _cell(*goal, shape)
    ok = clear >= need
    if not ok[g]:
        # nearest admissible cell to the goal
        cand = np.argwhere(ok)
        if cand.size == 0:
            return None
        g = tuple(cand[np.argmin(((cand - np.array(g)) ** 2).sum(1))])
    ok = ok.copy()
    ok[s] = True
    moves = [(-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0), (-1, -1, 1.414), (-1, 1, 1.414), (1, -1, 1.414), (1, 1, 1.414)]
    penalty = 1.0 + 2.0 * np.maximum(0.0, 0.6 - clear)
    openq = [(0.0, 0.0, s)]
    came = {s: None}
    cost = {s: 0.0}
    while openq:
        _, c, cur = heapq.heappop(openq)
        if cur == g:
            break
        if c > cost.get(cur, math.inf):
            continue
        for dy, dx, step in moves:
            nb = (cur[0] + dy, cur[1] + dx)
            if not (0 <= nb[0] < shape[0] and 0 <= nb[1] < shape[1]) or not ok[nb]:
                continue
            nc = c + step * penalty[nb]
            if nc < cost.get(nb, math.inf):
                cost[nb] = nc
                came[nb] = cur
                heapq.heappush(openq, (nc + math.hypot(nb[0] - g[0], nb[1] - g[1]), nc, nb))
    if g not in came:
        return None
    path = []
    cur = g
    while cur is not None:
        path.append(((cur[1] + 0.5) * COARSE, (cur[0] + 0.5) * COARSE))
        cur = came[cur]
    return path[::-1]


def _fine_cell(x, y, shape):
    return min(max(int(y / GRID_RES), 0), shape[0] - 1), min(max(int(x / GRID_RES), 0), shape[1] - 1)


def _segment_clear(clear: np.ndarray, a, b, need: float) -> bool:
    n = max(2, int(math.hypot(b[0] - a[0], b[1] - a[1]) / GRID_RES) + 1)
    t = np.linspace(0, 1, n)
    xs, ys = a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])
    iy = np.clip((ys / GRID_RES).astype(int), 0, clear.shape[0] - 1)
    ix = np.clip((xs / GRID_RES).astype(int), 0, clear.shape[1] - 1)
    return bool((clear[iy, ix] >= need).all())


def _clear_at(clear, x, y):
    return clear[_fine_cell(x, y, clear.shape)]


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


class AStarReferencePolicy:
    """The first, reactive reference (steps 1-4 of the module docstring's old version): look-ahead
    placement + A*. Kept for comparison; `ReferencePolicy` plans offline."""

    def __init__(self, env: MapMMVecEnv, lookahead: int = 12, replan_every: int = 10):
        self.env = env
        self.lookahead = lookahead
        self.replan_every = replan_every
        self._plans: dict[str, _Plan] = {}
        n = env.num_envs
        self._paths: list = [None] * n
        self._path_target = [None] * n
        self._age = [0] * n
        self._ep_ids: list = [None] * n

    def _plan(self, ep: MapEpisode) -> _Plan:
        p = self._plans.get(ep.episode_id)
        if p is None:
            if len(self._plans) > 512:
                self._plans.clear()
            p = self._plans[ep.episode_id] = _Plan(ep)
        return p

    def _lookahead_pose(self) -> torch.Tensor:
        m = self.env.motion
        sim = MotionGenerator(m.n, m.waypoints.shape[1], m.speed, m.angular_speed, m.dt)
        sim.waypoints, sim.goal_of, sim.is_goal, sim.count = m.waypoints, m.goal_of, m.is_goal, m.count
        sim.cursor, sim.desired = m.cursor.clone(), m.desired.clone()
        for _ in range(self.lookahead):
            sim.step()
        return sim.desired

    def act(self) -> torch.Tensor:
        env = self.env
        look = self._lookahead_pose().numpy()
        base = env.base.numpy()
        fwd = quat_to_matrix(torch.as_tensor(look[:, 3:7]))[:, :, 0].numpy()
        desired = env.motion.desired.numpy()
        motion_dir = look[:, :2] - desired[:, :2]
        remaining = self._remaining_to_goal().numpy()
        out = np.zeros((env.num_envs, 2), dtype=np.float32)
        need = BASE_RADIUS + MARGIN
        for r in range(env.num_envs):
            ep = env.episodes[r]
            if self._ep_ids[r] != ep.episode_id or env.t[r] == 0:
                self._ep_ids[r] = ep.episode_id
                self._paths[r] = None
                self._age[r] = 0
            plan = self._plan(ep)
            clear, coarse = plan.clearance(float(env.door_angle[r]))
            gx, gy = look[r, 0], look[r, 1]
            gyaw = math.atan2(fwd[r, 1], fwd[r, 0])
            moving = float(np.hypot(*motion_dir[r])) > 1e-3
            myaw = math.atan2(motion_dir[r, 1], motion_dir[r, 0]) if moving else None
            bx, by, bth = base[r]
            tx, ty, tyaw = self._placement(clear, gx, gy, gyaw, myaw, bth, float(remaining[r]), need)
            if _segment_clear(clear, (bx, by), (tx, ty), need - 0.03):
                self._paths[r] = None
                out[r] = self._track(bx, by, bth, tx, ty, tyaw)
                continue
            self._age[r] += 1
            pt = self._path_target[r]
            if (self._paths[r] is None or self._age[r] >= self.replan_every
                    or pt is None or math.hypot(pt[0] - tx, pt[1] - ty) > 0.3):
                self._paths[r] = astar(coarse, (bx, by), (tx, ty), need - 0.03)
                self._path_target[r] = (tx, ty)
                self._age[r] = 0
            path = self._paths[r]
            if not path:
                out[r] = self._track(bx, by, bth, tx, ty, tyaw)
                continue
            # carrot: first path point ≥ 0.5 m away (drop points already passed)
            d = [math.hypot(px - bx, py - by) for px, py in path]
            k = int(np.argmin(d))
            path = self._paths[r] = path[k:]
            carrot = next((p for p in path if math.hypot(p[0] - bx, p[1] - by) >= 0.5), path[-1])
            out[r] = self._goto(bx, by, bth, carrot[0], carrot[1])
        return torch.from_numpy(out)

    def _remaining_to_goal(self) -> torch.Tensor:
        """Path length (m) from the desired pose to the current goal's pose."""
        m = self.env.motion
        rows = torch.arange(m.n)
        goal = m.goal_of[rows, m.cursor]
        seg = (m.waypoints[:, 1:, :3] - m.waypoints[:, :-1, :3]).norm(dim=-1)
        k = torch.arange(seg.shape[1]).unsqueeze(0)
        same = (m.goal_of[:, 1:] == goal.unsqueeze(1))
        mask = (k >= m.cursor.unsqueeze(1)) & same
        first = (m.waypoints[rows, m.cursor, :3] - m.desired[:, :3]).norm(dim=-1)
        return first + (seg * mask).sum(1)

    @staticmethod
    def _placement(clear, gx, gy, gyaw, myaw, bth, remaining, need):
        """Best clear base pose holding the look-ahead gripper pose: minimise the gripper's yaw
        relative to the base (arm comfort), the angle between the base's heading (forward or
        reverse) and the gripper's motion (a diff drive moves along its heading) — ignored in the
        last 0.8 m before a goal — and the change from the current heading."""
        best, best_cost = None, math.inf
        near_goal = remaining < 0.8 or myaw is None
        for k in range(24):
            yb = -math.pi + k * (2 * math.pi / 24)
            rel = abs(_wrap(gyaw - yb))
            if rel > 1.3:
                continue
            cost = 2.0 * rel + 0.6 * abs(_wrap(yb - bth))
            if not near_goal:
                cost += 1.5 * min(abs(_wrap(myaw - yb)), abs(_wrap(myaw - yb - math.pi)))
            for dist in (REACH, 0.6, 0.8):
                x, y = gx - dist * math.cos(yb), gy - dist * math.sin(yb)
                c = cost + 3.0 * abs(dist - REACH)
                if c < best_cost and _clear_at(clear, x, y) >= need:
                    best, best_cost = (x, y, yb), c
        if best is None:
            return gx - REACH * math.cos(gyaw), gy - REACH * math.sin(gyaw), gyaw
        return best

    @staticmethod
    def _goto(bx, by, bth, tx, ty):
        ang = math.atan2(ty - by, tx - bx)
        e = (ang - bth + math.pi) % (2 * math.pi) - math.pi
        w = max(-1.0, min(1.0, 2.5 * e))
        v = 0.2 * max(0.0, math.cos(e)) ** 2
        return v / 0.2, w

    @staticmethod
    def _track(bx, by, bth, tx, ty, tyaw):
        c, s = math.cos(bth), math.sin(bth)
        ex, ey = c * (tx - bx) + s * (ty - by), -s * (tx - bx) + c * (ty - by)
        eth = _wrap(tyaw - bth)
        dist = math.hypot(ex, ey)
        if dist > 0.3:
            ang = math.atan2(ey, ex)
            # drive forward, or in reverse when the point is behind and the target heading is ours
            if abs(ang) > math.pi / 2 and abs(eth) < math.pi / 2:
                back = _wrap(ang - math.pi)
                return -max(0.0, math.cos(back)) ** 2 * min(1.0, dist / 0.3), max(-1.0, min(1.0, 2.5 * back))
            v = max(0.0, math.cos(ang)) ** 2 * min(1.0, dist / 0.3)
            return v, max(-1.0, min(1.0, 2.5 * ang))
        v = max(-0.2, min(0.2, 1.2 * ex))
        w = max(-1.0, min(1.0, 2.0 * eth + 3.0 * ey * (1.0 if ex >= 0 else -1.0)))
        return v / 0.2, w


class ReferencePolicy:
    """The planned reference: per episode, `planner.plan_base` gives a base pose for every step of
    the gripper's (base-independent) desired path; each step the policy finds where on that path
    the desired pose is (progress k, matched on position and orientation in a short window ahead:
    at a via pose the path can turn in place), and tracks the plan with a Kanayama controller: reference
    pose B(k), feed-forward B(k) → B(k+1) (none while the desired pose waits at a goal or during
    the head start, when the reference slides from the start pose to B(0))."""

    KX, KY, KTH = 4.0, 60.0, 5.0
    ROT_WEIGHT = 0.2  # m per rad in the progress match
    # Replanning (opt-in, `replan=True`): when the base is this far (m) from the plan's pose after
    # the head start, plan again from where it is, at most once per REPLAN_EVERY steps, and follow
    # the new plan only if its first move is within the base's speeds. Measured on the pinned sets
    # it is no gain: Task 2 stayed at TCR 96% (it completed #45 and #57, and lost #8 and #90), and
    # on Task 1 it lost #19 and #42 (97% against 99%); eval/mapmm/reference_notes.md.
    REPLAN_ERROR = 0.1
    REPLAN_EVERY = 30

    def __init__(self, env: MapMMVecEnv, replan: bool = False, weights: PlanWeights | None = None):
        self.env = env
        self.replan = replan
        self.weights = weights or PlanWeights()  # the plan's cost weights, for every episode
        self.idle = np.zeros(env.num_envs, dtype=bool)  # rows to leave alone (their command is 0)
        self._plans: dict[str, dict] = {}
        n = env.num_envs
        self._k = [0] * n
        self._ep_ids: list = [None] * n
        self._row_plan: list = [None] * n  # a row's own plan after a replan
        self._last_replan = [-10**9] * n
        self.replans = 0

    def plan(self, ep: MapEpisode) -> dict:
        p = self._plans.get(ep.episode_id)
        if p is None:
            if len(self._plans) > 256:
                self._plans.clear()
            p = self._plans[ep.episode_id] = plan_base(ep, self.env.cfg, weights=self.weights)
        return p

    def act(self) -> torch.Tensor:
        env, cfg = self.env, self.env.cfg
        desired = env.motion.desired.numpy()
        waiting = env.motion.at_goal_waypoint().numpy()
        base = env.base.numpy().astype(np.float64)
        out = np.zeros((env.num_envs, 2), dtype=np.float32)
        dt = cfg.dt
        for r in range(env.num_envs):
            if self.idle[r]:
                continue
            ep = env.episodes[r]
            t = int(env.t[r])
            if self._ep_ids[r] != ep.episode_id or t == 0:
                self._ep_ids[r] = ep.episode_id
                self._k[r] = 0
                self._row_plan[r] = None
                self._last_replan[r] = -10**9
            p = self._row_plan[r] or self.plan(ep)
            D, B = p["poses"], p["base"]
            T = len(D) - 1
            k0 = self._k[r]
            win = D[k0:min(k0 + 4, T + 1)]
            # Match position and orientation: at a via pose the path can turn in place (same
            # position for many steps), where a position-only match would stick at the first one.
            rot = 2.0 * np.arccos(np.abs(win[:, 3:7] @ desired[r, 3:7]).clip(max=1.0))  # rad
            k = k0 + int(np.argmin(np.linalg.norm(win[:, :3] - desired[r, :3], axis=1) + self.ROT_WEIGHT * rot))
            self._k[r] = k
            if (self.replan and t >= cfg.head_start_steps and not waiting[r] and k < T - KEY_STEPS
                    and t - self._last_replan[r] >= self.REPLAN_EVERY
                    and math.hypot(*(B[k, :2] - base[r, :2])) > self.REPLAN_ERROR):
                new = plan_base(ep, cfg, progress=p["progress"], start=tuple(base[r]), from_step=k,
                                weights=self.weights)
                self._last_replan[r] = t
                if new["first_move_ok"]:  # else the base could not follow the new plan either
                    p = self._row_plan[r] = new
                    B = p["base"]
                    self.replans += 1
            if t < cfg.head_start_steps:
                h = max(cfg.head_start_steps, 1)
                s0 = np.array(ep.robot_start, dtype=np.float64)
                ref = _lerp_pose(s0, B[0], t / h)
                nxt = _lerp_pose(s0, B[0], (t + 1) / h)
            elif waiting[r]:
                ref = nxt = B[k]
            else:
                ref, nxt = B[k], B[min(k + 1, T)]
            out[r] = self._kanayama(base[r], ref, nxt, dt, cfg.base_speed, cfg.base_yaw_rate)
        return torch.from_numpy(out)

    def _kanayama(self, cur, ref, nxt, dt, vmax, wmax):
        c, s = math.cos(cur[2]), math.sin(cur[2])
        dx, dy = ref[0] - cur[0], ref[1] - cur[1]
        ex, ey = c * dx + s * dy, -s * dx + c * dy
        eth = _wrap(ref[2] - cur[2])
        cr, sr = math.cos(ref[2]), math.sin(ref[2])
        fdx, fdy = nxt[0] - ref[0], nxt[1] - ref[1]
        v_r = (cr * fdx + sr * fdy) / dt
        w_r = _wrap(nxt[2] - ref[2]) / dt
        v = v_r * math.cos(eth) + self.KX * ex
        sgn = 1.0 if v_r >= 0 else -1.0
        w = w_r + abs(v_r) * self.KY * ey * sgn + self.KTH * math.sin(eth)
        if abs(v_r) < 1e-6:  # no feed-forward: still correct lateral errors while driving
            w += self.KY * 0.02 * ey * (1.0 if ex >= 0 else -1.0) * min(1.0, abs(ex) / 0.05)
        return max(-1.0, min(1.0, v / vmax)), max(-1.0, min(1.0, w / wmax))


def _lerp_pose(a, b, f):
    f = min(max(f, 0.0), 1.0)
    return np.array([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), _wrap(a[2] + f * _wrap(b[2] - a[2]))])


class _ReferenceOnEnv:
    """`evaluate.play_episodes`' policy interface for the reference, which reads its env's state."""

    def __init__(self, weights: PlanWeights | None = None):
        self.env, self.policy, self._started = None, None, None
        self.weights = weights

    def __call__(self, obs, env: MapMMVecEnv) -> torch.Tensor:
        if env is not self.env:  # a new chunk of episodes: a new env
            self.env, self.policy = env, ReferencePolicy(env, weights=self.weights)
            self._started = np.zeros(env.num_envs, dtype=bool)
        # Each row plays one episode; a row back at t = 0 was auto-reset after it finished and
        # its commands are ignored, so it is not planned (or replanned) again.
        t = env.t.numpy()
        self.policy.idle |= self._started & (t == 0)
        self._started |= t > 0
        return self.policy.act()


class _ReactiveOnEnv:
    """`evaluate.play_episodes`' policy interface for the reactive reference (`AStarReferencePolicy`)."""

    def __init__(self, lookahead: int):
        self.lookahead, self.env, self.policy = lookahead, None, None

    def __call__(self, obs, env: MapMMVecEnv) -> torch.Tensor:
        if env is not self.env:
            self.env, self.policy = env, AStarReferencePolicy(env, lookahead=self.lookahead)
        return self.policy.act()


def run_reactive(episodes: list[MapEpisode], main_task: str, lookahead: int, num_envs: int | None = None,
                 progress: bool = False) -> list[dict]:
    """Play every episode once with the reactive reference looking `lookahead` steps ahead on the
    gripper's plan (1: no further than the policy, which observes the desired pose and its
    velocity); records as `evaluate.play_episodes`."""
    from .evaluate import play_episodes

    if lookahead < 1:
        raise ValueError(f"run_reactive: lookahead must be ≥ 1 step, got {lookahead}")
    return play_episodes(episodes, main_task, _ReactiveOnEnv(lookahead), num_envs=num_envs, progress=progress,
                         desc=f"reactive reference {main_task}, look-ahead {lookahead}")


def run_reference(episodes: list[MapEpisode], main_task: str, num_envs: int | None = None, progress: bool = False,
                  trace_rows: tuple[int, ...] = (), variants: tuple[PlanWeights, ...] = PLAN_VARIANTS
                  ) -> tuple[list[dict], dict]:
    """Play every episode with the reference; returns (episode records, traces by episode index).

    Plan, verify, select: the env is kinematic and deterministic, so the reference (privileged)
    can check a plan by playing it. Every episode is played with `variants[0]`; an episode that
    did not complete is played again from its start with the next variant, until one completes or
    none is left. Its record is that of the first completing play (else of the first play).
    Records: {"episode_id", "ik_failures", "base_collisions", "completed", "length", "return",
    "plan_variant" (index into `variants` of the play the record is from), "plays" (how many
    variants were played), and, when plan_variant > 0, "first_play" (the first play's failures and
    completion: `single_plan_records` gives the one-plan reference's records)}; traces are those of
    the recorded play.
    """
    from .draw import Trace
    from .evaluate import play_episodes

    if not variants:
        raise ValueError("run_reference: no plan variants")
    traces = {k: Trace() for k in trace_rows if 0 <= k < len(episodes)}
    records = play_episodes(episodes, main_task, _ReferenceOnEnv(variants[0]), num_envs=num_envs, progress=progress,
                            desc=f"reference {main_task}", traces=traces)
    for rec in records:
        rec["plan_variant"], rec["plays"] = 0, 1
    for v in range(1, len(variants)):
        todo = [i for i, rec in enumerate(records) if not rec["completed"]]
        if not todo:
            break
        tr = {j: Trace() for j, i in enumerate(todo) if i in traces}
        again = play_episodes([episodes[i] for i in todo], main_task, _ReferenceOnEnv(variants[v]), num_envs=num_envs,
                              progress=progress, desc=f"reference {main_task}, plan variant {v}", traces=tr)
        for j, (i, rec) in enumerate(zip(todo, again, strict=True)):
            plays = records[i]["plays"] + 1
            if rec["completed"]:
                first = records[i] if records[i]["plan_variant"] == 0 else records[i]["first_play"]
                records[i] = {**rec, "plan_variant": v,
                              "first_play": {k: first[k] for k in ("ik_failures", "base_collisions", "completed")}}
                if j in tr:
                    traces[i] = tr[j]
            records[i]["plays"] = plays
    return records, traces


def single_plan_records(records: list[dict]) -> list[dict]:
    """The records the reference would have with its first plan variant alone (no selection)."""
    return [{**r, **r["first_play"], "plan_variant": 0} if r.get("plan_variant", 0) else r for r in records]
