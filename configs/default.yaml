# What `python -m hpd_rearrange.train` (and `make train`) runs with no --config: a few-minute
# CPU run of issue 12's SSD setting (ssd_state.yaml: state mode with the privileged waypoint, the
# main task ×4 and one instance of each sub-skill, 1×256 LSTM, λ = 0.05) on the easy training
# episodes. Long enough for navigate's success to leave zero, far too short for the main task;
# eval/experiments/ssd_state shows the same setting at 150k steps × 3 seeds.
base: ssd_state.yaml
total_steps: 30_720
log:
  run_dir: runs/default
