"""The benchmark tasks: the main rearrangement task and its four sub-skills.

All share the observation and action spaces (`base.py`, `robot.py`) and the episodes; they differ
in start state, reward and success. Distance changes are clipped to ±`MAX_DELTA` per step, so every
reward below is bounded (|r| ≤ 13 per step for the main task).

No loop farms reward. The *kind* column says why: **P** a potential difference Φ(s') − Φ(s) (a
closed loop of states earns nothing; "within a stage" means the term is paid only while the stage —
holding or not — is the same at both ends of the step, so a stage change pays nothing), **1** paid at
most once per episode, **−** a penalty, **T** paid when the episode ends, **c** a per-step cost.

**Main task** `HPDRearrange-v0` — start: the episode's robot start, arm at rest, every container
closed. Success: the target within 15 cm of its goal and not held (ends the episode). Budget 1500.

| term | value | when | kind |
|---|---|---|---|
| approach | 1 × decrease of (geodesic base→object distance + gripper→object distance), the object where it lies | not holding the target | P within a stage |
| carry | 1 × decrease of (geodesic base→goal distance + object→goal distance) | holding the target | P within a stage |
| pick | +1 | the first time in the episode the target is held | 1 |
| drop | −1 | the target is released more than 15 cm from its goal | − |
| place | +1 | success | T |
| success | +10 | success | T |
| open_progress | 2 × increase of the container's open fraction | hard episodes, until it is opened | P |
| open_bonus | +1 | hard episodes, the first time the container is open | 1 |
| collision | −0.01 | a step in which the base or the arm touches the scene | c |
| slack | −0.005 | every step | c |

The geodesic distances are to the free cells from which the base can reach the point
(`navigation.standing_cells`, 0.95 m), along the apartment's grid (walls, closed furniture):
straight-line distances pulled the base into walls between rooms.

SPD's prior reward R (`info["prior_reward"]`) is this reward without `open_progress` and
`open_bonus`: the terms an easy-episode policy never met. On easy episodes R equals the reward; on
hard ones the new task's reward is R + (open terms), so R⁺ = reward − ω·R.

**navigate** `HPDNavigate-v0` — start: a random free base pose in the apartment (the episode's
robot start or another free cell of the same connected free space), holding the target in half of
the starts. Target: the goal if holding, else the object's start. Success: the base centre within
`STANDING_REACH` (0.95 m) of the target, horizontally, and facing it within 0.5 rad. Budget 500.

| term | value | when | kind |
|---|---|---|---|
| progress | 1 × decrease of the geodesic (grid) distance to a standing cell | always | P |
| heading | change of Φ = 0.5 × cos(heading error) within 1.5 m of the target, 0 beyond | always | P |
| success | +10 | success | T |
| collision, slack | −0.01, −0.005 | as above | c |

**pick** `HPDPick-v0` — start: base on a free cell within 0.95 m of the target facing it (±0.25
rad; 1.2 or 1.5 m if an opened drawer or door leaves no closer cell), arm at rest; in hard episodes
the container is already fully open. Success: holding the target lifted ≥ 5 cm above its start
height. Budget 300.

| term | value | when | kind |
|---|---|---|---|
| approach | 2 × decrease of gripper→object distance | not holding the target | P within a stage |
| grasp | +2 | the first time in the episode the target is grasped | 1 |
| lift | change of Φ = 2 × the height gain (0 to 5 cm) while held, 0 when not held | always | P |
| wrong_grasp | −1 | another object is grasped | − |
| drop | −2 | the target is released | − |
| success | +10 | success | T |
| collision, slack | −0.01, −0.005 | as above | c |

**place** `HPDPlace-v0` — start: base on a free cell within 0.95 m of the goal facing it, the
target held in the gripper. Success: the target within 15 cm of the goal, released. Failure (ends
the episode): released farther away. Budget 300.

| term | value | when | kind |
|---|---|---|---|
| carry | 2 × decrease of object→goal distance | holding the target | P (the episode ends on release) |
| place | +5 | success | T |
| drop | −2 | failure | T |
| success | +10 | success | T |
| collision, slack | −0.01, −0.005 | as above | c |

**open** `HPDOpen-v0` — start: base on a free cell within 0.95 m of a closed drawer's or the
fridge door's handle, facing it; the container is the episode's in hard episodes, otherwise a
drawer or fridge of the same scene. Success: the joint past 0.9 (drawer) / 0.75 (fridge door) of
its range (ManiSkill-HAB's thresholds). Budget 300.

| term | value | when | kind |
|---|---|---|---|
| approach | 1 × decrease of gripper→handle distance | not holding the handle | P within a stage |
| handle | +2 | the first time in the episode the handle is grasped | 1 |
| open_progress | 10 × increase of the open fraction | always | P |
| success | +10 | success | T |
| collision, slack | −0.01, −0.005 | as above | c |

The privileged `waypoint` observation (`waypoint_obs=True`) heads for the object's standing cells
(not holding the target) or the goal's (holding it); the open skill's, for the handle's.
"""

from __future__ import annotations

import math

import numpy as np
import sapien
import torch

from ..contract import TASK_HORIZONS
from ..scenes.builder import link_open_aabb
from .base import OPEN_FRACTION, SUCCESS_RADIUS, TaskEnvBase
from .frames import wrap_angle
from .navigation import STANDING_REACH, GeodesicField, cell_centers, standing_cells
from .robot import ARM_CARRY, ARM_REST

MAX_DELTA = 0.2  # clip per-step distance changes (an attach can jump the object)
GEO_CAP = 50.0  # metres: a geodesic distance where no path exists
LIFT_TARGET = 0.05
# Start states put the base within this distance of what it works on; if no free cell is that
# close (e.g. an opened drawer takes the spot), the next, larger distance is tried.
START_REACHES = (STANDING_REACH, 1.2, 1.5)
CARRY_OFFSET = sapien.Pose([0.06, 0.0, 0.0])  # a held object's pose in the gripper frame at start


def _delta(prev: torch.Tensor, now: torch.Tensor) -> torch.Tensor:
    return (prev - now).clamp(-MAX_DELTA, MAX_DELTA)


def _newly(flags_before: dict, flags: dict, key: str) -> torch.Tensor:
    return (flags[key] & ~flags_before[key]).float()


def _heading_potential(s: dict) -> torch.Tensor:
    """navigate: 0.5·cos(heading error) within 1.5 m of the target, else 0 (a potential: turning
    away and back, or leaving and re-entering the disc, earns nothing)."""
    return torch.where(s["nav_dist"] <= 1.5, 0.5 * torch.cos(s["nav_heading"]), 0.0)


def _lift_potential(s: dict) -> torch.Tensor:
    """pick: 2 × the target's height gain (up to the 5 cm success height) while it is held."""
    return torch.where(s["holding_target"], 2.0 * s["lift"].clamp(0.0, LIFT_TARGET), 0.0)


class MainTask(TaskEnvBase):
    TASK = "main"
    HORIZON = TASK_HORIZONS["main"]
    PRIOR_EXCLUDED_TERMS = ("open_progress", "open_bonus")

    def _task_state(self, s):
        # Base-level distances are geodesic (around walls and furniture), arm-level ones straight.
        xy = s["base_xy"].tolist()
        geo = {name: torch.tensor([self.target_field(i, name).distance(x, y) for i, (x, y) in enumerate(xy)],
                                  device=self.device) for name in ("object", "goal")}
        return {"reach_obj": torch.nan_to_num(geo["object"], posinf=GEO_CAP) + s["d_ee_obj"],
                "reach_goal": torch.nan_to_num(geo["goal"], posinf=GEO_CAP) + s["d_obj_goal"]}

    def _reward_terms(self, s, prev, info):
        hold, was = s["holding_target"], prev["holding_target"]
        fb, f = self._flags_before, self._flags
        success = info["success"].float()
        at_goal = s["d_obj_goal"] <= SUCCESS_RADIUS
        hard_unopened = self.is_hard & ~fb["opened"]
        return dict(
            approach=torch.where(~hold & ~was, _delta(prev["reach_obj"], s["reach_obj"]), 0.0),
            carry=torch.where(hold & was, _delta(prev["reach_goal"], s["reach_goal"]), 0.0),
            pick=_newly(fb, f, "picked"),
            drop=-1.0 * (self._events["released_target"] & ~at_goal).float(),
            place=success,
            success=10.0 * success,
            open_progress=torch.where(hard_unopened, 2.0 * (s["open_frac"] - prev["open_frac"]).clamp(-0.2, 0.2), 0.0),
            open_bonus=_newly(fb, f, "opened"),
        )


class SubSkillBase(TaskEnvBase):
    """Shared helpers for sub-skill start states: standing poses near a point."""

    def _rng(self, i: int):
        return self._batched_episode_rng[i]

    def _stand_near(self, i: int, point, extra_obstacles=()) -> tuple[float, float, float]:
        """A free base pose near `point` facing it (±0.25 rad), in the robot start's free-space component."""
        spec = self.spec[i]
        grid = self.grid(spec) if not extra_obstacles else _grid_with(spec, extra_obstacles)
        x0, y0, _ = self.ep[i].robot_start
        main = self.grid(spec).labels
        label = self.grid(spec).component(x0, y0)
        for reach in START_REACHES:
            cells = standing_cells(grid, point, reach=reach)
            cells = cells[main[cells[:, 0], cells[:, 1]] == label] if len(cells) else cells
            if len(cells):
                break
        else:
            raise RuntimeError(f"episode {self.ep[i].episode_id}: no free standing cell within "
                               f"{START_REACHES[-1]} m of {point}")
        rng = self._rng(i)
        x, y = cell_centers(grid, cells[[rng.randint(len(cells))]])[0]
        yaw = math.atan2(point[1] - y, point[0] - x) + rng.uniform(-0.25, 0.25)
        return (float(x), float(y), float(yaw))

    def _start_arm(self, i: int):
        return ARM_CARRY if self._holds_at_start(i) else ARM_REST

    def _holds_at_start(self, i: int) -> bool:
        return False

    def _hold_target_at_start(self, i: int) -> None:
        g = self._grasp[i]
        target = next(item for item in g.graspables if item.name == "target")
        g.place_in_gripper(target, CARRY_OFFSET)


def _grid_with(spec, extra_obstacles):
    from ..scenes.occupancy import OccupancyGrid

    return OccupancyGrid(spec, extra_obstacles=extra_obstacles)


class NavigateTask(SubSkillBase):
    TASK = "navigate"
    HORIZON = TASK_HORIZONS["navigate"]

    def _start_base(self, i):
        rng = self._rng(i)
        self._nav_holding = getattr(self, "_nav_holding", {})
        self._nav_holding[i] = bool(rng.rand() < 0.5)
        if rng.rand() < 0.5:
            return tuple(self.ep[i].robot_start)
        spec = self.spec[i]
        grid = self.grid(spec)
        x0, y0, _ = self.ep[i].robot_start
        ok = np.argwhere((grid.labels == grid.component(x0, y0)) & (grid.clearance >= 0.35))
        x, y = grid.center(*ok[rng.randint(len(ok))])
        return (float(x), float(y), float(rng.uniform(-math.pi, math.pi)))

    def _holds_at_start(self, i):
        return self._nav_holding[i]

    def _task_initialize(self, env_idx):
        n = self.num_envs
        if not hasattr(self, "_nav_target") or self._nav_target.shape[0] != n:
            self._nav_target = torch.zeros((n, 3), device=self.device)
            self._fields = [None] * n
        for i in env_idx.tolist():
            if self._nav_holding[i]:
                self._hold_target_at_start(i)
                point = self.goal_pos[i]
            else:
                point = self.obj_start_pos[i]
            self._nav_target[i] = point
            grid = self.grid(self.spec[i])
            self._fields[i] = GeodesicField(grid, standing_cells(grid, point.tolist()), self.grid_graph(self.spec[i]))

    def _nav_state(self, s):
        to = self._nav_target[:, :2] - s["base_xy"]
        dist = torch.linalg.norm(to, dim=-1)
        heading = wrap_angle(torch.atan2(to[:, 1], to[:, 0]) - s["base_yaw"])
        geo = torch.tensor([f.distance(float(x), float(y)) for f, (x, y) in zip(self._fields, s["base_xy"].tolist(), strict=True)],
                           device=self.device)
        return dist, heading, geo

    def _task_state(self, s):
        dist, heading, geo = self._nav_state(s)
        return {"nav_dist": dist, "nav_heading": heading, "nav_geo": torch.nan_to_num(geo, posinf=50.0)}

    def _success_fail(self, s):
        success = (s["nav_dist"] <= STANDING_REACH) & (s["nav_heading"].abs() <= 0.5)
        return success, torch.zeros_like(success)

    def _reward_terms(self, s, prev, info):
        return dict(
            progress=_delta(prev["nav_geo"], s["nav_geo"]),
            heading=_heading_potential(s) - _heading_potential(prev),
            success=10.0 * info["success"].float(),
        )


class PickTask(SubSkillBase):
    TASK = "pick"
    HORIZON = TASK_HORIZONS["pick"]

    def _opened_obstacles(self, i):
        c = self.ep[i].container
        if c is None:
            return ()
        rec = self.spec[i].receptacle(c.receptacle)
        return (link_open_aabb(rec, c.link, rec.link(c.link).joint.limits[1]),)

    def _start_base(self, i):
        return self._stand_near(i, self.ep[i].target.pose[:2], self._opened_obstacles(i))

    def _task_initialize(self, env_idx):
        for i in env_idx.tolist():
            c = self._container[i]
            if c is None:
                continue
            # Hard episode: the container starts fully open; a drawer carries the target out with it.
            q = c["art"].get_qpos()
            q[:, c["index"]] = c["upper"]
            c["art"].set_qpos(q)
            if c["kind"] == "drawer_cabinet":
                yaw = self.spec[i].receptacle(c["rid"]).pose[2]
                shift = torch.tensor([c["upper"] * math.cos(yaw), c["upper"] * math.sin(yaw), 0.0], device=self.device)
                actor = self._objects[i]["target"]
                raw = actor.pose.raw_pose[0].clone()
                raw[:3] += shift
                actor.set_pose(sapien.Pose(raw[:3].tolist(), raw[3:].tolist()))
                self.obj_start_pos[i] = raw[:3]  # this skill's episode starts with the object here

    def _task_state(self, s):
        return {"lift": s["obj"][:, 2] - self.obj_start_pos[:, 2]}

    def _success_fail(self, s):
        success = s["holding_target"] & (s["lift"] >= LIFT_TARGET)
        return success, torch.zeros_like(success)

    def _reward_terms(self, s, prev, info):
        hold, was = s["holding_target"], prev["holding_target"]
        ev = self._events
        return dict(
            approach=torch.where(~hold & ~was, 2.0 * _delta(prev["d_ee_obj"], s["d_ee_obj"]), 0.0),
            grasp=2.0 * _newly(self._flags_before, self._flags, "picked"),
            lift=_lift_potential(s) - _lift_potential(prev),
            wrong_grasp=-1.0 * ev["grasped_other"].float(),
            drop=-2.0 * ev["released_target"].float(),
            success=10.0 * info["success"].float(),
        )


class PlaceTask(SubSkillBase):
    TASK = "place"
    HORIZON = TASK_HORIZONS["place"]

    def _start_base(self, i):
        return self._stand_near(i, self.ep[i].goal.position[:2])

    def _holds_at_start(self, i):
        return True

    def _task_initialize(self, env_idx):
        for i in env_idx.tolist():
            self._hold_target_at_start(i)

    def _success_fail(self, s):
        released = ~s["holding_target"]
        at_goal = s["d_obj_goal"] <= SUCCESS_RADIUS
        return released & at_goal, released & ~at_goal

    def _reward_terms(self, s, prev, info):
        hold, was = s["holding_target"], prev["holding_target"]
        success = info["success"].float()
        return dict(
            carry=torch.where(hold & was, 2.0 * _delta(prev["d_obj_goal"], s["d_obj_goal"]), 0.0),
            place=5.0 * success,
            drop=-2.0 * info["fail"].float(),
            success=10.0 * success,
        )


class OpenTask(SubSkillBase):
    TASK = "open"
    HORIZON = TASK_HORIZONS["open"]

    def _pick_joint(self, i):
        """The container to open: the episode's (hard), else a drawer or door of the scene."""
        c = self.ep[i].container
        if c is not None:
            return c.receptacle, c.link
        options = [(r.id, lk.name) for r in self.spec[i].receptacles for lk in r.links
                   if any(s.link == lk.name or (r.kind == "fridge" and s.enclosed) for s in r.surfaces)]
        return options[self._rng(i).randint(len(options))]

    def _start_base(self, i):
        rid, link = self._pick_joint(i)
        self._open_choice = getattr(self, "_open_choice", {})
        self._open_choice[i] = (rid, link)
        handle = self.spec[i].receptacle(rid).to_world(self.spec[i].receptacle(rid).link(link).handle.center)
        return self._stand_near(i, handle[:2])

    def _task_initialize(self, env_idx):
        # The open skill tracks its chosen joint as "the container" (fraction, handle point).
        if not hasattr(self, "_handle_paid") or self._handle_paid.shape[0] != self.num_envs:
            self._handle_paid = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        for i in env_idx.tolist():
            self._container[i] = self._joint_info(i, *self._open_choice[i])
            self._handle_paid[i] = False

    def _target_point(self, i, name):
        if name == "handle":
            return self._container[i]["handle"].tolist()
        return super()._target_point(i, name)

    def _current_base_target(self, s):
        return ["handle"] * self.num_envs

    def _task_state(self, s):
        return {"d_ee_handle": torch.linalg.norm(s["tcp"] - self._handle_points(), dim=-1)}

    def _success_fail(self, s):
        thresh = torch.tensor([OPEN_FRACTION[c["kind"]] for c in self._container], device=self.device)
        success = s["open_frac"] >= thresh
        return success, torch.zeros_like(success)

    def _handle_points(self) -> torch.Tensor:
        """Current world position of each env's handle (it moves with the drawer/door)."""
        pts = []
        for i, c in enumerate(self._container):
            item = next(g for g in self._grasp[i].graspables if g.kind == "handle" and g.receptacle == c["rid"] and g.link == c["link"])
            pts.append(item.reference_point().to(self.device))
        return torch.stack(pts)

    def _reward_terms(self, s, prev, info):
        holding_handle = s["holding_handle"]
        first_grasp = self._events["grasped_handle"] & ~self._handle_paid  # paid once per episode
        self._handle_paid |= self._events["grasped_handle"]
        return dict(
            approach=torch.where(~holding_handle & ~prev["holding_handle"], _delta(prev["d_ee_handle"], s["d_ee_handle"]), 0.0),
            handle=2.0 * first_grasp.float(),
            open_progress=10.0 * (s["open_frac"] - prev["open_frac"]).clamp(-0.2, 0.2),
            success=10.0 * info["success"].float(),
        )


TASK_CLASSES = {"main": MainTask, "navigate": NavigateTask, "pick": PickTask, "place": PlaceTask, "open": OpenTask}
