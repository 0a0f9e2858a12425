"""Episode specs of the map-based system as pure data, and the versioned, hash-pinned file format.

An episode is a floor plan (rooms, wall/desk/obstacle boxes, an optional hinged door), the
robot's start `(x, y, yaw)` and the sequence of 6-D gripper goals the end-effector motion
generator walks through (each with the via-poses the gripper passes on the way). Positions are
metres in the episode's world frame, whose floor plan lies in `[0, canvas[0]] × [0, canvas[1]]`;
poses are `(x, y, z, qw, qx, qy, qz)`.

A dataset file is gzip-compressed canonical JSON

    {"format": "hpd_rearrange.mapmm.episodes", "version": 1, "task": "task1", "seed": 1001,
     "generator": {...}, "episodes": [MapEpisode, ...]}

Loading checks the gzip stream, the JSON, format, version, every field of every episode (strict
types, no NaN anywhere, known kinds and goal names) and names the file, the episode and the field
on failure. The shipped evaluation sets are additionally pinned by SHA-256 in
`eval/mapmm/pins.json` (`load_eval_set`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..io_utils import atomic_write_bytes, atomic_write_text, data_root, gzip_bytes
from ..scenes.spec import SpecError, canonical_json, first_nonfinite, read_dataset_json, spec_from_dict

MAPMM_SCHEMA_VERSION = 1
DATASET_FORMAT = "hpd_rearrange.mapmm.episodes"
PINS_FORMAT = "hpd_rearrange.mapmm.pins"
MAIN_TASKS = ("task1", "task2")
BOX_KINDS = ("wall", "desk", "obstacle")
GOAL_NAMES = ("pick", "door_grasp", "door_open", "place")
# Canvas of every floor plan (m): one size for every task so maps of different episodes batch.
CANVAS = (14.0, 8.0)
EVAL_SEEDS = {"task1": 1001, "task2": 1002}  # the shipped evaluation sets; training uses other seeds
SUBSKILL_EVAL_SEED = 2001  # sub-skill evaluation episodes (generated, not shipped; training draws seed 0)

Pose = tuple[float, float, float, float, float, float, float]


@dataclass(frozen=True)
class Box:
    """An axis-aligned box standing on the floor: footprint centre ± half_size, top at `height`."""

    name: str
    kind: str  # "wall" | "desk" | "obstacle"
    center: tuple[float, float]
    half_size: tuple[float, float]
    height: float


@dataclass(frozen=True)
class Room:
    name: str
    lo: tuple[float, float]  # interior's lower-left corner
    hi: tuple[float, float]  # interior's upper-right corner


@dataclass(frozen=True)
class Door:
    """A hinged leaf in a wall. Its direction from the hinge is `closed_yaw + sign·angle`;
    angle 0 = closed (the leaf fills the doorway), `open_angle` = what the opening goal pulls to."""

    hinge: tuple[float, float]
    width: float
    thickness: float
    height: float
    closed_yaw: float
    sign: float  # +1 or -1: the swing direction
    open_angle: float
    handle_offset: float  # hinge → handle along the leaf (m)
    handle_height: float
    grasp_offset: float  # leaf centre line → gripper_link origin along the pull side's normal (m)


@dataclass(frozen=True)
class GoalPose:
    name: str  # one of GOAL_NAMES
    pose: Pose
    via: tuple[Pose, ...] = ()  # poses the gripper passes, in order, before `pose`


@dataclass(frozen=True)
class MapEpisode:
    episode_id: str
    task: str  # "task1" | "task2" | a sub-skill name (generated on the fly, never shipped)
    index: int
    seed: int
    canvas: tuple[float, float]
    rooms: tuple[Room, ...]
    boxes: tuple[Box, ...]
    door: Door | None
    robot_start: tuple[float, float, float]
    goals: tuple[GoalPose, ...]
    version: int = MAPMM_SCHEMA_VERSION

    def box(self, name: str) -> Box:
        return next(b for b in self.boxes if b.name == name)


def episode_from_dict(data: dict, source: str, position: int) -> MapEpisode:
    eid = data.get("episode_id", f"#{position}") if isinstance(data, dict) else f"#{position}"
    where = f"{source}: episode {eid!r}"
    if not isinstance(data, dict):
        raise SpecError(f"{where}: must be a JSON object, got {type(data).__name__}")
    if data.get("version") != MAPMM_SCHEMA_VERSION:
        raise SpecError(f"{where}: field 'version' is {data.get('version')!r}, expected {MAPMM_SCHEMA_VERSION}")
    ep = spec_from_dict(MapEpisode, data, where)
    check_episode(ep, where)
    return ep


def check_episode(ep: MapEpisode, where: str) -> None:
    """Consistency checks beyond types; raises SpecError naming the field and value."""
    for k, b in enumerate(ep.boxes):
        if b.kind not in BOX_KINDS:
            raise SpecError(f"{where}: field 'boxes[{k}].kind' is {b.kind!r}, expected one of {BOX_KINDS}")
        if min(b.half_size) <= 0 or b.height <= 0:
            raise SpecError(f"{where}: field 'boxes[{k}]' ({b.name!r}) has a non-positive size")
    names = [b.name for b in ep.boxes]
    if len(set(names)) != len(names):
        raise SpecError(f"{where}: field 'boxes': box names are not unique")
    if not ep.goals:
        raise SpecError(f"{where}: field 'goals' is empty; an episode has at least one goal")
    for k, g in enumerate(ep.goals):
        if g.name not in GOAL_NAMES:
            raise SpecError(f"{where}: field 'goals[{k}].name' is {g.name!r}, expected one of {GOAL_NAMES}")
    if any(g.name.startswith("door") for g in ep.goals) and ep.door is None:
        raise SpecError(f"{where}: field 'door' is null but a goal opens the door")
    x, y, _ = ep.robot_start
    if not (0 <= x <= ep.canvas[0] and 0 <= y <= ep.canvas[1]):
        raise SpecError(f"{where}: field 'robot_start' is {ep.robot_start!r}, outside the canvas {ep.canvas!r}")
    if tuple(ep.canvas) != CANVAS:
        raise SpecError(f"{where}: field 'canvas' is {ep.canvas!r}, expected {CANVAS!r}")


@dataclass
class MapDataset:
    task: str
    seed: int
    episodes: list[MapEpisode]
    generator: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"format": DATASET_FORMAT, "version": MAPMM_SCHEMA_VERSION, "task": self.task, "seed": self.seed,
                "generator": self.generator, "episodes": [asdict(e) for e in self.episodes]}


def dataset_to_bytes(ds: MapDataset) -> bytes:
    return gzip_bytes((canonical_json(ds.to_dict()) + "\n").encode())


def save_dataset(ds: MapDataset, path: Path | str) -> None:
    atomic_write_bytes(path, dataset_to_bytes(ds))


def load_dataset(path: Path | str) -> MapDataset:
    path = Path(path)
    data = read_dataset_json(path, DATASET_FORMAT, MAPMM_SCHEMA_VERSION, "<task>.json.gz")
    for key in ("task", "seed", "episodes"):
        if key not in data:
            raise SpecError(f"{path}: missing field {key!r}")
    if data["task"] not in MAIN_TASKS:
        raise SpecError(f"{path}: field 'task' is {data['task']!r}, expected one of {MAIN_TASKS}")
    if not isinstance(data["episodes"], list) or not data["episodes"]:
        raise SpecError(f"{path}: field 'episodes' must be a non-empty list")
    bad = first_nonfinite({k: v for k, v in data.items() if k != "episodes"})
    if bad is not None:
        raise SpecError(f"{path}: field {bad[0]!r} is {bad[1]!r}, expected a finite number")
    episodes = [episode_from_dict(e, str(path), k) for k, e in enumerate(data["episodes"])]
    seen = set()
    for k, e in enumerate(episodes):
        if e.episode_id in seen:
            raise SpecError(f"{path}: field 'episodes[{k}].episode_id' is {e.episode_id!r}, which appears twice")
        if e.task != data["task"]:
            raise SpecError(f"{path}: field 'episodes[{k}].task' is {e.task!r}, the file's task is {data['task']!r}")
        seen.add(e.episode_id)
    return MapDataset(data["task"], data["seed"], episodes, data.get("generator", {}))


# -- the shipped, pinned evaluation sets ---------------------------------------------------------------

def eval_dir() -> Path:
    return data_root() / "eval" / "mapmm"


def eval_set_path(task: str, root: Path | None = None) -> Path:
    if task not in MAIN_TASKS:
        raise ValueError(f"map-based task must be one of {MAIN_TASKS}, got {task!r}")
    return (root or eval_dir()) / "episodes" / f"{task}.json.gz"


def pins_path(root: Path | None = None) -> Path:
    return (root or eval_dir()) / "pins.json"


def file_sha256(path: Path | str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_pins(root: Path | None = None) -> dict:
    path = pins_path(root)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise SpecError(f"{path}: the pin file is missing; create it with "
                        "`python -m hpd_rearrange.mapmm generate --pin`") from None
    except json.JSONDecodeError as e:
        raise SpecError(f"{path}: invalid JSON ({e})") from None
    if not isinstance(data, dict) or data.get("format") != PINS_FORMAT or not isinstance(data.get("sets"), dict):
        raise SpecError(f"{path}: field 'format' must be {PINS_FORMAT!r} with a 'sets' mapping")
    return data["sets"]


def load_eval_set(task: str, root: Path | None = None) -> MapDataset:
    """Load a shipped evaluation set after checking its SHA-256 against `eval/mapmm/pins.json`."""
    path = eval_set_path(task, root)
    if not path.is_file():
        raise SpecError(f"{path}: evaluation set not found")
    pin = read_pins(root).get(task)
    if not isinstance(pin, dict) or not isinstance(pin.get("sha256"), str):
        raise SpecError(f"{pins_path(root)}: field 'sets.{task}.sha256' is missing")
    digest = file_sha256(path)
    if digest != pin["sha256"]:
        raise SpecError(f"{path}: field 'sha256' is {digest}, the pinned value in {pins_path(root)} is "
                        f"{pin['sha256']}: the file was modified or regenerated (re-pin only on purpose)")
    ds = load_dataset(path)
    if len(ds.episodes) != pin.get("episodes"):
        raise SpecError(f"{path}: field 'episodes' holds {len(ds.episodes)} episodes, pinned {pin.get('episodes')!r}")
    return ds


def write_pins(tasks: tuple[str, ...] = MAIN_TASKS, root: Path | None = None) -> dict:
    sets = {}
    for task in tasks:
        path = eval_set_path(task, root)
        ds = load_dataset(path)
        sets[task] = {"file": f"episodes/{path.name}", "sha256": file_sha256(path), "episodes": len(ds.episodes),
                      "seed": ds.seed}
    atomic_write_text(pins_path(root), json.dumps({"format": PINS_FORMAT, "sets": sets}, indent=1) + "\n")
    return sets
