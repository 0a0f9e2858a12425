"""Procedural apartments: (split, index, seed) → SceneSpec, a pure deterministic function.

Layout: the apartment's rectangle is cut (guillotine splits) into 2–4 rooms, each at least
`min_room_side` on a side. Adjacent rooms are joined by doorways along a random spanning tree of
the adjacency graph (plus sometimes one extra), so every room is reachable. Each room gets the
furniture of its kind: wall-standing pieces with their back to a wall and free-standing tables,
none overlapping another piece, a doorway zone, or the free zone another piece needs in front of
it. A layout is kept only when the robot base (on the occupancy grid) can reach the working zone
of every receptacle from every other; otherwise the next attempt of the same seed stream is used.

Train and val scenes come from disjoint seed streams, so no evaluation scene is a training scene.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from . import furniture
from .occupancy import OccupancyGrid
from .spec import SCENE_SPLITS, Box, Doorway, Receptacle, Room, SceneSpec

GENERATOR_VERSION = 1
SPLIT_STREAMS = {"train": 17_311, "val": 90_527}  # distinct seed streams per split
DEFAULT_SCENE_COUNTS = {"train": 48, "val": 12}

WALL_COLOR = (0.86, 0.84, 0.80)

ROOM_FURNITURE = {
    # kind: (always, optional pool, how many optional at most)
    "kitchen": (["fridge", "counter"], ["counter", "drawer_cabinet", "table"], 2),
    "living": (["table", "shelf"], ["side_table", "drawer_cabinet", "shelf"], 2),
    "bedroom": (["drawer_cabinet", "side_table"], ["shelf", "side_table"], 1),
    "office": (["table", "shelf"], ["drawer_cabinet", "side_table"], 1),
    "dining": (["table", "drawer_cabinet"], ["counter", "side_table"], 1),
}
FREE_STANDING = {"table"}


@dataclass(frozen=True)
class SceneGenConfig:
    wall_height: float = 2.5
    wall_thickness: float = 0.10
    min_room_side: float = 3.0
    door_width: tuple[float, float] = (1.0, 1.2)  # Fetch's base is 0.56 m wide
    door_zone_depth: float = 1.0  # free floor kept on each side of a doorway
    furniture_gap: float = 0.05
    max_attempts: int = 200


class SceneGenerationError(RuntimeError):
    pass


def scene_id(split: str, index: int, seed: int = 0) -> str:
    return f"{split}_{index:04d}" if seed == 0 else f"{split}_s{seed}_{index:04d}"


def generate_scene(split: str, index: int, seed: int = 0, config: SceneGenConfig | None = None) -> SceneSpec:
    """The scene of (split, index, seed). Same arguments → identical SceneSpec, on any machine."""
    if split not in SCENE_SPLITS:
        raise ValueError(f"scene split must be one of {SCENE_SPLITS}, got {split!r}")
    if index < 0:
        raise ValueError(f"scene index must be >= 0, got {index}")
    cfg = config or SceneGenConfig()
    rng = np.random.default_rng(np.random.SeedSequence([SPLIT_STREAMS[split], seed, index]))
    for attempt in range(cfg.max_attempts):
        spec = _try_layout(rng, cfg, split, index, seed, attempt)
        if spec is not None:
            return spec
    raise SceneGenerationError(f"no valid layout for {scene_id(split, index, seed)} in {cfg.max_attempts} attempts")


# --------------------------------------------------------------------------------------------
# rooms, doorways, walls

def _split_rooms(rng, width, height, n_rooms, min_side):
    rects = [(0.0, 0.0, width, height)]
    while len(rects) < n_rooms:
        order = sorted(range(len(rects)), key=lambda k: -(rects[k][2] - rects[k][0]) * (rects[k][3] - rects[k][1]))
        for k in order:
            x0, y0, x1, y1 = rects[k]
            along_x = (x1 - x0) >= (y1 - y0)
            span = (x1 - x0) if along_x else (y1 - y0)
            if span < 2 * min_side:
                continue
            lo, hi = max(0.38, min_side / span), min(0.62, 1 - min_side / span)
            cut = round((x0 if along_x else y0) + rng.uniform(lo, hi) * span, 2)
            a, b = ((x0, y0, cut, y1), (cut, y0, x1, y1)) if along_x else ((x0, y0, x1, cut), (x0, cut, x1, y1))
            rects[k:k + 1] = [a, b]
            break
        else:
            return None
    return rects


def _shared_edge(a, b, eps=1e-6):
    """(along, fixed coordinate, lo, hi) of the boundary rooms a and b share, or None."""
    if abs(a[2] - b[0]) < eps or abs(b[2] - a[0]) < eps:
        x = a[2] if abs(a[2] - b[0]) < eps else a[0]
        lo, hi = max(a[1], b[1]), min(a[3], b[3])
        return ("y", x, lo, hi) if hi > lo else None
    if abs(a[3] - b[1]) < eps or abs(b[3] - a[1]) < eps:
        y = a[3] if abs(a[3] - b[1]) < eps else a[1]
        lo, hi = max(a[0], b[0]), min(a[2], b[2])
        return ("x", y, lo, hi) if hi > lo else None
    return None


def _wall_box(name, along, fixed, lo, hi, cfg) -> Box:
    t, h = cfg.wall_thickness, cfg.wall_height
    half_len = (hi - lo) / 2 + t / 2  # overlap at corners and T-junctions
    mid = (lo + hi) / 2
    if along == "x":
        return Box(name, (round(mid, 4), round(fixed, 4), h / 2), (round(half_len, 4), t / 2, h / 2), WALL_COLOR)
    return Box(name, (round(fixed, 4), round(mid, 4), h / 2), (t / 2, round(half_len, 4), h / 2), WALL_COLOR)


def _doors_and_walls(rng, rects, cfg):
    n = len(rects)
    edges = []
    for a in range(n):
        for b in range(a + 1, n):
            e = _shared_edge(rects[a], rects[b])
            if e and e[3] - e[2] >= cfg.door_width[1] + 1.0:
                edges.append((a, b, e))
    # Random spanning tree (Kruskal over a shuffled edge list), plus maybe one extra door.
    parent = list(range(n))

    def find(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    chosen, spare = [], []
    for k in rng.permutation(len(edges)):
        a, b, e = edges[k]
        if find(a) != find(b):
            parent[find(a)] = find(b)
            chosen.append(edges[k])
        else:
            spare.append(edges[k])
    if len({find(k) for k in range(n)}) > 1:
        return None
    if spare and rng.random() < 0.3:
        chosen.append(spare[0])

    doorways, gaps = [], {}
    for a, b, (along, fixed, lo, hi) in chosen:
        w = round(rng.uniform(*cfg.door_width), 3)
        c = round(rng.uniform(lo + 0.5 + w / 2, hi - 0.5 - w / 2), 3)
        center = (c, fixed) if along == "x" else (fixed, c)
        doorways.append(Doorway(f"door_{len(doorways)}", center, w, along, (f"room_{a}", f"room_{b}")))
        gaps.setdefault((a, b), []).append((c - w / 2, c + w / 2))

    width, height = rects[0][2], rects[0][3]
    for r in rects:
        width, height = max(width, r[2]), max(height, r[3])
    walls = [
        _wall_box("wall_s", "x", 0.0, 0.0, width, cfg),
        _wall_box("wall_n", "x", height, 0.0, width, cfg),
        _wall_box("wall_w", "y", 0.0, 0.0, height, cfg),
        _wall_box("wall_e", "y", width, 0.0, height, cfg),
    ]
    for a in range(n):
        for b in range(a + 1, n):
            e = _shared_edge(rects[a], rects[b])
            if not e:
                continue
            along, fixed, lo, hi = e
            cuts = sorted(gaps.get((a, b), []))
            start = lo
            for k, (g0, g1) in enumerate(cuts + [(hi, hi)]):
                # Keep the door gap clear of the corner overlap of `_wall_box`.
                end = g0 - (cfg.wall_thickness / 2 if g0 < hi else 0.0)
                if end - start > 1e-3:
                    walls.append(_wall_box(f"wall_{a}_{b}_{k}", along, fixed, start, end, cfg))
                start = g1 + cfg.wall_thickness / 2
    return doorways, walls


# --------------------------------------------------------------------------------------------
# furniture

def _overlap(a, b, gap=0.0) -> bool:
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def _inside(a, outer, tol=1e-6) -> bool:
    return a[0] >= outer[0] - tol and a[1] >= outer[1] - tol and a[2] <= outer[2] + tol and a[3] <= outer[3] + tol


def _door_zones(doorways, cfg):
    zones = []
    for d in doorways:
        hw, dd = d.width / 2 + 0.15, cfg.door_zone_depth
        x, y = d.center
        zones.append((x - hw, y - dd, x + hw, y + dd) if d.along == "x" else (x - dd, y - hw, x + dd, y + hw))
    return zones


def _candidate_pose(rng, design: Receptacle, interior, free_standing: bool):
    x0, y0, x1, y1 = interior
    if free_standing:
        yaw = float(rng.choice([0.0, math.pi / 2]))
        return (round(rng.uniform(x0, x1), 3), round(rng.uniform(y0, y1), 3), yaw)
    # Back against one of the four walls, facing into the room.
    side = int(rng.integers(4))
    normal = [(0, 1), (0, -1), (1, 0), (-1, 0)][side]  # inward normals of walls s, n, w, e
    yaw = math.atan2(normal[1], normal[0])
    back = -design.footprint[0] + 0.01  # distance from the wall face to the local origin
    if side == 0:
        return (round(rng.uniform(x0, x1), 3), round(y0 + back, 3), yaw)
    if side == 1:
        return (round(rng.uniform(x0, x1), 3), round(y1 - back, 3), yaw)
    if side == 2:
        return (round(x0 + back, 3), round(rng.uniform(y0, y1), 3), yaw)
    return (round(x1 - back, 3), round(rng.uniform(y0, y1), 3), yaw)


def _place_room(rng, room_idx, room_kind, interior, plan, counters, placed, door_zones, cfg):
    """Place the pieces of `plan` in one room; returns False if a mandatory piece does not fit."""
    always, pool, n_opt = ROOM_FURNITURE[room_kind]
    optional = [pool[k] for k in rng.permutation(len(pool))[: int(rng.integers(0, n_opt + 1))]]
    for k, kind in enumerate(always + optional):
        mandatory = k < len(always)
        design = furniture.DESIGNS[kind](rng)
        for _ in range(60):
            pose = _candidate_pose(rng, design, interior, kind in FREE_STANDING)
            cand = replace(design, pose=pose)
            fp = cand.footprint_aabb()
            acc = cand.access_rects()
            if not _inside(fp, interior) or not all(_inside(a, interior) for a in acc):
                continue
            if any(_overlap(fp, z) for z in door_zones):
                continue
            clash = False
            for other in placed:
                ofp = other.footprint_aabb()
                if _overlap(fp, ofp, cfg.furniture_gap) or any(_overlap(fp, a) for a in other.access_rects()):
                    clash = True
                    break
                if any(_overlap(a, ofp) for a in acc):
                    clash = True
                    break
            if clash:
                continue
            rid = f"{kind}_{counters.get(kind, 0)}"
            counters[kind] = counters.get(kind, 0) + 1
            placed.append(replace(cand, id=rid, room=f"room_{room_idx}"))
            break
        else:
            if mandatory:
                return False
    return True


def _reachable(spec: SceneSpec) -> bool:
    """Every receptacle's working zone holds free cells of one common connected component."""
    grid = OccupancyGrid(spec)
    common = None
    for r in spec.receptacles:
        labels = set()
        for rect in r.access_rects():
            cells = grid.free_cells_in(rect)
            labels |= {int(grid.labels[i, j]) for i, j in cells}
        labels.discard(0)
        common = labels if common is None else common & labels
        if not common:
            return False
    return True


def _try_layout(rng, cfg: SceneGenConfig, split, index, seed, attempt) -> SceneSpec | None:
    n_rooms = int(rng.choice([2, 3, 4], p=[0.3, 0.4, 0.3]))
    width = round(rng.uniform(6.5, 8.0) + 1.2 * (n_rooms - 2), 2)
    height = round(rng.uniform(5.0, 6.5) + 0.6 * (n_rooms - 2), 2)
    rects = _split_rooms(rng, width, height, n_rooms, cfg.min_room_side)
    if rects is None:
        return None
    dw = _doors_and_walls(rng, rects, cfg)
    if dw is None:
        return None
    doorways, walls = dw
    others = ["living", "bedroom", "office", "dining"]
    kinds = ["kitchen"] + [others[k] for k in rng.permutation(len(others))[: n_rooms - 1]]
    # The kitchen is the largest room: it holds the most furniture.
    order = sorted(range(n_rooms), key=lambda k: -(rects[k][2] - rects[k][0]) * (rects[k][3] - rects[k][1]))
    room_kind = {order[k]: kinds[k] for k in range(n_rooms)}
    rooms = tuple(Room(f"room_{k}", room_kind[k], tuple(round(v, 4) for v in rects[k])) for k in range(n_rooms))
    zones = _door_zones(doorways, cfg)
    placed: list[Receptacle] = []
    counters: dict[str, int] = {}
    t2 = cfg.wall_thickness / 2
    for k in range(n_rooms):
        x0, y0, x1, y1 = rects[k]
        interior = (x0 + t2, y0 + t2, x1 - t2, y1 - t2)
        if not _place_room(rng, k, room_kind[k], interior, None, counters, placed, zones, cfg):
            return None
    kinds_present = {r.kind for r in placed}
    n_open = sum(r.kind in furniture.DESIGNS and not r.articulated for r in placed)
    if not {"fridge", "drawer_cabinet"} <= kinds_present or n_open < 3:
        return None
    t = cfg.wall_thickness
    spec = SceneSpec(
        scene_id=scene_id(split, index, seed), split=split, index=index, seed=seed,
        bounds=(-t / 2, -t / 2, round(width + t / 2, 4), round(height + t / 2, 4)),
        wall_height=cfg.wall_height, wall_thickness=t, rooms=rooms, walls=tuple(walls),
        doorways=tuple(doorways), receptacles=tuple(placed),
        generator={"name": "hpd_rearrange.scenes.generator", "version": GENERATOR_VERSION,
                   "attempt": attempt, "config": json.loads(json.dumps(asdict(cfg)))},  # JSON-native
    )
    return spec if _reachable(spec) else None
