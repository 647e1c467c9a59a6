"""The figures' batch folders and content-keyed case ids: a folder of the same grid written with path-keyed ids
is found (and said, not reused); two grids naming one scenario by name and by a copy of its file share case ids,
so one grid's cases are reused by the other."""

from __future__ import annotations

import json
import shutil

from aam_mujoco.batch.grid import CASE_IDS, CaseSpace, parse_grid
from aam_mujoco.figures.context import _path_keyed_folders
from aam_mujoco.util.paths import scenario_path


def test_path_keyed_sibling_folders_are_found(tmp_path) -> None:
    batch = tmp_path / "batch"
    for name, grid in (("schemes-3seeds-aaaa", {"cases": []}), ("schemes-3seeds-bbbb", {"case_ids": CASE_IDS}),
                       ("other-3seeds-cccc", {"cases": []})):
        (batch / name).mkdir(parents=True)
        (batch / name / "grid.json").write_text(json.dumps(grid))
    new = batch / "schemes-3seeds-dddd"
    assert [p.name for p in _path_keyed_folders(new)] == ["schemes-3seeds-aaaa"]
    assert _path_keyed_folders(tmp_path / "nowhere" / "x-1seeds-e") == []


def test_a_scenario_by_name_and_by_a_copy_of_its_file_share_case_ids(tmp_path) -> None:
    space = CaseSpace.from_module("aam_mujoco.batch.cases")
    copy = tmp_path / "copy.toml"
    shutil.copy(scenario_path("three_obstacles"), copy)
    by_name = parse_grid({"scenarios": ["three_obstacles"], "schemes": ["fixed"], "seeds": 2}, space)
    by_file = parse_grid({"scenarios": [str(copy)], "schemes": ["fixed"], "seeds": 2}, space,
                         source=str(tmp_path / "g.toml"))
    assert [c["id"] for c in by_name.cases()] == [c["id"] for c in by_file.cases()]
    copy.write_text(copy.read_text().replace("seed = 0", "seed = 1", 1))
    edited = parse_grid({"scenarios": [str(copy)], "schemes": ["fixed"], "seeds": 2}, space,
                        source=str(tmp_path / "g.toml"))
    assert not {c["id"] for c in edited.cases()} & {c["id"] for c in by_name.cases()}
