"""The physical world: M eVTOLs attached from the MJCF asset with mujoco.MjSpec, obstacles, corridor, station.

Scene (built once by :func:`build`):

* ground plane with a grid texture, sized to the scene; gradient skybox; a directional sun (shadows off) and
  the headlight;
* the ATCo station at ``WorldSpec.station``: a 30 m mast carrying the SIM panel (visual only);
* eVTOL ``i`` attached from the asset with the prefix ``"evtol<i>/"`` (free joint, CoM at the body origin) at
  its pose, with its initial velocity; motors start at the hover thrust, so the platoon starts in trim;
* collidable sphere obstacles as mocap bodies named after ``ObstacleSpec.name`` (default ``"obstacle<i>"``):
  static ones stay put, movers follow a constant velocity or a looped waypoint path (``position`` -> waypoints
  -> ``position``, at ``speed``), as a function of the simulated time.  They collide with the eVTOLs only (not
  with the ground or each other).  An obstacle with ``appear_time > 0`` is absent until then: its geom has
  alpha 0 (the renderer skips it) and contype = conaffinity = 0 (no contacts), set in the model at run time;
  it moves along its path meanwhile, so it appears where its path has taken it;
* the corridor as a translucent, non-colliding tube: capsules along ``tube_points`` (collinear runs merged);
* cameras ``"side"`` and ``"top"`` framing the whole scene, and ``"evtol<i>/chase"`` from the asset.

Stepping keeps MuJoCo's derived quantities consistent with the state: ``step`` applies the wind drag
(``xfrc_applied``), runs ``mj_step2`` (actuation, dynamics, integration), moves the obstacles to the new time and
runs ``mj_step1`` (kinematics, collision), so ``rotations``, contacts and camera poses always belong to the
current ``qpos``/``qvel``.  Integrator: ``implicitfast`` (one evaluation per step, stable with the stiff contact
and actuator terms, and it allows the mj_step1/mj_step2 split; RK4 would cost four evaluations per step and
cannot be split).

Contact events: one ``ContactEvent(time, vehicle, other)`` each time a (vehicle, other) pair starts touching
(``other`` is "ground", an obstacle's name, or ``"evtol<j>"`` with j > vehicle); a vehicle's own geoms never
count.  At build, contacts other than standing on the ground are reported at t = 0; after ``set_state`` and
``set_vehicle_states`` the contacts present are taken as known (no events).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from aam_mujoco import paths
from aam_mujoco.vehicle import AIR_DENSITY, AssetError, VehicleParams, load_vehicle_spec, read_vehicle

__all__ = ["ObstacleSpec", "WorldSpec", "ContactEvent", "VehicleViews", "World", "build", "vehicle_prefix",
           "STATE_SPEC"]

STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
"""What get_state/set_state hold: time, qpos, qvel, act, ctrl, applied forces, mocap poses, solver warm start."""

_HOLD_STEPS = 10          # step(n): drag and obstacle poses are refreshed at least every this many physics steps
_TIME_EPS = 1e-9          # s: summed timesteps drift by ~1e-13; an obstacle due at t appears at the step reaching t
_TUBE_RGBA = (0.30, 0.72, 1.0, 0.12)
_OBSTACLE_RGBA = (0.90, 0.35, 0.12, 1.0)
_RESERVED = ("ground", "station", "corridor")
_OBSTACLE_BIT = 2         # obstacles: contype 2, conaffinity 0 -> they touch vehicles (conaffinity |= 2) only, not
                          # the ground or each other, so resting or overlapping obstacles cost no contacts
_FOVY = 45.0
_ASPECT = 16.0 / 9.0
_MAST_HEIGHT = 30.0


def vehicle_prefix(i: int) -> str:
    """Name prefix of eVTOL ``i`` in the world model: ``"evtol<i>/"``."""
    return f"evtol{i}/"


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
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    asset: Path | None = None                # default aam_mujoco.paths.asset("evtol.xml")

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
        object.__setattr__(self, "wind", _vec3(self.wind, "WorldSpec.wind"))
        if self.asset is not None:
            object.__setattr__(self, "asset", Path(self.asset))

    @property
    def count(self) -> int:
        """Number of eVTOLs M."""
        return int(self.positions.shape[0])


@dataclass(frozen=True)
class ContactEvent:
    """eVTOL ``vehicle`` started touching ``other`` ("ground", an obstacle's name, or "evtol<j>") at ``time``."""

    time: float
    vehicle: int
    other: str


class VehicleViews(NamedTuple):
    """Live, read-only views of the vehicles' state in MjData (no copy; they change as the world steps)."""

    positions: np.ndarray            # (M,3) world
    velocities: np.ndarray           # (M,3) world
    quaternions: np.ndarray          # (M,4) w, x, y, z
    rotations: np.ndarray            # (M,3,3) body -> world
    angular_velocities: np.ndarray   # (M,3) body frame


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)]


def _quat_from_matrices(rot: np.ndarray) -> np.ndarray:
    """(M,4) unit quaternions (w,x,y,z) of rotation matrices (M,3,3), vectorised (Shepperd's method)."""
    m = rot
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((rot.shape[0], 4))
    s = np.sqrt(np.maximum(1.0 + 2.0 * cand[np.arange(rot.shape[0]), k] - tr, 1e-300)) * 2.0   # 4 * |q_k|
    w = k == 0
    q[w] = np.stack([0.25 * s[w], (m[w, 2, 1] - m[w, 1, 2]) / s[w], (m[w, 0, 2] - m[w, 2, 0]) / s[w],
                     (m[w, 1, 0] - m[w, 0, 1]) / s[w]], axis=1)
    x = k == 1
    q[x] = np.stack([(m[x, 2, 1] - m[x, 1, 2]) / s[x], 0.25 * s[x], (m[x, 0, 1] + m[x, 1, 0]) / s[x],
                     (m[x, 0, 2] + m[x, 2, 0]) / s[x]], axis=1)
    y = k == 2
    q[y] = np.stack([(m[y, 0, 2] - m[y, 2, 0]) / s[y], (m[y, 0, 1] + m[y, 1, 0]) / s[y], 0.25 * s[y],
                     (m[y, 1, 2] + m[y, 2, 1]) / s[y]], axis=1)
    z = k == 3
    q[z] = np.stack([(m[z, 1, 0] - m[z, 0, 1]) / s[z], (m[z, 0, 2] + m[z, 2, 0]) / s[z],
                     (m[z, 1, 2] + m[z, 2, 1]) / s[z], 0.25 * s[z]], axis=1)
    q *= np.where(q[:, :1] < 0.0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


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


class World:
    """MuJoCo model + data of the platoon scene, with vectorised state access (see the module docstring)."""

    def __init__(self, spec: WorldSpec) -> None:
        if not isinstance(spec, WorldSpec):
            raise ValueError(f"spec must be a WorldSpec, got {type(spec).__name__}")
        self.spec = spec
        asset_path = spec.asset if spec.asset is not None else paths.asset("evtol.xml")
        asset = load_vehicle_spec(asset_path)
        try:
            asset_model = asset.compile()
        except Exception as exc:
            raise AssetError(f"eVTOL asset {asset_path}: does not compile: {exc}") from exc
        standalone = read_vehicle(asset_model, "", source=str(asset_path))
        self._check_spacing(spec.positions, standalone.bounding_radius)
        self.mjspec = self._compose(spec, asset, standalone)
        try:
            self.model = self.mjspec.compile()
        except Exception as exc:
            raise AssetError(f"eVTOL asset {asset_path}: the world does not compile: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        self.count = M = spec.count
        self.vehicle: VehicleParams = read_vehicle(self.model, vehicle_prefix(0), source=str(asset_path))
        self.rotor_count = R = self.vehicle.rotor_count
        self._index(M, R)
        self._init_obstacles()
        self.events: list[ContactEvent] = []
        self._touching: set[tuple[int, str]] = set()
        self._wind = np.zeros((M, 3))
        self._wind[:] = spec.wind
        self._drag_k = np.array(-0.5 * AIR_DENSITY * self.vehicle.drag_area)
        self._drag_on = self.vehicle.drag_area > 0.0

        d = self.data
        self._qvel6[:, 0:3] = spec.velocities
        hover = np.asarray(self.vehicle.allocation_pinv) @ np.array([self.vehicle.weight, 0.0, 0.0, 0.0])
        hover = np.clip(hover, self.vehicle.thrust_min, self.vehicle.thrust_max)
        self._ctrl[:] = hover
        if self.model.na:
            self._act[:] = hover
        self._sync_obstacles()
        mujoco.mj_forward(self.model, d)
        # contacts at t = 0: standing on the ground is how a flight may start; anything else is a collision
        self._touching = self._current_contacts()
        self.events.extend(ContactEvent(0.0, v, other) for v, other in sorted(self._touching) if other != "ground")
        self._initial_state = self.get_state()

    # ------------------------------------------------------------------------------------------------- building
    @staticmethod
    def _check_spacing(pos: np.ndarray, radius: float) -> None:
        if pos.shape[0] < 2:
            return
        gap = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
        gap[np.diag_indices(pos.shape[0])] = np.inf
        i, j = np.unravel_index(np.argmin(gap), gap.shape)
        if gap[i, j] < 2.0 * radius:
            i, j = min(i, j), max(i, j)
            raise ValueError(f"WorldSpec.positions: eVTOLs {i} and {j} are {gap[i, j]:.2f} m apart, closer than twice "
                             f"the vehicle's bounding radius ({2.0 * radius:.2f} m): they would overlap")

    @staticmethod
    def _scene_box(spec: WorldSpec, radius: float) -> tuple[np.ndarray, np.ndarray]:
        pts = [spec.positions - radius, spec.positions + radius, np.array([spec.station]),
               np.array(spec.station) + [0.0, 0.0, _MAST_HEIGHT + 3.0]]
        if spec.tube_points is not None:
            pts += [spec.tube_points - spec.tube_radius, spec.tube_points + spec.tube_radius]
        for ob in spec.obstacles:
            pts += [ob.path - ob.radius, ob.path + ob.radius]
        allp = np.vstack(pts)
        return allp.min(axis=0), allp.max(axis=0)

    def _compose(self, spec: WorldSpec, asset: mujoco.MjSpec, params: VehicleParams) -> mujoco.MjSpec:
        s = mujoco.MjSpec()
        s.modelname = "aam_world"
        s.option.timestep = float(spec.timestep)
        s.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        lo, hi = self._scene_box(spec, params.bounding_radius)
        centre = 0.5 * (lo + hi)
        extent = float(np.linalg.norm(hi - lo))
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

        wb = s.worldbody
        half = float(max(np.abs(lo[:2] - centre[:2]).max(), np.abs(hi[:2] - centre[:2]).max()) + 1000.0)
        wb.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[half, half, 50.0],
                    pos=[centre[0], centre[1], 0.0], material="ground", contype=1, conaffinity=1, group=0)
        sun_dir = np.array([-0.35, -0.25, -1.0])
        sun_dir /= np.linalg.norm(sun_dir)
        wb.add_light(name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, pos=(centre - sun_dir * extent).tolist(),
                     dir=sun_dir.tolist(), diffuse=[0.75, 0.73, 0.68], specular=[0.3, 0.3, 0.3],
                     ambient=[0.12, 0.12, 0.14], castshadow=False)

        # ATCo station: base, mast, SIM panel facing the scene centre (visual only)
        st = np.array(spec.station)
        face = centre[:2] - st[:2]
        heading = math.atan2(face[1], face[0]) if np.linalg.norm(face) > 1e-6 else 0.0
        vis = {"contype": 0, "conaffinity": 0, "group": 2}
        wb.add_geom(name="station/base", type=mujoco.mjtGeom.mjGEOM_BOX, size=[3.0, 3.0, 1.0],
                    pos=(st + [0, 0, 1.0]).tolist(), rgba=[0.45, 0.47, 0.5, 1.0], **vis)
        wb.add_geom(name="station/mast", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.6, 0.5 * _MAST_HEIGHT, 0.0],
                    pos=(st + [0, 0, 0.5 * _MAST_HEIGHT]).tolist(), material="mast", **vis)
        panel_pos = st + [0.0, 0.0, _MAST_HEIGHT - 2.0] + 0.9 * np.array([math.cos(heading), math.sin(heading), 0.0])
        # panel normal (its local z) faces the scene; local x horizontal, local y up
        wb.add_geom(name="station/sim_panel", type=mujoco.mjtGeom.mjGEOM_BOX, size=[3.0, 2.5, 0.15],
                    pos=panel_pos.tolist(), material="sim_panel",
                    xyaxes=[-math.sin(heading), math.cos(heading), 0.0, 0.0, 0.0, 1.0], **vis)
        wb.add_geom(name="station/beacon", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.8, 0, 0],
                    pos=(st + [0, 0, _MAST_HEIGHT + 0.8]).tolist(), rgba=[1.0, 0.15, 0.1, 1.0], **vis)

        # eVTOLs first: bodies 1..M, joints 0..M-1, actuators 0..M*R-1 (the index views rely on it)
        for i in range(spec.count):
            child = asset.copy()
            root = child.body(params.body)
            root.pos = [0.0, 0.0, 0.0]
            root.quat = [1.0, 0.0, 0.0, 0.0]
            for geom in child.geoms:                     # vehicles also accept contacts from the obstacles' bit
                if geom.contype or geom.conaffinity:
                    geom.conaffinity = geom.conaffinity | _OBSTACLE_BIT
            frame = wb.add_frame(pos=spec.positions[i].tolist(), quat=_yaw_quat(float(spec.yaws[i])))
            s.attach(child, frame=frame, prefix=vehicle_prefix(i))

        # obstacles: mocap bodies
        names = set()
        for k, ob in enumerate(spec.obstacles):
            name = ob.name or f"obstacle{k}"
            if name in names or name.startswith(("evtol",) + _RESERVED):
                raise ValueError(f"WorldSpec.obstacles[{k}].name {name!r} is taken or reserved (names must be unique "
                                 f"and must not start with 'evtol', 'ground', 'station' or 'corridor')")
            names.add(name)
            body = wb.add_body(name=name, mocap=True, pos=list(ob.position))
            body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[ob.radius, 0, 0],
                          rgba=list(_OBSTACLE_RGBA), contype=_OBSTACLE_BIT, conaffinity=0, group=0)

        # corridor tube: translucent capsules, no contacts
        if spec.tube_points is not None:
            tol = max(0.01 * spec.tube_radius, 0.25)
            pts = _simplify_polyline(np.asarray(spec.tube_points), tol)
            for k in range(pts.shape[0] - 1):
                if np.linalg.norm(pts[k + 1] - pts[k]) < 1e-9:
                    continue
                wb.add_geom(name=f"corridor/seg{k}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                            size=[spec.tube_radius, 0, 0], fromto=np.concatenate([pts[k], pts[k + 1]]).tolist(),
                            rgba=list(_TUBE_RGBA), contype=0, conaffinity=0, group=2, castshadow=False)

        for name, (pos, xax, yax) in _camera_frames(lo, hi).items():
            wb.add_camera(name=name, pos=pos.tolist(), xyaxes=np.concatenate([xax, yax]).tolist(), fovy=_FOVY)
        return s

    def _index(self, M: int, R: int) -> None:
        m, d = self.model, self.data
        prefixes = [vehicle_prefix(i) + self.vehicle.body.split("/", 1)[-1] for i in range(M)]
        body_ids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in prefixes])
        if not np.array_equal(body_ids, np.arange(1, M + 1)) or not np.all(m.jnt_qposadr[:M] == 7 * np.arange(M)):
            raise RuntimeError("internal: the eVTOL bodies are not the first M bodies with the first M joints")
        acts = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, vehicle_prefix(i) + a.split("/", 1)[-1])
                         for i in range(M) for a in self.vehicle.actuators])
        if not np.array_equal(acts, np.arange(M * R)):
            raise RuntimeError("internal: the rotor actuators are not the first M*R actuators")
        qpos7 = d.qpos[: 7 * M].reshape(M, 7)
        self._qvel6 = d.qvel[: 6 * M].reshape(M, 6)
        self._pos = qpos7[:, 0:3]
        self._quat = qpos7[:, 3:7]
        self._vel = self._qvel6[:, 0:3]
        self._angvel = self._qvel6[:, 3:6]
        self._xmat = d.xmat[1: M + 1].reshape(M, 3, 3)
        self._ctrl = d.ctrl[: M * R].reshape(M, R)
        self._act = np.zeros((M, R))
        if m.na:
            if not np.array_equal(m.actuator_actadr[: M * R], np.arange(M * R)):
                raise RuntimeError("internal: the rotor filter states are not the first M*R activations")
            self._act = d.act[: M * R].reshape(M, R)
        self._xfrc = d.xfrc_applied[1: M + 1, 0:3]
        self._xfrc_cols = (self._xfrc[:, 0], self._xfrc[:, 1], self._xfrc[:, 2])
        self.vehicle_body_ids = body_ids.copy()
        """(M,) body ids of the eVTOLs' root bodies in ``model``."""
        self._lo = np.broadcast_to(self.vehicle.thrust_min, (M, R))
        self._hi = np.broadcast_to(self.vehicle.thrust_max, (M, R))
        self._rel = np.zeros((M, 3))
        self._rel_x, self._rel_y, self._rel_z = self._rel[:, 0], self._rel[:, 1], self._rel[:, 2]
        self._sp = np.zeros(M)

        def ro(a: np.ndarray) -> np.ndarray:
            v = a.view()
            v.flags.writeable = False
            return v

        self.views = VehicleViews(ro(self._pos), ro(self._vel), ro(self._quat), ro(self._xmat), ro(self._angvel))

        # contact bookkeeping: geom -> vehicle index (-1: none) and label
        geom_vehicle = np.full(m.ngeom, -1, dtype=int)
        body_vehicle = np.full(m.nbody, -1, dtype=int)
        roots = m.body_rootid
        for i, b in enumerate(body_ids):
            body_vehicle[roots == b] = i
        geom_vehicle[:] = body_vehicle[m.geom_bodyid]
        names: list[str] = [f"evtol{i}" for i in range(M)]
        label_id = np.empty(m.ngeom, dtype=np.int64)      # geom -> index into names (what a vehicle touched)
        for g in range(m.ngeom):
            if geom_vehicle[g] >= 0:
                label_id[g] = geom_vehicle[g]
                continue
            b = m.geom_bodyid[g]
            name = m.body(b).name if b > 0 else (m.geom(g).name or f"geom{g}")
            if name not in names:
                names.append(name)
            label_id[g] = names.index(name)
        self._geom_vehicle = geom_vehicle
        self._geom_label_id = label_id
        self._labels = names

    def _init_obstacles(self) -> None:
        m = self.model
        obs = self.spec.obstacles
        O = len(obs)
        self._obs_geoms = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, ob.name or f"obstacle{k}")
                                    for k, ob in enumerate(obs)], dtype=int)
        bodies = m.geom_bodyid[self._obs_geoms] if O else np.zeros(0, dtype=int)
        self._obs_mocap = m.body_mocapid[bodies] if O else np.zeros(0, dtype=int)
        self._obs_radii = np.array([ob.radius for ob in obs], dtype=float)
        self._obs_appear = np.array([ob.appear_time for ob in obs], dtype=float)
        self._obs_rgba = m.geom_rgba[self._obs_geoms].copy() if O else np.zeros((0, 4))
        self._obs_contype = m.geom_contype[self._obs_geoms].copy() if O else np.zeros(0, dtype=int)
        self._obs_conaff = m.geom_conaffinity[self._obs_geoms].copy() if O else np.zeros(0, dtype=int)
        self._obs_active = np.ones(O, dtype=bool)
        self._obs_p0 = np.array([ob.position for ob in obs], dtype=float).reshape(O, 3)
        vel = np.array([ob.velocity for ob in obs], dtype=float).reshape(O, 3)
        self._lin = np.flatnonzero(np.any(vel != 0.0, axis=1))
        self._lin_v = vel[self._lin]
        self._lin_mocap = self._obs_mocap[self._lin]
        # waypoint paths, padded to a common vertex count for a vectorised lookup
        path_ids = [k for k, ob in enumerate(obs) if ob.path.shape[0] > 1 and ob.speed > 0.0]
        self._wp = np.array(path_ids, dtype=int)
        self._wp_mocap = self._obs_mocap[self._wp] if path_ids else np.zeros(0, dtype=int)
        if path_ids:
            K = max(obs[k].path.shape[0] for k in path_ids) + 1
            verts = np.zeros((len(path_ids), K, 3))
            cum = np.full((len(path_ids), K), np.inf)
            for row, k in enumerate(path_ids):
                loop = np.vstack([obs[k].path, obs[k].path[:1]])
                verts[row, : loop.shape[0]] = loop
                verts[row, loop.shape[0]:] = loop[-1]
                seg = np.linalg.norm(np.diff(loop, axis=0), axis=1)
                cum[row, : loop.shape[0]] = np.concatenate([[0.0], np.cumsum(seg)])
            self._wp_verts = verts
            self._wp_cum = cum
            self._wp_len = np.array([cum[r][np.isfinite(cum[r])][-1] for r in range(len(path_ids))])
            self._wp_speed = np.array([obs[k].speed for k in path_ids])
        self._moving = bool(self._lin.size or self._wp.size)
        self._pending = bool(np.any(self._obs_appear > 0.0))
        self._next_appear = float(self._obs_appear[self._obs_appear > 0.0].min()) if self._pending else math.inf

    # ---------------------------------------------------------------------------------------------- obstacles
    def _obstacle_positions_at(self, t: float) -> None:
        mocap = self.data.mocap_pos
        if self._lin.size:
            mocap[self._lin_mocap] = self._obs_p0[self._lin] + self._lin_v * t
        if self._wp.size:
            s = np.mod(self._wp_speed * t, self._wp_len)                       # arc length along each loop
            seg = np.clip((self._wp_cum <= s[:, None]).sum(axis=1) - 1, 0, self._wp_cum.shape[1] - 2)
            rows = np.arange(self._wp.size)
            a, b = self._wp_verts[rows, seg], self._wp_verts[rows, seg + 1]
            c0, c1 = self._wp_cum[rows, seg], self._wp_cum[rows, seg + 1]
            span = np.where(np.isfinite(c1) & (c1 > c0), c1 - c0, 1.0)
            frac = np.clip((s - c0) / span, 0.0, 1.0)
            mocap[self._wp_mocap] = a + frac[:, None] * (b - a)

    def _set_active(self, active: np.ndarray) -> None:
        m = self.model
        g = self._obs_geoms
        rgba = self._obs_rgba.copy()
        rgba[~active, 3] = 0.0
        m.geom_rgba[g] = rgba
        m.geom_contype[g] = np.where(active, self._obs_contype, 0)
        m.geom_conaffinity[g] = np.where(active, self._obs_conaff, 0)
        self._obs_active = active.copy()
        later = self._obs_appear[~active]
        self._next_appear = float(later.min()) if later.size else math.inf

    def _sync_obstacles(self) -> None:
        """Obstacle poses and presence for the current time (after build, reset, set_state)."""
        t = self.data.time
        self._t_last = t
        if self._moving:
            self._obstacle_positions_at(t)
        if self._obs_geoms.size:
            self._set_active(self._obs_appear <= t + _TIME_EPS)

    # ---------------------------------------------------------------------------------------------- contacts
    def _current_contacts(self) -> set[tuple[int, str]]:
        """(vehicle, other) pairs in contact now; a vehicle's own geoms and vehicle-free contacts are left out."""
        d = self.data
        n = d.ncon
        if n == 0:
            return set()
        geoms = d.contact.geom[:n]
        veh = self._geom_vehicle[geoms]                        # (n,2), -1: not a vehicle
        lab = self._geom_label_id[geoms]
        keep = (veh[:, 0] != veh[:, 1]) & (np.maximum(veh[:, 0], veh[:, 1]) >= 0)
        if not keep.any():
            return set()
        veh, lab = veh[keep], lab[keep]
        first = np.where(veh[:, 0] >= 0, 0, 1)                 # the side that is a vehicle ...
        both = (veh[:, 0] >= 0) & (veh[:, 1] >= 0)
        first = np.where(both, np.argmin(veh, axis=1), first)  # ... the lower-numbered one for vehicle pairs
        rows = np.arange(veh.shape[0])
        keys = np.unique(veh[rows, first] * len(self._labels) + lab[rows, 1 - first])
        L = len(self._labels)
        return {(int(k // L), self._labels[int(k % L)]) for k in keys}

    def _record_contacts(self) -> None:
        if self.data.ncon == 0:
            if self._touching:
                self._touching = set()
            return
        now = self._current_contacts()
        new = now - self._touching
        if new:
            t = float(self.data.time)
            self.events.extend(ContactEvent(t, v, other) for v, other in sorted(new))
        self._touching = now

    # ------------------------------------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        """Simulated time, s."""
        return float(self.data.time)

    @property
    def timestep(self) -> float:
        """Physics timestep, s."""
        return float(self.model.opt.timestep)

    @property
    def positions(self) -> np.ndarray:
        """(M,3) positions (body origin = CoM), world frame, m."""
        return self._pos.copy()

    @property
    def velocities(self) -> np.ndarray:
        """(M,3) velocities, world frame, m/s."""
        return self._vel.copy()

    @property
    def rotations(self) -> np.ndarray:
        """(M,3,3) body-to-world rotation matrices."""
        return self._xmat.copy()

    @property
    def quaternions(self) -> np.ndarray:
        """(M,4) attitude quaternions (w, x, y, z), body to world."""
        return self._quat.copy()

    @property
    def angular_velocities(self) -> np.ndarray:
        """(M,3) angular velocities in the body frame, rad/s."""
        return self._angvel.copy()

    @property
    def rotor_thrusts(self) -> np.ndarray:
        """(M,R) thrust each rotor produces now (the motor filter's state), N."""
        return self._act.copy() if self.model.na else self._ctrl.copy()

    @property
    def wind(self) -> np.ndarray:
        """(M,3) wind velocity at each eVTOL, m/s."""
        return self._wind.copy()

    @property
    def obstacle_positions(self) -> np.ndarray:
        """(O,3) obstacle centres now."""
        return self.data.mocap_pos[self._obs_mocap].copy()

    @property
    def obstacle_radii(self) -> np.ndarray:
        """(O,) obstacle radii, m."""
        return self._obs_radii.copy()

    @property
    def obstacle_active(self) -> np.ndarray:
        """(O,) whether each obstacle is present (drawn, collidable) now."""
        return self._obs_active.copy()

    @property
    def touching(self) -> list[tuple[int, str]]:
        """The (vehicle, other) pairs in contact now, sorted (each raised one ContactEvent when it began)."""
        return sorted(self._touching)

    @property
    def obstacle_names(self) -> tuple[str, ...]:
        """Obstacle names, as used in contact events."""
        return tuple(ob.name or f"obstacle{k}" for k, ob in enumerate(self.spec.obstacles))

    def set_rotor_thrusts(self, thrusts: np.ndarray) -> None:
        """Command rotor thrusts (M,R) in newtons; clipped to the rotor limits (the motors then lag behind)."""
        if np.shape(thrusts) != self._ctrl.shape:
            raise ValueError(f"thrusts must have shape {self._ctrl.shape} (eVTOLs, rotors), got {np.shape(thrusts)}")
        ctrl = self._ctrl
        np.maximum(thrusts, self._lo, out=ctrl)
        np.minimum(ctrl, self._hi, out=ctrl)
        total = ctrl.sum()
        if total != total:
            raise ValueError("thrusts contain NaN (the rotor commands were not applied)")

    def set_wind(self, wind: np.ndarray) -> None:
        """Set the wind velocity, (3,) for all eVTOLs or (M,3) each, m/s, world frame."""
        w = np.asarray(wind, dtype=float)
        if w.shape not in ((3,), (self.count, 3)) or not np.all(np.isfinite(w)):
            raise ValueError(f"wind must be finite with shape (3,) or ({self.count}, 3), got shape {w.shape}")
        self._wind[:] = w

    def _apply_drag(self) -> None:
        """Quadratic drag F = -1/2 rho C_d A |v - w| (v - w) at each CoM, via xfrc_applied (world frame)."""
        rel, sp = self._rel, self._sp
        np.subtract(self._vel, self._wind, rel)
        np.hypot(self._rel_x, self._rel_y, sp)
        np.hypot(sp, self._rel_z, sp)
        np.multiply(sp, self._drag_k, sp)
        fx, fy, fz = self._xfrc_cols
        np.multiply(self._rel_x, sp, fx)
        np.multiply(self._rel_y, sp, fy)
        np.multiply(self._rel_z, sp, fz)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps: wind drag, dynamics, obstacle motion and presence, contact events.

        Drag and obstacle poses are refreshed before every step for n = 1 and at least every 10 steps for larger n
        (the controls are held); contacts are checked after each such chunk.
        """
        m, d = self.model, self.data
        if d.time < self._t_last:                # someone wound the clock back (e.g. data.time set by a sync)
            self._sync_obstacles()
        if n == 1:                               # the hot path: one physics step per control update
            if self._drag_on:
                self._apply_drag()
            mujoco.mj_step2(m, d)
            if self._moving:
                self._obstacle_positions_at(d.time)
            if d.time + _TIME_EPS >= self._next_appear:
                self._set_active(self._obs_appear <= d.time + _TIME_EPS)
            mujoco.mj_step1(m, d)
            if d.ncon or self._touching:
                self._record_contacts()
            self._t_last = d.time
            return
        if not (isinstance(n, (int, np.integer)) and n >= 1):
            raise ValueError(f"n must be an integer >= 1 (physics steps), got {n!r}")
        dt = m.opt.timestep
        while n > 0:
            k = min(n, _HOLD_STEPS)
            if self._next_appear < math.inf:                 # end the chunk on the step an obstacle appears
                k = max(1, min(k, math.ceil((self._next_appear - d.time - _TIME_EPS) / dt)))
            n -= k
            if self._drag_on:
                self._apply_drag()
            mujoco.mj_step2(m, d)
            if k > 1:
                mujoco.mj_step(m, d, k - 1)
            if self._moving:
                self._obstacle_positions_at(d.time)
            if d.time + _TIME_EPS >= self._next_appear:
                self._set_active(self._obs_appear <= d.time + _TIME_EPS)
            mujoco.mj_step1(m, d)
            if d.ncon or self._touching:
                self._record_contacts()
        self._t_last = d.time

    def set_vehicle_states(self, positions: np.ndarray, velocities: np.ndarray, rotations: np.ndarray | None = None,
                           angular_velocities: np.ndarray | None = None) -> None:
        """Overwrite the vehicles' state (the twin's sync).

        ``rotations=None`` levels each vehicle (roll = pitch = 0) keeping its current heading;
        ``angular_velocities=None`` sets them to zero.  Motor states and commands are left as they are, the time
        is unchanged, and contacts present afterwards raise no events.
        """
        M = self.count
        pos = np.asarray(positions, dtype=float)
        vel = np.asarray(velocities, dtype=float)
        for name, arr in (("positions", pos), ("velocities", vel)):
            if arr.shape != (M, 3) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be a finite array of shape ({M}, 3), got shape {arr.shape}")
        if rotations is not None:
            rot = np.asarray(rotations, dtype=float)
            if rot.shape != (M, 3, 3) or not np.all(np.isfinite(rot)):
                raise ValueError(f"rotations must be a finite array of shape ({M}, 3, 3), got shape {rot.shape}")
            err = np.abs(np.einsum("nji,njk->nik", rot, rot) - np.eye(3)).max()
            if err > 1e-6 or np.any(np.linalg.det(rot) < 0.0):
                raise ValueError(f"rotations must be proper rotation matrices (R^T R = I, det +1), error {err:.2e}")
            quat = _quat_from_matrices(rot)
        else:
            q = self._quat
            yaw = np.arctan2(2.0 * (q[:, 0] * q[:, 3] + q[:, 1] * q[:, 2]), 1.0 - 2.0 * (q[:, 2] ** 2 + q[:, 3] ** 2))
            quat = np.zeros((M, 4))
            quat[:, 0] = np.cos(0.5 * yaw)
            quat[:, 3] = np.sin(0.5 * yaw)
        if angular_velocities is not None:
            w = np.asarray(angular_velocities, dtype=float)
            if w.shape != (M, 3) or not np.all(np.isfinite(w)):
                raise ValueError(f"angular_velocities must be a finite array of shape ({M}, 3), got shape {w.shape}")
        else:
            w = np.zeros((M, 3))
        self._pos[:] = pos
        self._vel[:] = vel
        self._quat[:] = quat
        self._angvel[:] = w
        mujoco.mj_forward(self.model, self.data)
        self._touching = self._current_contacts()

    def get_state(self) -> np.ndarray:
        """The full integration state (STATE_SPEC) as a flat array; set_state(get_state()) is exact."""
        state = np.empty(mujoco.mj_stateSize(self.model, STATE_SPEC))
        mujoco.mj_getState(self.model, self.data, state, STATE_SPEC)
        return state

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state from get_state (of this world or one built from the same spec)."""
        state = np.asarray(state, dtype=float)
        size = mujoco.mj_stateSize(self.model, STATE_SPEC)
        if state.shape != (size,) or not np.all(np.isfinite(state)):
            raise ValueError(f"state must be a finite array of shape ({size},) from World.get_state, got shape "
                             f"{state.shape}")
        mujoco.mj_setState(self.model, self.data, state, STATE_SPEC)
        if self._obs_geoms.size:
            self._set_active(self._obs_appear <= self.data.time + _TIME_EPS)
        self._t_last = self.data.time
        mujoco.mj_forward(self.model, self.data)
        self._touching = self._current_contacts()

    def reset(self) -> None:
        """Back to the initial state (time 0): events as after the build; the wind is left as set."""
        self.set_state(self._initial_state)
        self.events[:] = [ContactEvent(0.0, v, other) for v, other in sorted(self._touching) if other != "ground"]

    def copy(self, with_state: bool = False) -> World:
        """A second, independent world built from the same spec (clean: time 0), optionally with this state."""
        other = World(self.spec)
        if with_state:
            other.set_state(self.get_state())
            other.set_wind(self._wind)
        return other


def build(spec: WorldSpec) -> World:
    """Build the world described by ``spec`` (see :class:`World`)."""
    return World(spec)
