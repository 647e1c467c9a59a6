"""Scenario files: frozen, validated configuration of one corridor flight, loaded from TOML.

`load(path)` parses a `scenarios/*.toml` file (or a shipped scenario's name) with `tomllib` and `from_dict` validates
the table into a `Scenario` of frozen dataclasses (`TimeConfig`, `CorridorConfig`, `PlatoonConfig`,
`ObstacleConfig`, `DisturbanceConfig`, `RenderConfig`, `TwinConfig`, `SafetyConfig`, `EnergyConfig`; `[sim]` through
`aam_mujoco.comm.SimConfig`). Every problem stops before any physics runs with a `ScenarioError` (a `ValueError`)
naming the file, the field as a dotted path (`obstacles[2].radius`) and what is allowed.

Modules: errors (ScenarioError, the choices), tables (one dataclass per table), model (`Scenario` and the checks
across tables), parse (`load`, `from_dict`), appearing (an obstacle that appears ahead of the platoon), reference
(the generator of docs/scenario-reference.md). Guide: docs/scenarios.md; every key: docs/scenario-reference.md.
"""

from __future__ import annotations

from aam_mujoco.safety.filter import SafetyConfig
from aam_mujoco.scenario.energy import EnergyConfig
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
    "RenderConfig", "TwinConfig", "SafetyConfig", "EnergyConfig", "Scenario", "load", "from_dict", "shipped",
    "TWIN_SCHEMES",
    "FLIGHT_SCHEMES", "CAMERAS", "Vec3", "GAIN_RANGE", "MAX_STEPS_PER_SLOT", "ROTOR_MODELS", "ROTOR_LAGS",
]
