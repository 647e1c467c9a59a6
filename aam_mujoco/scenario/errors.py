"""Scenario value checks and the error type shared by every table (layer 0)."""

from __future__ import annotations

import re

from aam_mujoco.util.checks import Vec3, check_field_bounds
from aam_mujoco.util.checks import check_choice as _check_choice
from aam_mujoco.util.checks import check_int as _check_int
from aam_mujoco.util.checks import check_num as _check_num
from aam_mujoco.util.checks import check_vec3 as _check_vec3

__all__ = ["ScenarioError", "TWIN_SCHEMES", "FLIGHT_SCHEMES", "CAMERAS", "ROTOR_MODELS", "ROTOR_LAGS", "Vec3",
           "TURBULENCE_MODELS", "TURBULENCE_LEVELS_KT",
           "GAIN_RANGE", "MAX_STEPS_PER_SLOT", "check_field_bounds", "_check_choice", "_check_int", "_check_num",
           "_check_vec3"]

TWIN_SCHEMES = ("dt", "predetermined", "no_comm")
"""The digital-twin schemes of Alg. 5."""
FLIGHT_SCHEMES = ("fixed", "dqn", *TWIN_SCHEMES)
"""Every scheme a flight can be guided by: fixed gains, the DQN policy, or a digital-twin scheme."""
CAMERAS = ("chase", "side", "top")
ROTOR_MODELS = ("wrench", "actuators")     # one wrench per airframe, lag in numpy | the MJCF's actuators
ROTOR_LAGS = ("euler", "exact")            # the wrench model's lag: MuJoCo's filter (actearly) | exact solution
TURBULENCE_MODELS = ("none", "gusts", "dryden")   # [disturbances] turbulence
TURBULENCE_LEVELS_KT = {"light": 15.0, "moderate": 30.0, "severe": 45.0}
"""MIL-F-8785C / MIL-HDBK-1797: the wind at 20 ft of each turbulence level, kt."""
_CAMERA_RE = re.compile(r"^(chase|side|top|evtol\d+/chase)$")


class ScenarioError(ValueError):
    """A scenario file or table is invalid; the message names the file, the field and what is allowed."""


# Bounds: every numeric field has an upper bound, so that a typo (an extra zero, 1e308) stops at the file and not in
# the physics. Lengths: a corridor, an obstacle or a radius beyond 50 km is not one urban air-mobility leg.
_KM50 = 50_000.0          # m: radii, ranges, spacings
_COORD = 1_000_000.0      # m: coordinates of points, within 1000 km of the origin
_CEILING = 10_000.0       # m: corridor altitude above the ground (10 km: above any eVTOL's service ceiling)
_SPEED = 340.0            # m/s: obstacle speeds, at most the speed of sound
_TIME = 1_000_000.0       # s: appearance times (~11 days)
GAIN_RANGE = (0.5, 2.0)   # initial gains: the retuning envelope (retune.GAIN_MIN, GAIN_MAX; a test checks they match)
MAX_STEPS_PER_SLOT = 100_000  # physics steps in one slot (slot_s / physics_dt): beyond it, a slot takes minutes

