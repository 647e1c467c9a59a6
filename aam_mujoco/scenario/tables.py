"""The scenario's tables as frozen, validated dataclasses: [time], [corridor], [platoon], [[obstacles]],
[disturbances], [render], [twin]; [safety] is aam_mujoco.safety.filter.SafetyConfig and [fields] fields.FieldParams."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aam_mujoco.guidance.corridor import FORMATIONS, Corridor
from aam_mujoco.scenario.errors import (
    _CAMERA_RE,
    _COORD,
    _KM50,
    _SPEED,
    _TIME,
    CAMERAS,
    MAX_STEPS_PER_SLOT,
    ROTOR_LAGS,
    ROTOR_MODELS,
    TURBULENCE_LEVELS_KT,
    TURBULENCE_MODELS,
    TWIN_SCHEMES,
    Vec3,
    _check_choice,
    _check_int,
    _check_num,
    _check_vec3,
)

__all__ = ["TimeConfig", "CorridorConfig", "PlatoonConfig", "ObstacleConfig", "DisturbanceConfig", "RenderConfig",
           "TwinConfig"]


# ---------------------------------------------------------------------------------------------------- configs
@dataclass(frozen=True)
class TimeConfig:
    """N slots of slot_s seconds; physics timestep and guidance rate (both whole numbers of physics steps); how the
    physics step applies the rotors (``rotor_model``, ``rotor_lag``: see aam_mujoco.physics.rotors)."""

    slots: int = 30
    slot_s: float = 2.0
    physics_dt: float = 0.005
    guidance_hz: float = 20.0
    rotor_model: str = "wrench"
    rotor_lag: str = "euler"

    def __post_init__(self) -> None:
        _check_choice("rotor_model", self.rotor_model, ROTOR_MODELS)
        _check_choice("rotor_lag", self.rotor_lag, ROTOR_LAGS)
        object.__setattr__(self, "slots", _check_int("slots", self.slots, ge=1, le=10_000))  # 10 000 slots: hours
        object.__setattr__(self, "slot_s", _check_num("slot_s", self.slot_s, gt=0.0, le=60.0))  # retune each minute
        # 0.1 ms resolves any rotor lag; above 50 ms the 0.05-0.1 s motor lag and the attitude loop are not resolved
        object.__setattr__(self, "physics_dt", _check_num("physics_dt", self.physics_dt, ge=1e-4, le=0.05))
        object.__setattr__(self, "guidance_hz", _check_num("guidance_hz", self.guidance_hz, gt=0.0, le=1000.0))
        if self.slot_s / self.physics_dt > MAX_STEPS_PER_SLOT * (1.0 + 1e-9):
            raise ValueError(f"physics_dt: slot_s / physics_dt = {self.slot_s / self.physics_dt:.6g} physics steps "
                             f"per slot; allowed: at most {MAX_STEPS_PER_SLOT} (a larger physics_dt or a shorter "
                             f"slot_s)")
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
        """Physics steps in one guidance period (at least one)."""
        return max(1, round(1.0 / (self.guidance_hz * self.physics_dt)))

    @property
    def guidance_step_s(self) -> float:
        """The guidance period as flown: a whole number of physics steps (s)."""
        return self.steps_per_guidance * self.physics_dt

    @property
    def guidance_per_slot(self) -> int:
        """Guidance updates in one slot (at least one)."""
        return max(1, round(self.slot_s / self.guidance_step_s))


@dataclass(frozen=True)
class CorridorConfig:
    """Centreline points (P,3), tube radius and corner radius (m)."""

    points: tuple[Vec3, ...]
    radius: float = 150.0
    corner_radius: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.points, (str, bytes)) or not hasattr(self.points, "__len__"):
            raise ValueError(f"points: must be a list of [x, y, z] points (at least 2), got {self.points!r}")
        pts = tuple(_check_vec3(f"points[{i}]", p, bound=_COORD) for i, p in enumerate(self.points))
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "radius", _check_num("radius", self.radius, le=_KM50))
        object.__setattr__(self, "corner_radius", _check_num("corner_radius", self.corner_radius, le=_KM50))
        self.build()            # geometric checks (ValueError naming points / radius / corner_radius)

    def build(self) -> Corridor:
        """The `~aam_mujoco.guidance.corridor.Corridor`."""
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
        # 1000: a fleet far beyond one corridor's capacity (the scale benchmark flies 300)
        object.__setattr__(self, "count", _check_int("count", self.count, ge=1, le=1000))
        object.__setattr__(self, "spacing", _check_num("spacing", self.spacing, ge=0.0, le=_KM50))
        object.__setattr__(self, "entry_speed", _check_num("entry_speed", self.entry_speed, ge=0.0, le=_SPEED))
        object.__setattr__(self, "safety_separation", _check_num("safety_separation", self.safety_separation,
                                                                 ge=0.0, le=_KM50))
        _check_choice("formation", self.formation, FORMATIONS)
        object.__setattr__(self, "arrival_radius", _check_num("arrival_radius", self.arrival_radius, gt=0.0,
                                                              le=_KM50))
        if self.count > 1 and self.spacing < self.safety_separation:
            raise ValueError(f"spacing: must be >= safety_separation ({self.safety_separation:g} m) so that the "
                             f"platoon does not start in conflict, got {self.spacing:g}")


@dataclass(frozen=True)
class ObstacleConfig:
    """A sphere obstacle; same fields as ``world.ObstacleSpec`` (its motion: docs/scenarios.md)."""

    radius: float
    position: Vec3
    velocity: Vec3 = (0.0, 0.0, 0.0)
    waypoints: tuple[Vec3, ...] = ()
    speed: float = 0.0
    appear_time: float = 0.0
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius", _check_num("radius", self.radius, gt=0.0, le=_KM50))
        object.__setattr__(self, "position", _check_vec3("position", self.position, bound=_COORD))
        object.__setattr__(self, "velocity", _check_vec3("velocity", self.velocity, bound=_SPEED))
        if isinstance(self.waypoints, (str, bytes)) or not hasattr(self.waypoints, "__len__"):
            raise ValueError(f"waypoints: must be a list of [x, y, z] points, got {self.waypoints!r}")
        wps = tuple(_check_vec3(f"waypoints[{i}]", p, bound=_COORD) for i, p in enumerate(self.waypoints))
        object.__setattr__(self, "waypoints", wps)
        object.__setattr__(self, "speed", _check_num("speed", self.speed, ge=0.0, le=_SPEED))
        object.__setattr__(self, "appear_time", _check_num("appear_time", self.appear_time, ge=0.0, le=_TIME))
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
    """What the digital twin does not know: mean wind (m/s), gusts (std m/s, time constant s), sensor noise (m);
    the turbulence model ("gusts": first-order gusts at the guidance rate; "dryden": MIL-F-8785C Dryden turbulence
    every physics step, of a level or a wind at 20 ft in m/s)."""

    wind: Vec3 = (0.0, 0.0, 0.0)
    gust_std: float = 0.0
    gust_tau_s: float = 5.0
    sensor_noise_m: float = 0.0
    turbulence: str = "gusts"
    turbulence_level: str = "moderate"
    wind_20ft_mps: float = 0.0

    def __post_init__(self) -> None:
        # 100 m/s: beyond the strongest hurricane's sustained wind; an eVTOL does not fly in a third of it
        object.__setattr__(self, "wind", _check_vec3("wind", self.wind, bound=100.0))
        object.__setattr__(self, "gust_std", _check_num("gust_std", self.gust_std, ge=0.0, le=50.0))
        object.__setattr__(self, "gust_tau_s", _check_num("gust_tau_s", self.gust_tau_s, gt=0.0, le=3600.0))
        object.__setattr__(self, "sensor_noise_m", _check_num("sensor_noise_m", self.sensor_noise_m, ge=0.0,
                                                              le=1000.0))
        _check_choice("turbulence", self.turbulence, TURBULENCE_MODELS)
        _check_choice("turbulence_level", self.turbulence_level, tuple(TURBULENCE_LEVELS_KT))
        # 50 m/s at 20 ft (97 kt): twice the severe level's 45 kt
        object.__setattr__(self, "wind_20ft_mps", _check_num("wind_20ft_mps", self.wind_20ft_mps, ge=0.0, le=50.0))
        if self.gust_std > 0.0 and self.turbulence != "gusts":
            raise ValueError(f"gust_std: must be 0 with turbulence = {self.turbulence!r} (the gusts are the "
                             f"\"gusts\" model), got {self.gust_std:g}")
        if self.turbulence != "dryden" and (self.wind_20ft_mps > 0.0 or self.turbulence_level != "moderate"):
            raise ValueError(f"turbulence: must be \"dryden\" when turbulence_level or wind_20ft_mps is set, got "
                             f"{self.turbulence!r}")

    @property
    def wind_20ft(self) -> float:
        """The Dryden model's wind at 20 ft, m/s: wind_20ft_mps when > 0, else the level's (15/30/45 kt)."""
        if self.wind_20ft_mps > 0.0:
            return self.wind_20ft_mps
        return TURBULENCE_LEVELS_KT[self.turbulence_level] * 1852.0 / 3600.0


@dataclass(frozen=True)
class RenderConfig:
    """Off-screen video: frame size, frame rate, cameras ("chase", "side", "top" or "evtol<i>/chase")."""

    width: int = 640
    height: int = 360
    fps: int = 30
    cameras: tuple[str, ...] = CAMERAS
    speed: float = 3.0  # simulated seconds per video second

    def __post_init__(self) -> None:
        object.__setattr__(self, "speed", _check_num("speed", self.speed, gt=0.0, le=1000.0))
        object.__setattr__(self, "width", _check_int("width", self.width, ge=16, le=7680))  # 8K UHD
        object.__setattr__(self, "height", _check_int("height", self.height, ge=16, le=4320))
        object.__setattr__(self, "fps", _check_int("fps", self.fps, ge=1, le=240))
        for key in ("width", "height"):       # H.264 (yuv420p) frames have even sides
            if getattr(self, key) % 2:
                raise ValueError(f"{key}: must be even (an H.264 video frame's sides are), got {getattr(self, key)}")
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
    tolerance ε_thr, whether the eVTOLs report the uncharted obstacles they sense (within the scenario's
    ``[safety] sense_range_m``) and the seeded random restarts of the SIM twin's first solve."""

    scheme: str = "dt"
    sync_every: int = 10
    min_rate_bps_hz: float = 0.1
    max_iterations: int = 3
    trajectory_tol_m: float = 1.0
    eps_thr: float = 1e-6
    report_obstacles: bool = True
    restarts: int = 3

    def __post_init__(self) -> None:
        _check_choice("scheme", self.scheme, TWIN_SCHEMES)
        object.__setattr__(self, "sync_every", _check_int("sync_every", self.sync_every, ge=1, le=10_000))
        # 100 bit/s/Hz needs an SNR of 300 dB: no link reaches it
        object.__setattr__(self, "min_rate_bps_hz", _check_num("min_rate_bps_hz", self.min_rate_bps_hz, ge=0.0,
                                                               le=100.0))
        object.__setattr__(self, "max_iterations", _check_int("max_iterations", self.max_iterations, ge=1, le=1000))
        object.__setattr__(self, "trajectory_tol_m", _check_num("trajectory_tol_m", self.trajectory_tol_m, gt=0.0,
                                                                le=_KM50))
        object.__setattr__(self, "eps_thr", _check_num("eps_thr", self.eps_thr, gt=0.0, le=1.0))
        if not isinstance(self.report_obstacles, bool):
            raise ValueError(f"report_obstacles: must be true or false, got {self.report_obstacles!r}")
        object.__setattr__(self, "restarts", _check_int("restarts", self.restarts, ge=0, le=1000))


