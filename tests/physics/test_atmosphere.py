"""Dryden turbulence (aam_mujoco.physics.atmosphere) against MIL-F-8785C's spectra, variances and tables."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.signal import welch

from aam_mujoco.physics.atmosphere import (
    FT,
    KT,
    POE_ALTITUDES_FT,
    POE_TABLE_FTS,
    Dryden,
    dryden_scales,
    dryden_step,
    first_order,
    high_altitude_row,
    second_order,
)
from aam_mujoco.physics.kernels import drag_forces
from aam_mujoco.physics.vehicle import AIR_DENSITY
from aam_mujoco.physics.world import WorldSpec, build
from aam_mujoco.scenario import EnergyConfig


def test_intensities_and_scale_lengths_against_the_standard_at_three_altitudes() -> None:
    """Low altitude (MIL-F-8785C): L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2, sigma_w = 0.1 W20,
    sigma_u / sigma_w = 1 / (0.177 + 0.000823 h)^0.4; high altitude: L = 1750 ft, sigma from Figure 7; between
    1000 and 2000 ft linear."""
    w20 = 30.0 * KT                                                   # moderate
    h = 300.0 / FT                                                    # 300 m: 984 ft, low altitude
    su, sv, sw, lu, lv, lw = dryden_scales(300.0, w20)
    k = 0.177 + 0.000823 * h
    assert sw == pytest.approx(0.1 * 30.0 * KT) and su == pytest.approx(sw / k ** 0.4) and sv == su
    assert lw == pytest.approx(300.0) and lu == pytest.approx(h / k ** 1.2 * FT) and lv == lu
    high = dryden_scales(15000.0 * FT, w20)                          # 15 000 ft: the table's entry, moderate row
    assert high[:3] == pytest.approx((8.0 * FT,) * 3) and high[3:] == pytest.approx((1750.0 * FT,) * 3)
    mid = dryden_scales(1500.0 * FT, w20)                            # 1500 ft: half-way between the two models
    s1000, s2000 = dryden_scales(1000.0 * FT, w20), dryden_scales(2000.0 * FT, w20)
    assert mid == pytest.approx(tuple(0.5 * (a + b) for a, b in zip(s1000, s2000, strict=True)))
    sig2000 = (9.6 + (10.6 - 9.6) * (2000 - 1750) / (3750 - 1750)) * FT
    assert s2000[0] == pytest.approx(sig2000) and s1000[0] == pytest.approx(0.1 * w20)
    assert np.array_equal(high_altitude_row(45.0 * KT), POE_TABLE_FTS[5])
    assert np.allclose(high_altitude_row(22.5 * KT), 0.5 * (POE_TABLE_FTS[2] + POE_TABLE_FTS[3]))


@pytest.mark.parametrize("r", [1e-4, 3e-3, 0.05, 0.7])
def test_exact_discretisation_against_the_matrix_exponential_and_a_fine_step_reference(r: float) -> None:
    """Phi = expm(A r), Q = I - Phi Phi^T equals the covariance ODE integrated in 20 000 fine steps."""
    A = np.array([[0.0, 1.0], [-1.0, -2.0]])                          # whitened (1 + sqrt3 s)/(1 + s)^2, time / tau
    BB = np.array([[0.0, 0.0], [0.0, 4.0]])
    phi, chol = second_order(r)
    assert np.allclose(phi, expm(A * r), rtol=0, atol=1e-14)
    P = np.zeros((2, 2))
    n = 20_000
    h = r / n
    step = expm(A * h)
    for _ in range(n):                                               # P' = A P + P A^T + B B^T, piecewise exact
        P = step @ P @ step.T + BB * h
    Q = chol @ chol.T
    assert np.allclose(Q, P, rtol=2e-4, atol=1e-14)
    assert np.allclose(Q, np.eye(2) - phi @ phi.T, atol=1e-13)
    a, b = first_order(r)
    assert a == pytest.approx(math.exp(-r)) and a * a + b * b == pytest.approx(1.0)


def _series(V: float, h_m: float, w20: float, steps: int, count: int, dt: float, seed: int) -> np.ndarray:
    """(steps, count, 3) turbulence of `count` eVTOLs flying +x at V m/s at altitude h_m in still mean air."""
    turb = Dryden(count, dt, w20, np.random.default_rng(seed))
    pos = np.tile([0.0, 0.0, h_m], (count, 1))
    vel = np.tile([V, 0.0, 0.0], (count, 1))
    wind, air = np.zeros((count, 3)), np.zeros((count, 3))
    out = np.empty((steps, count, 3))
    for k in range(steps):
        turb.step(pos, vel, wind, air)
        out[k] = air
    return out


def test_variance_autocovariance_and_spectrum_against_the_analytic_ones() -> None:
    """u: sigma^2 exp(-x / L), v and w: sigma^2 (1 - x / 2L) exp(-x / L) (x = V lag); the Welch PSD (one-sided,
    per Hz) against Phi(f) = 4 sigma^2 tau / (1 + w^2) and 2 sigma^2 tau (1 + 3 w^2) / (1 + w^2)^2, w = 2 pi f tau,
    tau = L / V (MIL-F-8785C's spectra in time at airspeed V)."""
    V, h, w20, dt = 30.0, 100.0, 30.0 * KT, 0.05
    x = _series(V, h, w20, 8000, 64, dt, seed=11)
    su, sv, sw, lu, lv, lw = dryden_scales(h, w20)
    for axis, sigma, L, first in ((0, su, lu, True), (1, sv, lv, False), (2, sw, lw, False)):
        s = x[:, :, axis]
        tau = L / V
        var = s.var()
        n_eff = s.size * dt / (2.0 * tau)                              # independent samples, roughly
        assert abs(var / sigma ** 2 - 1.0) < 4.0 * math.sqrt(2.0 / n_eff), (axis, var, sigma ** 2)
        for lag in (1, 5, 20):
            c = float(np.mean(s[lag:] * s[:-lag]))
            q = lag * dt / tau
            model = math.exp(-q) if first else (1.0 - 0.5 * q) * math.exp(-q)
            assert c == pytest.approx(sigma ** 2 * model, abs=0.08 * sigma ** 2), (axis, lag)
        f, p = welch(s, fs=1.0 / dt, nperseg=1024, axis=0)
        p = p.mean(axis=1)
        w = 2 * np.pi * f * tau
        phi = (4 * sigma ** 2 * tau / (1 + w ** 2) if first
               else 2 * sigma ** 2 * tau * (1 + 3 * w ** 2) / (1 + w ** 2) ** 2)
        band = (f > 0.1) & (f < 1.0)                                   # resolved, well below Nyquist (10 Hz)
        averages = (s.shape[0] // 512 - 1) * s.shape[1]                # Welch segments (50 % overlap) x eVTOLs
        err = np.abs(p[band] / phi[band] - 1.0)
        assert np.all(err < 4.0 / math.sqrt(averages)), (axis, err.max())


def test_seeded_reproducibility() -> None:
    a = _series(20.0, 50.0, 15.0 * KT, 200, 3, 0.005, seed=4)
    assert np.array_equal(a, _series(20.0, 50.0, 15.0 * KT, 200, 3, 0.005, seed=4))
    assert not np.array_equal(a, _series(20.0, 50.0, 15.0 * KT, 200, 3, 0.005, seed=5))


def test_drag_and_rotor_inflow_see_the_turbulence() -> None:
    world = build(WorldSpec(positions=[[0.0, 0.0, 100.0], [0.0, 50.0, 100.0]], velocities=[[20.0, 0, 0]] * 2,
                            wind=(1.0, 2.0, 0.0), energy=EnergyConfig()))
    world.set_turbulence(Dryden(2, world.timestep, 45.0 * KT, np.random.default_rng(0)))
    vel0 = world.velocities
    state = world.turbulence.state.copy()
    world.step()
    air = world.air_velocity
    assert not np.allclose(air, world.wind)
    f = np.zeros((2, 3))
    drag_forces(vel0, air, -0.5 * AIR_DENSITY * world.vehicle.drag_area, f)
    assert np.array_equal(world.data.xfrc_applied[1:3, 0:3], f)
    again, xfrc = np.zeros((2, 3)), np.zeros((2, 3))
    zc = np.zeros((2, 26))
    zc[:, :5] = state
    table = np.array([POE_ALTITUDES_FT, world.turbulence.row, [45.0 * KT, world.timestep, 0, 0, 10] + [0.0] * 7])
    dryden_step(np.array([[0.0, 0.0, 100.0], [0.0, 50.0, 100.0]]), vel0, world.wind, again, xfrc, zc,
                world.turbulence.noise, table, -0.5 * AIR_DENSITY * world.vehicle.drag_area)
    assert np.array_equal(again, air) and np.array_equal(xfrc, f)     # the world's step is the kernel's


def test_flight_keys_refusals_and_untouched_draws(three) -> None:
    from aam_mujoco.flight.runner import run
    from aam_mujoco.scenario import ScenarioError, from_dict

    base = {"name": "d", "corridor": {"points": [[0.0, 0.0, 100.0], [1000.0, 0.0, 100.0]]}}
    for table, key in (({"turbulence": "dryden", "gust_std": 1.0}, "gust_std"),
                       ({"turbulence": "gusts", "turbulence_level": "severe"}, "turbulence"),
                       ({"turbulence": "storm"}, "turbulence"), ({"turbulence_level": "extreme"}, "turbulence_level"),
                       ({"turbulence": "dryden", "wind_20ft_mps": 60.0}, "wind_20ft_mps")):
        with pytest.raises(ScenarioError, match=rf"x.toml: disturbances\.{key}: must"):
            from_dict({**base, "disturbances": table}, source="x.toml")
    dry = three.replace(disturbances=dataclasses.replace(three.disturbances, turbulence="dryden",
                                                         turbulence_level="severe"))
    a, b = run(dry, slots=1, comm=False), run(dry, slots=1, comm=False)
    assert np.array_equal(a.positions, b.positions)
    plain = run(three, slots=1, comm=False)
    assert not np.array_equal(a.positions, plain.positions)
    assert np.array_equal(plain.positions, run(three.replace(disturbances=dataclasses.replace(
        three.disturbances, turbulence="none")), slots=1, comm=False).positions)   # no gusts in three: the same
