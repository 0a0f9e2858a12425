# SSD on the easy episodes of the training split: the main task and the four sub-skills in one
# loop, λ = 0.05 distillation on main-task samples (Eq. 4, Algorithm 1). Vision: head + arm depth.
# The paper's architecture with the CPU-trainable encoder (ResNet18; paper_scale.yaml: ResNet50),
# 2-layer LSTM 512, AuxDistill's PPO values (the TrainConfig defaults). Stage 1 of Tab. III's
# "SSD (Easy) + SPD (Hard)"; spd_easy_to_hard.yaml starts from its last checkpoint.
env:
  episodes: train
  difficulty: easy
  obs_mode: depth
  camera_size: 128
  tasks: {main: 4, navigate: 1, pick: 1, place: 1, open: 1}
policy:
  resnet: resnet18
ssd:
  enabled: true
  coef: 0.05
total_steps: 5_000_000
log:
  run_dir: runs/ssd_easy
  checkpoint_every: 50
