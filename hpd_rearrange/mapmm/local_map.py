"""The robot-centric, yaw-aligned local occupancy map the policy sees: 30 × 30 cells at 0.1 m
(the paper's size and resolution; N²M² feeds a 30 × 30 / 0.1 m map too).

Layout of `(N, 1, 30, 30)`: row 0 is the far front (robot-frame x = +1.45 m), row 29 the back;
column 0 is the robot's left (y = +1.45 m), column 29 its right — "forward is up", as in a
top-down picture with the robot looking up. Cell `[i, j]` has its centre at
x = (14.5 − i)·0.1, y = (14.5 − j)·0.1 in the base frame. A cell's value is the occupied fraction
of its area (0 free … 1 occupied), estimated from 2 × 2 sub-samples of the 0.05 m global grid
(bilinear, `grid_sample`) with the door leaf drawn in analytically at its current angle; anything
outside the canvas is occupied.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

MAP_CELLS = 30
MAP_RES = 0.1
SUPERSAMPLE = 2


def local_offsets(cells: int = MAP_CELLS, res: float = MAP_RES, sub: int = SUPERSAMPLE) -> torch.Tensor:
    """Base-frame (x, y) of the sub-sample points, (cells·sub, cells·sub, 2), row-major as the map."""
    n = cells * sub
    k = (torch.arange(n, dtype=torch.float32) + 0.5) / sub  # in cell units from the map's top-left
    half = cells / 2
    x = (half - k) * res  # rows: front (+x) at the top
    y = (half - k) * res  # columns: left (+y) first
    gx, gy = torch.meshgrid(x, y, indexing="ij")
    return torch.stack([gx, gy], dim=-1)


class LocalMapper:
    def __init__(self, canvas: tuple[float, float], cells: int = MAP_CELLS, res: float = MAP_RES):
        self.canvas = canvas
        self.cells = cells
        self.offsets = local_offsets(cells, res)  # (S, S, 2)

    def sample_points(self, base: torch.Tensor) -> torch.Tensor:
        """World (x, y) of every sub-sample point, (N, S, S, 2)."""
        c, s = base[:, 2].cos()[:, None, None], base[:, 2].sin()[:, None, None]
        ox, oy = self.offsets[..., 0], self.offsets[..., 1]
        wx = base[:, 0, None, None] + c * ox - s * oy
        wy = base[:, 1, None, None] + s * ox + c * oy
        return torch.stack([wx, wy], dim=-1)

    def __call__(self, free: torch.Tensor, base: torch.Tensor, leaf: torch.Tensor | None = None,
                 leaf_half_width: torch.Tensor | None = None) -> torch.Tensor:
        """free: (N, 1, H, W) 1 = free; base: (N, 3); leaf: (N, 4) segment x0, y0, x1, y1 per row
        (rows without a door: a segment far outside). Returns (N, 1, cells, cells) occupancy."""
        pts = self.sample_points(base)
        grid = torch.stack([pts[..., 0] / self.canvas[0] * 2 - 1, pts[..., 1] / self.canvas[1] * 2 - 1], dim=-1)
        occ = 1.0 - F.grid_sample(free, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        if leaf is not None:
            x0, y0, x1, y1 = (leaf[:, k, None, None] for k in range(4))
            dx, dy = x1 - x0, y1 - y0
            px, py = pts[..., 0], pts[..., 1]
            t = (((px - x0) * dx + (py - y0) * dy) / (dx * dx + dy * dy).clamp_min(1e-12)).clamp(0, 1)
            d = torch.hypot(px - (x0 + t * dx), py - (y0 + t * dy))
            hw = leaf_half_width[:, None, None] if leaf_half_width is not None else 0.02
            occ = torch.maximum(occ, (d <= hw + 0.5 * MAP_RES / SUPERSAMPLE).float().unsqueeze(1))
        return F.avg_pool2d(occ, SUPERSAMPLE)
