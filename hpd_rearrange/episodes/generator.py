"""Episode generation: (split, index, seed) → a validated EpisodeSpec, deterministically.

Semantics (the paper's rearrangement splits):
  * easy — the target starts on an open receptacle surface (table, counter, shelf board,
    side table, cabinet top) and its goal is on another open surface;
  * hard — the target starts inside a closed drawer or fridge, which must be opened before
    the object can be picked; the goal is on an open surface.
The train split mixes both difficulties (labelled) on training scenes; `easy` and `hard` use the
disjoint evaluation ("val") scenes.

Episode `index` draws from its own seed stream, independent of every other index, so any sample
of a split can be regenerated alone and compared byte for byte. A proposal is kept only if it
passes the pure checks here (fit, reach, goal distance, free robot start with a path to both
receptacles) and the physics checks of `validate.SimValidator`; otherwise the next proposal of
the same stream is tried, and the reason is counted.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import asdict, dataclass

import numpy as np

from ..scenes.furniture import HANDLE_OUT
from ..scenes.objects import OBJECT_KINDS, ObjectKind
from ..scenes.occupancy import OccupancyGrid
from ..scenes.spec import Receptacle, SceneSpec, Surface
from ..scenes.store import SceneStore
from .schema import SCENE_SPLIT_OF, Container, EpisodeDataset, EpisodeSpec, Goal, PlacedObject

EPISODE_GENERATOR_VERSION = 1
EPISODE_STREAMS = {"train": 5_101, "easy": 7_207, "hard": 9_311}
DEFAULT_EPISODE_COUNTS = {"train": 11_791, "easy": 100, "hard": 200}


@dataclass(frozen=True)
class EpisodeGenConfig:
    p_hard_train: float = 0.5  # share of hard episodes in the train split
    p_cross_room: float = 0.5  # share of episodes whose goal is asked to be in another room
    min_goal_distance: float = 1.0  # metres between the target's start and its goal
    distractors: tuple[int, int] = (2, 5)  # inclusive range of distractor objects
    distractor_clearance: float = 0.30  # horizontal distance kept from target start and goal
    reach_depth_open: float = 0.45  # how far behind an accessible edge an object may stand
    reach_depth_enclosed: float = 0.33  # the same, measured from a drawer or fridge front
    standing_reach: float = 0.95  # max horizontal base-centre → object distance to manipulate
    start_clearance: float = 0.35  # robot start: min distance of the base centre to obstacles
    max_attempts: int = 60


def _r(x: float) -> float:
    return round(float(x), 4)


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (_r(math.cos(yaw / 2)), 0.0, 0.0, _r(math.sin(yaw / 2)))


def _fits(kind: ObjectKind, surface: Surface) -> bool:
    return 2 * kind.half_height + 0.03 <= surface.clearance and \
        kind.footprint_radius + 0.01 <= min(surface.half_extent)


def _reach_interval(rec: Receptacle, surface: Surface, radius: float, cfg: EpisodeGenConfig):
    """Local-frame x and y ranges where an object of footprint `radius` can stand and be reached."""
    cx, cy, _ = surface.center
    hx, hy = surface.half_extent
    x_lo, x_hi = cx - hx + radius, cx + hx - radius
    y_lo, y_hi = cy - hy + radius, cy + hy - radius
    if rec.access == "front":
        front = rec.footprint[2] - (HANDLE_OUT if rec.articulated else 0.0)
        depth = cfg.reach_depth_enclosed if surface.enclosed else cfg.reach_depth_open
        x_lo = max(x_lo, front - depth)
    if x_lo > x_hi or y_lo > y_hi:
        return None
    return (x_lo, x_hi), (y_lo, y_hi)


@dataclass
class _Slot:
    rec: Receptacle
    surface: Surface


def _slots(spec: SceneSpec, enclosed: bool) -> list[_Slot]:
    return [_Slot(r, s) for r in spec.receptacles for s in r.surfaces if s.enclosed == enclosed]


class Rejected(Exception):
    """A proposal failed a check; `reason` is the counted rejection class."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class EpisodeSampler:
    """Proposes episodes for one split; pure (no simulator)."""

    def __init__(self, split: str, seed: int, store: SceneStore, cfg: EpisodeGenConfig):
        if split not in SCENE_SPLIT_OF:
            raise ValueError(f"episode split must be one of {tuple(SCENE_SPLIT_OF)}, got {split!r}")
        self.split, self.seed, self.store, self.cfg = split, seed, store, cfg
        self.scene_ids = sorted(store.scene_ids(SCENE_SPLIT_OF[split]))
        if not self.scene_ids:
            raise ValueError(f"no {SCENE_SPLIT_OF[split]} scenes in {store.root}")
        self._grids: dict[str, OccupancyGrid] = {}

    def rng(self, index: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([EPISODE_STREAMS[self.split], self.seed, index]))

    def grid(self, spec: SceneSpec) -> OccupancyGrid:
        if spec.scene_id not in self._grids:
            self._grids[spec.scene_id] = OccupancyGrid(spec)
        return self._grids[spec.scene_id]

    def scene_for(self, index: int) -> SceneSpec:
        # Round-robin over scenes: every scene gets the same number of episodes (±1).
        return self.store.get(self.scene_ids[index % len(self.scene_ids)])

    def difficulty_for(self, index: int, rng) -> str:
        if self.split == "train":
            return "hard" if rng.random() < self.cfg.p_hard_train else "easy"
        return self.split

    # -- one proposal ------------------------------------------------------------------------
    def propose(self, index: int, rng: np.random.Generator, difficulty: str) -> EpisodeSpec:
        spec = self.scene_for(index)
        cfg = self.cfg
        kinds = sorted(OBJECT_KINDS)
        kind = OBJECT_KINDS[kinds[int(rng.integers(len(kinds)))]]
        start_slots = [s for s in _slots(spec, enclosed=difficulty == "hard") if _fits(kind, s.surface)]
        if difficulty == "hard":
            # Choose the container type first so drawers and fridges are equally common.
            types = sorted({s.rec.kind for s in start_slots})
            if not types:
                raise Rejected("no_fit")
            want = types[int(rng.integers(len(types)))]
            start_slots = [s for s in start_slots if s.rec.kind == want]
        if not start_slots:
            raise Rejected("no_fit")
        start = start_slots[int(rng.integers(len(start_slots)))]
        target_pose = self._sample_pose(rng, start, kind, [])
        if target_pose is None:
            raise Rejected("no_fit")

        goal_slots = [s for s in _slots(spec, enclosed=False) if _fits(kind, s.surface) and s.rec.id != start.rec.id]
        cross_wanted = rng.random() < cfg.p_cross_room
        preferred = [s for s in goal_slots if (s.rec.room != start.rec.room) == cross_wanted]
        pool = preferred or goal_slots
        goal_pose = None
        for _ in range(8):
            if not pool:
                break
            g = pool[int(rng.integers(len(pool)))]
            cand = self._sample_pose(rng, g, kind, [])
            if cand is not None and math.dist(cand[:3], target_pose[:3]) >= cfg.min_goal_distance:
                goal_slot, goal_pose = g, cand
                break
        if goal_pose is None:
            raise Rejected("goal")

        occupied = [(target_pose, kind.footprint_radius, start), (goal_pose, kind.footprint_radius, goal_slot)]
        distractors = []
        open_slots = _slots(spec, enclosed=False)
        for _ in range(int(rng.integers(cfg.distractors[0], cfg.distractors[1] + 1))):
            dkind = OBJECT_KINDS[kinds[int(rng.integers(len(kinds)))]]
            cands = [s for s in open_slots if _fits(dkind, s.surface)]
            if not cands:
                continue
            slot = cands[int(rng.integers(len(cands)))]
            pose = self._sample_pose(rng, slot, dkind, occupied, keep_away=[target_pose, goal_pose])
            if pose is None:
                continue  # a crowded surface: this distractor is simply left out
            occupied.append((pose, dkind.footprint_radius, slot))
            distractors.append(PlacedObject(f"distractor_{len(distractors)}", dkind.name, pose, slot.rec.id, slot.surface.id))

        robot_start = self._robot_start(rng, spec, [(start, target_pose), (goal_slot, goal_pose)])
        container = None
        if difficulty == "hard":
            link = start.surface.link or start.rec.links[0].name
            container = Container(start.rec.id, start.rec.kind, link, f"{start.rec.id}_{link}_joint")
        return EpisodeSpec(
            episode_id=f"{self.split}_{index:05d}" if self.seed == 0 else f"{self.split}_s{self.seed}_{index:05d}",
            split=self.split, index=index, scene_id=spec.scene_id, scene_hash=self.store.scene_hash(spec.scene_id),
            difficulty=difficulty, robot_start=robot_start,
            target=PlacedObject("target", kind.name, target_pose, start.rec.id, start.surface.id),
            goal=Goal(tuple(goal_pose[:3]), goal_slot.rec.id, goal_slot.surface.id),
            distractors=tuple(distractors), container=container,
            cross_room=start.rec.room != goal_slot.rec.room, start_room=start.rec.room, goal_room=goal_slot.rec.room,
        )

    def _sample_pose(self, rng, slot: _Slot, kind: ObjectKind, occupied, keep_away=(), tries: int = 12):
        radius = kind.footprint_radius + 0.01
        interval = _reach_interval(slot.rec, slot.surface, radius, self.cfg)
        if interval is None:
            return None
        (x_lo, x_hi), (y_lo, y_hi) = interval
        z = _r(slot.surface.center[2] + kind.half_height)
        for _ in range(tries):
            lx, ly = rng.uniform(x_lo, x_hi), rng.uniform(y_lo, y_hi)
            yaw = rng.uniform(-math.pi, math.pi)
            wx, wy = slot.rec.to_world((lx, ly))
            wx, wy = _r(wx), _r(wy)
            if any(math.hypot(wx - p[0], wy - p[1]) < r + radius + 0.01 for p, r, _ in occupied):
                continue
            if any(math.hypot(wx - p[0], wy - p[1]) < self.cfg.distractor_clearance for p in keep_away):
                continue
            return (wx, wy, z, *_yaw_quat(yaw + slot.rec.pose[2]))
        return None

    def standing_cells(self, spec: SceneSpec, slot: _Slot, pose) -> np.ndarray:
        """Free grid cells from which the robot base can manipulate an object at `pose`."""
        grid = self.grid(spec)
        cells = [grid.free_cells_in(rect) for rect in slot.rec.access_rects()]
        cells = np.concatenate(cells) if cells else np.zeros((0, 2), dtype=int)
        if len(cells) == 0:
            return cells
        centers = np.stack([grid.origin[0] + (cells[:, 0] + 0.5) * grid.resolution,
                            grid.origin[1] + (cells[:, 1] + 0.5) * grid.resolution], axis=1)
        near = np.hypot(centers[:, 0] - pose[0], centers[:, 1] - pose[1]) <= self.cfg.standing_reach
        return cells[near]

    def _robot_start(self, rng, spec: SceneSpec, targets) -> tuple[float, float, float]:
        grid = self.grid(spec)
        labels = None
        for slot, pose in targets:
            cells = self.standing_cells(spec, slot, pose)
            lab = {int(grid.labels[i, j]) for i, j in cells} - {0}
            labels = lab if labels is None else labels & lab
        if not labels:
            raise Rejected("no_path")
        ok = np.isin(grid.labels, sorted(labels)) & (grid.clearance >= self.cfg.start_clearance)
        cells = np.argwhere(ok)
        if len(cells) == 0:
            raise Rejected("robot_start")
        i, j = cells[int(rng.integers(len(cells)))]
        x, y = grid.center(int(i), int(j))
        return (_r(x), _r(y), _r(rng.uniform(-math.pi, math.pi)))


def generate_episode(sampler: EpisodeSampler, index: int, validator=None, rejections: Counter | None = None) -> EpisodeSpec:
    """First proposal of `index`'s stream that passes every check; rejections are counted."""
    rng = sampler.rng(index)
    difficulty = sampler.difficulty_for(index, rng)
    for _ in range(sampler.cfg.max_attempts):
        try:
            ep = sampler.propose(index, rng, difficulty)
            if validator is not None:
                reason = validator.check(sampler.store.get(ep.scene_id, ep.scene_hash), ep)
                if reason is not None:
                    raise Rejected(reason)
            return ep
        except Rejected as r:
            if rejections is not None:
                rejections[r.reason] += 1
    raise RuntimeError(f"{sampler.split} episode {index}: no valid proposal in {sampler.cfg.max_attempts} attempts")


def generate_dataset(split: str, num: int, seed: int, store: SceneStore, cfg: EpisodeGenConfig | None = None,
                     validator=None, progress: bool = True, start: int = 0) -> EpisodeDataset:
    from tqdm import tqdm

    cfg = cfg or EpisodeGenConfig()
    sampler = EpisodeSampler(split, seed, store, cfg)
    rejections: Counter = Counter()
    episodes = [generate_episode(sampler, i, validator, rejections)
                for i in tqdm(range(start, start + num), desc=f"{split} episodes", disable=not progress, unit="ep")]
    proposals = len(episodes) + sum(rejections.values())
    stats = {"kept": len(episodes), "proposals": proposals, "rejections": dict(sorted(rejections.items())),
             "rejection_rate": round(sum(rejections.values()) / max(proposals, 1), 4)}
    return EpisodeDataset(split=split, seed=seed, scene_split=SCENE_SPLIT_OF[split], episodes=episodes,
                          generator={"name": "hpd_rearrange.episodes.generator", "version": EPISODE_GENERATOR_VERSION,
                                     "config": json.loads(json.dumps(asdict(cfg))), "validated": validator is not None,
                                     "scenes": {sid: store.scene_hash(sid) for sid in sampler.scene_ids}},
                          stats=stats)
