"""The reference of every scenario key (table, type, unit, default, allowed values), generated so that it cannot
drift: the keys are the parser's own (its tables' dataclass fields, [fields]' extras, the [sim] keys), the
defaults are the dataclasses' (the [sim] dB keys converted back from SimConfig's linear defaults), the allowed
values are what the parser itself answers to an out-of-range value of each key, and the units come from the key's
name (``_m``, ``_s``, ``_hz``, ...) or from UNITS below.

``python -m aam_mujoco.scenario.reference [PATH]`` writes docs/scenario-reference.md (a test regenerates and
compares it)."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aam_mujoco.comm import config as _sim
from aam_mujoco.guidance.fields import FieldParams
from aam_mujoco.scenario.model import Scenario
from aam_mujoco.scenario.parse import _TABLES, from_dict
from aam_mujoco.scenario.tables import ObstacleConfig

__all__ = ["UNITS", "KeyRef", "markdown", "reference", "tables", "unit_of"]

_SUFFIX_UNITS = (("_bps_hz", "bit/s/Hz"), ("_per_s", "1/s"), ("_hz", "Hz"), ("_dbm", "dBm"), ("_db", "dB"),
                 ("_m", "m"), ("_s", "s"))
"""Units read from a key's name, first match wins."""

UNITS: dict[str, str] = {
    # "-": a count, a choice, a flag or a pure number
    "name": "-", "description": "-", "seed": "-",
    "time.slots": "-", "time.physics_dt": "s", "time.rotor_model": "-", "time.rotor_lag": "-",
    "corridor.points": "m", "corridor.radius": "m", "corridor.corner_radius": "m",
    "platoon.count": "-", "platoon.spacing": "m", "platoon.entry_speed": "m/s", "platoon.safety_separation": "m",
    "platoon.formation": "-", "platoon.arrival_radius": "m",
    "obstacles.radius": "m", "obstacles.position": "m", "obstacles.velocity": "m/s", "obstacles.waypoints": "m",
    "obstacles.speed": "m/s", "obstacles.appear_time": "s", "obstacles.name": "-",
    "disturbances.wind": "m/s", "disturbances.gust_std": "m/s", "disturbances.turbulence": "-",
    "disturbances.turbulence_level": "- (15 / 30 / 45 kt at 20 ft)",
    "disturbances.wind_20ft_mps": "m/s (0: the level's)",
    "render.width": "px", "render.height": "px", "render.fps": "1/s", "render.cameras": "-",
    "render.speed": "s/s (simulated per video second)",
    "twin.scheme": "-", "twin.sync_every": "slots", "twin.max_iterations": "-", "twin.eps_thr": "-",
    "twin.report_obstacles": "-", "twin.restarts": "-",
    "safety.enabled": "-", "safety.brake_fraction": "- (of a_max)",
    "fields.target": "-", "fields.c_tar": "1/s²", "fields.d_sep": "m", "fields.c_sep": "m²/s²", "fields.d_com": "m",
    "fields.d_max": "m", "fields.c_com": "1/s²",
    "fields.com_neighbours": "- (a count; 0: every other eVTOL)", "fields.c_obs": "m⁴/s²", "fields.c_bypass": "m/s²",
    "fields.bypass_bias": "- (a direction)", "fields.bypass_centre_weight": "-", "fields.c_cor": "m²/s²",
    "fields.corridor_inner": "- (of the radius)", "fields.corridor_cap": "- (of the radius)", "fields.floor_z": "m",
    "fields.c_ground": "m⁴/s²", "fields.v_cruise": "m/s", "fields.c_along": "1/s", "fields.c_cross": "1/s",
    "fields.brake_decel": "m/s²", "fields.v_max": "m/s", "fields.a_max": "m/s²", "fields.c_governor": "1/s",
    "fields.initial_gains": "- (multipliers k_tar, k_sep, k_com)",
    "sim.layers": "-", "sim.atoms_per_layer": "-", "sim.antennas": "-", "sim.path_loss_exp": "-",
    "sim.channel": "-", "sim.seed": "-", "sim.station": "m", "sim.objective": "-", "sim.phase_method": "-",
    "sim.scheduler": "-", "sim.pf_window_slots": "slots", "sim.max_wait_slots": "slots",
    "sim.stations": "m (a list of points)", "sim.handover_margin_db": "dB",
    "energy.enabled": "-", "energy.battery_kwh": "kWh", "energy.usable_fraction": "- (of the capacity)",
    "energy.reserve_fraction": "- (state of charge)", "energy.drive_efficiency": "- (shaft / electrical)",
    "energy.induced_factor": "- (kappa_i)", "energy.coax_factor": "- (kappa_coax)", "energy.blade_cd0": "-",
    "energy.profile_k": "- (of mu^2)",
}
"""Units of the keys whose name does not say it (dotted "table.key"; top-level keys bare)."""

_BIG = 1e300
_SECTIONS = ("", "time", "corridor", "platoon", "fields", "obstacles", "sim", "disturbances", "safety", "twin",
             "render", "energy")
_BASE_CORRIDOR = {"points": [[0.0, 0.0, 100.0], [1000.0, 0.0, 100.0]]}
_BASE_OBSTACLE = {"radius": 50.0, "position": [500.0, 0.0, 300.0]}


@dataclass(frozen=True)
class KeyRef:
    """One scenario key: its table ("" top level), name, TOML type, unit, default and allowed values."""

    table: str
    key: str
    type: str
    unit: str
    default: str
    allowed: str

    @property
    def dotted(self) -> str:
        """"table.key" ("key" at the top level)."""
        return f"{self.table}.{self.key}" if self.table else self.key


def unit_of(table: str, key: str) -> str:
    """The unit of a key: UNITS, else its name's suffix; KeyError when neither says it."""
    dotted = f"{table}.{key}" if table else key
    if dotted in UNITS:
        return UNITS[dotted]
    for suffix, unit in _SUFFIX_UNITS:
        if key.endswith(suffix):
            return unit
    raise KeyError(f"no unit for scenario key {dotted!r}: name it with a unit suffix or add it to UNITS")


def _toml(value: Any) -> str:
    """A default as it would be written in the TOML file."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.12g}"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return str(value)


def _type_of(annotation: str) -> str:
    return {"int": "integer", "float": "number", "str": "string", "bool": "boolean", "Vec3": "[x, y, z]",
            "tuple[float, float, float]": "[x, y, z]", "tuple[Vec3, ...]": "array of [x, y, z]",
            "tuple[str, ...]": "array of strings",
            "tuple[tuple[float, float, float], ...]": "array of [k_tar, k_sep, k_com]"}[annotation]


def _dataclass_keys(cls: type) -> list[tuple[str, str, str]]:
    """(key, type, default) of a table's dataclass fields."""
    out = []
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            default = _toml(f.default)
        elif f.default_factory is not dataclasses.MISSING:
            default = _toml(f.default_factory())
        else:
            default = "required"
        out.append((f.name, _type_of(str(f.type)), default))
    return out


def _scenario_field(name: str) -> dataclasses.Field:
    return next(f for f in dataclasses.fields(Scenario) if f.name == name)


def _sim_keys() -> list[tuple[str, str, str]]:
    """(key, type, default) of the [sim] keys, defaults in the file's units (dB, dBm)."""
    defaults = {f.name: (f.default, str(f.type)) for f in dataclasses.fields(_sim.SimConfig)}
    out = []
    for key in _sim.SIM_KEYS:
        if key in _sim.DB_KEYS:
            attr, offset = _sim.DB_KEYS[key]
            out.append((key, "number", _toml(10.0 * math.log10(defaults[attr][0]) + offset)))
        else:
            value, annotation = defaults[key.removesuffix("_m")]
            out.append((key, _type_of(annotation), _toml(value)))
    return out


def _keys_of(table: str) -> list[tuple[str, str, str]]:
    """(key, type, default) of every key the parser accepts in a table ("": the top level's plain keys)."""
    if table == "":
        return [("name", "string", "the file's name without .toml"), ("description", "string", '""'),
                ("seed", "integer", _toml(_scenario_field("seed").default))]
    if table == "sim":
        return _sim_keys()
    if table == "fields":
        gains = _scenario_field("initial_gains")
        return [*_dataclass_keys(FieldParams), ("initial_gains", _type_of(str(gains.type)), _toml(gains.default))]
    return _dataclass_keys(ObstacleConfig if table == "obstacles" else _TABLES[table])


def _probes(kind: str, default: str) -> list[Any]:
    """Values of a TOML type out of any sensible range (an integer's default + 1 too: square numbers, ...)."""
    big_int = 10**30
    if kind == "integer":
        return [big_int, -big_int] + ([int(default) + 1] if re.fullmatch(r"-?\d+", default) else [])
    return {"number": [_BIG, -_BIG], "[x, y, z]": [[_BIG, 0.0, 0.0], [-_BIG, 0.0, 0.0]],
            "array of [x, y, z]": [[[_BIG, 0.0, 100.0], [1000.0, 0.0, 100.0]]], "string": ["\x00?", ""],
            "boolean": ["yes"], "array of strings": [["\x00?"]],
            "array of [k_tar, k_sep, k_com]": [[[_BIG, 1.0, 1.0]], [[-_BIG, 1.0, 1.0]]]}[kind]


def _with(table: str, key: str, value: Any) -> dict[str, Any]:
    """A minimal valid scenario table with one key set to `value`."""
    scenario: dict[str, Any] = {"name": "probe", "corridor": dict(_BASE_CORRIDOR)}
    if table == "":
        scenario[key] = value
    elif table == "obstacles":
        scenario["obstacles"] = [{**_BASE_OBSTACLE, key: value}]
    else:
        scenario.setdefault(table, {})[key] = value
    return scenario


def _allowed(table: str, key: str, kind: str, default: str) -> str:
    """What the parser says is allowed for a key, from its answers to out-of-range values ("any" if none)."""
    texts: list[str] = []
    pattern = re.compile(rf"(?:^|[\s.\]]){re.escape(key)}(?:\[\d+\])*(?:, [\w.]+)*: (?:\w+ )?(?:must be|need) "
                         rf"(.*?)(?:, got .*)?$")
    for value in _probes(kind, default):
        try:
            from_dict(_with(table, key, value), source="probe")
        except ValueError as err:
            match = pattern.search(str(err))
            if match and match.group(1) not in texts:
                texts.append(match.group(1))
    return "; ".join(texts) if texts else "any"


def reference() -> list[KeyRef]:
    """Every key the scenario parser accepts, table by table, in _SECTIONS order."""
    return [KeyRef(table, key, kind, unit_of(table, key), default, _allowed(table, key, kind, default))
            for table in _SECTIONS for key, kind, default in _keys_of(table)]


def tables() -> dict[str, str]:
    """Each section's heading text: the table's dataclass docstring (first paragraph)."""
    docs = {"": "The scenario's own keys.", "fields": FieldParams.__doc__, "obstacles": ObstacleConfig.__doc__,
            "sim": _sim.SimConfig.__doc__.split("\n\n")[0] + " Powers and gains in dB/dBm here, linear inside."}
    docs.update({t: cls.__doc__ for t, cls in _TABLES.items()})
    return {t: " ".join(docs[t].split()) for t in _SECTIONS}


def markdown(refs: list[KeyRef] | None = None) -> str:
    """docs/scenario-reference.md (from `refs`, default: `reference()`)."""
    lines = ["# Scenario reference", "",
             "Generated by `python -m aam_mujoco.scenario.reference` from the parser's tables "
             "(`aam_mujoco/scenario/`, `aam_mujoco/comm/config.py`, `aam_mujoco/safety/filter.py`, "
             "`aam_mujoco/guidance/fields.py`); "
             "do not edit (a test regenerates it and compares). *allowed* is what the parser answers to an "
             "out-of-range value; checks across keys (e.g. `platoon.spacing` >= `platoon.safety_separation`, "
             "`1/time.guidance_hz` a whole number of `time.physics_dt`) are reported by the parser, naming the key. "
             "Unknown keys are refused. Units are SI; `-`: a count, a choice, a flag or a pure number.", ""]
    by_table = reference() if refs is None else refs
    for table, text in tables().items():
        title = "Top level" if table == "" else "[[obstacles]] (one entry per obstacle)" if table == "obstacles" \
            else f"[{table}]"
        lines += [f"## {title}", "", text, "", "| key | type | unit | default | allowed |", "|---|---|---|---|---|"]
        lines += [f"| `{r.key}` | {r.type} | {r.unit} | {r.default} | {r.allowed.replace('|', '/')} |"
                  for r in by_table if r.table == table]
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Writes the reference (default docs/scenario-reference.md)."""
    import argparse

    from aam_mujoco.util.io import write_text_atomic

    ap = argparse.ArgumentParser(prog="python -m aam_mujoco.scenario.reference",
                                 description="Writes the scenario file reference (Markdown).")
    ap.add_argument("path", nargs="?", type=Path, default=Path("docs") / "scenario-reference.md",
                    help="output file (default: %(default)s)")
    path = ap.parse_args(argv).path
    write_text_atomic(path, markdown())
    print(f"written {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
