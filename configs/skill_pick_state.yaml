# pick alone, recurrent PPO, state mode (see skill_state.yaml).
base: skill_state.yaml
env:
  tasks: {pick: 8}
log:
  run_dir: runs/skill_pick_state
