# One sub-skill alone with recurrent PPO in state mode (privileged positions, no images), CPU scale:
# the check that the task is learnable at all before SSD combines them. Pick the skill with
# env.tasks (skill_pick_state.yaml etc. do). The waypoint observation stands in for the walls state
# mode cannot see. A smaller core than the paper's 2×512 LSTM: 2 CPU cores, a few million steps.
env:
  episodes: train
  difficulty: null          # easy and hard training episodes
  obs_mode: state
  waypoint_obs: true
  tasks: {pick: 8}
policy:
  hidden_size: 256
  num_layers: 1
  state_mlp: [256, 256]
  # std 0.6 on the arm and base, 0.5 on the grasp, the mean squashed by tanh (the default), and
  # AuxDistill's entropy bonus (the default 0.001). Measured on place (eval/experiments/skills_state):
  # with an unsquashed mean, grasp std 0.3 and no entropy bonus the policy learned to carry the
  # object to the goal and then never let go (success 0.06 at 50k steps, 0.00 at 120k); with these,
  # releases near the goal kept happening (0.23 at 58k).
  log_std_init: [-0.5, -0.5, -0.5, -0.5, -0.5, -0.5, -0.5, -0.5, -0.5, -0.7]
ppo:
  rollout_steps: 128
  epochs: 4
  num_minibatches: 4
  lr: 3.0e-4
  lr_final: 3.0e-5
  max_grad_norm: 0.5
  gamma: 0.99
ssd:
  enabled: false
total_steps: 2_000_000
torch_threads: 1
log:
  run_dir: runs/skill_pick_state
  checkpoint_every: 10
