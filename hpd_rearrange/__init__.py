"""hpd_rearrange: Fetch mobile-manipulation rearrangement benchmark with Hierarchical Policy Distillation."""

__version__ = "0.1.0"
