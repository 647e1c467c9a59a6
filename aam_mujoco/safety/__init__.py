"""The safety filter (layer 0): barrier rows, the per-eVTOL QP with its least-violation fallback, and the escape
check. See docs/safety.md."""

from aam_mujoco.safety.filter import SafetyConfig, SafetyFilter

__all__ = ["SafetyConfig", "SafetyFilter"]
