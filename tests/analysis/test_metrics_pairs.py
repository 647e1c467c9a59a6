"""The row-by-row pair pass of metrics (min_separation, losses_of_separation) against the direct (T, pairs, 3)
formula it replaced: the same numbers to the last bit, the same episodes in the same order."""

from __future__ import annotations

import numpy as np
import pytest

from aam_mujoco.analysis import metrics
from aam_mujoco.analysis.metrics import losses_of_separation, min_separation


def _direct(times: np.ndarray, p: np.ndarray, separation: float) -> tuple[float, list[dict], float]:
    """The reference: every pair's distance at once with np.linalg.norm, episodes column by column."""
    i, j = np.triu_indices(p.shape[1], 1)
    d = np.linalg.norm(p[:, i] - p[:, j], axis=2)
    below = d < separation
    episodes = []
    for k in np.flatnonzero(below.any(axis=0)):
        col = np.concatenate([[False], below[:, k], [False]]).astype(np.int8)
        for a, b in zip(np.flatnonzero(np.diff(col) == 1), np.flatnonzero(np.diff(col) == -1), strict=True):
            episodes.append({"time_s": float(times[a]), "pair": [int(i[k]), int(j[k])],
                             "min_separation_m": float(d[a:b, k].min())})
    episodes.sort(key=lambda e: e["time_s"])
    return float(d.min()), episodes, float(np.count_nonzero(below.any(axis=1)) * 0.05)


@pytest.mark.parametrize("tree", [False, True])
@pytest.mark.parametrize("count,seed", [(2, 9), (7, 1), (40, 2)])
def test_pair_pass_equals_the_direct_formula(count, seed, tree, monkeypatch):
    """Random walks that cross the separation distance many times: min, episodes and time below all equal, by the
    rows of every pair and by the sort-and-sweep per sample (the path from SERIES_SWEEP_FROM eVTOLs)."""
    if tree:
        monkeypatch.setattr(metrics, "SERIES_SWEEP_FROM", 2)
    rng = np.random.default_rng(seed)
    T = 200
    start = rng.uniform(-20.0, 20.0, (1, count, 3)) * count ** (1.0 / 3.0)
    p = start + np.cumsum(rng.normal(0.0, 1.5, (T, count, 3)), axis=0)
    times = 0.05 * np.arange(1, T + 1)
    want_min, want_eps, want_s = _direct(times, p, 25.0)
    assert want_eps                                       # the case exercises episodes
    assert min_separation(p) == want_min
    eps, s = losses_of_separation(times, p, 25.0, 0.05)
    assert eps == want_eps and s == want_s


def test_one_evtol_has_no_pairs():
    """One eVTOL: no separation, no episodes."""
    p = np.zeros((5, 1, 3))
    assert min_separation(p) is None
    assert losses_of_separation(np.arange(5.0), p, 10.0, 1.0) == ([], 0.0)
