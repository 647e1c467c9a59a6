"""Flight metrics against hand-computed small cases."""

from __future__ import annotations

from collections import namedtuple

import numpy as np
import pytest

from aam_mujoco.analysis.metrics import flight_metrics, rate_metrics
from aam_mujoco.guidance.corridor import Corridor

COR = Corridor([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]], 10.0)
EXITS = np.array([[100.0, -5.0, 0.0], [100.0, 5.0, 0.0]])


def series():
    """Two eVTOLs, 5 samples 1 s apart."""
    times = np.arange(5.0)
    a = [[-5, -5, 0], [20, -5, 0], [45, -12, 0], [70, -5, 0], [95, -5, 0]]     # one sample outside (12 > 10)
    b = [[0, 5, 0], [30, 5, 0], [60, 5, 0], [90, 5, 0], [120, 3, 0]]          # crosses the exit plane
    pos = np.stack([np.array(a, float), np.array(b, float)], axis=1)         # (T, M, 3)
    return times, pos


def test_flight_metrics_hand_computed():
    times, pos = series()
    obs_pos = np.array([[50.0, 30.0, 0.0], [50.0, 6.0, 0.0]])
    radii = np.array([10.0, 1.0])
    active = np.zeros((5, 2), dtype=bool)
    active[:, 0] = True
    active[3:, 1] = True                                # the close one appears at t = 3 s
    Event = namedtuple("Event", "time vehicle other")
    events = [Event(1.0, 0, "obstacle0"), (2.0, 1, "evtol0"), {"time": 3.0, "vehicle": 1, "other": "ground"}]
    m = flight_metrics(times, pos, COR, EXITS, np.broadcast_to(obs_pos, (5, 2, 3)), radii, active, events,
                       dt=1.0, arrival_radius=6.0)
    clean = flight_metrics(times, pos, COR, EXITS, np.broadcast_to(obs_pos, (5, 2, 3)), radii, active, [],
                           dt=1.0, arrival_radius=6.0, safety_separation=15.0,
                           corrections=[[0, 0], [0.5, 0], [0, 0], [0, 1.5], [0, 0]],
                           fallbacks=[[0, 0], [0, 0], [0, 0], [0, 1], [0, 0]])
    # a reaches its exit at t=4 (|(95,-5)-(100,-5)| = 5 <= 6); b crosses the exit plane at t=4 (s = 120 >= 100)
    assert clean["arrived"] == [True, True]
    assert clean["arrival_time_s"] == [4.0, 4.0]
    # ... but both touched something (a an obstacle, b the ground and a), so neither has arrived
    assert m["arrived"] == [False, False]
    assert m["arrival_time_s"] == [None, None]
    assert m["contacts"] == [{"time_s": 1.0, "evtol": 0, "other": "obstacle0", "closing_speed_mps": 0.0},
                             {"time_s": 2.0, "evtol": 1, "other": "evtol0", "closing_speed_mps": 0.0},
                             {"time_s": 3.0, "evtol": 1, "other": "ground", "closing_speed_mps": 0.0}]
    # below 15 m at t = 0 (11.2 m) and t = 1 (14.1 m): one episode of 2 samples
    assert clean["losses_of_separation"] == [{"time_s": 0.0, "pair": [0, 1],
                                              "min_separation_m": pytest.approx(np.sqrt(125.0))}]
    assert clean["loss_of_separation_s"] == 2.0 and m["losses_of_separation"] == []
    assert clean["filter_active_fraction"] == pytest.approx(0.2)
    assert clean["filter_mean_correction_mps2"] == pytest.approx(0.2)
    assert clean["filter_fallbacks"] == 1 and m["filter_active_fraction"] is None
    # deviations up to arrival: a: 5,5,12,5,5  b: 5,5,5,5,3
    assert m["mean_deviation_m"] == pytest.approx((5 + 5 + 12 + 5 + 5 + 5 + 5 + 5 + 5 + 3) / 10)
    assert m["max_deviation_m"] == pytest.approx(12.0)
    # outside before arrival: a at t=0 (before the entry plane) and t=2 (12 m off): 2 samples of 1 s
    assert m["time_outside_corridor_s"] == pytest.approx(2.0)
    # a-b distances: sqrt(25+100), sqrt(100+100), sqrt(225+289), sqrt(400+100), sqrt(625+64)
    assert m["min_separation_m"] == pytest.approx(np.sqrt(125.0))
    # obstacle 0: centre (50,30), radius 10, always active: closest is b at t=2, (60,5)
    c0 = min(np.hypot(60 - 50, 5 - 30), np.hypot(45 - 50, -12 - 30)) - 10.0
    # obstacle 1: centre (50,6), radius 1, active from t=3 only (a at t=2 would be closer): closest is a at t=3
    c1 = min(np.hypot(90 - 50, 5 - 6), np.hypot(70 - 50, -5 - 6), np.hypot(95 - 50, -11), np.hypot(70, 3)) - 1.0
    assert m["min_obstacle_clearance_m"] == pytest.approx(min(c0, c1))
    assert m["min_obstacle_clearance_per_obstacle_m"] == [pytest.approx(c0), pytest.approx(c1)]
    assert m["collisions"] == 3
    assert m["collisions_per_evtol"] == [1, 2]
    la = 25 + np.hypot(25, 7) + np.hypot(25, 7) + 25
    assert m["path_length_m"] == [pytest.approx(la), pytest.approx(30 * 3 + np.hypot(30, 2))]
    assert m["max_speed_mps"] == pytest.approx(np.hypot(30, 2))
    assert "sum_rate_bps_hz" not in m and "total_rate_bps_hz" not in m


def test_not_arrived_and_absent_quantities():
    times = np.arange(3.0)
    pos = np.array([[[0, 0, 0]], [[10, 0, 0]], [[20, 30, 0]]], float)     # one eVTOL, leaves through the wall
    m = flight_metrics(times, pos, COR, EXITS[:1], np.zeros((0, 3)), np.zeros(0), None, [], dt=0.5)
    assert m["arrived"] == [False]
    assert m["arrival_time_s"] == [None]
    assert m["time_outside_corridor_s"] == pytest.approx(0.5)
    assert m["min_separation_m"] is None
    assert m["min_obstacle_clearance_m"] is None
    assert m["collisions"] == 0


def test_rates():
    rates = np.array([[1.0, 2.0, 3.0], [0.5, 0.5, 0.0]])
    r = rate_metrics(rates)
    assert r["sum_rate_bps_hz"] == pytest.approx((6.0 + 1.0) / 2)
    assert r["total_rate_bps_hz"] == pytest.approx(7.0)
    assert r["rate_per_evtol_bps_hz"] == [pytest.approx(0.75), pytest.approx(1.25), pytest.approx(1.5)]
    assert r["min_rate_bps_hz"] == 0.0
    times, pos = series()
    m = flight_metrics(times, pos, COR, EXITS, np.zeros((0, 3)), np.zeros(0), None, [], dt=1.0, rates=rates)
    assert m["sum_rate_bps_hz"] == pytest.approx(3.5)


def test_scheduled_rates_served_fraction_and_gaps():
    served = np.array([[1, 0, 1], [0, 0, 1], [0, 1, 1], [0, 0, 1], [1, 0, 0]], dtype=bool)
    rates = np.where(served, 2.0, 0.0)
    r = rate_metrics(rates, served)
    assert r["served_fraction_per_evtol"] == [0.4, 0.2, 0.8]
    assert r["max_unserved_gap_slots"] == 3                      # eVTOL 0: slots 1-3 (eVTOL 1: 0-1, 3-4)
    assert r["min_mean_rate_bps_hz"] == pytest.approx(0.4)       # eVTOL 1: 2.0 in one slot of five
    assert r["min_rate_bps_hz"] == 0.0
    every = rate_metrics(rates)                                   # no mask: every eVTOL served every slot
    assert every["served_fraction_per_evtol"] == [1.0, 1.0, 1.0] and every["max_unserved_gap_slots"] == 0
    with pytest.raises(ValueError, match="served: expected shape"):
        rate_metrics(rates, served[:2])


def test_bad_input():
    times, pos = series()
    with pytest.raises(ValueError, match="positions"):
        flight_metrics(times, pos[0], COR, EXITS, np.zeros((0, 3)), np.zeros(0), None, [], dt=1.0)
    with pytest.raises(ValueError, match="times"):
        flight_metrics(times[:3], pos, COR, EXITS, np.zeros((0, 3)), np.zeros(0), None, [], dt=1.0)
    with pytest.raises(ValueError, match="dt"):
        flight_metrics(times, pos, COR, EXITS, np.zeros((0, 3)), np.zeros(0), None, [], dt=0.0)
    with pytest.raises(ValueError, match="obstacle_positions"):
        flight_metrics(times, pos, COR, EXITS, np.zeros((4, 1, 3)), np.ones(1), None, [], dt=1.0)
    with pytest.raises(ValueError, match="rates"):
        rate_metrics(np.ones(3))


def test_min_separation_row_by_row_equals_the_direct_minimum():
    """The pairs taken one eVTOL's row at a time give the very same minimum as one (T, pairs, 3) array."""
    import aam_mujoco.analysis.metrics as metrics_module

    rng = np.random.default_rng(5)
    p = rng.normal(size=(50, 12, 3)) * 40.0
    i, j = np.triu_indices(12, k=1)
    direct = float(np.min(np.linalg.norm(p[:, i] - p[:, j], axis=2)))
    assert metrics_module.min_separation(p) == direct
