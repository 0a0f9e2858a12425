# N²M²-style baseline on Task 1 (paper Tab. I): the same SAC settings and budget as
# mapmm_task1_ssd, trained on the main task alone (64 envs), no distillation.
base: mapmm_task1_ssd.yaml
mapmm:
  tasks: {main: 64}
ssd:
  enabled: false
log:
  run_dir: runs/mapmm_task1_n2m2
