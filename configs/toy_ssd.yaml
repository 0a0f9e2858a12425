# SSD on the pure-torch toy rearrangement (hpd_rearrange/toy_envs.py): no simulator, a few
# CPU minutes. The same trainer, logs and checkpoints as the real configs, with a small recurrent
# core and faster PPO settings suited to the toy; for checking a set-up, not for results.
env_kind: toy
env:
  difficulty: easy
  tasks: {main: 4, navigate: 2, pick: 2, place: 2, open: 2}
policy:
  # An unsquashed mean: with tanh the toy's grasp dimension saturates at +1 (grasping pays in
  # three tasks) and place can no longer release (measured: place success 0.49 → 0 by 180k steps
  # with tanh, ~0.25 kept without).
  mean_activation: none
  hidden_size: 128
  num_layers: 1
  state_mlp: [128, 128]
ppo:
  rollout_steps: 64
  lr: 1.0e-3
  max_grad_norm: 0.5
total_steps: 250_000
torch_threads: 1
log:
  run_dir: runs/toy_ssd
  checkpoint_every: 10
