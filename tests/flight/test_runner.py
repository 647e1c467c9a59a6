"""The scenario runner in MuJoCo: every shipped scenario flown to the end with fixed gains, reproducibility,
divergence handling and the JSON contract."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from aam_mujoco.flight.runner import run
from aam_mujoco.flight.step import DivergenceError
from aam_mujoco.scenario import load, shipped
from aam_mujoco.util.record import open_record


@pytest.fixture(scope="module")
def flown() -> dict:
    """Each shipped scenario flown once headless without the SIM (the SIM has its own tests)."""
    return {name: run(load(name), comm=False) for name in shipped()}


@pytest.mark.parametrize("name", shipped())
def test_shipped_scenario_is_flown_safely_to_the_exit(flown: dict, name: str) -> None:
    scenario = load(name)
    result = flown[name]
    m = result.metrics
    assert result.status == "ok"
    assert all(m["arrived"]), m["arrival_time_s"]
    assert m["collisions"] == 0, result.events
    # a trail's members k >= 1 start k * spacing behind the entry plane: outside the flat end cap until they cross it
    behind = np.maximum(-scenario.entry_arc_lengths(), 0.0)
    assert m["time_outside_corridor_s"] <= behind.sum() / scenario.platoon.entry_speed + 0.1 * scenario.platoon.count
    assert m["min_separation_m"] > scenario.platoon.safety_separation
    if scenario.obstacles:
        assert m["min_obstacle_clearance_m"] > 5.0
    # constraint C4 (speed limit) holds on the MuJoCo trajectory, with the controller's small overshoot
    assert np.linalg.norm(result.velocities, axis=2).max() <= scenario.fields.v_max * 1.05
    # forces were integrated: positions change smoothly, no teleporting between guidance samples
    step = np.linalg.norm(np.diff(result.positions, axis=0), axis=2)
    assert step.max() <= scenario.fields.v_max * 1.05 * (result.times[1] - result.times[0]) + 1e-6


def test_appearing_obstacle_is_avoided(flown: dict) -> None:
    result = flown["appearing_obstacle"]
    scenario = load("appearing_obstacle")
    ob = scenario.obstacles[0]
    active = result.obstacle_active[:, 0]
    dt = scenario.time.physics_dt
    assert not active[result.times < ob.appear_time - dt].any()
    assert active[result.times > ob.appear_time + dt].all()
    assert result.metrics["collisions"] == 0
    assert result.metrics["min_obstacle_clearance_m"] > 5.0


def test_same_seed_same_metrics_and_trajectories() -> None:
    scenario = load("three_obstacles")
    a = run(scenario, comm=True, slots=4)
    b = run(scenario, comm=True, slots=4)
    assert a.metrics == b.metrics
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.rates, b.rates)


def test_rates_are_absent_without_the_sim_and_present_with_it(tmp_path) -> None:
    scenario = load("no_obstacles")
    without = run(scenario, comm=False, slots=3)
    assert without.rates is None and "sum_rate_bps_hz" not in without.metrics
    with_sim = run(scenario, comm=True, slots=3)
    assert with_sim.rates.shape == (3, scenario.platoon.count)
    assert np.all(with_sim.rates >= 0)
    assert with_sim.metrics["sum_rate_bps_hz"] == pytest.approx(with_sim.rates.sum(axis=1).mean())
    assert np.all(with_sim.powers.sum(axis=1) <= scenario.sim.p_total * (1 + 1e-9))
    path = with_sim.write_json(tmp_path / "r.json")
    data = json.loads(path.read_text())
    for key in ("mean_deviation_m", "max_deviation_m", "time_outside_corridor_s", "min_separation_m",
                "min_obstacle_clearance_m", "collisions", "arrived", "sum_rate_bps_hz"):
        assert key in data["metrics"]
    with open_record(with_sim.write_record(tmp_path / "r.nc")) as ds:
        assert ds["gains"].shape == (3, scenario.platoon.count, 3)
        np.testing.assert_array_equal(ds["rate"].values, with_sim.rates)
        assert ds["sim_phase"].shape == (3, scenario.sim.layers, scenario.sim.atoms_per_layer)


def test_divergence_stops_and_keeps_the_partial_result(tmp_path) -> None:
    scenario = load("no_obstacles")
    # a 100 m/s cross wind (the largest a scenario accepts) blows the platoon far out of the corridor: the runner
    # must stop, not integrate nonsense
    storm = dataclasses.replace(scenario.disturbances, wind=(0.0, 100.0, 0.0))
    with pytest.raises(DivergenceError) as info:
        run(scenario.replace(disturbances=storm), comm=False)
    partial = info.value.result
    assert partial is not None and partial.status == "diverged"
    assert "from the centreline" in str(info.value)
    assert 0 < partial.slots < scenario.time.slots
    data = json.loads(partial.write_json(tmp_path / "partial.json").read_text())
    assert data["status"] == "diverged" and "mean_deviation_m" in data["metrics"]
    with open_record(partial.write_record(tmp_path / "partial.nc")) as ds:   # the last slot has no end boundary
        assert ds.attrs["status"] == "diverged" and ds.sizes["slot_edge"] == ds.sizes["slot"] == partial.slots
        np.testing.assert_array_equal(ds["position"].values, partial.positions)


def test_slots_argument_is_checked() -> None:
    with pytest.raises(ValueError, match="slots"):
        run(load("no_obstacles"), slots=0, comm=False)


def test_json_is_written_atomically_with_a_normal_mode(tmp_path) -> None:
    import os

    from aam_mujoco.util.io import write_json_atomic

    path = write_json_atomic(tmp_path / "x.json", {"a": np.arange(3), "b": float("nan")})
    assert json.loads(path.read_text()) == {"a": [0, 1, 2], "b": None}
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]  # no temporary left behind


def test_the_station_optimises_the_scenarios_objective(three) -> None:
    """Shipped: proportional fairness serves every eVTOL; the paper's sum rate gives a sum at least as high."""
    assert three.sim.objective == "proportional_fair"
    fair = run(three, slots=8)
    greedy = run(three.with_sim(objective="sum_rate"), slots=8)
    np.testing.assert_array_equal(fair.positions, greedy.positions)      # the SIM does not steer fixed gains
    assert min(fair.metrics["rate_per_evtol_bps_hz"]) > 0.1
    assert greedy.metrics["sum_rate_bps_hz"] >= fair.metrics["sum_rate_bps_hz"]
    assert min(greedy.metrics["rate_per_evtol_bps_hz"]) < min(fair.metrics["rate_per_evtol_bps_hz"])


@pytest.mark.parametrize("rule", ["proportional_fair", "round_robin"])
def test_a_scheduled_station_serves_its_antennas_worth_each_slot(three, rule) -> None:
    """Two antennas for three eVTOLs: two served a slot, the third at rate and power 0, every eVTOL served in
    turn; the metrics say so; the flight (fixed gains) is the unscheduled one."""
    sc = three.with_sim(antennas=2, scheduler=rule, pf_window_slots=3)
    r = run(sc, slots=6)
    served = r.powers > 0.0
    assert np.all(served.sum(axis=1) == 2) and np.all(r.rates[~served] == 0.0) and np.all(r.rates[served] > 0.0)
    m = r.metrics
    assert m["served_fraction_per_evtol"] == pytest.approx(served.mean(axis=0).tolist())
    assert min(m["served_fraction_per_evtol"]) > 0.0 and m["max_unserved_gap_slots"] >= 1
    assert m["min_rate_bps_hz"] == 0.0
    assert m["min_mean_rate_bps_hz"] == pytest.approx(r.rates.mean(axis=0).min())
    np.testing.assert_array_equal(r.positions, run(three, slots=6).positions)
    again = run(sc, slots=6)
    np.testing.assert_array_equal(again.rates, r.rates)
