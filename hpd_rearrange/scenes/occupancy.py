"""2-D occupancy grid of a SceneSpec for the robot base: free space, connectivity, shortest paths.

A cell is *free* when a disc of radius `robot_radius` centred on it touches no wall and no
closed receptacle footprint. Free space is computed once with a Euclidean distance transform;
connectivity uses 4-connected components, which are exactly the sets that `path` (8-connected
moves without cutting corners) can join.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from scipy import ndimage

from .spec import SceneSpec

FETCH_BASE_RADIUS = 0.30  # metres: Fetch's base footprint (0.56 m wide) plus a small margin
GRID_RESOLUTION = 0.05


class OccupancyGrid:
    def __init__(self, spec: SceneSpec, robot_radius: float = FETCH_BASE_RADIUS,
                 resolution: float = GRID_RESOLUTION, extra_obstacles=(), footprints: dict | None = None):
        """`footprints` replaces receptacles' closed footprints (id → world rect), e.g. the body
        alone of a container whose drawer or door is open and given as an extra obstacle."""
        self.resolution = resolution
        self.robot_radius = robot_radius
        x0, y0, x1, y1 = spec.bounds
        self.origin = (x0, y0)
        self.shape = (int(math.ceil((x1 - x0) / resolution)), int(math.ceil((y1 - y0) / resolution)))
        occ = np.zeros(self.shape, dtype=bool)
        rects = [_box_rect(w) for w in spec.walls]
        rects += [(footprints or {}).get(r.id) or r.footprint_aabb() for r in spec.receptacles]
        rects += list(extra_obstacles)
        for rect in rects:
            self._fill(occ, rect)
        self.occupied = occ
        # Distance (metres) from each cell centre to the nearest occupied cell's boundary.
        dist = ndimage.distance_transform_edt(~occ) * resolution - resolution / 2
        self.clearance = dist
        self.free = dist > robot_radius
        # 4-connected labels: exactly the cells `path` (8 moves, no corner cutting) can join.
        self.labels, _ = ndimage.label(self.free)

    # -- coordinates -------------------------------------------------------------------------
    def cell(self, x: float, y: float) -> tuple[int, int]:
        i = int((x - self.origin[0]) / self.resolution)
        j = int((y - self.origin[1]) / self.resolution)
        return i, j

    def center(self, i: int, j: int) -> tuple[float, float]:
        return (self.origin[0] + (i + 0.5) * self.resolution, self.origin[1] + (j + 0.5) * self.resolution)

    def in_bounds(self, i: int, j: int) -> bool:
        return 0 <= i < self.shape[0] and 0 <= j < self.shape[1]

    def _fill(self, occ: np.ndarray, rect) -> None:
        i0, j0 = self.cell(rect[0], rect[1])
        i1, j1 = self.cell(rect[2] - 1e-9, rect[3] - 1e-9)
        occ[max(i0, 0):max(i1 + 1, 0), max(j0, 0):max(j1 + 1, 0)] = True

    # -- queries -----------------------------------------------------------------------------
    def is_free(self, x: float, y: float) -> bool:
        i, j = self.cell(x, y)
        return self.in_bounds(i, j) and bool(self.free[i, j])

    def component(self, x: float, y: float) -> int:
        """Connected-component label of the free cell at (x, y); 0 if not free."""
        i, j = self.cell(x, y)
        return int(self.labels[i, j]) if self.in_bounds(i, j) else 0

    def free_cells_in(self, rect) -> np.ndarray:
        """(K, 2) indices of free cells whose centres lie inside the world rect (x0, y0, x1, y1)."""
        i0, j0 = self.cell(rect[0], rect[1])
        i1, j1 = self.cell(rect[2], rect[3])
        i0, j0 = max(i0, 0), max(j0, 0)
        i1, j1 = min(i1, self.shape[0] - 1), min(j1, self.shape[1] - 1)
        if i1 < i0 or j1 < j0:
            return np.zeros((0, 2), dtype=int)
        sub = self.free[i0:i1 + 1, j0:j1 + 1]
        idx = np.argwhere(sub)
        return idx + np.array([i0, j0])

    def path(self, start: tuple[float, float], goal: tuple[float, float]) -> list[tuple[float, float]] | None:
        """Shortest 8-connected path of free cells from start to goal (world points), or None."""
        s, g = self.cell(*start), self.cell(*goal)
        if not (self.in_bounds(*s) and self.in_bounds(*g) and self.free[s] and self.free[g]):
            return None
        if self.labels[s] != self.labels[g]:
            return None
        moves = [(di, dj, math.hypot(di, dj)) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
        best = {s: 0.0}
        parent: dict[tuple[int, int], tuple[int, int]] = {}
        frontier = [(math.dist(s, g), 0.0, s)]
        while frontier:
            _, cost, cur = heapq.heappop(frontier)
            if cur == g:
                break
            if cost > best[cur]:
                continue
            for di, dj, step in moves:
                nxt = (cur[0] + di, cur[1] + dj)
                if not self.in_bounds(*nxt) or not self.free[nxt]:
                    continue
                # No corner cutting: a diagonal move needs both side cells free.
                if di and dj and not (self.free[cur[0] + di, cur[1]] and self.free[cur[0], cur[1] + dj]):
                    continue
                c = cost + step
                if c < best.get(nxt, math.inf):
                    best[nxt] = c
                    parent[nxt] = cur
                    heapq.heappush(frontier, (c + math.dist(nxt, g), c, nxt))
        if g not in best:
            return None
        cells = [g]
        while cells[-1] != s:
            cells.append(parent[cells[-1]])
        return [self.center(*c) for c in reversed(cells)]

    def path_length(self, start, goal) -> float | None:
        p = self.path(start, goal)
        if p is None:
            return None
        return float(sum(math.dist(a, b) for a, b in zip(p[:-1], p[1:], strict=True)))


def _box_rect(b) -> tuple[float, float, float, float]:
    return (b.center[0] - b.half_size[0], b.center[1] - b.half_size[1],
            b.center[0] + b.half_size[0], b.center[1] + b.half_size[1])
