# navigate alone, recurrent PPO, state mode (see skill_state.yaml).
base: skill_state.yaml
env:
  tasks: {navigate: 8}
log:
  run_dir: runs/skill_navigate_state
