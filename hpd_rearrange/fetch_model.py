"""Where ManiSkill's Fetch model lives: the one URDF that the simulator's agent, the oracle's arm IK,
the map-based system's kinematics and the scene pictures all read."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path


def fetch_urdf_path() -> Path:
    from mani_skill import PACKAGE_ASSET_DIR

    return Path(f"{PACKAGE_ASSET_DIR}/robots/fetch/fetch.urdf")


@lru_cache(maxsize=1)
def fetch_urdf_bytes() -> bytes:
    path = fetch_urdf_path()
    try:
        return path.read_bytes()
    except OSError as e:
        raise FileNotFoundError(f"Fetch's URDF could not be read at {path} (is mani-skill installed with its "
                                f"robot assets?): {e.strerror}") from None
