"""Rotor forces at a cost linear in the number of eVTOLs: each airframe's rotor wrench, the lag a compiled kernel.

Two rotor models (`WorldSpec.rotor_model`): `"wrench"` (default) removes the asset's rotor actuators; every physics
step `RotorBank` advances each rotor's first-order lag (`aam_mujoco.physics.kernels.rotor_lag`, one numba loop over
all M x R rotors), sums each airframe's rotors into one wrench and writes it into `qfrc_applied` at its free joint
(no Jacobian, so the cost grows with M, not M^2). `"actuators"` keeps the asset's 16 site actuators (the baseline).
`rotor_lag = "euler"` reproduces MuJoCo's filter (k = dt / tau), `"exact"` is the zero-order hold (1 - exp(-dt/tau)).
The lag state and the commands live in `mjData.userdata`, so MuJoCo's state functions save and restore them.

The models, the lag and the state layout in detail: docs/physics.md.
"""

from __future__ import annotations

import math
from functools import partial

import mujoco
import numpy as np

from aam_mujoco.physics.energy import EnergyMeter
from aam_mujoco.physics.kernels import rotor_lag, rotor_lag_power
from aam_mujoco.physics.scene import vehicle_prefix
from aam_mujoco.physics.vehicle import VehicleParams
from aam_mujoco.scenario import ROTOR_LAGS, ROTOR_MODELS

__all__ = ["ROTOR_MODELS", "ROTOR_LAGS", "lag_gain", "wrench_matrix", "strip_actuators", "check_actuator_layout",
           "RotorBank"]

def lag_gain(dt: float, tau: float, lag: str = "euler") -> float:
    """The step gain k of ``thrust += k (command - thrust)``: dt/tau (MuJoCo's filter) or 1 - exp(-dt/tau)."""
    if lag not in ROTOR_LAGS:
        raise ValueError(f"rotor_lag must be one of {', '.join(ROTOR_LAGS)}, got {lag!r}")
    if tau <= 0.0:
        return 1.0
    return dt / tau if lag == "euler" else -math.expm1(-dt / tau)


def wrench_matrix(params: VehicleParams) -> np.ndarray:
    """(R,6) body-frame wrench per newton of each rotor: force (3), torque about the airframe's origin (3)."""
    axes = np.asarray(params.rotor_axes)
    arms = np.asarray(params.rotor_positions) + np.asarray(params.com)     # about the origin (the free joint's)
    torque = np.cross(arms, axes) + np.asarray(params.yaw_coefficients)[:, None] * axes
    return np.ascontiguousarray(np.hstack([axes, torque]))


def strip_actuators(spec: mujoco.MjSpec) -> int:
    """Delete every actuator of a vehicle asset spec (the wrench model applies the rotors itself); returns how many."""
    acts = list(spec.actuators)
    for act in acts:
        spec.delete(act)
    return len(acts)


def check_actuator_layout(model: mujoco.MjModel, params: VehicleParams, count: int, rotors: int) -> None:
    """The actuator model's layout: rotor actuators first (M*R, vehicle by vehicle), their filter states first."""
    M, R = count, rotors
    acts = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, vehicle_prefix(i) + a.split("/", 1)[-1])
                     for i in range(M) for a in params.actuators])
    if not np.array_equal(acts, np.arange(M * R)):
        raise RuntimeError("internal: the rotor actuators are not the first M*R actuators")
    if model.na and not np.array_equal(model.actuator_actadr[: M * R], np.arange(M * R)):
        raise RuntimeError("internal: the rotor filter states are not the first M*R activations")


class RotorBank:
    """The M x R rotors of a world without rotor actuators: lag state, commands and the wrench they apply."""

    def __init__(self, data: mujoco.MjData, params: VehicleParams, count: int, timestep: float,
                 lag: str = "euler") -> None:
        M, R = int(count), params.rotor_count
        if data.userdata.shape[0] < 2 * M * R or data.qfrc_applied.shape[0] < 6 * M:
            raise RuntimeError("internal: the world has no room for the rotor state (nuserdata) or the airframes' "
                               "free joints are not its first 6 M dofs")
        self.count, self.rotor_count = M, R
        self.gain = lag_gain(float(timestep), params.motor_time_constant, lag)
        if not 0.0 < self.gain <= 1.0:
            raise ValueError(f"rotor lag: timestep {timestep} s is longer than the motor time constant "
                             f"{params.motor_time_constant} s (the Euler filter would be unstable); use "
                             f"rotor_lag = 'exact' or a shorter timestep")
        self.thrusts = data.userdata[: M * R].reshape(M, R)        # the motors' state (what they produce), N
        self.commands = data.userdata[M * R: 2 * M * R].reshape(M, R)
        self._qfrc = data.qfrc_applied[: 6 * M].reshape(M, 6)
        self._force = self._qfrc[:, 0:3, None]                      # (M,3,1) view: rotated in place
        self._xmat = data.xmat[1: M + 1].reshape(M, 3, 3)
        self._vel = data.qvel[: 6 * M].reshape(M, 6)[:, 0:3]
        self._W = wrench_matrix(params)
        self._meter: EnergyMeter | None = None
        self._power: partial | None = None

    def meter(self, meter: EnergyMeter | None, air: np.ndarray) -> None:
        """Integrate `meter` in the lag's kernel every step, with the air velocity `air` (M,3) (None: no meter)."""
        self._meter = meter
        self._power = None if meter is None else partial(
            rotor_lag_power, self.thrusts, self.commands, self.gain, self._xmat, self._vel, air, meter.model.params,
            meter.state, meter.WARM_ITERATIONS)   # bound once: one dispatch

    def apply(self, t_end: float = 0.0) -> None:
        """Advance every rotor's lag one step and write the airframes' wrenches into qfrc_applied; with a meter,
        the power of the lagged thrusts over the step that ends at `t_end` (s)."""
        a = self.thrusts
        if self._power is None:
            rotor_lag(a, self.commands, self.gain)
        elif self._power():
            self._meter.record_breaches(t_end)
        q = self._qfrc
        np.matmul(a, self._W, q)                                    # body-frame force | torque about the origin
        np.matmul(self._xmat, self._force, self._force)             # force to the world frame

    def wrench(self) -> np.ndarray:
        """(M,6) what the last ``apply`` wrote: world-frame force, body-frame torque about the origin."""
        return self._qfrc.copy()
