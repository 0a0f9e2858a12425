"""SceneSpec: a procedurally generated apartment as pure, JSON-serialisable data.

A SceneSpec holds every number the simulator needs (each box of every piece of furniture,
each joint, each support surface), so the builder is a plain interpreter and a shipped scene
file fully fixes the geometry: a later change of the generator cannot change a shipped scene.

Frames and units: metres, radians, z up. A receptacle's local frame has its origin at the
centre of its floor footprint and its +x axis pointing out of its front (the side the robot
works from); `pose = (x, y, yaw)` places it in the world.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import math
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..config import ConfigError, from_dict

SCENE_SCHEMA_VERSION = 1
SCENE_SPLITS = ("train", "val")
OPEN_KINDS = ("table", "counter", "shelf", "side_table")
ARTICULATED_KINDS = ("drawer_cabinet", "fridge")
RECEPTACLE_KINDS = OPEN_KINDS + ARTICULATED_KINDS

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


class SpecError(ValueError):
    """Malformed or inconsistent scene/episode data; the message names file, item and field."""


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in its parent frame (receptacle local frame or world)."""

    name: str
    center: Vec3
    half_size: Vec3
    color: Vec3 = (0.6, 0.6, 0.6)


@dataclass(frozen=True)
class Surface:
    """A horizontal rectangle objects can rest on, in the receptacle local frame.

    `center[2]` is the height of the support plane. `clearance` is the free height above it.
    `enclosed` surfaces are inside a closed receptacle; `link` names the articulated link that
    carries the surface (a drawer), or is None when the surface is part of the fixed body.
    """

    id: str
    center: Vec3
    half_extent: Vec2
    clearance: float
    enclosed: bool = False
    link: str | None = None


@dataclass(frozen=True)
class Joint:
    """A 1-DoF joint of an articulated receptacle, in the receptacle local frame.

    Position q = 0 is closed; `limits = (0, upper)`. Prismatic joints translate along `axis`,
    revolute joints rotate about `axis` through `origin` (right-hand rule).
    """

    type: str  # "prismatic" | "revolute"
    origin: Vec3
    axis: Vec3
    limits: Vec2
    damping: float
    friction: float


@dataclass(frozen=True)
class Link:
    """A moving part (drawer or door). `parts` are given in the receptacle local frame at q = 0."""

    name: str
    joint: Joint
    parts: tuple[Box, ...]
    handle: Box  # also one of `parts`; the place a gripper pulls


@dataclass(frozen=True)
class Receptacle:
    id: str
    kind: str
    room: str
    pose: Vec3  # (x, y, yaw) in the world
    footprint: tuple[float, float, float, float]  # local (x0, y0, x1, y1) of the closed body, handles included
    parts: tuple[Box, ...]  # fixed body, local frame
    surfaces: tuple[Surface, ...]
    links: tuple[Link, ...] = ()
    access: str = "front"  # "front": approached from +x only; "all": from every side
    access_depth: float = 0.9  # depth of the free zone the robot needs in front of each accessible side

    @property
    def articulated(self) -> bool:
        return bool(self.links)

    def to_world(self, p: Vec3 | Vec2) -> tuple[float, ...]:
        """Local point (x, y[, z]) → world point."""
        x, y, yaw = self.pose
        c, s = math.cos(yaw), math.sin(yaw)
        wx, wy = x + c * p[0] - s * p[1], y + s * p[0] + c * p[1]
        return (wx, wy) if len(p) == 2 else (wx, wy, p[2])

    def footprint_aabb(self) -> tuple[float, float, float, float]:
        """World-axis-aligned bounds (x0, y0, x1, y1) of the footprint."""
        return local_rect_aabb(self.pose, self.footprint)

    def access_rects(self) -> list[tuple[float, float, float, float]]:
        """World AABBs of the free zones the robot needs to work at this receptacle."""
        x0, y0, x1, y1 = self.footprint
        d = self.access_depth
        sides = [(x1, y0, x1 + d, y1)]  # front
        if self.access == "all":
            sides += [(x0 - d, y0, x0, y1), (x0, y1, x1, y1 + d), (x0, y0 - d, x1, y0)]
        return [local_rect_aabb(self.pose, r) for r in sides]

    def surface(self, surface_id: str) -> Surface:
        for s in self.surfaces:
            if s.id == surface_id:
                return s
        raise SpecError(f"receptacle {self.id!r} has no surface {surface_id!r}")

    def link(self, name: str) -> Link:
        for lk in self.links:
            if lk.name == name:
                return lk
        raise SpecError(f"receptacle {self.id!r} has no link {name!r}")


@dataclass(frozen=True)
class Room:
    id: str
    kind: str
    rect: tuple[float, float, float, float]  # x0, y0, x1, y1 (inner extent of the room's cell)


@dataclass(frozen=True)
class Doorway:
    id: str
    center: Vec2
    width: float
    along: str  # "x" if the wall runs along x, "y" if along y
    rooms: tuple[str, str]


@dataclass(frozen=True)
class SceneSpec:
    scene_id: str
    split: str
    index: int
    seed: int
    bounds: tuple[float, float, float, float]  # outer x0, y0, x1, y1 of the apartment
    wall_height: float
    wall_thickness: float
    rooms: tuple[Room, ...]
    walls: tuple[Box, ...]  # world frame
    doorways: tuple[Doorway, ...]
    receptacles: tuple[Receptacle, ...]
    version: int = SCENE_SCHEMA_VERSION
    generator: dict = field(default_factory=dict)  # generator parameters, for provenance

    def receptacle(self, rid: str) -> Receptacle:
        for r in self.receptacles:
            if r.id == rid:
                return r
        raise SpecError(f"scene {self.scene_id!r} has no receptacle {rid!r}")

    def room_of(self, x: float, y: float) -> str | None:
        for room in self.rooms:
            x0, y0, x1, y1 = room.rect
            if x0 <= x <= x1 and y0 <= y <= y1:
                return room.id
        return None

    def to_dict(self) -> dict:
        return asdict(self)

    def to_json(self) -> str:
        return canonical_json(self.to_dict())

    def content_hash(self) -> str:
        return content_hash(self.to_dict())


def local_rect_aabb(pose: Vec3, rect: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """World AABB of a local rectangle (x0, y0, x1, y1) of a frame placed at (x, y, yaw)."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    xs, ys = [], []
    for lx in (rect[0], rect[2]):
        for ly in (rect[1], rect[3]):
            xs.append(x + c * lx - s * ly)
            ys.append(y + s * lx + c * ly)
    return (min(xs), min(ys), max(xs), max(ys))


def canonical_json(data: dict) -> str:
    """Deterministic JSON: sorted keys, no spaces. Same data → same bytes → same hash."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def read_dataset_json(path: Path | str, fmt: str, version: int, example: str) -> dict:
    """The top-level object of a gzipped JSON data file whose `format` is `fmt` and `version` is
    `version`; any other file is a SpecError naming it (`example`: what the file should be named)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise SpecError(f"{path}: episode file not found") from None
    except IsADirectoryError:
        raise SpecError(f"{path}: is a directory, expected an episode file ({example})") from None
    except OSError as e:
        raise SpecError(f"{path}: cannot read the episode file ({e.strerror or e})") from None
    try:
        text = gzip.decompress(raw).decode()
    except (EOFError, OSError, zlib.error, UnicodeDecodeError) as e:
        raise SpecError(f"{path}: not a complete gzip stream ({e}); the file is truncated or corrupt") from e
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise SpecError(f"{path}: invalid JSON ({e})") from e
    if not isinstance(data, dict) or data.get("format") != fmt:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise SpecError(f"{path}: field 'format' is {got!r}, expected {fmt!r}")
    if data.get("version") != version:
        raise SpecError(f"{path}: field 'version' is {data.get('version')!r}, this code reads version {version}")
    return data


def content_hash(data: dict) -> str:
    return hashlib.sha256(canonical_json(data).encode()).hexdigest()[:16]


def first_nonfinite(data, where: str = "") -> tuple[str, float] | None:
    """(dotted field, value) of the first NaN or infinite number anywhere in JSON-like `data`, else None."""
    if isinstance(data, float):
        return None if math.isfinite(data) else (where, data)
    if isinstance(data, dict):
        items = ((f"{where}.{k}" if where else str(k), v) for k, v in data.items())
    elif isinstance(data, list | tuple):
        items = ((f"{where}[{i}]", v) for i, v in enumerate(data))
    else:
        return None
    for sub, v in items:
        found = first_nonfinite(v, sub)
        if found is not None:
            return found
    return None


def spec_from_dict(cls, data: dict, where: str):
    """`cls` built strictly from JSON data; a SpecError names `where` (file and item) and the dotted field."""
    bad = first_nonfinite(data)
    if bad is not None:
        raise SpecError(f"{where}: field {bad[0]!r} is {bad[1]!r}, expected a finite number")
    try:
        return from_dict(cls, data, where, exact=True)
    except ConfigError as e:
        raise SpecError(str(e)) from None


def scene_from_dict(data: dict, source: str = "<dict>") -> SceneSpec:
    """Parse and check a SceneSpec; errors name the source, the scene and the field."""
    sid = data.get("scene_id", "?") if isinstance(data, dict) else "?"
    if not isinstance(data, dict):
        raise SpecError(f"{source}: a scene must be a JSON object, got {type(data).__name__}")
    if data.get("version") != SCENE_SCHEMA_VERSION:
        raise SpecError(
            f"{source}: scene {sid!r} field 'version' is {data.get('version')!r}, "
            f"this code reads version {SCENE_SCHEMA_VERSION}"
        )
    spec = spec_from_dict(SceneSpec, data, f"{source}: scene {sid!r}")
    for r in spec.receptacles:
        if r.kind not in RECEPTACLE_KINDS:
            raise SpecError(f"{source}: scene {sid!r} receptacle {r.id!r} field 'kind' is {r.kind!r}, "
                            f"expected one of {RECEPTACLE_KINDS}")
        for lk in r.links:
            if lk.joint.type not in ("prismatic", "revolute"):
                raise SpecError(f"{source}: scene {sid!r} receptacle {r.id!r} link {lk.name!r} "
                                f"field 'joint.type' is {lk.joint.type!r}")
    return spec
