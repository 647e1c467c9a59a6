"""The wheel ships the assets and scenarios, and an installed copy finds them from another directory."""

from __future__ import annotations

import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_ships_assets_and_scenarios_and_finds_them_installed(tmp_path) -> None:
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                    str(wheels), str(ROOT)], check=True, capture_output=True, timeout=300)
    wheel = next(wheels.glob("aam_mujoco-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "aam_mujoco/assets/evtol.xml" in names
    for scenario in ("no_obstacles", "three_obstacles", "five_obstacles", "curved"):
        assert f"aam_mujoco/scenarios/{scenario}.toml" in names
    assert "aam_mujoco/scenarios/grids/schemes.toml" in names
    inits = (ROOT / "aam_mujoco").rglob("__init__.py")
    packages = sorted(".".join(init.relative_to(ROOT).parent.parts) for init in inits)
    assert {"aam_mujoco.twin", "aam_mujoco.batch", "aam_mujoco.figures"} <= set(packages)
    for package in packages:                # every package of the source tree is in the wheel
        assert f"{package.replace('.', '/')}/__init__.py" in names, package
    for policy in ("no_obstacles", "three_obstacles", "three_obstacles_no_comm"):
        assert f"aam_mujoco/assets/policies/{policy}.pt" in names
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                   check=True, capture_output=True, timeout=300)
    # -S: no site processing, so the editable install of the checkout cannot shadow the installed copy
    deps = sysconfig.get_paths()["purelib"]
    code = ("import importlib, aam_mujoco, aam_mujoco.util.paths as p; from aam_mujoco.scenario import load; "
            f"[importlib.import_module(m) for m in {packages!r}]; "
            "s = load('three_obstacles'); print(aam_mujoco.__file__); print(p.asset('evtol.xml')); print(s.name)")
    out = subprocess.run([sys.executable, "-S", "-c", code], cwd=tmp_path, capture_output=True, text=True,
                         env={"PYTHONPATH": f"{target}:{deps}", "PATH": "/usr/bin:/bin"}, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.split()
    assert lines[0].startswith(str(target)) and lines[1].startswith(str(target)) and lines[2] == "three_obstacles"
