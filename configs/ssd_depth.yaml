# Issue 12's depth run: ssd_state.yaml (SSD, λ = 0.05, the same task mix, LSTM, learner and
# 150k-step schedule) on the benchmark's own observations — head + arm depth through ResNet18
# (GroupNorm), proprioception and goal, no privileged waypoint. Compared with ssd_state at equal
# steps (eval/experiments/ssd_state/depth_vs_state.png). 64 × 64 depth, not ssd_easy's 128 × 128:
# on one CPU thread a 128² PPO update (4 epochs over 1,024 frames through ResNet18, plus the
# teachers' passes) took more than 10 CPU minutes, so a session would see a handful of updates.
base: ssd_state.yaml
env:
  obs_mode: depth
  camera_size: 64
  waypoint_obs: false
policy:
  resnet: resnet18
log:
  run_dir: runs/ssd_depth
