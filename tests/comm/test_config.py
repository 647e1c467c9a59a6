"""SimConfig: defaults (the paper's Table read as in the errata), the [sim] scenario table, validation."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from aam_mujoco.comm import SimChannel, SimConfig

CONTRACT_TABLE = {
    "layers": 5, "atoms_per_layer": 4, "wavelength_m": 0.01, "thickness_m": 0.05, "antennas": 3,
    "p_total_dbm": 10.0, "rho0_db": -30.0, "noise_dbm": -90.0, "path_loss_exp": 2.0, "rician_db": 10.0,
    "channel": "los", "seed": 0, "station": [0.0, 0.0, 0.0],
}


def test_defaults_are_the_papers_table_in_si_units():
    c = SimConfig()
    assert (c.layers, c.atoms_per_layer, c.antennas) == (5, 4, 3)
    assert c.wavelength == 0.01 and c.thickness == 0.05
    assert c.p_total == 0.01 and c.rho0 == 1e-3 and c.noise == 1e-12
    assert c.path_loss_exp == 2.0 and c.rician == 10.0
    assert c.channel == "los" and c.seed == 0 and c.station == (0.0, 0.0, 0.0)
    assert c.atoms_per_side == 2 and c.layer_spacing == pytest.approx(0.01)


def test_from_scenario_contract_table_equals_defaults():
    assert SimConfig.from_scenario(CONTRACT_TABLE) == SimConfig()       # the dB conversions are exact here
    assert SimConfig.from_scenario({}) == SimConfig()


def test_from_scenario_converts_db_units():
    c = SimConfig.from_scenario({"p_total_dbm": 20.0, "rho0_db": -40.0, "noise_dbm": -100.0, "rician_db": 0.0,
                                 "station": [1, 2, 3], "channel": "rician", "seed": 7, "layers": 2,
                                 "atoms_per_layer": 9})
    assert c.p_total == pytest.approx(0.1) and c.rho0 == pytest.approx(1e-4) and c.noise == pytest.approx(1e-13)
    assert c.rician == pytest.approx(1.0) and c.station == (1.0, 2.0, 3.0)
    assert (c.channel, c.seed, c.layers, c.atoms_per_layer) == ("rician", 7, 2, 9)


def test_config_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        SimConfig().layers = 3  # type: ignore[misc]


@pytest.mark.parametrize(("table", "key"), [
    ({"layer": 5}, "layer"),
    ({"layers": 0}, "layers"),
    ({"layers": 2.5}, "layers"),
    ({"layers": True}, "layers"),
    ({"atoms_per_layer": 5}, "atoms_per_layer"),
    ({"atoms_per_layer": "4"}, "atoms_per_layer"),
    ({"wavelength_m": 0.0}, "wavelength_m"),
    ({"wavelength_m": -0.01}, "wavelength_m"),
    ({"thickness_m": math.inf}, "thickness_m"),
    ({"antennas": 0}, "antennas"),
    ({"p_total_dbm": "10"}, "p_total_dbm"),
    ({"p_total_dbm": math.nan}, "p_total_dbm"),
    ({"p_total_dbm": 1e5}, "p_total_dbm"),
    ({"noise_dbm": -1e5}, "noise_dbm"),
    ({"noise_dbm": None}, "noise_dbm"),
    ({"rho0_db": [1.0]}, "rho0_db"),
    ({"path_loss_exp": -1.0}, "path_loss_exp"),
    ({"rician_db": "high"}, "rician_db"),
    ({"channel": "rayleigh"}, "channel"),
    ({"seed": -1}, "seed"),
    ({"seed": 1.0}, "seed"),
    ({"station": [0.0, 0.0]}, "station"),
    ({"station": "origin"}, "station"),
    ({"station": [0.0, "a", 0.0]}, "station"),
])
def test_from_scenario_rejects_bad_input_naming_the_key(table, key):
    with pytest.raises(ValueError, match=key):
        SimConfig.from_scenario(table)


def test_from_scenario_unknown_key_lists_allowed_keys():
    with pytest.raises(ValueError, match="allowed: layers, atoms_per_layer"):
        SimConfig.from_scenario({"frequency": 30e9})


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"atoms_per_layer": 8}, "atoms_per_layer"),
    ({"layers": 0}, "layers"),
    ({"p_total": 0.0}, "p_total"),
    ({"p_total": -1.0}, "p_total"),
    ({"wavelength": 0.0}, "wavelength"),
    ({"wavelength": -1.0}, "wavelength"),
    ({"noise": 0.0}, "noise"),
    ({"thickness": 0.0}, "thickness"),
    ({"antennas": 0}, "antennas"),
    ({"channel": "nlos"}, "channel"),
    ({"station": (0.0, 0.0)}, "station"),
])
def test_config_rejects_bad_values_naming_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SimConfig(**kwargs)


def test_channel_requires_a_config():
    with pytest.raises(ValueError, match="config"):
        SimChannel({"layers": 5})  # type: ignore[arg-type]


def test_objective_is_a_config_field_read_from_the_sim_table():
    assert SimConfig().objective == "sum_rate"                              # the paper's figures
    assert SimConfig.from_scenario({"objective": "proportional_fair"}).objective == "proportional_fair"
    assert SimConfig(objective="proportional_fair") != SimConfig()


@pytest.mark.parametrize("bad", ["max_min", "", 1, None])
def test_unknown_objective_names_the_allowed_values(bad):
    with pytest.raises(ValueError, match="objective: must be one of 'sum_rate', 'proportional_fair'"):
        SimConfig.from_scenario({"objective": bad})
    with pytest.raises(ValueError, match="objective: must be one of 'sum_rate', 'proportional_fair'"):
        SimConfig(objective=bad)  # type: ignore[arg-type]


def test_scenario_file_objective_errors_name_file_field_and_values(tmp_path):
    from aam_mujoco import scenario as S
    from aam_mujoco.batch.cases import PARAMETERS, apply_overrides

    for name in S.shipped():
        assert S.load(name).sim.objective == "proportional_fair", name      # the shipped scenarios fly PF
    text = Path(S.load("three_obstacles").source).read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('objective = "proportional_fair"', 'objective = "max_min"'))
    with pytest.raises(S.ScenarioError, match=r"bad\.toml: \[sim\] objective: must be one of 'sum_rate', "
                                              r"'proportional_fair', got 'max_min'"):
        S.load(bad)
    assert PARAMETERS["sim.objective"] is str
    paper = apply_overrides(S.load("three_obstacles"), {"sim.objective": "sum_rate"})
    assert paper.sim.objective == "sum_rate" and paper.sim.layers == 5
    with pytest.raises(ValueError, match="objective"):
        apply_overrides(S.load("three_obstacles"), {"sim.objective": "fair"})
