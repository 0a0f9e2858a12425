# Behaviour cloning of the state-mode policy (privileged positions, no images) from oracle demos,
# all five tasks in one task-conditioned network (the skill_state core). Record the demos first:
#   for t in main navigate pick place open; do
#     python -m hpd_rearrange.oracle demos --task $t --num 200 --waypoint-obs --out demos/$t --workers 2; done
algo: bc
env:
  obs_mode: state
  waypoint_obs: true
policy:
  hidden_size: 256
  num_layers: 1
  state_mlp: [256, 256]
  log_std_init: [-0.5, -0.5, -0.5, -0.5, -0.5, -0.5, -0.5, -0.5, -0.5, -0.7]
bc:
  demos: [demos/main, demos/navigate, demos/pick, demos/place, demos/open]
  seq_len: 32
  batch_sequences: 16
  lr: 3.0e-4
total_steps: 5_000_000       # demo window steps: ~9.8k updates of 16 × 32
torch_threads: 1
log:
  run_dir: runs/bc_state
  checkpoint_every: 20
