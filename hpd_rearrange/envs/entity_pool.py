"""Built apartments and objects kept across the resets of one CPU scene.

Building an episode's apartment (ManiSkill's actor and articulation builders: PhysX shapes, render
bodies, the wrappers around them) was about half of a reset's time (README, Throughput). SAPIEN
lets a removed entity be added back to the scene it came from, unchanged: so a reset detaches the
previous episode's entities and re-attaches the next episode's if they were built before, and
builds only what is new. Attaching and detaching cost microseconds; what a reuse must undo is the
episode state (poses, joint positions, velocities), which `TaskEnvBase._initialize_episode` sets
on every reset anyway.

One pool serves one environment's single CPU scene. A pool entry is a key (what was built: a
scene id and hash, or an object name and kind), the ManiSkill actors/articulations it consists of,
and a payload returned to the caller (whatever the build produced). At most `capacity` detached
entries are kept, least recently used dropped first; a new scene (ManiSkill's full
reconfiguration) must `clear` the pool, as its entities belong to the old one.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from typing import Any

from mani_skill.utils.structs import Actor

DEFAULT_CAPACITY = 256  # detached entries; the 49 training apartments plus objects by name and kind


def _entities(obj) -> list:
    if isinstance(obj, Actor):
        return [obj._objs[0]]
    return [link.entity for link in obj._objs[0].links]


def _registry(scene, obj) -> dict:
    return scene.actors if isinstance(obj, Actor) else scene.articulations


def detach(scene, obj) -> list:
    """Take a ManiSkill actor or articulation out of a single-sub-scene ManiSkill scene, keeping it intact.

    Returns its SAPIEN entities, which the caller must hold: a component refers to its entity
    weakly, so an entity out of the scene that nobody references is freed.
    """
    entities = _entities(obj)
    scene.remove_from_state_dict_registry(obj)
    for e in entities:
        scene.sub_scenes[0].remove_entity(e)
    _registry(scene, obj).pop(obj.name)
    return entities


def attach(scene, obj, entities: list) -> None:
    """Put back what `detach` took out (`entities`: what it returned)."""
    registry = _registry(scene, obj)
    if obj.name in registry:
        raise RuntimeError(f"cannot attach {obj.name!r}: the scene already holds an entity of that name")
    for e in entities:
        scene.sub_scenes[0].add_entity(e)
    registry[obj.name] = obj
    scene.add_to_state_dict_registry(obj)


class EntityPool:
    def __init__(self, capacity: int = DEFAULT_CAPACITY):
        if capacity < 0:
            raise ValueError(f"EntityPool capacity must be >= 0, got {capacity}")
        self.capacity = capacity
        # key -> [actors/articulations, payload, their entities while detached]; oldest first
        self._entries: OrderedDict[Hashable, list] = OrderedDict()
        self._attached: list[Hashable] = []  # in attach order
        self.built = 0  # entries built (not found in the pool), for tests and benchmarks
        self.reused = 0

    @property
    def attached(self) -> list[Hashable]:
        return list(self._attached)

    def __len__(self) -> int:
        return len(self._entries)

    def get(self, scene, key: Hashable, build: Callable[[], tuple[Sequence, Any]]) -> Any:
        """The payload of `key`, its entities attached to `scene`: re-attached if pooled, else built.

        `build()` returns (the ManiSkill actors/articulations it added to the scene, payload).
        """
        if key in self._attached:
            raise RuntimeError(f"pool entry {key!r} is already attached to the scene")
        entry = self._entries.pop(key, None)
        if entry is None:
            objs, payload = build()
            entry = [list(objs), payload, None]
            self.built += 1
        else:
            for obj, entities in zip(entry[0], entry[2], strict=True):
                attach(scene, obj, entities)
            entry[2] = None
            self.reused += 1
        self._entries[key] = entry  # most recently used last
        self._attached.append(key)  # (only detach_all adds detached entries, so only it evicts)
        return entry[1]

    def detach_all(self, scene) -> None:
        """Take every attached entry's entities out of the scene; they stay pooled.

        In attach order: PhysX hands freed internal slots out again in an order that follows the
        removals, and the slot order decides the solver's order; removed in reverse, a repeated
        episode drifted from its first run by ~5e-7 m within a few steps."""
        for key in self._attached:
            entry = self._entries[key]
            entry[2] = [detach(scene, obj) for obj in entry[0]]
        self._attached = []
        self._evict()

    def clear(self) -> None:
        """Forget everything (the scene the entities belong to is gone)."""
        self._entries.clear()
        self._attached = []

    def _evict(self) -> None:
        attached = set(self._attached)
        detached = [k for k in self._entries if k not in attached]
        for key in detached[:max(0, len(detached) - self.capacity)]:
            del self._entries[key]
