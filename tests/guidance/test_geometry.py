"""guidance.geometry.nearest_others (one compiled pass with a pruned insertion) against a brute force written from
its definition (the k nearest others by distance, a tie to the lower index, rows in index order), on random fleets,
on grids and lines full of ties, and on coincident points."""

from __future__ import annotations

import numpy as np
import pytest

from aam_mujoco.guidance import geometry as G


def brute_nearest(q: np.ndarray, k: int) -> np.ndarray:
    m = q.shape[0]
    rows = []
    for i in range(m):
        d = np.sqrt(((q[i] - q) ** 2).sum(axis=1))
        others = sorted((float(d[j]), j) for j in range(m) if j != i)
        rows.append(sorted(j for _, j in others[:k]))
    return np.array(rows, dtype=np.intp).reshape(m, min(k, m - 1))


def grid(rows: int, cols: int, spacing: float = 30.0) -> np.ndarray:
    x, y = np.meshgrid(np.arange(cols) * spacing, np.arange(rows) * spacing)
    return np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 100.0)])


@pytest.fixture(params=[False, True], ids=["compiled", "tree"])
def tree_path(request, monkeypatch) -> bool:
    """Both paths of nearest_others: the compiled pass over every pair, and the k-d tree's (from 2 eVTOLs)."""
    if request.param:
        monkeypatch.setattr(G, "NEAREST_TREE_FROM", 2)
    return request.param


@pytest.mark.parametrize("m", [2, 5, 40, 64, 65, 200])
@pytest.mark.parametrize("k", [1, 2, 6])
def test_random_fleets_match_the_brute_force(m: int, k: int, tree_path: bool) -> None:
    q = np.random.default_rng(m * 10 + k).uniform(-500.0, 500.0, (m, 3))
    np.testing.assert_array_equal(G.nearest_others(q, k), brute_nearest(q, k))


@pytest.mark.parametrize("shape", [(3, 3), (8, 8), (10, 12), (15, 16)])
@pytest.mark.parametrize("k", [1, 2, 4, 5, 9])
def test_grids_full_of_ties_go_to_the_lower_index(shape: tuple[int, int], k: int, tree_path: bool) -> None:
    q = grid(*shape)
    got = G.nearest_others(q, k)
    np.testing.assert_array_equal(got, brute_nearest(q, k))
    assert np.all(np.diff(got, axis=1) > 0)                     # index order, no repeats
    assert not np.any(got == np.arange(q.shape[0])[:, None])    # never itself


def test_a_line_of_equal_spacing_and_coincident_points(tree_path: bool) -> None:
    line = np.column_stack([np.arange(100) * 30.0, np.zeros(100), np.full(100, 80.0)])
    np.testing.assert_array_equal(G.nearest_others(line, 2), brute_nearest(line, 2))
    same = np.zeros((70, 3))                                    # every distance 0: the lowest indices
    np.testing.assert_array_equal(G.nearest_others(same, 3), brute_nearest(same, 3))


def test_fewer_eVTOLs_than_asked_and_none(tree_path: bool) -> None:
    q = np.random.default_rng(0).normal(size=(4, 3))
    np.testing.assert_array_equal(G.nearest_others(q, 10), np.array([[j for j in range(4) if j != i]
                                                                     for i in range(4)]))
    assert G.nearest_others(q[:1], 3).shape == (1, 0) and G.nearest_others(q, 0).shape == (4, 0)


def test_nearest_in_lists_is_the_brute_force_over_each_eVTOLs_candidates() -> None:
    rng = np.random.default_rng(7)
    q = np.round(rng.uniform(-200.0, 200.0, (40, 3)) / 30.0) * 30.0        # a lattice: ties everywhere
    blocks = np.repeat(np.arange(8), 5)                                    # 8 platoons of 5: pairs within each
    i, j = np.triu_indices(40, 1)
    keep = blocks[i] == blocks[j]
    from aam_mujoco.guidance.field_kernel import neighbour_rows

    start, cand = neighbour_rows(i[keep].astype(np.intp), j[keep].astype(np.intp), 40)
    for k in (1, 2, 4, 6):
        got = G.nearest_in_lists(q, start, cand, k)
        for e in range(40):
            mates = [b for b in range(40) if blocks[b] == blocks[e] and b != e]
            d = {b: float(np.sqrt(((q[e] - q[b]) ** 2).sum())) for b in mates}
            want = sorted(sorted(mates, key=lambda b: (d[b], b))[:k] + [e] * max(0, k - len(mates)))
            assert got[e].tolist() == want


def brute_pairs(q: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    i, j = np.triu_indices(q.shape[0], 1)
    d = q[i] - q[j]
    keep = np.einsum("pk,pk->p", d, d) <= (radius * (1.0 + 1e-9) + 1e-9) ** 2
    return i[keep], j[keep]


@pytest.mark.parametrize("m", [0, 1, 2, 63, 64, 65, 300])
@pytest.mark.parametrize("radius", [0.0, 30.0, 61.0, 1e4])
def test_tree_pairs_equal_the_brute_force(m: int, radius: float) -> None:
    """neighbour_pairs (k-d tree from TREE_FROM eVTOLs) gives the brute force's pairs, in its order: on a grid whose
    spacing is the radius (ties at the boundary), with coincident points, and for none or one eVTOL."""
    rng = np.random.default_rng(m)
    for q in (grid(-(-m // 10), 10)[:m], rng.uniform(-300.0, 300.0, (m, 3)),
              np.repeat(rng.uniform(-100.0, 100.0, (-(-m // 2), 3)), 2, axis=0)[:m]):
        got = G.neighbour_pairs(q, radius)
        want = brute_pairs(q, radius)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        tree = G.pair_tree(q) if m else None
        np.testing.assert_array_equal(G.neighbour_pairs(q, radius, tree=tree)[1], want[1])
    every = G.neighbour_pairs(grid(7, 10), np.inf)
    np.testing.assert_array_equal(np.stack(every), np.stack(np.triu_indices(70, 1)))


def test_pair_work_grows_at_most_as_m_log_m() -> None:
    """The candidate pairs a query examines (its counter, not a timing) on grids of 100, 300 and 1000 eVTOLs at a
    fixed radius grow at most as M log M (the O(M²) pass would grow 100-fold from 100 to 1000)."""
    work = {}
    for m in (100, 300, 1000):
        counter = [0]
        G.neighbour_pairs(grid(m // 10, 10), 95.0, counter=counter)
        work[m] = counter[0]
    for a, b in ((100, 300), (300, 1000), (100, 1000)):
        assert work[b] / work[a] <= (b * np.log(b)) / (a * np.log(a)), work
    assert G.nearest_others(grid(100, 10), 2).shape == (1000, 2)
