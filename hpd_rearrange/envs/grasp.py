"""Magic grasp: a positive grasp action attaches the nearest graspable thing within reach.

As in the Habitat 2.0 rearrangement benchmark the paper evaluates on: when the grasp action is
positive and nothing is held, the nearest *graspable* — a movable object, or the handle of a
drawer or fridge door — whose reference point is within `GRASP_RADIUS` of the gripper is attached
where it is (no snapping); a negative grasp action releases it; zero changes nothing.

How the attachment is made (CPU simulation): a `PhysxDriveComponent` (a PhysX D6 joint) between
the gripper link and the grasped body, created at grasp time with the current relative pose.
Objects are locked in all six axes (they move rigidly with the gripper and still collide with the
world, though not with the robot itself while held); handles are locked in translation only, a ball joint, so a fridge door can swing while
the gripper holds its handle. Releasing removes the joint.

GPU simulation cannot create joints after start-up; there the held object follows the gripper
kinematically (`follow_kinematically`), its pose set from the gripper's at every control step.
"""

from __future__ import annotations

from dataclasses import dataclass

import sapien
import torch

GRASP_RADIUS = 0.15  # metres, gripper reference point → object centre / handle centre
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
        if not self.gpu:
            child = _physx_body(item.body)
            parent = self.gripper._bodies[self.env_index]
            drive = sapien.physx.PhysxDriveComponent(child)
            drive.parent = parent
            drive.pose_in_parent = self._offset
            drive.pose_in_child = sapien.Pose()
            # SAPIEN's D6 drive starts with every axis free: lock translation always, and
            # rotation too for objects (a handle keeps a ball joint so a door can swing).
            drive.set_limit_x(0.0, 0.0)
            drive.set_limit_y(0.0, 0.0)
            drive.set_limit_z(0.0, 0.0)
            if item.kind == "object":
                drive.set_limit_twist(0.0, 0.0)
                drive.set_limit_cone(0.0, 0.0)
            child.entity.add_component(drive)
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
        if self._drive is not None:
            self._drive.entity.remove_component(self._drive)
            self._drive = None
        if item.kind == "object":
            item.body.set_collision_group_bit(group=2, bit_idx=HELD_BIT, bit=0)
        self.held = None
        self._offset = None
        return item

    def follow_kinematically(self) -> None:
        """GPU path: hold by setting the object's pose from the gripper's every control step."""
        if self.held is not None and self.held.kind == "object":
            self.held.body.set_pose(self._gripper_pose() * self._offset)
            self.held.body.set_linear_velocity(torch.zeros(3))
            self.held.body.set_angular_velocity(torch.zeros(3))


def _physx_body(obj):
    """The PhysX rigid-body component of a ManiSkill Actor/Link (single sub-scene)."""
    return obj._bodies[0]
