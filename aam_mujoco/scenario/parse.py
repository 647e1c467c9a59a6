"""Parsing: a TOML table to a Scenario; unknown keys and bad values become ScenarioErrors naming file and field."""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

from aam_mujoco.guidance.fields import FieldParams
from aam_mujoco.safety.filter import SafetyConfig
from aam_mujoco.scenario.energy import EnergyConfig
from aam_mujoco.scenario.errors import ScenarioError, _check_int
from aam_mujoco.scenario.model import Scenario
from aam_mujoco.scenario.tables import (
    CorridorConfig,
    DisturbanceConfig,
    ObstacleConfig,
    PlatoonConfig,
    RenderConfig,
    TimeConfig,
    TwinConfig,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["load", "from_dict", "shipped"]


# ---------------------------------------------------------------------------------------------------- parsing
_TOP_KEYS = ("name", "description", "seed", "time", "corridor", "platoon", "fields", "obstacles", "sim",
             "disturbances", "render", "twin", "safety", "energy")
_TABLES: dict[str, type] = {"time": TimeConfig, "corridor": CorridorConfig, "platoon": PlatoonConfig,
                            "disturbances": DisturbanceConfig, "render": RenderConfig, "twin": TwinConfig,
                            "safety": SafetyConfig, "energy": EnergyConfig}


def _fail(source: str, path: str, msg: str) -> ScenarioError:
    return ScenarioError(f"{source}: {path}: {msg}")


def _keys(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


def _build(cls: type, table: object, source: str, path: str, extra: tuple[str, ...] = (),
           convert: Callable[[str, object], object] | None = None) -> tuple[Any, dict[str, object]]:
    """Construct ``cls`` from a TOML table; unknown keys and ValueErrors become ScenarioErrors naming ``path``."""
    if not isinstance(table, Mapping):
        raise _fail(source, path, f"must be a table, got {type(table).__name__}")
    allowed = _keys(cls) + extra
    for key in table:
        if key not in allowed:
            raise _fail(source, f"{path}.{key}", f"unknown key; allowed keys: {', '.join(sorted(allowed))}")
    kwargs = {k: (convert(k, v) if convert else v) for k, v in table.items() if k not in extra}
    rest = {k: v for k, v in table.items() if k in extra}
    required = [f.name for f in dataclasses.fields(cls)
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    for key in required:
        if key not in kwargs:
            raise _fail(source, f"{path}.{key}", "required key is missing")
    try:
        return cls(**kwargs), rest
    except ValueError as exc:
        raise ScenarioError(f"{source}: {path}.{exc}") from None
    except TypeError as exc:
        raise _fail(source, path, f"bad value ({exc})") from None


def _tuple_conv(key: str, value: object) -> object:
    if isinstance(value, list):
        return tuple(tuple(v) if isinstance(v, list) else v for v in value)
    return value


def from_dict(table: Mapping[str, object], source: str = "<dict>", *, with_sim: bool = True) -> Scenario:
    """Validate a scenario table (as parsed from TOML). ``with_sim=False`` skips the [sim] validation (sim=None)."""
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{source}: the scenario must be a table, got {type(table).__name__}")
    for key in table:
        if key not in _TOP_KEYS:
            raise _fail(source, str(key), f"unknown key; allowed keys: {', '.join(sorted(_TOP_KEYS))}")
    kwargs: dict[str, Any] = {"source": source}
    for key in ("name", "description"):
        if key in table:
            if not isinstance(table[key], str):
                raise _fail(source, key, f"must be a string, got {table[key]!r}")
            kwargs[key] = table[key]
    if "name" not in kwargs:
        kwargs["name"] = Path(source).stem if source != "<dict>" else ""
        if not kwargs["name"]:
            raise _fail(source, "name", "required key is missing")
    if "seed" in table:
        try:
            kwargs["seed"] = _check_int("seed", table["seed"], ge=0, le=2**63 - 1)
        except ValueError as exc:
            raise ScenarioError(f"{source}: {exc}") from None
    if "corridor" not in table:
        raise _fail(source, "corridor", "required table is missing (needs at least corridor.points)")
    for key, cls in _TABLES.items():
        if key in table:
            kwargs[key], _ = _build(cls, table[key], source, key, convert=_tuple_conv)
    if "fields" in table:
        fp, rest = _build(FieldParams, table["fields"], source, "fields", extra=("initial_gains",),
                          convert=_tuple_conv)
        kwargs["fields"] = fp
        if "initial_gains" in rest:
            g = rest["initial_gains"]
            if isinstance(g, list) and g and not isinstance(g[0], list):
                g = [g]
            kwargs["initial_gains"] = g
    if "obstacles" in table:
        obs = table["obstacles"]
        if not isinstance(obs, list):
            raise _fail(source, "obstacles", "must be an array of tables ([[obstacles]] entries)")
        built = []
        for i, entry in enumerate(obs):
            if isinstance(entry, Mapping) and "position" not in entry and entry.get("waypoints"):
                entry = {**entry, "position": entry["waypoints"][0]}
            built.append(_build(ObstacleConfig, entry, source, f"obstacles[{i}]", convert=_tuple_conv)[0])
        kwargs["obstacles"] = tuple(built)
    sim_table = table.get("sim", {})
    if not isinstance(sim_table, Mapping):
        raise _fail(source, "[sim]", f"must be a table, got {type(sim_table).__name__}")
    kwargs["sim_table"] = MappingProxyType(dict(sim_table))
    if with_sim:
        from aam_mujoco.comm import SimConfig  # layer 0; imported here so the flight parts load without it

        try:
            kwargs["sim"] = SimConfig.from_scenario(sim_table)
        except ValueError as exc:
            raise ScenarioError(f"{source}: [sim] {exc}") from None
    return Scenario(**kwargs)


def load(path: str | Path, *, with_sim: bool = True) -> Scenario:
    """Read and validate a scenario TOML file (a path, or the name of a shipped scenario)."""
    from aam_mujoco.util.paths import scenario_path

    p = scenario_path(path)
    try:
        with open(p, "rb") as fh:
            table = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{p}: not a UTF-8 text file (byte {exc.start}): not a scenario") from None
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot be read ({exc.strerror or exc})") from None
    return from_dict(table, source=str(p), with_sim=with_sim)


def shipped() -> list[str]:
    """Names of the scenarios shipped in scenarios/."""
    from aam_mujoco.util.paths import scenarios_dir

    return sorted(p.stem for p in scenarios_dir().glob("*.toml"))

