"""The "trail" formation (a column on the centreline), the appearing-obstacle batch parameter and the sweep grids."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from aam_mujoco.analysis.metrics import arrival
from aam_mujoco.batch import CaseSpace, GridError, load_grid, parse_grid
from aam_mujoco.batch.cases import apply_overrides
from aam_mujoco.flight.runner import run
from aam_mujoco.guidance.corridor import Corridor
from aam_mujoco.scenario import ScenarioError, load
from aam_mujoco.util.paths import scenarios_dir

ROOT = Path(__file__).resolve().parents[2]


def test_trail_lanes_are_the_centreline_and_members_enter_behind_each_other() -> None:
    assert np.array_equal(Corridor.lane_offsets(4, 45.0, "trail"), np.zeros((4, 2)))
    assert np.allclose(Corridor.entry_arc_lengths(4, 45.0, "trail"), [0.0, -45.0, -90.0, -135.0])
    # a bent corridor: the entries lie on the extended entry ray, k * spacing behind the start, the exits at the end
    c = Corridor([[0.0, 0.0, 100.0], [300.0, 400.0, 100.0], [900.0, 400.0, 150.0]], radius=100.0, corner_radius=50.0)
    entry, exit_ = c.entry_exit(3, 40.0, "trail")
    t0 = np.array([0.6, 0.8, 0.0])
    for k in range(3):
        assert np.allclose(entry[k], c.start - 40.0 * k * t0, atol=1e-9)
        assert np.allclose(exit_[k], c.end, atol=1e-9)
    cp = c.closest(entry)
    assert np.allclose(cp.deviation, 0.0, atol=1e-9)
    assert np.allclose(cp.s, [0.0, -40.0, -80.0], atol=1e-9)


def test_no_obstacles_trail_scenario_geometry() -> None:
    s = load("no_obstacles_trail")
    assert s.platoon.formation == "trail" and s.platoon.count == 3
    entry, exit_ = s.entry_exit()
    sp = s.platoon.spacing
    assert np.allclose(entry, [[-800.0 - k * sp, 0.0, 100.0] for k in range(3)])
    assert np.allclose(exit_, [[800.0, 0.0, 100.0]] * 3)
    assert np.allclose(s.lane_positions([0.0, 500.0])[:, :, 1:], [[0.0, 100.0]])   # every lane is the centreline


def test_trail_with_the_exit_target_is_refused() -> None:
    s = load("no_obstacles_trail")
    with pytest.raises(ScenarioError, match="fields.target.*lookahead"):
        s.replace(fields=s.fields.__class__(**{**s.fields.__dict__, "target": "exit"}))


def test_arrival_is_counted_per_member_of_the_column() -> None:
    """Three members 45 m apart on the centreline at 30 m/s: each arrives when it comes within the arrival radius of
    the shared exit point, i.e. 45 m / 30 m/s = 1.5 s after the one ahead (brute force over the samples)."""
    s = load("no_obstacles_trail")
    c = s.build_corridor()
    _, exits = s.entry_exit()
    times = np.arange(0.0, 70.0, 0.1)
    x = -800.0 + 30.0 * times[:, None] + s.entry_arc_lengths()[None, :]
    pos = np.stack([x, np.zeros_like(x), np.full_like(x, 100.0)], axis=2)
    arrived, index = arrival(times, pos, c, exits, s.platoon.arrival_radius)
    assert arrived.all()
    expected = [int(np.argmax(x[:, k] >= 800.0 - s.platoon.arrival_radius - 1e-9)) for k in range(3)]
    assert list(index) == expected
    assert np.allclose(np.diff(times[index]), 1.5, atol=0.11)
    # the last member stopped short of the exit: it alone has not arrived
    pos[:, 2, 0] = np.minimum(pos[:, 2, 0], 700.0)
    arrived, _ = arrival(times, pos, c, exits, s.platoon.arrival_radius)
    assert list(arrived) == [True, True, False]


def test_trail_flies_in_column_on_the_centreline() -> None:
    s = load("no_obstacles_trail")
    r = run(s, comm=False, slots=4)
    assert r.status == "ok" and r.metrics["collisions"] == 0
    c = s.build_corridor()
    cp = c.closest(r.positions.reshape(-1, 3))
    dev = cp.deviation.reshape(r.positions.shape[:2])
    along = cp.s.reshape(r.positions.shape[:2])
    assert dev.max() < 1.0                               # no lateral force on a column in calm air
    assert np.all(np.diff(along, axis=1) < -s.platoon.safety_separation)   # order kept, separated along the track


def test_appearing_obstacle_placement_and_parameter() -> None:
    s = load("three_obstacles")
    t = apply_overrides(s, {"obstacles.appearing": True, "obstacles.count": 3})
    assert len(t.obstacles) == len(s.obstacles) + 1
    ob = t.obstacles[-1]
    assert ob.appear_time == 16.0 and ob.radius == 50.0
    c = s.build_corridor()
    assert c.deviation(np.array(ob.position))[0] < 1e-9
    # brute force: the centreline point of the window farthest from the other obstacles' surfaces (1 m grid)
    grid = c.point_at(np.arange(33.0 * 16.0 + 300.0, c.length - 300.0 + 0.5))
    gaps = np.linalg.norm(grid[:, None] - s.obstacle_positions(16.0)[None], axis=2) - s.obstacle_radii()[None]
    assert np.allclose(ob.position, grid[np.argmax(gaps.min(axis=1))])
    assert apply_overrides(s, {"obstacles.appearing": False}).obstacles == s.obstacles
    one = apply_overrides(s, {"obstacles.appearing": True, "obstacles.count": 1})
    assert [o.name for o in one.obstacles] == ["sphere0", "appearing"]


def test_appearing_obstacle_refused_where_it_does_not_fit() -> None:
    s = load("no_obstacles")
    short = s.replace(corridor=s.corridor.__class__(points=((-300.0, 0.0, 100.0), (300.0, 0.0, 100.0))))
    with pytest.raises(ScenarioError, match="obstacles.appearing"):
        short.with_appearing_obstacle()


def test_dt_sweep_grids_load_and_the_parameter_is_typed() -> None:
    space = CaseSpace.from_module()
    levels = {"wind": 4, "gust": 4, "noise": 4, "appearing": 2, "obstacles": 2, "trail": 4}
    for factor, n in levels.items():
        grid = load_grid(scenarios_dir() / "grids" / f"dt_{factor}.toml", space)
        assert grid.schemes == ("dt", "predetermined", "no_comm") and grid.seeds == tuple(range(10))
        assert len(grid.cases()) == n * 3 * 10
    with pytest.raises(GridError, match="obstacles.appearing.*expected bool"):
        parse_grid({"scenarios": ["three_obstacles"], "schemes": ["dt"], "fixed": {"obstacles.appearing": 1}},
                   space)


def test_dt_sweep_levels_and_paired_differences() -> None:
    sys.path.insert(0, str(ROOT / "scripts"))
    import dt_sweep

    base = {**dt_sweep.BASE, "twin.sync_every": 10}

    def rec(scheme: str, seed: int, dev: float, scenario: str = "three_obstacles", **params: object) -> dict:
        case = {"scenario": scenario, "scheme": scheme, "seed": seed, "params": {**base, **params}}
        return {"case": case, "status": "ok", "result": {"metrics": {"mean_deviation_m": dev,
                                                                     "sum_rate_bps_hz": 1.0}}}

    cases = {}
    for seed, (d, p) in enumerate([(9.0, 10.0), (8.0, 10.0), (10.0, 10.0)]):
        cases[f"a{seed}"] = rec("dt", seed, d, **{"disturbances.wind_y": 10.0})
        cases[f"b{seed}"] = rec("predetermined", seed, p, **{"disturbances.wind_y": 10.0})
        cases[f"c{seed}"] = rec("dt", seed, 5.0)
    rows = dt_sweep.summary_rows(cases)
    wind = {r["level"]: r for r in rows if r["factor"] == "wind"}
    assert set(wind) == {2.0, 10.0} and wind[2.0]["base"]
    diff = wind[10.0]["mean_deviation_m"]["dt_minus_predetermined"]
    assert diff["n"] == 3 and diff["mean"] == pytest.approx(-1.0)
    assert diff["relative"] == pytest.approx(-0.1)
    assert wind[2.0]["mean_deviation_m"]["dt"]["mean"] == pytest.approx(5.0)
    assert dt_sweep.level_of({"scenario": "five_obstacles", "params": base}) == ("obstacles", "five_obstacles")
    two = {**base, "disturbances.wind_y": 5.0, "disturbances.gust_std": 0.0}
    assert dt_sweep.level_of({"scenario": "three_obstacles", "params": two}) is None


def test_train_policies_selection_rule() -> None:
    sys.path.insert(0, str(ROOT / "scripts"))
    import train_policies

    scores = {0: {"contacts": 0, "mean_deviation_m": 5.0}, 1: {"contacts": 1, "mean_deviation_m": 1.0},
              2: {"contacts": 0, "mean_deviation_m": 4.0}}
    assert train_policies.choose(scores) == 2          # a contact disqualifies the lowest deviation
    assert train_policies.choose({1: scores[1], 3: {"contacts": 2, "mean_deviation_m": 0.5}}) == 1
