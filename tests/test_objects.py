"""The object catalogue: enough YCB-like kinds, all graspable by Fetch, plausible sizes and masses."""

from __future__ import annotations

import pytest

from hpd_rearrange.scenes.objects import FETCH_GRIPPER_OPENING, GRASP_MARGIN, OBJECT_KINDS, object_kind


def test_at_least_twelve_kinds():
    assert len(OBJECT_KINDS) >= 12
    shapes = {p.shape for k in OBJECT_KINDS.values() for p in k.parts}
    assert shapes == {"box", "cylinder", "sphere"}


@pytest.mark.parametrize("name", sorted(OBJECT_KINDS))
def test_kind_is_graspable_and_plausible(name):
    k = OBJECT_KINDS[name]
    assert 0 < k.grasp_width <= FETCH_GRIPPER_OPENING - GRASP_MARGIN
    # The grasp span fits inside the object's own extent (it is a real span of the object).
    hx, hy, hz = k.half_extents
    assert k.grasp_width <= 2 * max(hx, hy, hz) + 1e-9
    assert 0.02 <= k.mass <= 1.0
    assert max(hx, hy, hz) <= 0.15 and min(hx, hy, hz) >= 0.01
    assert all(0 <= c <= 1 for c in k.color)


def test_unknown_kind_names_the_kind():
    with pytest.raises(KeyError, match="spoon"):
        object_kind("spoon")
