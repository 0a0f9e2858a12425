"""`PrivilegedView`: the simulator state a scripted expert may read and a policy never observes.

The oracle expert (`hpd_rearrange.oracle`) plans with the episode, the apartment's geometry, what
the gripper holds and the receptacles' joints. It reads them here, through documented names,
instead of through the task env's private attributes; `env.privileged(i)` gives the view of
sub-env i. The view holds no copies: every read is of the current state.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from ..episodes.schema import EpisodeSpec
    from ..scenes.occupancy import OccupancyGrid
    from ..scenes.spec import SceneSpec
    from .grasp import Graspable


class PrivilegedView:
    def __init__(self, env, i: int = 0):
        self._env = env
        self._i = i

    @property
    def task(self) -> str:
        """main / navigate / pick / place / open."""
        return self._env.TASK

    @property
    def episode(self) -> EpisodeSpec:
        return self._env.ep[self._i]

    @property
    def scene(self) -> SceneSpec:
        return self._env.spec[self._i]

    def grid(self) -> OccupancyGrid:
        """The apartment's occupancy grid (closed receptacles), cached per scene."""
        return self._env.grid(self.scene)

    def arm_qpos(self) -> torch.Tensor:
        """(1, 7) arm joint positions, in `robot.ARM_JOINTS` order."""
        return self._env.agent.robot.get_qpos()[self._i:self._i + 1, self._env._arm_qidx]

    def target_position(self) -> torch.Tensor:
        """(3,) world position of the target object now."""
        return self._env.target.pose.p[self._i]

    @property
    def held(self) -> Graspable | None:
        """What the magic grasp holds (an object or a handle), or None."""
        return self._env._grasp[self._i].held

    def handle(self, rid: str, link: str) -> Graspable:
        """The graspable handle of receptacle `rid`'s moving link `link`."""
        return next(g for g in self._env._grasp[self._i].graspables
                    if g.kind == "handle" and g.receptacle == rid and g.link == link)

    @property
    def container(self) -> dict | None:
        """The joint the task is about, or None: the closed container of a hard episode (main, pick),
        the chosen drawer/door (open). Keys: art, index, kind, upper, rid, link, handle (world
        point of the handle at q = 0)."""
        return self._env._container[self._i]

    def joint(self, rid: str, link: str) -> dict:
        """The same description as `container` for any receptacle joint of the apartment."""
        return self._env._joint_info(self._i, rid, link)

    def joint_position(self, joint: dict) -> float:
        """Current position of a joint described by `container` / `joint()`."""
        return float(joint["art"].get_qpos()[0 if self._env.num_envs == 1 else self._i, joint["index"]])

    def receptacle_qpos(self) -> dict[tuple[str, str], float]:
        """(receptacle id, link name) → joint position, for every articulated receptacle."""
        out = {}
        for rid, art in self._env._arts[self._i].items():
            q = art.get_qpos()[0 if self._env.num_envs == 1 else self._i]
            for k, lk in enumerate(self.scene.receptacle(rid).links):
                out[(rid, lk.name)] = float(q[k])
        return out

    def container_fraction(self) -> float:
        """Open fraction in [0, 1] of the container (0 without one)."""
        return float(self._env.container_fraction()[self._i])

    @property
    def nav_target(self) -> list[float] | None:
        """navigate task: the (x, y) the base must reach; None for the other tasks."""
        target = getattr(self._env, "_nav_target", None)
        return None if target is None or self.task != "navigate" else target[self._i, :2].tolist()
