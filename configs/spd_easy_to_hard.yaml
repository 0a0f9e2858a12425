# SPD from an ssd_easy checkpoint to the hard episodes of the training split (Tab. III, stage 2).
# The new task X0⁺ is the hard main task: R⁺ = reward − ω·prior_reward, prior_reward being the
# easy task's reward function; per step r̃ = R⁺ + ω'·log π_prior(a|o) − α̂·log π̂(a|o) (the PPO
# form of Eq. 6–8, see hpd_rearrange/algos/spd.py), α̂ = ω' = 1.0. SSD keeps running alongside
# (Algorithm 1 does both). The entropy enters through α̂ in the reward, so PPO's own entropy
# bonus is off. The evaluation splits (easy / hard) are never trained on.
base: ssd_easy.yaml
env:
  difficulty: hard
finetune:
  method: spd
  prior: runs/ssd_easy/checkpoints/last.pt
  omega: 1.0
  omega_prime: 1.0
  alpha_hat: 1.0
  entropy_mode: reward
ppo:
  entropy_coef: 0.0
log:
  run_dir: runs/spd_easy_to_hard
