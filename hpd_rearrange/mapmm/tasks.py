"""Tasks of the map-based system: the main task (Task 1 or Task 2), the five sub-skills, their
start states and goals, the reward table and the stage oracle.

Task names (task id = index, as `hpd_rearrange.contract.TASK_NAMES` for the rearrangement
benchmark): `MAPMM_TASK_NAMES = ("main", "navigate", "avoid", "pick", "place", "open")`; `main` is
Task 1 or Task 2 (`MapMMConfig.main_task`). Sub-skills share the observation and action spaces and
differ in start state, goals and reward (all generated from the same layouts, generator.py):

| task     | layout                         | start                                   | goals                              |
|----------|--------------------------------|-----------------------------------------|------------------------------------|
| task1    | 1 room, 2–3 desks, 2–4 obstacles | random, ≥ 2 m from the pick placement | pick → place                       |
| task2    | 2 rooms + door, 2–5 obstacles  | random in room A, ≥ 1.5 m               | pick → door_grasp → door_open → place |
| navigate | 1 room, no obstacles           | ≥ 3 m from the pick placement           | pick                               |
| avoid    | 1 room, 5–7 obstacles          | ≥ 2.5 m from the pick placement         | pick                               |
| pick     | 1 room, 1–3 obstacles          | 0.8–1.6 m from the pick placement       | pick                               |
| place    | 1 room, 1–3 obstacles          | 0.8–1.6 m from the place placement      | place                              |
| open     | 2 rooms + door, 1–2 obstacles  | 1.2–2.2 m from the handle, room A       | door_grasp → door_open             |

(`MapMMConfig.open_from_grasp` > 0: that share of open resets starts instead on the grasp — the
gripper on the handle, the base 0.6–0.8 m from it — with door_open left; `MapMMVecEnv._start_at_grasp`.)

Reward (every task; N²M²'s terms plus task progress), per step:

| term            | value                                                     | source |
|-----------------|-----------------------------------------------------------|--------|
| base collision  | −10 if the footprint overlaps an occupied cell or the leaf | N²M²  |
| IK miss         | −0.5·[(d/0.1)² + (r/0.05)²], at most −10 (d: m, r: 1 − ⟨q1,q2⟩², achieved vs desired gripper) | N²M², cap ours |
| smoothness      | −0.05·‖a_t − a_{t−1}‖²                                    | N²M²   |
| goal reached    | +1 per goal                                               | ours   |
| task completed  | +10 when the last goal is reached                         | ours   |

An episode terminates when the last goal is reached (success), at 20 IK failures or 20 base
collisions (the paper's threshold, N²M²'s rule), or when the desired pose has waited 50 steps at a
goal it cannot reach (N²M²'s no-progress rule); it is truncated at its step budget (the gripper
path's length at full speed + 300 steps). `prior_reward` (for SPD's R⁺ = reward − ω·R): Task 1's reward
function on every row, i.e. the reward without what a door pays — its goals' bonuses and, on open
rows, the success that completes the door — so R = reward on rows without door goals (Task 1 and
the navigate, avoid, pick and place sub-skills) and R⁺ is the door's pay on Task 2 main and open rows.

Stage oracle w_i(s) (main rows only, one-hot over the sub-skills, never observed by the policy):
current goal door_grasp/door_open → `open` within 2.5 m of the handle; pick/place goal → `pick` /
`place` within 1.6 m of the goal's nominal base placement; otherwise `avoid` when an obstacle box is
within 1.0 m of the base centre, else `navigate`.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..contract import MAPMM_SUBSKILLS, MAPMM_TASK_NAMES

__all__ = ["FAILURE_LIMIT", "MAPMM_SUBSKILLS", "MAPMM_TASK_NAMES", "STALL_STEPS", "RewardConfig", "subskills_of"]

FAILURE_LIMIT = 20  # IK failures or base collisions that end an episode (the paper's threshold)
STALL_STEPS = 50


@dataclass
class RewardConfig:
    collision: float = 10.0
    ik_scale: float = 0.5
    ik_pos_norm: float = 0.1
    ik_rot_norm: float = 0.05
    ik_cap: float = 10.0
    smoothness: float = 0.05
    goal: float = 1.0
    success: float = 10.0


def subskills_of(main_task: str) -> tuple[str, ...]:
    """The sub-skills relevant to a main task (Task 1 has no door)."""
    return MAPMM_SUBSKILLS if main_task == "task2" else tuple(s for s in MAPMM_SUBSKILLS if s != "open")
