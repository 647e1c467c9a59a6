"""Scenario files: frozen, validated configuration of one corridor flight, loaded from TOML.

``load(path)`` parses a ``scenarios/*.toml`` file with ``tomllib`` (``tomli`` on Python 3.10) and ``from_dict``
validates the table; every problem (unknown key, wrong type, bad value, an entry point outside the corridor or
inside an obstacle, ...) stops before any physics runs with a :class:`ScenarioError` (a ``ValueError``) whose
message names the file, the field as a dotted path (``obstacles[2].radius``) and what is allowed.

Tables and keys (all optional except ``corridor.points``; defaults in the dataclasses below)::

    name, description, seed
    [time]          slots, slot_s, physics_dt, guidance_hz, rotor_model ("wrench" | "actuators"), rotor_lag
                    ("euler" | "exact"): how the physics step applies the rotors (see aam_mujoco.physics.rotors)
    [corridor]      points, radius, corner_radius
    [platoon]       count, spacing, entry_speed, safety_separation, formation ("line" | "triangle" | "grid" | "trail"),
                    arrival_radius
    [fields]        every field of aam_mujoco.guidance.fields.FieldParams, plus initial_gains ([k_tar, k_sep, k_com] for
                    all members, or one such row per member)
    [[obstacles]]   position, radius, velocity, waypoints, speed, appear_time, name
    [sim]           validated by aam_mujoco.comm.SimConfig.from_scenario (kept as ``Scenario.sim``)
    [disturbances]  wind, gust_std, gust_tau_s, sensor_noise_m
    [render]        width, height, fps, cameras
    [twin]          scheme ("dt" | "predetermined" | "no_comm"), sync_every, min_rate_bps_hz, max_iterations,
                    trajectory_tol_m, eps_thr, report_obstacles, restarts
    [safety]        enabled, margin_m, brake_fraction, gamma_per_s, lag_s, escape_horizon_s, sense_range_m
                    (aam_mujoco.safety.SafetyConfig: the safety filter; sense_range_m is also the range of the twin's
                    obstacle reports)

``fields.a_max`` must not exceed what the thrust controller's tilt limit delivers in every direction
(``safety.deliverable_acceleration()``, g sin 30° = 4.9 m/s²), and with the filter on a platoon's ``spacing`` must
exceed the neighbour barrier's distance, ``safety_separation + margin_m``.

Obstacle motion (shared with the physics world): an obstacle with ``waypoints`` moves along the closed polyline
through them (last waypoint back to the first) at ``speed``, starting at the first waypoint; otherwise it moves
from ``position`` at constant ``velocity``. It is absent (no contact, not drawn, no field) before ``appear_time``.
"""

from __future__ import annotations

from aam_mujoco.safety.filter import SafetyConfig
from aam_mujoco.scenario.errors import (
    CAMERAS,
    FLIGHT_SCHEMES,
    GAIN_RANGE,
    MAX_STEPS_PER_SLOT,
    ROTOR_LAGS,
    ROTOR_MODELS,
    TWIN_SCHEMES,
    ScenarioError,
    Vec3,
)
from aam_mujoco.scenario.model import Scenario
from aam_mujoco.scenario.parse import from_dict, load, shipped, tomllib  # noqa: F401  (tomllib or tomli)
from aam_mujoco.scenario.tables import (
    CorridorConfig,
    DisturbanceConfig,
    ObstacleConfig,
    PlatoonConfig,
    RenderConfig,
    TimeConfig,
    TwinConfig,
)

__all__ = [
    "ScenarioError", "TimeConfig", "CorridorConfig", "PlatoonConfig", "ObstacleConfig", "DisturbanceConfig",
    "RenderConfig", "TwinConfig", "SafetyConfig", "Scenario", "load", "from_dict", "shipped", "TWIN_SCHEMES",
    "FLIGHT_SCHEMES", "CAMERAS", "Vec3", "GAIN_RANGE", "MAX_STEPS_PER_SLOT", "ROTOR_MODELS", "ROTOR_LAGS",
]
