# End-to-End baseline on Task 1 (paper Tab. I): the same SAC, budget and envs as
# mapmm_task1_n2m2, but the policy also outputs the 7 arm joint velocities (9-D action) and no
# IK runs; a step whose gripper misses the desired pose by the IK tolerance is an IK failure.
base: mapmm_task1_n2m2.yaml
mapmm:
  action_mode: joint
log:
  run_dir: runs/mapmm_task1_e2e
