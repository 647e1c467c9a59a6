"""`aam render` renders the scenario stored in the record: a `--scenario` that differs from it (another shipped
scenario, an edited copy keeping its name) and an unknown schema_version are refused with one line, exit 2, nothing
written; the same scenario given again is accepted (issue 30, item 9)."""

from __future__ import annotations

import pytest

from aam_mujoco.cli.app import main
from aam_mujoco.cli.render import scenario_differences
from aam_mujoco.scenario import load
from aam_mujoco.util.paths import scenario_path
from tests.helpers.records import synthetic_record


def _record(path, **attrs):
    ds = synthetic_record("three_obstacles", seconds=0.5)
    ds.attrs.update(attrs)
    ds.to_netcdf(path, engine="h5netcdf")
    return path


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


def test_a_scenario_other_than_the_stored_one_is_refused(tmp_path, capsys) -> None:
    rec = _record(tmp_path / "r.nc")
    edited = tmp_path / "three_obstacles.toml"                 # an edited copy that keeps name = "three_obstacles"
    text = scenario_path("three_obstacles").read_text()
    assert "radius = 50.0" in text
    edited.write_text(text.replace("radius = 50.0", "radius = 51.0", 1))
    for given, field in (("five_obstacles", "obstacles"), (str(edited), "obstacles")):
        video = tmp_path / "v.mp4"
        assert main(["render", str(rec), "--video", str(video), "--scenario", given]) == 2
        err = _one_line(capsys)
        assert f"--scenario {given} differs from the scenario stored in {rec}" in err and field in err, err
        assert not video.exists() and not list(tmp_path.glob(".v.mp4.*"))


def test_scenario_differences_names_the_fields_and_ignores_the_source(tmp_path) -> None:
    three = load("three_obstacles")
    copy = tmp_path / "copy.toml"
    copy.write_text(scenario_path("three_obstacles").read_text())
    assert scenario_differences(three, load(copy)) == []          # another file, the same scenario
    assert scenario_differences(three, three.replace(seed=7)) == ["seed"]
    assert set(scenario_differences(three, load("five_obstacles"))) >= {"name", "obstacles"}


@pytest.mark.parametrize("version", [2, 0, "1", 1.5, -1])
def test_an_unknown_schema_version_is_refused(tmp_path, capsys, version) -> None:
    rec = _record(tmp_path / "r.nc", schema_version=version)
    assert main(["render", str(rec), "--video", str(tmp_path / "v.mp4")]) == 2
    err = _one_line(capsys)
    assert "schema_version" in err and "unknown" in err and str(rec) in err, err
    assert not (tmp_path / "v.mp4").exists()


def test_a_record_without_its_scenario_needs_one(tmp_path, capsys) -> None:
    rec = _record(tmp_path / "r.nc", scenario_toml="")
    assert main(["render", str(rec), "--video", str(tmp_path / "v.mp4")]) == 2
    assert "stores no scenario" in _one_line(capsys)
