"""An episode's scenario from the keyword arguments of the environments (``gym.make(id, slots=..., count=...)``).

The gymnasium env and the PettingZoo env take the same keywords; each bad value is a ValueError that names the
keyword and the allowed values:

- ``scenario``: a shipped scenario's name, a scenario file, or a `Scenario`;
- ``slots``: episode length in slots (1..10 000; default the scenario's ``[time] slots``);
- ``count``: platoon size M (1..1000) that fits the corridor (else refused with the reason: the line's width, ...);
  the SIM's ``[sim] antennas`` follows it unless ``sim`` sets it;
- ``formation`` (``guidance.corridor.FORMATIONS``: line, triangle, grid, trail) and ``spacing`` (m, at least the
  platoon's safety separation): the platoon's shape, checked to fit the corridor with ``count``;
- ``disturbances``: True (the scenario's wind, gusts or turbulence, sensor noise and moving or appearing
  obstacles), False (none of them), or a mapping of ``[disturbances]`` keys to replace;
- ``objective``: what the ATCo station optimises (``comm.OBJECTIVES``), default the scenario's;
- ``sim``: a mapping of ``[sim]`` keys to replace (layers, atoms_per_layer, channel, ...).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

from aam_mujoco.comm import OBJECTIVES, SimConfig
from aam_mujoco.guidance.corridor import FORMATIONS
from aam_mujoco.scenario import DisturbanceConfig, Scenario, load, shipped
from aam_mujoco.util.paths import scenario_path

__all__ = ["DISTURBANCE_KEYS", "episode_scenario", "with_disturbances"]

DISTURBANCE_KEYS = tuple(f.name for f in dataclasses.fields(DisturbanceConfig))
"""The ``[disturbances]`` keys a ``disturbances`` mapping may replace."""


def _int_in(name: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{name}: must be an integer in {lo}..{hi}, got {value!r}")
    return value


def _base(scenario: str | Path | Scenario) -> Scenario:
    if isinstance(scenario, Scenario):
        return scenario
    if not isinstance(scenario, (str, Path)):
        raise ValueError(f"scenario: must be a shipped scenario's name ({', '.join(shipped())}), a scenario file or "
                         f"a Scenario, got {type(scenario).__name__}")
    try:
        return load(scenario_path(scenario))
    except FileNotFoundError as err:
        raise ValueError(f"scenario: {err}; shipped: {', '.join(shipped())}") from None


def _with_platoon(scenario: Scenario, changes: dict[str, Any]) -> Scenario:
    """`scenario` with its platoon's formation and spacing replaced (checked to fit the corridor)."""
    if "formation" in changes and changes["formation"] not in FORMATIONS:
        raise ValueError(f"formation: must be one of {', '.join(map(repr, FORMATIONS))}, got {changes['formation']!r}")
    sp = changes.get("spacing", 0.0)
    if isinstance(sp, bool) or not isinstance(sp, (int, float)):
        raise ValueError(f"spacing: must be a number of metres, got {sp!r}")
    names = "/".join(changes)
    try:
        return dataclasses.replace(scenario, platoon=dataclasses.replace(scenario.platoon, **changes))
    except ValueError as err:
        raise ValueError(str(err) if str(err).startswith(tuple(changes)) else f"{names}: {err}") from None


def _with_count(scenario: Scenario, count: int, sim: Mapping[str, Any]) -> Scenario:
    count = _int_in("count", count, 1, 1000)
    if len(scenario.initial_gains) not in (1, count):
        raise ValueError(f"count: {scenario.source} gives initial_gains for {len(scenario.initial_gains)} eVTOLs; "
                         f"allowed: {len(scenario.initial_gains)}, or a scenario with one row of initial gains")
    try:   # without its SIM first (whose antennas match the old count), then the SIM with antennas = count
        out = dataclasses.replace(scenario, platoon=dataclasses.replace(scenario.platoon, count=count), sim=None)
    except ValueError as err:
        raise ValueError(f"count={count}: {err}") from None
    if scenario.sim is None:
        return out
    return _with_sim(out, {**scenario.sim_table, "antennas": sim.get("antennas", count)}, "count")


def _with_sim(scenario: Scenario, table: Mapping[str, Any], name: str) -> Scenario:
    """`scenario` (its sim may be None) with the [sim] table `table` (the scenario's keys plus changes)."""
    try:
        return dataclasses.replace(scenario, sim=SimConfig.from_scenario(dict(table)),
                                   sim_table=MappingProxyType(dict(table)))
    except ValueError as err:
        raise ValueError(f"{name}: {err}") from None


def with_disturbances(scenario: Scenario, disturbances: Mapping[str, Any], name: str = "disturbances"
                      ) -> Scenario:
    """`scenario` with some ``[disturbances]`` keys replaced; ValueError starting with `name` for a bad one."""
    unknown = sorted(str(k) for k in disturbances if k not in DISTURBANCE_KEYS)
    if unknown:
        raise ValueError(f"{name}: unknown key(s) {', '.join(map(repr, unknown))}; allowed: True, False or a "
                         f"mapping of {', '.join(DISTURBANCE_KEYS)}")
    try:
        table = dataclasses.replace(scenario.disturbances, **dict(disturbances))
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: {err}") from None
    return scenario.replace(disturbances=table)


def episode_scenario(scenario: str | Path | Scenario, *, slots: int | None = None, count: int | None = None,
                     disturbances: bool | Mapping[str, Any] = True, objective: str | None = None,
                     sim: Mapping[str, Any] | None = None, formation: str | None = None,
                     spacing: float | None = None) -> tuple[Scenario, bool]:
    """The scenario an episode flies and whether its disturbances are on (see the module docstring)."""
    base = _base(scenario)
    if sim is not None and not isinstance(sim, Mapping):
        raise ValueError(f"sim: must be a mapping of [sim] keys or None, got {type(sim).__name__}")
    sim = dict(sim or {})
    if objective is not None:
        if objective not in OBJECTIVES:
            raise ValueError(f"objective: must be one of {', '.join(map(repr, OBJECTIVES))}, got {objective!r}")
        sim["objective"] = objective
    out = base
    if slots is not None:
        out = out.replace(time=dataclasses.replace(out.time, slots=_int_in("slots", slots, 1, 10_000)))
    shape = {k: v for k, v in (("formation", formation), ("spacing", spacing)) if v is not None}
    if shape:        # formation and spacing first: a count may fit only the new shape
        base_count = out.platoon.count
        try:
            out = _with_platoon(out, shape)
        except ValueError:
            if count is None or count == base_count:
                raise
            out = _with_platoon(_with_count(out, count, sim), shape)
    if count is not None and count != out.platoon.count:
        out = _with_count(out, count, sim)
    if sim and out.sim is not None:
        out = _with_sim(out, {**out.sim_table, **sim}, "sim" if objective is None else "objective")
    elif sim:
        raise ValueError("sim: the scenario was loaded without its [sim] table; load it with with_sim=True")
    if isinstance(disturbances, bool):
        return out, disturbances
    if not isinstance(disturbances, Mapping):
        raise ValueError(f"disturbances: must be True, False or a mapping of {', '.join(DISTURBANCE_KEYS)}, got "
                         f"{disturbances!r}")
    return with_disturbances(out, disturbances), True
