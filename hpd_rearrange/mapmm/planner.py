"""Offline base-trajectory planning for the scripted reference (privileged: the map, the door and
the whole gripper path are known in advance).

1. Gripper progress. The motion generator's desired pose follows a path that does not depend on
   the base: the same poses D_0, D_1, … in the same order, only the waits at goals (until the
   env declares the goal reached) depend on the rollout. `gripper_progress` simulates the
   generator alone (goals reached on arrival) and returns D_k, the current goal of every k and
   the door angle the leaf will have there.
2. Reachability (`reach_table`). The same batched IK (`FetchArm.solve`, from the carry joints,
   40 iterations) on a grid of level gripper poses relative to the base: distance d from the base
   centre, bearing α, the gripper's yaw relative to the base ρ, height z. A cell counts as
   reachable when the solve ends well inside N²M²'s tolerance (≤ 5 mm, rotation error ≤ 1e-3),
   and as strict when, in addition, every bounded joint stays `JOINT_MARGIN` (`PlanWeights.joint_margin`)
   inside its limits.
   Non-strict cells (mostly close poses, d ≲ 0.65 m, where the wrist flex presses its stop) are
   where the env's IK, which tracks from the current joints, slides along the arm's null space
   into another branch (upper-arm roll near ±1.5, shoulder pan at its limit) and fails many steps
   later at a pose that is easy from the carry joints (Task 2 #31, #71, #6 before this check).
   Only episodes with a door (the handle's grasp and arc turn the gripper a long way relative to
   the base) pay for non-strict states; in Task 1 the cost made plans slide sideways instead
   (more base collisions on Task 1 #6–#20), so Task 1 plans as before.
3. Dynamic programming over keyframes (every `KEY_STEPS` steps of D): the state is a base pose
   relative to the keyframe's gripper pose (d, α, ρ on a fine grid: 0.05 m, 7.5°, 10°).
   A state is valid when the coarse reachability table holds it (every surrounding coarse corner
   reachable, at both bracketing heights), its footprint is `MARGIN` clear of the static map and
   of the door leaf at that keyframe's angle. A transition moves to a neighbouring state (±1 in d,
   ±2 in α, ±3 in ρ); its cost counts the base motion (path length, turning, reversing), its
   non-holonomic part (the endpoint's deviation from a constant-curvature arc: a diff drive
   cannot slide sideways), and infeasible speeds (more than 90% of 0.2 m/s or 1 rad/s over the
   keyframe's steps) with a large penalty; every state adds a comfort cost (bearing, relative
   yaw, distance away from 0.7 m), a clearance cost, and `PlanWeights.strict` when it is not strict.
   The weights that trade one risk against another are a `PlanWeights`; the reference tries a few
   of them per episode (`reference.PLAN_VARIANTS`).
   The head start (`head_start_steps`, the gripper waiting at the carry pose) gives extra
   transitions at keyframe 0 from the start pose.
The result is a base pose per step of D (keyframes joined linearly), which the reference tracks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch
from scipy import ndimage

from .env import MapMMConfig
from .geometry import base_to_world
from .kinematics import CARRY_POSITION, shared_arm
from .motion import MotionGenerator
from .occupancy import BASE_RADIUS, GRID_RES, leaf_segment, point_segment_distance, static_grid
from .spec import GOAL_NAMES, MapEpisode

KEY_STEPS = 6
MARGIN = 0.05  # clearance beyond the base radius the plan keeps (m)
# Fine state grid (relative base pose): distance, bearing, relative yaw.
D_FINE = np.round(np.arange(0.45, 0.951, 0.05), 4)
A_FINE = np.radians(np.arange(-67.5, 67.51, 7.5))
R_FINE = np.radians(np.arange(-110.0, 110.01, 10.0))
# Coarse reachability grid.
D_COARSE = np.round(np.arange(0.45, 0.951, 0.05), 4)
A_COARSE = np.radians(np.arange(-75.0, 75.01, 15.0))
R_COARSE = np.radians(np.arange(-120.0, 120.01, 20.0))
Z_COARSE = np.array([0.7, 0.8, 0.9, 1.0])  # the path's heights lie in [0.7, 1.0]
MAX_LIN = 0.9 * 0.2 * 0.1  # m per step the plan may ask of the base
MAX_ANG = 0.9 * 1.0 * 0.1  # rad per step
JOINT_MARGIN = 0.1  # rad: a "strict" cell's IK solution keeps this far from every bounded joint's limit
NEIGHBOURS = (1, 2, 3)  # a transition's reach in fine cells of d, α, ρ per keyframe


@dataclass(frozen=True)
class PlanWeights:
    """The plan's cost weights that trade one risk against another (the reference tries several,
    `reference.PLAN_VARIANTS`): a larger `lateral` keeps plans closer to what a diff drive can follow
    (fewer sideways slides near boxes, but less room to manoeuvre); a larger `joint_margin` keeps the
    arm further from its limits; a smaller `unreachable` lets the plan accept a few IK failures
    instead of a detour."""

    lateral: float = 300.0  # per metre of a transition's deviation from a constant-curvature arc
    unreachable: float = 300.0  # per keyframe in a state the IK cannot reach
    strict: float = 4.0  # per keyframe in a reachable but not strict state (episodes with a door only, see 2.)
    joint_margin: float = JOINT_MARGIN  # rad: what "strict" means

    def __post_init__(self) -> None:
        for name in ("lateral", "unreachable", "strict", "joint_margin"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"PlanWeights.{name}: expected a finite number ≥ 0, got {v!r}")


@lru_cache(maxsize=1)
def _reach_solve() -> tuple[np.ndarray, np.ndarray]:
    """The IK on the coarse grid: (solved, smallest distance of a bounded joint to its limit), both
    shaped (len(Z_COARSE), len(D_COARSE), len(A_COARSE), len(R_COARSE))."""
    arm = shared_arm()
    z, d, a, r = np.meshgrid(Z_COARSE, D_COARSE, A_COARSE, R_COARSE, indexing="ij")
    pos = torch.tensor(np.stack([d * np.cos(a), d * np.sin(a), z], -1).reshape(-1, 3), dtype=torch.float32)
    half = torch.tensor(r.reshape(-1) / 2, dtype=torch.float32)
    quat = torch.stack([half.cos(), torch.zeros_like(half), torch.zeros_like(half), half.sin()], -1)
    seed = arm.carry_joints().expand(pos.shape[0], -1)
    q, pe, re, _ = arm.solve(pos, quat, seed, iters=40, tol_pos=1e-4, tol_rot=1e-4)
    ok = (pe <= 0.005) & (re <= 1e-3)
    bounded = ~arm.continuous
    margin = torch.minimum(q - arm.lower, arm.upper - q)[:, bounded].min(-1).values
    return ok.numpy().reshape(z.shape), margin.numpy().reshape(z.shape)


def reach_table(margin: float = 0.0) -> np.ndarray:
    """bool (len(Z_COARSE), len(D_COARSE), len(A_COARSE), len(R_COARSE)): the level gripper pose at
    (d, α, ρ, z) relative to the base is reachable by the env's IK, with every bounded joint at
    least `margin` (rad) inside its limits."""
    ok, m = _reach_solve()
    return ok & (m >= margin)


@lru_cache(maxsize=2)
def _fine_reach(margin: float = 0.0) -> np.ndarray:
    """bool (len(Z_COARSE), nD, nA, nR) on the fine grid: all surrounding coarse corners reachable."""
    tab = reach_table(margin)
    for axis, (fine, coarse) in enumerate(((D_FINE, D_COARSE), (A_FINE, A_COARSE), (R_FINE, R_COARSE))):
        lo = np.clip(np.searchsorted(coarse, fine + 1e-9) - 1, 0, len(coarse) - 1)
        hi = np.clip(np.searchsorted(coarse, fine - 1e-9), 0, len(coarse) - 1)
        tab = np.minimum(np.take(tab, lo, axis=axis + 1), np.take(tab, hi, axis=axis + 1))
    return tab


def gripper_progress(ep: MapEpisode, cfg: MapMMConfig | None = None) -> dict:
    """The desired gripper path with goals reached on arrival: poses (T+1, 7) world, goal index (T+1,)
    of the goal each pose heads for, and the door angle (T+1,) the leaf has while the gripper is there."""
    cfg = cfg or MapMMConfig()
    wps, goal_of = [], []
    for gi, g in enumerate(ep.goals):
        for p in (*g.via, g.pose):
            wps.append(p)
            goal_of.append(gi)
    m = MotionGenerator(1, len(wps), cfg.ee_speed, cfg.ee_angular_speed, cfg.dt)
    x, y, yaw = ep.robot_start
    arm = shared_arm()
    pos, quat = arm.fk(arm.carry_joints()[None])
    start = base_to_world(torch.tensor([[x, y, yaw]], dtype=torch.float32), torch.cat([pos, quat], -1))[0]
    m.load(0, torch.tensor(wps, dtype=torch.float32), torch.tensor(goal_of), start)
    poses, goals = [m.desired[0].clone()], [0]
    last = len(ep.goals) - 1
    for _ in range(200_000):
        m.step()
        g = int(m.current_goal()[0])
        poses.append(m.desired[0].clone())
        goals.append(g)
        if bool(m.at_goal_waypoint()[0]):
            if g == last:
                break
            m.advance(torch.tensor([True]))
    poses = torch.stack(poses).numpy().astype(np.float64)
    goals = np.array(goals)
    angle = np.zeros(len(goals))
    d = ep.door
    if d is not None:
        names = [g.name for g in ep.goals]
        opening = np.array([names[g] == "door_open" for g in goals])
        after = np.array([g > names.index("door_open") for g in goals]) if "door_open" in names else np.zeros(len(goals), bool)
        polar = np.arctan2(poses[:, 1] - d.hinge[1], poses[:, 0] - d.hinge[0])
        a = _wrap(d.sign * (polar - d.closed_yaw)) - math.atan2(d.grasp_offset, d.handle_offset)
        a = np.minimum(np.maximum(a, 0.0), d.open_angle)
        angle = np.where(opening, a, np.where(after, d.open_angle, 0.0))
        # the leaf holds its last angle after the opening (the env keeps the achieved angle)
    return {"poses": poses, "goals": goals, "door_angle": angle}


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _yaw(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _clearance_map(ep: MapEpisode) -> np.ndarray:
    occ = static_grid(ep)
    return np.maximum(ndimage.distance_transform_edt(~occ) * GRID_RES - GRID_RES * 0.75, 0.0)


def _lookup(clear: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    iy = np.floor(y / GRID_RES).astype(np.int64)
    ix = np.floor(x / GRID_RES).astype(np.int64)
    inside = (iy >= 0) & (iy < clear.shape[0]) & (ix >= 0) & (ix < clear.shape[1])
    return np.where(inside, clear[np.clip(iy, 0, clear.shape[0] - 1), np.clip(ix, 0, clear.shape[1] - 1)], 0.0)


def _grid_states():
    d, a, r = np.meshgrid(D_FINE, A_FINE, R_FINE, indexing="ij")
    return d.reshape(-1), a.reshape(-1), r.reshape(-1)


@lru_cache(maxsize=4)
def _states(margin: float = JOINT_MARGIN) -> dict:
    """The fine states reachable at some height (the others are never used), their neighbour
    structure (predecessor of each state under each offset, −1 when absent) and comfort cost."""
    shape = (len(D_FINE), len(A_FINE), len(R_FINE))
    keep = _fine_reach().reshape(len(Z_COARSE), -1).any(0)
    full = np.flatnonzero(keep)
    compact = np.full(keep.size, -1, dtype=np.int64)
    compact[full] = np.arange(len(full))
    nd, na, nr = shape
    di, ai, ri = np.unravel_index(full, shape)
    nd_, na_, nr_ = NEIGHBOURS
    offs = [(i, j, k) for i in range(-nd_, nd_ + 1) for j in range(-na_, na_ + 1) for k in range(-nr_, nr_ + 1)]
    pred = np.full((len(offs), len(full)), -1, dtype=np.int64)
    for o, (i, j, k) in enumerate(offs):
        pi, pj, pk = di - i, ai - j, ri - k
        ok = (pi >= 0) & (pi < nd) & (pj >= 0) & (pj < na) & (pk >= 0) & (pk < nr)
        flat = (np.clip(pi, 0, nd - 1) * na + np.clip(pj, 0, na - 1)) * nr + np.clip(pk, 0, nr - 1)
        pred[o] = np.where(ok, compact[flat], -1)
    d, a, r = (v[full] for v in _grid_states())
    comfort = 0.5 * (a / 0.6) ** 2 + 0.5 * (r / 0.8) ** 2 + 0.5 * ((d - 0.7) / 0.15) ** 2
    reach = _fine_reach().reshape(len(Z_COARSE), -1)[:, full]
    strict = _fine_reach(margin).reshape(len(Z_COARSE), -1)[:, full]
    return {"full": full, "pred": pred, "d": d, "a": a, "r": r, "comfort": comfort, "reach": reach, "strict": strict,
            "shape": shape}


def _state_poses(g: np.ndarray) -> np.ndarray:
    """Base poses (K, S, 3) of every kept state for gripper poses g (K, 7)."""
    st = _states()
    d, a, r = st["d"], st["a"], st["r"]
    gyaw = _yaw(g[:, 3:7])[:, None]
    th = gyaw - r[None]
    lx, ly = d * np.cos(a), d * np.sin(a)
    bx = g[:, 0:1] - (np.cos(th) * lx - np.sin(th) * ly)
    by = g[:, 1:2] - (np.sin(th) * lx + np.cos(th) * ly)
    return np.stack([bx, by, _wrap(th)], -1)


def _z_ok_states(z: np.ndarray, key: str = "reach", margin: float = JOINT_MARGIN) -> np.ndarray:
    reach = _states(margin)[key]
    lo = np.clip(np.searchsorted(Z_COARSE, z) - 1, 0, len(Z_COARSE) - 1)
    hi = np.clip(lo + 1, 0, len(Z_COARSE) - 1)
    return reach[lo] & reach[hi]


def _transition(p0, p1, steps, c0=None, s0=None, lateral_cost: float = PlanWeights.lateral):
    """Cost of moving a diff-drive base from poses p0 to p1 (…, 3) in `steps` env steps."""
    dx, dy = p1[..., 0] - p0[..., 0], p1[..., 1] - p0[..., 1]
    c = np.cos(p0[..., 2]) if c0 is None else c0
    s = np.sin(p0[..., 2]) if s0 is None else s0
    fx, ly = c * dx + s * dy, -s * dx + c * dy
    dth = _wrap(p1[..., 2] - p0[..., 2])
    chord = np.hypot(fx, ly)
    half = 0.5 * dth
    lateral = np.abs(ly * np.cos(half) - fx * np.sin(half))
    over = np.maximum(chord - MAX_LIN * steps, 0.0) * 50.0 + np.maximum(np.abs(dth) - MAX_ANG * steps, 0.0) * 10.0
    return (chord + 0.15 * np.abs(dth) + 0.3 * chord * (fx < 0) + lateral_cost * lateral + 100.0 * over
            + 1000.0 * (over > 0.5))


def plan_base(ep: MapEpisode, cfg: MapMMConfig | None = None, progress: dict | None = None,
              start: tuple[float, float, float] | None = None, from_step: int = 0,
              weights: PlanWeights | None = None) -> dict:
    """The planned base pose for every step of the gripper path (see the module docstring).

    `start`, `from_step`: replan from this base pose while the desired gripper pose is at step
    `from_step` of the path (the reference does so when its base has fallen off the plan); the
    first keyframe is then `KEY_STEPS` ahead, the plan begins at `start` at `from_step`, and
    steps before `from_step` keep the start pose.
    The default is the episode's start pose at step 0, with the head start before keyframe 0.
    `weights`: the cost weights (default `PlanWeights()`).

    Returns {"poses": D (T+1, 7), "base": (T+1, 3), "cost": total, "bad_states": keyframes in an
    unreachable or uncleared state (0 for a clean plan), "loose_states": keyframes in a reachable
    state whose IK solution comes within JOINT_MARGIN of a joint limit, …}."""
    cfg = cfg or MapMMConfig()
    w = weights or PlanWeights()
    prog = progress or gripper_progress(ep, cfg)
    D, angle = prog["poses"], prog["door_angle"]
    T = len(D) - 1
    if not 0 <= from_step <= T:
        raise ValueError(f"plan_base: from_step {from_step} outside the gripper path's 0..{T}")
    replan = start is not None
    first = min(from_step + KEY_STEPS, T) if replan else 0
    keys = np.unique(np.concatenate([np.arange(first, T, KEY_STEPS), [T]]))
    g = D[keys]
    P = _state_poses(g).astype(np.float32)  # (K, S, 3)
    K, S = P.shape[:2]
    clear = _clearance_map(ep)
    cl = _lookup(clear, P[..., 0], P[..., 1])
    need = BASE_RADIUS + MARGIN
    if ep.door is not None:
        for k in range(K):
            (x0, y0), (x1, y1) = leaf_segment(ep.door, float(angle[keys[k]]))
            dl = point_segment_distance(P[k, :, 0], P[k, :, 1], x0, y0, x1, y1) - ep.door.thickness / 2 - 0.02
            cl[k] = np.minimum(cl[k], dl)
    st = _states(w.joint_margin)
    reach = _z_ok_states(g[:, 2], margin=w.joint_margin)
    strict = _z_ok_states(g[:, 2], "strict", w.joint_margin)
    state_cost = (st["comfort"][None] + 3.0 * np.maximum(0.5 - cl, 0.0) + w.unreachable * (~reach)
                  + (w.strict if ep.door is not None else 0.0) * (reach & ~strict)
                  + 3000.0 * (cl < need) + 3000.0 * np.maximum(need - cl, 0.0) / 0.05)
    # The first keyframe: from the start pose during the head start (or from the replanning pose
    # over the steps to the first keyframe).
    start = np.array(ep.robot_start if not replan else start, dtype=np.float64)
    lead = (keys[0] - from_step) if replan else cfg.head_start_steps
    acc = _transition(start[None], P[0], max(lead, 1), lateral_cost=w.lateral) + state_cost[0]
    back = np.zeros((K, S), dtype=np.int64)
    valid = st["pred"] >= 0
    predc = np.where(valid, st["pred"], 0)
    cosP, sinP = np.cos(P[..., 2]), np.sin(P[..., 2])
    for k in range(1, K):
        steps = float(keys[k] - keys[k - 1])
        p0 = P[k - 1][predc]  # (O, S, 3): predecessor poses
        cost = _transition(p0, P[k][None], steps, cosP[k - 1][predc], sinP[k - 1][predc], w.lateral) + acc[predc]
        cost = np.where(valid, cost, np.inf)
        o = np.argmin(cost, axis=0)
        acc = cost[o, np.arange(S)] + state_cost[k]
        back[k] = predc[o, np.arange(S)]
    last = int(np.argmin(acc))
    idx = np.zeros(K, dtype=np.int64)
    idx[-1] = last
    for k in range(K - 1, 0, -1):
        idx[k - 1] = back[k, idx[k]]
    kb = P[np.arange(K), idx]  # (K, 3)
    pen = float(((~reach[np.arange(K), idx]) | (cl[np.arange(K), idx] < need)).sum())
    # Can the base make the first move (start → keyframe 0) within its speeds? A replan that
    # cannot is no better than the plan it would replace (the reference then keeps that one).
    lead_s = max(lead, 1) * cfg.dt
    first_ok = bool(np.hypot(*(kb[0, :2] - start[:2])) <= cfg.base_speed * lead_s + 1e-6
                    and abs(_wrap(kb[0, 2] - start[2])) <= cfg.base_yaw_rate * lead_s + 1e-6)
    loose = int((reach & ~strict)[np.arange(K), idx].sum())
    # Per step: linear in position, shortest-arc in yaw between keyframes; a replan starts with
    # the replanning pose at from_step.
    if replan:
        keys_i, kb_i = np.concatenate([[from_step], keys]), np.concatenate([start[None], kb])
    else:
        keys_i, kb_i = keys, kb
    base = np.zeros((T + 1, 3))
    t = np.arange(T + 1)
    n = len(keys_i)
    seg = np.clip(np.searchsorted(keys_i, t, side="right") - 1, 0, n - 2) if n > 1 else np.zeros(T + 1, dtype=np.int64)
    if n > 1:
        t0, t1 = keys_i[seg], keys_i[seg + 1]
        f = np.clip((t - t0) / np.maximum(t1 - t0, 1), 0.0, 1.0)[:, None]
        a, b = kb_i[seg], kb_i[seg + 1]
        base[:, :2] = a[:, :2] + f * (b[:, :2] - a[:, :2])
        base[:, 2] = _wrap(a[:, 2] + f[:, 0] * _wrap(b[:, 2] - a[:, 2]))
    else:
        base[:] = kb_i[0]
    return {"poses": D, "goals": prog["goals"], "base": base, "keys": keys, "key_base": kb, "from_step": from_step,
            "replan": replan, "progress": prog, "first_move_ok": first_ok,
            "cost": float(acc[last]), "bad_states": pen, "loose_states": loose,
            "relative": np.stack(np.unravel_index(st["full"][idx], st["shape"]), 1)}


__all__ = ["plan_base", "gripper_progress", "reach_table", "PlanWeights", "KEY_STEPS", "CARRY_POSITION", "GOAL_NAMES"]
