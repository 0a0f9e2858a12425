"""EpisodeSpec: one rearrangement episode as pure data, and the versioned dataset file format.

A dataset file is gzip-compressed JSON:

    {"format": "hpd_rearrange.episodes", "version": 1, "split": "easy", "seed": 0,
     "scene_split": "val", "generator": {...}, "stats": {...}, "episodes": [EpisodeSpec, ...]}

Poses are world-frame `(x, y, z, qw, qx, qy, qz)`; an object's position is its bounding-box
centre. Loading checks the gzip stream, the JSON, the format, the version, every field of every
episode (no NaN or infinite number anywhere) and every object kind, and names the file, the
episode and the field on failure; `store.load_episodes` also checks every episode against its scene.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..io_utils import atomic_write_bytes, gzip_bytes
from ..scenes.objects import OBJECT_KINDS
from ..scenes.spec import SpecError, canonical_json, first_nonfinite, read_dataset_json, spec_from_dict

EPISODE_SCHEMA_VERSION = 1
DATASET_FORMAT = "hpd_rearrange.episodes"
EPISODE_SPLITS = ("train", "easy", "hard")
SCENE_SPLIT_OF = {"train": "train", "easy": "val", "hard": "val"}
DIFFICULTIES = ("easy", "hard")

Pose7 = tuple[float, float, float, float, float, float, float]


@dataclass(frozen=True)
class PlacedObject:
    name: str  # unique within the episode ("target", "distractor_0", ...)
    kind: str  # a key of scenes.objects.OBJECT_KINDS
    pose: Pose7
    receptacle: str
    surface: str


@dataclass(frozen=True)
class Goal:
    position: tuple[float, float, float]  # object centre when resting at the goal
    receptacle: str
    surface: str


@dataclass(frozen=True)
class Container:
    """The closed articulated receptacle holding the target in a hard episode."""

    receptacle: str
    kind: str  # "drawer_cabinet" | "fridge"
    link: str  # "drawer1", "door"
    joint: str  # joint name as built: "<receptacle>_<link>_joint"


@dataclass(frozen=True)
class EpisodeSpec:
    episode_id: str
    split: str
    index: int
    scene_id: str
    scene_hash: str
    difficulty: str  # "easy" | "hard"
    robot_start: tuple[float, float, float]  # x, y, yaw
    target: PlacedObject
    goal: Goal
    distractors: tuple[PlacedObject, ...]
    container: Container | None
    cross_room: bool
    start_room: str
    goal_room: str
    version: int = EPISODE_SCHEMA_VERSION

    @property
    def objects(self) -> tuple[PlacedObject, ...]:
        return (self.target, *self.distractors)


@dataclass
class EpisodeDataset:
    split: str
    seed: int
    scene_split: str
    episodes: list[EpisodeSpec]
    generator: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "format": DATASET_FORMAT,
            "version": EPISODE_SCHEMA_VERSION,
            "split": self.split,
            "seed": self.seed,
            "scene_split": self.scene_split,
            "generator": self.generator,
            "stats": self.stats,
            "episodes": [asdict(e) for e in self.episodes],
        }

    def select(self, difficulty: str | None) -> list[EpisodeSpec]:
        return [e for e in self.episodes if difficulty is None or e.difficulty == difficulty]


def episode_from_dict(data: dict, source: str, position: int) -> EpisodeSpec:
    eid = data.get("episode_id", f"#{position}") if isinstance(data, dict) else f"#{position}"
    where = f"{source}: episode {eid!r}"
    if not isinstance(data, dict):
        raise SpecError(f"{where}: must be a JSON object, got {type(data).__name__}")
    if data.get("version") != EPISODE_SCHEMA_VERSION:
        raise SpecError(f"{where}: field 'version' is {data.get('version')!r}, expected {EPISODE_SCHEMA_VERSION}")
    ep = spec_from_dict(EpisodeSpec, data, where)
    if ep.difficulty not in DIFFICULTIES:
        raise SpecError(f"{where}: field 'difficulty' is {ep.difficulty!r}, expected one of {DIFFICULTIES}")
    for k, obj in enumerate(ep.objects):
        fld = "target.kind" if k == 0 else f"distractors[{k - 1}].kind"
        if obj.kind not in OBJECT_KINDS:
            raise SpecError(f"{where}: field '{fld}' is {obj.kind!r}, an unknown object kind "
                            f"(known: {', '.join(sorted(OBJECT_KINDS))})")
    if ep.difficulty == "hard" and ep.container is None:
        raise SpecError(f"{where}: field 'container' is null but the episode is hard")
    return ep


def dataset_to_bytes(ds: EpisodeDataset) -> bytes:
    return gzip_bytes((canonical_json(ds.to_dict()) + "\n").encode())


def save_dataset(ds: EpisodeDataset, path: Path | str) -> None:
    atomic_write_bytes(path, dataset_to_bytes(ds))


def load_dataset(path: Path | str) -> EpisodeDataset:
    path = Path(path)
    data = read_dataset_json(path, DATASET_FORMAT, EPISODE_SCHEMA_VERSION, "<split>.json.gz")
    for key in ("split", "seed", "scene_split", "episodes"):
        if key not in data:
            raise SpecError(f"{path}: missing field {key!r}")
    if not isinstance(data["episodes"], list):
        raise SpecError(f"{path}: field 'episodes' must be a list, got {type(data['episodes']).__name__}")
    if not data["episodes"]:
        raise SpecError(f"{path}: field 'episodes' is an empty list; a dataset holds at least one episode")
    bad = first_nonfinite({k: v for k, v in data.items() if k != "episodes"})
    if bad is not None:
        raise SpecError(f"{path}: field {bad[0]!r} is {bad[1]!r}, expected a finite number")
    episodes = [episode_from_dict(e, str(path), k) for k, e in enumerate(data["episodes"])]
    seen = set()
    for e in episodes:
        if e.episode_id in seen:
            raise SpecError(f"{path}: episode id {e.episode_id!r} appears twice")
        seen.add(e.episode_id)
    return EpisodeDataset(data["split"], data["seed"], data["scene_split"], episodes,
                          data.get("generator", {}), data.get("stats", {}))
