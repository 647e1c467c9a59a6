"""Behaviour pinned by golden files: the runner's and the twin's metrics and the gym env's first steps, to 1e-12.

The files were recorded before the layer-2 redesign moved the code, so that moving it changed no number. A change
that alters them on purpose regenerates them with

    MUJOCO_GL=egl .venv/bin/python -m tests.golden.record

and quotes the per-key differences in its issue note (`git diff tests/golden/`).

The SIM's rates are pinned to 1e-9 instead: its power and phase iterations amplify the last bits that differ between
machines (OpenBLAS picks its kernels by CPU model; library releases differ).
On 2026-12-22 (AMD EPYC, mujoco 4.2.0) the rates of two dqn runs differed from the files by 1e-10 relative, while
every other metric agreed to 1e-12.
"""

from __future__ import annotations

import json
import math
from functools import cache
from typing import Any

import numpy as np
import pytest

from tests.golden.record import GOLDEN, cases, env_record, run_record

TOL = 1e-12
RATE_TOL = 1e-9          # the SIM's rates: BLAS rounding of another CPU, amplified by the iterations


@cache
def _golden(name: str) -> Any:
    return json.loads((GOLDEN / name).read_text())


def _differences(got: Any, want: Any, path: str = "") -> list[str]:
    """Where `got` and `want` differ (floats by more than TOL relative to max(1, |want|))."""
    if isinstance(want, dict):
        if not isinstance(got, dict) or set(got) != set(want):
            return [f"{path}: keys {sorted(got) if isinstance(got, dict) else got!r} != {sorted(want)}"]
        return [d for k in want for d in _differences(got[k], want[k], f"{path}.{k}")]
    if isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            return [f"{path}: {got!r} != {want!r}"]
        return [d for i, (g, w) in enumerate(zip(got, want, strict=True)) for d in _differences(g, w, f"{path}[{i}]")]
    if isinstance(want, float) and not isinstance(got, bool) and isinstance(got, (int, float)):
        tol = RATE_TOL if "rate" in path.rsplit(".", 1)[-1] else TOL
        if math.isclose(got, want, rel_tol=0.0, abs_tol=tol * max(1.0, abs(want))):
            return []
        return [f"{path}: {got!r} != {want!r}"]
    return [] if got == want and type(got) is type(want) else [f"{path}: {got!r} != {want!r}"]


def test_differences_finds_what_differs() -> None:
    assert _differences({"a": [1.0, None]}, {"a": [1.0, None]}) == []
    assert _differences({"a": 1.0 + 1e-13}, {"a": 1.0}) == []
    assert _differences({"a": [1.0, 2.0]}, {"a": [1.0, 2.0 + 1e-9]}) == [".a[1]: 2.0 != 2.000000001"]
    assert _differences({"a": True}, {"a": 1}) and _differences({"b": 1}, {"a": 1})
    assert _differences({"sum_rate": 1.0 + 1e-10}, {"sum_rate": 1.0}) == []
    assert _differences({"rate_per_evtol": [1.0 + 1e-8]}, {"rate_per_evtol": [1.0]})


@pytest.mark.parametrize(("name", "variant", "scheme"), cases())
def test_run_metrics_match_the_golden_file(name: str, variant: str, scheme: str) -> None:
    key = f"{name}/{variant}/{scheme}"
    assert _differences(run_record(name, variant, scheme), _golden("runs.json")[key], key) == []


def test_env_observations_and_rewards_match_the_golden_file() -> None:
    got, want = env_record(), _golden("env.json")
    np.testing.assert_allclose(got["rewards"], want["rewards"], rtol=TOL, atol=TOL)
    np.testing.assert_allclose(got["observations"], want["observations"], rtol=0, atol=0)
