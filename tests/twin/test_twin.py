"""Digital twin (Alg. 5): deduction accuracy, sync over the SIM link, schemes, reproducibility, bad input."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from aam_mujoco import scenario as scenario_mod
from aam_mujoco import twin as twin_mod
from aam_mujoco.comm import SimChannel
from aam_mujoco.flight.retune import GAIN_MAX, GAIN_MIN
from aam_mujoco.flight.step import DivergenceError
from aam_mujoco.scenario import DisturbanceConfig
from aam_mujoco.twin import MESSAGES, LaneRecoveryRule, run_twin, sync_every_for, syncs_for
from aam_mujoco.util.io import to_jsonable

# Identical physics (no wind, no gusts, no sensor noise, static obstacles): the twin restarts from its own
# predicted state with the reported (exact) positions and velocities written in, so twin and physical flight
# agree to rounding. Measured: 3e-13 m (three_obstacles, 12 slots, sync every 4); bound with a wide margin.
IDENTICAL_PHYSICS_BOUND_M = 1e-6


def _windy(sc: scenario_mod.Scenario) -> scenario_mod.Scenario:
    return sc.replace(disturbances=DisturbanceConfig(wind=(0.0, 3.0, 0.0), gust_std=2.0, sensor_noise_m=1.0))


def test_identical_physics_deduction_matches_physical_flight(three):
    rule = LaneRecoveryRule.for_scenario(three)
    r = run_twin(three, "dt", seed=0, sync_every=4, slots=12, policy=rule)
    tw = r.extra["twin"]
    err = tw["slots"]["deduction_error_m"]
    assert err.shape == (13, 3)
    assert float(err.max()) < IDENTICAL_PHYSICS_BOUND_M
    # the gains really changed (the rule acted), so this is not a trivially constant schedule
    assert np.ptp(tw["slots"]["gains"][:, :, 0]) > 0.1
    # predicted and actual positions are what the result says they are
    np.testing.assert_allclose(tw["slots"]["actual_positions"], r.slot_positions)
    assert [s["slot"] for s in tw["syncs"]] == [0, 4, 8]


def test_disturbed_flight_has_deduction_error_and_dt_corrects_it(three):
    sc = _windy(three)
    dt = run_twin(sc.with_sim(objective="proportional_fair"), "dt", seed=1, sync_every=4, slots=12)
    pre = run_twin(sc.with_sim(objective="proportional_fair"), "predetermined", seed=1, slots=12)
    e_dt = dt.extra["twin"]["slots"]["deduction_error_m"]
    e_pre = pre.extra["twin"]["slots"]["deduction_error_m"]
    assert e_pre[-1].max() > 1.0                                    # the twin does not know the wind
    assert e_dt[-1].max() < e_pre[-1].max()                         # restarting from reports keeps it closer
    # fixed gains (no policy): both schemes fly the same gains, so the physical flights are identical
    np.testing.assert_array_equal(dt.slot_positions, pre.slot_positions)


def test_appearing_obstacle_dt_deviates_less_than_predetermined(appearing):
    rule = LaneRecoveryRule.for_scenario(appearing)
    kw = dict(seed=0, slots=20, policy=rule)
    dt = run_twin(appearing, "dt", sync_every=5, **kw)
    pre = run_twin(appearing, "predetermined", **kw)
    unreported = appearing.replace(twin=dataclasses.replace(appearing.twin, report_obstacles=False))
    blind = run_twin(unreported, "dt", sync_every=5, **kw)
    assert dt.metrics["mean_deviation_m"] < pre.metrics["mean_deviation_m"]
    # the intruder (appears at t = 16 s) is reported at the sync at slot 10 and joins the twin's chart
    reported = [s["reported_obstacles"] for s in dt.extra["twin"]["syncs"] if s["kind"] == "sync"]
    assert reported[0] == [] and "intruder" in reported[1]
    s10 = next(s for s in dt.extra["twin"]["syncs"] if s["slot"] == 10)
    assert s10["bytes_up_sent"] == sum(MESSAGES.report_bytes(c) for c in s10["obstacles_sensed"]) > 3 * 24
    assert MESSAGES.report_bytes(1) == 24 + 28 and MESSAGES.gains_bytes(10) == 120
    # knowing the obstacle makes the twin's prediction better than syncing the state alone
    e = dt.extra["twin"]["slots"]["deduction_error_m"][11:15].max()
    e_blind = blind.extra["twin"]["slots"]["deduction_error_m"][11:15].max()
    assert e < e_blind


def test_zero_rate_link_drops_reports_and_deliveries(three):
    rule = LaneRecoveryRule.for_scenario(three)
    base = _windy(three)
    dead = base.replace(sim=dataclasses.replace(base.sim, p_total=1e-30))   # constructed zero-rate link
    r = run_twin(dead, "dt", seed=2, sync_every=3, slots=9, policy=rule)
    tw = r.extra["twin"]
    syncs = [s for s in tw["syncs"] if s["kind"] == "sync"]
    assert [s["slot"] for s in syncs] == [3, 6]
    for s in syncs:
        assert max(s["report_rates"]) < 1e-12 and max(s["delivery_rates"]) < 1e-12
        assert s["report_delivered"] == [False] * 3 and s["delivery_delivered"] == [False] * 3
        assert s["bytes_up_delivered"] == 0 and s["bytes_down_delivered"] == 0
        assert s["bytes_up_sent"] == 3 * MESSAGES.report_bytes(0) == 72
        assert s["bytes_down_sent"] == 3 * MESSAGES.gains_bytes(9 - s["slot"])
    assert tw["totals"]["reports_dropped"] == 6 and tw["totals"]["deliveries_dropped"] == 6
    assert tw["totals"]["bytes_air_delivered"] == 0
    # every eVTOL kept the schedule of the plan made before entry
    plan = tw["deductions"][0]
    np.testing.assert_array_equal(tw["slots"]["gains"], plan["gains"])
    # the dropped reports left the twin on its own prediction: each re-deduction starts where the plan said
    for d in tw["deductions"][1:]:
        np.testing.assert_allclose(d["start_positions"], plan["positions"][d["slot"]], atol=1e-9)


def test_sum_rate_starves_links_proportional_fair_keeps_them(three):
    kw = dict(seed=0, sync_every=4, slots=12)
    sr = run_twin(three.with_sim(objective="sum_rate"), "dt", **kw).extra["twin"]
    pf = run_twin(three.with_sim(objective="proportional_fair"), "dt", **kw).extra["twin"]
    for s in (x for x in sr["syncs"] if x["kind"] == "sync"):
        assert min(s["delivery_rates"]) < 1e-3                      # errata 11: ~0 for all but one eVTOL
        assert sum(s["delivery_delivered"]) < 3
    assert sr["totals"]["deliveries_dropped"] > 0
    assert pf["totals"]["deliveries_dropped"] == 0 and pf["totals"]["reports_dropped"] == 0


def test_station_uses_the_sim_twin_parameters(three):
    sc = _windy(three)
    rule = LaneRecoveryRule.for_scenario(sc)
    r = run_twin(sc.with_sim(objective="proportional_fair"), "dt", seed=4, sync_every=3, slots=8, policy=rule)
    tw = r.extra["twin"]
    deds = tw["deductions"]
    assert [d["slot"] for d in deds] == [0, 3, 6]
    for i, d in enumerate(deds):
        stop = deds[i + 1]["slot"] if i + 1 < len(deds) else 8
        for n in range(d["slot"], stop):                       # the slot's P, Ψ are the latest deduction's
            np.testing.assert_array_equal(tw["slots"]["power_w"][n], d["p"][n - d["slot"]])
            np.testing.assert_array_equal(tw["slots"]["theta_rad"][n], d["theta"][n - d["slot"]])
    # the recorded rates are those of the station's P, Ψ at the true positions (independent evaluation)
    ch = SimChannel(sc.sim)
    expect = ch.rates(tw["slots"]["theta_rad"], tw["slots"]["power_w"], r.slot_positions[:-1])
    np.testing.assert_allclose(r.rates, expect, rtol=1e-12)
    np.testing.assert_array_equal(tw["slots"]["rates_bps_hz"], r.rates)
    np.testing.assert_allclose(tw["slots"]["power_w"].sum(axis=1), sc.sim.p_total, rtol=1e-6)
    # the eVTOLs flew the delivered schedules (all links up under proportional fairness)
    for n in range(8):
        d = max((d for d in deds if d["slot"] <= n), key=lambda d: d["slot"])
        np.testing.assert_array_equal(r.gains[n], d["gains"][n - d["slot"]])
    # gains moved by the DQN action set only: steps of 0.06, clipped
    steps = np.diff(np.concatenate([sc.gains()[None], r.gains]), axis=0)
    assert np.all(np.isin(np.round(steps / 0.06), [-1.0, 0.0, 1.0]))
    assert r.gains.min() >= GAIN_MIN and r.gains.max() <= GAIN_MAX
    digests = tw["slots"]["theta_digest"]
    assert digests[0]["sha256"] != digests[3]["sha256"] and len(digests[0]["sha256"]) == 64


def test_reproducible_from_seed(three):
    sc = _windy(three)
    rule = LaneRecoveryRule.for_scenario(sc)

    def go(seed: int) -> dict:
        r = run_twin(sc, "dt", seed=seed, sync_every=3, slots=7, policy=rule)
        d = to_jsonable(r.extra["twin"])
        d.pop("timing")
        return {"twin": d, "q": r.slot_positions.tolist(), "rates": r.rates.tolist(), "metrics": r.metrics}

    a, b, c = go(5), go(5), go(6)
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert a["q"] != c["q"]


def test_schemes_and_sync_counts(three):
    assert syncs_for(10, 30) == [10, 20] and syncs_for(6, 30) == [6, 12, 18, 24] and syncs_for(30, 30) == []
    assert [sync_every_for(k, 30) for k in (0, 2, 4)] == [30, 10, 6]
    pre = run_twin(three, "predetermined", seed=0, slots=6)
    nc = run_twin(three, "no_comm", seed=0, slots=6, policy=LaneRecoveryRule.for_scenario(three))
    for r, scheme in ((pre, "predetermined"), (nc, "no_comm")):
        assert r.scheme == scheme and r.extra["twin"]["totals"]["syncs"] == 0
        assert r.rates.shape == (6, 3) and "sum_rate_bps_hz" in r.metrics
    # no_comm ignores the rate-aware `policy`; with no policy_no_comm it flies the fixed gains
    np.testing.assert_array_equal(nc.gains, np.broadcast_to(three.gains(), (6, 3, 3)))
    assert "fixed" in nc.extra["twin"]["policy"]


@pytest.mark.parametrize("kwargs, match", [
    ({"sync_every": 0}, "sync_every"), ({"sync_every": 7}, "sync_every"), ({"sync_every": 2.5}, "sync_every"),
    ({"scheme": "realtime"}, "scheme.*'dt', 'predetermined', 'no_comm'"),
    ({"slots": 0}, "slots"), ({"seed": -1}, "seed"), ({"policy": 3.0}, "policy"),
])
def test_bad_input(three, kwargs, match):
    args = {"scheme": "dt", "slots": 6, "sync_every": 3, **kwargs}
    with pytest.raises(ValueError, match=match):
        run_twin(three, **args)


@pytest.mark.parametrize("field, value", [("min_rate_bps_hz", -1.0), ("max_iterations", 0), ("trajectory_tol_m", 0.0),
                                          ("eps_thr", float("nan")), ("report_obstacles", 1), ("restarts", -1)])
def test_bad_twin_settings_are_refused_by_the_config(three, field, value):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(three.twin, **{field: value})


def test_diverging_twin_keeps_last_good_gains(three, monkeypatch):
    rule = LaneRecoveryRule.for_scenario(three)
    original = twin_mod.TwinFlight.fly_slot
    budget = {"calls": 2 * 8}           # the plan before entry: 2 iterations x 8 slots; the sync's deduction fails

    def flaky(self, gains, on_guidance=None):
        budget["calls"] -= 1
        if budget["calls"] < 0:
            raise DivergenceError("twin diverged (injected)")
        return original(self, gains, on_guidance)

    monkeypatch.setattr(twin_mod.TwinFlight, "fly_slot", flaky)
    r = run_twin(three, "dt", seed=0, sync_every=4, slots=8, policy=rule)
    tw = r.extra["twin"]
    assert r.status == "ok"
    assert [f["slot"] for f in tw["failures"]] == [4] and "injected" in tw["failures"][0]["message"]
    plan = tw["deductions"][0]
    assert len(tw["deductions"]) == 1
    np.testing.assert_array_equal(r.gains, plan["gains"])                  # the physical flight kept the plan
    np.testing.assert_array_equal(tw["slots"]["power_w"], plan["p"])
    # failing before entry: the station gets the centreline's P, Ψ and the eVTOLs the initial gains
    budget["calls"] = 0
    r = run_twin(three, "dt", seed=0, sync_every=4, slots=8, policy=rule)
    tw = r.extra["twin"]
    assert [f["slot"] for f in tw["failures"]] == [0, 4]
    np.testing.assert_array_equal(r.gains, np.broadcast_to(three.gains(), (8, 3, 3)))
    assert np.all(np.isfinite(r.rates))


def test_scheduled_twin_plans_and_syncs_the_served_set(three):
    """Two antennas for three eVTOLs: the plan schedules every slot as the station does, the unserved fly at rate 0,
    and a delivery to an eVTOL the new plan leaves unserved waits for its next served slot (sync_delays)."""
    sc = three.with_sim(antennas=2)
    r = run_twin(sc, "dt", seed=0, sync_every=2, slots=8)
    tw = r.extra["twin"]
    served = r.rates > 0.0
    assert np.all(served.sum(axis=1) == 2)                               # two streams every slot
    assert np.all(np.any(served, axis=0))                                # nobody starves
    assert r.metrics["max_unserved_gap_slots"] >= 1
    assert r.metrics["served_fraction_per_evtol"] == pytest.approx(served.mean(axis=0).tolist())
    assert tw["totals"]["sync_delays"] == len(tw["sync_delays"]) >= 1
    for w in tw["sync_delays"]:                   # it waited until a slot of the plan that serves it
        assert w["delay_slots"] >= 1 and served[w["slot"], w["evtol"]] and not served[w["sync_slot"], w["evtol"]]
    again = run_twin(sc, "dt", seed=0, sync_every=2, slots=8)
    np.testing.assert_array_equal(again.rates, r.rates)
    full = run_twin(three, "dt", seed=0, sync_every=2, slots=4)         # antennas = count: nothing waits
    assert full.extra["twin"]["totals"]["sync_delays"] == 0
    assert full.metrics["served_fraction_per_evtol"] == [1.0, 1.0, 1.0]


def test_the_twins_predictions_draw_no_battery() -> None:
    from aam_mujoco.twin.evtol_twin import TwinFlight

    scenario = scenario_mod.load("three_obstacles")
    assert scenario.energy.enabled and TwinFlight(scenario).world.energy is None
