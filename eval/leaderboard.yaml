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
      expert of eval/certification/ (digest bde807313252a023); 3 seeds, 1 worker on the 2-core machine shared with
      two map-based trainings. The seed changes no start state (the episode fixes it) and the expert samples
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
