"""Scenario -> TOML: parsing the written text gives an equal Scenario, for every shipped scenario, the benchmark
fleet and scenarios changed in code (batch overrides, another SIM objective, an appearing obstacle, odd strings)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from aam_mujoco.batch.cases import apply_overrides
from aam_mujoco.scenario import from_dict, load, shipped, tomllib
from aam_mujoco.scenario.dump import dumps

FLEET = Path(__file__).resolve().parents[2] / "benchmarks" / "scenarios" / "fleet100.toml"


def _round_trip(scenario) -> None:
    text = dumps(scenario)
    assert from_dict(tomllib.loads(text), source=scenario.source) == scenario
    assert dumps(from_dict(tomllib.loads(text), source=scenario.source)) == text


@pytest.mark.parametrize("name", [*shipped(), str(FLEET)])
def test_every_shipped_scenario_round_trips(name: str) -> None:
    _round_trip(load(name))


def test_overridden_scenarios_round_trip() -> None:
    base = load("three_obstacles")
    _round_trip(apply_overrides(base, {"disturbances.wind_y": 2.0, "disturbances.gust_std": 3.0,
                                       "platoon.spacing": 25.5, "sim.layers": 3, "sim.objective": "sum_rate",
                                       "obstacles.count": 1, "obstacles.appearing": True}))
    _round_trip(base.replace(safety=dataclasses.replace(base.safety, enabled=False, margin_m=7.25)))
    _round_trip(base.with_sim(objective="sum_rate", p_total_dbm=12.5).with_appearing_obstacle())
    _round_trip(base.replace(description='quotes " and \\ and é and\ttab\nnewline', seed=2**40,
                             initial_gains=((1.0, 0.5, 2.0), (0.7, 1.0, 1.0), (1.0, 1.0, 4.0 / 3.0))))
    moving = dataclasses.replace(base.obstacles[0], position=(0.0, 0.0, 100.0),
                                 waypoints=((0.0, 0.0, 100.0), (50.0, 0.0, 100.0)), speed=3.0)
    _round_trip(base.replace(obstacles=(moving,)))


def test_a_sim_that_disagrees_with_its_table_is_refused() -> None:
    base = load("three_obstacles")
    other = load("curved").sim
    if other == base.sim:
        other = base.with_sim(objective="sum_rate").sim
    with pytest.raises(ValueError, match="differs from its \\[sim\\] table"):
        dumps(base.replace(sim=other))
