# Issue 12's controls, (i) SSD: the main task and the four sub-skills in one recurrent-PPO loop,
# λ = 0.05 (Eq. 4 on main-task samples), state mode (privileged positions, no images) with the
# privileged waypoint, on the easy training episodes. The CPU-scale settings of skill_state.yaml
# (1×256 LSTM, tanh mean, per-dimension initial std, entropy bonus), measured there on each
# sub-skill alone. ssd_state_lambda0.yaml and ssd_state_e2e.yaml change only what their
# control isolates; `python -m hpd_rearrange.experiments run ssd_state` trains all three × 3 seeds.
base: skill_state.yaml
env:
  difficulty: easy
  tasks: {main: 4, navigate: 1, pick: 1, place: 1, open: 1}
ppo:
  # AuxDistill's discount for the 1500-step main task; the sub-skills keep 0.99 (≤ 500 steps).
  task_gamma: {main: 0.999}
ssd:
  enabled: true
  coef: 0.05
total_steps: 150_000
log:
  run_dir: runs/ssd_state
