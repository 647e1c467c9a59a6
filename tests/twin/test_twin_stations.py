"""The digital twin with several stations: the multi-station plan, each eVTOL synced through its serving station's
link (against each station's channel alone), and the syncs lost at a handover the plan did not foresee."""

from __future__ import annotations

import dataclasses
import types

import numpy as np
import pytest

from aam_mujoco.comm import SimChannel, SimConfig
from aam_mujoco.twin import run_twin
from aam_mujoco.twin.sim_twin import StationsTwin, lost_at_handover

IDENTICAL_PHYSICS_BOUND_M = 1e-6   # as test_twin.py: twin and physical flight agree to rounding


@pytest.fixture(scope="module")
def two(three):
    """three_obstacles with two stations 700 m apart (the platoon crosses their boundary at about slot 7)."""
    table = {k: v for k, v in three.sim_table.items() if k != "station"}
    table["stations"] = [[-700.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    return dataclasses.replace(three, sim=SimConfig.from_scenario(table), sim_table=types.MappingProxyType(table))


def test_each_evtol_syncs_through_its_serving_station(two):
    r = run_twin(two, "dt", seed=0, sync_every=3, slots=12)
    tw = r.extra["twin"]
    assert float(tw["slots"]["deduction_error_m"].max()) < IDENTICAL_PHYSICS_BOUND_M
    assert r.serving_station.shape == (12, 3) and r.metrics["handovers"] == [1, 1, 1]
    assert tw["totals"]["syncs_lost_at_handover"] == 0 and tw["totals"]["reports_dropped"] == 0
    theta, power = tw["slots"]["theta_rad"], tw["slots"]["power_w"]   # the plan delivered at n: (n, S, L, K), (n, M)
    q = tw["slots"]["actual_positions"]
    syncs = [s for s in tw["syncs"] if s["kind"] == "sync"]
    assert [s["slot"] for s in syncs] == [3, 6, 9]
    for s in syncs:
        n, serving = s["slot"], np.asarray(s["serving_station"])
        assert s["planned_station"] == s["serving_station"]                    # the plan foresaw the handover
        for st in range(2):
            mem = np.flatnonzero(serving == st)
            if mem.size:
                ch = SimChannel(two.sim.at_station(st, mem.size))            # the station alone: no interference
                want = ch.rates(theta[n, st][None], power[n, mem][None], q[n, mem][None])[0]
                np.testing.assert_allclose(np.asarray(s["delivery_rates"])[mem], want, rtol=1e-12)
    assert syncs[-1]["serving_station"] == [1, 1, 1]
    # the per-slot rates are the planned stations' streams: station 1 serves everyone after the handover
    np.testing.assert_array_equal(r.serving_station[-1], [1, 1, 1])
    assert np.all(r.rates > 0.1)


def test_a_plan_that_misses_the_handover_loses_those_syncs(two, monkeypatch):
    def stay(self, positions, serving0):     # a twin blind to the second station: it plans station 0 throughout
        return np.zeros(np.shape(positions)[:2], dtype=int)

    monkeypatch.setattr(StationsTwin, "associate", stay)
    r = run_twin(two, "dt", seed=0, sync_every=3, slots=12)
    tw = r.extra["twin"]
    after = [s for s in tw["syncs"] if s["kind"] == "sync" and s["slot"] == 9][0]
    assert after["serving_station"] == [1, 1, 1] and after["planned_station"] == [0, 0, 0]
    assert after["report_lost_at_handover"] == [0, 1, 2] and after["delivery_lost_at_handover"] == [0, 1, 2]
    counted = sum(len(s.get("report_lost_at_handover", [])) + len(s.get("delivery_lost_at_handover", []))
                  for s in tw["syncs"])
    assert tw["totals"]["syncs_lost_at_handover"] == counted >= 6
    assert np.all(r.rates[-1] == 0.0)       # the planned station transmits to eVTOLs listening to another


def test_lost_at_handover_counts_undelivered_messages_of_moved_evtols():
    delivered = np.array([False, False, True, False])
    planned, actual, previous = np.array([0, 1, 1, 0]), np.array([0, 0, 1, 0]), np.array([1, 0, 1, 0])
    assert lost_at_handover(delivered, planned, actual, previous).tolist() == [True, True, False, False]
    assert lost_at_handover(delivered, planned, actual, None).tolist() == [False, True, False, False]
