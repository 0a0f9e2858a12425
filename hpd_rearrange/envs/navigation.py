"""Where the base can stand to work at a point, and geodesic distances to those places.

`standing_cells` are free grid cells (base disc clear of walls and closed furniture, plus any
extra obstacle such as an opened drawer) within `reach` of a target point. `GeodesicField` gives,
for every free cell, the shortest 8-connected path length to the nearest standing cell
(Dijkstra over the grid graph, multi-source), which the navigate skill's reward descends.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ..scenes.occupancy import OccupancyGrid

STANDING_REACH = 0.95  # metres: base centre → manipulated point, horizontal (Fetch's arm reach)


def cell_centers(grid: OccupancyGrid, cells: np.ndarray) -> np.ndarray:
    return np.stack([grid.origin[0] + (cells[:, 0] + 0.5) * grid.resolution,
                     grid.origin[1] + (cells[:, 1] + 0.5) * grid.resolution], axis=1)


def standing_cells(grid: OccupancyGrid, point, reach: float = STANDING_REACH, min_dist: float = 0.0) -> np.ndarray:
    """(K, 2) free cells whose centre is within [min_dist, reach] of `point` (x, y)."""
    x, y = float(point[0]), float(point[1])
    cells = grid.free_cells_in((x - reach, y - reach, x + reach, y + reach))
    if len(cells) == 0:
        return cells
    c = cell_centers(grid, cells)
    d = np.hypot(c[:, 0] - x, c[:, 1] - y)
    return cells[(d <= reach) & (d >= min_dist)]


def _grid_graph(grid: OccupancyGrid):
    """Sparse graph over free cells: 8-neighbour moves without cutting corners."""
    free = grid.free
    idx = -np.ones(free.shape, dtype=np.int64)
    cells = np.argwhere(free)
    idx[free] = np.arange(len(cells))
    rows, cols, w = [], [], []
    nx, ny = free.shape
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a = cells
        b = cells + np.array([di, dj])
        ok = (b[:, 0] >= 0) & (b[:, 0] < nx) & (b[:, 1] >= 0) & (b[:, 1] < ny)
        a, b = a[ok], b[ok]
        ok = free[b[:, 0], b[:, 1]]
        if di and dj:
            ok &= free[a[:, 0] + di, a[:, 1]] & free[a[:, 0], a[:, 1] + dj]
        a, b = a[ok], b[ok]
        rows.append(idx[a[:, 0], a[:, 1]])
        cols.append(idx[b[:, 0], b[:, 1]])
        w.append(np.full(len(a), math.hypot(di, dj) * grid.resolution))
    rows, cols, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    n = len(cells)
    graph = coo_matrix((np.concatenate([w, w]), (np.concatenate([rows, cols]), np.concatenate([cols, rows]))), shape=(n, n))
    return graph.tocsr(), idx


WAYPOINT_HOPS = 16  # grid moves along the shortest path to the waypoint: 0.8-1.1 m at 0.05 m cells


class GeodesicField:
    """Geodesic distance (metres) from any free cell to the nearest of a set of goal cells, and
    the shortest path's next cells (`waypoint`)."""

    def __init__(self, grid: OccupancyGrid, goal_cells: np.ndarray, graph=None):
        self.grid = grid
        graph, idx = graph if graph is not None else _grid_graph(grid)
        sources = idx[goal_cells[:, 0], goal_cells[:, 1]] if len(goal_cells) else np.zeros(0, dtype=np.int64)
        sources = sources[sources >= 0]
        self._idx = idx
        self._graph = graph
        self._jumps: list[np.ndarray] | None = None
        if len(sources) == 0:
            self._dist = np.full(graph.shape[0], np.inf)
        else:
            self._dist = dijkstra(graph, directed=False, indices=sources, min_only=True)

    def _node(self, x: float, y: float) -> tuple[int, float]:
        """(graph node of (x, y), metres to it): the cell under (x, y), or, when that is not free
        (the base pressed against furniture), the free cell within 0.5 m nearest the goal."""
        i, j = self.grid.cell(x, y)
        i = min(max(i, 0), self.grid.shape[0] - 1)
        j = min(max(j, 0), self.grid.shape[1] - 1)
        k = self._idx[i, j]
        if k >= 0:
            return int(k), 0.0
        cells = self.grid.free_cells_in((x - 0.5, y - 0.5, x + 0.5, y + 0.5))
        if len(cells) == 0:
            return -1, float("inf")
        c = cell_centers(self.grid, cells)
        gap = np.hypot(c[:, 0] - x, c[:, 1] - y)
        nodes = self._idx[cells[:, 0], cells[:, 1]]
        best = int(np.argmin(self._dist[nodes] + gap))
        return int(nodes[best]), float(gap[best])

    def distance(self, x: float, y: float) -> float:
        """Geodesic distance from (x, y); off free space it is the nearest free cell's plus the gap."""
        k, gap = self._node(x, y)
        return float("inf") if k < 0 else float(self._dist[k]) + gap

    def _successors(self) -> np.ndarray:
        """Each node's next node on a shortest path (itself at a goal or where no path exists)."""
        g = self._graph
        n = g.shape[0]
        rows = np.repeat(np.arange(n), np.diff(g.indptr))
        via = self._dist[g.indices] + g.data
        order = np.lexsort((via, rows))
        first = order[np.r_[True, rows[order][1:] != rows[order][:-1]]] if len(order) else order
        succ = np.arange(n)
        # On a shortest path the best neighbour's distance plus the move equals the node's own.
        move = (self._dist[rows[first]] > 0) & np.isfinite(via[first])
        succ[rows[first][move]] = g.indices[first][move]
        return succ

    def waypoint(self, x: float, y: float, hops: int = WAYPOINT_HOPS) -> tuple[float, float, float]:
        """(x, y, geodesic distance from (x, y)) of the cell `hops` grid moves along the shortest
        path toward the goal cells (a goal cell when it is closer); (x, y, inf) without a path."""
        k, gap = self._node(x, y)
        if k < 0 or not np.isfinite(self._dist[k]):
            return x, y, float("inf")
        dist = float(self._dist[k]) + gap
        if self._jumps is None:  # successor^1, ^2, ^4, ... by repeated squaring
            jumps = [self._successors()]
            while (1 << len(jumps)) <= WAYPOINT_HOPS:
                jumps.append(jumps[-1][jumps[-1]])
            self._jumps = jumps
            free = np.argwhere(self._idx >= 0)
            self._cells = free[np.argsort(self._idx[free[:, 0], free[:, 1]])]  # node → (i, j)
        for bit, jump in enumerate(self._jumps):
            if hops >> bit & 1:
                k = int(jump[k])
        wx, wy = self.grid.center(*(int(v) for v in self._cells[k]))
        return float(wx), float(wy), dist


def grid_graph(grid: OccupancyGrid):
    return _grid_graph(grid)
