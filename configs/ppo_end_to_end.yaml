# End-to-end recurrent PPO on the main task only (no sub-skills, no distillation): the baseline
# SSD is compared against. Same architecture, episodes and budget as ssd_easy.
base: ssd_easy.yaml
env:
  tasks: {main: 8}
ssd:
  enabled: false
log:
  run_dir: runs/ppo_end_to_end
