"""Scenario files: frozen, validated configuration of one corridor flight, loaded from TOML.

``load(path)`` parses a ``scenarios/*.toml`` file with ``tomllib`` (``tomli`` on Python 3.10) and ``from_dict``
validates the table; every problem (unknown key, wrong type, bad value, an entry point outside the corridor or
inside an obstacle, ...) stops before any physics runs with a :class:`ScenarioError` (a ``ValueError``) whose
message names the file, the field as a dotted path (``obstacles[2].radius``) and what is allowed.

Tables and keys (all optional except ``corridor.points``; defaults in the dataclasses below)::

    name, description, seed
    [time]          slots, slot_s, physics_dt, guidance_hz, rotor_model ("wrench" | "actuators"), rotor_lag
                    ("euler" | "exact"): how the physics step applies the rotors (see aam_mujoco.rotors)
    [corridor]      points, radius, corner_radius
    [platoon]       count, spacing, entry_speed, safety_separation, formation ("line" | "triangle" | "grid"),
                    arrival_radius
    [fields]        every field of aam_mujoco.fields.FieldParams, plus initial_gains ([k_tar, k_sep, k_com] for
                    all members, or one such row per member)
    [[obstacles]]   position, radius, velocity, waypoints, speed, appear_time, name
    [sim]           validated by aam_mujoco.comm.SimConfig.from_scenario (kept as ``Scenario.sim``)
    [disturbances]  wind, gust_std, gust_tau_s, sensor_noise_m
    [render]        width, height, fps, cameras
    [twin]          scheme ("dt" | "predetermined" | "no_comm"), sync_every, min_rate_bps_hz

Obstacle motion (shared with the physics world): an obstacle with ``waypoints`` moves along the closed polyline
through them (last waypoint back to the first) at ``speed``, starting at the first waypoint; otherwise it moves
from ``position`` at constant ``velocity``. It is absent (no contact, not drawn, no field) before ``appear_time``.
"""

from __future__ import annotations

import dataclasses
import math
import re
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from aam_mujoco.corridor import FORMATIONS, Corridor
from aam_mujoco.fields import FieldParams

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "ScenarioError", "TimeConfig", "CorridorConfig", "PlatoonConfig", "ObstacleConfig", "DisturbanceConfig",
    "RenderConfig", "TwinConfig", "Scenario", "load", "from_dict", "shipped", "TWIN_SCHEMES", "FLIGHT_SCHEMES",
    "CAMERAS", "ROTOR_MODELS", "ROTOR_LAGS",
]

TWIN_SCHEMES = ("dt", "predetermined", "no_comm")
"""The digital-twin schemes of Alg. 5."""
FLIGHT_SCHEMES = ("fixed", "dqn", *TWIN_SCHEMES)
"""Every scheme a flight can be guided by: fixed gains, the DQN policy, or a digital-twin scheme."""
CAMERAS = ("chase", "side", "top")
_CAMERA_RE = re.compile(r"^(chase|side|top|evtol\d+/chase)$")
Vec3 = tuple[float, float, float]
ROTOR_MODELS = ("wrench", "actuators")     # one wrench per airframe, lag in numpy | the MJCF's actuators
ROTOR_LAGS = ("euler", "exact")            # the wrench model's lag: MuJoCo's filter (actearly) | exact solution


class ScenarioError(ValueError):
    """A scenario file or table is invalid; the message names the file, the field and what is allowed."""


# ---------------------------------------------------------------------------------------------------- value checks
def _real(x: object) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def _check_num(name: str, value: object, *, gt: float | None = None, ge: float | None = None) -> float:
    if not _real(value) or not math.isfinite(float(value)):  # type: ignore[arg-type]
        raise ValueError(f"{name}: must be a finite number, got {value!r}")
    v = float(value)  # type: ignore[arg-type]
    if gt is not None and not v > gt:
        raise ValueError(f"{name}: must be > {gt:g}, got {v:g}")
    if ge is not None and not v >= ge:
        raise ValueError(f"{name}: must be >= {ge:g}, got {v:g}")
    return v


def _check_int(name: str, value: object, *, ge: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: must be an integer >= {ge}, got {value!r}")
    if value < ge:
        raise ValueError(f"{name}: must be an integer >= {ge}, got {value}")
    return int(value)


def _check_vec3(name: str, value: object) -> Vec3:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 3:  # type: ignore[arg-type]
        raise ValueError(f"{name}: must be 3 numbers [x, y, z], got {value!r}")
    return tuple(_check_num(f"{name}[{i}]", v) for i, v in enumerate(value))  # type: ignore[return-value, union-attr]


def _check_choice(name: str, value: object, choices: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name}: must be one of {', '.join(repr(c) for c in choices)}, got {value!r}")
    return value


# ---------------------------------------------------------------------------------------------------- configs
@dataclass(frozen=True)
class TimeConfig:
    """N slots of slot_s seconds; physics timestep and guidance rate (both whole numbers of physics steps)."""

    slots: int = 30
    slot_s: float = 2.0
    physics_dt: float = 0.005
    guidance_hz: float = 20.0
    rotor_model: str = "wrench"
    rotor_lag: str = "euler"

    def __post_init__(self) -> None:
        _check_choice("rotor_model", self.rotor_model, ROTOR_MODELS)
        _check_choice("rotor_lag", self.rotor_lag, ROTOR_LAGS)
        object.__setattr__(self, "slots", _check_int("slots", self.slots, ge=1))
        object.__setattr__(self, "slot_s", _check_num("slot_s", self.slot_s, gt=0.0))
        object.__setattr__(self, "physics_dt", _check_num("physics_dt", self.physics_dt, gt=0.0))
        object.__setattr__(self, "guidance_hz", _check_num("guidance_hz", self.guidance_hz, gt=0.0))
        if self.physics_dt > self.slot_s:
            raise ValueError(f"physics_dt: must be <= slot_s ({self.slot_s:g} s), got {self.physics_dt:g}")
        for name, ratio in (("guidance_hz", 1.0 / (self.guidance_hz * self.physics_dt)),
                            ("slot_s", self.slot_s / self.physics_dt)):
            if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * max(ratio, 1.0):
                raise ValueError(f"{name}: the guidance period 1/guidance_hz and slot_s must be whole multiples of "
                                 f"physics_dt ({self.physics_dt:g} s); {name} gives {ratio:.6g} steps")
        if self.guidance_dt > self.slot_s * (1.0 + 1e-9):
            raise ValueError(f"guidance_hz: the guidance period must not exceed slot_s ({self.slot_s:g} s), "
                             f"got {self.guidance_hz:g} Hz")

    @property
    def duration_s(self) -> float:
        """N δ: flight time (s)."""
        return self.slots * self.slot_s

    @property
    def guidance_dt(self) -> float:
        """Guidance period (s)."""
        return 1.0 / self.guidance_hz

    @property
    def steps_per_slot(self) -> int:
        """Physics steps in one slot."""
        return int(round(self.slot_s / self.physics_dt))

    @property
    def steps_per_guidance(self) -> int:
        """Physics steps in one guidance period."""
        return int(round(1.0 / (self.guidance_hz * self.physics_dt)))


@dataclass(frozen=True)
class CorridorConfig:
    """Centreline points (P,3), tube radius and corner radius (m)."""

    points: tuple[Vec3, ...]
    radius: float = 150.0
    corner_radius: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.points, (str, bytes)) or not hasattr(self.points, "__len__"):
            raise ValueError(f"points: must be a list of [x, y, z] points (at least 2), got {self.points!r}")
        pts = tuple(_check_vec3(f"points[{i}]", p) for i, p in enumerate(self.points))
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "radius", _check_num("radius", self.radius))
        object.__setattr__(self, "corner_radius", _check_num("corner_radius", self.corner_radius))
        self.build()            # geometric checks (ValueError naming points / radius / corner_radius)

    def build(self) -> Corridor:
        """The :class:`~aam_mujoco.corridor.Corridor`."""
        return Corridor(self.points, self.radius, self.corner_radius)


@dataclass(frozen=True)
class PlatoonConfig:
    """M eVTOLs in a formation of the given spacing, entering at entry_speed along the entry tangent."""

    count: int = 3
    spacing: float = 70.0
    entry_speed: float = 33.0
    safety_separation: float = 20.0
    formation: str = "line"
    arrival_radius: float = 30.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "count", _check_int("count", self.count, ge=1))
        object.__setattr__(self, "spacing", _check_num("spacing", self.spacing, ge=0.0))
        object.__setattr__(self, "entry_speed", _check_num("entry_speed", self.entry_speed, ge=0.0))
        object.__setattr__(self, "safety_separation", _check_num("safety_separation", self.safety_separation,
                                                                 ge=0.0))
        _check_choice("formation", self.formation, FORMATIONS)
        object.__setattr__(self, "arrival_radius", _check_num("arrival_radius", self.arrival_radius, gt=0.0))
        if self.count > 1 and self.spacing < self.safety_separation:
            raise ValueError(f"spacing: must be >= safety_separation ({self.safety_separation:g} m) so that the "
                             f"platoon does not start in conflict, got {self.spacing:g}")


@dataclass(frozen=True)
class ObstacleConfig:
    """A sphere obstacle; same fields as ``world.ObstacleSpec`` (see the module docstring for its motion)."""

    radius: float
    position: Vec3
    velocity: Vec3 = (0.0, 0.0, 0.0)
    waypoints: tuple[Vec3, ...] = ()
    speed: float = 0.0
    appear_time: float = 0.0
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius", _check_num("radius", self.radius, gt=0.0))
        object.__setattr__(self, "position", _check_vec3("position", self.position))
        object.__setattr__(self, "velocity", _check_vec3("velocity", self.velocity))
        if isinstance(self.waypoints, (str, bytes)) or not hasattr(self.waypoints, "__len__"):
            raise ValueError(f"waypoints: must be a list of [x, y, z] points, got {self.waypoints!r}")
        wps = tuple(_check_vec3(f"waypoints[{i}]", p) for i, p in enumerate(self.waypoints))
        object.__setattr__(self, "waypoints", wps)
        object.__setattr__(self, "speed", _check_num("speed", self.speed, ge=0.0))
        object.__setattr__(self, "appear_time", _check_num("appear_time", self.appear_time, ge=0.0))
        if not isinstance(self.name, str):
            raise ValueError(f"name: must be a string, got {self.name!r}")
        if wps:
            if any(v != 0.0 for v in self.velocity):
                raise ValueError("velocity: give either velocity or waypoints, not both")
            if len(wps) < 2:
                raise ValueError(f"waypoints: need at least 2 waypoints (or none), got {len(wps)}")
            if any(wps[i] == wps[(i + 1) % len(wps)] for i in range(len(wps))):
                raise ValueError("waypoints: consecutive waypoints (including last -> first) must differ")
            if self.speed <= 0.0:
                raise ValueError(f"speed: must be > 0 for an obstacle with waypoints, got {self.speed:g}")
            if self.position != wps[0]:
                raise ValueError(f"position: must equal the first waypoint {list(wps[0])} (the centre at t = 0), "
                                 f"got {list(self.position)}")
        elif self.speed != 0.0:
            raise ValueError(f"speed: only used with waypoints (use velocity for a straight mover), got {self.speed:g}")

    def position_at(self, t: float) -> np.ndarray:
        """Centre (3,) at time t (s)."""
        if not self.waypoints:
            return np.asarray(self.position) + np.asarray(self.velocity) * t
        wps = np.asarray(self.waypoints)
        seg = np.roll(wps, -1, axis=0) - wps
        lengths = np.linalg.norm(seg, axis=1)
        dist = (self.speed * t) % lengths.sum()
        cum = np.concatenate([[0.0], np.cumsum(lengths)])
        i = min(int(np.searchsorted(cum, dist, side="right")) - 1, len(wps) - 1)
        return wps[i] + seg[i] * ((dist - cum[i]) / lengths[i])

    def active_at(self, t: float) -> bool:
        """Whether the obstacle is present at time t."""
        return t >= self.appear_time


@dataclass(frozen=True)
class DisturbanceConfig:
    """What the digital twin does not know: mean wind (m/s), gusts (std m/s, time constant s), sensor noise (m)."""

    wind: Vec3 = (0.0, 0.0, 0.0)
    gust_std: float = 0.0
    gust_tau_s: float = 5.0
    sensor_noise_m: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "wind", _check_vec3("wind", self.wind))
        object.__setattr__(self, "gust_std", _check_num("gust_std", self.gust_std, ge=0.0))
        object.__setattr__(self, "gust_tau_s", _check_num("gust_tau_s", self.gust_tau_s, gt=0.0))
        object.__setattr__(self, "sensor_noise_m", _check_num("sensor_noise_m", self.sensor_noise_m, ge=0.0))


@dataclass(frozen=True)
class RenderConfig:
    """Off-screen video: frame size, frame rate, cameras ("chase", "side", "top" or "evtol<i>/chase")."""

    width: int = 640
    height: int = 360
    fps: int = 30
    cameras: tuple[str, ...] = CAMERAS
    speed: float = 3.0  # simulated seconds per video second

    def __post_init__(self) -> None:
        object.__setattr__(self, "speed", _check_num("speed", self.speed, gt=0.0))
        object.__setattr__(self, "width", _check_int("width", self.width, ge=16))
        object.__setattr__(self, "height", _check_int("height", self.height, ge=16))
        object.__setattr__(self, "fps", _check_int("fps", self.fps, ge=1))
        if isinstance(self.cameras, (str, bytes)) or not hasattr(self.cameras, "__len__") or not self.cameras:
            raise ValueError(f"cameras: must be a non-empty list of camera names, got {self.cameras!r}")
        cams = tuple(self.cameras)
        for i, c in enumerate(cams):
            if not isinstance(c, str) or not _CAMERA_RE.match(c):
                raise ValueError(f"cameras[{i}]: must be one of 'chase', 'side', 'top' or 'evtol<i>/chase', "
                                 f"got {c!r}")
        object.__setattr__(self, "cameras", cams)


@dataclass(frozen=True)
class TwinConfig:
    """The digital twin (Alg. 5): scheme, sync period f_re (slots), the rate below which a sync message is lost
    (bit/s/Hz), the deduction loop's iteration cap t_max, its trajectory tolerance (m) and the SIM twin's per-round
    tolerance ε_thr, the range within which eVTOLs sense and report uncharted obstacles (m, from the obstacle's
    surface), whether they report them, and the seeded random restarts of the SIM twin's first solve."""

    scheme: str = "dt"
    sync_every: int = 10
    min_rate_bps_hz: float = 0.1
    max_iterations: int = 3
    trajectory_tol_m: float = 1.0
    eps_thr: float = 1e-6
    sense_range_m: float = 400.0
    report_obstacles: bool = True
    restarts: int = 3

    def __post_init__(self) -> None:
        _check_choice("scheme", self.scheme, TWIN_SCHEMES)
        object.__setattr__(self, "sync_every", _check_int("sync_every", self.sync_every, ge=1))
        object.__setattr__(self, "min_rate_bps_hz", _check_num("min_rate_bps_hz", self.min_rate_bps_hz, ge=0.0))
        object.__setattr__(self, "max_iterations", _check_int("max_iterations", self.max_iterations, ge=1))
        object.__setattr__(self, "trajectory_tol_m", _check_num("trajectory_tol_m", self.trajectory_tol_m, gt=0.0))
        object.__setattr__(self, "eps_thr", _check_num("eps_thr", self.eps_thr, gt=0.0))
        object.__setattr__(self, "sense_range_m", _check_num("sense_range_m", self.sense_range_m, ge=0.0))
        if not isinstance(self.report_obstacles, bool):
            raise ValueError(f"report_obstacles: must be true or false, got {self.report_obstacles!r}")
        object.__setattr__(self, "restarts", _check_int("restarts", self.restarts, ge=0))


@dataclass(frozen=True)
class Scenario:
    """One validated scenario. Build the geometry with :meth:`build_corridor`, :meth:`entry_exit`, :meth:`lanes`."""

    name: str
    corridor: CorridorConfig
    description: str = ""
    seed: int = 0
    time: TimeConfig = field(default_factory=TimeConfig)
    platoon: PlatoonConfig = field(default_factory=PlatoonConfig)
    fields: FieldParams = field(default_factory=FieldParams)
    initial_gains: tuple[tuple[float, float, float], ...] = ((1.0, 1.0, 1.0),)
    obstacles: tuple[ObstacleConfig, ...] = ()
    sim: Any = None                     # aam_mujoco.comm.SimConfig (None when loaded with with_sim=False)
    sim_table: Mapping[str, object] = field(default_factory=lambda: MappingProxyType({}))
    disturbances: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    twin: TwinConfig = field(default_factory=TwinConfig)
    source: str = "<dict>"

    def __post_init__(self) -> None:
        try:
            self._validate()
        except ValueError as exc:
            if isinstance(exc, ScenarioError):
                raise
            raise ScenarioError(f"{self.source}: {exc}") from None

    def _validate(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: must be a non-empty string, got {self.name!r}")
        if not isinstance(self.description, str):
            raise ValueError(f"description: must be a string, got {self.description!r}")
        object.__setattr__(self, "seed", _check_int("seed", self.seed, ge=0))
        m = self.platoon.count
        rows = np.asarray(self.initial_gains, dtype=float) if _gain_shape_ok(self.initial_gains) else None
        if rows is None or rows.shape not in ((1, 3), (m, 3)):
            raise ValueError(f"fields.initial_gains: must be [k_tar, k_sep, k_com] or {m} such rows (one per "
                             f"eVTOL), got {self.initial_gains!r}")
        if not np.all(np.isfinite(rows)) or np.any(rows <= 0.0):
            raise ValueError(f"fields.initial_gains: gains must be finite and > 0, got {rows.tolist()}")
        object.__setattr__(self, "initial_gains", tuple(tuple(float(x) for x in r) for r in rows))
        if self.platoon.entry_speed > self.fields.v_max:
            raise ValueError(f"platoon.entry_speed: must be <= fields.v_max ({self.fields.v_max:g} m/s), "
                             f"got {self.platoon.entry_speed:g}")
        corridor = self.build_corridor()
        entry, exit_ = self.entry_exit()
        for label, pts in (("entry", entry), ("exit", exit_)):
            dev = corridor.deviation(pts)
            worst = int(np.argmax(dev))
            if dev[worst] > corridor.radius:
                raise ValueError(f"platoon.spacing: the {label} point of eVTOL {worst} lies {dev[worst]:.1f} m from "
                                 f"the centreline, outside the corridor radius {corridor.radius:g} m; allowed: a "
                                 f"{self.platoon.formation} of {m} whose members fit inside the radius (smaller "
                                 f"spacing, or a larger corridor.radius)")
        for i, ob in enumerate(self.obstacles):
            if ob.appear_time > 0.0:
                continue                                   # absent at the start: it cannot swallow an entry point
            static = ob.velocity == (0.0, 0.0, 0.0) and not ob.waypoints
            pts_checked = (("entry", entry), ("exit", exit_)) if static else (("entry", entry),)
            centre = np.asarray(ob.position)
            limit = ob.radius + self.platoon.safety_separation
            for label, pts in pts_checked:
                dist = np.linalg.norm(pts - centre, axis=1)
                j = int(np.argmin(dist))
                if dist[j] <= limit:
                    raise ValueError(f"obstacles[{i}].position: the obstacle (radius {ob.radius:g} m) centred at "
                                     f"{list(ob.position)} is {dist[j]:.1f} m from the {label} point of eVTOL {j}; "
                                     f"allowed: more than radius + platoon.safety_separation = {limit:g} m")
        if self.sim is not None:
            antennas = getattr(self.sim, "antennas", m)
            if antennas != m:
                raise ValueError(f"[sim].antennas: must equal platoon.count ({m}): one antenna serves one eVTOL, "
                                 f"got {antennas}")

    # ------------------------------------------------------------------ geometry
    def build_corridor(self) -> Corridor:
        """The scenario's :class:`~aam_mujoco.corridor.Corridor`."""
        return self.corridor.build()

    def lanes(self) -> np.ndarray:
        """Lane offsets (M,2) of the platoon members in the corridor's cross-section frame."""
        return Corridor.lane_offsets(self.platoon.count, self.platoon.spacing, self.platoon.formation)

    def entry_exit(self) -> tuple[np.ndarray, np.ndarray]:
        """Entry f_m[0] and exit f_m[N] positions (M,3) each."""
        return self.build_corridor().entry_exit(self.platoon.count, self.platoon.spacing, self.platoon.formation)

    def entry_arc_lengths(self) -> np.ndarray:
        """(M,) arc length of each member's entry point (0 but for the rows of a "grid")."""
        return Corridor.entry_arc_lengths(self.platoon.count, self.platoon.spacing, self.platoon.formation)

    def lane_positions(self, arc_lengths: ArrayLike) -> np.ndarray:
        """(N, M, 3): the members' lane points at arc lengths (N,) shared by all, or (N, M) one per member, m."""
        corridor = self.build_corridor()
        lanes = self.lanes()
        m = lanes.shape[0]
        s = np.asarray(arc_lengths, dtype=float)
        if s.ndim not in (1, 2) or (s.ndim == 2 and s.shape[1] != m):
            raise ValueError(f"arc_lengths must have shape (N,) or (N, {m}), got {s.shape}")
        rows = [np.broadcast_to(row, (m,)) for row in s]
        return np.stack([corridor.lane_points(row, lanes) for row in rows]).reshape(len(rows), m, 3)

    def initial_velocities(self) -> np.ndarray:
        """(M,3): entry_speed along the corridor's entry tangent."""
        t0 = self.build_corridor().tangent_at(np.zeros(1))[0]
        return np.tile(self.platoon.entry_speed * t0, (self.platoon.count, 1))

    def gains(self) -> np.ndarray:
        """Initial gains (M,3) (columns k_tar, k_sep, k_com)."""
        return np.broadcast_to(np.asarray(self.initial_gains), (self.platoon.count, 3)).copy()

    def obstacle_radii(self) -> np.ndarray:
        """(O,) obstacle radii."""
        return np.array([o.radius for o in self.obstacles], dtype=float)

    def obstacle_positions(self, t: float) -> np.ndarray:
        """(O,3) obstacle centres at time t."""
        return np.array([o.position_at(t) for o in self.obstacles], dtype=float).reshape(-1, 3)

    def obstacle_active(self, t: float) -> np.ndarray:
        """(O,) bool: obstacles present at time t."""
        return np.array([o.active_at(t) for o in self.obstacles], dtype=bool)

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields replaced, validated again."""
        return dataclasses.replace(self, **changes)

    def with_sim(self, **changes: object) -> Scenario:
        """A copy whose ``[sim]`` table has some keys replaced (e.g. ``objective="sum_rate"``), validated again."""
        from aam_mujoco.comm import SimConfig

        table = {**self.sim_table, **changes}
        return dataclasses.replace(self, sim=SimConfig.from_scenario(table), sim_table=MappingProxyType(table))


def _gain_shape_ok(g: object) -> bool:
    try:
        arr = np.asarray(g, dtype=float)
    except (TypeError, ValueError):
        return False
    return arr.ndim == 2 and arr.shape[1] == 3


# ---------------------------------------------------------------------------------------------------- parsing
_TOP_KEYS = ("name", "description", "seed", "time", "corridor", "platoon", "fields", "obstacles", "sim",
             "disturbances", "render", "twin")
_TABLES: dict[str, type] = {"time": TimeConfig, "corridor": CorridorConfig, "platoon": PlatoonConfig,
                            "disturbances": DisturbanceConfig, "render": RenderConfig, "twin": TwinConfig}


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
            kwargs["seed"] = _check_int("seed", table["seed"], ge=0)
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
    from aam_mujoco.paths import scenario_path

    p = scenario_path(path)
    try:
        with open(p, "rb") as fh:
            table = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML: {exc}") from None
    return from_dict(table, source=str(p), with_sim=with_sim)


def shipped() -> list[str]:
    """Names of the scenarios shipped in scenarios/."""
    from aam_mujoco.paths import scenarios_dir

    return sorted(p.stem for p in scenarios_dir().glob("*.toml"))
