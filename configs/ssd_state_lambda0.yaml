# Issue 12's control (ii): ssd_state.yaml with λ = 0 — the same multi-task loop, task mix,
# network and budget, without the distillation term. Isolates Eq. 4.
base: ssd_state.yaml
ssd:
  enabled: false
log:
  run_dir: runs/ssd_state_lambda0
