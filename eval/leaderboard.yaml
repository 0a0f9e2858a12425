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
