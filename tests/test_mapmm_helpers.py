"""Hand-made map-based episodes for the tests (not a test module itself: no test functions)."""

from __future__ import annotations

import math

from hpd_rearrange.mapmm.generator import _pose, _room_walls
from hpd_rearrange.mapmm.spec import CANVAS, Box, GoalPose, MapEpisode, Room


def one_room(boxes=(), start=(3.0, 4.0, 0.0), goals=None, eid="hand-0") -> MapEpisode:
    room = Room("room", (1.0, 1.0), (7.0, 7.0))
    walls = _room_walls(room)
    goals = goals or (GoalPose("pick", _pose((6.0, 4.0, 0.85), 0.0)),)
    return MapEpisode(eid, "task1", 0, 0, CANVAS, (room,), tuple(walls) + tuple(boxes), None, start, tuple(goals))


def obstacle(name, cx, cy, hx=0.2, hy=0.2, h=0.5) -> Box:
    return Box(name, "obstacle", (cx, cy), (hx, hy), h)


def far_goal(x, y, yaw=0.0) -> GoalPose:
    return GoalPose("pick", _pose((x, y, 0.9), yaw))


__all__ = ["one_room", "obstacle", "far_goal", "math"]
