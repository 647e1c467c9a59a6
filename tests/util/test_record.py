"""The flight record: read back with plain xarray it equals the in-memory result to the bit (float32 variables to
their rounding); its TOML rebuilds the scenario; its variables are the documented ones; the physics-rate record
holds the guidance-rate flight at every k-th sample, its angular rates match the attitudes' finite differences;
bad files are refused with one line; `import aam_mujoco` does not import xarray."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from aam_mujoco.cli.app import main as aam
from aam_mujoco.flight.runner import run
from aam_mujoco.scenario import from_dict, load, tomllib
from aam_mujoco.util.record import (
    ALWAYS,
    BEGIN,
    END,
    NOISY,
    RECORD_ATTRS,
    RECORD_VARIABLES,
    SCHEMA_VERSION,
    RecordError,
    open_record,
    record_markdown,
)

ROOT = Path(__file__).resolve().parents[2]
ENERGY_SERIES = ("electric_power", "electric_energy", "state_of_charge")
IN_MEMORY = {"position": "positions", "velocity": "velocities", "attitude": "attitudes",
             "angular_rate": "angular_rates", "rotor_thrust": "thrusts", "commanded_acceleration": "commanded",
             "filtered_acceleration": "accelerations", "filter_correction": "corrections",
             "filter_fallback": "fallbacks", "obstacle_position": "obstacle_positions",
             "obstacle_active": "obstacle_active", "obstacle_radius": "obstacle_radii",
             "station_position": "station_positions", "slot_position": "slot_positions", "gains": "gains",
             "rate": "rates", "power": "powers", "sim_phase": "phases", "electric_power": "electric_power",
             "electric_energy": "electric_energy", "state_of_charge": "state_of_charge"}


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """Two slots of three_obstacles with the SIM (rates, powers, phases), and its record."""
    folder = tmp_path_factory.mktemp("record")
    result = run(load("three_obstacles"), slots=2)
    return result, result.write_record(folder / "run.nc")


def test_read_back_equals_the_result_to_the_bit(flown) -> None:
    result, path = flown
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        assert set(ds.data_vars) == set(IN_MEMORY)
        for name, attr in IN_MEMORY.items():
            got, want = ds[name].values, np.asarray(getattr(result, attr))
            spec = next(v for v in RECORD_VARIABLES if v.name == name)
            assert got.dtype == np.dtype(spec.dtype), name
            np.testing.assert_array_equal(got, want.astype(spec.dtype), err_msg=name)  # float64: the same bits
            if spec.dtype == "float32":
                np.testing.assert_allclose(got, want, rtol=2**-23, atol=1e-30, err_msg=name)
        np.testing.assert_array_equal(ds.time.values, result.times)
        assert ds.time.dtype == np.float64 and list(ds.obstacle.values) == ["sphere0", "sphere1", "sphere2"]
        np.testing.assert_array_equal(ds.slot_start.values, [0.0, 2.0])
        assert json.loads(ds.attrs["events_json"]) == result.events
        assert ds.attrs["schema_version"] == SCHEMA_VERSION and ds.attrs["record_rate"] == "guidance"


def test_the_stored_toml_parses_to_the_flown_scenario(flown) -> None:
    _, path = flown
    scenario = load("three_obstacles")
    with open_record(path) as ds:
        assert from_dict(tomllib.loads(ds.attrs["scenario_toml"]), source=scenario.source) == scenario
        assert ds.attrs["scenario_name"] == scenario.name and int(ds.attrs["seed"]) == scenario.seed


def test_variables_are_the_documented_ones_with_units(flown, tmp_path) -> None:
    bare = run(load("no_obstacles"), slots=1, comm=False).write_record(tmp_path / "bare.nc")  # no SIM, O = 0
    for path, absent in ((flown[1], {"serving_station"}), (bare, {"rate", "power", "sim_phase", "serving_station"})):
        with open_record(path) as ds:
            for v in RECORD_VARIABLES:
                assert (v.name in ds) == (v.name not in absent), (path, v.name)
                if v.name in ds:
                    assert ds[v.name].dims == v.dims and str(ds[v.name].dtype) == v.dtype, v.name
                    assert ds[v.name].attrs["units"] == v.units and ds[v.name].attrs["long_name"] == v.long_name
            assert {name for name, _ in RECORD_ATTRS} == set(ds.attrs)
    assert all(v.when == ALWAYS for v in RECORD_VARIABLES if v.name not in {"rate", "power", "sim_phase",
                                                                              "serving_station", *ENERGY_SERIES})
    off = load("no_obstacles")
    off = run(off.replace(energy=off.energy.__class__(enabled=False)), slots=1, comm=False)
    with open_record(off.write_record(tmp_path / "off.nc")) as ds:                 # [energy] enabled = false
        assert not set(ENERGY_SERIES) & set(ds.data_vars) and "position" in ds


def test_filter_correction_is_the_distance_between_the_commanded_and_flown_accelerations(flown) -> None:
    result, _ = flown
    gap = np.linalg.norm(result.accelerations - result.commanded, axis=2)
    np.testing.assert_allclose(result.corrections, gap, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(result.attitudes, axis=2), 1.0, atol=1e-12)


def test_physics_rate_holds_the_guidance_flight_and_rates_match_the_attitudes(tmp_path) -> None:
    scenario = load("three_obstacles")
    guided = run(scenario, slots=1, comm=False)
    fine = run(scenario, slots=1, comm=False, record_rate="physics")
    k = scenario.time.steps_per_guidance
    assert len(fine.times) == k * len(guided.times) and fine.metrics == guided.metrics
    np.testing.assert_allclose(np.diff(fine.times), scenario.time.physics_dt, rtol=1e-9)
    for attr in ("times", "positions", "velocities", "attitudes", "thrusts", "accelerations", "corrections"):
        np.testing.assert_array_equal(getattr(fine, attr)[k - 1::k], getattr(guided, attr), err_msg=attr)
    with open_record(fine.write_record(tmp_path / "fine.nc")) as ds:
        assert ds.attrs["record_rate"] == "physics" and int(ds.attrs["samples_per_guidance"]) == k
        q, w = fine.attitudes, fine.angular_rates
    # q_{i+1} = q_i ⊗ exp(ω_{i+1} dt / 2) (MuJoCo's semi-implicit Euler, body-frame rates): 2 vec(q_i* ⊗ q_{i+1})/dt
    w0, v0 = q[:-1, ..., 0], -q[:-1, ..., 1:]
    w1, v1 = q[1:, ..., 0], q[1:, ..., 1:]
    vec = w0[..., None] * v1 + w1[..., None] * v0 + np.cross(v0, v1)
    assert np.abs(w).max() > 0.1                                     # the platoon turns: the check has teeth
    np.testing.assert_allclose(2.0 * vec / scenario.time.physics_dt, w[1:], atol=1e-5)


def test_bad_records_are_refused_with_one_line_and_exit_2(flown, tmp_path, capsys) -> None:
    _, path = flown
    data = Path(path).read_bytes()
    (tmp_path / "cut.nc").write_bytes(data[: len(data) // 2])
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        ds.load()
    other = ds.copy()
    other.attrs["schema_version"] = SCHEMA_VERSION + 1
    other.to_netcdf(tmp_path / "v2.nc", engine="h5netcdf")
    ds.drop_vars("attitude").to_netcdf(tmp_path / "noatt.nc", engine="h5netcdf")
    (tmp_path / "text.nc").write_text("not a record\n")
    for name, words in (("cut.nc", "truncated"), ("v2.nc", "schema_version"), ("noatt.nc", "missing attitude"),
                        ("text.nc", "not a readable"), ("absent.nc", "no such file")):
        with pytest.raises(RecordError) as info:
            open_record(tmp_path / name)
        assert len(str(info.value).splitlines()) == 1 and words in str(info.value) and name in str(info.value)
        assert aam(["render", str(tmp_path / name), "--video", str(tmp_path / "x.mp4")]) == 2      # exit 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0] and not (tmp_path / "x.mp4").exists()


def test_docs_table_is_generated() -> None:
    page = (ROOT / "docs" / "record.md").read_text()
    assert page.split(BEGIN, 1)[1].split(END, 1)[0] == record_markdown(), "regenerate: python -m aam_mujoco.util.record"


def test_import_aam_mujoco_does_not_import_xarray_and_open_record_is_lazy(flown) -> None:
    code = ("import sys, aam_mujoco; assert 'xarray' not in sys.modules, 'xarray imported'; "
            f"ds = aam_mujoco.open_record({str(flown[1])!r}); print(ds.sizes['evtol'], 'xarray' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["3", "True"]


def test_the_example_plots_rate_against_arc_length(flown, tmp_path) -> None:
    """three_obstacles' centreline is the x axis from x = -800 m: the arc length is x + 800 (closed form)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("record_example", ROOT / "examples" / "record_rate_vs_arc_length.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    result, path = flown
    with open_record(path) as ds:
        s, rate = example.rate_against_arc_length(ds)
    np.testing.assert_allclose(s, result.slot_positions[:-1, :, 0] + 800.0, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(rate, result.rates)
    pytest.importorskip("matplotlib")
    example.main([str(path), "--out", str(tmp_path / "rate.png")])
    assert (tmp_path / "rate.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_record_is_written_atomically_with_a_normal_mode(flown, tmp_path) -> None:
    import os

    result, _ = flown
    path = result.write_record(tmp_path / "r.nc")
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask
    assert [p.name for p in tmp_path.iterdir()] == ["r.nc"]                    # no temporary left behind
    small = result.write_record(tmp_path / "small.nc", compress=True)          # every variable compressed
    import h5py

    with h5py.File(small) as a, h5py.File(path) as b:
        for name in ("position", "rotor_thrust", "filter_correction", "gains"):
            assert a[name].compression == "gzip" and a[name].shuffle
            assert b[name].compression == (None if name in NOISY else "gzip"), name
    with open_record(small) as a, open_record(path) as b:
        for name in a.data_vars:
            np.testing.assert_array_equal(a[name].values, b[name].values)


def test_a_twin_run_records_the_phases_its_rates_were_computed_with(tmp_path) -> None:
    from aam_mujoco.cli.app import main
    from aam_mujoco.comm import SimChannel
    from aam_mujoco.scenario import load
    from aam_mujoco.util.record import open_record

    out = tmp_path / "tw.nc"
    assert main(["run", "three_obstacles", "--scheme", "predetermined", "--slots", "2", "--quiet",
                 "--record", str(out)]) == 0
    ds = open_record(out)
    assert ds["sim_phase"].dims == ("slot", "layer", "atom") and ds["sim_phase"].shape[0] == 2
    channel = SimChannel(load("three_obstacles").sim)
    for n in range(2):   # the rates of slot n from its phases and powers at the positions the slot started from
        got = channel.rates(ds["sim_phase"].values[n][None], ds["power"].values[n][None],
                            ds["slot_position"].values[n][None])[0]
        np.testing.assert_allclose(got, ds["rate"].values[n], rtol=1e-12, atol=1e-15)
