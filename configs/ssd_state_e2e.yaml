# Issue 12's control (iii): end-to-end recurrent PPO on the main task alone (all 8 envs), no
# sub-skills, no distillation; otherwise ssd_state.yaml (network, budget, episodes).
base: ssd_state.yaml
env:
  tasks: {main: 8}
ssd:
  enabled: false
log:
  run_dir: runs/ssd_state_e2e
