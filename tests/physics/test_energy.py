"""Rotor power and battery state (aam_mujoco.physics.energy) against momentum theory's closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from aam_mujoco.analysis.energy import trapezoid_energy
from aam_mujoco.physics.energy import NEWTON_ITERATIONS, EnergyMeter, RotorPower, coaxial_pairs
from aam_mujoco.physics.kernels import drag_forces, rotor_power
from aam_mujoco.physics.vehicle import AIR_DENSITY, load_vehicle
from aam_mujoco.physics.world import WorldSpec, build
from aam_mujoco.scenario import EnergyConfig

RHO = AIR_DENSITY


@pytest.fixture(scope="module")
def params():
    return load_vehicle()[1]


def _pitch(theta: float) -> np.ndarray:
    """Body -> world rotation of a nose-down pitch by theta (the thrust axis tilted towards +x)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _level_flight(params, model: RotorPower, speed: float) -> tuple[float, np.ndarray, float]:
    """(electrical power, parts, drag power D V) of trimmed level flight at `speed` along +x in still air."""
    W, R = params.weight, params.rotor_count
    drag = 0.5 * RHO * params.drag_area * speed ** 2
    theta = math.atan2(drag, W)
    thrusts = np.full((1, R), math.hypot(W, drag) / R)
    out = model.evaluate(thrusts, _pitch(theta)[None], np.array([[speed, 0.0, 0.0]]), np.zeros((1, 3)))
    return float(out[0, 0]), out[0, 1:], drag * speed


def test_the_shipped_airframe_has_eight_coaxial_pairs(params) -> None:
    assert coaxial_pairs(params).all() and params.rotor_count == 16


def test_hover_power_is_the_closed_form(params) -> None:
    """P = sum_r kappa_coax kappa_i T_r^1.5 / sqrt(2 rho A) + P_profile, over the drive efficiency, in a World."""
    cfg = EnergyConfig()
    world = build(WorldSpec(positions=[[0.0, 0.0, 200.0]], energy=cfg))
    R, T = params.rotor_count, params.weight / params.rotor_count
    for _ in range(100):
        world.set_rotor_thrusts(np.full((1, R), T))
        world.step()
    area = math.pi * params.rotor_radius ** 2
    induced = R * cfg.coax_factor * cfg.induced_factor * T ** 1.5 / math.sqrt(2.0 * RHO * area)
    profile = R * RHO * area * params.rotor_tip_speed ** 3 * params.rotor_solidity * cfg.blade_cd0 / 8.0
    meter = world.energy
    assert meter.parts[0, 0] == pytest.approx(induced, rel=1e-9)
    assert meter.parts[0, 1] == pytest.approx(profile, rel=1e-9)
    assert meter.power[0] == pytest.approx((induced + profile) / cfg.drive_efficiency, rel=1e-6)
    # the 8 x pi 1.2^2 = 36.2 m^2 footprint: ideal induced power of 900 kg, 88 kW (docs/energy.md)
    assert params.weight ** 1.5 / math.sqrt(2 * RHO * 8 * area) == pytest.approx(88.1e3, rel=2e-3)


def test_glauert_newton_converges_to_the_root(params) -> None:
    """The kernel's induced velocity solves v = v_h^2 / sqrt(V_t^2 + (V_c + v)^2) (brentq to 1e-14)."""
    rng = np.random.default_rng(3)
    R = params.rotor_count
    model = RotorPower(params, EnergyConfig(induced_factor=1.0, coax_factor=1.0, blade_cd0=0.0))
    for _ in range(40):
        T = rng.uniform(50.0, 1100.0)
        v = rng.uniform(-40.0, 40.0, 3)
        parts = model.evaluate(np.full((1, R), T), np.eye(3)[None], v[None], np.zeros((1, 3)))[:, 1:]
        vc, vt2 = v[2], v[0] ** 2 + v[1] ** 2
        vh2 = T / (2 * RHO * math.pi * params.rotor_radius ** 2)
        vci = max(vc, 0.0)
        w = brentq(lambda x, vci=vci, vt2=vt2, vh2=vh2: x * math.sqrt(vt2 + (vci + x) ** 2) - vh2, 0.0, 100.0,
                   xtol=1e-14)
        assert parts[0, 0] == pytest.approx(R * T * w, rel=1e-10)
        assert parts[0, 2] == pytest.approx(R * T * vc, rel=1e-12, abs=1e-9)
    assert NEWTON_ITERATIONS <= 6


def test_forward_flight_power_is_bucket_shaped(params) -> None:
    """Falls from hover to a minimum near the speed of minimum power, rises beyond; the minimum within 10 % of
    the closed form (2 kappa W v_h^2 / (3 rho C_d A))^(1/4); T V_c of trimmed level flight is the drag's D V."""
    cfg = EnergyConfig()
    model = RotorPower(params, cfg)
    speeds = np.arange(0.0, 60.5, 0.5)
    powers = []
    for V in speeds:
        p, parts, dv = _level_flight(params, model, float(V))
        powers.append(p)
        assert parts[2] == pytest.approx(dv, rel=1e-9, abs=1e-6)            # the propulsive share: D V
        assert parts[3] == pytest.approx(dv, rel=1e-9, abs=1e-6)
    powers = np.asarray(powers)
    k = int(np.argmin(powers))
    assert np.all(np.diff(powers[: k + 1]) < 0.0) and np.all(np.diff(powers[k:]) > 0.0)
    assert powers[0] > 1.15 * powers[k] and powers[-1] > powers[0]
    R = params.rotor_count
    vh2 = params.weight / R / (2 * RHO * math.pi * params.rotor_radius ** 2)
    v_mp = (2 * cfg.induced_factor * cfg.coax_factor * params.weight * vh2 / (3 * RHO * params.drag_area)) ** 0.25
    assert abs(speeds[k] - v_mp) <= 0.1 * v_mp
    # the drag the world applies: - F_drag . v is the same D V
    f = np.zeros((1, 3))
    drag_forces(np.array([[30.0, 0.0, 0.0]]), np.zeros((1, 3)), -0.5 * RHO * params.drag_area, f)
    assert -f[0, 0] * 30.0 == pytest.approx(_level_flight(params, model, 30.0)[2], rel=1e-12)


def test_energy_is_the_integral_of_power_and_soc_follows(params) -> None:
    """The step sum of power equals the meter's energy; the trapezoid rule of the per-step series agrees to
    O(dt); state of charge is 1 - E / usable energy; the reserve breach is the step that crosses the reserve."""
    cfg = EnergyConfig(battery_kwh=0.01)
    world = build(WorldSpec(positions=[[0.0, 0.0, 200.0], [0.0, 40.0, 200.0]], energy=cfg))
    meter = world.energy
    R, T = params.rotor_count, params.weight / params.rotor_count
    times, power, energy = [0.0], [], []
    rng = np.random.default_rng(0)
    for k in range(400):
        world.set_rotor_thrusts(np.full((2, R), T) * (1.0 + 0.2 * math.sin(0.05 * k)) + rng.uniform(0, 5, (2, R)))
        world.step()
        times.append(world.time)
        power.append(meter.power.copy())
        energy.append(meter.energy.copy())
    power, energy = np.asarray(power), np.asarray(energy)
    dt = world.timestep
    assert np.allclose(meter.energy, power.sum(axis=0) * dt, rtol=1e-12)
    trap = trapezoid_energy(times[1:], power) + 0.5 * (power[0] + power[-1]) * dt
    assert np.allclose(trap, meter.energy, rtol=1e-3)
    assert np.allclose(meter.soc, 1.0 - meter.energy / (cfg.battery_kwh * 3.6e6 * cfg.usable_fraction))
    assert meter.elapsed == pytest.approx(400 * dt)
    assert np.array_equal(meter.peak, power.max(axis=0))
    limit = (1.0 - cfg.reserve_fraction) * cfg.usable_j
    assert sorted(b.vehicle for b in meter.breaches) == [0, 1]
    for b in meter.breaches:
        first = int(np.argmax(energy[:, b.vehicle] > limit))
        assert b.time == pytest.approx(times[first + 1]) and b.soc < cfg.reserve_fraction
    world.reset()
    assert meter.energy.sum() == 0.0 and not meter.breaches


def test_the_warm_started_meter_is_the_cold_evaluation(params) -> None:
    """EnergyMeter.step (2 Newton steps from the last step's inflow) agrees with a cold, converged evaluation of
    the same kernel along a manoeuvre (one implementation)."""
    meter = EnergyMeter(params, EnergyConfig(), 1, 0.005)
    R = params.rotor_count
    for k in range(300):
        thrusts = np.full((1, R), 550.0 + 200.0 * math.sin(0.02 * k)) + np.arange(R)
        rot, vel = _pitch(0.2 * math.sin(0.01 * k))[None], np.array([[0.2 * k, 3.0, -1.0 + 0.01 * k]])
        air = np.array([[1.0, 2.0, 0.5]])
        before = meter.energy[0]
        meter.step(thrusts, rot, vel, air, 0.005 * (k + 1))
        cold = meter.model.evaluate(thrusts, rot, vel, air)
        assert meter.power[0] == pytest.approx(cold[0, 0], rel=1e-9)     # 40 m/s² and 4 kN/s: harsher than flown
        assert meter.energy[0] == before + meter.power[0] * 0.005
    st = np.zeros((1, 8 + R))
    rotor_power(thrusts, rot, vel, air, meter.model.params, st, NEWTON_ITERATIONS)
    assert st[0, 0] == pytest.approx(meter.power[0], rel=1e-12)
