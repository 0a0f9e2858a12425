"""Scripted experts with privileged state (arm inverse kinematics, base path following)."""

from pathlib import Path

# The files that decide the expert's actions: a result of the oracle is current while these are
# unchanged (certification resumes and the leaderboard's oracle row both key on them; editing the
# demo recorder or the CLI does not make them stale).
EXPERT_SOURCES = tuple(Path(__file__).parent / name for name in ("expert.py", "arm_plan.py", "arm_ik.py")) + (
    Path(__file__).parents[1] / "fetch_model.py",)
