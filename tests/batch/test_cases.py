"""Grids that name users' scenario files by path: resolution against the grid's folder, distinct case ids for
files with the same stem, one-line errors naming the grid file and the field, and a tiny batch end to end."""

from __future__ import annotations

import json

import pytest

from aam_mujoco.batch import RESULTS
from aam_mujoco.batch.grid import CaseSpace, GridError, load_grid
from aam_mujoco.cli.app import main
from aam_mujoco.util.paths import scenario_path


def _tiny(path, slots: int = 1):
    """A copy of no_obstacles flying `slots` slots, at `path`."""
    text = scenario_path("no_obstacles").read_text()
    assert text.count("slots = 30") == 1
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text.replace("slots = 30", f"slots = {slots}"))
    return path


def _grid(path, scenarios):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"scenarios = {json.dumps(scenarios)}\nschemes = [\"fixed\"]\nseeds = 1\n")
    return path


def test_paths_resolve_against_the_grid_folder_and_same_stems_do_not_collide(tmp_path, monkeypatch) -> None:
    a = _tiny(tmp_path / "grids" / "mine" / "tiny.toml")
    b = _tiny(tmp_path / "other" / "tiny.toml", slots=2)
    grid_file = _grid(tmp_path / "grids" / "g.toml", ["no_obstacles", "mine/tiny.toml", "../other/tiny.toml"])
    monkeypatch.chdir(tmp_path / "other")  # the working folder does not matter
    space = CaseSpace.from_module()
    grid = load_grid(grid_file, space)
    assert grid.scenarios == ("no_obstacles", a.resolve().as_posix(), b.resolve().as_posix())
    ids = [c["id"] for c in grid.cases()]
    assert len(set(ids)) == 3
    monkeypatch.chdir(tmp_path)
    assert [c["id"] for c in load_grid(grid_file, space).cases()] == ids  # stable


def test_missing_or_bad_scenario_file_is_one_line_naming_grid_and_field(tmp_path, capsys) -> None:
    grid_file = _grid(tmp_path / "g.toml", ["nowhere/tiny.toml"])
    with pytest.raises(GridError, match=r"g\.toml: scenarios: scenario file 'nowhere/tiny\.toml' not found"):
        load_grid(grid_file, CaseSpace.from_module())
    assert main(["batch", str(grid_file), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "g.toml: scenarios:" in err and "nowhere/tiny.toml" in err
    bad = tmp_path / "bad.toml"
    bad.write_text(scenario_path("no_obstacles").read_text().replace("radius = 150.0", "radius = -1.0"))
    _grid(grid_file, ["bad.toml"])
    assert main(["batch", str(grid_file), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "scenarios" in err and "corridor.radius" in err
    assert not (tmp_path / "out" / RESULTS).exists()  # nothing ran


def test_a_space_without_scenario_check_takes_names_only(tmp_path) -> None:
    _tiny(tmp_path / "tiny.toml")
    space = CaseSpace(schemes=("fixed",), parameters={}, scenarios=("toy",),
                      case_fn="tests.helpers.batch_toy:sleep_case")
    with pytest.raises(GridError, match="unknown scenario 'tiny.toml'"):
        load_grid(_grid(tmp_path / "g.toml", ["tiny.toml"]), space)


def test_a_batch_flies_a_users_scenario_file(tmp_path, capsys) -> None:
    tiny = _tiny(tmp_path / "mine" / "tiny.toml")
    grid_file = _grid(tmp_path / "g.toml", ["mine/tiny.toml"])
    out = tmp_path / "out"
    assert main(["batch", str(grid_file), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    lines = [json.loads(line) for line in (out / RESULTS).read_text().splitlines()]
    assert len(lines) == 1 and lines[0]["status"] == "ok"
    assert lines[0]["case"]["scenario"] == tiny.resolve().as_posix()
    assert main(["batch", "summarize", str(out)]) == 0
    assert tiny.resolve().as_posix() in capsys.readouterr().out


def test_batch_records_keep_one_record_per_case_beside_the_results(tmp_path) -> None:
    from aam_mujoco.batch import RECORDS
    from aam_mujoco.util.record import open_record

    _tiny(tmp_path / "mine" / "tiny.toml")
    grid_file = tmp_path / "g.toml"
    grid_file.write_text('scenarios = ["mine/tiny.toml"]\nschemes = ["fixed"]\nseeds = 2\n')
    out = tmp_path / "out"
    assert main(["batch", str(grid_file), "--out", str(out), "--workers", "1", "--quiet", "--records"]) == 0
    lines = [json.loads(line) for line in (out / RESULTS).read_text().splitlines()]
    assert len(lines) == 2 and {p.name for p in (out / RECORDS).iterdir()} == {f"{ln['id']}.nc" for ln in lines}
    for line in lines:
        with open_record(line["case"]["record_path"]) as ds:
            assert int(ds.attrs["seed"]) == line["case"]["seed"] and ds.sizes["slot"] == 1
            assert ds.attrs["status"] == line["status"] == "ok"
