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
    note: scripted expert (A* base path, IK arm, magic grasp); 1 seed (17 min on 2 CPU cores). The expert is
      deterministic but the CPU physics is not bit-for-bit across processes - against eval/certification/ 54 of the
      300 episodes took a different number of steps (35 of them by at most 5, at most 229) and two swapped outcome
      (hard 99 solved, hard 118 timed out); earlier runs of the same expert lost hard 166
  - id: random
    name: Random policy
    policy: random
    seeds: 1
    note: uniform actions in [-1, 1]; 1 seed (each episode runs the full 1500 steps, ~7 s of CPU)
