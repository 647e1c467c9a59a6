"""A flight record (schema 1, an xarray.Dataset) as a Rerun recording (.rrd) on the `sim_time` timeline.

`write_rerun(dataset, path)` checks the record (`check_record`), logs the corridor, obstacles, eVTOL airframes with
their attitude and trail, the ATCo station links coloured by rate, the safety filter's corrections, the plots and
the events, every series as columns (`send_columns`), and writes the file atomically. Rerun (the `viewer` extra) is
imported inside the functions only. The entity paths and how to open a recording: docs/viewer.md.
"""

from __future__ import annotations

import itertools
import json
import math
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aam_mujoco.util.io import check_output_file, place_file, temp_file_for

__all__ = ["SCHEMA_VERSION", "TIMELINE", "RecordError", "RerunOptions", "airframe_box", "check_record",
           "event_line", "log_record", "rate_colours", "write_rerun"]

SCHEMA_VERSION = 1
"""The flight record's schema version this writer reads."""

TIMELINE = "sim_time"
"""The Rerun timeline (a duration, s of simulated time) every series is logged on."""

_NEEDED: dict[str, tuple[str, ...]] = {
    "position": ("time", "evtol", "axis"), "attitude": ("time", "evtol", "quat"),
    "commanded_acceleration": ("time", "evtol", "axis"), "filtered_acceleration": ("time", "evtol", "axis"),
    "filter_correction": ("time", "evtol"), "filter_fallback": ("time", "evtol"),
    "obstacle_position": ("time", "obstacle", "axis"), "obstacle_active": ("time", "obstacle"),
    "obstacle_radius": ("obstacle",), "station_position": ("station", "axis"), "gains": ("slot", "evtol", "gain"),
    "slot_start": ("slot",),
}
_OPTIONAL: dict[str, tuple[str, ...]] = {"rate": ("slot", "evtol"), "power": ("slot", "evtol"),
                                         "serving_station": ("slot", "evtol")}
_GREY = np.array([150, 150, 150, 255], dtype=np.uint8)


class RecordError(ValueError):
    """A record this writer cannot turn into a recording: one line saying what is wrong."""


@dataclass(frozen=True)
class RerunOptions:
    """What the recording draws: trail length (s), tube rings, arrow scale (m per m/s^2), box size (None: the
    shipped airframe's, `airframe_box`)."""

    trail_s: float = 6.0
    ring_spacing_m: float = 100.0
    ring_points: int = 48
    centreline_step_m: float = 5.0
    arrow_scale_s2: float = 10.0
    active_correction: float = 1e-9  # m/s^2: a filter correction above this is drawn as an arrow
    airframe_half_size: tuple[float, float, float] | None = None
    airframe_centre: tuple[float, float, float] = (0.0, 0.0, 0.0)
    application_id: str = "aam-mujoco"
    blueprint: bool = True

    def __post_init__(self) -> None:
        for name in ("trail_s", "ring_spacing_m", "centreline_step_m", "arrow_scale_s2"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name}: must be a finite number > 0, got {getattr(self, name)!r}")
        if self.ring_points < 3:
            raise ValueError(f"ring_points: must be >= 3, got {self.ring_points!r}")


def check_record(ds: Any) -> None:
    """RecordError (one line) unless `ds` is a schema-1 record holding every variable the recording draws."""
    version = ds.attrs.get("schema_version")
    if version is None or str(version) != str(SCHEMA_VERSION):
        said = "no schema_version" if version is None else f"schema_version {version}"
        raise RecordError(f"not a flight record of schema_version {SCHEMA_VERSION} (it has {said}); write it again "
                          "with this aam (`aam run --record`)")
    names = set(ds.variables)
    missing = [v for v in _NEEDED if v not in names] + (["scenario_toml (attribute)"]
                                                        if not isinstance(ds.attrs.get("scenario_toml"), str) else [])
    if missing:
        raise RecordError(f"the record lacks {', '.join(missing)}")
    for name, dims in {**_NEEDED, **{k: v for k, v in _OPTIONAL.items() if k in names}}.items():
        if tuple(ds[name].dims) != dims:
            raise RecordError(f"variable {name} has dims {tuple(ds[name].dims)}, the schema says {dims}")


def rate_colours(rates: np.ndarray, top: float) -> np.ndarray:
    """(K,4) uint8 RGBA of rates (K,) bit/s/Hz on a red (0) - yellow - green (`top` and above) ramp."""
    rates = np.asarray(rates, dtype=float)
    x = np.clip(np.nan_to_num(rates / top if top > 0 else np.zeros_like(rates)), 0.0, 1.0)
    red = np.where(x < 0.5, 1.0, 2.0 * (1.0 - x))
    green = np.where(x < 0.5, 2.0 * x, 1.0)
    rgb = np.stack([red, green, np.full_like(x, 0.15)], axis=-1)
    return np.concatenate([np.round(255 * rgb), np.full(x.shape + (1,), 255.0)], axis=-1).astype(np.uint8)


def airframe_box(model: Any = None, body: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Half sizes (3,) and centre (3,), m, body frame, of the box bounding the collision geoms of `body` (a free
    body of a compiled MjModel; default: the shipped eVTOL asset)."""
    import mujoco

    if model is None:
        from aam_mujoco.physics.vehicle import load_vehicle

        model, params = load_vehicle()
        body = params.body
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    root = model.body(body).id
    on = (model.body_rootid[model.geom_bodyid] == root) & ((model.geom_contype != 0) | (model.geom_conaffinity != 0))
    geoms = np.flatnonzero(on)
    if geoms.size == 0:
        raise ValueError(f"body {body!r} has no collision geom")
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=3)))                     # (8,3)
    aabb = model.geom_aabb[geoms]                                                          # (G,6): centre, half
    local = aabb[:, None, :3] + signs[None] * aabb[:, None, 3:]                           # (G,8,3)
    world = np.einsum("gij,gkj->gki", data.geom_xmat[geoms].reshape(-1, 3, 3), local) + data.geom_xpos[geoms][:, None]
    corners = ((world - data.xpos[root]) @ data.xmat[root].reshape(3, 3)).reshape(-1, 3)
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    return (hi - lo) / 2.0, (hi + lo) / 2.0


def event_line(event: Mapping[str, Any]) -> tuple[float, str, str]:
    """(time s, text, level) of one event of the record's `events_json` (contact, sync, handover, arrival...)."""
    kind = str(event.get("kind") or event.get("type") or ("contact" if "other" in event else "event"))
    rest = ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in event.items()
                     if k not in ("time", "kind", "type"))
    try:
        t = float(event.get("time", 0.0))
    except (TypeError, ValueError):
        t = 0.0
    level = "WARN" if kind in ("contact", "collision") else "INFO"
    return (t if math.isfinite(t) else 0.0), (f"{kind}: {rest}" if rest else kind), level


def _values(ds: Any, name: str, dtype: type = float) -> np.ndarray:
    return np.asarray(ds[name].values, dtype=dtype)


def _corridor(ds: Any) -> Any:
    """The flown corridor, rebuilt from the record's `scenario_toml`; RecordError if it does not parse."""
    from aam_mujoco.scenario import ScenarioError, from_dict, tomllib

    source = f"{ds.attrs.get('scenario_name', 'record')} (the record's scenario_toml)"
    try:
        return from_dict(tomllib.loads(ds.attrs["scenario_toml"]), source=source, with_sim=False).build_corridor()
    except (tomllib.TOMLDecodeError, ScenarioError) as err:
        raise RecordError(f"{source} does not give a scenario: {str(err).splitlines()[0]}") from None


def _time(rr: Any, seconds: np.ndarray) -> list[Any]:
    return [rr.TimeColumn(TIMELINE, duration=np.asarray(seconds, dtype=float))]


def _palette(count: int) -> np.ndarray:
    """(count,4) uint8: the eVTOL colours of the videos (viz.render's trail colours), cycled."""
    from aam_mujoco.viz.render import _TRAIL_COLOURS

    rgb = np.round(255 * _TRAIL_COLOURS[np.arange(count) % len(_TRAIL_COLOURS)])
    return np.concatenate([rgb, np.full((count, 1), 255.0)], axis=1).astype(np.uint8)


def _log_corridor(rr: Any, rec: Any, corridor: Any, opts: RerunOptions) -> None:
    """The centreline and the tube's rings (static)."""
    length = corridor.length
    line = corridor.sample(max(2, math.ceil(length / opts.centreline_step_m) + 1))
    s = np.linspace(0.0, length, max(2, math.ceil(length / opts.ring_spacing_m) + 1))
    centres = corridor.point_at(s)
    _, h, w = corridor.frame_at(s)
    phi = np.linspace(0.0, 2.0 * math.pi, opts.ring_points + 1)
    rings = centres[:, None] + corridor.radius * (np.cos(phi)[None, :, None] * h[:, None]
                                                  + np.sin(phi)[None, :, None] * w[:, None])
    rec.log("world/corridor/centreline", rr.LineStrips3D([line], colors=[[230, 230, 230, 255]], radii=[0.6]),
            static=True)
    rec.log("world/corridor/rings", rr.LineStrips3D(list(rings), colors=[[120, 160, 220, 160]], radii=[0.3]),
            static=True)


def _log_evtols(rr: Any, rec: Any, ds: Any, opts: RerunOptions, colours: np.ndarray) -> None:
    """Each eVTOL's pose (a Transform3D column) with its airframe box, and the trail points of all of them."""
    times = _values(ds, "time")
    pos = _values(ds, "position", np.float32)                              # (T,M,3)
    quat = _values(ds, "attitude", np.float32)[:, :, [1, 2, 3, 0]]         # (w,x,y,z) -> Rerun's (x,y,z,w)
    if opts.airframe_half_size is None:
        half, centre = airframe_box()
    else:
        half, centre = np.asarray(opts.airframe_half_size), np.asarray(opts.airframe_centre)
    for m in range(pos.shape[1]):
        path = f"world/evtols/{m}"
        rec.send_columns(path, indexes=_time(rr, times),
                         columns=rr.Transform3D.columns(translation=pos[:, m], quaternion=quat[:, m]))
        rec.log(f"{path}/airframe", rr.Boxes3D(half_sizes=[half], centers=[centre], colors=[colours[m]],
                                               labels=[str(m)], fill_mode="solid"), static=True)
    rec.log("world/trails", rr.Points3D.from_fields(colors=colours, radii=[0.4]), static=True)
    rec.send_columns("world/trails", indexes=_time(rr, times),
                     columns=rr.Points3D.columns(positions=pos.reshape(-1, 3)).partition([pos.shape[1]] * len(times)))


def _log_obstacles(rr: Any, rec: Any, ds: Any) -> None:
    """Each obstacle's centre over time and its sphere, logged where it appears (one) or goes (none)."""
    times = _values(ds, "time")
    pos = _values(ds, "obstacle_position", np.float32)                     # (T,O,3)
    active = _values(ds, "obstacle_active", bool)                          # (T,O)
    radii = _values(ds, "obstacle_radius")
    for o, name in enumerate(np.asarray(ds["obstacle"].values).tolist()):
        path = f"world/obstacles/{rr.escape_entity_path_part(str(name))}"
        rec.send_columns(path, indexes=_time(rr, times), columns=rr.Transform3D.columns(translation=pos[:, o]))
        changes = np.flatnonzero(np.diff(active[:, o].astype(np.int8), prepend=np.int8(-1)))
        shown = active[changes, o]
        rec.send_columns(f"{path}/sphere", indexes=_time(rr, times[changes]),
                         columns=rr.Ellipsoids3D.columns(half_sizes=np.full((int(shown.sum()), 3), radii[o]),
                                                         colors=np.tile([200, 70, 60, 200], (int(shown.sum()), 1)),
                                                         fill_mode=["solid"] * int(shown.sum()))
                         .partition(shown.astype(int)))


def _slot_index(ds: Any) -> np.ndarray:
    """(T,) the slot each guidance sample lies in."""
    starts = _values(ds, "slot_start")
    return np.clip(np.searchsorted(starts, _values(ds, "time"), side="right") - 1, 0, max(len(starts) - 1, 0))


def _log_stations(rr: Any, rec: Any, ds: Any) -> None:
    """Each ATCo station (static) and, every guidance sample, a line to each eVTOL it serves coloured by its rate."""
    times = _values(ds, "time")
    pos = _values(ds, "position")
    stations = _values(ds, "station_position")
    slot = _slot_index(ds)
    n_slot = ds.sizes["slot"]
    serving = _values(ds, "serving_station", int) if "serving_station" in ds.variables else \
        np.zeros((n_slot, pos.shape[1]), dtype=int)
    rate = _values(ds, "rate") if "rate" in ds.variables else None
    top = float(np.nanmax(rate)) if rate is not None and rate.size and np.isfinite(rate).any() else 0.0
    for s, where in enumerate(stations):
        rec.log(f"world/stations/{s}", rr.Points3D([where], radii=[6.0], colors=[[255, 255, 255, 255]],
                                                   labels=[f"ATCo {s}"]), static=True)
        served = serving[slot] == s if n_slot else np.ones(pos.shape[:2], dtype=bool)   # (T,M)
        ends = pos[served]
        strips = np.stack([np.broadcast_to(where, ends.shape), ends], axis=1)
        colours = (rate_colours(rate[slot][served], top) if rate is not None and n_slot
                   else np.tile(_GREY, (len(ends), 1)))
        rec.send_columns(f"world/links/{s}", indexes=_time(rr, times),
                         columns=rr.LineStrips3D.columns(strips=strips, colors=colours).partition(served.sum(axis=1)))


def _log_filter(rr: Any, rec: Any, ds: Any, opts: RerunOptions) -> None:
    """The safety filter's corrections (filtered - commanded acceleration) as arrows at the eVTOLs where active."""
    times = _values(ds, "time")
    active = _values(ds, "filter_correction") > opts.active_correction                  # (T,M)
    delta = _values(ds, "filtered_acceleration") - _values(ds, "commanded_acceleration")
    fallback = _values(ds, "filter_fallback", bool)[active]
    colours = np.where(fallback[:, None], [[255, 40, 40, 255]], [[255, 160, 0, 255]]).astype(np.uint8)
    rec.send_columns("world/filter", indexes=_time(rr, times),
                     columns=rr.Arrows3D.columns(origins=_values(ds, "position")[active],
                                                 vectors=opts.arrow_scale_s2 * delta[active], colors=colours)
                     .partition(active.sum(axis=1)))


def _plot(rr: Any, rec: Any, path: str, times: np.ndarray, values: np.ndarray, names: list[str],
          colours: np.ndarray | None = None) -> None:
    """A time-series entity: (T, K) values, one named series per column."""
    values = np.asarray(values, dtype=float).reshape(len(times), -1)
    lines = rr.SeriesLines(names=names) if colours is None else rr.SeriesLines(names=names, colors=colours)
    rec.log(path, lines, static=True)
    rec.send_columns(path, indexes=_time(rr, times),
                     columns=rr.Scalars.columns(scalars=values.ravel()).partition([values.shape[1]] * len(times)))


def _separations(pos: np.ndarray) -> np.ndarray:
    """(T,M) distance of each eVTOL to its nearest neighbour, m (one k-d tree per sample: 4x the (T,M,M) pair
    offsets' speed at M = 100)."""
    from scipy.spatial import cKDTree

    return np.array([cKDTree(q).query(q, k=2)[0][:, 1] for q in pos]).reshape(pos.shape[:2])


def _log_plots(rr: Any, rec: Any, ds: Any, corridor: Any, colours: np.ndarray, opts: RerunOptions) -> None:
    """Deviation, separation, rates, powers, gains and filter activity under `plots/`."""
    times, slots = _values(ds, "time"), _values(ds, "slot_start")
    pos = _values(ds, "position")
    t, m = pos.shape[:2]
    names = [f"evtol {i}" for i in range(m)]
    _plot(rr, rec, "plots/deviation", times, corridor.deviation(pos.reshape(-1, 3)).reshape(t, m), names, colours)
    if m > 1:
        _plot(rr, rec, "plots/separation", times, _separations(pos), names, colours)
    for var in ("rate", "power"):
        if var in ds.variables and len(slots):
            _plot(rr, rec, f"plots/{var}", slots, _values(ds, var), names, colours)
    gains = _values(ds, "gains")
    for g, gain in enumerate(np.asarray(ds["gain"].values).tolist() if "gain" in ds.coords else range(3)):
        if len(slots):
            _plot(rr, rec, f"plots/gains/{gain}", slots, gains[:, :, g], names, colours)
    correction = _values(ds, "filter_correction")
    _plot(rr, rec, "plots/filter/correction", times, correction, names, colours)
    counts = [(correction > opts.active_correction).sum(axis=1), _values(ds, "filter_fallback", bool).sum(axis=1)]
    _plot(rr, rec, "plots/filter/activity", times, np.stack(counts, axis=1), ["eVTOLs corrected", "eVTOLs in fallback"])


def _log_events(rr: Any, rec: Any, ds: Any) -> None:
    """The record's `events_json` as text log entries at their times."""
    try:
        events = json.loads(ds.attrs.get("events_json") or "[]")
    except ValueError:
        raise RecordError("the record's events_json attribute is not JSON") from None
    lines = sorted(event_line(e) for e in events if isinstance(e, Mapping))
    if lines:
        t, text, level = (list(x) for x in zip(*lines, strict=True))
        rec.send_columns("events", indexes=_time(rr, np.array(t)), columns=rr.TextLog.columns(text=text, level=level))


def _blueprint(rr: Any, ds: Any, opts: RerunOptions) -> Any:
    """The layout: the 3D scene (trails over the last trail_s), the plots and the event log."""
    import rerun.blueprint as rrb

    trail = rr.VisibleTimeRange(TIMELINE, start=rr.TimeRangeBoundary.cursor_relative(seconds=-opts.trail_s),
                                end=rr.TimeRangeBoundary.cursor_relative())
    plots = [rrb.TimeSeriesView(origin=f"/plots/{p}", name=p) for p in ("deviation", "separation", "rate", "gains",
                                                                          "filter")]
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(origin="/world", name="corridor", overrides={"/world/trails": trail}),
        rrb.Vertical(rrb.Tabs(*plots), rrb.TextLogView(origin="/events", name="events"), row_shares=[3, 1]),
        column_shares=[3, 2]))


def log_record(rec: Any, ds: Any, options: RerunOptions | None = None) -> None:
    """Logs a checked record into a Rerun RecordingStream `rec` (any sink: a file, a viewer, memory)."""
    import rerun as rr

    opts = options or RerunOptions()
    colours = _palette(ds.sizes["evtol"])
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    corridor = _corridor(ds)
    _log_corridor(rr, rec, corridor, opts)
    _log_evtols(rr, rec, ds, opts, colours)
    _log_obstacles(rr, rec, ds)
    _log_stations(rr, rec, ds)
    _log_filter(rr, rec, ds, opts)
    _log_plots(rr, rec, ds, corridor, colours, opts)
    _log_events(rr, rec, ds)
    if opts.blueprint:
        rec.send_blueprint(_blueprint(rr, ds, opts))


def write_rerun(dataset: Any, path: str | Path, options: RerunOptions | None = None) -> Path:
    """Writes the recording of a flight record (xarray.Dataset, schema 1) to `path` (.rrd, atomically); returns
    the path. RecordError if the record is not one, OutputPathError if `path` cannot be written."""
    import rerun as rr

    check_output_file(path, what="rerun recording")
    check_record(dataset)
    opts = options or RerunOptions()
    tmp = temp_file_for(path, suffix=".rrd")
    try:
        rec = rr.RecordingStream(opts.application_id, recording_id=uuid.uuid4())
        rec.save(tmp)
        name = str(dataset.attrs.get("scenario_name", ""))
        if name:
            rec.send_recording_name(name)
        log_record(rec, dataset, opts)
        rec.flush()
        rec.disconnect()
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return place_file(tmp, path)
