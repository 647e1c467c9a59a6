"""`aam view RECORD`: writes the recording (default beside the record), opens the viewer only where a display is
there, and refuses bad records (truncated, another schema version, missing variables) with one line and exit 2."""

from __future__ import annotations

import re

import pytest

pytest.importorskip("rerun")

from rerun.chunk import RrdReader  # noqa: E402

from aam_mujoco.cli import view  # noqa: E402
from aam_mujoco.cli.app import main  # noqa: E402
from tests.helpers import records  # noqa: E402


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    path = tmp_path_factory.mktemp("view") / "flight.nc"
    records.synthetic_record(seconds=1.0).to_netcdf(path, engine="h5netcdf")
    return path


def _paths(rrd) -> set[str]:
    return {chunk.entity_path for chunk in RrdReader(rrd).stream()}


def test_view_writes_the_recording_and_says_how_to_open_it(record, tmp_path, capsys) -> None:
    out = tmp_path / "flight.rrd"
    assert main(["view", str(record), "--out", str(out), "--no-spawn"]) == 0
    text = capsys.readouterr().out
    assert f"recording written to {out} (21 samples, 3 eVTOLs, 3 obstacles" in text
    assert f"open it with: rerun {out}" in text
    assert {f"/world/evtols/{m}" for m in range(3)} <= _paths(out)


def test_without_a_display_it_writes_beside_the_record_and_opens_nothing(record, tmp_path, monkeypatch,
                                                                          capsys) -> None:
    copy = tmp_path / "run.nc"
    copy.write_bytes(record.read_bytes())
    monkeypatch.setattr(view, "has_display", lambda: False)
    monkeypatch.setattr(view.subprocess, "Popen", lambda *a, **k: pytest.fail("spawned without a display"))
    assert main(["view", str(copy)]) == 0
    assert "no display here; open it with: rerun" in capsys.readouterr().out
    assert (tmp_path / "run.rrd").is_file()


def test_with_a_display_it_opens_the_viewer_on_the_written_file(record, tmp_path, monkeypatch, capsys) -> None:
    calls = []
    monkeypatch.setattr(view, "has_display", lambda: True)
    monkeypatch.setattr(view.subprocess, "Popen", lambda cmd, **kw: calls.append((cmd, kw)))
    out = tmp_path / "shown.rrd"
    assert main(["view", str(record), "--out", str(out)]) == 0
    assert calls and calls[0][0] == view.viewer_command(out) and calls[0][1]["start_new_session"]
    assert calls[0][0][-3:] == ["-m", "rerun", str(out)] and out.is_file()
    assert "opening the Rerun viewer" in capsys.readouterr().out


def test_has_display_follows_the_platform_and_the_environment() -> None:
    assert view.has_display({}, "darwin") and view.has_display({}, "win32")
    assert not view.has_display({}, "linux") and not view.has_display({"DISPLAY": ""}, "linux")
    assert view.has_display({"DISPLAY": ":0"}, "linux") and view.has_display({"WAYLAND_DISPLAY": "w-0"}, "linux")


def _bad_records(record, folder) -> dict[str, tuple]:
    """name -> (path, a pattern of what the one line says: util.record's reader or aam view's own checks)."""
    ds = records.synthetic_record(seconds=1.0)
    truncated = folder / "truncated.nc"
    truncated.write_bytes(record.read_bytes()[: record.stat().st_size // 2])
    other = folder / "v2.nc"
    ds.assign_attrs(schema_version=2).to_netcdf(other, engine="h5netcdf")
    missing = folder / "missing.nc"
    ds.drop_vars(["attitude", "obstacle_position"]).to_netcdf(missing, engine="h5netcdf")
    text = folder / "text.nc"
    text.write_text("not a record\n")
    return {"truncated": (truncated, r"not a readable flight record \(truncated"),
            "schema 2": (other, r"schema_version 2\b.*\b1\b|\b1\b.*schema_version 2\b"),
            "missing": (missing, r"attitude, obstacle_position"),
            "text": (text, r"not a readable flight record"),
            "absent": (folder / "absent.nc", r"no such file")}


def test_bad_records_are_refused_with_one_line_and_exit_2(record, tmp_path, capsys) -> None:
    for name, (path, says) in _bad_records(record, tmp_path).items():
        out = tmp_path / f"{name}.rrd"
        assert main(["view", str(path), "--out", str(out), "--no-spawn"]) == 2, name
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith(f"aam view: {path}: ") and re.search(says, err), (name, err)
        assert not out.exists(), name


def test_bad_outputs_are_refused_before_reading(record, tmp_path, capsys) -> None:
    (tmp_path / "dir.rrd").mkdir()
    assert main(["view", str(record), "--out", str(tmp_path / "dir.rrd")]) == 2
    assert re.fullmatch(r"aam view: --out .*dir\.rrd: is a folder; give a file name\n", capsys.readouterr().err)
    assert main(["view", str(record), "--out", str(record)]) == 2
    assert "is the record itself" in capsys.readouterr().err


def test_help_lists_the_options_and_the_exit_codes(capsys) -> None:
    assert main(["view", "--help"]) == 0
    text = capsys.readouterr().out
    assert "--out" in text and "--no-spawn" in text and "exit codes:" in text
    assert main(["--help"]) == 0 and "view" in capsys.readouterr().out


def test_aam_run_rerun_writes_one_entity_per_evtol_and_obstacle(tmp_path, capsys) -> None:
    out = tmp_path / "run.rrd"
    assert main(["run", "three_obstacles", "--slots", "1", "--no-comm", "--quiet", "--rerun", str(out)]) == 0
    assert "3D recording written to" in capsys.readouterr().out
    paths = _paths(out)
    assert {f"/world/evtols/{m}" for m in range(3)} <= paths
    assert sum(p.startswith("/world/obstacles/") and p.count("/") == 3 for p in paths) == 3


def test_aam_run_rerun_refuses_a_folder_before_flying(tmp_path, capsys) -> None:
    assert main(["run", "three_obstacles", "--slots", "1", "--no-comm", "--quiet", "--rerun", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--rerun" in err[0]
