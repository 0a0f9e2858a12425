"""TaskEnvBase: the ManiSkill task base shared by the main task and the four sub-skills.

It reads like a ManiSkill task file: `_load_scene` (the episode's apartment and objects),
`_initialize_episode` (the start state), `evaluate` (task state → success, stage flags,
relevance), `get_obs` and the dense reward. The speed-path overrides of ManiSkill (pooled scene
changes, direct depth cameras) live in `fast_scene.FastCpuScene`, frame maths in `frames.py`.

One reset = one episode of an episode file: its apartment (SceneSpec) is built in SAPIEN, its
objects spawned, and the task's start state set (the main task starts at the episode's robot
start; each sub-skill derives its own start from the same episode, see `tasks.py`). Subclasses
define the start state, the reward terms, success and failure.

Observation (dict of float32 tensors, batch-first; no privileged relevance in it):

| key | shape | meaning |
|---|---|---|
| head_depth, arm_depth | (1, S, S) | depth images in metres, clipped to [near, far] (`depth` mode only) |
| joint | (7,) | arm joint positions, rad |
| ee_pos | (3,) | gripper position in the base frame |
| is_holding | (1,) | 1 while the gripper holds anything (object or handle) |
| obj_start | (6,) | target's start position in the base frame, then in the gripper frame |
| goal | (6,) | goal position in the base frame, then in the gripper frame |
| task_id | (5,) | one-hot over (main, navigate, pick, place, open) |

`info` per step: `success`, `fail`, stage flags `reached_object, opened, picked, reached_goal,
placed` (latched within the episode), `drops`, `base_collisions`, `arm_collisions` (step counts),
`relevance` (stage oracle, main task only), `reward_terms` (each term of the reward),
`prior_reward` (the reward without the terms a prior easy-task policy never saw; SPD's R), and
`task_index`.

Simulation: 100 Hz physics, 20 Hz control (ManiSkill defaults). The time limit is applied here
(truncation at `horizon` steps) rather than by a wrapper.
"""

from __future__ import annotations

import functools
import math
from collections import OrderedDict

import numpy as np
import sapien
import torch
from mani_skill.agents.robots.fetch.fetch import FETCH_BASE_COLLISION_BIT, FETCH_WHEELS_COLLISION_BIT
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.structs import Actor

from ..contract import ACTION_DIM, GRASP_DIM, GRASP_THRESHOLD, TASK_HORIZONS, TASK_NAMES, WAYPOINT_KEY
from ..episodes.schema import EpisodeSpec
from ..scenes.builder import build_object, build_structure, joint_frame
from ..scenes.objects import OBJECT_KINDS
from ..scenes.occupancy import OccupancyGrid
from ..scenes.spec import SceneSpec
from ..scenes.store import SceneStore, default_store
from .episode_source import episode_dataset, resolve_episodes
from .fast_scene import FastCpuScene
from .frames import to_frame_many, wrap_angle, yaw_of
from .grasp import Graspable, MagicGrasp
from .navigation import STANDING_REACH, GeodesicField, grid_graph, standing_cells
from .privileged import PrivilegedView
from .render_assets import DEFAULT_MAX_FACES, fetch_render_urdf
from .robot import ARM_JOINTS, ARM_REST, FetchHPD, camera_shader_config, rest_qpos
from .stage import stage_relevance

# Reset options: ours (episode_index) and ManiSkill's own.
RESET_OPTION_KEYS = frozenset({"episode_index", "env_idx", "reconfigure", "reset_to_env_states"})
FIELD_CACHE = 64  # geodesic fields kept per env (a field is ~0.1 MB; building one takes ~2 ms)
WAYPOINT_MAX_DIST = 30.0  # metres: the waypoint's distance entry where no path exists
SUCCESS_RADIUS = 0.15  # metres, object centre → goal
OPEN_FRACTION = {"drawer_cabinet": 0.9, "fridge": 0.75}  # open-skill success, of the joint range
FACING_TOLERANCE = 0.5  # rad, navigate success: base heading vs direction to the target
BASE_LINKS = ("base_link", "torso_fixed_link", "l_wheel_link", "r_wheel_link", "torso_lift_link")
ARM_LINKS = ("shoulder_pan_link", "shoulder_lift_link", "upperarm_roll_link", "elbow_flex_link",
             "forearm_roll_link", "wrist_flex_link", "wrist_roll_link")
COLLISION_IMPULSE = 1e-3  # N·s per physics step; smaller contacts are resting touches


def _entity_name(obj) -> str:
    """Entity name of a ManiSkill sub-object (an entity, or a PhysX component of one)."""
    return obj.name if isinstance(obj, sapien.Entity) else obj.entity.name


class TaskEnvBase(FastCpuScene):
    SUPPORTED_ROBOTS = None
    SUPPORTED_OBS_MODES = ("state", "depth")
    SUPPORTED_REWARD_MODES = ("dense", "sparse", "none")
    TASK = "main"
    HORIZON = TASK_HORIZONS["main"]
    PRIOR_EXCLUDED_TERMS: tuple[str, ...] = ()  # reward terms the prior (easy) task does not have

    def __init__(self, *args, episodes: str = "train", difficulty: str | None = None, episode_order: str = "sample",
                 grasp_mode: str = "magic", camera_size: int = 128, horizon: int | None = None,
                 scene_store: SceneStore | None = None, obs_mode: str = "state", robot_uids=None,
                 render_mesh: str = "decimated", render_max_faces: int = DEFAULT_MAX_FACES,
                 camera_shader: str = "depth", waypoint_obs: bool = False, **kwargs):
        if grasp_mode not in ("magic", "physical"):
            raise ValueError(f"grasp_mode must be 'magic' or 'physical', got {grasp_mode!r}")
        if episode_order not in ("sample", "sequential"):
            raise ValueError(f"episode_order must be 'sample' or 'sequential', got {episode_order!r}")
        if difficulty not in (None, "easy", "hard"):
            raise ValueError(f"difficulty must be None, 'easy' or 'hard', got {difficulty!r}")
        if isinstance(camera_size, bool) or not isinstance(camera_size, int) or camera_size < 1:
            raise ValueError(f"camera_size must be a positive number of pixels, got {camera_size!r}")
        if horizon is not None and (isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1):
            raise ValueError(f"horizon must be a positive number of steps or None, got {horizon!r}")
        self._closed = False
        self.episode_path = resolve_episodes(episodes)
        dataset = episode_dataset(self.episode_path)
        self.episodes: list[EpisodeSpec] = self._usable(dataset.select(difficulty))
        if not self.episodes:
            raise ValueError(f"{self.episode_path}: no {difficulty or ''} episodes usable by task {self.TASK!r}")
        self.difficulty = difficulty
        self.episode_order = episode_order
        self.grasp_mode = grasp_mode
        self.horizon = int(horizon or self.HORIZON)
        self.store = scene_store or default_store()
        self.task_index = TASK_NAMES.index(self.TASK)
        self._cursor = 0
        self._grids: dict[str, OccupancyGrid] = {}
        self._graphs: dict[str, tuple] = {}
        self._field_cache: OrderedDict = OrderedDict()  # (scene, x, y) → GeodesicField, LRU
        self.waypoint_obs = bool(waypoint_obs)
        # A per-env agent class carries the camera settings: no class-level state is shared between envs.
        # The robot's visual meshes are render-only: simplified ones cut the CPU render cost ~10×
        # (see render_assets.py); collision shapes, and so physics, are the same in every mode.
        self.render_mesh = render_mesh
        camera_shader_config(camera_shader)  # validates the name now rather than at the first reset
        agent_cls = type(f"FetchHPD_{camera_size}", (FetchHPD,),
                         {"camera_size": camera_size, "with_cameras": obs_mode == "depth",
                          "camera_shader": camera_shader,
                          "urdf_path": fetch_render_urdf(render_mesh, render_max_faces)})
        super().__init__(*args, obs_mode=obs_mode, robot_uids=robot_uids or agent_cls, reconfiguration_freq=1, **kwargs)

    # ------------------------------------------------------------------------------------------
    # episodes and scene

    def _usable(self, episodes: list[EpisodeSpec]) -> list[EpisodeSpec]:
        """Episodes this task can start from (all of them, unless a sub-skill says otherwise)."""
        return episodes

    @property
    def num_episodes(self) -> int:
        return len(self.episodes)

    def _choose_episode(self, env_i: int, options: dict) -> int:
        forced = options.get("episode_index")
        if forced is not None:
            k = forced[env_i] if isinstance(forced, (list, tuple)) else forced
            if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
                raise TypeError(f"reset option episode_index must be an int (or one per sub-scene), got {k!r}")
            k = int(k)
            if not 0 <= k < len(self.episodes):
                raise IndexError(f"episode_index {k} is out of range: {self.episode_path} holds "
                                 f"{len(self.episodes)} {self.difficulty or ''} episodes for task {self.TASK!r}")
            return k
        if self.episode_order == "sequential":
            k = self._cursor % len(self.episodes)
            self._cursor += 1
            return k
        return int(self._batched_episode_rng[env_i].randint(len(self.episodes)))

    def grid(self, spec: SceneSpec) -> OccupancyGrid:
        if spec.scene_id not in self._grids:
            self._grids[spec.scene_id] = OccupancyGrid(spec)
        return self._grids[spec.scene_id]

    def grid_graph(self, spec: SceneSpec):
        """The free-cell graph of the scene's grid (for geodesic fields), built once per scene."""
        if spec.scene_id not in self._graphs:
            self._graphs[spec.scene_id] = grid_graph(self.grid(spec))
        return self._graphs[spec.scene_id]

    def geodesic_field(self, spec: SceneSpec, point) -> GeodesicField:
        """Geodesic distances (closed receptacles) to the cells the base can work at `point` from."""
        grid = self.grid(spec)
        # Keyed by the grid cell of the point: a resting object keeps its field, a few cm of settling too.
        key = (spec.scene_id, round(float(point[0]) / grid.resolution), round(float(point[1]) / grid.resolution))
        field = self._field_cache.pop(key, None)
        if field is None:
            field = GeodesicField(grid, standing_cells(grid, (float(point[0]), float(point[1]))), self.grid_graph(spec))
        self._field_cache[key] = field
        while len(self._field_cache) > FIELD_CACHE:
            self._field_cache.popitem(last=False)
        return field

    def _target_point(self, i: int, name: str) -> list[float]:
        """Where env i's base target `name` is now: the object where it lies, or the goal."""
        if name == "object":
            return self.target.pose.p[i].tolist()
        if name == "goal":
            return self.goal_pos[i].tolist()
        raise KeyError(f"{self.TASK} task has no base target {name!r}")

    def target_field(self, i: int, name: str) -> GeodesicField:
        """The geodesic field of env i's base target `name` (built on first use, then cached)."""
        return self.geodesic_field(self.spec[i], self._target_point(i, name))

    def _current_base_target(self, s: dict) -> list[str]:
        """Per env, which base target (`_target_point`) the base heads for now: the goal while the target is
        held, else the object."""
        return ["goal" if h else "object" for h in s["holding_target"].tolist()]

    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose())

    def _load_scene(self, options: dict):
        n = self.num_envs
        self.episode_ids = [self._choose_episode(i, options) for i in range(n)]
        self.ep = [self.episodes[k] for k in self.episode_ids]
        self.spec = [self.store.get(e.scene_id, e.scene_hash) for e in self.ep]
        self._arts, self._objects, self._graspables, targets = [], [], [], []
        for i, (ep, spec) in enumerate(zip(self.ep, self.spec, strict=True)):
            idxs = [i] if n > 1 else None
            built, handles = self._pooled(("apartment", spec.scene_id, ep.scene_hash),
                                          functools.partial(self._build_apartment, spec, i, idxs))
            objects = {}
            for obj in ep.objects:
                objects[obj.name] = self._pooled(("object", obj.name, obj.kind),
                                                 functools.partial(self._build_object, obj, i, idxs))
            self._arts.append(built.articulations)
            self._objects.append(objects)
            targets.append(objects["target"])
            graspables = [Graspable(name, "object", actor, sapien.Pose()) for name, actor in objects.items()]
            self._graspables.append(graspables + handles)
        self.target: Actor = Actor.merge(targets, "target") if n > 1 else targets[0]
        dev = self.device
        self.goal_pos = torch.tensor([e.goal.position for e in self.ep], dtype=torch.float32, device=dev)
        self.obj_start_pos = torch.tensor([e.target.pose[:3] for e in self.ep], dtype=torch.float32, device=dev)
        self.is_hard = torch.tensor([e.container is not None for e in self.ep], device=dev)
        self._container = [self._container_info(i) for i in range(n)]

    def _build_apartment(self, spec: SceneSpec, i: int, idxs):
        """Walls, floor and receptacles of env i: (their actors/articulations, (built, handle graspables))."""
        built = build_structure(self.scene, spec, name_prefix=f"e{i}_", scene_idxs=idxs)
        # Fetch's wheels and base slide on the floor only if the floor ignores their collision bits.
        for bit in (FETCH_WHEELS_COLLISION_BIT, FETCH_BASE_COLLISION_BIT):
            built.static["floor"].set_collision_group_bit(group=2, bit_idx=bit, bit=1)
        handles = []
        for rid, art in built.articulations.items():
            rec = spec.receptacle(rid)
            joints = {j.name: j for j in art.get_active_joints()}
            for lk in rec.links:
                link = art.links_map[f"{rid}_{lk.name}"]
                offset = joint_frame(lk).inv() * sapien.Pose(list(lk.handle.center))
                yaw = rec.pose[2]
                ax, ay, az = lk.joint.axis
                axis = (math.cos(yaw) * ax - math.sin(yaw) * ay, math.sin(yaw) * ax + math.cos(yaw) * ay, az)
                handles.append(Graspable(
                    f"{rid}/{lk.name}", "handle", link, offset, rid, lk.name,
                    joint=joints[f"{rid}_{lk.name}_joint"], joint_type=lk.joint.type, axis=axis,
                    hinge=rec.to_world(lk.joint.origin), limits=tuple(lk.joint.limits)))
        return [*built.static.values(), *built.articulations.values()], (built, handles)

    def _build_object(self, obj, i: int, idxs):
        p = obj.pose
        actor = build_object(self.scene, OBJECT_KINDS[obj.kind], f"e{i}_{obj.name}",
                             sapien.Pose(list(p[:3]), list(p[3:])), scene_idxs=idxs)
        return [actor], actor

    def _container_info(self, i: int):
        """(articulation, joint index, kind, upper limit, handle world point at q=0) of the env's container."""
        c = self.ep[i].container
        if c is None:
            return None
        return self._joint_info(i, c.receptacle, c.link)

    def _joint_info(self, i: int, rid: str, link_name: str):
        art = self._arts[i][rid]
        rec = self.spec[i].receptacle(rid)
        names = [j.name for j in art.get_active_joints()]
        j = names.index(f"{rid}_{link_name}_joint")
        lk = rec.link(link_name)
        handle = rec.to_world(lk.handle.center)
        return dict(art=art, index=j, kind=rec.kind, upper=lk.joint.limits[1], rid=rid, link=link_name,
                    handle=torch.tensor(handle, dtype=torch.float32, device=self.device))

    def _release_held(self) -> None:
        for g in self._grasp:  # a held object's joint goes before the object does
            g.release()

    def _after_reconfigure(self, options):
        self._setup_depth_cameras()
        self._grasp = [MagicGrasp(self.agent.tcp, self._graspables[i], env_index=i, gpu=self.gpu_sim_enabled)
                       for i in range(self.num_envs)]
        # Robot links by role, as entity names (contacts report entities).
        self._base_links = [lk for lk in self.agent.robot.links if lk.name.endswith(BASE_LINKS)]
        self._arm_links = [lk for lk in self.agent.robot.links if lk.name.endswith(ARM_LINKS)]
        self._robot_entities = {_entity_name(o) for lk in self.agent.robot.links for o in lk._objs}
        self._base_entities = {_entity_name(o) for lk in self._base_links for o in lk._objs}
        self._arm_entities = {_entity_name(o) for lk in self._arm_links for o in lk._objs}
        joint_names = [j.name for j in self.agent.robot.get_active_joints()]
        self._arm_qidx = torch.tensor([joint_names.index(n) for n in ARM_JOINTS], device=self.device)

    # ------------------------------------------------------------------------------------------
    # sensors

    @property
    def _default_human_render_camera_configs(self):
        # Third-person view for videos: behind and above the robot, following it.
        # Above wall height (2.5 m), so walls never hide the robot. Without a render mode
        # (training) nothing can show it, and it would only cost time at every reset.
        if self.render_mode is None:
            return []
        pose = sapien_utils.look_at(eye=[-0.9, 0.0, 3.2], target=[0.7, 0.0, 0.4])
        return [CameraConfig("third_person", pose=pose, width=256, height=256, fov=1.2, near=0.05, far=30,
                             mount=self.agent.base_link)]

    # ------------------------------------------------------------------------------------------
    # episode start

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        with torch.device(self.device):
            for i in env_idx.tolist():
                self._grasp[i].release()
                for art in self._arts[i].values():
                    art.set_qpos(art.get_qpos() * 0)
                    art.set_qvel(art.get_qvel() * 0)
                for name, actor in self._objects[i].items():
                    p = next(o for o in self.ep[i].objects if o.name == name).pose
                    actor.set_pose(sapien.Pose(list(p[:3]), list(p[3:])))
                    actor.set_linear_velocity(torch.zeros(3))
                    actor.set_angular_velocity(torch.zeros(3))
            base = torch.tensor([self._start_base(i) for i in env_idx.tolist()], dtype=torch.float32)
            arm = torch.tensor([self._start_arm(i) for i in env_idx.tolist()], dtype=torch.float32)
            q = self.agent.robot.get_qpos().clone()
            q[env_idx] = rest_qpos(self.agent.robot, base, arm)
            self.agent.robot.set_qpos(q)
            self.agent.robot.set_qvel(self.agent.robot.get_qvel() * 0)
            self._reset_trackers(env_idx)
            self._task_initialize(env_idx)
        # The start state is final: the first observation's renders run while ManiSkill resets the
        # controllers and computes the info (nothing moves in between).
        self._begin_render()

    def reset(self, seed=None, options=None):
        self._check_open("reset")
        if options is not None:
            if not isinstance(options, dict):
                raise TypeError(f"reset options must be a dict, got {type(options).__name__}")
            unknown = sorted(set(options) - RESET_OPTION_KEYS)
            if unknown:
                raise KeyError(f"unknown reset option(s) {unknown}; known: {sorted(RESET_OPTION_KEYS)}")
        obs, info = super().reset(seed=seed, options=options)
        # Reward deltas of a new episode start from its first state.
        env_idx = (options or {}).get("env_idx")
        snap = {k: v.clone() for k, v in self._last_state.items() if isinstance(v, torch.Tensor)}
        if self._prev is None or env_idx is None or self._prev.keys() != snap.keys():
            self._prev = snap
        else:
            for k in snap:
                self._prev[k][env_idx] = snap[k][env_idx]
        return obs, info

    def _start_base(self, i: int) -> tuple[float, float, float]:
        """Base (x, y, yaw) at the episode start: the episode's robot start for the main task."""
        return tuple(self.ep[i].robot_start)

    def _start_arm(self, i: int) -> tuple[float, ...]:
        """Arm joint positions at the episode start: the tucked rest pose unless a task holds something."""
        return ARM_REST

    def _task_initialize(self, env_idx: torch.Tensor) -> None:
        """Task-specific start state after the common one (opened containers, held objects)."""

    def _reset_trackers(self, env_idx: torch.Tensor) -> None:
        n, dev = self.num_envs, self.device
        if not hasattr(self, "_flags") or self._flags["picked"].shape[0] != n:
            self._flags = {k: torch.zeros(n, dtype=torch.bool, device=dev)
                           for k in ("reached_object", "opened", "picked", "reached_goal", "placed")}
            self._counts = {k: torch.zeros(n, dtype=torch.int32, device=dev)
                            for k in ("drops", "base_collisions", "arm_collisions")}
            self._prev = None
            self._events = self._no_events()
            self._events_counted = True
        self._flags_before = {k: v.clone() for k, v in self._flags.items()}
        for v in list(self._flags.values()) + list(self._counts.values()):
            v[env_idx] = 0
        self._prev_valid = torch.zeros(n, dtype=torch.bool, device=dev)

    def _no_events(self):
        z = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        return {"grasped_target": z.clone(), "released_target": z.clone(), "grasped_other": z.clone(),
                "grasped_handle": z.clone()}

    # ------------------------------------------------------------------------------------------
    # stepping

    def _check_open(self, what: str) -> None:
        if self._closed:
            raise RuntimeError(f"{self.TASK} env: {what}() after close(); make a new env")

    def close(self):
        self._closed = True
        super().close()

    def step(self, action):
        self._check_open("step")
        action = torch.as_tensor(action, dtype=torch.float32, device=self.device)
        if action.ndim == 1:
            action = action[None]
        if action.shape != (self.num_envs, ACTION_DIM):
            raise ValueError(f"action must have shape ({self.num_envs}, {ACTION_DIM}) or ({ACTION_DIM},), "
                             f"got {tuple(action.shape)}")
        bad = ~torch.isfinite(action)
        if bad.any():
            env_i, dim = (int(v) for v in torch.nonzero(bad)[0])
            raise ValueError(f"{self.TASK} env: action has a non-finite value {float(action[env_i, dim])} "
                             f"at env {env_i}, dimension {dim}")
        action = action.clamp(-1.0, 1.0)
        self._events = self._no_events()
        self._events_counted = False
        self._flags_before = {k: v.clone() for k, v in self._flags.items()}
        self._apply_grasp(action[:, GRASP_DIM])
        ctrl = action.clone()
        # Magic grasp: fingers stay open. Physical: +1 closes (ManiSkill's Fetch gripper +1 opens).
        ctrl[:, GRASP_DIM] = 1.0 if self.grasp_mode == "magic" else -action[:, GRASP_DIM]
        obs, reward, terminated, _, info = super().step(ctrl)
        truncated = (self.elapsed_steps >= self.horizon) & ~terminated
        return obs, reward, terminated, truncated, info

    def _apply_grasp(self, command: torch.Tensor) -> None:
        """Magic grasp: command > GRASP_THRESHOLD grasps (if nothing is held), < −GRASP_THRESHOLD
        releases, anything in between keeps the state (the contract's dead zone)."""
        if self.grasp_mode != "magic":
            return
        for i in range(self.num_envs):
            g = self._grasp[i]
            if command[i] > GRASP_THRESHOLD and g.held is None:
                item = g.nearest()
                if item is not None:
                    g.attach(item)
                    key = {"object": "grasped_target" if item.name == "target" else "grasped_other",
                           "handle": "grasped_handle"}[item.kind]
                    self._events[key][i] = True
            elif command[i] < -GRASP_THRESHOLD and g.held is not None:
                item = g.release()
                if item.name == "target":
                    self._events["released_target"][i] = True
            g.drive_handle()

    def _after_control_step(self):
        if self.gpu_sim_enabled:
            for g in self._grasp:
                g.follow_kinematically()
        self._begin_render()
        self._count_collisions()

    def _count_collisions(self) -> None:
        if self.gpu_sim_enabled:
            # Net contact force on each link (the floor never touches the base: it ignores its bits).
            limit = COLLISION_IMPULSE / self.sim_timestep
            base = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
            arm = base.clone()
            for lk in self._base_links:
                base |= torch.linalg.norm(lk.get_net_contact_forces(), dim=-1) > limit
            for lk in self._arm_links:
                arm |= torch.linalg.norm(lk.get_net_contact_forces(), dim=-1) > limit
        else:
            # One pass over this physics step's contacts: robot link vs anything but itself,
            # the floor and what it holds.
            base_hit = arm_hit = False
            held = {_entity_name(g.held.body._objs[0]) for g in self._grasp if g.held is not None}
            for c in self.scene.px.get_contacts():
                a, b = (body.entity.name for body in c.bodies)
                if (a in self._robot_entities) == (b in self._robot_entities):
                    continue
                me, other = (a, b) if a in self._robot_entities else (b, a)
                if other.endswith("_floor") or other in held:
                    continue
                if sum(np.linalg.norm(p.impulse) for p in c.points) < COLLISION_IMPULSE:
                    continue
                base_hit |= me in self._base_entities
                arm_hit |= me in self._arm_entities
            base = torch.tensor([base_hit], device=self.device)
            arm = torch.tensor([arm_hit], device=self.device)
        self._step_collisions = (base, arm)
        self._counts["base_collisions"] += base.int()
        self._counts["arm_collisions"] += arm.int()

    # ------------------------------------------------------------------------------------------
    # state, evaluation, observation

    def _holding(self):
        """(holding anything, holding the target, holding a handle) as (N,) bool tensors."""
        dev = self.device
        if self.grasp_mode == "magic":
            held = [g.held for g in self._grasp]
            anything = torch.tensor([h is not None for h in held], device=dev)
            target = torch.tensor([h is not None and h.name == "target" for h in held], device=dev)
            handle = torch.tensor([h is not None and h.kind == "handle" for h in held], device=dev)
            return anything, target, handle
        target = self.agent.is_grasping(self.target)
        anything = target.clone()
        for i in range(self.num_envs):
            for name, actor in self._objects[i].items():
                if name != "target":
                    anything[i] |= bool(self.agent.is_grasping(actor)[0])
        return anything, target, torch.zeros_like(target)

    def container_fraction(self) -> torch.Tensor:
        """Open fraction in [0, 1] of each env's container (0 where there is none)."""
        out = torch.zeros(self.num_envs, dtype=torch.float32, device=self.device)
        for i, c in enumerate(self._container):
            if c is not None:
                out[i] = c["art"].get_qpos()[0 if self.num_envs == 1 else i, c["index"]] / c["upper"]
        return out

    def _state(self) -> dict:
        """Everything success, stage flags, relevance, observation and reward read, in one place."""
        base = self.agent.base_link.pose
        tcp = self.agent.tcp.pose
        obj = self.target.pose.p
        holding_any, holding_target, holding_handle = self._holding()
        yaw = yaw_of(base.q)
        to_obj = obj[:, :2] - base.p[:, :2]
        to_goal = self.goal_pos[:, :2] - base.p[:, :2]
        s = dict(base_pose=base, base_xy=base.p[:, :2], base_yaw=yaw, tcp=tcp.p, tcp_pose=tcp, obj=obj,
                 holding_any=holding_any, holding_target=holding_target, holding_handle=holding_handle,
                 d_ee_obj=torch.linalg.norm(tcp.p - obj, dim=-1), d_obj_goal=torch.linalg.norm(obj - self.goal_pos, dim=-1),
                 base_obj=torch.linalg.norm(to_obj, dim=-1), base_goal=torch.linalg.norm(to_goal, dim=-1),
                 heading_obj=wrap_angle(torch.atan2(to_obj[:, 1], to_obj[:, 0]) - yaw),
                 heading_goal=wrap_angle(torch.atan2(to_goal[:, 1], to_goal[:, 0]) - yaw),
                 open_frac=self.container_fraction())
        thresh = torch.tensor([OPEN_FRACTION[c["kind"]] if c else 1.0 for c in self._container], device=self.device)
        s["container_open"] = self.is_hard & (s["open_frac"] >= thresh)
        handles = torch.stack([c["handle"] if c else self.obj_start_pos[i] for i, c in enumerate(self._container)])
        s["base_container"] = torch.linalg.norm(handles[:, :2] - s["base_xy"], dim=-1)
        s.update(self._task_state(s))
        return s

    def _task_state(self, s: dict) -> dict[str, torch.Tensor]:
        """The task's own state entries, computed from the common ones in `s` (e.g. the
        navigate skill's geodesic distance). Success, failure and reward only read the state."""
        return {}

    def evaluate(self) -> dict:
        s = self._state()
        self._last_state = s
        ev = self._events
        f, c = self._flags, self._counts
        at_goal = s["d_obj_goal"] <= SUCCESS_RADIUS
        f["reached_object"] |= (s["base_obj"] <= STANDING_REACH)
        f["opened"] |= s["container_open"]
        f["picked"] |= s["holding_target"]
        f["reached_goal"] |= s["holding_target"] & (s["base_goal"] <= STANDING_REACH)
        if not self._events_counted:  # evaluate() may run more than once per step
            c["drops"] += (ev["released_target"] & ~at_goal).int()
            self._events_counted = True
        success, fail = self._success_fail(s)
        if self.TASK in ("main", "place"):
            f["placed"] |= success
        needs_open = self.is_hard & ~f["opened"]
        near_container = s["base_container"] <= STANDING_REACH
        relevance = stage_relevance(s["holding_target"], s["base_obj"] <= STANDING_REACH,
                                    s["base_goal"] <= STANDING_REACH, needs_open, near_container)
        if self.TASK != "main":
            relevance = relevance * 0
        info = dict(success=success, fail=fail, relevance=relevance,
                    task_index=torch.full((self.num_envs,), self.task_index, dtype=torch.long, device=self.device),
                    is_holding=s["holding_any"], open_fraction=s["open_frac"],
                    dist_obj_goal=s["d_obj_goal"], dist_ee_obj=s["d_ee_obj"])
        info.update({k: v.clone() for k, v in f.items()})
        info.update({k: v.clone() for k, v in c.items()})
        return info

    def privileged(self, i: int = 0) -> PrivilegedView:
        """Simulator state of sub-env i for scripted experts (never part of the observation)."""
        return PrivilegedView(self, i)

    def _success_fail(self, s: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """Main task: the target rests within 15 cm of its goal, released. No failure state."""
        success = (s["d_obj_goal"] <= SUCCESS_RADIUS) & ~s["holding_target"]
        return success, torch.zeros_like(success)

    def _flatten_raw_obs(self, obs):
        return obs  # our observation is always the dict above, in every obs mode

    def get_obs(self, info: dict | None = None, unflattened: bool = False):
        if info is None:
            info = self.get_info()
        s = self._last_state
        base = s["base_pose"]
        ee = s["tcp_pose"]  # nothing moves between evaluate() and here
        q = self.agent.robot.get_qpos()
        task = torch.zeros((self.num_envs, len(TASK_NAMES)), dtype=torch.float32, device=self.device)
        task[:, self.task_index] = 1.0
        # All frame changes in two batched transforms: (tcp, start, goal) → base, (start, goal) → gripper.
        in_base = to_frame_many(base, torch.stack([s["tcp"], self.obj_start_pos, self.goal_pos], dim=1)).float()
        in_ee = to_frame_many(ee, torch.stack([self.obj_start_pos, self.goal_pos], dim=1)).float()
        obs = dict(
            joint=q[:, self._arm_qidx].float(),
            ee_pos=in_base[:, 0],
            is_holding=s["holding_any"].float()[:, None],
            obj_start=torch.cat([in_base[:, 1], in_ee[:, 0]], dim=-1),
            goal=torch.cat([in_base[:, 2], in_ee[:, 1]], dim=-1),
            task_id=task,
        )
        if self.waypoint_obs:
            obs[WAYPOINT_KEY] = self._waypoints(s)
        if self.obs_mode == "depth":
            self._depth_observation(obs)
        return obs

    def _waypoints(self, s: dict) -> torch.Tensor:
        """(N, 3): the shortest path's point ~1 m ahead toward the current base target, in the base
        frame (x, y), and the geodesic distance left (privileged: from the apartment's map)."""
        rows = []
        for i, name in enumerate(self._current_base_target(s)):
            x, y = s["base_xy"][i].tolist()
            wx, wy, d = self.target_field(i, name).waypoint(x, y)
            rows.append((wx, wy, min(d, WAYPOINT_MAX_DIST)))
        w = torch.tensor(rows, dtype=torch.float32, device=self.device)
        yaw = s["base_yaw"]
        dx, dy = w[:, 0] - s["base_xy"][:, 0], w[:, 1] - s["base_xy"][:, 1]
        c, si = torch.cos(yaw), torch.sin(yaw)
        return torch.stack([c * dx + si * dy, -si * dx + c * dy, w[:, 2]], dim=-1).float()

    # ------------------------------------------------------------------------------------------
    # reward

    def compute_dense_reward(self, obs, action, info):
        s = self._last_state
        terms = self._reward_terms(s, self._prev, info)
        terms["collision"] = -0.01 * (self._step_collisions[0] | self._step_collisions[1]).float()
        terms["slack"] = torch.full((self.num_envs,), -0.005, device=self.device)
        self._prev = {k: v.clone() for k, v in s.items() if isinstance(v, torch.Tensor)}
        reward = torch.stack(list(terms.values())).sum(0)
        prior = reward - sum((terms[k] for k in self.PRIOR_EXCLUDED_TERMS if k in terms), torch.zeros_like(reward))
        info["reward_terms"] = terms
        info["prior_reward"] = prior
        return reward

    def compute_sparse_reward(self, obs, action, info):
        reward = info["success"].float()
        info["reward_terms"] = {"success": reward}
        info["prior_reward"] = reward
        return reward
