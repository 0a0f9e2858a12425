"""Pictures of the map-based system: a top-down PNG of an episode (occupancy, boxes, door, robot
start, gripper goals and via poses, and — from a rollout — the base path, the gripper path and the
steps with IK failures and base collisions), the 30 × 30 local map the policy sees, and an mp4 of
a rollout (a top-down animation with the local map beside it)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

from ..io_utils import atomic_write_bytes  # noqa: E402
from .generator import ee_path_points, placement  # noqa: E402
from .occupancy import BASE_RADIUS, leaf_segment, static_grid  # noqa: E402
from .spec import MapEpisode  # noqa: E402

KIND_COLORS = {"wall": "#444444", "desk": "#b07d48", "obstacle": "#c0392b"}
GOAL_COLORS = {"pick": "#1f77b4", "door_grasp": "#9467bd", "door_open": "#8c564b", "place": "#2ca02c"}


@dataclass
class Trace:
    """What a rollout leaves for the picture: per step base pose, achieved gripper (x, y),
    door angle, and the failure flags."""

    base: list = field(default_factory=list)
    grip: list = field(default_factory=list)
    door_angle: list = field(default_factory=list)
    ik_failure: list = field(default_factory=list)
    base_collision: list = field(default_factory=list)
    local_maps: list = field(default_factory=list)
    success: bool = False


def _yaw(pose) -> float:
    w, x, y, z = pose[3:7]
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def draw_episode(ax, ep: MapEpisode, trace: Trace | None = None, door_angle: float | None = None, upto: int | None = None):
    occ = static_grid(ep)
    ax.imshow(occ, origin="lower", extent=(0, ep.canvas[0], 0, ep.canvas[1]), cmap="Greys", vmin=0, vmax=3,
              interpolation="nearest")
    for b in ep.boxes:
        ax.add_patch(Rectangle((b.center[0] - b.half_size[0], b.center[1] - b.half_size[1]), 2 * b.half_size[0],
                               2 * b.half_size[1], color=KIND_COLORS[b.kind], alpha=0.85, lw=0))
    if ep.door is not None:
        angles = [0.0, ep.door.open_angle] if door_angle is None else [door_angle]
        for k, a in enumerate(angles):
            (x0, y0), (x1, y1) = leaf_segment(ep.door, a)
            ax.plot([x0, x1], [y0, y1], color="#e67e22", lw=3, alpha=1.0 if k == len(angles) - 1 else 0.35,
                    solid_capstyle="butt")
    # gripper path (planned) and goals
    for _, pts in ee_path_points(ep):
        ax.plot(pts[:, 0], pts[:, 1], color="#17becf", lw=0.8, ls=":", alpha=0.9)
    for g in ep.goals:
        for v in g.via:
            ax.plot(v[0], v[1], ".", color=GOAL_COLORS[g.name], ms=3)
        x, y, yaw = g.pose[0], g.pose[1], _yaw(g.pose)
        ax.plot(x, y, "*", color=GOAL_COLORS[g.name], ms=12, mec="k", mew=0.5, label=g.name)
        ax.arrow(x, y, 0.25 * math.cos(yaw), 0.25 * math.sin(yaw), color=GOAL_COLORS[g.name], width=0.015)
        if g.name in ("pick", "place"):
            px, py, _ = placement(g)
            ax.add_patch(Circle((px, py), BASE_RADIUS, fill=False, ls="--", ec=GOAL_COLORS[g.name], lw=0.8))
    sx, sy, syaw = ep.robot_start
    ax.add_patch(Circle((sx, sy), BASE_RADIUS, fill=False, ec="k", lw=1.2))
    ax.arrow(sx, sy, 0.4 * math.cos(syaw), 0.4 * math.sin(syaw), color="k", width=0.02)
    if trace is not None and trace.base:
        n = len(trace.base) if upto is None else upto
        b = np.asarray(trace.base[:n])
        gp = np.asarray(trace.grip[:n])
        ax.plot(b[:, 0], b[:, 1], color="#ff7f0e", lw=1.5, label="base path")
        ax.plot(gp[:, 0], gp[:, 1], color="#2ca02c", lw=0.8, alpha=0.8, label="gripper path")
        ik = np.asarray(trace.ik_failure[:n], dtype=bool)
        col = np.asarray(trace.base_collision[:n], dtype=bool)
        if ik.any():
            ax.plot(gp[ik, 0], gp[ik, 1], "x", color="m", ms=6, mew=1.5, label=f"IK failure ({int(ik.sum())})")
        if col.any():
            ax.plot(b[col, 0], b[col, 1], "o", mfc="none", mec="r", ms=7, label=f"base collision ({int(col.sum())})")
        x, y, yaw = b[-1]
        ax.add_patch(Circle((x, y), BASE_RADIUS, fill=False, ec="#ff7f0e", lw=1.5))
        ax.arrow(x, y, 0.4 * math.cos(yaw), 0.4 * math.sin(yaw), color="#ff7f0e", width=0.02)
    lo = np.min([r.lo for r in ep.rooms], axis=0) - 0.4
    hi = np.max([r.hi for r in ep.rooms], axis=0) + 0.4
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def draw_local_map(ax, local_map: np.ndarray, title: str = "local map (30×30, 0.1 m)"):
    m = np.asarray(local_map).reshape(local_map.shape[-2:])
    ax.imshow(m, cmap="Greys", vmin=0, vmax=1, interpolation="nearest")
    c = (m.shape[0] - 1) / 2
    ax.add_patch(Circle((c, c), BASE_RADIUS / 0.1, fill=False, ec="#ff7f0e", lw=1.2))
    ax.arrow(c, c, 0, -4, color="#ff7f0e", width=0.3)
    ax.set_title(title, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])


def _png(fig) -> bytes:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def episode_png(ep: MapEpisode, path: Path | str, trace: Trace | None = None, title: str | None = None) -> None:
    fig, ax = plt.subplots(figsize=(9, 5.5) if ep.door else (7, 6))
    draw_episode(ax, ep, trace, door_angle=trace.door_angle[-1] if trace and trace.door_angle else None)
    ax.legend(loc="upper right", fontsize=7, framealpha=0.85)
    status = ""
    if trace is not None and trace.base:
        status = (f" — {'completed' if trace.success else 'not completed'}, {sum(trace.ik_failure)} IK failures, "
                  f"{sum(trace.base_collision)} base collisions, {len(trace.base)} steps")
    ax.set_title(title or f"{ep.episode_id}{status}", fontsize=9)
    atomic_write_bytes(path, _png(fig))


def local_map_png(local_map: np.ndarray, path: Path | str, title: str | None = None) -> None:
    fig, ax = plt.subplots(figsize=(3.4, 3.6))
    draw_local_map(ax, local_map, title or "local map (30×30, 0.1 m)")
    atomic_write_bytes(path, _png(fig))


def rollout_mp4(ep: MapEpisode, trace: Trace, path: Path | str, every: int = 5, fps: int = 20) -> int:
    """Write a top-down animation (one frame per `every` steps) with the local map beside it; returns frames."""
    import imageio.v2 as imageio

    frames = []
    n = len(trace.base)
    for k in list(range(1, n + 1, every)) + ([n] if (n - 1) % every else []):
        fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 4.6), gridspec_kw={"width_ratios": [2.6, 1]})
        draw_episode(ax, ep, trace, door_angle=trace.door_angle[k - 1] if trace.door_angle else None, upto=k)
        ax.set_title(f"{ep.episode_id} step {k}/{n}: IK failures {sum(trace.ik_failure[:k])}, "
                     f"base collisions {sum(trace.base_collision[:k])}", fontsize=8)
        if trace.local_maps:
            draw_local_map(ax2, trace.local_maps[k - 1])
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3]
        h, w = img.shape[0] // 16 * 16, img.shape[1] // 16 * 16
        frames.append(img[:h, :w].copy())
        plt.close(fig)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.mp4")
    imageio.mimwrite(tmp, frames, fps=fps, codec="libx264", quality=7, macro_block_size=16)
    tmp.replace(path)
    return len(frames)
