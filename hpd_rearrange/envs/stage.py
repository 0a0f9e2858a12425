"""The stage oracle: which sub-skills are relevant to a main-task state (SSD's w_i(s), Eq. 4).

Privileged simulator state only; used by the learner during training and never observed by the
policy. One sub-skill is relevant at a time (w ∈ {0,1}^4, order navigate, pick, place, open):

| state | relevant |
|---|---|
| holding the target, base near the goal | place |
| holding the target, base far from the goal | navigate |
| not holding; the target is in a closed container not yet opened; base near the container | open |
| not holding; the target is in a closed container not yet opened; base far from it | navigate |
| not holding; the target is accessible; base near it | pick |
| not holding; the target is accessible; base far from it | navigate |

"Near" is the navigate skill's success distance (`navigation.STANDING_REACH`, horizontal, base
centre to the point). "Opened" latches once the container's joint first passes the open skill's
success fraction, as in the public AuxDistill implementation.
"""

from __future__ import annotations

import torch

from .config import SUBSKILLS

NAVIGATE, PICK, PLACE, OPEN = (SUBSKILLS.index(s) for s in ("navigate", "pick", "place", "open"))


def stage_relevance(holding_target: torch.Tensor, near_object: torch.Tensor, near_goal: torch.Tensor,
                    needs_open: torch.Tensor, near_container: torch.Tensor) -> torch.Tensor:
    """(N,) bool inputs → (N, 4) float relevance weights."""
    n = holding_target.shape[0]
    w = torch.zeros((n, len(SUBSKILLS)), dtype=torch.float32, device=holding_target.device)
    place = holding_target & near_goal
    open_ = ~holding_target & needs_open & near_container
    pick = ~holding_target & ~needs_open & near_object
    navigate = ~(place | open_ | pick)
    w[:, PLACE] = place.float()
    w[:, OPEN] = open_.float()
    w[:, PICK] = pick.float()
    w[:, NAVIGATE] = navigate.float()
    return w
