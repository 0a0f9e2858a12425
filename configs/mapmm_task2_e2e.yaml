# End-to-End baseline on Task 2 (see mapmm_task1_e2e).
base: mapmm_task2_n2m2.yaml
mapmm:
  action_mode: joint
log:
  run_dir: runs/mapmm_task2_e2e
