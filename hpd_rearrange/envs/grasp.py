"""Magic grasp: a positive grasp action attaches the nearest graspable thing within reach.

As in the Habitat 2.0 rearrangement benchmark the paper evaluates on: when the grasp action is
positive and nothing is held, the nearest *graspable* — a movable object, or the handle of a
drawer or fridge door — whose reference point is within `GRASP_RADIUS` of the gripper is attached
where it is (no snapping); a negative grasp action releases it; zero changes nothing.

How the attachment is made (CPU simulation): an object gets a `PhysxDriveComponent` (a PhysX D6
joint) to the gripper link, created at grasp time with the current relative pose and locked in all
six axes: it moves rigidly with the gripper and still collides with the world (though not with
the robot itself while held). A handle makes its drawer or door follow the gripper: at every
control step the container joint is driven (a stiff joint drive) to the position at which its
handle is closest to the gripper's travel since the grasp — the drawer slides along its axis, the
door turns about its hinge — and the grasp slips (releases) if the gripper gets more than
`HANDLE_SLIP` from the handle. (A D6 joint between the gripper and an articulation link did not
move the link in SAPIEN 3.0.3's CPU simulation.) Releasing removes the joint / the drive.

GPU simulation cannot create joints after start-up; there the held object follows the gripper
kinematically (`follow_kinematically`), its pose set from the gripper's at every control step.
"""

from __future__ import annotations

from dataclasses import dataclass

import sapien
import torch

GRASP_RADIUS = 0.15  # metres, gripper reference point → object centre / handle centre
HANDLE_SLIP = 0.25  # metres, gripper → handle distance at which a held handle slips free
HANDLE_STIFFNESS, HANDLE_DAMPING = 2e4, 2e3  # the container joint's drive while its handle is held

# A group-2 collision bit set on every robot link (by MagicGrasp) and on an object while it is
# held: shapes sharing a group-2 bit do not collide, so a held object never fights the arm.
HELD_BIT = 29


@dataclass
class Graspable:
    name: str
    kind: str  # "object" | "handle"
    body: object  # ManiSkill Actor (objects) or Link (handles), single sub-scene view
    offset: sapien.Pose  # the reference point in the body frame (handle bar centre; identity for objects)
    receptacle: str | None = None  # for handles: the receptacle id
    link: str | None = None  # for handles: the link name
    joint: object = None  # for handles: the ManiSkill ArticulationJoint the handle moves
    joint_type: str = ""  # "prismatic" | "revolute"
    axis: tuple = (0.0, 0.0, 1.0)  # world joint axis (a drawer's slide direction, a door's hinge axis)
    hinge: tuple = (0.0, 0.0, 0.0)  # world point on a revolute joint's axis
    limits: tuple = (0.0, 0.0)

    def reference_point(self) -> torch.Tensor:
        pose = self.body.pose.sp if hasattr(self.body.pose, "sp") else self.body.pose
        return torch.as_tensor((pose * self.offset).p, dtype=torch.float32)


class MagicGrasp:
    """Attach/release bookkeeping for one sub-scene (one environment)."""

    def __init__(self, gripper_link, graspables: list[Graspable], env_index: int = 0, gpu: bool = False):
        self.gripper = gripper_link  # batched over sub-scenes; this grasp reads row `env_index`
        self.env_index = env_index
        for link in gripper_link.articulation.links:  # see HELD_BIT
            link.set_collision_group_bit(group=2, bit_idx=HELD_BIT, bit=1)
        self.graspables = graspables
        self.gpu = gpu
        self.held: Graspable | None = None
        self._drive = None
        self._offset: sapien.Pose | None = None  # held body pose in the gripper frame

    def _gripper_pose(self) -> sapien.Pose:
        raw = self.gripper.pose.raw_pose[self.env_index].detach().cpu().numpy()
        return sapien.Pose(raw[:3], raw[3:])

    def nearest(self) -> Graspable | None:
        g = torch.as_tensor(self._gripper_pose().p, dtype=torch.float32)
        best, best_d = None, GRASP_RADIUS
        for item in self.graspables:
            d = float(torch.linalg.norm(item.reference_point() - g))
            if d <= best_d:
                best, best_d = item, d
        return best

    def attach(self, item: Graspable) -> None:
        if self.held is not None:
            self.release()
        gripper_pose = self._gripper_pose()
        body_pose = item.body.pose.sp
        self._offset = gripper_pose.inv() * body_pose
        if item.kind == "handle":
            self._grip0 = torch.as_tensor(gripper_pose.p, dtype=torch.float32)
            self._handle0 = item.reference_point()
            self._q0 = float(item.joint.qpos.reshape(-1)[self.env_index if item.joint.qpos.numel() > 1 else 0])
            item.joint.set_drive_properties(HANDLE_STIFFNESS, HANDLE_DAMPING)
            item.joint.set_drive_target(torch.tensor([self._q0]))
            self.held = item
            return
        if not self.gpu:
            child = _physx_body(item.body)
            parent = self.gripper._bodies[self.env_index]
            drive = sapien.physx.PhysxDriveComponent(child)
            drive.parent = parent
            drive.pose_in_parent = self._offset
            drive.pose_in_child = sapien.Pose()
            child.entity.add_component(drive)
            # SAPIEN's D6 drive starts with every axis free: lock translation always, and
            # rotation too for objects (a handle keeps a ball joint so a door can swing). The
            # limits are set after the component joins the scene, which (re)creates the joint.
            drive.set_limit_x(0.0, 0.0)
            drive.set_limit_y(0.0, 0.0)
            drive.set_limit_z(0.0, 0.0)
            if item.kind == "object":
                drive.set_limit_twist(0.0, 0.0)
                drive.set_limit_cone(0.0, 0.0)
            self._drive = drive
        if item.kind == "object":
            item.body.set_collision_group_bit(group=2, bit_idx=HELD_BIT, bit=1)
        self.held = item

    def place_in_gripper(self, item: Graspable, offset: sapien.Pose) -> None:
        """Move an object to `offset` in the gripper frame, then attach it (start states that hold it)."""
        item.body.set_pose(self._gripper_pose() * offset)
        if hasattr(item.body, "set_linear_velocity"):
            item.body.set_linear_velocity(torch.zeros(3))
            item.body.set_angular_velocity(torch.zeros(3))
        self.attach(item)

    def release(self) -> Graspable | None:
        item = self.held
        if item is None:
            return None
        if item.kind == "handle":
            item.joint.set_drive_properties(0.0, 0.0)  # the joint is free again (friction and damping)
        if self._drive is not None:
            self._drive.entity.remove_component(self._drive)
            self._drive = None
        if item.kind == "object":
            item.body.set_collision_group_bit(group=2, bit_idx=HELD_BIT, bit=0)
        self.held = None
        self._offset = None
        return item

    def drive_handle(self) -> None:
        """Before physics: a held handle's joint is driven to follow the gripper (see module doc)."""
        item = self.held
        if item is None or item.kind != "handle":
            return
        g = torch.as_tensor(self._gripper_pose().p, dtype=torch.float32)
        if float(torch.linalg.norm(g - item.reference_point())) > HANDLE_SLIP:
            self.release()
            return
        axis = torch.tensor(item.axis, dtype=torch.float32)
        if item.joint_type == "prismatic":
            q = self._q0 + float(torch.dot(g - self._grip0, axis))
        else:
            hinge = torch.tensor(item.hinge, dtype=torch.float32)
            a = self._handle0 - hinge
            b = g - hinge
            a = a - torch.dot(a, axis) * axis
            b = b - torch.dot(b, axis) * axis
            q = self._q0 + float(torch.atan2(torch.dot(torch.linalg.cross(a, b), axis), torch.dot(a, b)))
        q = min(max(q, item.limits[0]), item.limits[1])
        item.joint.set_drive_target(torch.tensor([q]))

    def follow_kinematically(self) -> None:
        """GPU path: hold by setting the object's pose from the gripper's every control step."""
        if self.held is not None and self.held.kind == "object":
            self.held.body.set_pose(self._gripper_pose() * self._offset)
            self.held.body.set_linear_velocity(torch.zeros(3))
            self.held.body.set_angular_velocity(torch.zeros(3))


def _physx_body(obj):
    """The PhysX rigid-body component of a ManiSkill Actor/Link (single sub-scene)."""
    return obj._bodies[0]
