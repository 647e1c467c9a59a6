"""The flight record: every series of a run in one netCDF-4 file (xarray, engine h5netcdf, zlib-compressed).

`write_record(path, result)` writes a run's result atomically; `open_record(path)` opens one as an
`xarray.Dataset` after checking it (RecordError, one line, for a truncated or foreign file, another schema version
or missing variables). `RECORD_VARIABLES` lists every variable (the table of docs/record.md is generated from it:
`python -m aam_mujoco.util.record`). The only module that imports xarray; guide: docs/record.md.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["NOISY", "RECORD_ATTRS", "RECORD_VARIABLES", "SCHEMA_VERSION", "RecordError", "RecordVariable",
           "open_record", "record_dataset", "record_markdown", "write_record"]

SCHEMA_VERSION = 1
"""The layout of the record; raised when a variable changes meaning or is removed."""

ALWAYS, SIM, PHASES, STATIONS = "always", "with the SIM (not --no-comm)", "when the run optimised the SIM's phases", \
    "with several stations"
ENERGY = "with the energy accounting ([energy] enabled)"


@dataclass(frozen=True)
class RecordVariable:
    """One variable of the record: name, dims, units, stored dtype, long name, when it is present."""

    name: str
    dims: tuple[str, ...]
    units: str
    dtype: str
    long_name: str
    when: str = ALWAYS


_V = RecordVariable
RECORD_VARIABLES: tuple[RecordVariable, ...] = (
    _V("position", ("time", "evtol", "axis"), "m", "float64", "eVTOL position, world frame"),
    _V("velocity", ("time", "evtol", "axis"), "m/s", "float64", "eVTOL velocity, world frame"),
    _V("attitude", ("time", "evtol", "quat"), "1", "float32", "attitude, unit quaternion body -> world (w, x, y, z)"),
    _V("angular_rate", ("time", "evtol", "axis"), "rad/s", "float32", "angular rate, body frame"),
    _V("rotor_thrust", ("time", "evtol", "rotor"), "N", "float32", "rotor thrust commanded to the rotor model"),
    _V("commanded_acceleration", ("time", "evtol", "axis"), "m/s^2", "float64",
       "the field's acceleration, before the safety filter"),
    _V("filtered_acceleration", ("time", "evtol", "axis"), "m/s^2", "float64",
       "acceleration after the safety filter (what the controller flew)"),
    _V("filter_correction", ("time", "evtol"), "m/s^2", "float64", "norm of the safety filter's correction"),
    _V("filter_fallback", ("time", "evtol"), "1", "int8", "1 when the safety filter's fallback flew"),
    _V("obstacle_position", ("time", "obstacle", "axis"), "m", "float64", "obstacle centre"),
    _V("obstacle_active", ("time", "obstacle"), "1", "int8", "1 while the obstacle is present"),
    _V("obstacle_radius", ("obstacle",), "m", "float64", "obstacle radius"),
    _V("station_position", ("station", "axis"), "m", "float64", "ATCo station (SIM) position"),
    _V("slot_position", ("slot_edge", "evtol", "axis"), "m", "float64",
       "eVTOL position at the slot boundaries (N+1; N when the flight diverged)"),
    _V("gains", ("slot", "evtol", "gain"), "1", "float64", "field gains flown in the slot (k_tar, k_sep, k_com)"),
    _V("rate", ("slot", "evtol"), "bit/s/Hz", "float64", "SIM achievable rate", SIM),
    _V("power", ("slot", "evtol"), "W", "float64", "SIM transmit power", SIM),
    _V("sim_phase", ("slot", "layer", "atom"), "rad", "float64", "SIM meta-atom phase shifts", PHASES),
    _V("serving_station", ("slot", "evtol"), "1", "int16", "index of the station serving the eVTOL", STATIONS),
    _V("electric_power", ("time", "evtol"), "W", "float64", "electrical power drawn from the battery", ENERGY),
    _V("electric_energy", ("time", "evtol"), "J", "float64", "electrical energy drawn since the start", ENERGY),
    _V("state_of_charge", ("time", "evtol"), "1", "float64", "battery state of charge (1 - energy / usable)",
       ENERGY),
)
"""Every data variable of the record (schema_version 1)."""

_COORDS: tuple[tuple[str, tuple[str, ...], str, str], ...] = (
    ("time", ("time",), "s", "sample time (after each guidance period, or each physics step)"),
    ("slot", ("slot",), "1", "slot index"), ("slot_start", ("slot",), "s", "start time of the slot"),
    ("evtol", ("evtol",), "1", "eVTOL index"), ("axis", ("axis",), "1", "world or body axis"),
    ("quat", ("quat",), "1", "quaternion component"), ("gain", ("gain",), "1", "field gain"),
    ("obstacle", ("obstacle",), "1", "obstacle name"),
)
RECORD_ATTRS: tuple[tuple[str, str], ...] = (
    ("schema_version", f"the record's layout (an integer, now {SCHEMA_VERSION})"),
    ("scenario_toml", "the TOML text that parses to the flown Scenario"), ("scenario_name", "the scenario's name"),
    ("seed", "the seed flown"), ("scheme", "fixed, dqn, dt, predetermined or no_comm"),
    ("status", "ok, collided or diverged"), ("aam_mujoco_version", "the package version that wrote it"),
    ("mujoco_version", "the MuJoCo version"), ("record_rate", "guidance or physics: the rate of `time`"),
    ("samples_per_guidance", "samples per guidance period (1, or the physics steps per guidance step)"),
    ("slot_s", "slot length, s"), ("created_utc", "when it was written (ISO 8601, UTC)"),
    ("events_json", "the run's events (contacts, ...) as a JSON list, as in the run JSON"),
)
"""Every global attribute of the record: (name, what it holds)."""


class RecordError(ValueError):
    """A file that is not a readable flight record of this schema: one line naming the file and the problem."""


def _attrs(var: str) -> dict[str, str]:
    for v in RECORD_VARIABLES:
        if v.name == var:
            return {"units": v.units, "long_name": v.long_name}
    for name, _, units, long_name in _COORDS:
        if name == var:
            return {"units": units, "long_name": long_name}
    raise KeyError(var)


def _arrays(result: Any) -> dict[str, np.ndarray | None]:
    """The record's data variables from a run result (read by attribute: a flight.runner.RunResult)."""
    r = result
    return {"position": r.positions, "velocity": r.velocities, "attitude": r.attitudes,
            "angular_rate": r.angular_rates, "rotor_thrust": r.thrusts, "commanded_acceleration": r.commanded,
            "filtered_acceleration": r.accelerations, "filter_correction": r.corrections,
            "filter_fallback": r.fallbacks, "obstacle_position": r.obstacle_positions,
            "obstacle_active": r.obstacle_active, "obstacle_radius": r.obstacle_radii,
            "station_position": r.station_positions, "slot_position": r.slot_positions, "gains": r.gains,
            "rate": r.rates, "power": r.powers, "sim_phase": r.phases,
            "serving_station": getattr(r, "serving_station", None),
            "electric_power": getattr(r, "electric_power", None),
            "electric_energy": getattr(r, "electric_energy", None),
            "state_of_charge": getattr(r, "state_of_charge", None)}


def _global_attrs(result: Any, per_guidance: int) -> dict[str, Any]:
    from importlib.metadata import PackageNotFoundError, version

    from aam_mujoco._version import __version__

    try:
        mujoco_version = version("mujoco")  # the installed distribution's (layer 0 never imports mujoco)
    except PackageNotFoundError:
        mujoco_version = "unknown"

    r = result
    return {"schema_version": SCHEMA_VERSION, "scenario_toml": r.scenario_toml, "scenario_name": r.scenario,
            "seed": int(r.seed), "scheme": r.scheme, "status": r.status, "aam_mujoco_version": __version__,
            "mujoco_version": mujoco_version, "record_rate": r.record_rate,
            "samples_per_guidance": int(per_guidance), "slot_s": float(r.slot_s),
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "events_json": json.dumps(r.events)}


def record_dataset(result: Any, samples_per_guidance: int = 1) -> Any:
    """The xarray.Dataset of a run result (a flight.runner.RunResult, read by attribute); SI units throughout."""
    import xarray as xr

    data = {}
    for v in RECORD_VARIABLES:
        a = _arrays(result)[v.name]
        if a is not None:
            data[v.name] = xr.Variable(v.dims, np.asarray(a).astype(v.dtype, copy=False), _attrs(v.name))
    n = np.asarray(result.gains).shape[0]
    coords = {"time": ("time", np.asarray(result.times, dtype=float)), "slot": ("slot", np.arange(n)),
              "slot_start": ("slot", np.arange(n) * float(result.slot_s)),
              "evtol": ("evtol", np.arange(np.asarray(result.positions).shape[1])),
              "axis": ("axis", np.array(["x", "y", "z"])), "quat": ("quat", np.array(["w", "x", "y", "z"])),
              "gain": ("gain", np.array(["k_tar", "k_sep", "k_com"])),
              "obstacle": ("obstacle", np.array(list(result.obstacle_names), dtype=object))}
    coords = {k: xr.Variable(*c, _attrs(k)) for k, c in coords.items()}
    return xr.Dataset(data, coords, _global_attrs(result, samples_per_guidance))


NOISY = frozenset({"position", "velocity", "attitude", "angular_rate", "rotor_thrust", "commanded_acceleration",
                   "filtered_acceleration"})
"""The float state series, whose low bits are noise: zlib saves 30-50 % of them at 10x the cost of writing them
(docs/record.md), so they are stored uncompressed unless `write_record(compress=True)`."""


def write_record(path: str | Path, result: Any, *, compress: bool = False) -> Path:
    """Writes the record of `result` (a RunResult) to `path` atomically (temporary file, then placed); zlib level 1
    with the shuffle filter on every variable but the float state series (`NOISY`), or on all with `compress`."""
    from aam_mujoco.util.io import place_file, temp_file_for

    per = 1 if result.record_rate == "guidance" else _per_guidance(result)
    ds = record_dataset(result, per)
    enc = {name: {"zlib": True, "complevel": 1, "shuffle": True} for name in ds.data_vars
           if compress or name not in NOISY}
    tmp = temp_file_for(path, suffix=".nc")   # removes the stale temporaries of a killed writer first
    try:
        ds.to_netcdf(tmp, engine="h5netcdf", encoding=enc, invalid_netcdf=False)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    place_file(tmp, path)
    return Path(path)


def _per_guidance(result: Any) -> int:
    """Samples per guidance period of a physics-rate result, from its scenario's [time] table."""
    from aam_mujoco.scenario.parse import from_dict, tomllib

    return from_dict(tomllib.loads(result.scenario_toml), with_sim=False).time.steps_per_guidance


def _check(path: Path, ds: Any) -> None:
    version = ds.attrs.get("schema_version")
    if version is None:
        raise RecordError(f"{path}: not a flight record (no schema_version attribute)")
    value = version.item() if isinstance(version, np.generic) else version
    if type(value) is not int or value != SCHEMA_VERSION:  # 1.0, "1", True are not the integer 1
        raise RecordError(f"{path}: record schema_version {value if type(value) is int else repr(value)} is "
                          f"unknown, this aam-mujoco reads {SCHEMA_VERSION}; re-run the flight with `aam run ... "
                          f"--record`")
    missing = [v.name for v in RECORD_VARIABLES if v.when == ALWAYS and v.name not in ds.variables]
    missing += [name for name, *_ in _COORDS if name not in ds.variables]
    missing += [name for name, _ in RECORD_ATTRS if name not in ds.attrs]
    if missing:
        raise RecordError(f"{path}: not a complete flight record: missing {', '.join(missing)}")


def open_record(path: str | Path) -> Any:
    """Opens a flight record as an xarray.Dataset (lazily loaded; close it, or use it in a `with`); RecordError
    for a file that is not a complete record of this schema."""
    import xarray as xr

    path = Path(path)
    try:
        ds = xr.open_dataset(path, engine="h5netcdf", decode_timedelta=False)
    except FileNotFoundError:
        raise RecordError(f"{path}: no such file") from None
    except (OSError, ValueError, KeyError, TypeError) as err:
        first = (str(err).splitlines() or [type(err).__name__])[0][:160]
        raise RecordError(f"{path}: not a readable flight record (truncated or not netCDF-4: {first})") from None
    try:
        _check(path, ds)
    except BaseException:
        ds.close()
        raise
    return ds


def record_markdown() -> str:
    """The tables of docs/record.md: variables (dims, units, dtype, when present) and global attributes."""
    rows = "\n".join(f"| `{v.name}` | {', '.join(v.dims)} | {v.units} | {v.dtype} | {v.long_name} | {v.when} |"
                     for v in RECORD_VARIABLES)
    coords = "\n".join(f"| `{n}` | {', '.join(d)} | {u} | {t} |" for n, d, u, t in _COORDS)
    attrs = "\n".join(f"| `{n}` | {t} |" for n, t in RECORD_ATTRS)
    return ("| variable | dims | units | dtype | long name | present |\n|---|---|---|---|---|---|\n" + rows +
            "\n\n| coordinate | dims | units | holds |\n|---|---|---|---|\n" + coords +
            "\n\n| attribute | holds |\n|---|---|\n" + attrs + "\n")


BEGIN, END = "<!-- begin generated: python -m aam_mujoco.util.record -->\n", "<!-- end generated -->\n"


def main(argv: list[str] | None = None) -> int:
    """Writes the generated tables into docs/record.md (or the page given), between its markers."""
    from aam_mujoco.util.io import write_text_atomic

    args = sys.argv[1:] if argv is None else argv
    page = Path(args[0]) if args else Path("docs") / "record.md"
    text = page.read_text()
    head, rest = text.split(BEGIN, 1)
    write_text_atomic(page, head + BEGIN + record_markdown() + END + rest.split(END, 1)[1])
    print(f"written {page}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
