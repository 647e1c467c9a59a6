"""Platoon positions for the SIM tests: slots of a platoon flying past the station at the origin."""

from __future__ import annotations

import numpy as np


def corridor(n: int, m: int = 3, x0: float = -800.0, x1: float = 800.0) -> np.ndarray:
    """(n, m, 3) positions: n slots from x0 to x1, the platoon 40 m apart along x at y = 100 m, z = 100 m (141 m to
    812 m from the station at the origin with the defaults)."""
    q = np.zeros((n, m, 3))
    q[:, :, 0] = np.linspace(x0, x1, n)[:, None] + 40.0 * (np.arange(m) - (m - 1) / 2.0)
    q[:, :, 1] = 100.0
    q[:, :, 2] = 100.0
    return q
