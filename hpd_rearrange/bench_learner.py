"""Learner throughput: the environments alone, our training loop, and sb3-contrib's RecurrentPPO,
on the same task mix in one run (`python -m hpd_rearrange.bench --only learner`).

Three timings of the `make train` setting (configs/default.yaml: state mode with the waypoint,
eight instances in one process, its 1×256-LSTM policy), each after an untimed warm-up update:

- **env**: the vector env stepped with uniform random actions, nothing else;
- **ours**: our recurrent PPO loop (`RolloutCollector.collect` + `RecurrentPPO.update`, what
  `Trainer.run` does minus logging and checkpoints); the env's share of its wall time is measured
  by timing every `env.step`, and the rest is the learner's overhead;
- **sb3**: sb3-contrib's `RecurrentPPO` (`MultiInputLstmPolicy`) on the same env through a
  `VecEnv` adapter, as close to our settings as its API allows: the same rollout length, epochs,
  minibatches and LSTM size (read from the config), one LSTM shared by actor and critic (no critic
  LSTM of its own).
  Its policy flattens the observation dict straight into the LSTM; ours puts a 256-256 MLP before
  it, so ours does slightly more work per step. sb3-contrib is a benchmark-only extra
  (`pip install -e '.[bench]'`); without it the row says so.

Ratios only compare numbers of this one run.
"""

from __future__ import annotations

import resource
import tempfile
import time

import numpy as np
import torch

WARMUP_UPDATES = 1


def _config(updates: int):
    from .config import load_config
    from .train.__main__ import DEFAULT_CONFIG, resolve_config
    from .train.config import TrainConfig

    run_dir = tempfile.mkdtemp(prefix="hpd_bench_learner_")
    cfg = load_config(TrainConfig, resolve_config(DEFAULT_CONFIG),
                      ["log.progress=false", "log.tensorboard=false", "torch_threads=1", f"log.run_dir={run_dir}"])
    n = sum(cfg.env.tasks.values())
    cfg.total_steps = (updates + WARMUP_UPDATES) * n * cfg.ppo.rollout_steps
    return cfg


class _TimedEnv:
    """The vector env with the wall time of its `step` calls added up."""

    def __init__(self, env):
        self.env = env
        self.seconds = 0.0

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, action):
        t0 = time.perf_counter()
        out = self.env.step(action)
        self.seconds += time.perf_counter() - t0
        return out


def run_env_only(updates: int) -> dict:
    from .envs import make_vector_env

    cfg = _config(updates)
    env = make_vector_env(cfg.env)
    n, t = env.num_envs, cfg.ppo.rollout_steps
    rng = np.random.default_rng(0)
    try:
        env.reset(seed=0)
        for _ in range(WARMUP_UPDATES * t):
            env.step(torch.from_numpy(rng.uniform(-1, 1, (n, 10)).astype(np.float32)))
        t0 = time.perf_counter()
        for _ in range(updates * t):
            env.step(torch.from_numpy(rng.uniform(-1, 1, (n, 10)).astype(np.float32)))
        seconds = time.perf_counter() - t0
    finally:
        env.close()
    return {"row": "learner-env", "steps": updates * t * n, "seconds": seconds}


def run_ours(updates: int) -> dict:
    from .train import make_trainer

    cfg = _config(updates)
    trainer = make_trainer(cfg)
    timed = _TimedEnv(trainer.env)
    trainer.collector.env = timed
    try:
        for _ in range(WARMUP_UPDATES):
            trainer.collector.collect(cfg.ppo.gae_lambda)
            trainer.ppo.update(trainer.storage)
        timed.seconds = 0.0
        t0 = time.perf_counter()
        for _ in range(updates):
            trainer.collector.collect(cfg.ppo.gae_lambda)
            trainer.ppo.update(trainer.storage)
        seconds = time.perf_counter() - t0
        steps = updates * cfg.ppo.rollout_steps * trainer.env.num_envs
    finally:
        trainer.env.close()
    return {"row": "learner-ours", "steps": steps, "seconds": seconds, "env_seconds": timed.seconds,
            "learner_share": 1.0 - timed.seconds / seconds}


def _sb3_vec_env(env):
    """Our MultiTaskVecEnv as a stable-baselines3 VecEnv (numpy in and out, SB3's info keys)."""
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    def np_obs(obs):
        return {k: v.cpu().numpy() for k, v in obs.items()}

    class Adapter(VecEnv):
        def __init__(self):
            super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
            self._actions = None

        def reset(self):
            return np_obs(env.reset(seed=0))

        def step_async(self, actions):
            self._actions = torch.as_tensor(actions, dtype=torch.float32)

        def step_wait(self):
            obs, reward, term, trunc, info = env.step(self._actions)
            done = (term | trunc).numpy()
            final = np_obs(info["final_obs"]) if done.any() else {}
            infos = [{"terminal_observation": {k: v[i] for k, v in final.items()},
                      "TimeLimit.truncated": bool(trunc[i] and not term[i])} if done[i] else {}
                     for i in range(env.num_envs)]
            return np_obs(obs), reward.numpy().astype(np.float32), done, infos

        def close(self):
            env.close()

        def get_attr(self, name, indices=None):
            return [getattr(env, name)] * env.num_envs

        def set_attr(self, name, value, indices=None):
            setattr(env, name, value)  # one vector env behind every index

        def env_method(self, name, *args, indices=None, **kwargs):
            result = getattr(env, name)(*args, **kwargs)
            return [result] * len(self._get_indices(indices))

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * env.num_envs

        def seed(self, seed=None):
            return [seed] * env.num_envs

    return Adapter()


def run_sb3(updates: int) -> dict:
    try:
        from sb3_contrib import RecurrentPPO
    except ImportError:
        return {"row": "learner-sb3", "skipped": "sb3-contrib is not installed (pip install -e '.[bench]')"}
    from .envs import make_vector_env

    cfg = _config(updates)
    torch.set_num_threads(1)
    venv = _sb3_vec_env(make_vector_env(cfg.env))
    n, t = venv.num_envs, cfg.ppo.rollout_steps
    model = RecurrentPPO(
        "MultiInputLstmPolicy", venv, n_steps=t, batch_size=n * t // cfg.ppo.num_minibatches,
        n_epochs=cfg.ppo.epochs, learning_rate=cfg.ppo.lr, gamma=cfg.ppo.gamma, gae_lambda=cfg.ppo.gae_lambda,
        clip_range=cfg.ppo.clip, ent_coef=cfg.ppo.entropy_coef, vf_coef=cfg.ppo.value_coef,
        max_grad_norm=cfg.ppo.max_grad_norm, device="cpu", seed=0, verbose=0,
        policy_kwargs={"lstm_hidden_size": cfg.policy.hidden_size, "n_lstm_layers": cfg.policy.num_layers,
                       "shared_lstm": True, "enable_critic_lstm": False, "net_arch": []})
    try:
        model.learn(total_timesteps=WARMUP_UPDATES * n * t)
        t0 = time.perf_counter()
        model.learn(total_timesteps=updates * n * t, reset_num_timesteps=False)
        seconds = time.perf_counter() - t0
    finally:
        venv.close()
    return {"row": "learner-sb3", "steps": updates * n * t, "seconds": seconds}


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_learner(updates: int) -> list[dict]:
    """The three rows, one after the other in this process (peak RSS: of the process so far)."""
    rows = []
    for run in (run_env_only, run_ours, run_sb3):
        rows.append({**run(updates), "peak_rss_mb": _peak_rss_mb()})
    return rows


SAC_PARTS = ("actor_sample", "env_step", "buffer_add", "buffer_sample", "update")


def run_mapmm_sac(iterations: int, config: str = "mapmm_task2_ssd", overrides: tuple[str, ...] = ()) -> dict:
    """Where the time of a map-based SAC training goes: `iterations` vector steps of the config's
    training loop (actor sample, env step, replay add, then `updates_per_step` × (replay sample,
    SAC update)), each part timed on its own, after one untimed iteration; updates from the first
    step on (`learning_starts=0`), one torch thread; `overrides` on top of the config (tests)."""
    from .config import load_config
    from .train.__main__ import resolve_config
    from .train.config import TrainConfig
    from .train.sac_trainer import SACTrainer

    torch.set_num_threads(1)
    run_dir = tempfile.mkdtemp(prefix="hpd_bench_sac_")
    cfg = load_config(TrainConfig, resolve_config(config),
                      ["log.progress=false", "log.tensorboard=false", "sac.learning_starts=0", f"log.run_dir={run_dir}",
                       *overrides])
    trainer = SACTrainer(cfg)
    env, agent, buf, sac = trainer.env, trainer.agent, trainer.buffer, cfg.sac
    seconds = dict.fromkeys(SAC_PARTS, 0.0)
    clock = time.perf_counter

    try:
        for it in range(iterations + 1):
            if it == 1:
                seconds = dict.fromkeys(SAC_PARTS, 0.0)
            t0 = clock()
            action = trainer.act()
            t1 = clock()
            stepped = env.step(action)
            t2 = clock()
            trainer.store_step(action, *stepped)  # the trainer's own storing: flatten, final obs, replay add
            t3 = clock()
            seconds["actor_sample"] += t1 - t0
            seconds["env_step"] += t2 - t1
            seconds["buffer_add"] += t3 - t2
            for _ in range(int(sac.updates_per_step)):
                t0 = clock()
                batch = buf.sample(sac.batch_size)
                t1 = clock()
                agent.update(batch)
                seconds["buffer_sample"] += t1 - t0
                seconds["update"] += clock() - t1
    finally:
        env.close()
    total = sum(seconds.values())
    return {"row": f"mapmm-sac-{config.removeprefix('mapmm_')}", "steps": iterations * env.num_envs, "seconds": total,
            "updates_per_vector_step": int(sac.updates_per_step),
            "part_share": {k: v / total for k, v in seconds.items()},
            "part_ms_per_vector_step": {k: 1000.0 * v / iterations for k, v in seconds.items()}}
