"""The world's scene, composed once with mujoco.MjSpec: what `aam_mujoco.physics.world.build` compiles.

Ground, sky and lights; the ATCo station's mast and SIM panel (visual only); eVTOL `i` attached from the asset with
the prefix `"evtol<i>/"` (bodies 1..M first); collidable sphere obstacles as mocap bodies that touch only the eVTOLs;
the corridor as a translucent, non-colliding tube; cameras `"side"` and `"top"`. A headless world
(`WorldSpec.visual = False`) leaves out what only the renderer uses, with the same masses, inertias and collision
geoms, so it flies bit for bit like the rendering world.

The specs only describe the scene; how it moves in time is World's job. Details: docs/physics.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from aam_mujoco.physics.vehicle import VehicleParams
from aam_mujoco.scenario import ROTOR_LAGS, ROTOR_MODELS, EnergyConfig

__all__ = ["ObstacleSpec", "WorldSpec", "vehicle_prefix", "obstacle_name", "check_spacing", "visual_only",
           "strip_visual", "compose", "arena_bytes", "ARENA_BASE_BYTES"]

_TUBE_RGBA = (0.30, 0.72, 1.0, 0.12)
_OBSTACLE_RGBA = (0.90, 0.35, 0.12, 1.0)
_RESERVED = ("ground", "station", "corridor")
_OBSTACLE_BIT = 2         # obstacles: contype 2, conaffinity 0 -> they touch vehicles (conaffinity |= 2) only, not
                          # the ground or each other, so resting or overlapping obstacles cost no contacts
_FOVY = 45.0
_ASPECT = 16.0 / 9.0
_MAST_HEIGHT = 30.0


_STEM = "evtol"


def vehicle_prefix(i: int) -> str:
    """Name prefix of eVTOL ``i`` in the world model: ``"evtol<i>/"``."""
    return f"{_STEM}{i}/"


def _vec3(value: object, name: str) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers (x, y, z), got {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


@dataclass(frozen=True)
class ObstacleSpec:
    """A collidable sphere; static, a constant-velocity mover, or a looped waypoint follower."""

    radius: float
    position: tuple[float, float, float]                 # centre at t = 0 (the path's first vertex)
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    waypoints: tuple[tuple[float, float, float], ...] = ()   # path position -> waypoints... -> position, looped
    speed: float = 0.0                                     # along the waypoint path, m/s
    appear_time: float = 0.0                               # absent (no contact, not drawn) before this time, s
    name: str = ""                                         # default "obstacle<i>"

    def __post_init__(self) -> None:
        if not (isinstance(self.radius, (int, float)) and math.isfinite(self.radius) and self.radius > 0.0):
            raise ValueError(f"ObstacleSpec.radius must be a finite number > 0 (m), got {self.radius!r}")
        object.__setattr__(self, "radius", float(self.radius))
        object.__setattr__(self, "position", _vec3(self.position, "ObstacleSpec.position"))
        object.__setattr__(self, "velocity", _vec3(self.velocity, "ObstacleSpec.velocity"))
        wps = tuple(_vec3(w, f"ObstacleSpec.waypoints[{k}]") for k, w in enumerate(self.waypoints))
        object.__setattr__(self, "waypoints", wps)
        if not (math.isfinite(self.speed) and self.speed >= 0.0):
            raise ValueError(f"ObstacleSpec.speed must be a finite number >= 0 (m/s), got {self.speed!r}")
        if not (math.isfinite(self.appear_time) and self.appear_time >= 0.0):
            raise ValueError(f"ObstacleSpec.appear_time must be a finite number >= 0 (s), got {self.appear_time!r}")
        if wps and any(self.velocity):
            raise ValueError("ObstacleSpec: give either velocity (constant-velocity mover) or waypoints, not both")
        if wps and self.speed <= 0.0 and any(w != self.position for w in wps):
            raise ValueError("ObstacleSpec.speed must be > 0 (m/s) for an obstacle that follows waypoints")
        if not isinstance(self.name, str):
            raise ValueError(f"ObstacleSpec.name must be a string, got {self.name!r}")

    @property
    def path(self) -> np.ndarray:
        """(K,3) vertices of the closed waypoint path, starting at ``position`` (K = 1: not on a path)."""
        pts = [self.position] + [w for w in self.waypoints]
        if len(pts) > 1 and pts[1] == pts[0]:
            pts.pop(1)
        return np.array(pts, dtype=float)


@dataclass(frozen=True, eq=False)
class WorldSpec:
    """Everything needed to build the world; arrays are copied, validated and made read-only."""

    positions: np.ndarray                    # (M,3) initial positions (body origin = CoM)
    velocities: np.ndarray | None = None     # (M,3) initial velocities (default at rest)
    yaws: np.ndarray | None = None           # (M,) initial headings, rad
    timestep: float = 0.005
    obstacles: tuple[ObstacleSpec, ...] = ()
    tube_points: np.ndarray | None = None    # (P,3) corridor centreline samples
    tube_radius: float = 0.0
    station: tuple[float, float, float] = (0.0, 0.0, 0.0)
    more_stations: tuple[tuple[float, float, float], ...] = ()   # further ATCo stations (drawn like the first)
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    asset: Path | None = None                # default aam_mujoco.util.paths.asset("evtol.xml")
    rotor_model: str = "wrench"              # "wrench" (per-airframe wrench, lag in numpy) | "actuators" (MJCF)
    rotor_lag: str = "euler"                 # wrench model: "euler" (MuJoCo's filter) | "exact" (zero-order hold)
    visual: bool = True                      # False: headless, without the visual-only geoms and unused sites
    energy: EnergyConfig | None = None       # rotor power and battery accounting every physics step (None: off)

    platoons: int = 1                        # the vehicles in this many consecutive equal blocks that never touch

    def __post_init__(self) -> None:
        def frozen(a: np.ndarray) -> np.ndarray:
            a = np.array(a, dtype=float)
            a.setflags(write=False)
            return a

        try:
            pos = np.array(self.positions, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"WorldSpec.positions must be an (M, 3) array of numbers: {exc}") from None
        if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 1:
            raise ValueError(f"WorldSpec.positions must have shape (M, 3) with M >= 1 eVTOLs, got shape {pos.shape}")
        if not np.all(np.isfinite(pos)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(pos), axis=1))[0])
            raise ValueError(f"WorldSpec.positions must be finite; eVTOL {bad} has {pos[bad].tolist()}")
        M = pos.shape[0]
        object.__setattr__(self, "positions", frozen(pos))
        vel = np.zeros((M, 3)) if self.velocities is None else np.array(self.velocities, dtype=float)
        if vel.shape != (M, 3) or not np.all(np.isfinite(vel)):
            raise ValueError(f"WorldSpec.velocities must be a finite array of shape ({M}, 3), got shape {vel.shape}")
        object.__setattr__(self, "velocities", frozen(vel))
        yaw = np.zeros(M) if self.yaws is None else np.array(self.yaws, dtype=float)
        if yaw.shape != (M,) or not np.all(np.isfinite(yaw)):
            raise ValueError(f"WorldSpec.yaws must be a finite array of shape ({M},), got shape {yaw.shape}")
        object.__setattr__(self, "yaws", frozen(yaw))
        if not (isinstance(self.timestep, (int, float)) and 0.0 < self.timestep <= 0.05):
            raise ValueError(f"WorldSpec.timestep must be in (0, 0.05] s, got {self.timestep!r}")
        obstacles = tuple(self.obstacles)
        for k, ob in enumerate(obstacles):
            if not isinstance(ob, ObstacleSpec):
                raise ValueError(f"WorldSpec.obstacles[{k}] must be an ObstacleSpec, got {type(ob).__name__}")
        object.__setattr__(self, "obstacles", obstacles)
        if self.tube_points is not None:
            tube = np.array(self.tube_points, dtype=float)
            if tube.ndim != 2 or tube.shape[1] != 3 or tube.shape[0] < 2 or not np.all(np.isfinite(tube)):
                raise ValueError(f"WorldSpec.tube_points must be a finite (P, 3) array with P >= 2, got shape "
                                 f"{tube.shape}")
            if not (math.isfinite(self.tube_radius) and self.tube_radius > 0.0):
                raise ValueError(f"WorldSpec.tube_radius must be > 0 (m) when tube_points are given, got "
                                 f"{self.tube_radius!r}")
            object.__setattr__(self, "tube_points", frozen(tube))
        elif not (math.isfinite(self.tube_radius) and self.tube_radius >= 0.0):
            raise ValueError(f"WorldSpec.tube_radius must be >= 0 (m), got {self.tube_radius!r}")
        object.__setattr__(self, "station", _vec3(self.station, "WorldSpec.station"))
        object.__setattr__(self, "more_stations", tuple(_vec3(st, f"WorldSpec.more_stations[{i}]")
                                                        for i, st in enumerate(self.more_stations)))
        object.__setattr__(self, "wind", _vec3(self.wind, "WorldSpec.wind"))
        if self.asset is not None:
            object.__setattr__(self, "asset", Path(self.asset))
        if not isinstance(self.visual, bool):
            raise ValueError(f"WorldSpec.visual must be True or False, got {self.visual!r}")
        if self.energy is not None and not isinstance(self.energy, EnergyConfig):
            raise ValueError(f"WorldSpec.energy must be an EnergyConfig or None, got {type(self.energy).__name__}")

        if (isinstance(self.platoons, bool) or not isinstance(self.platoons, int) or self.platoons < 1
                or M % self.platoons):
            raise ValueError(f"WorldSpec.platoons must be a positive integer dividing the {M} eVTOLs, got "
                             f"{self.platoons!r}")
        for name, allowed in (("rotor_model", ROTOR_MODELS), ("rotor_lag", ROTOR_LAGS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"WorldSpec.{name} must be one of {', '.join(repr(a) for a in allowed)}, got "
                                 f"{getattr(self, name)!r}")

    @property
    def count(self) -> int:
        """Number of eVTOLs M."""
        return int(self.positions.shape[0])



def obstacle_name(index: int, obstacle: ObstacleSpec) -> str:
    """The name of obstacle ``index`` in the model and in contact events: its own, or ``"obstacle<index>"``."""
    return obstacle.name or f"obstacle{index}"


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)]


def _simplify_polyline(points: np.ndarray, tol: float) -> np.ndarray:
    """Drop vertices whose removal moves the polyline by less than ``tol`` (greedy; keeps both ends)."""
    keep = [0]
    start = 0
    for j in range(2, points.shape[0]):
        a, b = points[start], points[j]
        inner = points[start + 1: j]
        ab = b - a
        L2 = float(ab @ ab)
        if L2 == 0.0:
            continue
        t = np.clip((inner - a) @ ab / L2, 0.0, 1.0)
        dev = np.linalg.norm(inner - (a + t[:, None] * ab), axis=1).max()
        if dev > tol:
            keep.append(j - 1)
            start = j - 1
    keep.append(points.shape[0] - 1)
    return points[keep]


def _camera_frames(lo: np.ndarray, hi: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Poses (pos, x axis, y axis) of the cameras "side" and "top" that frame the box [lo, hi]."""
    centre = 0.5 * (lo + hi)
    size = np.maximum(hi - lo, 1.0) * 1.1
    ty = math.tan(math.radians(_FOVY) / 2.0)
    tx = _ASPECT * ty
    # top: looking down, image x along world x
    h = max(size[0] / (2.0 * tx), size[1] / (2.0 * ty))
    top = (np.array([centre[0], centre[1], hi[2] + h]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    # side: looking horizontally across the long horizontal axis, image x along that axis
    along = np.array([1.0, 0.0, 0.0]) if size[0] >= size[1] else np.array([0.0, 1.0, 0.0])
    across = size[1] if size[0] >= size[1] else size[0]
    z_cam = np.cross(along, [0.0, 0.0, 1.0])                 # camera looks along -z_cam
    d = max(float(along @ size) / (2.0 * tx), size[2] / (2.0 * ty)) + 0.5 * across
    side = (centre + z_cam * d, along, np.array([0.0, 0.0, 1.0]))
    return {"side": side, "top": top}


def check_spacing(pos: np.ndarray, radius: float) -> None:
    """Refuse (ValueError) initial positions (M,3) closer than twice the vehicle's bounding ``radius``."""
    if pos.shape[0] < 2:
        return
    gap = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
    gap[np.diag_indices(pos.shape[0])] = np.inf
    i, j = np.unravel_index(np.argmin(gap), gap.shape)
    if gap[i, j] < 2.0 * radius:
        i, j = min(i, j), max(i, j)
        raise ValueError(f"WorldSpec.positions: eVTOLs {i} and {j} are {gap[i, j]:.2f} m apart, closer than twice "
                         f"the vehicle's bounding radius ({2.0 * radius:.2f} m): they would overlap")


def _scene_box(spec: WorldSpec, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Corners (lo, hi) of the box around the vehicles, the station's mast, the tube and the obstacles' paths."""
    stations = np.array([spec.station, *spec.more_stations])
    pts = [spec.positions - radius, spec.positions + radius, stations, stations + [0.0, 0.0, _MAST_HEIGHT + 3.0]]
    if spec.tube_points is not None:
        pts += [spec.tube_points - spec.tube_radius, spec.tube_points + spec.tube_radius]
    for ob in spec.obstacles:
        pts += [ob.path - ob.radius, ob.path + ob.radius]
    allp = np.vstack(pts)
    return allp.min(axis=0), allp.max(axis=0)


def _set_options(s: mujoco.MjSpec, spec: WorldSpec, centre: np.ndarray, extent: float) -> None:
    """Model name, timestep and integrator (implicitfast), scene statistics and the visual settings."""
    s.modelname = "aam_world"
    s.option.timestep = float(spec.timestep)
    s.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    s.stat.extent = extent
    s.stat.center = centre.tolist()
    s.visual.map.znear = 0.5 / extent               # near plane 0.5 m
    s.visual.map.zfar = 6.0                          # far plane 6 x extent
    s.visual.map.haze = 0.15
    s.visual.global_.offwidth = 1920
    s.visual.global_.offheight = 1080
    s.visual.global_.fovy = _FOVY
    s.visual.quality.shadowsize = 4096
    s.visual.headlight.ambient = [0.35, 0.35, 0.38]
    s.visual.headlight.diffuse = [0.45, 0.45, 0.45]
    s.visual.headlight.specular = [0.1, 0.1, 0.1]
    s.visual.rgba.haze = [0.78, 0.85, 0.93, 1.0]


def _add_materials(s: mujoco.MjSpec) -> None:
    """Textures and materials: skybox, ground grid, the SIM panel's cells, the mast."""
    s.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                  rgb1=[0.42, 0.62, 0.88], rgb2=[0.93, 0.96, 1.0], width=64, height=384)
    s.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                  rgb1=[0.36, 0.45, 0.33], rgb2=[0.33, 0.42, 0.30], mark=mujoco.mjtMark.mjMARK_EDGE,
                  markrgb=[0.75, 0.78, 0.72], width=512, height=512)
    ground_mat = s.add_material(name="ground", texrepeat=[0.02, 0.02], texuniform=True, reflectance=0.0)
    ground_mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    s.add_texture(name="sim_cells", type=mujoco.mjtTexture.mjTEXTURE_2D,
                  builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=[0.85, 0.70, 0.25], rgb2=[0.15, 0.22, 0.45],
                  mark=mujoco.mjtMark.mjMARK_EDGE, markrgb=[0.05, 0.05, 0.05], width=64, height=64)
    sim_mat = s.add_material(name="sim_panel", texrepeat=[2.0, 2.5], specular=0.8, shininess=0.8)
    sim_mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "sim_cells"
    s.add_material(name="mast", rgba=[0.62, 0.64, 0.68, 1.0], specular=0.5)


def _add_ground_and_sun(wb: mujoco.MjsBody, lo: np.ndarray, hi: np.ndarray, centre: np.ndarray,
                        extent: float) -> None:
    """The ground plane (1 km beyond the scene box) and the directional sun, shadows off."""
    half = float(max(np.abs(lo[:2] - centre[:2]).max(), np.abs(hi[:2] - centre[:2]).max()) + 1000.0)
    wb.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[half, half, 50.0],
                pos=[centre[0], centre[1], 0.0], material="ground", contype=1, conaffinity=1, group=0)
    sun_dir = np.array([-0.35, -0.25, -1.0])
    sun_dir /= np.linalg.norm(sun_dir)
    wb.add_light(name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, pos=(centre - sun_dir * extent).tolist(),
                 dir=sun_dir.tolist(), diffuse=[0.75, 0.73, 0.68], specular=[0.3, 0.3, 0.3],
                 ambient=[0.12, 0.12, 0.14], castshadow=False)


def _add_station(wb: mujoco.MjsBody, station: tuple[float, float, float], centre: np.ndarray,
                 name: str = "station") -> None:
    """The ATCo station `name`: base, mast, SIM panel facing the scene centre, beacon (visual only)."""
    st = np.array(station)
    face = centre[:2] - st[:2]
    heading = math.atan2(face[1], face[0]) if np.linalg.norm(face) > 1e-6 else 0.0
    vis = {"contype": 0, "conaffinity": 0, "group": 2}
    wb.add_geom(name=f"{name}/base", type=mujoco.mjtGeom.mjGEOM_BOX, size=[3.0, 3.0, 1.0],
                pos=(st + [0, 0, 1.0]).tolist(), rgba=[0.45, 0.47, 0.5, 1.0], **vis)
    wb.add_geom(name=f"{name}/mast", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.6, 0.5 * _MAST_HEIGHT, 0.0],
                pos=(st + [0, 0, 0.5 * _MAST_HEIGHT]).tolist(), material="mast", **vis)
    panel_pos = st + [0.0, 0.0, _MAST_HEIGHT - 2.0] + 0.9 * np.array([math.cos(heading), math.sin(heading), 0.0])
    # panel normal (its local z) faces the scene; local x horizontal, local y up
    wb.add_geom(name=f"{name}/sim_panel", type=mujoco.mjtGeom.mjGEOM_BOX, size=[3.0, 2.5, 0.15],
                pos=panel_pos.tolist(), material="sim_panel",
                xyaxes=[-math.sin(heading), math.cos(heading), 0.0, 0.0, 0.0, 1.0], **vis)
    wb.add_geom(name=f"{name}/beacon", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.8, 0, 0],
                pos=(st + [0, 0, _MAST_HEIGHT + 0.8]).tolist(), rgba=[1.0, 0.15, 0.1, 1.0], **vis)


def visual_only(geom: mujoco.MjsGeom) -> bool:
    """Whether a geom only shows: no contacts (contype = conaffinity = 0) and no mass (mass 0, or density 0)."""
    if geom.contype or geom.conaffinity:
        return False
    return geom.mass == 0.0 or (math.isnan(geom.mass) and geom.density == 0.0)


def strip_visual(asset: mujoco.MjSpec, sites: bool) -> int:
    """Delete a vehicle asset's visual-only geoms and its cameras (the chase camera: a headless world is never
    rendered), and, if ``sites``, all its sites; returns how many went."""
    gone = [g for g in asset.geoms if visual_only(g)] + list(asset.cameras) + (list(asset.sites) if sites else [])
    for element in gone:
        asset.delete(element)
    return len(gone)


_GROUP = 10               # vehicles per replicated group: one decimal digit of the index, so names stay "evtol<i>/"


def _vehicle_group(child: mujoco.MjSpec, n: int) -> mujoco.MjSpec:
    """A spec of ``n`` copies of ``child`` at the origin, prefixed ``"<k>/"`` (k < n <= 10)."""
    group = mujoco.MjSpec()
    group.copy_during_attach = True
    for k in range(n):
        group.attach(child, frame=group.worldbody.add_frame(), prefix=f"{k}/")
    return group


_FLAT_UP_TO = 100         # vehicles that go in groups of 10 straight into the world; the rest in groups of 100


def _hundred_group(child: mujoco.MjSpec, n: int) -> mujoco.MjSpec:
    """A spec of ``n`` copies (n <= 100) of ``child`` from groups of 10: copy 10 h + k prefixed ``"<h><k>/"`` (h = 0
    too: attached as ``"evtol<g>"``, copy 100 g + k is ``"evtol<g>0<k>/"``)."""
    group = mujoco.MjSpec()
    group.copy_during_attach = True
    ten = _vehicle_group(child, min(_GROUP, n))
    for h in range(-(-n // _GROUP)):
        m = min(_GROUP, n - _GROUP * h)
        part = ten if m == min(_GROUP, n) else _vehicle_group(child, m)
        group.attach(part, frame=group.worldbody.add_frame(), prefix=f"{h}")
    return group


def _add_vehicles(s: mujoco.MjSpec, spec: WorldSpec, asset: mujoco.MjSpec, params: VehicleParams) -> None:
    """eVTOL i from a copy of the asset, prefixed ``"evtol<i>/"``, at its pose; collision geoms accept obstacles.

    MjSpec.attach costs time in proportion to the spec attached to, and copying the asset costs as much again, so
    one group of 10 vehicles at the origin is built once and attached (copied) M/10 times, with the prefix
    ``"evtol<g>"`` for group g (``"evtol"`` for the first): vehicle k of group g is ``"evtol<10 g + k>/"``; then each
    root body gets its pose. The compiled model is the one of a frame per vehicle (the poses compose with identity
    frames exactly), in 0.10-0.13 s at M = 100 against 0.15-0.20 s for a copy of the asset per vehicle attached in
    groups of sqrt(M), and about 1.5 s for all attached straight into the world. Beyond _FLAT_UP_TO vehicles the
    groups of 10 make groups of 100 (`_hundred_group`), attached M/100 times: the same names, order and model.
    """
    child = asset.copy()
    if not spec.visual:                              # headless: the rotor sites only serve the MJCF actuators
        strip_visual(child, sites=spec.rotor_model == "wrench")
    root = child.body(params.body)
    root.pos = [0.0, 0.0, 0.0]
    root.quat = [1.0, 0.0, 0.0, 0.0]
    for geom in child.geoms:                         # vehicles also accept contacts from the obstacles' bit
        if geom.contype or geom.conaffinity:
            geom.conaffinity = geom.conaffinity | _OBSTACLE_BIT
    M = spec.count
    s.copy_during_attach = True
    first = min(M, _FLAT_UP_TO)                      # the first 100 (or all up to _FLAT_UP_TO) in groups of 10
    full = _vehicle_group(child, min(_GROUP, M))
    for g in range(0, -(-first // _GROUP)):
        n = min(_GROUP, first - _GROUP * g)
        group = full if n == min(_GROUP, M) else _vehicle_group(child, n)
        s.attach(group, frame=s.worldbody.add_frame(), prefix=_STEM if g == 0 else f"{_STEM}{g}")
    hundred = _GROUP * _GROUP
    big = _hundred_group(child, hundred) if M >= first + hundred else None
    for g in range(1, -(-M // hundred) if M > first else 1):   # then groups of 100: "evtol<g>" + "<h><k>/"
        n = min(hundred, M - hundred * g)
        group = big if n == hundred else _hundred_group(child, n)
        s.attach(group, frame=s.worldbody.add_frame(), prefix=f"{_STEM}{g}")
    name = params.body.split("/", 1)[-1]
    for i in range(M):
        body = s.body(f"{vehicle_prefix(i)}{name}")
        body.pos = spec.positions[i].tolist()
        body.quat = _yaw_quat(float(spec.yaws[i]))


def _add_obstacles(wb: mujoco.MjsBody, obstacles: tuple[ObstacleSpec, ...]) -> None:
    """One mocap body with a sphere geom per obstacle, both named after it; names must be unique, not reserved."""
    names = set()
    for k, ob in enumerate(obstacles):
        name = obstacle_name(k, ob)
        if name in names or name.startswith(("evtol",) + _RESERVED):
            raise ValueError(f"WorldSpec.obstacles[{k}].name {name!r} is taken or reserved (names must be unique "
                             f"and must not start with 'evtol', 'ground', 'station' or 'corridor')")
        names.add(name)
        body = wb.add_body(name=name, mocap=True, pos=list(ob.position))
        body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[ob.radius, 0, 0],
                      rgba=list(_OBSTACLE_RGBA), contype=_OBSTACLE_BIT, conaffinity=0, group=0)


def _add_tube(wb: mujoco.MjsBody, tube_points: np.ndarray, tube_radius: float) -> None:
    """The corridor tube: translucent capsules along the simplified centreline, no contacts."""
    tol = max(0.01 * tube_radius, 0.25)
    pts = _simplify_polyline(np.asarray(tube_points), tol)
    for k in range(pts.shape[0] - 1):
        if np.linalg.norm(pts[k + 1] - pts[k]) < 1e-9:
            continue
        wb.add_geom(name=f"corridor/seg{k}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                    size=[tube_radius, 0, 0], fromto=np.concatenate([pts[k], pts[k + 1]]).tolist(),
                    rgba=list(_TUBE_RGBA), contype=0, conaffinity=0, group=2, castshadow=False)


def _add_cameras(wb: mujoco.MjsBody, lo: np.ndarray, hi: np.ndarray) -> None:
    """The fixed cameras "side" and "top", framing the box [lo, hi]."""
    for name, (pos, xax, yax) in _camera_frames(lo, hi).items():
        wb.add_camera(name=name, pos=pos.tolist(), xyaxes=np.concatenate([xax, yax]).tolist(), fovy=_FOVY)


def compose(spec: WorldSpec, asset: mujoco.MjSpec, params: VehicleParams) -> mujoco.MjSpec:
    """The world's MjSpec: scene, ``spec.count`` copies of the vehicle ``asset`` (read as ``params``), obstacles."""
    s = mujoco.MjSpec()
    lo, hi = _scene_box(spec, params.bounding_radius)
    centre = 0.5 * (lo + hi)
    extent = float(np.linalg.norm(hi - lo))
    _set_options(s, spec, centre, extent)
    _add_materials(s)
    wb = s.worldbody
    _add_ground_and_sun(wb, lo, hi, centre, extent)
    if spec.visual:
        _add_station(wb, spec.station, centre)
        for i, st in enumerate(spec.more_stations, start=1):
            _add_station(wb, st, centre, f"station{i}")
    _add_vehicles(s, spec, asset, params)   # first: bodies 1..M, joints 0..M-1, actuators 0..M*R-1 (World relies on it)
    _add_obstacles(wb, spec.obstacles)
    if spec.tube_points is not None and spec.visual:
        _add_tube(wb, spec.tube_points, spec.tube_radius)
    _add_cameras(wb, lo, hi)
    _size_arena(s)
    return s


ARENA_BASE_BYTES = 16 * 2**20   # MuJoCo's own default arena for these worlds is 13-16 MiB


def arena_bytes(nbody: int) -> int | None:
    """The arena (bytes) a world of `nbody` bodies needs, or None where MuJoCo's default suffices: its broad phase
    takes about 2·nbody² bytes from the stack (2000 obstacles: 8 MB), sized here at twice that."""
    need = 4 * nbody * nbody
    return None if need <= 2**22 else ARENA_BASE_BYTES + need


def _size_arena(s: mujoco.MjSpec) -> None:
    """Sets <size memory> from the number of bodies, so that mj_stackAlloc never runs out in the broad phase."""
    size = arena_bytes(len(s.bodies))
    if size is not None:
        s.memory = size
