"""Scenario loading and validation, and every shipped scenario flown to the end by the point-mass model."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

from aam_mujoco import scenario as S
from aam_mujoco.util.paths import scenarios_dir
from tests.helpers.pointmass import fly

SHIPPED = ("no_obstacles", "three_obstacles", "five_obstacles", "curved", "appearing_obstacle", "long_corridor")
LONG = {"long_corridor": (80, 6)}   # (slots, eVTOLs) of the shipped scenarios that are not 30 slots of 3
MINIMAL = '''
name = "t"
[corridor]
points = [[-800.0, 0.0, 100.0], [800.0, 0.0, 100.0]]
radius = 150.0
'''


def write(tmp_path: Path, text: str, name: str = "bad.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def expect_error(tmp_path: Path, text: str, *fragments: str) -> str:
    path = write(tmp_path, text)
    with pytest.raises(S.ScenarioError) as info:
        S.load(path, with_sim=False)
    msg = str(info.value)
    assert str(path) in msg, msg
    for frag in fragments:
        assert frag in msg, (frag, msg)
    return msg


# ---------------------------------------------------------------------------------------------------- loading
def test_all_shipped_present_and_valid():
    assert set(SHIPPED) <= set(S.shipped())
    for name in S.shipped():
        scn = S.load(name, with_sim=False)
        assert scn.name == name and scn.description
        slots, count = LONG.get(name, (30, 3))
        assert scn.time.slots == slots and scn.time.duration_s == pytest.approx(2.0 * slots)
        assert scn.platoon.count == count
        assert all(o.radius == 50.0 for o in scn.obstacles)
        cor = scn.build_corridor()
        assert cor.radius == 150.0
        entry, exit_ = scn.entry_exit()
        ahead = scn.entry_arc_lengths() >= 0.0          # a trail's followers start behind the entry plane, on its ray
        assert np.all(cor.inside(entry[ahead])) and np.all(cor.inside(exit_))
        np.testing.assert_allclose(cor.closest(entry[~ahead]).s, scn.entry_arc_lengths()[~ahead], atol=1e-9)
        # the corridor passes within 100-200 m of every ATCo station
        for station in np.asarray(scn.sim_table.get("stations", [scn.sim_table.get("station", (0.0, 0.0, 0.0))]),
                                  dtype=float):
            assert 90.0 <= np.min(np.linalg.norm(cor.sample(2000) - station, axis=1)) <= 200.0
        np.testing.assert_allclose(np.linalg.norm(scn.initial_velocities(), axis=1), scn.platoon.entry_speed)
        assert scn.gains().shape == (count, 3)


def test_shipped_blocking_obstacles():
    for name in ("three_obstacles", "five_obstacles"):
        scn = S.load(name, with_sim=False)
        cor = scn.build_corridor()
        centres = scn.obstacle_positions(0.0)
        on_centreline = cor.deviation(centres) < scn.obstacle_radii()
        assert np.count_nonzero(on_centreline) >= 3


def test_sim_table_validated_by_simconfig(tmp_path):
    comm = pytest.importorskip("aam_mujoco.comm")
    scn = S.load("three_obstacles")
    assert isinstance(scn.sim, comm.SimConfig)
    assert scn.sim.antennas == 3
    path = write(tmp_path, MINIMAL + "[sim]\nlayers = 5\nbogus = 1\n")
    with pytest.raises(S.ScenarioError, match=r"bad\.toml: \[sim\] .*bogus"):
        S.load(path)
    path = write(tmp_path, MINIMAL + "[sim]\nantennas = 4\n")
    with pytest.raises(S.ScenarioError, match=r"\[sim\]\.antennas: must be <= platoon.count \(3\)"):
        S.load(path)
    path = write(tmp_path, MINIMAL + "[sim]\nantennas = 2\n")      # fewer streams than eVTOLs: scheduled
    assert S.load(path).sim.antennas == 2


def test_defaults_and_replace():
    scn = S.from_dict(S.tomllib.loads(MINIMAL), source="mem.toml", with_sim=False)
    assert scn.time.steps_per_slot == 400 and scn.time.steps_per_guidance == 10
    assert scn.fields.target == "lookahead"
    wide = scn.replace(seed=3)
    assert wide.seed == 3 and wide.corridor == scn.corridor
    with pytest.raises(S.ScenarioError, match="platoon.spacing"):
        scn.replace(platoon=S.PlatoonConfig(spacing=200.0))


def test_per_evtol_gains(tmp_path):
    path = write(tmp_path, MINIMAL + "[fields]\ninitial_gains = [[1.0, 1.0, 1.0], [0.5, 2.0, 1.0], [1, 1, 1]]\n",
                 "ok.toml")
    np.testing.assert_allclose(S.load(path, with_sim=False).gains()[1], [0.5, 2.0, 1.0])


def test_obstacle_motion():
    lin = S.ObstacleConfig(radius=5.0, position=(0.0, 0.0, 100.0), velocity=(2.0, 0.0, -1.0), appear_time=3.0)
    np.testing.assert_allclose(lin.position_at(4.0), [8.0, 0.0, 96.0])
    assert not lin.active_at(2.9) and lin.active_at(3.0)
    loop = S.ObstacleConfig(radius=5.0, position=(0.0, 0.0, 0.0), waypoints=((0, 0, 0), (10, 0, 0), (10, 10, 0)),
                            speed=2.0)
    np.testing.assert_allclose(loop.position_at(2.5), [5.0, 0.0, 0.0])
    np.testing.assert_allclose(loop.position_at(7.5), [10.0, 5.0, 0.0])
    period = (20.0 + np.sqrt(200.0)) / 2.0                    # closed loop: back to the first waypoint
    np.testing.assert_allclose(loop.position_at(period + 2.5), [5.0, 0.0, 0.0], atol=1e-9)


# ---------------------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(("extra", "fragments"), [
    ("bogus = 1\n", ("bogus", "unknown key", "allowed keys", "corridor")),
    ("[platoon]\nspcing = 10.0\n", ("platoon.spcing", "unknown key", "allowed keys", "spacing")),
    ("[time]\nslots = 0\n", ("time.slots", ">= 1")),
    ("[time]\nslots = -3\n", ("time.slots", ">= 1")),
    ("[time]\nslots = \"30\"\n", ("time.slots", "integer")),
    ("[time]\nslots = 30.0\n", ("time.slots", "integer")),
    ("[time]\nslot_s = 0.0\n", ("time.slot_s", "> 0")),
    ("[time]\nguidance_hz = 30.0\n", ("time.guidance_hz", "physics_dt")),
    ("[platoon]\ncount = 2.5\n", ("platoon.count", "integer")),
    ("[platoon]\nspacing = 200.0\n", ("platoon.spacing", "outside the corridor radius")),
    ("[platoon]\nspacing = 10.0\n", ("platoon.spacing", "safety_separation")),
    ("[platoon]\nformation = \"diamond\"\n", ("platoon.formation", "'line'", "'triangle'")),
    ("[platoon]\nentry_speed = 60.0\n", ("platoon.entry_speed", "v_max")),
    ("[fields]\nd_com = 900.0\n", ("fields.d_com", "d_max")),
    ("[fields]\ntarget = \"moon\"\n", ("fields.target", "lookahead", "exit")),
    ("[fields]\nk_tar = 1.0\n", ("fields.k_tar", "unknown key", "initial_gains")),
    ("[fields]\ninitial_gains = [1.0, 1.0]\n", ("fields.initial_gains",)),
    ("[fields]\ninitial_gains = [1.0, -1.0, 1.0]\n", ("fields.initial_gains", "> 0")),
    ("[[obstacles]]\nposition = [0.0, 0.0, 100.0]\nradius = 50.0\n[[obstacles]]\nposition = [0.0, 0.0, 100.0]\n"
     "radius = 50.0\n[[obstacles]]\nposition = [0.0, 0.0, 100.0]\nradius = -5.0\n",
     ("obstacles[2].radius", "> 0")),
    ("[[obstacles]]\nposition = [0.0, 0.0, 100.0]\nradius = \"big\"\n", ("obstacles[0].radius", "number")),
    ("[[obstacles]]\nradius = 50.0\n", ("obstacles[0].position", "missing")),
    ("[[obstacles]]\nposition = [0.0, 0.0]\nradius = 5.0\n", ("obstacles[0].position", "3 numbers")),
    ("[[obstacles]]\nposition = [1.0, 0.0, 100.0]\nradius = 5.0\ncolour = \"red\"\n",
     ("obstacles[0].colour", "allowed keys", "appear_time")),
    ("[[obstacles]]\nposition = [-790.0, 0.0, 100.0]\nradius = 50.0\n",
     ("obstacles[0].position", "entry point", "safety_separation")),
    ("[[obstacles]]\nposition = [800.0, 0.0, 100.0]\nradius = 30.0\n", ("obstacles[0].position", "exit point")),
    ("[[obstacles]]\nposition = [0.0, 0.0, 100.0]\nradius = 5.0\nappear_time = -1.0\n",
     ("obstacles[0].appear_time", ">= 0")),
    ("[[obstacles]]\nwaypoints = [[0.0, 0.0, 100.0], [10.0, 0.0, 100.0]]\nradius = 5.0\n",
     ("obstacles[0].speed", "> 0")),
    ("[[obstacles]]\nposition = [0.0, 0.0, 100.0]\nradius = 5.0\nname = \"tower\"\n[[obstacles]]\n"
     "position = [0.0, 60.0, 100.0]\nradius = 5.0\nname = \"tower\"\n", ("obstacles[1].name", "'tower'", "unique")),
    ("[[obstacles]]\nposition = [0.0, 0.0, 100.0]\nradius = 5.0\n[[obstacles]]\n"
     "position = [0.0, 60.0, 100.0]\nradius = 5.0\nname = \"obstacle0\"\n", ("obstacles[1].name", "'obstacle0'")),
    ("[disturbances]\ngust_std = -1.0\n", ("disturbances.gust_std", ">= 0")),
    ("[render]\ncameras = [\"fisheye\"]\n", ("render.cameras[0]", "chase")),
    ("[twin]\nscheme = \"magic\"\n", ("twin.scheme", "'dt'", "'predetermined'", "'no_comm'")),
    ("[twin]\nsync_every = 0\n", ("twin.sync_every", ">= 1")),
])
def test_bad_values_name_file_and_field(tmp_path, extra, fragments):
    expect_error(tmp_path, MINIMAL + extra, *fragments)


@pytest.mark.parametrize(("corridor", "fragments"), [
    ("points = [[0.0, 0.0, 100.0]]\nradius = 150.0\n", ("corridor.points", "at least 2")),
    ("points = [[0.0, 0.0, 100.0], [0.0, 0.0, 100.0], [5.0, 0.0, 100.0]]\nradius = 150.0\n",
     ("corridor.points", "coincide")),
    ("points = [[0.0, 0.0, 100.0], [900.0, 0.0, 100.0]]\nradius = -150.0\n", ("corridor.radius", "> 0")),
    ("points = [[0.0, 0.0, 100.0], [900.0, 0.0, 100.0]]\nradius = 0.0\n", ("corridor.radius", "> 0")),
    ("points = [[0, 0, 100], [100, 0, 100], [100, 100, 100]]\nradius = 10.0\ncorner_radius = 500.0\n",
     ("corridor.corner_radius", "too big")),
    ("points = \"straight\"\nradius = 10.0\n", ("corridor.points",)),
    ("radius = 10.0\n", ("corridor.points", "missing")),
])
def test_bad_corridor(tmp_path, corridor, fragments):
    expect_error(tmp_path, f'name = "t"\n[corridor]\n{corridor}', *fragments)


def test_missing_corridor_and_bad_toml(tmp_path):
    expect_error(tmp_path, 'name = "t"\n', "corridor", "required")
    expect_error(tmp_path, MINIMAL + "[time\n", "not valid TOML")


# ---------------------------------------------------------------------------------------------------- flights
def assert_safe_flight(scn, flight, min_clearance: float = 10.0) -> None:
    m = flight.metrics
    assert all(m["arrived"]), m["arrival_time_s"]
    assert max(m["arrival_time_s"]) < scn.time.duration_s
    assert m["time_outside_corridor_s"] == 0.0
    assert m["min_separation_m"] > scn.platoon.safety_separation
    if scn.obstacles:
        assert m["min_obstacle_clearance_m"] >= min_clearance
    assert m["collisions"] == 0
    assert m["max_speed_mps"] <= scn.fields.v_max * 1.005           # C4 (lagged point mass: within 0.5 %)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenario_flies_to_the_end(name):
    scn = S.load(name, with_sim=False)
    flight = fly(scn, lag_s=0.2)
    assert_safe_flight(scn, flight, min_clearance=25.0)
    m = flight.metrics
    arrival = np.array(m["arrival_time_s"])
    mean_speed = scn.build_corridor().length / arrival
    assert np.all((mean_speed > 30.0) & (mean_speed < 40.0))        # cruise at 30-40 m/s along the corridor


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenario_robust_to_gains(name):
    """Every corner of the DQN's gain box [0.5, 2]^3, plus per-eVTOL random gains, with a 0.2-0.3 s lag."""
    scn = S.load(name, with_sim=False)
    rng = np.random.default_rng(11)
    cases = [np.array(g, float) for g in itertools.product([0.5, 2.0], repeat=3)]
    cases.append(rng.uniform(0.5, 2.0, (scn.platoon.count, 3)))
    for k, gains in enumerate(cases):
        assert_safe_flight(scn, fly(scn, gains, lag_s=0.3 if k % 2 else 0.2))


def test_gains_changing_every_slot():
    scn = S.load("five_obstacles", with_sim=False)
    rng = np.random.default_rng(5)

    def schedule(slot: int, gains: np.ndarray) -> np.ndarray:
        return np.clip(gains + 0.06 * rng.integers(-3, 4, gains.shape), 0.5, 2.0)   # DQN-like ±0.06 steps

    assert_safe_flight(scn, fly(scn, schedule))


def test_appearing_obstacle_is_avoided():
    scn = S.load("appearing_obstacle", with_sim=False)
    flight = fly(scn)
    o = scn.obstacles[0]
    assert o.appear_time > 0
    appear = np.searchsorted(flight.times, o.appear_time)
    assert not flight.obstacle_active[:appear].any() and flight.obstacle_active[appear:].all()
    ahead = o.position[0] - flight.positions[appear, :, 0]
    assert np.all((ahead > 200.0) & (ahead < 400.0))                  # it appears a few hundred metres ahead
    lateral = np.linalg.norm(flight.positions[appear, :, 1:] - np.asarray(o.position[1:]), axis=1)
    assert np.min(lateral) < o.radius                                 # ... right on somebody's path
    assert flight.metrics["min_obstacle_clearance_m"] >= 25.0


def test_exit_target_mode_stops_at_the_exits():
    # with the lanes beyond d_sep and the outer pair inside d_com, the separation and communication fields are
    # silent at the exits, so the members can stop there
    scn = S.load("no_obstacles", with_sim=False)
    scn = scn.replace(fields=dataclasses.replace(scn.fields, target="exit", d_com=150.0),
                      platoon=dataclasses.replace(scn.platoon, spacing=70.0))
    flight = fly(scn)
    assert_safe_flight(scn, flight)
    np.testing.assert_allclose(flight.positions[-1], flight.exits, atol=5.0)
    assert np.max(np.linalg.norm(flight.velocities[-1], axis=1)) < 1.0


def test_point_mass_sensor_noise_is_seeded():
    scn = S.load("three_obstacles", with_sim=False)
    a = fly(scn, sensor_noise_m=2.0, seed=4, duration_s=20.0)
    b = fly(scn, sensor_noise_m=2.0, seed=4, duration_s=20.0)
    c = fly(scn, sensor_noise_m=2.0, seed=5, duration_s=20.0)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert not np.array_equal(a.positions, c.positions)


def test_shipped_files_document_scale():
    for path in sorted(scenarios_dir().glob("*.toml")):
        text = path.read_text()
        assert text.startswith("# Scale"), path
