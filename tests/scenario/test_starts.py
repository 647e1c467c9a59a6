"""The one start-geometry check (scenario/starts.py): every formation's starts against the corridor computed
independently (arc lengths by the formation's definition, distances from the straight centreline by hand), refused
with the field named, through a scenario file, Scenario.replace and the environments' keywords; the shipped
scenarios and grids still load."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from aam_mujoco import scenario as S
from aam_mujoco.batch import CaseSpace, load_grid
from aam_mujoco.envs.configure import episode_scenario
from aam_mujoco.guidance.corridor import Corridor
from aam_mujoco.scenario.starts import check_start_geometry
from aam_mujoco.util.paths import scenarios_dir

STRAIGHT = Corridor([[0.0, 0.0, 100.0], [1000.0, 0.0, 100.0]], 150.0)


def _refusal(**kw) -> str | None:
    args = {"corridor": STRAIGHT, "count": 3, "spacing": 30.0, "formation": "line", "arrival_radius": 30.0,
            "floor_z": 0.0, **kw}
    try:
        check_start_geometry(**args)
    except ValueError as err:
        return str(err)
    return None


def test_grid_rows_must_start_before_the_exit() -> None:
    # rows of 10; row r starts (rows - 1 - r) * spacing along a straight 1000 m corridor: brute force the limit
    for count in (10, 200, 330, 340, 400):
        rows = -(-count // 10)
        front = (rows - 1) * 30.0
        err = _refusal(count=count, formation="grid", corridor=Corridor([[0.0, 0.0, 100.0], [1000.0, 0.0, 100.0]],
                                                                         200.0))
        assert (err is None) == (front < 1000.0 - 30.0), (count, err)
        if err:
            assert err.startswith("platoon.count:") and "arrival_radius" in err


def test_trail_tail_at_most_the_corridor_length() -> None:
    for count, spacing in ((3, 45.0), (23, 45.0), (24, 45.0), (30, 70.0)):
        err = _refusal(count=count, spacing=spacing, formation="trail")
        assert (err is None) == ((count - 1) * spacing <= 1000.0), (count, spacing, err)
        if err:
            assert err.startswith("platoon.count:") and f"{(count - 1) * spacing:g} m behind the entry" in err


def test_short_corridor_lanes_outside_and_below_ground_are_refused() -> None:
    tiny = Corridor([[0.0, 0.0, 100.0], [0.001, 0.0, 100.0]], 150.0)
    assert _refusal(corridor=tiny).startswith("platoon.arrival_radius:")
    assert _refusal(count=11, spacing=30.0) is None                                # outermost 150 m off: on the wall
    assert _refusal(count=11, spacing=30.001).startswith("platoon.spacing:")       # 150.005 m: out
    assert _refusal(count=12, spacing=30.0).startswith("platoon.spacing:")         # 165 m: out
    climbing = Corridor([[0.0, 0.0, 20.0], [300.0, 0.0, 120.0]], 150.0)             # the entry ray dips below z = 0
    sin = 100.0 / np.hypot(300.0, 100.0)
    for count, spacing, floor in ((2, 40.0, 0.0), (3, 40.0, 0.0), (3, 40.0, -10.0), (2, 70.0, 0.0)):
        err = _refusal(corridor=climbing, count=count, spacing=spacing, formation="trail", floor_z=floor)
        assert (err is None) == (20.0 - (count - 1) * spacing * sin > floor), (count, spacing, floor, err)
        if err:
            assert err.startswith("platoon.count:") and "below the ground" in err


def test_every_path_into_a_scenario_is_checked(tmp_path) -> None:
    base = S.load("no_obstacles_trail")
    with pytest.raises(S.ScenarioError, match=r"platoon\.count: a trail of 30"):
        base.replace(platoon=dataclasses.replace(base.platoon, count=30, spacing=70.0), sim=None)
    with pytest.raises(ValueError, match=r"platoon\.count: a trail of 40"):
        episode_scenario("no_obstacles_trail", count=40)
    text = (scenarios_dir() / "no_obstacles_trail.toml").read_text().replace("count = 3", "count = 40")
    (tmp_path / "long.toml").write_text(text.replace("antennas = 3", "antennas = 40"))
    with pytest.raises(S.ScenarioError, match=r"long\.toml: platoon\.count: a trail of 40"):
        S.load(tmp_path / "long.toml")


def test_shipped_scenarios_and_grids_load() -> None:
    for name in S.shipped():
        S.load(name)
    space = CaseSpace.from_module("aam_mujoco.batch.cases", None)
    grids = sorted((scenarios_dir() / "grids").glob("*.toml"))
    assert grids
    for grid in grids:
        load_grid(grid, space)


def test_the_climbing_entry_ray_by_hand() -> None:
    """The below-ground check uses the entry ray extended backwards: z = 20 − k·spacing·sin(atan(100/300))."""
    climbing = Corridor([[0.0, 0.0, 20.0], [300.0, 0.0, 120.0]], 150.0)
    entry, _ = climbing.entry_exit(2, 70.0, "trail")
    assert np.isclose(entry[1, 2], 20.0 - 70.0 * 100.0 / np.hypot(300.0, 100.0))
    assert Path(S.load("no_obstacles_trail").source).is_file()
