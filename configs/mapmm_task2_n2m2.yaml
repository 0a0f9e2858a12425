# N²M²-style baseline on Task 2: mapmm_task2_ssd's settings on the main task alone, no SSD.
base: mapmm_task2_ssd.yaml
mapmm:
  tasks: {main: 64}
ssd:
  enabled: false
log:
  run_dir: runs/mapmm_task2_n2m2
