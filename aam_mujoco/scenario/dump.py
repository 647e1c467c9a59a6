"""Writing a Scenario back as TOML text: `dumps(scenario)` parses (`from_dict(tomllib.loads(text))`) to an equal
Scenario. The flight record stores it (`scenario_toml`), so that a scenario built in code or by batch overrides,
which has no file, can be flown again. Every table is written in full (defaults included); `[sim]` is the scenario's
raw table (dB units), as the file gave it."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from typing import Any

from aam_mujoco.scenario.model import Scenario

__all__ = ["dumps"]

_TABLES = ("time", "corridor", "platoon", "disturbances", "render", "twin", "safety", "energy")


def _value(v: Any) -> str:
    """One TOML value: booleans, integers, floats (shortest round-trip text, inf and nan), strings, arrays, inline
    tables."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # JSON's escapes are TOML basic-string escapes
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items() if x is not None) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if hasattr(v, "item"):  # a numpy scalar
        return _value(v.item())
    raise ValueError(f"cannot write {type(v).__name__} {v!r} as TOML")


def _key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)


def _fields(obj: Any) -> dict[str, Any]:
    """A dataclass's init fields (None values left out: TOML has no null, and None is every such field's default)."""
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)
            if f.init and getattr(obj, f.name) is not None}


def _table(header: str, values: Mapping[str, Any]) -> str:
    return f"{header}\n" + "".join(f"{_key(k)} = {_value(v)}\n" for k, v in values.items() if v is not None)


def dumps(scenario: Scenario) -> str:
    """The TOML text of `scenario` (str); parsing it gives an equal Scenario (its `source` aside)."""
    s = scenario
    if s.sim is not None:
        from aam_mujoco.comm import SimConfig

        if SimConfig.from_scenario(s.sim_table) != s.sim:
            raise ValueError(f"{s.source}: scenario.sim differs from its [sim] table; build it with with_sim()")
    head = {"name": s.name, "description": s.description, "seed": s.seed}
    parts = ["".join(f"{k} = {_value(v)}\n" for k, v in head.items())]
    parts += [_table(f"[{name}]", _fields(getattr(s, name))) for name in _TABLES]
    parts.append(_table("[fields]", {"initial_gains": [list(g) for g in s.initial_gains], **_fields(s.fields)}))
    parts.append(_table("[sim]", dict(s.sim_table)))
    parts += [_table("[[obstacles]]", _fields(o)) for o in s.obstacles]
    return "\n".join(parts)
