"""Rotor power and battery state, every physics step: momentum theory per rotor (compiled), energy per eVTOL.

`RotorPower` holds the constants of `aam_mujoco.physics.kernels.rotor_power` (from the airframe and the scenario's
``[energy]`` table) and evaluates it; `EnergyMeter` integrates the electrical power of every eVTOL over the physics
steps, keeps its peak and the reserve breaches (state of charge below ``reserve_fraction``). The model, its
constants and their sources: docs/energy.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aam_mujoco.physics.kernels import integrate_energy, rotor_power
from aam_mujoco.physics.vehicle import AIR_DENSITY, AssetError, VehicleParams
from aam_mujoco.scenario.energy import EnergyConfig

__all__ = ["NEWTON_ITERATIONS", "ReserveBreach", "coaxial_pairs", "RotorPower", "EnergyMeter"]

NEWTON_ITERATIONS = 4
"""Newton steps on Glauert's relation (from below the root; converged to ~1e-12 relative in forward flight)."""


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
    """The rotor power model of one airframe: `evaluate` gives electrical power (M,) and its parts (M,4), W."""

    def __init__(self, params: VehicleParams, config: EnergyConfig) -> None:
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
        self.axes = np.ascontiguousarray(params.rotor_axes, dtype=float)
        th = self.hover_thrust
        self.constants = np.array([1.0 / (2.0 * AIR_DENSITY * self.disc_area), self.hover_profile / th ** 1.5,
                                   config.profile_k * self.hover_profile / (tip ** 2 * th ** 0.5),
                                   1.0 / config.drive_efficiency, 0.5 * AIR_DENSITY * params.drag_area])

    def evaluate(self, thrusts: np.ndarray, rotations: np.ndarray, velocities: np.ndarray, air: np.ndarray,
                 power: np.ndarray, parts: np.ndarray) -> None:
        """Writes electrical power (M,) and the parts (M,4: induced, profile, T V_c, parasite) of the state, W."""
        rotor_power(thrusts, rotations, velocities, air, self.axes, self.kappa, self.constants, NEWTON_ITERATIONS,
                    power, parts)


class EnergyMeter:
    """Electrical power, energy, peak power and state of charge of M eVTOLs, advanced one physics step at a time."""

    def __init__(self, params: VehicleParams, config: EnergyConfig, count: int, timestep: float) -> None:
        self.model = RotorPower(params, config)
        self.config = config
        self.count = M = int(count)
        self.dt = float(timestep)
        self.power = np.zeros(M)            # W, electrical, of the last step
        self.parts = np.zeros((M, 4))       # W: induced, profile, T V_c, parasite (shaft side)
        self.energy = np.zeros(M)           # J drawn since the start
        self.peak = np.zeros(M)             # W
        self.breaches: list[ReserveBreach] = []
        self.elapsed = 0.0                  # s integrated
        self._limit = (1.0 - config.reserve_fraction) * config.usable_j
        self._breached = np.zeros(M, dtype=bool)

    def step(self, thrusts: np.ndarray, rotations: np.ndarray, velocities: np.ndarray, air: np.ndarray,
             t_end: float) -> None:
        """The power of this step's state and thrusts, integrated over the step that ends at `t_end` (s)."""
        self.model.evaluate(thrusts, rotations, velocities, air, self.power, self.parts)
        self.elapsed += self.dt
        if integrate_energy(self.power, self.dt, self._limit, self.energy, self.peak):
            for i in np.flatnonzero((self.energy > self._limit) & ~self._breached):
                self._breached[i] = True
                self.breaches.append(ReserveBreach(float(t_end), int(i), float(self.soc[i])))

    @property
    def soc(self) -> np.ndarray:
        """(M,) state of charge: 1 - energy / usable energy."""
        return 1.0 - self.energy / self.config.usable_j

    def reset(self) -> None:
        """Back to a full battery, no energy drawn, no breaches."""
        self.power[:] = 0.0
        self.parts[:] = 0.0
        self.energy[:] = 0.0
        self.peak[:] = 0.0
        self.breaches.clear()
        self.elapsed = 0.0
        self._breached[:] = False
