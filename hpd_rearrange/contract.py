"""The contract between environments and learners, with no simulator behind it.

Environments (the ManiSkill tasks, the toy envs), the learners and the evaluator all agree on
these: the task ids (index into `TASK_NAMES`; sub-skills are 1..4), the action's size and its
grasp dimension, and the state observation's keys and sizes. Everything here is plain Python so
that `algos/` and `policy/` never import the simulator package.
"""

from __future__ import annotations

TASK_NAMES = ("main", "navigate", "pick", "place", "open")  # task id = index
SUBSKILLS = TASK_NAMES[1:]
# The map-based system's tasks (hpd_rearrange/mapmm): "main" is its Task 1 or Task 2.
MAPMM_TASK_NAMES = ("main", "navigate", "avoid", "pick", "place", "open")
MAPMM_SUBSKILLS = MAPMM_TASK_NAMES[1:]
# Step budget of each task's episodes (the main task's is the paper's 1500).
TASK_HORIZONS = {"main": 1500, "navigate": 500, "pick": 300, "place": 300, "open": 300}

ACTION_DIM = 10  # 7 arm joint deltas, 2 base (forward, yaw rate), 1 grasp
GRASP_DIM = 9
# The grasp dimension grasps above +GRASP_THRESHOLD, releases below −GRASP_THRESHOLD and changes
# nothing in between. A dead zone rather than the sign: under a Gaussian policy the sign flips
# whenever the sample crosses 0, so an object held at mean 0.8 with std 1 would be dropped in 21%
# of steps; with the dead zone and std 0.3 in 1e-5 of them.
GRASP_THRESHOLD = 0.5

# State observation entries (every obs_mode has them; depth mode adds head_depth / arm_depth).
STATE_SHAPES = {"joint": 7, "ee_pos": 3, "is_holding": 1, "obj_start": 6, "goal": 6, "task_id": len(TASK_NAMES)}
DEPTH_KEYS = ("head_depth", "arm_depth")
# Optional privileged entry (`waypoint_obs=True`): the shortest path's point ~1 m ahead toward
# where the base must go next, in the base frame (x, y), and the geodesic distance left.
WAYPOINT_KEY = "waypoint"
WAYPOINT_DIM = 3
