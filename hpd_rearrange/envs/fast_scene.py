"""`FastCpuScene`: the ManiSkill overrides that make one CPU scene fast, kept apart from the task logic.

Two things ManiSkill's generic path does at a cost we measured (README, Throughput):

- **Resets rebuild everything.** ManiSkill's reconfiguration throws the whole scene away (PhysX
  and render scenes, the robot's URDF, cameras, lights) at every reset. Here only the apartment
  and its objects change: the previous episode's are detached and the next episode's attached,
  from the entity pool when this env built them before (`entity_pool.py`). A *seeded* reset
  (`reset(seed=...)`) takes ManiSkill's full rebuild instead: PhysX's internal slot order follows
  the history of removals, so only a fresh scene makes a seeded reset's steps bit-identical
  whatever ran before (gymnasium's `check_env`, evaluation by seed). The first reset, the GPU
  backend and batched scenes also take the full path.
- **Depth goes through the generic sensor layer.** With one CPU scene the two SAPIEN cameras
  are read directly: their renders are submitted right after physics (nothing moves before the
  observation) and read after the reward, so lavapipe rasterises while Python computes the step.

A subclass provides `_load_scene(options)` (which may call `_pooled`), `_release_held()` (a held
object's joint goes before the object does) and calls `_setup_depth_cameras()` from
`_after_reconfigure`; `_depth_observation(obs)` adds the depth images to an observation.
"""

from __future__ import annotations

import numpy as np
import torch
from mani_skill.envs.sapien_env import BaseEnv

from .entity_pool import EntityPool
from .robot import CAMERA_FAR, CAMERA_NEAR

DEPTH_CAMERAS = {"head_depth": "fetch_head", "arm_depth": "fetch_hand"}  # observation key → camera uid


def depth_from_position(position: np.ndarray) -> np.ndarray:
    """(H, W) float32 depth in metres from the minimal shader's int16 position texture (mm).

    Same arithmetic as ManiSkill's depth transform followed by our conversion: −z in millimetres,
    / 1000, no geometry (0) → `CAMERA_FAR`, clipped to [near, far].
    """
    d = (-position[..., 2]).astype(np.float32) / np.float32(1000.0)
    d[d <= 0] = CAMERA_FAR
    return np.clip(d, CAMERA_NEAR, CAMERA_FAR, out=d)


class FastCpuScene(BaseEnv):
    """BaseEnv with pooled scene changes and direct depth cameras on one CPU scene (module docstring)."""

    def __init__(self, *args, seeded_reset_rebuilds: bool = True, **kwargs):
        self._pool = EntityPool()  # built apartments and objects, reused across resets (one CPU scene)
        # False: seeded resets use the pool too (faster; their steps then depend on what ran before
        # at the ~1e-7 level). The entity pool's tests use it to compare reused with fresh builds.
        self.seeded_reset_rebuilds = seeded_reset_rebuilds
        self._seeded_reset = False
        self._depth_cams = None
        self._render_pending = False
        self._defer_images = False
        super().__init__(*args, **kwargs)

    # ------------------------------------------------------------------------------------------
    # scene changes

    def _release_held(self) -> None:
        """Release whatever the robot holds (called before the episode's entities are detached)."""

    def _pooled(self, key, build):
        """What `build` returns (its payload), reused from the entity pool on one CPU scene."""
        if self.gpu_sim_enabled or self.num_envs != 1:
            return build()[1]
        return self._pool.get(self.scene, key, build)

    def reset(self, seed=None, options=None):
        self._seeded_reset = seed is not None and self.seeded_reset_rebuilds
        return super().reset(seed=seed, options=options)

    def _reconfigure(self, options=None):
        """A new episode's apartment put into the scene that is already there (see the module docstring)."""
        options = options or {}
        if (self.scene is None or self.gpu_sim_enabled or self.num_envs != 1 or not self._pool.attached
                or self._seeded_reset):
            self._pool.clear()  # its entities belong to the scene that is about to go
            return super()._reconfigure(options)
        self._release_held()
        self._pool.detach_all(self.scene)
        self._load_scene(options)
        self.scene._setup(enable_gpu=False)  # ManiSkill's per-scene bookkeeping (non-static actors, poses)
        self._reconfig_counter = self.reconfiguration_freq
        # Segmentation ids of the new entities (ManiSkill caches the map per reconfiguration).
        self.__dict__.pop("segmentation_id_map", None)

    # ------------------------------------------------------------------------------------------
    # depth cameras

    def _setup_depth_cameras(self) -> None:
        """Use the SAPIEN cameras directly where possible (one CPU scene); else ManiSkill's sensors."""
        self._render_pending = False
        self._defer_images = False
        self._depth_cams = None
        if self.obs_mode == "depth" and not self.gpu_sim_enabled and self.num_envs == 1:
            self._depth_cams = [self._sensors[uid].camera._render_cameras[0] for uid in DEPTH_CAMERAS.values()]

    def _begin_render(self) -> None:
        """Submit this step's camera renders now, right after physics.

        Nothing moves between here and `get_obs` (grasps act before physics), so the images are
        those of the final state; lavapipe rasterises on its own threads while Python evaluates
        the step (collisions, info, reward), and `get_obs` only waits for what is left.
        """
        if self._depth_cams is None:
            return
        for obj in self._hidden_objects:
            obj.hide_visual()
        self.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        for cam in self._depth_cams:
            cam.take_picture()
        self._render_pending = True

    def _add_depth(self, obs: dict) -> None:
        for key, pos in zip(DEPTH_CAMERAS, self._depth_images(), strict=True):
            obs[key] = torch.from_numpy(depth_from_position(pos)[None, None])

    def _depth_images(self) -> list[np.ndarray]:
        """(head, arm) int16 position textures (mm, last channel the segmentation id) of the current state."""
        if not self._render_pending:
            self._begin_render()
        self._render_pending = False
        return [cam.get_picture("PositionSegmentation") for cam in self._depth_cams]

    def _depth_observation(self, obs: dict) -> None:
        """Add `head_depth` / `arm_depth` (N, 1, S, S) to `obs` (during a step: after the reward)."""
        if self._depth_cams is not None:
            if not self._defer_images:  # else step() adds them after the reward
                self._add_depth(obs)
            return
        images = self._get_obs_sensor_data()
        for key, cam in DEPTH_CAMERAS.items():
            d = images[cam]["depth"].float() / 1000.0  # ManiSkill depth is int16 millimetres
            d = torch.where(d <= 0, torch.full_like(d, CAMERA_FAR), d).clamp(CAMERA_NEAR, CAMERA_FAR)
            obs[key] = d.permute(0, 3, 1, 2).contiguous()

    def step(self, action):
        # The depth images are read last: the renders submitted after physics run while the info,
        # the state observation and the reward are computed.
        self._defer_images = self._depth_cams is not None
        try:
            out = super().step(action)
        finally:
            self._defer_images = False
        if self._depth_cams is not None:
            self._add_depth(out[0])
        return out
