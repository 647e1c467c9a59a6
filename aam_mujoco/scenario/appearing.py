"""An obstacle that appears without warning ahead of the platoon, added to any scenario (the batch parameter
``obstacles.appearing``; ``Scenario.with_appearing_obstacle``).

Placement rule: a sphere of ``radius`` (default 50 m, the shipped appearing_obstacle's) present from ``appear_time``
(default 16 s) on, centred on the centreline at the arc length of the window [s_due + ``ahead_m``, length −
``ahead_m``] that is farthest from the surfaces of the other obstacles present at ``appear_time`` (s_due =
entry_speed · appear_time: where the leader is due when it appears; ``ahead_m`` = 300 m). With no other obstacle
it goes to the middle of the window. Refused (ScenarioError naming ``obstacles.appearing``) when the window is
empty or the best place leaves less than radius + platoon.safety_separation to another obstacle's surface.
"""

from __future__ import annotations

import numpy as np

from aam_mujoco.guidance.corridor import Corridor
from aam_mujoco.scenario.errors import ScenarioError
from aam_mujoco.scenario.tables import ObstacleConfig

__all__ = ["APPEARING_NAME", "appearing_obstacle"]

APPEARING_NAME = "appearing"
_STEP_M = 1.0           # arc-length resolution of the placement search


def appearing_obstacle(corridor: Corridor, entry_speed: float, safety_separation: float, centres: np.ndarray,
                       radii: np.ndarray, source: str = "<scenario>", appear_time: float = 16.0, radius: float = 50.0,
                       ahead_m: float = 300.0) -> ObstacleConfig:
    """The appearing obstacle that the placement rule (module docstring) puts into a corridor whose other obstacles
    present at `appear_time` are spheres (centres (O,3), radii (O,)); errors name `source`."""
    lo = entry_speed * appear_time + ahead_m
    hi = corridor.length - ahead_m
    if not lo < hi:
        raise ScenarioError(f"{source}: obstacles.appearing: the corridor ({corridor.length:.0f} m) has no "
                            f"room {ahead_m:g} m ahead of the platoon at t = {appear_time:g} s and {ahead_m:g} m "
                            f"before the exit; allowed in a longer corridor only")
    s = np.arange(lo, hi + 0.5 * _STEP_M, _STEP_M)
    points = corridor.point_at(s)
    if len(radii) == 0:
        best = len(s) // 2
        clearance = np.inf
    else:
        gaps = np.linalg.norm(points[:, None, :] - centres[None], axis=2) - radii[None]
        nearest = gaps.min(axis=1)
        best = int(np.argmax(nearest))
        clearance = float(nearest[best])
    need = radius + safety_separation
    if clearance < need:
        raise ScenarioError(f"{source}: obstacles.appearing: the best place on the centreline leaves "
                            f"{clearance:.1f} m to another obstacle's surface; allowed: at least radius + "
                            f"platoon.safety_separation = {need:g} m (fewer obstacles, or a longer corridor)")
    return ObstacleConfig(radius=radius, position=tuple(float(x) for x in points[best]), appear_time=appear_time,
                          name=APPEARING_NAME)
