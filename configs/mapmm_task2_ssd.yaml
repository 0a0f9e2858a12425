# N²M²+SSD on Task 2 (two rooms and a door; paper Tab. I): the main task (24 envs) beside the
# five sub-skills (8 envs each, opening included), λ = 0.05, the Task 1 settings otherwise but
# twice the update ratio. Every Task 2 training (Tables I, II, IV) inherits this file.
base: mapmm_task1_ssd.yaml
mapmm:
  main_task: task2
  tasks: {main: 24, navigate: 8, avoid: 8, pick: 8, place: 8, open: 8}
ssd:
  subskills: [navigate, avoid, pick, place, open]
sac:
  # 1 gradient step per 8 env steps (125k updates in 1e6 steps; N²M²: ~1 per 10). At Task 1's
  # 1 per 16 every method stayed at 0 on Task 2, and the opening sub-skill trained alone learned
  # about twice as fast per env step at this ratio (eval/mapmm/table_notes.md, check 5).
  updates_per_step: 8.0
log:
  run_dir: runs/mapmm_task2_ssd
