"""How far a mean-bounded fine-tune is from its prior in the prior's own log-density.

    python scripts/mapmm_prior_gap.py CKPT [--states 8192] [--prior-bound none|run] --out FILE.json

CKPT is a Table II fine-tune's checkpoint (SAC with `finetune.method`, its replay buffer inside).
On `--states` transitions drawn from that buffer (the states the fine-tune visited, every task id
it trains), it compares the prior π — read unbounded as it was trained (`--prior-bound none`, how
fine-tunes read it before 2026-12-25) or under the run's bound (`run`, how they read it since) —
with two policies:
- `bounded_prior`: the prior's weights under the run's bound, i.e. the fine-tune at step 0;
- `finetuned`: the checkpoint's actor.
For each: the mean log π(a|o) of its own sampled actions under the prior (what SPD's Eq. 6/8 add
with weight ω'), its own log π̂, the gap between them (mean and 1 / 10 / 50% quantiles, share of
states below −100), and the mean KL(· ‖ π) of the pre-squash Gaussians (RL&KL's term). Also the
share of the prior's means past 5 (per entry and per state) and their p99 and largest |μ|.
A gap of 0 for `bounded_prior` means the fine-tune can start exactly at its prior.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from pathlib import Path

import torch

from hpd_rearrange.config import load_config
from hpd_rearrange.io_utils import atomic_write_text
from hpd_rearrange.policy import distributions as D
from hpd_rearrange.train import make_trainer
from hpd_rearrange.train.checkpoint import load_checkpoint
from hpd_rearrange.train.config import TrainConfig


def gap_stats(prior, policy, obs: torch.Tensor) -> dict:
    _, u, log_self = policy.sample(obs)
    log_prior = prior.log_prob_pre_squash(obs, u)
    gap = log_prior - log_self
    q = gap.quantile(torch.tensor([0.01, 0.1, 0.5]))
    return {"log_pi_prior_mean": float(log_prior.mean()), "log_pi_self_mean": float(log_self.mean()),
            "gap_mean": float(gap.mean()), "gap_quantiles_1_10_50": [float(x) for x in q],
            "share_gap_below_-100": float((gap < -100).float().mean()),
            "kl_to_prior_mean": float(D.kl(*policy.dist(obs), *prior.dist(obs)).mean())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoint")
    p.add_argument("--states", type=int, default=8192)
    p.add_argument("--prior-bound", choices=("none", "run"), default="none")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    ckpt = load_checkpoint(args.checkpoint)
    cfg = load_config(TrainConfig, None, ["torch_threads=1"], base=ckpt["config"])
    if not cfg.finetune.active or cfg.algo != "sac":
        print(f"{args.checkpoint}: not a SAC fine-tune (finetune.method is {cfg.finetune.method!r})", file=sys.stderr)
        return 2
    trainer = make_trainer(cfg, args.checkpoint)
    if trainer.buffer.size == 0:
        print(f"{args.checkpoint}: its replay buffer is empty (saved with sac.checkpoint_buffer=false?)", file=sys.stderr)
        return 2
    # `run`: the prior as the trainer reads it (`sac_trainer.tighter_bound`); `none`: without a bound
    actor, prior = trainer.agent.actor, copy.deepcopy(trainer.agent.prior)
    if args.prior_bound == "none":
        prior.max_abs_mean = None
    bounded = copy.deepcopy(trainer.agent.prior)
    bounded.max_abs_mean = actor.max_abs_mean
    torch.manual_seed(args.seed)
    obs = trainer.buffer.sample(args.states).obs
    with torch.no_grad():
        mean, log_std = prior.dist(obs)
        past = mean.abs() > 5
        out = {"checkpoint": str(args.checkpoint), "step": ckpt.get("step"), "states": args.states,
               "prior_read": args.prior_bound, "run_bound": actor.max_abs_mean,
               "prior_mean_abs_gt5_entries": float(past.float().mean()),
               "prior_mean_abs_gt5_states": float(past.any(1).float().mean()),
               "prior_mean_abs_p99": float(mean.abs().flatten().quantile(0.99)),
               "prior_mean_abs_max": float(mean.abs().max()), "prior_log_std_mean": float(log_std.mean()),
               "bounded_prior": gap_stats(prior, bounded, obs), "finetuned": gap_stats(prior, actor, obs)}
    atomic_write_text(Path(args.out), json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
