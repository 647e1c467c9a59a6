"""Several stations: the association against brute force over stations, its hysteresis on a boundary, each
station serving only its own eVTOLs (no inter-station interference), the one-station form, the [sim] refusals."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from aam_mujoco.analysis.metrics import handover_metrics
from aam_mujoco.comm import SimChannel, SimConfig, Station, StationNetwork, associate, make_station
from aam_mujoco.comm.network import link_gains
from aam_mujoco.scenario import load
from aam_mujoco.scenario.errors import ScenarioError

ROOT = Path(__file__).resolve().parents[2]


def _brute_gain_db(cfg: SimConfig, s: int, q: np.ndarray) -> np.ndarray:
    """Mean |h|² over the last layer's atoms of station s's LoS downlink (SimChannel), in dB, per eVTOL."""
    ch = SimChannel(cfg.at_station(s, antennas=q.shape[0]))
    h = ch.downlink(q[None])[0]                                  # (M, K)
    return 10.0 * np.log10((np.abs(h) ** 2).mean(axis=1) * (cfg.rician + 1.0) / cfg.rician)


def test_association_equals_brute_force_over_stations():
    rng = np.random.default_rng(3)
    for trial in range(20):
        s_count, m = int(rng.integers(2, 6)), int(rng.integers(1, 7))
        pts = [tuple(float(x) for x in rng.uniform(-3000, 3000, 3) * (1, 1, 0.01)) for _ in range(s_count)]
        cfg = SimConfig(stations=tuple(pts), antennas=m, handover_margin=10 ** (trial % 7 / 10))
        q = rng.uniform(-3000, 3000, (m, 3)) * (1, 1, 0.05) + (0, 0, 100)
        prev = rng.integers(0, s_count, m)
        db = np.array([_brute_gain_db(cfg, s, q) for s in range(s_count)])    # (S, M)
        margin_db = 10 * math.log10(cfg.handover_margin)
        want_first = [int(np.argmax(db[:, j])) for j in range(m)]
        want = [want_first[j] if db[want_first[j], j] > db[prev[j], j] + margin_db + 1e-9 else int(prev[j])
                for j in range(m)]
        g = link_gains(np.asarray(cfg.station_points), q, cfg)
        assert associate(g, None, cfg.handover_margin).tolist() == want_first
        assert associate(g, prev, cfg.handover_margin).tolist() == want


def test_hysteresis_holds_an_evtol_on_a_boundary_with_noisy_positions():
    rng = np.random.default_rng(0)
    pts = np.array([[-1000.0, 0.0, 0.0], [1000.0, 0.0, 0.0]])
    q = np.zeros((200, 1, 3)) + (0.0, 0.0, 100.0)
    q[:, 0, 0] = rng.normal(0.0, 30.0, 200)                     # 30 m of GNSS noise across the midpoint
    cfg = SimConfig(stations=tuple(map(tuple, pts)), antennas=1)

    def series(margin: float) -> np.ndarray:
        serving, out = None, []
        for n in range(200):
            serving = associate(link_gains(pts, q[n], cfg), serving, margin)
            out.append(serving.copy())
        return np.asarray(out)

    assert handover_metrics(series(cfg.handover_margin))["handovers"] == [0]      # 3 dB: no ping-pong
    assert handover_metrics(series(1.0))["handovers"][0] > 50                    # 0 dB: it ping-pongs


def test_each_station_serves_only_its_own_evtols_without_interference():
    pts = ((-2000.0, 0.0, 0.0), (2000.0, 0.0, 0.0))
    cfg = SimConfig(stations=pts, antennas=3, p_total=0.01, rho0=1e-3, noise=1e-12)
    q = np.array([[-1900, 0, 100], [1950, 30, 100], [-2050, -30, 100], [2100, 0, 100], [-1980, 60, 100]], float)
    net = StationNetwork(cfg, seed=5)
    rates, power, theta = net.serve(q)
    assert net.serving.tolist() == [0, 1, 0, 1, 0]
    for s in range(2):
        members = np.flatnonzero(net.serving == s)
        alone = Station(cfg.at_station(s, min(3, members.size)), net.seeds[s])
        r, p, th = alone.serve(q[members])
        np.testing.assert_array_equal(rates[members], r)                       # nobody else's interference
        np.testing.assert_array_equal(power[members], p)
        np.testing.assert_array_equal(theta[s], th)
        assert power[members].sum() == pytest.approx(cfg.p_total)              # its own power budget
    r2, _, _ = net.serve(q + (5.0, 0.0, 0.0))                                  # warm-started second slot
    assert np.all(r2 > 0) and net.served.all()


def test_a_station_schedules_its_own_evtols_when_they_outnumber_its_antennas():
    cfg = SimConfig(stations=((0.0, 0.0, 0.0), (3000.0, 0.0, 0.0)), antennas=2)
    q = np.array([[10, 0, 100], [-20, 30, 100], [40, -30, 100], [3000, 0, 100]], float)
    net = StationNetwork(cfg, seed=1)
    for _ in range(4):
        rates, power, _ = net.serve(q)
        assert net.served[:3].sum() == 2 and net.served[3]                     # 2 streams for 3; 1 for 1
        assert np.all((rates > 0) == net.served)
        assert power[:3].sum() == pytest.approx(cfg.p_total) and power[3] == pytest.approx(cfg.p_total)


def test_one_station_is_todays_station():
    assert type(make_station(SimConfig(), 0)) is Station
    one = SimConfig.from_scenario({"stations": [[5.0, 0.0, 0.0]]})
    assert one.station == (5.0, 0.0, 0.0) and type(make_station(one, 0)) is Station
    q = np.array([[100.0, 0.0, 100.0], [130.0, 0.0, 100.0], [160.0, 0.0, 100.0]])
    a = make_station(one, 3).serve(q)
    b = Station(SimConfig(station=(5.0, 0.0, 0.0)), 3).serve(q)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize(("table", "words"), [
    ({"station": [0, 0, 0], "stations": [[1, 0, 0]]}, "station, stations: give one of them"),
    ({"stations": []}, "stations: must be a list of 1 to 100 points"),
    ({"stations": [[0, 0, 0]] * 101}, "stations: must be a list of at most 100 points"),
    ({"stations": [[0, 0, 0], [0, 0, 0]]}, "stations: the stations must be at distinct points"),
    ({"stations": [[0, 0, 2e6]]}, "stations: must be a 3-vector [x, y, z] of finite numbers in metres"),
    ({"handover_margin_db": 21.0}, "handover_margin_db: must be in [0, 20]"),
    ({"handover_margin_db": -1.0}, "handover_margin_db: must be in [0, 20]"),
])
def test_refusals_are_one_line(table: dict, words: str):
    with pytest.raises(ValueError) as exc:
        SimConfig.from_scenario(table)
    assert str(exc.value).startswith(words) and "\n" not in str(exc.value)


def test_a_scenario_giving_both_is_refused_naming_file_and_field(tmp_path: Path):
    text = (ROOT / "scenarios" / "no_obstacles.toml").read_text()
    bad = tmp_path / "both.toml"
    bad.write_text(text.replace("station = [0.0, 0.0, 0.0]", "station = [0.0, 0.0, 0.0]\nstations = [[1.0, 0, 0]]"))
    with pytest.raises(ScenarioError) as exc:
        load(bad)
    assert str(exc.value).startswith(f"{bad}: [sim] station, stations: give one of them")
    good = tmp_path / "two.toml"
    good.write_text(text.replace("station = [0.0, 0.0, 0.0]", "stations = [[0.0, 0, 0], [1500.0, 0, 0]]\n"
                                 "handover_margin_db = 6.0"))
    sim = load(good).sim
    assert sim.station_points == ((0.0, 0.0, 0.0), (1500.0, 0.0, 0.0))
    assert sim.handover_margin == pytest.approx(10 ** 0.6)


def test_handover_metrics_count_changes_per_evtol():
    serving = np.array([[0, 1], [0, 1], [1, 1], [1, 0], [2, 0]])
    out = handover_metrics(serving, 3)
    assert out["handovers"] == [2, 1] and out["station_share"] == pytest.approx([0.4, 0.5, 0.1])
