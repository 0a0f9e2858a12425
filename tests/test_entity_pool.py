"""The entity pool: apartments and objects built once per env and re-attached on later resets.

A reused episode must be indistinguishable from a freshly built one: same observations, same
physics, step for step, and the scene must not grow with the number of resets.
"""

from __future__ import annotations

import numpy as np
import pytest
import sapien
import torch

from hpd_rearrange.envs import make_env
from hpd_rearrange.envs.entity_pool import EntityPool

pytestmark = pytest.mark.sim


def _pooled_env(*args, **kwargs):
    """An env whose seeded resets also go through the pool (by default they rebuild the scene)."""
    return make_env(*args, seeded_reset_rebuilds=False, **kwargs)


def _rollout(env, episode: int, actions: np.ndarray) -> list[dict]:
    """Observations plus the physical state that observations do not show (object pose, drawer/door joints)."""
    u = env.unwrapped
    obs, _ = env.reset(seed=3, options={"episode_index": episode})
    out = []
    for a in [None, *actions]:
        if a is not None:
            obs, *_ = env.step(a)
        arts = [art.get_qpos().numpy().ravel() for art in u._arts[0].values()]
        out.append({**obs, "target_pose": u.target.pose.raw_pose.numpy().copy(),
                    "receptacle_qpos": np.concatenate(arts) if arts else np.zeros(0)})
    return out


def _assert_same(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b)
    for t, (x, y) in enumerate(zip(a, b, strict=True)):
        for k in x:
            assert np.array_equal(x[k], y[k]), f"step {t}, {k}: max difference {np.abs(x[k] - y[k]).max()}"


@pytest.mark.parametrize("task", ["place", "open"])
def test_reused_episode_matches_a_fresh_build(task):
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (40, 10)).astype(np.float32)
    actions[:, 9] = np.where(np.arange(40) < 15, 1.0, -1.0)  # hold (place) / try to grab, then let go
    env = _pooled_env(task, episodes="hard")
    episodes = env.unwrapped.episodes
    assert episodes[60].scene_id != episodes[5].scene_id
    first = _rollout(env, 5, actions)
    _rollout(env, 60, actions[:3])  # another apartment in between
    pool = env.unwrapped._pool
    built, reused = pool.built, pool.reused
    again = _rollout(env, 5, actions)
    assert pool.reused > reused and pool.built == built  # nothing was built for the repeat
    fresh_env = make_env(task, episodes="hard")
    fresh = _rollout(fresh_env, 5, actions)
    # The episode does something physical: the object or a receptacle joint moves.
    moved = [not np.array_equal(first[0][k], first[-1][k]) for k in ("target_pose", "receptacle_qpos")]
    assert any(moved)
    _assert_same(first, again)
    _assert_same(first, fresh)
    env.close()
    fresh_env.close()


@pytest.mark.render
def test_reused_episode_renders_the_same_depth():
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (6, 10)).astype(np.float32)
    env = _pooled_env("main", episodes="hard", obs_mode="depth", camera_size=32)
    first = _rollout(env, 5, actions)
    _rollout(env, 60, actions[:2])
    again = _rollout(env, 5, actions)
    assert env.unwrapped._pool.reused > 0
    assert first[0]["head_depth"].std() > 0.05  # the apartment is in view
    _assert_same(first, again)
    env.close()


def test_scene_does_not_grow_with_resets():
    env = _pooled_env("main", episodes="easy")
    env.reset(seed=0, options={"episode_index": 0})
    sub_scene = env.unwrapped.scene.sub_scenes[0]
    n_entities = len(sub_scene.entities)
    n_actors = len(env.unwrapped.scene.actors)
    for k in range(1, 12):
        env.reset(options={"episode_index": k})
    env.reset(options={"episode_index": 0})
    assert len(sub_scene.entities) == n_entities
    assert len(env.unwrapped.scene.actors) == n_actors
    # Attached: episode 0's apartment and its objects, nothing else.
    kinds = sorted(k[0] for k in env.unwrapped._pool.attached)
    assert kinds == ["apartment"] + ["object"] * len(env.unwrapped.ep[0].objects)
    env.close()


def test_pool_lru_capacity_and_errors():
    env = make_env("main", episodes="easy")
    u = env.unwrapped
    pool = EntityPool(capacity=2)
    scene = u.scene
    u._pool.detach_all(scene)  # an empty scene apart from the robot
    built = []

    def build(name):
        def f():
            b = scene.create_actor_builder()
            b.add_box_collision(half_size=[0.05] * 3)
            b.set_initial_pose(sapien.Pose([0, 0, 1]))
            actor = b.build(name)
            built.append(name)
            return [actor], actor
        return f

    a = pool.get(scene, "a", build("pool_a"))
    with pytest.raises(RuntimeError, match="already attached"):
        pool.get(scene, "a", build("pool_a2"))
    pool.detach_all(scene)
    assert "pool_a" not in scene.actors and pool.attached == []
    assert pool.get(scene, "a", build("pool_a")) is a and built == ["pool_a"]  # reused, not rebuilt
    assert "pool_a" in scene.actors
    a.set_pose(sapien.Pose([0.5, 0, 1]))
    assert torch.allclose(a.pose.p, torch.tensor([[0.5, 0.0, 1.0]]))
    for name in "bcd":
        pool.detach_all(scene)
        pool.get(scene, name, build(f"pool_{name}"))
    # Capacity 2: of the detached a, b, c the least recently used (a) is gone; d is attached.
    assert len(pool) == 3 and pool.attached == ["d"]
    pool.detach_all(scene)
    pool.get(scene, "a", build("pool_a"))
    assert built == ["pool_a", "pool_b", "pool_c", "pool_d", "pool_a"]
    with pytest.raises(ValueError, match="capacity"):
        EntityPool(capacity=-1)
    env.close()
