"""Does a SAC checkpoint's critic prefer the reactive reference's door pull to its own actor's?

    python scripts/mapmm_pull_critic.py CKPT [CKPT ...] [--puller checkpoint|reference] [--num 100]
           [--seed 2001] [--grid K] --out FILE.json

Plays `--num` freshly generated `open` episodes (seed 2001, as `mapmm_open_pull.py`); the
checkpoint's actor (tanh of the mean) reaches and grasps the handle, and the pull (`door_open`) is
done by the actor (`--puller checkpoint`, the default) or by the reactive reference with look-ahead
1 (`--puller reference`). The reference is asked on every step either way, so at every pull step
both actions are known for the same observation, and the checkpoint's own twin critic scores both:
min(Q1, Q2)(o, a_actor) against min(Q1, Q2)(o, a_reference).

What the numbers mean: Q(o, a) is the value of taking `a` once and then following the actor, so a
critic that rates the reference's action lower says that one step of the reference's pull, the
actor acting afterwards, is worse than the actor's step — not that the reference's whole pull is
worse. If the critic rated the reference's action higher, the actor's update (toward higher Q)
would move toward it; if it rates it lower, nothing in SAC's update pulls the actor toward the
reference's way of pulling. Per checkpoint the output has, over all pull steps and split by whether
the episode was completed: the mean of both Q values, the share of steps where the reference's is
higher, the median difference (reference − actor) and the mean |forward| and |yaw| commands of
both (shares of the limits). `--grid K` also scores a K × K grid of actions over [-1, 1]² at every
pull step and reports how far the grid's best action is from the actor's (its mean |Δv|, |Δω|)
and how much higher its Q is: whether the actor sits at its critic's maximum (SAC's actor
maximises Q − α·log π, so with α well above zero it need not sit exactly there); and the share of
pull steps at which Q over yaw has two peaks, one at a left turn and one at a right turn (|ω| ≥ 0.3
of the limit), both above the best nearly straight command (|ω| ≤ 0.1): a Gaussian actor fitted
to such a Q centres between them and drives straight.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from hpd_rearrange.io_utils import atomic_write_text
from hpd_rearrange.mapmm.env import GOAL_NAMES
from hpd_rearrange.mapmm.evaluate import CheckpointPolicy, play_episodes
from hpd_rearrange.mapmm.generator import generate_episode
from hpd_rearrange.mapmm.reference import _ReactiveOnEnv
from hpd_rearrange.mapmm.spec import SUBSKILL_EVAL_SEED
from hpd_rearrange.train.checkpoint import field, load_checkpoint, load_weights

OPEN = GOAL_NAMES.index("door_open")


def load_critic(path: str, checkpoint: CheckpointPolicy):
    """The checkpoint's twin critic, built like its actor (same layout and map encoder)."""
    from hpd_rearrange.policy.sac_nets import TwinQ

    ckpt = load_checkpoint(path)
    arch = field(path, ckpt, "architecture")
    enc = arch.get("map_encoder") or {}
    net = {} if not enc else {"map_channels": enc["channels"], "map_features": enc["features"],
                              "map_first_stride": enc["first_stride"]}
    critic = TwinQ(checkpoint.layout.dim, checkpoint.actor.mean.out_features, arch["hidden"],
                   layout=checkpoint.layout, **net)
    load_weights(path, critic, field(path, ckpt, "agent", "critic"))
    return critic.eval().requires_grad_(False)


class ScoredPull:
    """`play_episodes`' policy: the actor until the handle is held; then `puller` acts, and both
    actions of every pull step are scored by the critic (kept in `last` for the step hook)."""

    def __init__(self, checkpoint: CheckpointPolicy, critic, puller: str, grid: int = 0):
        if puller not in ("checkpoint", "reference"):
            raise ValueError(f"puller: expected 'checkpoint' or 'reference', got {puller!r}")
        self.checkpoint, self.critic, self.puller = checkpoint, critic, puller
        axis = torch.linspace(-1.0, 1.0, grid) if grid else torch.zeros(0)
        self.grid = torch.cartesian_prod(axis, axis) if grid else None  # (K², 2)
        self.reference = _ReactiveOnEnv(1)
        self.env_overrides = checkpoint.env_overrides
        self.last = None

    @torch.no_grad()
    def __call__(self, obs, env):
        a_actor, a_ref = self.checkpoint(obs, env), self.reference(obs, env)
        rows = torch.arange(env.num_envs)
        pull = env.goal_codes[rows, env.goal_index.clamp(max=env.goal_codes.shape[1] - 1)] == OPEN
        features = self.critic.encoder(self.checkpoint.layout.flatten(obs))
        q_actor = torch.minimum(*self.critic.heads(features, a_actor))
        q_ref = torch.minimum(*self.critic.heads(features, a_ref))
        best_q, best_a = q_actor.clone(), a_actor.clone()
        two_peaks = torch.zeros_like(pull)
        if self.grid is not None and pull.any():  # only pull rows are logged: score the grid there
            at = pull.nonzero().squeeze(1)
            n, k = at.numel(), self.grid.shape[0]
            f = features[at].repeat_interleave(k, 0)
            q = torch.minimum(*self.critic.heads(f, self.grid.repeat(n, 1))).view(n, k)
            best_q[at], idx = q.max(1)
            best_a[at] = self.grid[idx]
            # Q over yaw with two maxima, one turning each way, above the best nearly straight command:
            # a Gaussian actor fitted to it centres between them, i.e. drives straight
            w = self.grid[:, 1]
            band = lambda sel: q[:, sel].max(1).values  # noqa: E731
            straight = band(w.abs() <= 0.1 + 1e-6)
            two_peaks[at] = (band(w >= 0.3 - 1e-6) > straight) & (band(w <= -0.3 + 1e-6) > straight)
        self.last = (pull, q_actor, q_ref, a_actor, a_ref, best_q, best_a, two_peaks)
        acting = a_ref if self.puller == "reference" else a_actor
        return torch.where(pull.unsqueeze(1), acting, a_actor)


def summarize(steps: np.ndarray, grid: bool = False) -> dict | None:
    """steps: (S, 10) = q_actor, q_ref, actor v, actor w, reference v, reference w, the grid's best
    Q, v, w, and whether Q over yaw had a peak on each side above the straight band (0/1)."""
    if len(steps) == 0:
        return None
    gap = steps[:, 1] - steps[:, 0]
    best = {} if not grid else {
        "grid_best_minus_actor_q": round(float(np.mean(steps[:, 6] - steps[:, 0])), 3),
        "grid_best_minus_actor_abs_v_w": [round(float(np.abs(steps[:, 7] - steps[:, 2]).mean()), 3),
                                          round(float(np.abs(steps[:, 8] - steps[:, 3]).mean()), 3)],
        "grid_best_abs_v_w": [round(float(np.abs(steps[:, k]).mean()), 3) for k in (7, 8)],
        "share_yaw_two_peaks": round(float(steps[:, 9].mean()), 3)}
    return {"steps": len(steps), **best, "q_actor": round(float(steps[:, 0].mean()), 3),
            "q_reference": round(float(steps[:, 1].mean()), 3),
            "share_reference_higher": round(float((gap > 0).mean()), 3),
            "median_reference_minus_actor": round(float(np.median(gap)), 3),
            "actor_abs_v_w": [round(float(np.abs(steps[:, k]).mean()), 3) for k in (2, 3)],
            "reference_abs_v_w": [round(float(np.abs(steps[:, k]).mean()), 3) for k in (4, 5)]}


def probe(path: str, num: int, seed: int, puller: str, grid: int = 0) -> dict:
    checkpoint = CheckpointPolicy(path)
    pol = ScoredPull(checkpoint, load_critic(path, checkpoint), puller, grid)
    eps = [generate_episode("open", i, seed) for i in range(num)]
    logged: list[tuple] = []

    def on_step(start, obs, action, goal, info, live):
        pull, q_actor, q_ref, a_actor, a_ref, best_q, best_a, two_peaks = pol.last
        for r in (live & pull).nonzero().flatten().tolist():
            logged.append((start + r, float(q_actor[r]), float(q_ref[r]), *a_actor[r].tolist(), *a_ref[r].tolist(),
                           float(best_q[r]), *best_a[r].tolist(), float(two_peaks[r])))

    records = play_episodes(eps, "task2", pol, on_step=on_step)
    completed = np.array([r["completed"] for r in records])
    h = np.array(logged, dtype=float).reshape(-1, 11)
    ok = completed[h[:, 0].astype(int)] if len(h) else np.zeros(0, bool)
    g = grid > 0
    return {"checkpoint": path, "step": int(checkpoint.info["step"]), "puller": puller, "grid": grid,
            "completed": f"{int(completed.sum())}/{num}", "pull_steps": len(h),
            "all": summarize(h[:, 1:], g), "completed_episodes": summarize(h[ok, 1:], g),
            "failed_episodes": summarize(h[~ok, 1:], g)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--puller", choices=("checkpoint", "reference"), default="checkpoint")
    p.add_argument("--num", type=int, default=100)
    p.add_argument("--seed", type=int, default=SUBSKILL_EVAL_SEED)
    p.add_argument("--grid", type=int, default=0, metavar="K")
    p.add_argument("--out", required=True)
    args = p.parse_args()
    if args.num < 1:
        p.error(f"--num must be ≥ 1, got {args.num}")
    if args.grid == 1 or args.grid < 0:
        p.error(f"--grid must be 0 (off) or ≥ 2, got {args.grid}")
    torch.set_num_threads(1)
    doc = {"episodes": f"generated open episodes 0–{args.num - 1}, seed {args.seed}", "checkpoints": []}
    for c in args.checkpoints:
        doc["checkpoints"].append(probe(c, args.num, args.seed, args.puller, args.grid))
        print(json.dumps(doc["checkpoints"][-1]))
    atomic_write_text(Path(args.out), json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
