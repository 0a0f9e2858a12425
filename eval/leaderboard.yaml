# The published rows of eval/LEADERBOARD.md. Regenerate the table (evaluating every row whose result
# is missing or stale) with:
#
#   python -m hpd_rearrange.eval.leaderboard
#
# Fields: id (folder under eval/results/), name (shown in the table), policy (random | oracle | checkpoint),
# checkpoint (path, for policy: checkpoint), seeds (default 3), episodes_limit (null: every episode),
# splits (default [easy, hard]), note.
rows:
  - id: oracle
    name: Oracle expert (privileged state)
    policy: oracle
    seeds: 3
    note: scripted expert (A* base path, IK arm with the roll-joint fallback, level shelf pick, magic grasp), the
      expert of eval/certification/ (digest bde807313252a023); 3 seeds, 1 worker, 2 h 31 min on the 2-core machine
      shared with BC depth training and evaluation, demo rendering and a test run. The seed changes no start state (the episode fixes it) and the expert samples
      nothing, so the seeds differ only where the CPU physics is not bit-for-bit across processes
  - id: random
    name: Random policy
    policy: random
    seeds: 1
    note: uniform actions in [-1, 1]; 1 seed (each episode runs the full 1500 steps, ~7 s of CPU)
  - id: bc_state
    name: BC state (privileged state, 70 main-task demos)
    policy: checkpoint
    checkpoint: runs/bc_state_main/checkpoints/last.pt
    seeds: 1
    episodes_limit: 25
    note: behaviour cloning of the state-mode policy (MLP + 1-layer 256 LSTM, privileged positions and waypoint, no
      images) from the first 70 of 102 oracle main-task demos (63 train + 7 held out; hindsight grasp labels; 2,000
      updates of 16 x 32-step windows). Reduced run (first 25 episodes of each split, 1 seed). The checkpoint is not
      in git; rebuild it with `python -m hpd_rearrange.oracle demos --task main --num 100 --waypoint-obs --out
      demos/main` and `python -m hpd_rearrange.train --config bc_state "bc.demos=[demos/main]"
      bc.max_demos_per_folder=70 total_steps=1024000 log.run_dir=runs/bc_state_main`
  - id: bc_depth
    name: BC depth (70 main-task demos, reduced training)
    policy: checkpoint
    checkpoint: runs/bc_depth_main/checkpoints/last.pt
    seeds: 1
    episodes_limit: 25
    note: behaviour cloning of the depth policy (ResNet18 with GroupNorm over head + arm depth 128x128, proprioception
      and goal, no waypoint; the same 1-layer 256 LSTM, hindsight grasp labels and first 70 main-task demos as BC
      state, 63 train + 7 held out) at a reduced budget - 500 updates of 4 x 32-step windows (64,000 demo steps; BC
      state had 2,000 x 16 x 32), as far as 50 min of one CPU thread allowed. Reduced run (first 25 episodes of each
      split, 1 seed). Rebuild it with `python -m hpd_rearrange.oracle render demos/main --obs-mode depth --out
      demos/main_depth`, then `python -m hpd_rearrange.train --config bc_depth bc.max_demos_per_folder=70
      bc.batch_sequences=4 total_steps=64000 bc.log_interval=100 log.checkpoint_every=1 log.run_dir=runs/bc_depth_main`
  - id: ssd_state
    name: SSD state (privileged state + waypoint, 150k steps)
    policy: checkpoint
    checkpoint: runs/experiments/state_ssd_s0/checkpoints/last.pt
    seeds: 1
    episodes_limit: 25
    note: recurrent PPO + SSD (lambda = 0.05), configs/ssd_state.yaml - the main task x4 and one instance of each
      sub-skill, state mode with the privileged waypoint, 1x256 LSTM, 150k environment steps on the easy training
      episodes (training seed 0 of issue 12's controls, eval/experiments/ssd_state). Reduced run (first 25 episodes
      of each split, 1 seed). The checkpoint is not in git; rebuild it with `python -m hpd_rearrange.experiments
      run ssd_state --seeds 1`
  - id: ssd_depth
    name: SSD depth (reduced training)
    policy: checkpoint
    checkpoint: runs/ssd_depth_s0/checkpoints/last.pt
    seeds: 1
    episodes_limit: 10
    note: configs/ssd_depth.yaml - ssd_state's setting on head + arm depth through ResNet18 (GroupNorm), no
      waypoint, 64x64 depth, stopped at 32,768 environment steps (40 min on the 2-core CPU machine). Reduced run (first 10
      episodes of each split, 1 seed). Rebuild with `python -m hpd_rearrange.train --config ssd_depth
      log.run_dir=runs/ssd_depth_s0`, stopped with Ctrl-C where wanted
