"""The running world: M eVTOLs, obstacles and corridor (composed by `aam_mujoco.physics.scene`) as MjModel + MjData.

World indexes the vehicles' state in MjData (vectorised views), moves the obstacles in time, applies the wind drag
(of the turbulent air with `physics.atmosphere`) and meters the rotors' energy (`physics.energy`), steps the
physics (`mj_step2`, the obstacles, `mj_step1`: rotations, contacts and camera poses belong to the current state),
records contact events (`ContactEvent(time, vehicle, other)`) and saves and restores state.

Obstacle presence, the stepping order and the contact events in detail: docs/physics.md; energy: docs/energy.md.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import mujoco
import numpy as np

from aam_mujoco.guidance.motion import ObstacleMotion
from aam_mujoco.physics import copies, platoons
from aam_mujoco.physics.atmosphere import Dryden
from aam_mujoco.physics.broadphase import ContactGate
from aam_mujoco.physics.contacts import ContactEvent, ContactIndex, closing_speed
from aam_mujoco.physics.energy import EnergyMeter
from aam_mujoco.physics.kernels import clip_commands, drag_forces
from aam_mujoco.physics.rotors import RotorBank, check_actuator_layout, strip_actuators
from aam_mujoco.physics.scene import ObstacleSpec, WorldSpec, check_spacing, compose, obstacle_name, vehicle_prefix
from aam_mujoco.physics.vehicle import (
    AIR_DENSITY,
    AssetError,
    VehicleParams,
    checked_vehicle_states,
    load_vehicle_spec,
    read_vehicle,
)
from aam_mujoco.util import paths

__all__ = ["ObstacleSpec", "WorldSpec", "ContactEvent", "VehicleViews", "VehicleState", "World", "build",
           "vehicle_prefix", "STATE_SPEC"]

STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
"""What get_state/set_state hold: time, qpos, qvel, act, ctrl, applied forces, mocap poses, solver warm start."""

_HOLD_STEPS = 10          # step(n): drag and obstacle poses are refreshed at least every this many physics steps
_TIME_EPS = 1e-9          # s: summed timesteps drift by ~1e-13; an obstacle due at t appears at the step reaching t


class VehicleViews(NamedTuple):
    """Live, read-only views of the vehicles' state in MjData (no copy; they change as the world steps)."""

    positions: np.ndarray            # (M,3) world
    velocities: np.ndarray           # (M,3) world
    quaternions: np.ndarray          # (M,4) w, x, y, z
    rotations: np.ndarray            # (M,3,3) body -> world
    angular_velocities: np.ndarray   # (M,3) body frame


@dataclass(frozen=True, eq=False)
class VehicleState:
    """The vehicles' integration state: time, dofs, motor states and commands, solver warm start.

    The rotor model decides where the motors live: ``act``/``ctrl`` (the MJCF's filter actuators) or ``rotors``
    (``mjData.userdata`` of the wrench model: rotor thrusts then commands, see `aam_mujoco.physics.rotors`).
    """

    time: float
    qpos: np.ndarray
    qvel: np.ndarray
    act: np.ndarray
    ctrl: np.ndarray
    warmstart: np.ndarray
    rotors: np.ndarray = field(default_factory=lambda: np.zeros(0))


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
        for block in spec.positions.reshape(spec.platoons, -1, 3):        # platoons of a batched world may overlap
            check_spacing(block, standalone.bounding_radius)
        wrench = spec.rotor_model == "wrench"
        if wrench:
            strip_actuators(asset)
        self.mjspec = compose(spec, asset, standalone)
        if wrench:
            self.mjspec.nuserdata = 2 * spec.count * standalone.rotor_count
        try:
            self.model = self.mjspec.compile()
        except Exception as exc:
            raise AssetError(f"eVTOL asset {asset_path}: the world does not compile: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        self.count = M = spec.count
        p0 = vehicle_prefix(0)
        self.vehicle: VehicleParams = dataclasses.replace(
            standalone, body=p0 + standalone.body, actuators=tuple(p0 + a for a in standalone.actuators)
        ) if wrench else read_vehicle(self.model, p0, source=str(asset_path))
        self.rotor_count = R = self.vehicle.rotor_count
        self._index(M, R)
        self._init_obstacles()
        self._gate = ContactGate.for_world(self.model, self.vehicle, spec.obstacles, self._obs_radii, self._obs_mocap)
        self.events: list[ContactEvent] = []
        self._touching: set[tuple[int, str]] = set()
        self._wind = np.zeros((M, 3))
        self._wind[:] = spec.wind
        self._air = self._wind                  # the air's velocity at each eVTOL: wind (+ turbulence), m/s
        self.turbulence: Dryden | None = None
        """The Dryden turbulence applied every physics step (None: the air moves with the wind; `set_turbulence`)."""
        self._turbulent: Callable[[], None] | None = None     # its step, bound to this world's arrays
        self._drag_k = -0.5 * AIR_DENSITY * self.vehicle.drag_area
        self._drag_on = self.vehicle.drag_area > 0.0
        self.energy = None if spec.energy is None else EnergyMeter(self.vehicle, spec.energy, M, spec.timestep)
        """Rotor power, energy and state of charge per eVTOL (`aam_mujoco.physics.energy`; None: accounting off)."""
        self._meter_apart = self.energy is not None and self._rotors is None   # else the rotor kernel meters
        self.set_turbulence(None)

        if spec.platoons > 1:
            platoons.set_collision_groups(self, np.repeat(np.arange(spec.platoons) % platoons.GROUP_BITS,
                                                          M // spec.platoons), spec.platoons)

        d = self.data
        self._qvel6[:, 0:3] = spec.velocities
        hover = np.asarray(self.vehicle.allocation_pinv) @ np.array([self.vehicle.weight, 0.0, 0.0, 0.0])
        hover = np.clip(hover, self.vehicle.thrust_min, self.vehicle.thrust_max)
        self._hover = hover
        self._ctrl[:] = hover
        if self._lagged:
            self._act[:] = hover
        self._sync_obstacles()
        mujoco.mj_forward(self.model, d)
        # contacts at t = 0: standing on the ground is how a flight may start; anything else is a collision
        self._touching = self._current_contacts()
        self.events.extend(ContactEvent(0.0, v, other) for v, other in sorted(self._touching) if other != "ground")
        self._initial_state = self.get_state()

    # ------------------------------------------------------------------------------------------------- pickling
    __getstate__, __setstate__ = copies.world_state, copies.restore_world    # pickle, deepcopy: bit for bit

    # ------------------------------------------------------------------------------------------------- indexing
    def _index(self, M: int, R: int) -> None:
        m, d = self.model, self.data
        prefixes = [vehicle_prefix(i) + self.vehicle.body.split("/", 1)[-1] for i in range(M)]
        body_ids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in prefixes])
        if not np.array_equal(body_ids, np.arange(1, M + 1)) or not np.all(m.jnt_qposadr[:M] == 7 * np.arange(M)):
            raise RuntimeError("internal: the eVTOL bodies are not the first M bodies with the first M joints")
        self._rotors: RotorBank | None = None
        if self.spec.rotor_model == "wrench":
            self._rotors = RotorBank(d, self.vehicle, M, self.spec.timestep, self.spec.rotor_lag)
        else:
            check_actuator_layout(m, self.vehicle, M, R)
        qpos7 = d.qpos[: 7 * M].reshape(M, 7)
        self._qvel6 = d.qvel[: 6 * M].reshape(M, 6)
        self._pos = qpos7[:, 0:3]
        self._quat = qpos7[:, 3:7]
        self._vel = self._qvel6[:, 0:3]
        self._angvel = self._qvel6[:, 3:6]
        self._xmat = d.xmat[1: M + 1].reshape(M, 3, 3)
        if self._rotors is not None:
            self._ctrl, self._act = self._rotors.commands, self._rotors.thrusts
        else:
            self._ctrl = d.ctrl[: M * R].reshape(M, R)
            self._act = d.act[: M * R].reshape(M, R) if m.na else np.zeros((M, R))
        self._lagged = bool(m.na) or self._rotors is not None
        self._xfrc = d.xfrc_applied[1: M + 1, 0:3]
        self.vehicle_body_ids = body_ids.copy()
        """(M,) body ids of the eVTOLs' root bodies in ``model``."""
        self._lo = np.ascontiguousarray(np.broadcast_to(self.vehicle.thrust_min, (M, R)))   # contiguous: a
        self._hi = np.ascontiguousarray(np.broadcast_to(self.vehicle.thrust_max, (M, R)))   # 0-stride one costs 2x

        def ro(a: np.ndarray) -> np.ndarray:
            v = a.view()
            v.flags.writeable = False
            return v

        self.views = VehicleViews(ro(self._pos), ro(self._vel), ro(self._quat), ro(self._xmat), ro(self._angvel))
        self._index_contacts(body_ids)

    def _index_contacts(self, body_ids: np.ndarray) -> None:
        """Contact bookkeeping: geom -> vehicle index and label (`physics.contacts.ContactIndex`)."""
        self._contacts = ContactIndex(self.model, body_ids)
        self._geom_vehicle = self._contacts.geom_vehicle

    def _init_obstacles(self) -> None:
        m = self.model
        obs = self.spec.obstacles
        O = len(obs)
        self._obs_geoms = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, obstacle_name(k, ob))
                                    for k, ob in enumerate(obs)], dtype=int)
        bodies = m.geom_bodyid[self._obs_geoms] if O else np.zeros(0, dtype=int)
        self._obs_mocap = m.body_mocapid[bodies] if O else np.zeros(0, dtype=int)
        self._obs_radii = np.array([ob.radius for ob in obs], dtype=float)
        self._obs_appear = np.array([ob.appear_time for ob in obs], dtype=float)
        self._obs_rgba = m.geom_rgba[self._obs_geoms].copy() if O else np.zeros((0, 4))
        self._obs_contype = m.geom_contype[self._obs_geoms].copy() if O else np.zeros(0, dtype=int)
        self._obs_conaff = m.geom_conaffinity[self._obs_geoms].copy() if O else np.zeros(0, dtype=int)
        self._obs_active = np.ones(O, dtype=bool)
        self._motion = ObstacleMotion(obs)
        self._moving = self._motion.moving
        self._pending = bool(np.any(self._obs_appear > 0.0))
        self._next_appear = float(self._obs_appear[self._obs_appear > 0.0].min()) if self._pending else math.inf

    # ---------------------------------------------------------------------------------------------- obstacles
    def _obstacle_positions_at(self, t: float) -> None:
        self._motion.write_positions(t, self.data.mocap_pos, self._obs_mocap)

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
        """Obstacle poses and presence for the current time (after build, a clock set or wound back, a restore)."""
        self._gate.invalidate()
        t = self.data.time
        self._t_last = t
        if self._moving:
            self._obstacle_positions_at(t)
        if self._obs_geoms.size:
            self._set_active(self._obs_appear <= t + _TIME_EPS)

    # ---------------------------------------------------------------------------------------------- contacts
    def _current_contacts(self) -> set[tuple[int, str]]:
        """(vehicle, other) pairs in contact now; a vehicle's own geoms and vehicle-free contacts are left out."""
        return self._contacts.current(self.data)

    def _record_contacts(self) -> None:
        if self.data.ncon == 0:
            if self._touching:
                self._touching = set()
            return
        now = self._current_contacts()
        new = now - self._touching
        if new:
            t = float(self.data.time)
            self.events.extend(ContactEvent(t, v, other, self._closing_speed(v, other)) for v, other in sorted(new))
        self._touching = now

    def _closing_speed(self, vehicle: int, other: str) -> float:
        """Speed of approach (m/s, > 0 closing) of `vehicle` towards `other` along the line of centres."""
        return closing_speed(self.positions, self.velocities, self.obstacle_names, self.obstacle_positions,
                             self.obstacle_velocities, vehicle, other)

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
        return self._act.copy() if self._lagged else self._ctrl.copy()

    @property
    def rotor_commands(self) -> np.ndarray:
        """(M,R) thrusts commanded (clipped to the limits), N."""
        return self._ctrl.copy()

    @property
    def wind(self) -> np.ndarray:
        """(M,3) wind velocity at each eVTOL, m/s."""
        return self._wind.copy()

    @property
    def obstacle_positions(self) -> np.ndarray:
        """(O,3) obstacle centres now."""
        return self.data.mocap_pos[self._obs_mocap].copy()

    @property
    def obstacle_velocities(self) -> np.ndarray:
        """(O,3) obstacle velocities now, m/s (constant-velocity and waypoint movers; 0 for static ones)."""
        return self._motion.velocities(self.time)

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
        return tuple(obstacle_name(k, ob) for k, ob in enumerate(self.spec.obstacles))

    def set_rotor_thrusts(self, thrusts: np.ndarray) -> None:
        """Command rotor thrusts (M,R) in newtons; clipped to the rotor limits (the motors then lag behind)."""
        ctrl = self._ctrl
        if getattr(thrusts, "shape", None) != ctrl.shape and np.shape(thrusts) != ctrl.shape:
            raise ValueError(f"thrusts must have shape {ctrl.shape} (eVTOLs, rotors), got {np.shape(thrusts)}")
        if not isinstance(thrusts, np.ndarray):
            thrusts = np.asarray(thrusts, dtype=float)
        if clip_commands(thrusts, self._lo, self._hi, ctrl):
            raise ValueError("thrusts contain NaN (the rotor commands were not applied: the previous ones stay)")

    def set_wind(self, wind: np.ndarray) -> None:
        """Set the wind velocity, (3,) for all eVTOLs or (M,3) each, m/s, world frame."""
        w = np.asarray(wind, dtype=float)
        if w.shape not in ((3,), (self.count, 3)) or not np.all(np.isfinite(w)):
            raise ValueError(f"wind must be finite with shape (3,) or ({self.count}, 3), got shape {w.shape}")
        self._wind[:] = w
        self._air[:] = w

    @property
    def air_velocity(self) -> np.ndarray:
        """(M,3) the air's velocity at each eVTOL (wind plus turbulence) of the last physics step, m/s."""
        return self._air.copy()

    def set_turbulence(self, turbulence: Dryden | None) -> None:
        """Apply `turbulence` (one filter set per eVTOL) every physics step from now on, or none (None)."""
        if turbulence is not None and turbulence.count != self.count:
            raise ValueError(f"turbulence is for {turbulence.count} eVTOLs, this world has {self.count}")
        self.turbulence, self._air = turbulence, self._wind if turbulence is None else self._wind.copy()
        self._turbulent = None if turbulence is None else turbulence.bind(
            self._pos, self._vel, self._wind, self._air, self._drag_k if self._drag_on else 0.0, self._xfrc)
        if self._rotors is not None:
            self._rotors.meter(self.energy, self._air)

    def _apply_drag(self) -> None:
        """Quadratic drag F = -1/2 rho C_d A |v - w| (v - w) at each CoM, via xfrc_applied (world frame)."""
        drag_forces(self._vel, self._air, self._drag_k, self._xfrc)


    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps: wind drag, dynamics, obstacle motion and presence, contact events.

        Drag and obstacle poses are refreshed before every step for n = 1 and at least every 10 steps for larger n
        (the controls are held); contacts are checked after each such chunk.
        """
        m, d = self.model, self.data
        t = d.time
        if t < self._t_last:                     # someone wound the clock back (e.g. data.time set by a sync)
            self._sync_obstacles()
        if t > self._gate.until:
            self._gate.update(t, m.opt.timestep, self._pos, self._vel, d.mocap_pos)
        if n == 1:                               # the hot path: one physics step per control update
            if self._turbulent is not None:
                self._turbulent()
            elif self._drag_on:
                self._apply_drag()
            if self._rotors is not None:
                self._rotors.apply(t + m.opt.timestep)
            if self._meter_apart:
                self.energy.step(self._act, self._xmat, self._vel, self._air, t + m.opt.timestep)
            mujoco.mj_step2(m, d)
            t = d.time
            if self._moving:
                self._obstacle_positions_at(t)
            if t + _TIME_EPS >= self._next_appear:
                self._set_active(self._obs_appear <= t + _TIME_EPS)
            mujoco.mj_step1(m, d)
            if d.ncon or self._touching:
                self._record_contacts()
            self._t_last = t
            return
        if not (isinstance(n, (int, np.integer)) and n >= 1):
            raise ValueError(f"n must be an integer >= 1 (physics steps), got {n!r}")
        dt = m.opt.timestep
        while n > 0:
            k = min(n, _HOLD_STEPS)
            if self._next_appear < math.inf:                 # end the chunk on the step an obstacle appears
                k = max(1, min(k, math.ceil((self._next_appear - d.time - _TIME_EPS) / dt)))
            n -= k
            if d.time > self._gate.until:
                self._gate.update(d.time, dt, self._pos, self._vel, d.mocap_pos)
            self._gate.cover(d.time, dt, k)
            if self._drag_on and self._turbulent is None:
                self._apply_drag()
            self._held_steps(k)
            if self._moving:
                self._obstacle_positions_at(d.time)
            if d.time + _TIME_EPS >= self._next_appear:
                self._set_active(self._obs_appear <= d.time + _TIME_EPS)
            mujoco.mj_step1(m, d)
            if d.ncon or self._touching:
                self._record_contacts()
        self._t_last = d.time

    def _held_steps(self, k: int) -> None:
        """k physics steps with the drag held (not under turbulence), ending after mj_step2 (rotors: every step)."""
        m, d, rotors, turb = self.model, self.data, self._rotors, self._turbulent
        meter = self.energy if self._meter_apart else None
        if rotors is None and meter is None and turb is None:
            mujoco.mj_step2(m, d)
            if k > 1:
                mujoco.mj_step(m, d, k - 1)
            return
        for j in range(k):
            if j:
                mujoco.mj_step1(m, d)
            if turb is not None:
                turb()                           # the turbulence and the drag of its air
            if rotors is not None:
                rotors.apply(d.time + m.opt.timestep)
            if meter is not None:
                meter.step(self._act, self._xmat, self._vel, self._air, d.time + m.opt.timestep)
            mujoco.mj_step2(m, d)

    def set_vehicle_states(self, positions: np.ndarray, velocities: np.ndarray, rotations: np.ndarray | None = None,
                           angular_velocities: np.ndarray | None = None) -> None:
        """Overwrite the vehicles' state (the twin's sync).

        ``rotations=None`` levels each vehicle (roll = pitch = 0) keeping its current heading;
        ``angular_velocities=None`` sets them to zero.  Motor states and commands are left as they are, the time
        is unchanged, and contacts present afterwards raise no events.
        """
        self._gate.invalidate()
        pos, vel, quat, w = checked_vehicle_states(self.count, self._quat, positions, velocities, rotations,
                                                   angular_velocities)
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
        self._gate.invalidate()
        mujoco.mj_setState(self.model, self.data, state, STATE_SPEC)
        if self._obs_geoms.size:
            self._set_active(self._obs_appear <= self.data.time + _TIME_EPS)
        self._t_last = self.data.time
        mujoco.mj_forward(self.model, self.data)
        self._touching = self._current_contacts()

    def vehicle_state(self) -> VehicleState:
        """Copies of the time, qpos, qvel, motor states and commands (act, ctrl, rotors) and solver warm start."""
        d = self.data
        return VehicleState(float(d.time), d.qpos.copy(), d.qvel.copy(), d.act.copy(), d.ctrl.copy(),
                            d.qacc_warmstart.copy(), d.userdata.copy())

    def restore_vehicle_state(self, state: VehicleState) -> None:
        """Put the vehicles in ``state``, from this world or one whose spec differs only in its obstacles.

        The obstacles are posed and activated for ``state.time``; contacts present afterwards raise no events.
        """
        d = self.data
        targets = (("qpos", d.qpos), ("qvel", d.qvel), ("act", d.act), ("ctrl", d.ctrl),
                   ("warmstart", d.qacc_warmstart), ("rotors", d.userdata))
        for name, target in targets:
            value = np.asarray(getattr(state, name), dtype=float)
            if value.shape != target.shape or not np.all(np.isfinite(value)):
                raise ValueError(f"state.{name} must be a finite array of shape {target.shape} (this world's "
                                 f"vehicles), got shape {value.shape}")
        if not math.isfinite(state.time):
            raise ValueError(f"state.time must be finite, got {state.time!r}")
        d.time = state.time
        d.qpos[:] = state.qpos
        d.qvel[:] = state.qvel
        d.act[:] = state.act
        d.ctrl[:] = state.ctrl
        d.qacc_warmstart[:] = state.warmstart
        d.userdata[:] = state.rotors
        self._sync_obstacles()
        mujoco.mj_forward(self.model, d)
        self._touching = self._current_contacts()

    def set_time(self, t: float) -> None:
        """Set the simulated time to ``t`` s and pose and activate the obstacles for it; the vehicles are untouched.

        Like the controls, the new obstacle poses reach the contacts and body poses at the next ``step``.
        """
        if not (isinstance(t, (int, float, np.integer, np.floating)) and math.isfinite(t)):
            raise ValueError(f"t must be a finite time in s, got {t!r}")
        self.data.time = t
        self._sync_obstacles()

    def reset(self) -> None:
        """Back to the initial state (time 0): events as after the build; the wind is left as set."""
        self.set_state(self._initial_state)
        if self.energy is not None:
            self.energy.reset()
        self.events[:] = [ContactEvent(0.0, v, other) for v, other in sorted(self._touching) if other != "ground"]

    def copy(self, with_state: bool = False) -> World:
        """A second, independent world built from the same spec (clean: time 0), optionally with this state."""
        other = World(self.spec)
        if with_state:
            other.set_state(self.get_state())
            other.set_wind(self._wind)
        return other


def build(spec: WorldSpec) -> World:
    """Build the world described by ``spec`` (see `World`)."""
    return World(spec)
