"""Where ManiSkill's Fetch model lives: the one URDF that the simulator's agent, the oracle's arm IK,
the map-based system's kinematics and the scene pictures all read."""

from __future__ import annotations

import math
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


def fetch_joint_types() -> dict[str, str]:
    """Joint name → URDF type ("revolute", "continuous", "prismatic", "fixed", …)."""
    import xml.etree.ElementTree as ET

    return {j.get("name"): j.get("type") for j in ET.fromstring(fetch_urdf_bytes()).iter("joint")}


def arm_joint_limits(chain, joints, continuous_range: float = 2 * math.pi):
    """(lower, upper, continuous) tensors (len(joints),) for `joints` of a pytorch_kinematics chain.

    pytorch_kinematics reports (0, 0) as the limits of a continuous joint; clamping to that would
    lock Fetch's three roll joints (upperarm, forearm, wrist) and leave a 4-DoF arm. A continuous
    joint gets ±`continuous_range` instead (the simulator does not limit them)."""
    import torch

    types = fetch_joint_types()
    names = chain.get_joint_parameter_names()
    cols = [names.index(j) for j in joints]
    lim = torch.as_tensor(chain.get_joint_limits(), dtype=torch.float32)[:, cols]
    continuous = torch.tensor([types[j] == "continuous" for j in joints])
    lower = torch.where(continuous, torch.full_like(lim[0], -continuous_range), lim[0])
    upper = torch.where(continuous, torch.full_like(lim[1], continuous_range), lim[1])
    return lower, upper, continuous
