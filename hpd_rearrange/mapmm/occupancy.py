"""Occupancy grids of a map-based episode and the geometry of its door.

- `static_grid(ep)`: a boolean grid at `GRID_RES` = 0.05 m over the whole canvas; a cell is
  occupied when its centre lies outside every room or inside a wall, desk or obstacle box
  (every box blocks the base whatever its height). Rows are y, columns x: `grid[iy, ix]` is the cell
  with centre `((ix + 0.5)·res, (iy + 0.5)·res)`.
- `clearance(grid)`: the Euclidean distance (m) from each cell centre to the nearest occupied cell
  centre (scipy's exact EDT). The base collides when this is below `BASE_RADIUS` at its cell: the
  footprint disc contains an occupied cell's centre, N²M²'s "footprint over occupied cells".
- The door leaf is the only moving part: `leaf_segment` gives its centre line at any angle; the env
  checks it analytically (distance from the base centre to the segment) and draws it into the
  local map; `rasterize_leaf` draws it into a grid (pictures, generator checks).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from .spec import Door, MapEpisode

GRID_RES = 0.05  # m per cell of the global grid
BASE_RADIUS = 0.3  # m, Fetch's base footprint disc (its base is ~0.56 m across)


def grid_shape(canvas: tuple[float, float], res: float = GRID_RES) -> tuple[int, int]:
    return int(round(canvas[1] / res)), int(round(canvas[0] / res))


def _centres(shape, res):
    ys = (np.arange(shape[0]) + 0.5) * res
    xs = (np.arange(shape[1]) + 0.5) * res
    return xs, ys


def static_grid(ep: MapEpisode, res: float = GRID_RES, skip: tuple[str, ...] = ()) -> np.ndarray:
    shape = grid_shape(ep.canvas, res)
    xs, ys = _centres(shape, res)
    occ = np.ones(shape, dtype=bool)
    for room in ep.rooms:
        ix = (xs >= room.lo[0]) & (xs <= room.hi[0])
        iy = (ys >= room.lo[1]) & (ys <= room.hi[1])
        occ[np.ix_(iy, ix)] = False
    if ep.door is not None:  # the doorway itself is free; its leaf is drawn separately
        (x0, y0), (x1, y1) = leaf_segment(ep.door, 0.0)
        t = ep.door.thickness / 2 + 0.06
        lo_x, hi_x = min(x0, x1) - t, max(x0, x1) + t
        lo_y, hi_y = min(y0, y1) - t, max(y0, y1) + t
        ix = (xs >= lo_x) & (xs <= hi_x)
        iy = (ys >= lo_y) & (ys <= hi_y)
        occ[np.ix_(iy, ix)] = False
    for b in ep.boxes:
        if b.name in skip:
            continue
        ix = np.abs(xs - b.center[0]) <= b.half_size[0]
        iy = np.abs(ys - b.center[1]) <= b.half_size[1]
        occ[np.ix_(iy, ix)] = True
    return occ


def clearance(occ: np.ndarray, res: float = GRID_RES) -> np.ndarray:
    """Distance (m) from each cell centre to the nearest occupied cell centre (0 on occupied cells)."""
    if occ.all():
        return np.zeros(occ.shape, dtype=np.float32)
    return (ndimage.distance_transform_edt(~occ) * res).astype(np.float32)


def leaf_direction(door: Door, angle: float) -> np.ndarray:
    yaw = door.closed_yaw + door.sign * angle
    return np.array([math.cos(yaw), math.sin(yaw)])


def pull_normal(door: Door, angle: float) -> np.ndarray:
    """Unit normal of the leaf's pull side (the side the robot grasps from) at `angle`."""
    d = leaf_direction(door, angle)
    return np.array([-d[1], d[0]]) * door.sign


def leaf_segment(door: Door, angle: float) -> tuple[tuple[float, float], tuple[float, float]]:
    h = np.asarray(door.hinge)
    end = h + door.width * leaf_direction(door, angle)
    return (float(h[0]), float(h[1])), (float(end[0]), float(end[1]))


def handle_point(door: Door, angle: float) -> np.ndarray:
    """Where the gripper holds the handle (x, y) at leaf `angle`."""
    return (np.asarray(door.hinge) + door.handle_offset * leaf_direction(door, angle)
            + door.grasp_offset * pull_normal(door, angle))


def rasterize_leaf(occ: np.ndarray, door: Door, angle: float, res: float = GRID_RES) -> np.ndarray:
    """A copy of `occ` with the leaf at `angle` drawn in (cells within half the thickness of its centre line)."""
    out = occ.copy()
    xs, ys = _centres(occ.shape, res)
    (x0, y0), (x1, y1) = leaf_segment(door, angle)
    gx, gy = np.meshgrid(xs, ys)
    dist = point_segment_distance(gx, gy, x0, y0, x1, y1)
    out |= dist <= max(door.thickness / 2, res * 0.75)
    return out


def point_segment_distance(px, py, x0, y0, x1, y1):
    dx, dy = x1 - x0, y1 - y0
    t = np.clip(((px - x0) * dx + (py - y0) * dy) / max(dx * dx + dy * dy, 1e-12), 0.0, 1.0)
    return np.hypot(px - (x0 + t * dx), py - (y0 + t * dy))


def box_arrays(ep: MapEpisode) -> np.ndarray:
    """(K, 5) float32: cx, cy, hx, hy, top of every box (for the arm's collision check)."""
    return np.array([[b.center[0], b.center[1], b.half_size[0], b.half_size[1], b.height] for b in ep.boxes],
                    dtype=np.float32).reshape(-1, 5)
