"""Deterministic generation of map-based episodes from (task, index, seed).

The same (task, index, seed) gives the same episode, byte for byte (a numpy Generator seeded
with `[seed, task code, index]`; nothing else is random). Rejection sampling inside an episode
retries with the same stream until every check passes:

- desks and obstacles keep a gap the base can drive through (≥ 0.7 m) and stay off the walls;
- every goal pose has a collision-free nominal base placement (gripper 0.7 m ahead of the base
  centre, facing it) with ≥ 0.38 m clearance;
- the robot's start, and every nominal placement, lie in one connected component of the free
  space inflated by the base radius (for Task 2 with the door at its open angle);
- the gripper's whole path — the carry pose at the start, then each goal's via poses and goal pose
  in straight lines — keeps its collision sphere out of every box (the door leaf closed before the
  opening goals, open after; the gripper holds the handle in between).

Tasks. `task1`: one room (5–7 m square-ish), a pick desk, a place desk, 0–1 more desks and 2–4
obstacles; goals pick → place. `task2`: two rooms side by side joined by a 1 m doorway with a
hinged pull door (opening into the pick room by 75°); pick desk and obstacles in room A, place desk
in room B; goals pick → door_grasp (via a pre-grasp 0.25 m in front of the handle) → door_open (via
poses along the handle's arc) → place (via: back off the leaf, round its free end, the doorway,
into room B). Sub-skill episodes (`navigate`, `avoid`, `pick`, `place`, `open`) reuse these layouts
with their own start states and goal subsets (see `tasks.py`). Sizes and counts are choices of
ours; the paper gives none beyond Fig. 3.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
from scipy import ndimage

from .kinematics import CARRY_POSITION
from .occupancy import (
    BASE_RADIUS,
    GRID_RES,
    clearance,
    handle_point,
    leaf_direction,
    pull_normal,
    rasterize_leaf,
    static_grid,
)
from .spec import CANVAS, Box, Door, GoalPose, MapDataset, MapEpisode, Room

SUBSKILLS = ("navigate", "avoid", "pick", "place", "open")
GENERATED_TASKS = ("task1", "task2", *SUBSKILLS)
WALL_T = 0.1
WALL_H = 2.0
REACH = 0.7  # nominal gripper distance ahead of the base centre at a goal
PLACEMENT_CLEARANCE = 0.38
GRIPPER_RADIUS = 0.07  # the gripper's collision sphere in the generator's path check
PICK_LIFT = 0.1  # gripper above the desk top at pick / place
MAX_ATTEMPTS = 400
APPROACH = 0.3  # pick / place: a pre-pose this far back along the gripper axis, then straight in
PATH_DESK_CLEARANCE = 0.05  # the gripper's 2-D path stays this far from desks (except the final approach)
PATH_OBSTACLE_CLEARANCE = 0.1  # ... and this far from obstacle footprints


class GenerationError(RuntimeError):
    pass


def _task_code(task: str) -> int:
    return zlib.crc32(task.encode())


def _rng(task: str, index: int, seed: int) -> np.random.Generator:
    return np.random.default_rng([seed, _task_code(task), index])


def _pose(xyz, yaw: float, pitch: float = 0.0) -> tuple:
    cy, sy, cp, sp = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    # Rz(yaw)·Ry(pitch)
    q = (cy * cp, -sy * sp, cy * sp, sy * cp)
    return tuple(round(float(v), 5) for v in (*xyz, *q))


def _room_walls(room: Room, skip_sides: tuple[str, ...] = ()) -> list[Box]:
    (x0, y0), (x1, y1) = room.lo, room.hi
    t = WALL_T / 2
    walls = {
        "south": ((x0 + x1) / 2, y0 - t, (x1 - x0) / 2 + WALL_T, t),
        "north": ((x0 + x1) / 2, y1 + t, (x1 - x0) / 2 + WALL_T, t),
        "west": (x0 - t, (y0 + y1) / 2, t, (y1 - y0) / 2 + WALL_T),
        "east": (x1 + t, (y0 + y1) / 2, t, (y1 - y0) / 2 + WALL_T),
    }
    return [Box(f"{room.name}_wall_{s}", "wall", (round(cx, 4), round(cy, 4)), (round(hx, 4), round(hy, 4)), WALL_H)
            for s, (cx, cy, hx, hy) in walls.items() if s not in skip_sides]


def _overlaps(b: Box, boxes: list[Box], gap: float) -> bool:
    for o in boxes:
        if (abs(b.center[0] - o.center[0]) < b.half_size[0] + o.half_size[0] + gap
                and abs(b.center[1] - o.center[1]) < b.half_size[1] + o.half_size[1] + gap):
            return True
    return False


def _inside(b: Box, room: Room, margin: float) -> bool:
    return (b.center[0] - b.half_size[0] >= room.lo[0] + margin and b.center[0] + b.half_size[0] <= room.hi[0] - margin
            and b.center[1] - b.half_size[1] >= room.lo[1] + margin and b.center[1] + b.half_size[1] <= room.hi[1] - margin)


def _place_desk(rng, name, room: Room, placed: list[Box], keep_out: list[tuple[float, float, float]]) -> Box | None:
    for _ in range(60):
        hx, hy = rng.uniform(0.3, 0.6), rng.uniform(0.25, 0.4)
        if rng.random() < 0.5:
            hx, hy = hy, hx
        # Either against a wall (a common desk) or free-standing.
        cx = rng.uniform(room.lo[0] + hx + 0.02, room.hi[0] - hx - 0.02)
        cy = rng.uniform(room.lo[1] + hy + 0.02, room.hi[1] - hy - 0.02)
        if rng.random() < 0.5:
            side = rng.integers(4)
            if side == 0:
                cx = room.lo[0] + hx + 0.02
            elif side == 1:
                cx = room.hi[0] - hx - 0.02
            elif side == 2:
                cy = room.lo[1] + hy + 0.02
            else:
                cy = room.hi[1] - hy - 0.02
        b = Box(name, "desk", (round(cx, 4), round(cy, 4)), (round(hx, 4), round(hy, 4)), round(rng.uniform(0.6, 0.75), 4))
        if _overlaps(b, placed, 0.8):
            continue
        if any(math.hypot(cx - kx, cy - ky) < kr + max(hx, hy) for kx, ky, kr in keep_out):
            continue
        return b
    return None


def _goal_on_desk(rng, name: str, desk: Box, clear: np.ndarray) -> GoalPose | None:
    """A gripper pose over one free side of `desk`: 0.08–0.22 m in from the edge, PICK_LIFT above
    the top, level, pointing into the desk (±0.3 rad)."""
    sides = rng.permutation(4)
    for side in sides:
        normal = [(1, 0), (-1, 0), (0, 1), (0, -1)][side]  # outward normal of the side
        nx, ny = normal
        half_len = desk.half_size[1] if nx else desk.half_size[0]
        depth = desk.half_size[0] if nx else desk.half_size[1]
        along = rng.uniform(-half_len + 0.1, half_len - 0.1) if half_len > 0.12 else 0.0
        inset = rng.uniform(0.08, min(0.22, depth))
        ex = desk.center[0] + nx * (depth - inset) + (0 if nx else along)
        ey = desk.center[1] + ny * (depth - inset) + (along if nx else 0)
        yaw = math.atan2(-ny, -nx) + rng.uniform(-0.3, 0.3)
        bx, by = ex - REACH * math.cos(yaw), ey - REACH * math.sin(yaw)
        if _clearance_at(clear, bx, by) < PLACEMENT_CLEARANCE:
            continue
        z = desk.height + PICK_LIFT
        pre = (ex - APPROACH * math.cos(yaw), ey - APPROACH * math.sin(yaw), z)
        return GoalPose(name, _pose((ex, ey, z), yaw), via=(_pose(pre, yaw),))
    return None


def _clearance_at(clear: np.ndarray, x: float, y: float) -> float:
    ix, iy = int(x / GRID_RES), int(y / GRID_RES)
    if not (0 <= iy < clear.shape[0] and 0 <= ix < clear.shape[1]):
        return 0.0
    return float(clear[iy, ix])


def placement(goal: GoalPose) -> tuple[float, float, float]:
    """The nominal base pose of a goal: gripper REACH ahead of the base centre, base facing its yaw."""
    x, y = goal.pose[0], goal.pose[1]
    yaw = _yaw_of(goal.pose)
    return x - REACH * math.cos(yaw), y - REACH * math.sin(yaw), yaw


def _yaw_of(pose) -> float:
    w, x, y, z = pose[3:7]
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _place_obstacles(rng, count, room: Room, placed: list[Box], keep_out, prefix: str) -> list[Box]:
    out = []
    for k in range(count):
        for _ in range(40):
            hx, hy = rng.uniform(0.12, 0.35), rng.uniform(0.12, 0.35)
            cx = rng.uniform(room.lo[0] + hx + 0.7, room.hi[0] - hx - 0.7) if room.hi[0] - room.lo[0] > 2 * hx + 1.4 else None
            cy = rng.uniform(room.lo[1] + hy + 0.7, room.hi[1] - hy - 0.7) if room.hi[1] - room.lo[1] > 2 * hy + 1.4 else None
            if cx is None or cy is None:
                break
            b = Box(f"{prefix}obstacle_{k}", "obstacle", (round(cx, 4), round(cy, 4)), (round(hx, 4), round(hy, 4)),
                    round(rng.uniform(0.3, 0.7), 4))
            if _overlaps(b, placed + out, 0.7):
                continue
            if any(math.hypot(cx - kx, cy - ky) < kr + max(hx, hy) for kx, ky, kr in keep_out):
                continue
            out.append(b)
            break
    return out


def _start_pose(rng, room: Room, clear: np.ndarray, far_from: list[tuple[float, float, float]]):
    for _ in range(200):
        x = rng.uniform(room.lo[0] + 0.4, room.hi[0] - 0.4)
        y = rng.uniform(room.lo[1] + 0.4, room.hi[1] - 0.4)
        yaw = rng.uniform(-math.pi, math.pi)
        if _clearance_at(clear, x, y) < 0.5:
            continue
        # The carry pose's gripper (0.75 m ahead) must be inside the room and clear too.
        gx, gy = x + CARRY_POSITION[0] * math.cos(yaw), y + CARRY_POSITION[0] * math.sin(yaw)
        if _clearance_at(clear, gx, gy) < 0.15:
            continue
        if any(math.hypot(x - fx, y - fy) < fr or math.hypot(x - fx, y - fy) > fr_max
               for fx, fy, fr, fr_max in far_from):
            continue
        return round(x, 4), round(y, 4), round(yaw, 4)
    return None


def _door_goals(door: Door, doorway_centre: np.ndarray, into_b: np.ndarray) -> list[GoalPose]:
    z = door.handle_height
    n0 = pull_normal(door, 0.0)
    grasp = handle_point(door, 0.0)
    yaw0 = math.atan2(-n0[1], -n0[0])
    pre = grasp + 0.25 * n0
    g_grasp = GoalPose("door_grasp", _pose((*grasp, z), yaw0), via=(_pose((*pre, z), yaw0),))
    arc = []
    steps = 15
    for k in range(1, steps + 1):
        a = door.open_angle * k / steps
        p = handle_point(door, a)
        n = pull_normal(door, a)
        arc.append(_pose((*p, z), math.atan2(-n[1], -n[0])))
    g_open = GoalPose("door_open", arc[-1], via=tuple(arc[:-1]))
    return [g_grasp, g_open]


def _place_via(door: Door, doorway_centre: np.ndarray, into_b: np.ndarray) -> tuple:
    z = door.handle_height
    a = door.open_angle
    n, d = pull_normal(door, a), leaf_direction(door, a)
    h = np.asarray(door.hinge)
    open_grip = handle_point(door, a)
    yaw_n = math.atan2(-n[1], -n[0])
    yaw_b = math.atan2(into_b[1], into_b[0])
    w1 = open_grip + 0.25 * n
    w2 = h + (door.width + 0.4) * d + 0.1 * n
    w3 = doorway_centre - 0.4 * into_b
    w4 = doorway_centre + 0.5 * into_b
    return (_pose((*w1, z), yaw_n), _pose((*w2, z), 0.5 * (yaw_n + yaw_b) if abs(yaw_n - yaw_b) < math.pi else yaw_b),
            _pose((*w3, z), yaw_b), _pose((*w4, z), yaw_b))


def _after(prev: GoalPose, goal: GoalPose) -> GoalPose:
    """`goal` reached after `prev` (a pick or place): its path first retreats to prev's pre-pose."""
    return GoalPose(goal.name, goal.pose, via=(prev.via[-1], *goal.via))


def ee_path_points(ep: MapEpisode, step: float = 0.02) -> list[tuple[int, np.ndarray]]:
    """The gripper path as (goal index, (K, 3) sampled points) per straight segment, from the carry
    pose at the robot's start through every via pose and goal pose."""
    x, y, yaw = ep.robot_start
    cur = np.array([x + CARRY_POSITION[0] * math.cos(yaw), y + CARRY_POSITION[0] * math.sin(yaw), CARRY_POSITION[2]])
    out = []
    for gi, g in enumerate(ep.goals):
        for p in (*g.via, g.pose):
            nxt = np.asarray(p[:3])
            n = max(2, int(math.ceil(np.linalg.norm(nxt - cur) / step)) + 1)
            out.append((gi, cur[None] + np.linspace(0, 1, n)[:, None] * (nxt - cur)[None]))
            cur = nxt
    return out


def _path_crosses_footprints(ep: MapEpisode) -> bool:
    """The gripper's 2-D path passes over a desk (other than in a pick/place's final approach) or
    an obstacle: the base, which trails the gripper, could not follow it."""
    segs = ee_path_points(ep)
    for k, (gi, pts) in enumerate(segs):
        final = k + 1 == len(segs) or segs[k + 1][0] != gi
        first_after_desk_goal = k > 0 and segs[k - 1][0] != gi and ep.goals[gi - 1].name in ("pick", "place")
        for b in ep.boxes:
            if b.kind == "wall":
                continue
            margin = PATH_DESK_CLEARANCE if b.kind == "desk" else PATH_OBSTACLE_CLEARANCE
            if b.kind == "desk" and ((final and ep.goals[gi].name in ("pick", "place")) or first_after_desk_goal):
                continue
            d = np.maximum(np.abs(pts[:, :2] - np.asarray(b.center)) - np.asarray(b.half_size), 0.0)
            if (np.hypot(d[:, 0], d[:, 1]) < margin).any():
                return True
    return False


def _path_collides(ep: MapEpisode) -> bool:
    if _path_crosses_footprints(ep):
        return True
    boxes = np.array([[b.center[0], b.center[1], b.half_size[0], b.half_size[1], b.height] for b in ep.boxes])
    door = ep.door
    names = [g.name for g in ep.goals]
    for gi, pts in ee_path_points(ep):
        d = np.maximum(np.abs(pts[:, None, :2] - boxes[None, :, :2]) - boxes[None, :, 2:4], 0.0)
        dz = np.maximum(pts[:, None, 2] - boxes[None, :, 4], 0.0)
        if (np.sqrt((d ** 2).sum(-1) + dz ** 2) < GRIPPER_RADIUS).any():
            return True
        if door is not None and names[gi] not in ("door_open",):
            opened = "door_open" in names[:gi]
            a = door.open_angle if opened else 0.0
            from .occupancy import leaf_segment, point_segment_distance

            (x0, y0), (x1, y1) = leaf_segment(door, a)
            dist = point_segment_distance(pts[:, 0], pts[:, 1], x0, y0, x1, y1)
            lim = GRIPPER_RADIUS + door.thickness / 2
            if names[gi] == "door_grasp":
                dist = dist[:-int(0.25 / 0.02)]  # the last straight move onto the handle touches it by design
            if (dist < lim).any():
                return True
    return False


def _connected(ep: MapEpisode, points: list[tuple[float, float]]) -> bool:
    occ = static_grid(ep)
    if ep.door is not None:
        occ = rasterize_leaf(occ, ep.door, ep.door.open_angle)
    free = clearance(occ) > BASE_RADIUS + 0.02
    labels, _ = ndimage.label(free)
    ids = set()
    for x, y in points:
        ix, iy = int(x / GRID_RES), int(y / GRID_RES)
        if not (0 <= iy < free.shape[0] and 0 <= ix < free.shape[1]) or labels[iy, ix] == 0:
            return False
        ids.add(int(labels[iy, ix]))
    return len(ids) == 1


def _one_room_layout(rng, n_obstacles, n_extra_desks):
    w, h = rng.uniform(5.0, 7.0), rng.uniform(5.0, 7.0)
    lo = (round(rng.uniform(0.3, CANVAS[0] - w - 0.3), 4), round(rng.uniform(0.3, CANVAS[1] - h - 0.3), 4))
    room = Room("room", lo, (round(lo[0] + w, 4), round(lo[1] + h, 4)))
    return room, _room_walls(room)


def _sample(task: str, rng, index: int, seed: int) -> MapEpisode | None:
    eid = f"{task}-s{seed}-{index:06d}"
    if task in ("task1", "navigate", "avoid", "pick", "place"):
        room, walls = _one_room_layout(rng, 0, 0)
        rooms = (room,)
        boxes: list[Box] = list(walls)
        pick_desk = _place_desk(rng, "desk_pick", room, boxes, [])
        if pick_desk is None:
            return None
        boxes.append(pick_desk)
        place_desk = _place_desk(rng, "desk_place", room, boxes, [])
        if place_desk is None:
            return None
        boxes.append(place_desk)
        if rng.random() < 0.5:
            extra = _place_desk(rng, "desk_extra", room, boxes, [])
            if extra is not None:
                boxes.append(extra)
        door = None
        ep0 = MapEpisode(eid, task, index, seed, CANVAS, rooms, tuple(boxes), None, (1.0, 1.0, 0.0), (GoalPose("pick", _pose((0, 0, 1), 0)),))
        clear = clearance(static_grid(ep0))
        pick = _goal_on_desk(rng, "pick", pick_desk, clear)
        place = _goal_on_desk(rng, "place", place_desk, clear)
        if pick is None or place is None:
            return None
        keep = [(*placement(g)[:2], 0.9) for g in (pick, place)]
        n_obs = {"task1": rng.integers(2, 5), "navigate": 0, "avoid": rng.integers(5, 8),
                 "pick": rng.integers(1, 4), "place": rng.integers(1, 4)}[task]
        boxes += _place_obstacles(rng, int(n_obs), room, boxes, keep, "")
        goals = {"task1": (pick, _after(pick, place)), "navigate": (pick,), "avoid": (pick,), "pick": (pick,),
                 "place": (place,)}[task]
        start_room = room
    else:  # task2, open: two rooms and a door
        wa, wb, h = rng.uniform(4.5, 6.0), rng.uniform(4.0, 6.0), rng.uniform(5.0, 7.0)
        x0 = rng.uniform(0.3, CANVAS[0] - (wa + wb + WALL_T) - 0.3)
        y0 = rng.uniform(0.3, CANVAS[1] - h - 0.3)
        room_a = Room("room_a", (round(x0, 4), round(y0, 4)), (round(x0 + wa, 4), round(y0 + h, 4)))
        xw = x0 + wa + WALL_T / 2
        room_b = Room("room_b", (round(x0 + wa + WALL_T, 4), round(y0, 4)), (round(x0 + wa + WALL_T + wb, 4), round(y0 + h, 4)))
        rooms = (room_a, room_b)
        width = 1.0
        yd = rng.uniform(y0 + 1.5, y0 + h - 1.5 - width)
        walls = _room_walls(room_a, ("east",)) + _room_walls(room_b, ("west",))
        t = WALL_T / 2
        lower_len, upper_len = yd - (y0 - WALL_T), (y0 + h + WALL_T) - (yd + width)
        walls.append(Box("wall_shared_lower", "wall", (round(xw, 4), round(y0 - WALL_T + lower_len / 2, 4)), (t, round(lower_len / 2, 4)), WALL_H))
        walls.append(Box("wall_shared_upper", "wall", (round(xw, 4), round(yd + width + upper_len / 2, 4)), (t, round(upper_len / 2, 4)), WALL_H))
        if rng.random() < 0.5:
            hinge, closed_yaw, sign = (xw, yd), math.pi / 2, 1.0
        else:
            hinge, closed_yaw, sign = (xw, yd + width), -math.pi / 2, -1.0
        door = Door((round(hinge[0], 4), round(hinge[1], 4)), width, 0.04, WALL_H, closed_yaw, sign,
                    round(math.radians(75), 5), 0.85, 1.0, 0.1)
        centre = np.array([xw, yd + width / 2])
        into_b = np.array([1.0, 0.0])
        door_keep = [(float(centre[0]), float(centre[1]), 2.0)]
        boxes = list(walls)
        if task == "task2":
            pick_desk = _place_desk(rng, "desk_pick", room_a, boxes, door_keep)
            if pick_desk is None:
                return None
            boxes.append(pick_desk)
            place_desk = _place_desk(rng, "desk_place", room_b, boxes, door_keep)
            if place_desk is None:
                return None
            boxes.append(place_desk)
        ep0 = MapEpisode(eid, task, index, seed, CANVAS, rooms, tuple(boxes), door, (1.0, 1.0, 0.0), (GoalPose("pick", _pose((0, 0, 1), 0)),))
        clear = clearance(static_grid(ep0))
        door_goals = _door_goals(door, centre, into_b)
        if task == "task2":
            pick = _goal_on_desk(rng, "pick", pick_desk, clear)
            place = _goal_on_desk(rng, "place", place_desk, clear)
            if pick is None or place is None:
                return None
            place = GoalPose("place", place.pose, via=(*_place_via(door, centre, into_b), *place.via))
            keep = [(*placement(g)[:2], 0.9) for g in (pick, place)] + door_keep
            boxes += _place_obstacles(rng, int(rng.integers(1, 4)), room_a, boxes, keep, "a_")
            boxes += _place_obstacles(rng, int(rng.integers(1, 3)), room_b, boxes, keep, "b_")
            goals = (pick, _after(pick, door_goals[0]), door_goals[1], place)
        else:
            boxes += _place_obstacles(rng, int(rng.integers(1, 3)), room_a, boxes, door_keep, "a_")
            goals = tuple(door_goals)
        start_room = room_a
    ep1 = MapEpisode(eid, task, index, seed, CANVAS, rooms, tuple(boxes), door, (1.0, 1.0, 0.0), goals)
    clear = clearance(static_grid(ep1))
    for g in goals:
        if g.name in ("pick", "place") and _clearance_at(clear, *placement(g)[:2]) < PLACEMENT_CLEARANCE:
            return None
    first = goals[0]
    fx, fy = placement(first)[:2] if first.name in ("pick", "place") else (first.pose[0], first.pose[1])
    ranges = {"task1": (2.0, 99.0), "task2": (1.5, 99.0), "navigate": (3.0, 99.0), "avoid": (2.5, 99.0),
              "pick": (0.8, 1.6), "place": (0.8, 1.6), "open": (1.2, 2.2)}[task]
    start = _start_pose(rng, start_room, clear, [(fx, fy, *ranges)])
    if start is None:
        return None
    ep = MapEpisode(eid, task, index, seed, CANVAS, rooms, tuple(boxes), door, start, goals)
    if _path_collides(ep):
        return None
    pts = [start[:2]] + [placement(g)[:2] for g in goals if g.name in ("pick", "place")]
    if not _connected(ep, pts):
        return None
    return ep


def generate_episode(task: str, index: int, seed: int) -> MapEpisode:
    if task not in GENERATED_TASKS:
        raise ValueError(f"task must be one of {GENERATED_TASKS}, got {task!r}")
    if index < 0 or seed < 0:
        raise ValueError(f"index and seed must be ≥ 0, got index={index}, seed={seed}")
    rng = _rng(task, index, seed)
    for _ in range(MAX_ATTEMPTS):
        ep = _sample(task, rng, index, seed)
        if ep is not None:
            return ep
    raise GenerationError(f"{task} index {index} seed {seed}: no valid episode in {MAX_ATTEMPTS} attempts")


def generate_dataset(task: str, num: int, seed: int, start: int = 0) -> MapDataset:
    eps = [generate_episode(task, i, seed) for i in range(start, start + num)]
    return MapDataset(task, seed, eps, {"name": "hpd_rearrange.mapmm.generator", "version": 1, "start": start})
