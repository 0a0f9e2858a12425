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
# Memory: one PPO minibatch (8 envs × 128 steps / 2) backpropagates through the ResNet on 512
# steps at once, about 9 GB with ResNet18 on a CPU; raise ppo.num_minibatches to use less.
ssd:
  enabled: true
  coef: 0.05
total_steps: 5_000_000
log:
  run_dir: runs/ssd_easy
  checkpoint_every: 50
