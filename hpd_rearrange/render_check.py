"""Render smoke check: can SAPIEN render on this machine?

    python -m hpd_rearrange.render_check

Builds a raw SAPIEN scene (ground, one box, one 64x64 camera), renders one frame and reads its depth
(the "Position" picture). Prints "render check OK: <device> (<ms> ms first frame)" and exits 0, where
the time runs from creating the scene to having the depth (shader compilation included). If SAPIEN
cannot render here it explains why and exits with code 3 (EXIT_NO_RENDER).

Only sapien and numpy are used (no ManiSkill), and nothing GPU-specific is asked for: SAPIEN picks
whatever Vulkan device there is (an NVIDIA GPU, or Mesa's lavapipe on the CPU).
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
import sapien

EXIT_NO_RENDER = 3

NO_RENDER_MESSAGE = """\
render check FAILED: SAPIEN cannot render on this machine.
  SAPIEN said: {error}
  SAPIEN 3 renders through Vulkan. Without a GPU driver it needs Mesa's CPU driver lavapipe
  >= 24.3 (Debian package mesa-vulkan-drivers; Debian 12 ships 22.3, which is too old).
  To get it, run:  scripts/ensure_cpu_vulkan.sh   (as root or with sudo; `make setup` runs it)
  Without rendering, state-mode environments and the tests that do not render still work;
  the tests marked `render` cannot pass here."""


def render_one_frame() -> tuple[str, float, np.ndarray]:
    """Render one 64x64 frame; return (device summary, ms from scene creation to depth, the depth
    in metres of the pixels that show geometry)."""
    t0 = time.perf_counter()
    scene = sapien.Scene()  # creates the render system: raises if there is no Vulkan device
    scene.add_ground(0.0)
    builder = scene.create_actor_builder()
    builder.add_box_collision(half_size=[0.1, 0.1, 0.1])
    builder.add_box_visual(half_size=[0.1, 0.1, 0.1], material=[0.8, 0.2, 0.2])
    box = builder.build(name="box")
    box.set_pose(sapien.Pose([0.0, 0.0, 0.1]))
    scene.set_ambient_light([0.5, 0.5, 0.5])
    scene.add_directional_light([0.0, 1.0, -1.0], [0.5, 0.5, 0.5])

    camera = scene.add_camera("check_camera", 64, 64, 1.0, 0.01, 10.0)
    camera.set_entity_pose(sapien.Pose([-1.0, 0.0, 0.5]))  # looks along +x at the box
    scene.update_render()
    camera.take_picture()
    position = camera.get_picture("Position")  # (H, W, 4): xyz in the camera frame, w = z-buffer
    ms = (time.perf_counter() - t0) * 1000.0

    depth = -position[..., 2]
    hit = position[..., 3] < 1.0
    if not hit.any() or not np.isfinite(depth).all():
        raise RuntimeError(f"the frame rendered but shows no geometry (hit pixels: {int(hit.sum())})")

    device = scene.render_system.device
    software = any(word in device.name.lower() for word in ("llvmpipe", "swiftshader"))
    kind = "CPU renderer" if software else "GPU"  # device.is_cpu() is False for lavapipe too
    return f"{device.name} [{kind}, pci {device.pci_string}]", ms, depth[hit]


def main() -> int:
    try:
        summary, ms, depth = render_one_frame()
    except RuntimeError as error:  # what sapien.render raises without a usable Vulkan device
        print(NO_RENDER_MESSAGE.format(error=str(error).strip() or repr(error)), flush=True)
        # SAPIEN 3.0.3 can segfault while the interpreter shuts down after a failed render device:
        # leave at once so that the exit code stays EXIT_NO_RENDER.
        sys.stderr.flush()
        os._exit(EXIT_NO_RENDER)
    print(
        f"render check OK: {summary} ({ms:.0f} ms first frame; depth {depth.min():.2f}..{depth.max():.2f} m)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
