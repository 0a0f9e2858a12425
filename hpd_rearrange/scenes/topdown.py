"""Top-down map of a scene (and optionally an episode) as a PNG, with matplotlib."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches as mpatches  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402

from .occupancy import OccupancyGrid  # noqa: E402
from .spec import SceneSpec, local_rect_aabb  # noqa: E402

KIND_COLORS = {
    "table": "#c8a46e",
    "side_table": "#8d6e4b",
    "counter": "#9e9e9e",
    "shelf": "#a0785a",
    "drawer_cabinet": "#6d8fb3",
    "fridge": "#5fb3b3",
}
ROOM_COLORS = {"kitchen": "#fff6e5", "living": "#eef6ea", "bedroom": "#eef0fa", "office": "#f7eef6", "dining": "#fbf3ea"}


def _rect_patch(rect, **kw):
    return mpatches.Rectangle((rect[0], rect[1]), rect[2] - rect[0], rect[3] - rect[1], **kw)


def draw_topdown(spec: SceneSpec, path: str, episode=None, show_free: bool = True, dpi: int = 110) -> None:
    """Write the map: rooms, walls, doorways, receptacles (front marked), free space, episode."""
    x0, y0, x1, y1 = spec.bounds
    fig, ax = plt.subplots(figsize=(max(4.0, (x1 - x0) * 0.9), max(3.0, (y1 - y0) * 0.9)))
    for room in spec.rooms:
        ax.add_patch(_rect_patch(room.rect, color=ROOM_COLORS.get(room.kind, "#f4f4f4"), zorder=0))
        rx = (room.rect[0] + room.rect[2]) / 2
        ax.text(rx, room.rect[3] - 0.3, f"{room.id} ({room.kind})", ha="center", va="top", fontsize=7, color="#555")
    if show_free:
        grid = OccupancyGrid(spec)
        ax.imshow(grid.free.T, origin="lower", extent=(grid.origin[0], grid.origin[0] + grid.shape[0] * grid.resolution,
                                                        grid.origin[1], grid.origin[1] + grid.shape[1] * grid.resolution),
                  cmap="Greens", alpha=0.12, zorder=1, interpolation="nearest")
    for w in spec.walls:
        r = (w.center[0] - w.half_size[0], w.center[1] - w.half_size[1], w.center[0] + w.half_size[0], w.center[1] + w.half_size[1])
        ax.add_patch(_rect_patch(r, color="#333333", zorder=3))
    for d in spec.doorways:
        ax.plot(*d.center, marker="o", ms=3, color="#d08000", zorder=4)
    for rec in spec.receptacles:
        fp = rec.footprint_aabb()
        ax.add_patch(_rect_patch(fp, facecolor=KIND_COLORS[rec.kind], edgecolor="black", lw=0.6, zorder=3))
        for acc in rec.access_rects():
            ax.add_patch(_rect_patch(acc, fill=False, edgecolor=KIND_COLORS[rec.kind], lw=0.5, ls=":", zorder=2))
        # Front marker: a short line on the +x face.
        fx0, fy0, fx1, fy1 = rec.footprint
        front = local_rect_aabb(rec.pose, (fx1 - 0.04, fy0, fx1, fy1))
        ax.add_patch(_rect_patch(front, color="black", zorder=4))
        cx, cy = (fp[0] + fp[2]) / 2, (fp[1] + fp[3]) / 2
        ax.text(cx, cy, rec.id, ha="center", va="center", fontsize=5.5, zorder=5)
    if episode is not None:
        _draw_episode(ax, episode)
    ax.set_xlim(x0 - 0.2, x1 + 0.2)
    ax.set_ylim(y0 - 0.2, y1 + 0.2)
    ax.set_aspect("equal")
    ax.set_title(f"{spec.scene_id}  hash {spec.content_hash()}" + (f"  episode {episode.episode_id} ({episode.difficulty})" if episode else ""),
                 fontsize=8)
    ax.tick_params(labelsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def _draw_episode(ax, ep) -> None:
    rx, ry, yaw = ep.robot_start
    ax.add_patch(mpatches.Circle((rx, ry), 0.28, facecolor="#3070d0", alpha=0.8, zorder=6))
    ax.arrow(rx, ry, 0.45 * math.cos(yaw), 0.45 * math.sin(yaw), width=0.03, color="white", zorder=7)
    for d in ep.distractors:
        ax.plot(d.pose[0], d.pose[1], marker="s", ms=4, color="#777", zorder=6)
    ox, oy = ep.target.pose[0], ep.target.pose[1]
    gx, gy = ep.goal.position[0], ep.goal.position[1]
    ax.plot(ox, oy, marker="*", ms=11, color="#e02020", zorder=8, label=f"object ({ep.target.kind})")
    ax.plot(gx, gy, marker="X", ms=9, color="#10a010", zorder=8, label="goal")
    ax.plot([ox, gx], [oy, gy], ls="--", lw=0.8, color="#e02020", zorder=5)
    ax.legend(loc="lower right", fontsize=6)
