"""Scripted experts with privileged state (arm inverse kinematics, base path following)."""
