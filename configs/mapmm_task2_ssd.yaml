# N²M²+SSD on Task 2 (two rooms and a door; paper Tab. I): the main task (24 envs) beside the
# five sub-skills (8 envs each, opening included), λ = 0.05, the Task 1 settings otherwise.
base: mapmm_task1_ssd.yaml
mapmm:
  main_task: task2
  tasks: {main: 24, navigate: 8, avoid: 8, pick: 8, place: 8, open: 8}
ssd:
  subskills: [navigate, avoid, pick, place, open]
log:
  run_dir: runs/mapmm_task2_ssd
