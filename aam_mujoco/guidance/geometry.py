"""Distances between eVTOLs and to obstacles (numpy, vectorised; layer 0).

Positions are (..., M, 3) with any leading axes (time, for instance); obstacle centres (..., O, 3) with the same
leading axes, radii (O,). Clearance is centre distance minus radius (negative inside a sphere). A quantity with
nothing to measure reads as +inf (one eVTOL, no obstacle present).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from aam_mujoco.guidance.sweep import nearest_in_rows, pair_rows_of, sweep_pairs
from aam_mujoco.util.jit import compiled
from aam_mujoco.util.scratch import Scratch

__all__ = ["other_indices", "pair_offsets", "separations", "nearest_separations", "obstacle_clearances",
           "nearest_clearances", "nearest_obstacles", "close_pairs", "all_pairs", "neighbour_pairs", "nearest_others",
           "nearest_in_lists", "nearest_within", "TREE_FROM", "NEAREST_TREE_FROM", "pair_tree", "Neighbourhood",
           "neighbourhood"]

TREE_FROM = 64
"""eVTOLs from which the pair queries go through a sort-and-sweep (`guidance.sweep`) or a given k-d tree; below,
one vectorised pass over every pair is cheaper. All give the same pairs, to the bit."""
_HAIR = 2e-9          # the sweep's radius beyond the asked one (relative and in metres): it misses no boundary pair
NEAREST_TREE_FROM = 512
"""eVTOLs from which `nearest_others` goes through the tree (at M = 300 the compiled pass takes 0.3 ms, the tree
0.7; at 1000, 3.5 against 1.5-2)."""


def pair_tree(positions: ArrayLike):
    """A k-d tree (scipy.spatial.cKDTree) of the (M, 3) positions: the guidance step's one spatial structure, for
    `close_pairs`, `neighbour_pairs` and `nearest_others` (each builds its own when not given one)."""
    from scipy.spatial import cKDTree  # not at import: layer 0 stays light for the pool workers

    return cKDTree(np.asarray(positions, dtype=float).reshape(-1, 3))


class Neighbourhood(NamedTuple):
    """The guidance step's one spatial query (`neighbourhood`): every pair (first[p], second[p]), first < second in
    lexicographic order, at most `radius` apart (and possibly a few just beyond), their squared distances
    d2 = (dx² + dy²) + dz² (the sum `neighbour_pairs` tests) and the candidates tested."""

    radius: float
    first: np.ndarray
    second: np.ndarray
    d2: np.ndarray
    examined: int

    def within(self, positions: ArrayLike, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """The pairs within `radius` <= self.radius by the test of `neighbour_pairs` (np.einsum's squared distance
        at most (radius (1 + 1e-9) + 1e-9)²): decided on d2 but for a relative 1e-12 about the bound, where the
        einsum sum itself decides (the two sums differ by a few ulp at most)."""
        bound = (radius * (1.0 + 1e-9) + 1e-9) ** 2
        keep = self.d2 <= bound * (1.0 - 1e-12)
        edge = np.flatnonzero(~keep & (self.d2 <= bound * (1.0 + 1e-12)))
        if edge.size:
            q = np.asarray(positions, dtype=float).reshape(-1, 3)
            d = q[self.first[edge]] - q[self.second[edge]]
            keep[edge] = np.einsum("pk,pk->p", d, d) <= bound
        return self.first[keep], self.second[keep]


def neighbourhood(positions: ArrayLike, radius: float, buffers: Scratch | None = None) -> Neighbourhood:
    """The pairs of the (M, 3) positions within `radius` (m), by one sort-and-sweep (`guidance.sweep`), for
    `neighbour_pairs`, `nearest_others` and the field's pairs at any radius up to it; its arrays are views into
    `buffers` when given (valid until their next use)."""
    q = np.asarray(positions, dtype=float).reshape(-1, 3)
    return Neighbourhood(float(radius), *sweep_pairs(q, radius * (1.0 + _HAIR) + _HAIR, buffers))


def other_indices(count: int) -> np.ndarray:
    """(M, M-1) int: row i lists every eVTOL but i, in index order."""
    return np.array([[j for j in range(count) if j != i] for i in range(count)], dtype=int).reshape(count, count - 1)


def pair_offsets(positions: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(offsets (..., M, M, 3) q_i − q_j, distances (..., M, M) with +inf on the diagonal)."""
    q = np.asarray(positions, dtype=float)
    diff = q[..., :, None, :] - q[..., None, :, :]
    d = np.linalg.norm(diff, axis=-1)
    m = q.shape[-2]
    d[..., np.arange(m), np.arange(m)] = np.inf
    return diff, d


def close_pairs(positions: ArrayLike, radius: float, tree=None) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays (i, j), i < j, of every pair of the (M, 3) positions at most `radius` apart (and possibly a
    few just beyond: the k-d tree is asked for radius (1 + 1e-9) + 1e-9, so that a caller filtering on its own
    distance at the boundary misses none), from a k-d tree (`tree`: `pair_tree` of these positions, else built
    here): O(M log M) for sparse neighbourhoods."""
    q = np.asarray(positions, dtype=float).reshape(-1, 3)
    if q.shape[0] < 2:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    tree = pair_tree(q) if tree is None else tree
    pairs = tree.query_pairs(radius * (1.0 + 1e-9) + 1e-9, output_type="ndarray")
    return pairs[:, 0].astype(np.intp), pairs[:, 1].astype(np.intp)


def all_pairs(count: int) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays (i, j), i < j, of every pair of `count` eVTOLs, in lexicographic order (np.triu_indices)."""
    k = np.arange(count)
    i = np.repeat(k, count - 1 - k)
    start = k * (2 * count - k - 1) // 2                        # where the pairs of eVTOL k begin
    return i, np.arange(i.size) - start[i] + i + 1


def neighbour_pairs(positions: ArrayLike, radius: float, every: tuple[np.ndarray, np.ndarray] | None = None,
                    tree=None, counter: list[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The one pair query of a guidance step: index arrays (i, j), i < j, in lexicographic order, of the pairs of the
    (M, 3) positions at most `radius` (m) apart (with a relative 1e-9 to spare); all pairs (`every`, when given:
    `all_pairs` (M)) when the radius is infinite. From TREE_FROM eVTOLs the candidates of `tree` (a `Neighbourhood`
    of at least this radius, or a k-d tree), else of a sort-and-sweep, the same pairs. `counter[0]` (when given)
    grows by the candidate pairs examined (the work, not timed)."""
    q = np.asarray(positions, dtype=float).reshape(-1, 3)
    m = q.shape[0]
    bound = (radius * (1.0 + 1e-9) + 1e-9) ** 2
    if math.isfinite(radius) and m >= TREE_FROM and (tree is None or isinstance(tree, Neighbourhood)):
        near = tree if isinstance(tree, Neighbourhood) and radius <= tree.radius else neighbourhood(q, radius)
        if counter is not None:
            counter[0] += near.examined
        return near.within(q, radius)
    if math.isfinite(radius) and m >= TREE_FROM:                           # a superset: the test below decides
        i, j = close_pairs(q, radius * (1.0 + 1e-9) + 1e-9, tree)
        i, j = np.divmod(np.sort(i * m + j), m)                            # lexicographic order
    else:
        i, j = all_pairs(m) if every is None else every
    if counter is not None:
        counter[0] += int(i.size)
    if not math.isfinite(radius):
        return i, j
    d = q[i] - q[j]
    keep = np.einsum("pk,pk->p", d, d) <= bound
    return i[keep], j[keep]


def nearest_others(positions: ArrayLike, k: int, tree=None) -> np.ndarray:
    """(M, min(k, M-1)) int: row i holds the k eVTOLs nearest to i (not i; a tie goes to the lower index), in
    index order. From the pairs of a `Neighbourhood` (`tree`) when each eVTOL's k-th nearest among them is within
    its radius; else below NEAREST_TREE_FROM eVTOLs one compiled pass over every pair (O(M²), about 2 ns a pair),
    from it the candidates within each eVTOL's k-th distance from a k-d tree (`tree`, else built here), then
    `nearest_in_lists`: the same rows."""
    q = np.ascontiguousarray(np.asarray(positions, dtype=float).reshape(-1, 3))
    m = q.shape[0]
    n = max(min(int(k), m - 1), 0)
    if isinstance(tree, Neighbourhood):
        out = nearest_within(q, *pair_rows_of(tree.first, tree.second, m), tree.radius, n)
        if out is not None:
            return out
        tree = None
    if n and m >= NEAREST_TREE_FROM:
        return _nearest_from_tree(q, n, pair_tree(q) if tree is None else tree)
    out = np.empty((m, n), dtype=np.intp)
    if n:
        _nearest_rows(q, out)
    return out


def nearest_within(positions: ArrayLike, start: np.ndarray, others: np.ndarray, radius: float, k: int
                   ) -> np.ndarray | None:
    """`nearest_others` (q, k) from each eVTOL's others[start[i]:start[i + 1]], a list holding every other one
    within `radius` (m); None where some eVTOL's k-th nearest in it is beyond `radius` (or it has fewer than k)."""
    q = np.ascontiguousarray(np.asarray(positions, dtype=float).reshape(-1, 3))
    m = q.shape[0]
    out = np.empty((m, max(min(int(k), m - 1), 0)), dtype=np.intp)
    if out.shape[1] and not nearest_in_rows(q, _c_intp(start), _c_intp(others), float(radius), out):
        return None
    return out


def _c_intp(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.intp)


_TREE_SPARE = 4       # neighbours asked of the tree beyond the n + 1 nearest (ties at the n-th distance)


def _nearest_from_tree(q: np.ndarray, n: int, tree) -> np.ndarray:
    """nearest_others from a k-d tree: the n + 1 + _TREE_SPARE nearest of each eVTOL (itself included), those within
    a hair beyond its n-th distance, the exact n nearest among them; the compiled pass over every pair instead if
    some eVTOL has more ties than the spare holds."""
    m = q.shape[0]
    kk = min(n + 1 + _TREE_SPARE, m)
    dist, idx = tree.query(q, k=kk)
    lim = dist[:, n] * (1.0 + 1e-9) + 1e-9
    if kk < m and not (dist[:, -1] > lim).all():
        out = np.empty((m, n), dtype=np.intp)
        _nearest_rows(q, out)
        return out
    keep = (dist <= lim[:, None]) & (idx != np.arange(m)[:, None])
    start = np.zeros(m + 1, dtype=np.intp)
    np.cumsum(keep.sum(axis=1), out=start[1:])
    return nearest_in_lists(q, start, idx[keep].astype(np.intp), n)


def nearest_in_lists(positions: ArrayLike, start: np.ndarray, candidates: np.ndarray, k: int) -> np.ndarray:
    """(M, k) int: the k nearest of each eVTOL i among its candidates ``candidates[start[i]:start[i + 1]]`` (a tie to
    the lower index), in index order; a row with fewer than k candidates is padded with i itself."""
    q = np.asarray(positions, dtype=float).reshape(-1, 3)
    m = q.shape[0]
    count = np.diff(start)
    width = max(int(count.max(initial=0)), int(k), 1)
    index = np.repeat(np.arange(m)[:, None], width, axis=1)
    index[np.repeat(np.arange(m), count), np.arange(candidates.size) - np.repeat(start[:-1], count)] = candidates
    d = q[:, None, :] - q[index]
    d = np.sqrt((d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) + d[..., 2] * d[..., 2])
    d[np.arange(width) >= count[:, None]] = np.inf
    order = np.lexsort((index, d), axis=-1)[:, :k]
    return np.sort(np.take_along_axis(index, order, axis=1), axis=1).astype(np.intp)


@compiled(nogil=True)
def _nearest_rows(q: np.ndarray, out: np.ndarray) -> None:
    """nearest_others into out (M, n): the n smallest distances kept sorted, a later (higher) index never
    displacing an equal distance; d² beyond the n-th kept prunes (sqrt is monotonic, so it can only tie or lose)."""
    m, n = q.shape[0], out.shape[1]
    dist, sq = np.empty(n), np.empty(n)
    idx = np.empty(n, dtype=np.intp)
    for i in range(m):
        kept = 0
        for j in range(m):
            if j == i:
                continue
            dx, dy, dz = q[i, 0] - q[j, 0], q[i, 1] - q[j, 1], q[i, 2] - q[j, 2]
            d2 = (dx * dx + dy * dy) + dz * dz
            if kept == n and not d2 <= sq[n - 1]:
                continue
            d = math.sqrt(d2)
            if kept < n:
                pos = kept
                kept += 1
            elif d < dist[n - 1]:
                pos = n - 1
            else:
                continue
            while pos > 0 and dist[pos - 1] > d:
                dist[pos], sq[pos], idx[pos] = dist[pos - 1], sq[pos - 1], idx[pos - 1]
                pos -= 1
            dist[pos], sq[pos], idx[pos] = d, d2, j
        out[i] = np.sort(idx)


def separations(positions: ArrayLike) -> np.ndarray:
    """(..., M, M) eVTOL-eVTOL distances, +inf on the diagonal."""
    return pair_offsets(positions)[1]


def nearest_separations(positions: ArrayLike) -> np.ndarray:
    """(..., M) distance of each eVTOL to its nearest neighbour (+inf for a platoon of one)."""
    q = np.asarray(positions, dtype=float)
    if q.shape[-2] < 2:
        return np.full(q.shape[:-1], np.inf)
    return separations(q).min(axis=-1)


def obstacle_clearances(positions: ArrayLike, centres: ArrayLike, radii: ArrayLike) -> np.ndarray:
    """(..., M, O) clearance of each eVTOL from each obstacle's surface, m."""
    q = np.asarray(positions, dtype=float)
    c = np.asarray(centres, dtype=float)
    r = np.asarray(radii, dtype=float).reshape(-1)
    return np.linalg.norm(q[..., :, None, :] - c[..., None, :, :], axis=-1) - r


def nearest_clearances(positions: ArrayLike, centres: ArrayLike, radii: ArrayLike,
                       active: ArrayLike | None = None) -> np.ndarray:
    """(M,) clearance of each eVTOL from the nearest present obstacle (+inf when none is present)."""
    q = np.asarray(positions, dtype=float)
    c = np.asarray(centres, dtype=float).reshape(-1, 3)
    r = np.asarray(radii, dtype=float).reshape(-1)
    if active is not None:
        keep = np.asarray(active, dtype=bool).reshape(-1)
        c, r = c[keep], r[keep]
    if r.size == 0:
        return np.full(q.shape[0], np.inf)
    return obstacle_clearances(q, c, r).min(axis=1)


def nearest_obstacles(positions: ArrayLike, centres: ArrayLike, radii: ArrayLike, active: ArrayLike, k: int,
                      scale: float, none_clearance: float) -> np.ndarray:
    """(M, k, 4): the k nearest present obstacles of each eVTOL, centre offset / scale and clearance / scale
    (clipped to [-1, none_clearance]); missing ones read as offset 0, clearance `none_clearance`."""
    q = np.asarray(positions, dtype=float)
    m = q.shape[0]
    out = np.zeros((m, k, 4))
    out[:, :, 3] = none_clearance
    keep = np.asarray(active, dtype=bool).reshape(-1)
    if not keep.any():
        return out
    c = np.asarray(centres, dtype=float).reshape(-1, 3)[keep]
    r = np.asarray(radii, dtype=float).reshape(-1)[keep]
    rel = c[None, :, :] - q[:, None, :]
    clearance = np.linalg.norm(rel, axis=2) - r[None, :]
    n = min(k, rel.shape[1])
    order = np.argsort(clearance, axis=1)[:, :n]
    rows = np.arange(m)[:, None]
    out[:, :n, :3] = rel[rows, order] / scale
    out[:, :n, 3] = np.clip(clearance[rows, order] / scale, -1.0, none_clearance)
    return out
