"""Synthetic flight records (schema 1 of docs/record.md): a few seconds of numbers computed here
(lanes flown at entry speed with a lateral wiggle, a yawing attitude, a filter correction on one eVTOL, an obstacle
that appears), so that the record's readers are tested without flying."""

from __future__ import annotations

import json

import numpy as np
import xarray as xr

from aam_mujoco.scenario import from_dict, tomllib
from aam_mujoco.util.paths import scenario_path

CORRECTED = 1          # the eVTOL whose acceleration the filter corrects, from CORRECTION_FROM to CORRECTION_TO
CORRECTION = np.array([0.0, -0.8, 0.3])
CORRECTION_FROM, CORRECTION_TO = 1.0, 1.5
FALLBACK_AT = 1.25     # s: the filter falls back at this sample
APPEARS = 1.0          # s: the last obstacle appears here
EVENTS = [{"time": 1.2, "vehicle": 0, "other": "sphere1", "closing_speed_mps": 2.5},
          {"time": 2.5, "kind": "arrival", "vehicle": 2}]


def _da(values, dims, units: str, long_name: str) -> xr.DataArray:
    return xr.DataArray(values, dims=dims, attrs={"units": units, "long_name": long_name})


def _yaw_quaternions(yaw: np.ndarray) -> np.ndarray:
    """(..., 4) float32 unit quaternions (w, x, y, z) of rotations by `yaw` about z."""
    return np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], axis=-1
                    ).astype(np.float32)


def _motion(scenario, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions (T,M,3), velocities and accelerations of the lanes flown at entry speed plus a lateral wiggle."""
    s = scenario.entry_arc_lengths()[None, :] + scenario.platoon.entry_speed * times[:, None]
    pos = scenario.lane_positions(s)
    m = pos.shape[1]
    pos[:, :, 1] += 3.0 * np.sin(0.7 * times[:, None] + np.arange(m)[None, :])
    vel = np.gradient(pos, times, axis=0)
    return pos, vel, np.gradient(vel, times, axis=0)


def _filter(times: np.ndarray, acc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Filtered accelerations, correction magnitudes (T,M) and fallback flags (T,M) int8."""
    filtered = acc.copy()
    on = (times >= CORRECTION_FROM) & (times < CORRECTION_TO)
    filtered[on, CORRECTED] += CORRECTION
    fallback = np.zeros(acc.shape[:2], dtype=np.int8)
    fallback[np.argmin(np.abs(times - FALLBACK_AT)), CORRECTED] = 1
    return filtered, np.linalg.norm(filtered - acc, axis=2), fallback


def _slots(scenario, pos: np.ndarray, times: np.ndarray, slot_s: float, station: np.ndarray) -> dict:
    """Per-slot variables: slot edges, gains, rates falling with the distance to the station, powers."""
    n = int(round(times[-1] / slot_s))
    edges = np.minimum(np.round(np.arange(n + 1) * slot_s / (times[1] - times[0])).astype(int), len(times) - 1)
    m = pos.shape[1]
    dist = np.linalg.norm(pos[edges[:-1]] - station, axis=2)
    gains = np.broadcast_to(scenario.gains(), (n, m, 3)) * (1.0 + 0.1 * np.arange(n))[:, None, None]
    return {"slot_position": _da(pos[edges], ("slot_edge", "evtol", "axis"), "m", "positions at the slot edges"),
            "gains": _da(gains.copy(), ("slot", "evtol", "gain"), "1", "field gains"),
            "rate": _da(np.log2(1.0 + 1e6 / dist ** 2), ("slot", "evtol"), "bit/s/Hz", "SIM rate"),
            "power": _da(np.full((n, m), 0.01 / m), ("slot", "evtol"), "W", "SIM power"),
            "slot_start": ("slot", np.arange(n) * slot_s, {"units": "s", "long_name": "slot start time"})}


def synthetic_record(scenario: str = "three_obstacles", seconds: float = 3.0, hz: float = 20.0, slot_s: float = 1.0,
                     *, comm: bool = True, station: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> xr.Dataset:
    """A valid schema-1 record of `seconds` of synthetic flight of a shipped scenario (comm=False: no rate/power)."""
    text = scenario_path(scenario).read_text()
    sc = from_dict(tomllib.loads(text), with_sim=False)
    times = np.arange(round(seconds * hz) + 1) / hz
    pos, vel, acc = _motion(sc, times)
    t, m = pos.shape[:2]
    filtered, correction, fallback = _filter(times, acc)
    obs_pos = np.stack([sc.obstacle_positions(x) for x in times]).reshape(t, -1, 3)
    active = np.stack([sc.obstacle_active(x) for x in times]).reshape(t, -1).astype(np.int8)
    if active.shape[1]:
        active[times < APPEARS, -1] = 0
    yaw = 0.2 * np.sin(times)[:, None] + 0.05 * np.arange(m)[None, :]
    slots = _slots(sc, pos, times, slot_s, np.asarray(station, dtype=float))
    if not comm:
        del slots["rate"], slots["power"]
    data = {"position": _da(pos, ("time", "evtol", "axis"), "m", "position"),
            "velocity": _da(vel, ("time", "evtol", "axis"), "m/s", "velocity"),
            "attitude": _da(_yaw_quaternions(yaw), ("time", "evtol", "quat"), "1", "attitude body->world"),
            "angular_rate": _da(np.zeros((t, m, 3), np.float32), ("time", "evtol", "axis"), "rad/s", "body rates"),
            "rotor_thrust": _da(np.full((t, m, 4), 2200.0, np.float32), ("time", "evtol", "rotor"), "N", "thrust"),
            "commanded_acceleration": _da(acc, ("time", "evtol", "axis"), "m/s^2", "field acceleration"),
            "filtered_acceleration": _da(filtered, ("time", "evtol", "axis"), "m/s^2", "filtered acceleration"),
            "filter_correction": _da(correction, ("time", "evtol"), "m/s^2", "filter correction"),
            "filter_fallback": _da(fallback, ("time", "evtol"), "1", "filter fallback"),
            "obstacle_position": _da(obs_pos, ("time", "obstacle", "axis"), "m", "obstacle centre"),
            "obstacle_active": _da(active, ("time", "obstacle"), "1", "obstacle present"),
            "obstacle_radius": _da(sc.obstacle_radii(), ("obstacle",), "m", "obstacle radius"),
            "station_position": _da(np.asarray([station], dtype=float), ("station", "axis"), "m", "ATCo station"),
            **{k: v for k, v in slots.items() if k != "slot_start"}}
    coords = {"time": ("time", times, {"units": "s", "long_name": "simulation time"}),
              "slot": np.arange(slots["gains"].shape[0]), "slot_start": slots["slot_start"], "evtol": np.arange(m),
              "axis": ["x", "y", "z"], "quat": ["w", "x", "y", "z"], "gain": ["k_tar", "k_sep", "k_com"],
              "obstacle": [o.name for o in sc.obstacles]}
    attrs = {"schema_version": 1, "scenario_toml": text, "scenario_name": sc.name, "seed": sc.seed, "scheme": "fixed",
             "status": "ok", "aam_mujoco_version": "test", "mujoco_version": "test", "record_rate": "guidance",
             "samples_per_guidance": 1, "slot_s": slot_s, "created_utc": "2026-12-23T00:00:00Z",
             "events_json": json.dumps(EVENTS)}
    return xr.Dataset(data, coords=coords, attrs=attrs)

