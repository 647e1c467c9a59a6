"""The JIT cache fallback: a cache folder that cannot be written compiles uncached with one warning line; a
truncated cache index or data file is dropped and recompiled. Each case in a fresh interpreter (numba decides
its cache when a module is imported)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PROBE = ("import numpy as np\n"
         "from aam_mujoco.safety import kernel\n"
         "from aam_mujoco.physics import kernels\n"
         "print('ok', kernel.can_bind(1.0, 1.0, 2.0), float(kernels._max(1.0, 2.0)))\n")


def _run(cache_dir: Path, *, locators: str | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_CACHE_DIR=str(cache_dir))
    env.pop("NUMBA_DISABLE_JIT", None)
    if locators:
        env["NUMBA_CACHE_LOCATOR_CLASSES"] = locators
    return subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, timeout=600)


def test_unwritable_cache_compiles_uncached_with_one_warning_line(tmp_path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    # only NUMBA_CACHE_DIR may hold the cache (as a read-only install leaves it), and it cannot be made: a path
    # below a regular file (as root a chmod'ed folder is still writable)
    res = _run(blocker / "cache", locators="UserProvidedCacheLocator")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok True 2.0"
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, res.stderr
    assert "NumbaCacheWarning" in lines[0] and "without a cache" in lines[0]


def test_truncated_cache_files_are_recompiled(tmp_path) -> None:
    cache = tmp_path / "cache"
    first = _run(cache)
    assert first.returncode == 0, first.stderr
    index = sorted(cache.rglob("*.nbi"))
    data = sorted(cache.rglob("*.nbc"))
    assert index and data
    for path in (index[0], data[-1]):
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    damaged = {p: p.stat().st_size for p in (index[0], data[-1])}
    for _ in range(2):                                   # the damaged run and the one after it both succeed
        res = _run(cache)
        assert res.returncode == 0, res.stderr
        assert res.stdout.strip() == "ok True 2.0"
        assert "Traceback" not in res.stderr
    assert all(p.is_file() for p in damaged)             # rewritten by the recompilation, whole again
    assert any(p.stat().st_size > size for p, size in damaged.items())
