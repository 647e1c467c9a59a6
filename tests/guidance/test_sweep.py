"""guidance.sweep (the sort-and-sweep pair query) and geometry.Neighbourhood against brute forces written from their
definitions: the pairs within a radius in lexicographic order with their squared distances, the smallest squared
distance, the k nearest others (a tie to the lower index), on random fleets, grids full of ties, a line along one
axis, coincident points and 0 or 1 eVTOL."""

from __future__ import annotations

import numpy as np
import pytest

from aam_mujoco.guidance import geometry as G
from aam_mujoco.guidance import sweep as S
from aam_mujoco.util.scratch import Scratch
from tests.guidance.test_geometry import brute_nearest, brute_pairs, grid


def squared(q: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    d = q[i] - q[j]
    return (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2]


def fleets(m: int) -> list[np.ndarray]:
    rng = np.random.default_rng(m)
    line = np.column_stack([np.zeros(m), np.arange(m) * 30.0, np.full(m, 80.0)])
    return [grid(-(-m // 10), 10)[:m], rng.uniform(-300.0, 300.0, (m, 3)), line, line[::-1].copy(),
            np.repeat(rng.uniform(-100.0, 100.0, (-(-m // 2), 3)), 2, axis=0)[:m]]


@pytest.mark.parametrize("m", [0, 1, 2, 3, 64, 200])
@pytest.mark.parametrize("radius", [0.0, 30.0, 61.0, 1e4])
def test_sweep_pairs_equal_the_brute_force(m: int, radius: float) -> None:
    for q in fleets(m):
        i, j, d2, examined = S.sweep_pairs(q, radius)
        a, b = np.triu_indices(m, 1)
        keep = squared(q, a, b) <= radius * radius
        np.testing.assert_array_equal(i, a[keep])
        np.testing.assert_array_equal(j, b[keep])
        np.testing.assert_array_equal(d2, squared(q, a, b)[keep])
        assert i.size <= examined <= a.size


@pytest.mark.parametrize("m", [0, 1, 2, 5, 64, 200])
def test_smallest_squared_distance_is_the_brute_force(m: int) -> None:
    for q in fleets(m):
        a, b = np.triu_indices(m, 1)
        want = float(squared(q, a, b).min()) if a.size else np.inf
        assert S.sweep_min_sq(q) == want


@pytest.mark.parametrize("m", [64, 65, 300])
@pytest.mark.parametrize("radius", [30.0, 61.0, 95.0])
def test_neighbourhood_pairs_at_any_smaller_radius_equal_the_brute_force(m: int, radius: float) -> None:
    """neighbour_pairs from one Neighbourhood of a larger radius: the brute force's pairs (np.einsum's test)."""
    for q in fleets(m):
        near = G.neighbourhood(q, 120.0)
        got = G.neighbour_pairs(q, radius, tree=near)
        want = brute_pairs(q, radius)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])


@pytest.mark.parametrize("m", [2, 5, 64, 200])
@pytest.mark.parametrize("k", [1, 2, 6])
@pytest.mark.parametrize("radius", [10.0, 61.0, 1e4])
def test_nearest_from_a_neighbourhood_equal_the_brute_force(m: int, k: int, radius: float) -> None:
    """The k nearest from a Neighbourhood's rows, or (k-th beyond its radius) from the fallback: the same rows."""
    for q in fleets(m):
        np.testing.assert_array_equal(G.nearest_others(q, k, G.neighbourhood(q, radius)), brute_nearest(q, k))


def test_nearest_in_rows_refuses_when_the_kth_is_beyond_the_radius() -> None:
    q = grid(3, 10)
    near = G.neighbourhood(q, 31.0)
    start, others = S.pair_rows_of(near.first, near.second, q.shape[0])
    out = np.empty((q.shape[0], 2), dtype=np.intp)
    assert S.nearest_in_rows(q, start, others, 31.0, out)
    assert not S.nearest_in_rows(q, start, others, 29.0, out)        # a 30 m neighbour is beyond 29 m
    out = np.empty((q.shape[0], 5), dtype=np.intp)
    assert not S.nearest_in_rows(q, start, others, 31.0, out)        # corners have 2 within 31 m


def test_sweep_work_grows_at_most_as_m_log_m() -> None:
    """The candidates the sweep tests (counted, not timed) on grids of 100, 300 and 1000 at a fixed radius."""
    work = {m: G.neighbourhood(grid(m // 10, 10), 95.0).examined for m in (100, 300, 1000)}
    for a, b in ((100, 300), (300, 1000), (100, 1000)):
        assert work[b] / work[a] <= (b * np.log(b)) / (a * np.log(a)), work


@pytest.mark.parametrize("m", [3, 64, 200])
@pytest.mark.parametrize("radius", [10.0, 61.0, 1e4])
def test_nearest_within_rows_is_the_brute_force_or_none(m: int, radius: float) -> None:
    """nearest_within over rows of every pair within the radius (in any order): the brute force's rows, or None
    exactly where some eVTOL's k-th nearest is beyond the radius."""
    for q in fleets(m):
        i, j, _, _ = S.sweep_pairs(q, radius)
        order = np.random.default_rng(m).permutation(i.size)
        start, others = S.pair_rows_of(j[order], i[order], m)
        want = brute_nearest(q, 2)
        kth = np.sort(np.linalg.norm(q[:, None] - q[None], axis=2) + np.diag(np.full(m, np.inf)), axis=1)[:, 1]
        got = G.nearest_within(q, start, others, radius, 2)
        if (kth <= radius).all():
            np.testing.assert_array_equal(got, want)
        else:
            assert got is None


def test_reused_buffers_give_the_fresh_pairs() -> None:
    """One Scratch through fleets of growing and shrinking size: each call equals a call without buffers."""
    buffers = Scratch()
    for m in (64, 300, 5, 200):
        for q in fleets(m):
            got = [np.copy(a) for a in S.sweep_pairs(q, 61.0, buffers)[:3]]
            want = S.sweep_pairs(q, 61.0)[:3]
            for a, b in zip(got, want, strict=True):
                np.testing.assert_array_equal(a, b)
