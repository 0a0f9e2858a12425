# Issue 12's depth run: ssd_state.yaml (SSD, λ = 0.05, the same task mix, LSTM, learner and
# 150k-step schedule) on the benchmark's own observations — head + arm depth through ResNet18
# (GroupNorm), proprioception and goal, no privileged waypoint. Compared with ssd_state at equal
# steps (eval/experiments/ssd_state/depth_vs_state.png). 64 × 64 depth, not ssd_easy's 128 × 128:
# at 128² the first update (a 1,024-step rollout, then 4 epochs through ResNet18 plus the
# teachers' passes, one CPU thread) had not finished after 11 CPU minutes.
base: ssd_state.yaml
env:
  obs_mode: depth
  camera_size: 64
  waypoint_obs: false
policy:
  resnet: resnet18
log:
  run_dir: runs/ssd_depth
