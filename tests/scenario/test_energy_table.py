"""The [energy] table: defaults, bounds refused with one line naming file, field and allowed values."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from aam_mujoco.scenario import EnergyConfig, ScenarioError, from_dict, tomllib
from aam_mujoco.scenario.dump import dumps
from aam_mujoco.util.paths import scenario_path

ROOT = Path(__file__).resolve().parents[2]
BASE = {"name": "e", "corridor": {"points": [[0.0, 0.0, 100.0], [1000.0, 0.0, 100.0]]}}


def test_defaults_and_units() -> None:
    cfg = from_dict(BASE).energy
    assert cfg == EnergyConfig() and cfg.enabled
    assert cfg.capacity_j == pytest.approx(44.0 * 3.6e6) and cfg.usable_j == pytest.approx(0.9 * cfg.capacity_j)
    sc = from_dict({**BASE, "energy": {"battery_kwh": 14.4, "reserve_fraction": 0.3}})
    assert from_dict(tomllib.loads(dumps(sc))).energy == sc.energy


@pytest.mark.parametrize(("key", "value", "allowed"), [
    ("battery_kwh", 0.0, "> 0 and <= 1000"), ("usable_fraction", 1.5, "> 0 and <= 1"),
    ("reserve_fraction", 1.0, ">= 0 and < 1"), ("drive_efficiency", 0.0, "> 0 and <= 1"),
    ("induced_factor", 0.9, ">= 1 and <= 3"), ("coax_factor", 2.5, ">= 1 and <= 2"),
    ("blade_cd0", -0.1, ">= 0 and <= 0.1"), ("profile_k", 11.0, ">= 0 and <= 10"), ("enabled", "yes", "true or false"),
])
def test_out_of_bounds_is_refused_naming_the_field(key: str, value: object, allowed: str) -> None:
    with pytest.raises(ScenarioError) as err:
        from_dict({**BASE, "energy": {key: value}}, source="x.toml")
    assert str(err.value).startswith(f"x.toml: energy.{key}: must be") and allowed in str(err.value)


def test_the_cli_refuses_a_bad_energy_key_with_one_line(tmp_path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(scenario_path("no_obstacles").read_text() + "\n[energy]\nbattery_kwh = -3\n")
    res = subprocess.run([sys.executable, "-c", "import sys\nfrom aam_mujoco.cli.app import main\nsys.exit(main())",
                          "run", str(path), "--quiet"], capture_output=True, text=True, cwd=ROOT, timeout=120,
                         env={"PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl", "PATH": "/usr/bin:/bin"})
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and "energy.battery_kwh" in lines[0], res.stderr
