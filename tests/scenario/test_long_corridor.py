"""The shipped long_corridor: three stations along 5 km with one turn, flown whole (80 slots, a few seconds): every
eVTOL served along the whole corridor, handovers where the stations' coverage crosses, no ping-pong; its world
draws every station and its video marks the serving station."""

from __future__ import annotations

import re

import numpy as np
import pytest

from aam_mujoco.analysis.coverage import coverage_crossings, coverage_summary
from aam_mujoco.comm.network import link_gains
from aam_mujoco.flight.runner import run
from aam_mujoco.flight.step import Flight
from aam_mujoco.scenario import load

MIN_RATE_BPS_HZ = 0.1      # the aim: mean rate per eVTOL in every fifth of the corridor
MAX_PER_BOUNDARY = 2       # ... and no more than two handovers per eVTOL per station boundary
HANDOVER_WINDOW_M = 600.0  # a 3 dB margin moves the handover past the crossing: measured 145-250 m (slots of 66 m)


@pytest.fixture(scope="module")
def flown():
    sc = load("long_corridor")
    r = run(sc)
    c = sc.build_corridor()
    q = r.slot_positions[:-1]
    arc = c.closest(q.reshape(-1, 3)).s.reshape(q.shape[:2])
    along = np.linspace(0.0, c.length, 1001)
    crossings = coverage_crossings(link_gains(np.asarray(sc.sim.station_points), c.sample(1001), sc.sim), along)
    return sc, r, coverage_summary(arc, r.rates, r.serving_station, c.length, crossings)


def test_the_scenario_is_a_long_corridor_with_three_stations(flown):
    sc, r, _ = flown
    assert 4500.0 < sc.build_corridor().length < 5500.0 and sc.time.slots == 80
    assert len(sc.sim.station_points) == 3 and sc.platoon.count == 6 and len(sc.obstacles) == 3
    assert r.status == "ok" and all(r.metrics["arrived"])
    assert r.station_positions.shape == (3, 3) and r.serving_station.shape == (80, 6)


def test_every_evtol_is_served_along_the_whole_corridor(flown):
    _, _, h = flown
    assert len(h["min_rate_by_part_bps_hz"]) == 5
    assert min(h["min_rate_by_part_bps_hz"]) >= MIN_RATE_BPS_HZ


def test_handovers_happen_where_coverage_crosses_without_ping_pong(flown):
    _, r, h = flown
    assert [c["stations"] for c in h["coverage_crossings"]] == [(0, 1), (1, 2)]
    assert h["max_handovers_per_boundary"] <= MAX_PER_BOUNDARY
    assert r.metrics["handovers"] == [2] * 6                   # each eVTOL: 0 -> 1 -> 2
    at = {c["stations"]: c["arc_m"] for c in h["coverage_crossings"]}
    for ho in h["handovers"]:
        crossing = at[(min(ho["from"], ho["to"]), max(ho["from"], ho["to"]))]
        assert 0.0 <= ho["arc_m"] - crossing <= HANDOVER_WINDOW_M    # after the crossing, within the margin


def test_the_report_lists_handovers_station_shares_and_served_fractions(flown):
    _, r, _ = flown
    rows = dict(re.split(r"\s{2,}", line, maxsplit=1) for line in r.summary().splitlines())
    m = r.metrics
    assert rows["handovers"].split() == [str(h) for h in m["handovers"]]
    shares = re.findall(r"S(\d+): (\d+) %", rows["station share"])
    assert [int(k) for k, _ in shares] == [0, 1, 2]
    np.testing.assert_allclose([float(x) for _, x in shares], 100 * np.asarray(m["station_share"]), atol=0.5)
    served = (r.rates > 0.0).mean(axis=0)                       # 2 antennas per station: some slots unserved
    assert rows["served fraction"].split()[:6] == [f"{x:.2f}" for x in served]

def test_the_world_draws_every_station():
    flight = Flight(load("long_corridor"), visual=True)
    names = {flight.world.model.geom(g).name for g in range(flight.world.model.ngeom)}
    assert {"station/beacon", "station1/beacon", "station2/beacon"} <= names


def test_the_video_marks_the_serving_station():
    from aam_mujoco.viz.render import Renderer, RenderOptions

    flight = Flight(load("long_corridor"), visual=True)
    world = flight.world
    with Renderer(world.model, world.data, RenderOptions(width=320, height=180), world.vehicle_body_ids) as rnd:
        plain = rnd.render().astype(int)
        tops = rnd._station_tops()
        marked = rnd.render(serving=np.zeros(6, dtype=int)).astype(int)
    np.testing.assert_allclose(tops, np.asarray(flight.scenario.sim.station_points) + [0, 0, tops[0, 2]])
    changed = np.abs(marked - plain).max(axis=2) > 40
    assert changed.sum() > 200                                   # the lines to station 0 and the "S0" labels
