"""Furniture designs: each kind's boxes, support surfaces and joints from a few sampled sizes.

Every design returns a `Receptacle` in its own local frame (+x = front, origin at floor level);
the layout generator only moves it (`dataclasses.replace(..., pose=...)`). All geometry is boxes:
exact collision and few triangles to render.

Reachability rule used by every design: support surfaces lie between `MIN_SURFACE_Z` and
`MAX_SURFACE_Z`, the heights at which Fetch's arm (torso at its fixed working height) reaches an
object standing in front of the receptacle.
"""

from __future__ import annotations

import numpy as np

from .spec import Box, Joint, Link, Receptacle, Surface

MIN_SURFACE_Z = 0.30
MAX_SURFACE_Z = 1.25
PANEL = 0.02  # board / panel thickness

WOOD = (0.55, 0.40, 0.26)
LIGHT_WOOD = (0.78, 0.64, 0.45)
WHITE = (0.92, 0.92, 0.90)
STEEL = (0.70, 0.72, 0.75)
DARK = (0.20, 0.20, 0.22)
STONE = (0.50, 0.50, 0.52)


def _r(x: float) -> float:
    """Round to 0.1 mm: stored numbers stay byte-stable across machines."""
    return round(float(x), 4)


def _box(name, x0, y0, z0, x1, y1, z1, color) -> Box:
    """A box from its corner coordinates (easier to read than centre + half size)."""
    return Box(
        name,
        (_r((x0 + x1) / 2), _r((y0 + y1) / 2), _r((z0 + z1) / 2)),
        (_r((x1 - x0) / 2), _r((y1 - y0) / 2), _r((z1 - z0) / 2)),
        color,
    )


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return _r(rng.uniform(lo, hi))


def _legs(x_half, y_half, z_top, leg, color) -> list[Box]:
    return [
        _box(f"leg{i}", sx * x_half - leg, sy * y_half - leg, 0.0, sx * x_half + leg, sy * y_half + leg, z_top, color)
        for i, (sx, sy) in enumerate([(1, 1), (1, -1), (-1, 1), (-1, -1)])
    ]


def table(rng: np.random.Generator) -> Receptacle:
    depth, length, height = _u(rng, 0.75, 0.95), _u(rng, 1.0, 1.6), _u(rng, 0.72, 0.78)
    dx, dy = depth / 2, length / 2
    top = _box("top", -dx, -dy, height - 0.04, dx, dy, height, LIGHT_WOOD)
    legs = _legs(dx - 0.06, dy - 0.06, height - 0.04, 0.025, WOOD)
    surf = Surface("top", (0.0, 0.0, height), (_r(dx - 0.05), _r(dy - 0.05)), 1.0)
    return Receptacle("", "table", "", (0.0, 0.0, 0.0), (-dx, -dy, dx, dy), (top, *legs), (surf,),
                      access="all", access_depth=0.9)


def side_table(rng: np.random.Generator) -> Receptacle:
    size, height = _u(rng, 0.45, 0.6), _u(rng, 0.5, 0.6)
    h = size / 2
    top = _box("top", -h, -h, height - 0.03, h, h, height, WOOD)
    shelf = _box("lower", -h + 0.03, -h + 0.03, 0.12, h - 0.03, h - 0.03, 0.14, WOOD)
    legs = _legs(h - 0.03, h - 0.03, height - 0.03, 0.02, DARK)
    surf = Surface("top", (0.0, 0.0, height), (_r(h - 0.04), _r(h - 0.04)), 1.0)
    return Receptacle("", "side_table", "", (0.0, 0.0, 0.0), (-h, -h, h, h), (top, shelf, *legs), (surf,),
                      access="front", access_depth=0.9)


def counter(rng: np.random.Generator) -> Receptacle:
    depth, length, height = _u(rng, 0.6, 0.66), _u(rng, 1.2, 2.2), _u(rng, 0.88, 0.92)
    dx, dy = depth / 2, length / 2
    body = _box("body", -dx, -dy, 0.0, dx - 0.02, dy, height - 0.04, WHITE)
    top = _box("top", -dx, -dy, height - 0.04, dx, dy, height, STONE)
    surf = Surface("top", (0.0, 0.0, height), (_r(dx - 0.05), _r(dy - 0.05)), 1.0)
    return Receptacle("", "counter", "", (0.0, 0.0, 0.0), (-dx, -dy, dx, dy), (body, top), (surf,),
                      access="front", access_depth=0.9)


def shelf(rng: np.random.Generator) -> Receptacle:
    depth, length = _u(rng, 0.36, 0.42), _u(rng, 0.8, 1.2)
    levels = int(rng.integers(3, 5))  # boards including the top
    height = _r(min(0.42 * levels, MAX_SURFACE_Z))
    dx, dy = depth / 2, length / 2
    parts = [
        _box("back", -dx, -dy, 0.0, -dx + PANEL, dy, height, WOOD),
        _box("side_l", -dx, dy - PANEL, 0.0, dx, dy, height, WOOD),
        _box("side_r", -dx, -dy, 0.0, dx, -dy + PANEL, height, WOOD),
    ]
    surfaces = []
    # Board k's top sits at z_k; the bottom board stands on a plinth.
    zs = [_r(height - (levels - 1 - k) * (height - 0.1) / (levels - 1)) for k in range(levels)]
    for k, z in enumerate(zs):
        parts.append(_box(f"board{k}", -dx + PANEL, -dy + PANEL, z - PANEL, dx, dy - PANEL, z, LIGHT_WOOD))
        if MIN_SURFACE_Z <= z <= MAX_SURFACE_Z:
            clearance = 1.0 if k == levels - 1 else _r(zs[k + 1] - PANEL - z)
            surfaces.append(Surface(f"board{k}", (_r(PANEL / 2), 0.0, z),
                                    (_r(dx - PANEL / 2 - 0.03), _r(dy - PANEL - 0.03)), clearance))
    return Receptacle("", "shelf", "", (0.0, 0.0, 0.0), (-dx, -dy, dx, dy), tuple(parts), tuple(surfaces),
                      access="front", access_depth=0.9)


HANDLE_OUT = 0.045  # how far a handle stands proud of its front panel


def _handle(name, x_front, y, z, along: str, half_len: float) -> list[Box]:
    """A bar handle `HANDLE_OUT` in front of a panel at x_front, on two standoffs."""
    bar_x0, bar_x1 = x_front + HANDLE_OUT - 0.015, x_front + HANDLE_OUT
    if along == "y":
        bar = _box(name, bar_x0, y - half_len, z - 0.008, bar_x1, y + half_len, z + 0.008, STEEL)
        offs = [(y - half_len + 0.01, z), (y + half_len - 0.01, z)]
    else:
        bar = _box(name, bar_x0, y - 0.008, z - half_len, bar_x1, y + 0.008, z + half_len, STEEL)
        offs = [(y, z - half_len + 0.01), (y, z + half_len - 0.01)]
    stand = [_box(f"{name}_standoff{i}", x_front, oy - 0.006, oz - 0.006, bar_x0, oy + 0.006, oz + 0.006, STEEL)
             for i, (oy, oz) in enumerate(offs)]
    return [bar, *stand]


def drawer_cabinet(rng: np.random.Generator) -> Receptacle:
    depth, width, height = _u(rng, 0.46, 0.55), _u(rng, 0.6, 0.9), _u(rng, 0.72, 0.86)
    n_drawers = int(rng.integers(2, 4))
    dx, dy = depth / 2, width / 2
    plinth, top_t, gap = 0.06, 0.03, 0.004
    carcass = [
        _box("plinth", -dx, -dy, 0.0, dx - 0.02, dy, plinth, DARK),
        _box("top", -dx, -dy, height - top_t, dx, dy, height, WOOD),
        _box("back", -dx, -dy, plinth, -dx + PANEL, dy, height - top_t, WOOD),
        _box("side_l", -dx, dy - PANEL, plinth, dx, dy, height - top_t, WOOD),
        _box("side_r", -dx, -dy, plinth, dx, -dy + PANEL, height - top_t, WOOD),
    ]
    # Openings stacked from the plinth to the top, separated by divider boards.
    opening = (height - top_t - plinth - (n_drawers - 1) * PANEL) / n_drawers
    links, surfaces = [], []
    travel = _r(0.8 * (depth - 0.06))
    for k in range(n_drawers):
        z0 = plinth + k * (opening + PANEL)
        z1 = z0 + opening
        if k < n_drawers - 1:
            carcass.append(_box(f"divider{k}", -dx + PANEL, -dy + PANEL, z1, dx, dy - PANEL, z1 + PANEL, WOOD))
        name = f"drawer{k}"
        iy = dy - PANEL - gap  # half width of the drawer box
        bz0, wall_top = z0 + gap, z0 + gap + 0.65 * opening
        x_back = -dx + PANEL + 0.01
        x_front_in = dx - PANEL  # inner face of the front panel
        parts = [
            _box(f"{name}_front", x_front_in, -iy, z0 + gap, dx, iy, z1 - gap, LIGHT_WOOD),
            _box(f"{name}_bottom", x_back, -iy, bz0, x_front_in, iy, bz0 + 0.012, LIGHT_WOOD),
            _box(f"{name}_back", x_back, -iy, bz0, x_back + 0.012, iy, wall_top, LIGHT_WOOD),
            _box(f"{name}_side_l", x_back, iy - 0.012, bz0, x_front_in, iy, wall_top, LIGHT_WOOD),
            _box(f"{name}_side_r", x_back, -iy, bz0, x_front_in, -iy + 0.012, wall_top, LIGHT_WOOD),
        ]
        zc = _r((z0 + z1) / 2)
        handle_parts = _handle(f"{name}_handle", dx, 0.0, zc, "y", min(0.08, iy - 0.05))
        parts += handle_parts
        joint = Joint("prismatic", (_r(dx), 0.0, zc), (1.0, 0.0, 0.0), (0.0, travel), damping=8.0, friction=1.0)
        links.append(Link(name, joint, tuple(parts), handle_parts[0]))
        floor_z = _r(bz0 + 0.012)
        if MIN_SURFACE_Z - 0.1 <= floor_z <= MAX_SURFACE_Z:
            surfaces.append(Surface(
                f"{name}_inside", (_r((x_back + 0.012 + x_front_in) / 2), 0.0, floor_z),
                (_r((x_front_in - x_back - 0.012) / 2 - 0.02), _r(iy - 0.012 - 0.02)),
                clearance=_r(z1 + gap - floor_z - 0.01), enclosed=True, link=name,
            ))
    surfaces.append(Surface("top", (0.0, 0.0, _r(height)), (_r(dx - 0.05), _r(dy - 0.05)), 1.0))
    footprint = (-dx, -dy, _r(dx + HANDLE_OUT), dy)
    return Receptacle("", "drawer_cabinet", "", (0.0, 0.0, 0.0), footprint, tuple(carcass), tuple(surfaces),
                      tuple(links), access="front", access_depth=_r(travel + 0.85))


def fridge(rng: np.random.Generator) -> Receptacle:
    depth, width, height = _u(rng, 0.64, 0.72), _u(rng, 0.64, 0.78), _u(rng, 1.6, 1.8)
    dx, dy = depth / 2, width / 2
    wall, door_t = 0.04, 0.05
    body = [
        _box("plinth", -dx, -dy, 0.0, dx, dy, 0.05, DARK),
        _box("bottom", -dx, -dy, 0.05, dx, dy, 0.05 + wall, WHITE),
        _box("top", -dx, -dy, height - wall, dx, dy, height, WHITE),
        _box("back", -dx, -dy, 0.05, -dx + wall, dy, height, WHITE),
        _box("side_l", -dx, dy - wall, 0.05, dx, dy, height, WHITE),
        _box("side_r", -dx, -dy, 0.05, dx, -dy + wall, height, WHITE),
    ]
    inner_x0, inner_x1 = -dx + wall, dx
    shelf_zs = [_r(z) for z in (0.5, 0.85, 1.2) if z < height - 0.25]
    surfaces = []
    for k, z in enumerate(shelf_zs):
        body.append(_box(f"shelf{k}", inner_x0, -dy + wall, z - PANEL, inner_x1 - 0.03, dy - wall, z, (0.85, 0.9, 0.95)))
        top_limit = shelf_zs[k + 1] - PANEL if k + 1 < len(shelf_zs) else height - wall
        surfaces.append(Surface(
            f"shelf{k}", (_r((inner_x0 + inner_x1 - 0.03) / 2), 0.0, z),
            (_r((inner_x1 - 0.03 - inner_x0) / 2 - 0.03), _r(dy - wall - 0.03)),
            clearance=_r(top_limit - z - 0.01), enclosed=True,
        ))
    # The door hinges on one side and swings outward (+x); its handle is near the free edge.
    hinge_side = 1.0 if rng.random() < 0.5 else -1.0  # +1: hinge on +y edge
    hinge = (_r(dx + door_t / 2), _r(hinge_side * dy), 0.0)
    axis = (0.0, 0.0, hinge_side)  # rotation that moves the free edge toward +x
    door = [_box("door", dx, -dy, 0.05, dx + door_t, dy, height, WHITE)]
    handle_parts = _handle("door_handle", dx + door_t, _r(-hinge_side * (dy - 0.07)), _r(min(1.05, height - 0.3)), "z", 0.15)
    door += handle_parts
    link = Link("door", Joint("revolute", hinge, axis, (0.0, 2.0), damping=1.5, friction=0.3), tuple(door), handle_parts[0])
    footprint = (-dx, -dy, _r(dx + door_t + HANDLE_OUT), dy)
    return Receptacle("", "fridge", "", (0.0, 0.0, 0.0), footprint, tuple(body), tuple(surfaces), (link,),
                      access="front", access_depth=_r(width + 0.35))


DESIGNS = {
    "table": table,
    "side_table": side_table,
    "counter": counter,
    "shelf": shelf,
    "drawer_cabinet": drawer_cabinet,
    "fridge": fridge,
}
