"""`import aam_mujoco` registers the gymnasium ids and stays light (fresh interpreters), and batch pool workers
start with their BLAS/OpenMP thread limits in place although importing the package now loads numpy."""

from __future__ import annotations

import ast
import ctypes
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aam_mujoco.batch.executors import THREAD_VARS, PoolExecutor, child_environment

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("mujoco", "torch", "dm_control", "pettingzoo", "shimmy", "moviepy")


def _fresh(code: str) -> dict:
    """Runs `code` in a fresh interpreter (this checkout first on the path) and returns the JSON it prints."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_registers_the_ids_and_loads_nothing_heavy() -> None:
    got = _fresh(f"""if True:
        import json, sys, aam_mujoco, gymnasium as gym
        gym.register_envs(aam_mujoco)
        ours = {{k: v.entry_point for k, v in gym.registry.items() if k.startswith("aam_mujoco/")}}
        heavy = sorted({{m.split(".")[0] for m in sys.modules}} & set({HEAVY!r}))
        print(json.dumps({{"ids": sorted(ours), "entry_points": sorted({{type(v).__name__ for v in ours.values()}}),
                          "heavy": heavy, "version": aam_mujoco.__version__}}))""")
    assert got["heavy"] == []
    assert got["entry_points"] == ["str"]
    assert {"aam_mujoco/CorridorFields-v0", "aam_mujoco/CorridorFields-ThreeObstacles-v0",
            "aam_mujoco/CorridorFieldsNoComm-NoObstacles-v0"} <= set(got["ids"])
    assert got["version"] == "0.1.0"


def test_make_works_after_a_plain_import() -> None:
    """The issue's symptom: gym.make raised NamespaceNotFound unless aam_mujoco.envs had been imported."""
    got = _fresh("import json, gymnasium as gym, aam_mujoco\n"
                 "env = gym.make('aam_mujoco/CorridorFields-NoObstacles-v0', comm=False)\n"
                 "print(json.dumps({'shape': list(env.observation_space.shape), "
                 "'steps': env.spec.max_episode_steps}))")
    assert got["shape"][0] == 3 and got["steps"] == 30


def test_version_has_one_source() -> None:
    from aam_mujoco import __version__
    from aam_mujoco._version import __version__ as v
    from aam_mujoco.learn import checkpoint

    assert __version__ == v == checkpoint._versions()["aam_mujoco"]
    tree = ast.parse((ROOT / "aam_mujoco" / "_version.py").read_text())
    assert not [n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))]


# ------------------------------------------------------------------------------------------------ worker threads
def _openblas_threads() -> int | None:
    """The thread count numpy's OpenBLAS settled on when it loaded (None where it is not an OpenBLAS)."""
    import numpy  # noqa: F401  (loads the BLAS)

    with open("/proc/self/maps") as maps:
        paths = {line.split()[-1] for line in maps if "openblas" in line.lower() and line.rstrip().endswith(".so")}
    for path in sorted(paths):
        lib = ctypes.CDLL(path)
        for name in ("scipy_openblas_get_num_threads64_", "openblas_get_num_threads64_", "openblas_get_num_threads"):
            fn = getattr(lib, name, None)
            if fn is not None:
                return int(fn())
    return None


def report_threads(case: dict) -> dict:
    """A case function: what this worker got (its thread variables, OpenBLAS's and torch's thread counts)."""
    import torch

    return {"metrics": {"env": {v: os.environ.get(v) for v in THREAD_VARS}, "openblas": _openblas_threads(),
                        "torch": torch.get_num_threads()}}


def _run_in_pool(threads: int | None) -> dict:
    pool = PoolExecutor(1, f"{__file__}:report_threads", ("metrics",), threads)
    try:
        pool.submit({"id": "t", "seed": 0})
        lines: list[dict] = []
        deadline = time.monotonic() + 120
        while not lines and time.monotonic() < deadline:
            pool.wait(1.0)
            lines = pool.collect()
    finally:
        pool.close(interrupted=False)
    assert lines and lines[0]["status"] == "ok", lines
    return lines[0]["result"]["metrics"]


@pytest.mark.skipif(not sys.platform.startswith("linux") or (os.cpu_count() or 1) < 2,
                    reason="needs /proc and at least 2 CPUs to tell 1 thread from the default")
def test_pool_worker_starts_with_its_thread_limits(monkeypatch: pytest.MonkeyPatch) -> None:
    for var in THREAD_VARS:
        monkeypatch.delenv(var, raising=False)
    before = dict(os.environ)
    got = _run_in_pool(1)
    assert got["env"] == {v: "1" for v in THREAD_VARS}
    assert got["torch"] == 1
    if got["openblas"] is not None:      # numpy's BLAS read the limit when it loaded, before the initializer ran
        assert got["openblas"] == 1
    assert dict(os.environ) == before    # the parent's environment is left as it was


def test_a_users_own_thread_setting_wins(monkeypatch: pytest.MonkeyPatch) -> None:
    for var in THREAD_VARS:
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    assert child_environment(1) == {v: "1" for v in THREAD_VARS if v != "OMP_NUM_THREADS"}
    assert child_environment(None) == {}
