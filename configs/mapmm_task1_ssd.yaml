# N²M²+SSD on the map-based system's Task 1 (paper Tab. I; section V-A (1)): the base policy
# trained with SAC at N²M²'s settings, the main task (32 envs) beside its sub-skills (8 envs
# each), and Eq. 4's distillation term (λ = 0.05) on main-task samples. 1e6 environment steps
# over all 64 envs. `python -m hpd_rearrange.train --config mapmm_task1_ssd`
algo: sac
env_kind: mapmm
mapmm:
  main_task: task1
  tasks: {main: 32, navigate: 8, avoid: 8, pick: 8, place: 8}
ssd:
  enabled: true
  coef: 0.05
  subskills: [navigate, avoid, pick, place]
sac:
  # CPU-sized networks: at N²M²'s MLP [512, 512, 256] and conv [16, 32, 64] one update took
  # 242 ms on this 2-core machine, with [256, 256] and [8, 16, 32] 83 ms (single thread, loaded).
  hidden: [256, 256]
  map_channels: [8, 16, 32]
  map_features: 256
  lr: 1.0e-4
  lr_final: 1.0e-6             # linear decay over the run (paper, N²M²)
  gamma: 0.99
  tau: 0.001
  batch_size: 256
  buffer_size: 100000
  learning_starts: 10000
  # 1 gradient step per 16 env steps (N²M²: ~1 per 10): 62.5k updates in 1e6 steps, ~1.5 h of
  # one core; at N²M²'s ratio the updates alone would take ~2.3 h.
  updates_per_step: 4.0
  max_grad_norm: 10.0
  alpha: 1.0
  auto_alpha: true             # target entropy −|A| = −2
  log_interval: 10             # vector steps (640 env steps) per logged update
total_steps: 1000000
seed: 0
log:
  run_dir: runs/mapmm_task1_ssd
  checkpoint_every: 100        # logged updates (64k env steps) between checkpoints
