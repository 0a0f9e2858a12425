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
    seeds: 1
    note: scripted expert (A* base path, IK arm, magic grasp); 1 seed (17 min on 2 quiet CPU cores). Re-run on
      2026-12-16 after the env refactor (seeded resets now rebuild the scene) - every outcome equals
      eval/certification/; 42 of the 300 episodes took a different number of steps (22 by at most 5, at most 284),
      the CPU physics not being bit-for-bit across processes. The run before it had two swapped outcomes (hard 99,
      hard 118)
  - id: random
    name: Random policy
    policy: random
    seeds: 1
    note: uniform actions in [-1, 1]; 1 seed (each episode runs the full 1500 steps, ~7 s of CPU)
