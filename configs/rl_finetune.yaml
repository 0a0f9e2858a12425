# Tab. II baseline "RL": fine-tune the ssd_easy prior with plain PPO on the hard episodes'
# reward ωR + R⁺ (= the new task's own reward for ω = 1), no constraint to the prior.
base: spd_easy_to_hard.yaml
finetune:
  method: rl
ppo:
  entropy_coef: 0.001
log:
  run_dir: runs/rl_finetune
