"""Procedural Fetch-style apartments as pure data (SceneSpec), their builder and their pictures."""

from .generator import DEFAULT_SCENE_COUNTS, SceneGenConfig, generate_scene
from .objects import OBJECT_KINDS, ObjectKind, object_kind
from .spec import SceneSpec, SpecError
from .store import SceneStore

__all__ = ["DEFAULT_SCENE_COUNTS", "OBJECT_KINDS", "ObjectKind", "SceneGenConfig", "SceneSpec", "SceneStore",
           "SpecError", "generate_scene", "object_kind"]
