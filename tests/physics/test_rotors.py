"""The wrench rotor model (aam_mujoco.physics.rotors): forces against MuJoCo's own reading, the lag, the limits, and
trajectories against the MJCF actuator model it replaces."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from aam_mujoco.flight.step import Flight
from aam_mujoco.physics.rotors import RotorBank, lag_gain, wrench_matrix
from aam_mujoco.physics.world import WorldSpec, build
from aam_mujoco.scenario import load
from tests.helpers.gate import assert_gate_is_exact

_TWO = [[0.0, 0.0, 80.0], [60.0, 0.0, 80.0]]


def _tilted(world, seed: int) -> np.ndarray:
    """Put the vehicles in random attitudes and body rates, recompute kinematics; returns random thrusts (M,R)."""
    rng = np.random.default_rng(seed)
    d, M = world.data, world.count
    quat = rng.normal(size=(M, 4))
    d.qpos[: 7 * M].reshape(M, 7)[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    d.qvel[: 6 * M] = rng.normal(size=6 * M)
    mujoco.mj_forward(world.model, d)
    v = world.vehicle
    return rng.uniform(v.thrust_min, v.thrust_max, (M, v.rotor_count))


def test_wrench_equals_the_actuators_qfrc_actuator():
    """Same state, same thrusts: the wrench written into qfrc_applied is MuJoCo's qfrc_actuator of the old model."""
    new = build(WorldSpec(positions=_TWO, yaws=[0.3, -1.1]))
    old = build(WorldSpec(positions=_TWO, yaws=[0.3, -1.1], rotor_model="actuators"))
    assert old.model.nu == 32 and new.model.nu == 0 and new.model.nuserdata == 64
    thrusts = _tilted(new, 4)
    _tilted(old, 4)
    old.data.ctrl[:] = old.data.act[:] = thrusts.ravel()          # the filter settled: force = act = ctrl
    mujoco.mj_forward(old.model, old.data)
    new.set_rotor_thrusts(thrusts)
    new._rotors.thrusts[:] = thrusts                               # settled: the lag step changes nothing
    new._rotors.apply()
    np.testing.assert_array_equal(new.rotor_thrusts, thrusts)
    np.testing.assert_allclose(new.data.qfrc_applied, old.data.qfrc_actuator, rtol=1e-12, atol=1e-9)


def test_wrench_equals_mj_applyft_of_each_rotor():
    """Each rotor's force at its hub and its reaction torque, summed by mj_applyFT, give the same qfrc."""
    world = build(WorldSpec(positions=_TWO, yaws=[0.3, -1.1]))
    thrusts = _tilted(world, 7)
    world.set_rotor_thrusts(thrusts)
    world._rotors.thrusts[:] = thrusts
    world._rotors.apply()
    m, d, v = world.model, world.data, world.vehicle
    expected = np.zeros(m.nv)
    for i, body in enumerate(world.vehicle_body_ids):
        rot, origin = d.xmat[body].reshape(3, 3), d.xpos[body]
        for r in range(v.rotor_count):
            axis = rot @ v.rotor_axes[r]
            hub = origin + rot @ (v.rotor_positions[r] + v.com)
            mujoco.mj_applyFT(m, d, axis * thrusts[i, r], axis * v.yaw_coefficients[r] * thrusts[i, r], hub, body,
                              expected)
    np.testing.assert_allclose(d.qfrc_applied, expected, rtol=1e-10, atol=1e-8)
    assert wrench_matrix(v).shape == (v.rotor_count, 6)


@pytest.mark.parametrize("lag, pole", [("euler", 0.875), ("exact", math.exp(-0.125))])
def test_lag_step_response_is_the_closed_form(lag, pole):
    """A thrust step from hover: T_n = u + (T_0 - u) p^n with p = 0.875 (MuJoCo's filter) or exp(-dt/tau)."""
    world = build(WorldSpec(positions=[[0.0, 0.0, 500.0]], timestep=0.01, rotor_lag=lag))
    assert world.vehicle.motor_time_constant == 0.08
    assert 1.0 - lag_gain(0.01, 0.08, lag) == pytest.approx(pole, rel=1e-15)
    t0 = world.rotor_thrusts
    u = np.full_like(t0, 1000.0)
    world.set_rotor_thrusts(u)
    for n in range(1, 41):
        world.step()
        np.testing.assert_allclose(world.rotor_thrusts, u + (t0 - u) * pole ** n, rtol=1e-12)
    world.set_rotor_thrusts(np.zeros_like(u))
    world.step(7)                                                   # held commands, several steps per call
    np.testing.assert_allclose(world.rotor_thrusts, (u + (t0 - u) * pole ** 40) * pole ** 7, rtol=1e-12)


def test_limits_hold_under_random_extreme_commands_for_100_evtols():
    """Commands far outside the limits, every step, 100 eVTOLs: thrusts and forces never leave the limits."""
    pos = np.column_stack([30.0 * (np.arange(100) % 10), 30.0 * (np.arange(100) // 10), np.full(100, 400.0)])
    world = build(WorldSpec(positions=pos, timestep=0.01))
    v = world.vehicle
    rng = np.random.default_rng(0)
    top = float(v.thrust_max.sum())
    for _ in range(60):
        world.set_rotor_thrusts(rng.choice([-1e5, 0.0, 1e5], size=(100, v.rotor_count)) * rng.random((100, 1)))
        world.step()
        t = world.rotor_thrusts
        assert np.all(t >= v.thrust_min) and np.all(t <= v.thrust_max)
        assert np.all(world.rotor_commands >= v.thrust_min) and np.all(world.rotor_commands <= v.thrust_max)
        force = np.linalg.norm(world.data.qfrc_applied[:600].reshape(100, 6)[:, :3], axis=1)
        assert np.all(force <= top * (1.0 + 1e-12))


def _flight(model: str, lag: str = "euler") -> tuple[np.ndarray, list]:
    scenario = load("three_obstacles")
    scenario = scenario.replace(time=dataclasses.replace(scenario.time, rotor_model=model, rotor_lag=lag))
    flight = Flight(scenario)
    gains = scenario.gains()
    positions = np.concatenate([flight.fly_slot(gains).positions for _ in range(scenario.time.slots)])
    return positions, list(flight.world.events)


@pytest.mark.slow
def test_three_obstacles_flight_equals_the_actuator_model():
    """The whole three_obstacles flight (M = 3, fixed gains): within 0.05 m of the MJCF actuators at every guidance
    sample (measured: 6e-13 m); a rerun is bit-identical; the exact lag is a different, nearby flight."""
    new, events = _flight("wrench")
    old, old_events = _flight("actuators")
    assert new.shape == old.shape == (1200, 3, 3)
    assert np.linalg.norm(new - old, axis=2).max() < 0.05
    assert events == old_events
    again, _ = _flight("wrench")
    assert again.tobytes() == new.tobytes()
    exact, _ = _flight("wrench", "exact")
    assert 0.0 < np.linalg.norm(exact - old, axis=2).max() < 5.0


def test_short_flight_equals_the_actuator_model_and_reruns_bit_identically():
    """Two slots of three_obstacles: equal to the actuator model to 1e-9 m; a rerun gives the same bytes."""
    def fly(model: str) -> np.ndarray:
        scenario = load("three_obstacles")
        scenario = scenario.replace(time=dataclasses.replace(scenario.time, rotor_model=model))
        flight = Flight(scenario)
        return np.concatenate([flight.fly_slot(scenario.gains()).positions for _ in range(2)])

    new, old = fly("wrench"), fly("actuators")
    assert np.abs(new - old).max() < 1e-9
    assert fly("wrench").tobytes() == new.tobytes()


def test_state_round_trip_carries_the_lag():
    """get_state/set_state and vehicle_state/restore_vehicle_state carry the rotor lag state and commands."""
    world = build(WorldSpec(positions=_TWO, timestep=0.01))
    rng = np.random.default_rng(3)
    world.set_rotor_thrusts(rng.uniform(0.0, 1100.0, (2, 16)))
    world.step(3)
    saved, vstate = world.get_state(), world.vehicle_state()
    assert np.array_equal(vstate.rotors[:32], world.rotor_thrusts.ravel())

    def ahead(w):
        w.step(20)
        return w.get_state()

    first = ahead(world)
    world.set_state(saved)
    assert ahead(world).tobytes() == first.tobytes()
    other = build(WorldSpec(positions=_TWO, timestep=0.01))
    other.restore_vehicle_state(vstate)
    assert ahead(other).tobytes() == first.tobytes()


@pytest.mark.parametrize("field, value", [("rotor_model", "motors"), ("rotor_lag", "rk4")])
def test_bad_rotor_options_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"WorldSpec.{field} must be one of"):
        WorldSpec(positions=[[0.0, 0.0, 50.0]], **{field: value})
    scenario = load("three_obstacles")
    with pytest.raises(ValueError, match=f"{field}: must be one of"):
        dataclasses.replace(scenario.time, **{field: value})


def test_euler_step_longer_than_the_time_constant_is_refused():
    """k = dt/tau > 1 would overshoot the commands (and the limits): refused; the exact lag never overshoots."""
    world = build(WorldSpec(positions=[[0.0, 0.0, 50.0]], timestep=0.01))
    fast = dataclasses.replace(world.vehicle, motor_time_constant=0.004)
    with pytest.raises(ValueError, match="rotor_lag = 'exact'"):
        RotorBank(world.data, fast, 1, 0.01)
    assert RotorBank(world.data, fast, 1, 0.01, "exact").gain == pytest.approx(1.0 - math.exp(-2.5))


def test_contact_gate_changes_no_number(monkeypatch):
    """The broad phase that skips mj_collision in cruise: the same bytes and the same contact events as without it,
    for a flight that starts on the ground, takes off and hits an obstacle."""
    from aam_mujoco.physics.world import ObstacleSpec

    def flight() -> tuple[bytes, list, int]:
        spec = WorldSpec(positions=[[0.0, 0.0, 1.5], [30.0, 0.0, 80.0], [60.0, 0.0, 80.0]], timestep=0.01,
                         obstacles=(ObstacleSpec(6.0, (60.0, 0.0, 20.0)),))
        world = build(spec)
        v = world.vehicle
        up = np.full((3, v.rotor_count), 0.8 * float(v.thrust_max[0]))
        up[2] = 0.3 * float(v.thrust_max[0])                      # vehicle 2 sinks onto the obstacle
        skipped = 0
        for _ in range(650):
            world.set_rotor_thrusts(up)
            world.step()
            skipped += world._gate.clear
        world.step(25)
        return world.get_state().tobytes(), list(world.events), skipped

    assert_gate_is_exact(flight, monkeypatch, min_skipped=200)
