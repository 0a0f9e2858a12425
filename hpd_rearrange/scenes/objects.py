"""The household object catalogue: YCB-like kinds built from a few primitives each.

Sizes and masses follow the YCB object set where a YCB counterpart exists (rounded); the shapes
are primitives so that collision is exact and rendering is cheap. Every kind can be closed on
by Fetch's parallel gripper (opening 0.10 m): `grasp_width` is the narrowest span the fingers
close across and stays below `FETCH_GRIPPER_OPENING` with a margin.

Object frame: origin at the centre of the object's axis-aligned bounding box when upright;
cylinders run along local z. A resting upright object has its origin `half_height` above the
support plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

FETCH_GRIPPER_OPENING = 0.10  # metres, two fingers × 0.05 m travel
GRASP_MARGIN = 0.01


@dataclass(frozen=True)
class Primitive:
    shape: str  # "box" | "cylinder" | "sphere"
    center: tuple[float, float, float]
    size: tuple[float, float, float]  # box: half sizes; cylinder: (radius, radius, half_length); sphere: (r, r, r)
    yaw: float = 0.0  # rotation about local z
    tilt: float = 0.0  # rotation about the post-yaw y axis; > 0 leans the part's +z toward +x (bowl walls)


@dataclass(frozen=True)
class ObjectKind:
    name: str
    parts: tuple[Primitive, ...]
    mass: float  # kg
    color: tuple[float, float, float]
    grasp_width: float  # narrowest span across which the gripper closes, metres

    @property
    def half_extents(self) -> tuple[float, float, float]:
        """Half extents of the axis-aligned bounding box of all parts (upright)."""
        lo = [math.inf] * 3
        hi = [-math.inf] * 3
        for p in self.parts:
            h = _primitive_half_extents(p)
            for k in range(3):
                lo[k] = min(lo[k], p.center[k] - h[k])
                hi[k] = max(hi[k], p.center[k] + h[k])
        return tuple((hi[k] - lo[k]) / 2 for k in range(3))

    @property
    def half_height(self) -> float:
        return self.half_extents[2]

    @property
    def footprint_radius(self) -> float:
        """Radius of a disc that covers the object's footprint in any yaw."""
        hx, hy, _ = self.half_extents
        return math.hypot(hx, hy)


def _primitive_half_extents(p: Primitive) -> tuple[float, float, float]:
    if p.shape == "box":
        hx, hy, hz = p.size
    elif p.shape == "cylinder":
        hx = hy = p.size[0]
        hz = p.size[2]
    elif p.shape == "sphere":
        hx = hy = hz = p.size[0]
    else:
        raise ValueError(f"unknown primitive shape {p.shape!r}")
    if p.tilt:
        c, s = abs(math.cos(p.tilt)), abs(math.sin(p.tilt))
        hx, hz = c * hx + s * hz, s * hx + c * hz
    if p.yaw:
        c, s = abs(math.cos(p.yaw)), abs(math.sin(p.yaw))
        hx, hy = c * hx + s * hy, s * hx + c * hy
    return hx, hy, hz


def _box(hx, hy, hz, z=0.0) -> Primitive:
    return Primitive("box", (0.0, 0.0, z), (hx, hy, hz))


def _cyl(r, hl, z=0.0) -> Primitive:
    return Primitive("cylinder", (0.0, 0.0, z), (r, r, hl))


def _sphere(r) -> Primitive:
    return Primitive("sphere", (0.0, 0.0, 0.0), (r, r, r))


def _bowl(r_out: float, height: float, wall: float, segments: int = 8) -> tuple[Primitive, ...]:
    """A bowl: a base disc and a ring of outward-tilted wall slabs (open top, cheap collision)."""
    base_r = 0.55 * r_out
    parts = [_cyl(base_r, wall / 2, z=-height / 2 + wall / 2)]
    tilt = math.atan2(r_out - base_r, height)  # wall leans out by this angle from vertical
    slab_half_len = 0.5 * math.hypot(height, r_out - base_r)
    mid_r = 0.5 * (r_out + base_r) - wall / 2
    seg_half_w = mid_r * math.tan(math.pi / segments) + wall / 2
    for k in range(segments):
        yaw = 2 * math.pi * k / segments
        parts.append(Primitive(
            "box",
            (round(mid_r * math.cos(yaw), 5), round(mid_r * math.sin(yaw), 5), 0.0),
            (wall / 2, seg_half_w, slab_half_len),
            yaw=yaw, tilt=tilt,
        ))
    return tuple(parts)


def _mug(r: float, height: float) -> tuple[Primitive, ...]:
    # Solid body (a lidded mug, as far as physics is concerned) plus a handle on +y.
    return (_cyl(r, height / 2), Primitive("box", (0.0, r + 0.012, 0.0), (0.006, 0.012, height * 0.3)))


def _bottle(body_hx, body_hy, body_h, neck_r, neck_h) -> tuple[Primitive, ...]:
    total = body_h + neck_h
    return (
        _box(body_hx, body_hy, body_h / 2, z=-total / 2 + body_h / 2),
        _cyl(neck_r, neck_h / 2, z=total / 2 - neck_h / 2),
    )


OBJECT_KINDS: dict[str, ObjectKind] = {k.name: k for k in (
    ObjectKind("cracker_box", (_box(0.03, 0.079, 0.105),), 0.411, (0.85, 0.2, 0.15), 0.060),
    ObjectKind("sugar_box", (_box(0.019, 0.0445, 0.0875),), 0.514, (0.95, 0.9, 0.6), 0.038),
    ObjectKind("pudding_box", (_box(0.0175, 0.055, 0.0445),), 0.187, (0.55, 0.35, 0.2), 0.035),
    ObjectKind("gelatin_box", (_box(0.014, 0.0425, 0.0365),), 0.097, (0.9, 0.3, 0.35), 0.028),
    ObjectKind("potted_meat_can", (_box(0.025, 0.0485, 0.041),), 0.370, (0.2, 0.35, 0.75), 0.050),
    ObjectKind("tomato_soup_can", (_cyl(0.033, 0.0505),), 0.349, (0.8, 0.1, 0.1), 0.066),
    ObjectKind("tuna_fish_can", (_cyl(0.043, 0.0165),), 0.171, (0.3, 0.5, 0.8), 0.086),
    ObjectKind("mustard_bottle", _bottle(0.029, 0.045, 0.15, 0.016, 0.04), 0.603, (0.95, 0.8, 0.1), 0.058),
    ObjectKind("apple", (_sphere(0.037),), 0.068, (0.75, 0.1, 0.1), 0.074),
    ObjectKind("orange", (_sphere(0.036),), 0.047, (0.95, 0.55, 0.1), 0.072),
    ObjectKind("tennis_ball", (_sphere(0.032),), 0.058, (0.8, 0.9, 0.2), 0.064),
    ObjectKind("bowl", _bowl(0.075, 0.055, 0.008), 0.147, (0.9, 0.9, 0.95), 0.008),
    ObjectKind("mug", _mug(0.04, 0.08), 0.118, (0.6, 0.2, 0.6), 0.080),
    ObjectKind("foam_brick", (_box(0.025, 0.0375, 0.025),), 0.028, (0.85, 0.15, 0.2), 0.050),
    ObjectKind("wood_block", (_box(0.0425, 0.0425, 0.1),), 0.729, (0.75, 0.6, 0.4), 0.085),
    ObjectKind("toy_cube", (_box(0.025, 0.025, 0.025),), 0.060, (0.2, 0.7, 0.3), 0.050),
)}


def object_kind(name: str) -> ObjectKind:
    try:
        return OBJECT_KINDS[name]
    except KeyError:
        raise KeyError(f"unknown object kind {name!r}; known kinds: {sorted(OBJECT_KINDS)}") from None
