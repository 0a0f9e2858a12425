"""Rollout videos: head depth | arm depth | third-person view, side by side, as mp4.

    python -m hpd_rearrange.envs record --task pick --episodes easy --policy random --out out/videos

Any policy with `act(obs) -> (10,) action` can be recorded through `record_episode`; the command
line offers a random policy (uniform actions) and an idle one (zero actions).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import imageio
import numpy as np

from .gym_env import make_env
from .robot import CAMERA_FAR

PANEL = 256


def depth_panel(depth: np.ndarray, far: float = 4.0) -> np.ndarray:
    """(1, H, W) metres → (PANEL, PANEL, 3) uint8, near = bright (depth beyond `far` is black)."""
    d = np.clip(depth[0] / far, 0.0, 1.0)
    img = ((1.0 - d) * 255).astype(np.uint8)
    img = cv2.applyColorMap(img, cv2.COLORMAP_VIRIDIS)[..., ::-1]
    return cv2.resize(img, (PANEL, PANEL), interpolation=cv2.INTER_NEAREST)


def compose(obs: dict, third_person: np.ndarray, caption: str) -> np.ndarray:
    third = cv2.resize(np.asarray(third_person, dtype=np.uint8), (PANEL, PANEL))
    frame = np.concatenate([depth_panel(obs["head_depth"]), depth_panel(obs["arm_depth"]), third], axis=1)
    frame = np.ascontiguousarray(frame)
    cv2.putText(frame, caption, (6, PANEL - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    for k, label in enumerate(("head depth", "arm depth", "third person")):
        cv2.putText(frame, label, (6 + k * PANEL, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return frame


class RandomPolicy:
    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def act(self, obs):
        return self.rng.uniform(-1, 1, 10).astype(np.float32)


class IdlePolicy:
    def act(self, obs):
        return np.zeros(10, np.float32)


def record_episode(env, policy, path: Path, seed: int | None = None, max_steps: int | None = None,
                   options: dict | None = None, fps: int = 20) -> dict:
    """Run one episode with `policy`, write it to `path` (mp4), return its summary."""
    obs, info = env.reset(seed=seed, options=options)
    u = env.unwrapped
    frames = [compose(obs, _render(env), f"{u.TASK} {u.ep[0].episode_id} t=0")]
    total, steps, term, trunc = 0.0, 0, False, False
    limit = max_steps or u.horizon
    while not (term or trunc) and steps < limit:
        obs, r, term, trunc, info = env.step(policy.act(obs))
        total += r
        steps += 1
        frames.append(compose(obs, _render(env), f"{u.TASK} {u.ep[0].episode_id} t={steps} r={total:.2f}"))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.mp4")
    with imageio.get_writer(tmp, fps=fps, macro_block_size=1) as w:
        for f in frames:
            w.append_data(f)
    tmp.replace(path)  # atomic: a partial video never takes the final name
    return {"path": str(path), "steps": steps, "return": total, "success": bool(info["success"]),
            "episode_id": u.ep[0].episode_id}


def _render(env) -> np.ndarray:
    img = env.render()
    img = img.detach().cpu().numpy() if hasattr(img, "detach") else np.asarray(img)
    return img[0] if img.ndim == 4 else img


def record(task: str, episodes: str, out: Path, policy: str = "random", n: int = 1, seed: int = 0,
           max_steps: int | None = None, difficulty: str | None = None) -> list[dict]:
    env = make_env(task, episodes=episodes, difficulty=difficulty, obs_mode="depth", render_mode="rgb_array")
    pol = RandomPolicy(seed) if policy == "random" else IdlePolicy()
    results = []
    for k in range(n):
        results.append(record_episode(env, pol, out / f"{task}_{policy}_{k:02d}.mp4", seed=seed + k, max_steps=max_steps))
    env.close()
    return results


__all__ = ["record", "record_episode", "compose", "depth_panel", "CAMERA_FAR"]
