"""FetchHPD: ManiSkill's Fetch with the paper's 10-dim action and head/torso held still.

Action (all in [-1, 1], in this order):

| dims | part | meaning |
|---|---|---|
| 0–6 | arm | joint-position deltas of shoulder_pan … wrist_roll, ±`ARM_DELTA` rad per step at ±1 |
| 7 | base | forward velocity, ±1 m/s at ±1 |
| 8 | base | angular velocity (yaw rate), ±π rad/s at ±1 |
| 9 | grasp | > 0 grasp, < 0 release, 0 no change (magic mode; see `envs/grasp.py`); physical mode: +1 closes the fingers, −1 opens them |

Head pan/tilt and torso lift have no action: a zero-dimensional controller holds them at
`HEAD_TORSO_HOLD` (torso fully up for reach, head tilted down so the head camera sees a table top
in front of the robot). Cameras: `head_depth` on the head camera link, `arm_depth` on the gripper
(configurable size, near/far in `CAMERA_NEAR`/`CAMERA_FAR`, depth in metres), drawn by a
depth-only shader (`camera_shader_config`); the visual meshes are simplified ones by default
(`render_assets.py`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import sapien
import torch
from gymnasium import spaces
from mani_skill.agents.controllers import (
    PDBaseForwardVelControllerConfig,
    PDJointPosControllerConfig,
    PDJointPosMimicControllerConfig,
)
from mani_skill.agents.controllers.pd_joint_pos import PDJointPosController
from mani_skill.agents.registration import register_agent
from mani_skill.agents.robots.fetch.fetch import Fetch
from mani_skill.render.shaders import ShaderConfig
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.structs import Pose

from ..contract import ACTION_DIM, GRASP_DIM  # noqa: F401 - re-exported for the env modules

ROBOT_UID = "fetch_hpd"
ARM_DELTA = 0.1  # rad per control step at |action| = 1
BASE_LIMITS = ((-1.0, -math.pi), (1.0, math.pi))  # (forward m/s, yaw rad/s) lower, upper

ARM_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "upperarm_roll_joint", "elbow_flex_joint",
              "forearm_roll_joint", "wrist_flex_joint", "wrist_roll_joint")
# Fixed head/torso pose: torso fully lifted (reach), head looking down at a table in front.
HEAD_TORSO_HOLD = {"head_pan_joint": 0.0, "head_tilt_joint": 0.62, "torso_lift_joint": 0.386}
# Arm start poses. Rest: Fetch's standard tuck, the arm folded beside the torso inside the base
# footprint and out of the head camera's view. Carry: a held object beside the robot at 0.85 m.
ARM_REST = (1.32, 1.40, -0.2, 1.72, 0.0, 1.66, 0.0)
ARM_CARRY = (1.4, -0.6, 0.0, 1.6, 0.0, 1.2, 0.0)
GRIPPER_OPEN = 0.05  # finger joint position, metres

CAMERA_FOV = math.pi / 2  # 90° (vertical and horizontal: square images)
CAMERA_NEAR = 0.01  # metres
CAMERA_FAR = 10.0  # metres; depth beyond it (or no geometry) reads as CAMERA_FAR


SHADER_DIR = Path(__file__).parent / "shaders"
CAMERA_SHADERS = ("depth", "minimal")  # ours (depth only) | ManiSkill's default for cameras


def _position_segmentation(data):
    # Same split as ManiSkill's `minimal` pack: int16 millimetres, −z is depth, last channel the id.
    return {"position": data[..., :3], "depth": -data[..., [2]], "segmentation": data[..., [3]]}


def camera_shader_config(shader: str) -> ShaderConfig | None:
    """Shader of the depth cameras: `depth` (default) or ManiSkill's `minimal` (None: its default).

    `depth` (`shaders/depth/`) rasterises view-space positions only: no lighting, no colour
    texture, no composite pass. Its depth values equal the minimal shader's bit for bit (same
    vertex arithmetic), at a fraction of lavapipe's cost (measured: `python -m hpd_rearrange.bench`).
    """
    if shader not in CAMERA_SHADERS:
        raise ValueError(f"camera shader must be one of {CAMERA_SHADERS}, got {shader!r}")
    if shader == "minimal":
        return None
    return ShaderConfig(shader_pack=str(SHADER_DIR / "depth"),
                        texture_names={"PositionSegmentation": ["position", "depth", "segmentation"]},
                        texture_transforms={"PositionSegmentation": _position_segmentation})


class HoldJointsController(PDJointPosController):
    """Zero-dimensional controller: stiff PD targets fixed at `config.hold`, no action."""

    config: HoldJointsControllerConfig

    def _initialize_action_space(self):
        self.single_action_space = spaces.Box(np.zeros(0, np.float32), np.zeros(0, np.float32), dtype=np.float32)

    def _targets(self):
        hold = torch.tensor([self.config.hold[j.name] for j in self.joints], dtype=torch.float32, device=self.device)
        return hold.expand(self.scene.num_envs, -1)

    def reset(self):
        super().reset()
        self.set_drive_targets(self._targets())

    def set_action(self, action):
        # The targets set at reset (every episode start resets the controllers) stay in the PhysX
        # drives; setting them again each step would only cost time.
        pass


@dataclass
class HoldJointsControllerConfig(PDJointPosControllerConfig):
    hold: dict = field(default_factory=dict)
    normalize_action: bool = False
    controller_cls = HoldJointsController


@register_agent()
class FetchHPD(Fetch):
    uid = ROBOT_UID
    # Per-env subclasses set these (envs/base.py), so no class state is shared between envs.
    camera_size: int = 128
    with_cameras: bool = True
    camera_shader: str = "depth"

    @property
    def _sensor_configs(self):
        if not self.with_cameras:
            return []  # state mode: no cameras are built at all
        size = self.camera_size
        shader = camera_shader_config(self.camera_shader)
        if shader is not None:
            # Picture formats are global in SAPIEN and ManiSkill sets them only for its own packs;
            # the cameras built right after this read the int16-millimetre format the minimal pack uses.
            sapien.render.set_picture_format("PositionSegmentation", "r16g16b16a16sint")
        extra = {} if shader is None else {"shader_config": shader}
        # Fetch's head camera looks along its link's +x; the arm camera sits behind the
        # gripper looking forward past the fingers.
        return [
            CameraConfig(uid="fetch_head", pose=Pose.create_from_pq([0, 0, 0], [1, 0, 0, 0]), width=size, height=size,
                         fov=CAMERA_FOV, near=CAMERA_NEAR, far=CAMERA_FAR, entity_uid="head_camera_link", **extra),
            CameraConfig(uid="fetch_hand", pose=Pose.create_from_pq([-0.1, 0, 0.1], [1, 0, 0, 0]), width=size,
                         height=size, fov=CAMERA_FOV, near=CAMERA_NEAR, far=CAMERA_FAR, entity_uid="gripper_link",
                         **extra),
        ]

    def _load_articulation(self, initial_pose=None):
        """Parse the URDF once per agent class, then build each scene's robot from that builder.

        Every episode reset rebuilds the scene (`reconfiguration_freq=1`), and re-parsing Fetch's
        URDF was about 40% of a reset's CPU time. The parsed builder keeps no scene state but its
        `scene`, set anew before each build. One CPU scene only; anything else parses as ManiSkill does.
        """
        if self.scene.gpu_sim_enabled or self.scene.num_envs != 1 or self.build_separate or self.urdf_path is None:
            return super()._load_articulation(initial_pose)
        cls = type(self)
        key = (str(self.urdf_path), repr(self.urdf_config), self.fix_root_link, self.load_multiple_collisions,
               self.disable_self_collisions, self.uid)
        cached = cls.__dict__.get("_parsed_builder")
        if cached is None or cached[0] != key:
            loader = self.scene.create_urdf_loader()
            loader.name = self.uid
            loader.fix_root_link = self.fix_root_link
            loader.load_multiple_collisions_from_file = self.load_multiple_collisions
            loader.disable_self_collisions = self.disable_self_collisions
            if self.urdf_config is not None:
                urdf_config = sapien_utils.parse_urdf_config(self.urdf_config)
                sapien_utils.check_urdf_config(urdf_config)
                sapien_utils.apply_urdf_config(loader, urdf_config)
            cached = (key, loader.parse(str(self.urdf_path))["articulation_builders"][0])
            cls._parsed_builder = cached
        builder = cached[1]
        builder.scene = self.scene
        builder.initial_pose = initial_pose
        self.robot = builder.build()
        self.robot_link_names = [link.name for link in self.robot.get_links()]

    def set_action(self, action):
        fast = self._cpu_controls()
        if fast is None:
            return super().set_action(action)
        fast(action)

    def before_simulation_step(self):
        # ManiSkill's controllers only act here when they interpolate targets, which the CPU
        # fast path (checked in `_cpu_controls`) rules out.
        if self._cpu_controls() is None:
            super().before_simulation_step()

    def _cpu_controls(self):
        """ManiSkill's controllers' arithmetic for one CPU scene, written straight to the PhysX drives.

        The generic path (`CombinedController`, four controllers, ManiSkill joint wrappers and
        torch round trips for 12 joints) costs about as much as the physics of a control step;
        this one computes the same float32 targets (same operations, same order) with numpy.
        Any other set-up (GPU, batched scenes, another control mode) uses ManiSkill's path.
        """
        if getattr(self, "_cpu_controls_fn", False) is not False:
            return self._cpu_controls_fn
        self._cpu_controls_fn = None
        if self.scene.gpu_sim_enabled or self.scene.num_envs != 1 or self.control_mode != "pd_joint_delta_pos":
            return None
        ctrls = self.controller.controllers
        arm, base, grip = ctrls["arm"], ctrls["base"], ctrls["gripper"]
        if (arm.config.interpolate or not arm.config.use_delta or arm.config.use_target or grip.config.use_delta
                or grip.config.interpolate or bool((grip._multiplier != 1).any()) or bool((grip._offset != 0).any())):
            return None
        px = self.robot._objs[0]
        ranges = {k: (np.asarray(c.action_space_low.numpy(), np.float32).reshape(-1),
                      np.asarray(c.action_space_high.numpy(), np.float32).reshape(-1))
                  for k, c in (("arm", arm), ("base", base), ("gripper", grip))}
        spans = {k: (np.float32(0.5) * (hi + lo), np.float32(0.5) * (hi - lo)) for k, (lo, hi) in ranges.items()}
        arm_idx = arm.active_joint_indices.numpy()
        arm_joints = [j._objs[0] for j in arm.joints]
        base_joints = [j._objs[0] for j in base.joints]
        yaw_idx = int(base.active_joint_indices[2])
        grip_joints = [j._objs[0] for j in grip.joints]
        mapping = self.controller.action_mapping

        def scaled(key, a):
            mid, half = spans[key]
            return mid + half * np.clip(a, -1.0, 1.0)

        def apply(action):
            a = action.numpy().reshape(-1) if isinstance(action, torch.Tensor) else np.asarray(action, np.float32).reshape(-1)
            q = px.get_qpos()
            s, e = mapping["arm"]
            targets = q[arm_idx] + scaled("arm", a[s:e])
            for j, t in zip(arm_joints, targets, strict=True):
                j.drive_target = t.reshape(1)
            s, e = mapping["base"]
            b = scaled("base", a[s:e])
            yaw = torch.from_numpy(q[yaw_idx:yaw_idx + 1])
            vel = (np.float32(torch.cos(yaw).item()) * b[0], np.float32(torch.sin(yaw).item()) * b[0], b[1])
            for j, v in zip(base_joints, vel, strict=True):
                j.drive_velocity_target = np.array([v], np.float32)
            s, e = mapping["gripper"]
            g = scaled("gripper", a[s:e])
            for j in grip_joints:  # mimic joint: multiplier 1, offset 0 (checked above)
                j.drive_target = g.reshape(1)

        self._cpu_controls_fn = apply
        return apply

    @property
    def _controller_configs(self):
        arm = PDJointPosControllerConfig(list(ARM_JOINTS), -ARM_DELTA, ARM_DELTA, self.arm_stiffness, self.arm_damping,
                                         self.arm_force_limit, use_delta=True)
        base = PDBaseForwardVelControllerConfig(self.base_joint_names, lower=list(BASE_LIMITS[0]),
                                                upper=list(BASE_LIMITS[1]), damping=1000, force_limit=500)
        # Finger position target in [-0.01, 0.05]: -1 closes (with a little squeeze), +1 opens.
        gripper = PDJointPosMimicControllerConfig(
            self.gripper_joint_names, -0.01, GRIPPER_OPEN, self.gripper_stiffness, self.gripper_damping,
            self.gripper_force_limit, mimic={"r_gripper_finger_joint": {"joint": "l_gripper_finger_joint"}})
        body = HoldJointsControllerConfig(self.body_joint_names, None, None, 1e5, 1e4, 1e5, hold=dict(HEAD_TORSO_HOLD))
        # Dict order is the flattened action order: arm (7), base (2), gripper (1), body (0).
        return dict(pd_joint_delta_pos=dict(arm=arm, base=base, gripper=gripper, body=body))


def rest_qpos(robot, base_xyyaw, arm=ARM_REST) -> torch.Tensor:
    """Full qpos for base poses (N, 3): arm at `arm` ((7,) or (N, 7)), fingers open, head/torso held."""
    names = [j.name for j in robot.get_active_joints()]
    n = base_xyyaw.shape[0]
    q = torch.zeros((n, len(names)), dtype=torch.float32, device=base_xyyaw.device)
    for name, v in {**HEAD_TORSO_HOLD, "l_gripper_finger_joint": GRIPPER_OPEN, "r_gripper_finger_joint": GRIPPER_OPEN}.items():
        q[:, names.index(name)] = v
    arm = torch.as_tensor(arm, dtype=torch.float32, device=base_xyyaw.device).expand(n, len(ARM_JOINTS))
    for k, name in enumerate(ARM_JOINTS):
        q[:, names.index(name)] = arm[:, k]
    q[:, names.index("root_x_axis_joint")] = base_xyyaw[:, 0]
    q[:, names.index("root_y_axis_joint")] = base_xyyaw[:, 1]
    q[:, names.index("root_z_rotation_joint")] = base_xyyaw[:, 2]
    return q


__all__ = ["FetchHPD", "ROBOT_UID", "ACTION_DIM", "GRASP_DIM", "rest_qpos"]
