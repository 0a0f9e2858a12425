# Tab. II baseline "RL&KL": as rl_finetune plus kl_coef·KL(π̂(·|o) ‖ π_prior(·|o)) in the loss
# ("the technical route in SSD", so kl_coef defaults to SSD's λ = 0.05).
base: rl_finetune.yaml
finetune:
  method: rl_kl
  kl_coef: 0.05
log:
  run_dir: runs/rl_kl_finetune
