# The paper's scale (section V-A), for GPU machines: ResNet50 depth encoder, 2-layer LSTM 512,
# 475M environment steps, lr 3e-4 decayed linearly to 0; AuxDistill's γ = 0.999 for the main task.
# The learner runs on the GPU (`device: cuda`); the 32 environments are simulated on the CPU in
# 14 worker processes (the vector env has no GPU-simulation path yet). Launch one process per GPU:
#   torchrun --nproc_per_node=8 -m hpd_rearrange.train --config paper_scale
base: ssd_easy.yaml
env:
  sim_backend: cpu
  workers: 14
  tasks: {main: 16, navigate: 4, pick: 4, place: 4, open: 4}
policy:
  resnet: resnet50
ppo:
  # 32 envs × 128 steps: 8 minibatches of 512 sequences-steps keep ResNet50's activations for
  # one backward pass (two 128×128 depth images per step) well inside an 80 GB GPU.
  num_minibatches: 8
  lr: 3.0e-4
  lr_final: 0.0
  lr_schedule: linear
  task_gamma: {main: 0.999}
total_steps: 475_000_000
device: cuda
log:
  run_dir: runs/paper_scale
  checkpoint_every: 100
