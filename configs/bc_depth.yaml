# Behaviour cloning of the depth policy (head + arm depth through ResNet18, the benchmark's
# observations, no privileged waypoint) from oracle demos, the same LSTM core and cloning settings
# as bc_state.yaml so the two rows differ only in what the policy sees. Depth demos need not be
# recorded again: render the state demos (the expert's rollouts replayed from their start states):
#   python -m hpd_rearrange.oracle render demos/main --obs-mode depth --out demos/main_depth
base: bc_state.yaml
env:
  obs_mode: depth
  camera_size: 128
  waypoint_obs: false
policy:
  resnet: resnet18
bc:
  demos: [demos/main_depth]
log:
  run_dir: runs/bc_depth
