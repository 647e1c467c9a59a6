"""The vehicle limits that guidance, the safety filter, the thrust controller and the scenario checks share."""

from __future__ import annotations

import math

__all__ = ["GRAVITY", "MAX_TILT_RAD", "deliverable_acceleration"]

GRAVITY = 9.81
MAX_TILT_RAD = math.radians(30.0)
"""The thrust controller's tilt limit (physics.control.AttitudeGains.max_tilt defaults to it)."""


def deliverable_acceleration(max_tilt: float = MAX_TILT_RAD, gravity: float = GRAVITY) -> float:
    """Largest a_max (m/s²) whose whole ball ‖a‖ ≤ a_max keeps the thrust vector a + g e_z in the tilt cone:
    g sin(tilt)."""
    return gravity * math.sin(max_tilt)
