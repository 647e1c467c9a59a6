"""Rotor power and battery state, every physics step: momentum theory per rotor (compiled), energy per eVTOL.

`RotorPower` holds the constants of `aam_mujoco.physics.kernels.rotor_power` (from the airframe and the scenario's
``[energy]`` table) and evaluates it; `EnergyMeter` integrates the electrical power of every eVTOL over the physics
steps, keeps its peak and the reserve breaches (state of charge below ``reserve_fraction``). The model, its
constants and their sources: docs/energy.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aam_mujoco.physics.kernels import rotor_power
from aam_mujoco.physics.vehicle import AIR_DENSITY, AssetError, VehicleParams
from aam_mujoco.scenario.energy import EnergyConfig

__all__ = ["NEWTON_ITERATIONS", "ReserveBreach", "coaxial_pairs", "RotorPower", "EnergyMeter", "MeterRows"]

NEWTON_ITERATIONS = 6
"""Newton steps on Glauert's relation from a cold start (below the root; converged to ~1e-13 relative)."""


@dataclass(frozen=True)
class ReserveBreach:
    """eVTOL ``vehicle``'s state of charge fell below the reserve at ``time`` (s), to ``soc``."""

    time: float
    vehicle: int
    soc: float


def coaxial_pairs(params: VehicleParams, tol: float = 1e-6) -> np.ndarray:
    """(R,) bool: rotors that share their disc footprint (same hub in the disc plane, parallel axes) with another."""
    pos, axes = np.asarray(params.rotor_positions), np.asarray(params.rotor_axes)
    rel = pos[:, None, :] - pos[None, :, :]
    along = np.einsum("ijk,ik->ij", rel, axes)
    lateral = np.linalg.norm(rel - along[:, :, None] * axes[:, None, :], axis=2)
    parallel = np.abs(np.einsum("ik,jk->ij", axes, axes)) > 1.0 - tol
    stacked = (lateral <= tol * max(1.0, float(np.abs(pos).max()))) & parallel
    np.fill_diagonal(stacked, False)
    return stacked.any(axis=1)


class RotorPower:
    """The rotor power model of one airframe: its constants for `aam_mujoco.physics.kernels.rotor_power`."""

    def __init__(self, params: VehicleParams, config: EnergyConfig, timestep: float = 0.0) -> None:
        R = params.rotor_count
        if not (params.rotor_radius > 0.0 and params.rotor_tip_speed > 0.0):
            raise AssetError("eVTOL asset: the energy accounting needs the custom numerics rotor_radius and "
                             "rotor_tip_speed (> 0); add them or set [energy] enabled = false")
        self.config = config
        self.disc_area = float(np.pi * params.rotor_radius ** 2)                  # m^2, one rotor
        self.hover_thrust = params.weight / R                                      # N, one rotor
        tip = params.rotor_tip_speed
        self.hover_profile = (AIR_DENSITY * self.disc_area * tip ** 3 * params.rotor_solidity * config.blade_cd0
                              / 8.0)                                               # W, one rotor in hover
        self.coaxial = coaxial_pairs(params)
        self.kappa = np.where(self.coaxial, config.coax_factor, 1.0) * config.induced_factor
        th = self.hover_thrust
        self.reserve_j = (1.0 - config.reserve_fraction) * config.usable_j        # J drawn at the reserve
        self.params = np.zeros((R + 2, 4))                                         # the kernel's `pm`
        self.params[:R, :3], self.params[:R, 3] = params.rotor_axes, self.kappa
        self.params[R] = (1.0 / (2.0 * AIR_DENSITY * self.disc_area), self.hover_profile / th ** 1.5,
                          config.profile_k * self.hover_profile / (tip ** 2 * th ** 0.5), 1.0 / config.drive_efficiency)
        self.params[R + 1, :3] = (0.5 * AIR_DENSITY * params.drag_area, float(timestep), self.reserve_j)

    def evaluate(self, thrusts: np.ndarray, rotations: np.ndarray, velocities: np.ndarray, air: np.ndarray
                 ) -> np.ndarray:
        """(M,5) electrical power and its parts (induced, profile, T V_c, parasite) of one state, W (cold start)."""
        M, R = thrusts.shape
        st = np.zeros((M, 8 + R))
        rotor_power(thrusts, rotations, velocities, air, self.params, st, NEWTON_ITERATIONS)
        return st[:, :5]


class EnergyMeter:
    """Electrical power, energy, peak power and state of charge of M eVTOLs, advanced one physics step at a time
    (Glauert's relation warm-started from the last step's inflow: `WARM_ITERATIONS` Newton steps; from a cold
    start `NEWTON_ITERATIONS`)."""

    WARM_ITERATIONS = 2

    def __init__(self, params: VehicleParams, config: EnergyConfig, count: int, timestep: float) -> None:
        self.model = RotorPower(params, config, timestep)
        self.config = config
        self.count = M = int(count)
        self.dt = float(timestep)
        self.state = np.zeros((M, 8 + params.rotor_count))   # the kernel's `st`
        self.acc = self.state[:, :8]        # power, induced, profile, T V_c, parasite, energy, peak, time
        self.inflow = self.state[:, 8:]     # m/s, each rotor's induced velocity (0: cold)
        self.breaches: list[ReserveBreach] = []
        self._breached = np.zeros(M, dtype=bool)

    def step(self, thrusts: np.ndarray, rotations: np.ndarray, velocities: np.ndarray, air: np.ndarray,
             t_end: float) -> None:
        """The power of this step's state and thrusts, integrated over the step that ends at `t_end` (s)."""
        if rotor_power(thrusts, rotations, velocities, air, self.model.params, self.state, self.WARM_ITERATIONS):
            self.record_breaches(t_end)

    def record_breaches(self, t_end: float) -> None:
        """The eVTOLs whose energy passed the reserve for the first time, at `t_end` (s)."""
        for i in np.flatnonzero((self.acc[:, 5] > self.model.reserve_j) & ~self._breached):
            self._breached[i] = True
            self.breaches.append(ReserveBreach(float(t_end), int(i), float(self.soc[i])))

    @property
    def power(self) -> np.ndarray:
        """(M,) electrical power of the last step, W (a view)."""
        return self.acc[:, 0]

    @property
    def parts(self) -> np.ndarray:
        """(M,4) shaft power parts of the last step: induced, profile, T V_c, parasite D V, W (a view)."""
        return self.acc[:, 1:5]

    @property
    def energy(self) -> np.ndarray:
        """(M,) electrical energy drawn since the start, J (a view)."""
        return self.acc[:, 5]

    @property
    def peak(self) -> np.ndarray:
        """(M,) peak electrical power, W (a view)."""
        return self.acc[:, 6]

    @property
    def elapsed(self) -> float:
        """Time integrated, s."""
        return float(self.acc[0, 7])

    @property
    def soc(self) -> np.ndarray:
        """(M,) state of charge: 1 - energy / usable energy."""
        return 1.0 - self.energy / self.config.usable_j

    def snapshot(self) -> tuple[np.ndarray, list[ReserveBreach], np.ndarray]:
        """Copies of what stepping changes (for `restore`: a pickled or copied world)."""
        return self.state.copy(), list(self.breaches), self._breached.copy()

    def restore(self, snapshot: tuple[np.ndarray, list[ReserveBreach], np.ndarray]) -> None:
        """Back to a `snapshot`, in place (the rotor kernel holds these arrays)."""
        self.state[:], self.breaches[:], self._breached[:] = snapshot[0], snapshot[1], snapshot[2]

    def reset_rows(self, rows: np.ndarray) -> None:
        """eVTOLs `rows` back to a full battery and a cold inflow (a sub-env's new episode; its breaches stay in
        `breaches`, which `MeterRows` reads from the episode's start)."""
        self.state[rows] = 0.0
        self._breached[rows] = False

    def reset(self) -> None:
        """Back to a full battery, no energy drawn, no breaches."""
        self.state[:] = 0.0
        self.breaches.clear()
        self._breached[:] = False


class MeterRows:
    """The meter of a block of eVTOLs (`rows`, a slice) since world time `t0`, numbered from 0 within the block: what
    the metrics read of an `EnergyMeter` (energy, peak, elapsed, config, breaches), for one platoon of a batched
    world whose rows were reset at `t0` (`EnergyMeter.reset_rows`)."""

    def __init__(self, meter: EnergyMeter, rows: slice, t0: float) -> None:
        self.meter, self.rows, self.t0 = meter, rows, float(t0)
        self.config = meter.config

    @property
    def energy(self) -> np.ndarray:
        return self.meter.energy[self.rows]

    @property
    def peak(self) -> np.ndarray:
        return self.meter.peak[self.rows]

    @property
    def elapsed(self) -> float:
        return float(self.meter.acc[self.rows.start, 7])

    @property
    def breaches(self) -> list[ReserveBreach]:
        lo, hi = self.rows.start, self.rows.stop
        return [ReserveBreach(b.time - self.t0, b.vehicle - lo, b.soc) for b in self.meter.breaches
                if lo <= b.vehicle < hi and b.time >= self.t0]
