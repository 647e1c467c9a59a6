"""Sort-and-sweep pair queries of a fleet (compiled; layer 0): the guidance step's one spatial query.

The points are sorted along the axis of their largest extent; a sweep along it tests only the pairs closer than the
radius on that axis. Pairs come out in lexicographic order (i < j), with each squared distance summed as
(dx² + dy²) + dz², the order `geometry` and the metrics sum it in. Derivation and costs: docs/safety.md
("The neighbour structure").
"""

from __future__ import annotations

import math

import numpy as np

from aam_mujoco.util.jit import compiled
from aam_mujoco.util.scratch import Scratch

__all__ = ["sweep_order", "sweep_pairs", "sweep_min_sq", "nearest_in_rows", "pair_rows_of"]


def sweep_order(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(order (M,) of the points along the axis of their largest extent, their coordinates on it in that order)."""
    q = np.ascontiguousarray(q, dtype=float).reshape(-1, 3)
    order = np.arange(q.shape[0], dtype=np.intp)
    xs = np.empty(q.shape[0])
    if not _insertion_order(q, order, xs):          # far from index order: sort outright
        order = np.argsort(xs, kind="stable").astype(np.intp)
        xs = np.ascontiguousarray(xs[order])
    return order, xs


@compiled(nogil=True)
def _insertion_order(q: np.ndarray, order: np.ndarray, xs: np.ndarray) -> bool:
    """xs = the coordinates on the axis of largest extent; `order` (index order on entry, reversed where the last
    point comes before the first) sorted by them by insertion, which a fleet numbered along its formation needs
    few moves for; False (xs in index order, order unfinished) once the moves exceed 16 M."""
    m = q.shape[0]
    axis, extent = 0, -1.0
    for k in range(3):
        lo, hi = np.inf, -np.inf
        for i in range(m):
            lo, hi = min(lo, q[i, k]), max(hi, q[i, k])
        if hi - lo > extent:
            axis, extent = k, hi - lo
    if m and q[m - 1, axis] < q[0, axis]:
        order[:] = order[::-1].copy()
    for i in range(m):
        xs[i] = q[order[i], axis]
    moves, budget = 0, 16 * m
    for a in range(1, m):
        i, x = order[a], xs[a]
        b = a
        while b > 0 and xs[b - 1] > x:
            xs[b], order[b] = xs[b - 1], order[b - 1]
            b -= 1
            moves += 1
        xs[b], order[b] = x, i
        if moves > budget:
            for k in range(m):
                xs[k] = q[k, axis]
            return False
    return True


def sweep_pairs(q: np.ndarray, radius: float, buffers: Scratch | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(i, j, d2, examined): every pair of the (M, 3) positions with d2 = (dx² + dy²) + dz² <= radius², i < j in
    lexicographic order, and the number of candidate pairs the sweep tested (the work, not timed); i, j and d2
    are views into `buffers` when given (valid until its next use)."""
    q = np.ascontiguousarray(q, dtype=float).reshape(-1, 3)
    m = q.shape[0]
    if m < 2 or not radius >= 0.0:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty.copy(), np.zeros(0), 0
    take = (buffers or Scratch()).take
    order, xs = sweep_order(q)
    by_lo, by_hi = np.zeros(m + 1, dtype=np.intp), np.zeros(m + 1, dtype=np.intp)
    examined = _sweep_count(q, order, xs, radius, by_lo, by_hi)
    np.cumsum(by_lo, out=by_lo)
    np.cumsum(by_hi, out=by_hi)
    n = int(by_lo[m])
    lo, sq = take("lo", n + 1, np.intp), take("sq", n + 1, np.float64)
    _sweep_fill(q, order, xs, radius, by_hi, lo, sq)
    first, second, d2 = take("first", n, np.intp), take("second", n, np.intp), take("d2", n, np.float64)
    _by_first(by_hi, lo, sq, by_lo, first, second, d2)
    return first, second, d2, int(examined)


@compiled(nogil=True)
def _sweep_count(q: np.ndarray, order: np.ndarray, xs: np.ndarray, radius: float, by_lo: np.ndarray,
                 by_hi: np.ndarray) -> int:
    """by_lo[i + 1], by_hi[j + 1] = the pairs (i, j), i < j, within radius that i (j) is the first (second) of;
    returns the candidates tested (the counts branch-free)."""
    m, r2, examined = order.shape[0], radius * radius, 0
    for a in range(m):
        i = order[a]
        for b in range(a + 1, m):
            if xs[b] - xs[a] > radius:
                break
            examined += 1
            j = order[b]
            dx, dy, dz = q[i, 0] - q[j, 0], q[i, 1] - q[j, 1], q[i, 2] - q[j, 2]
            keep = (dx * dx + dy * dy) + dz * dz <= r2
            by_lo[min(i, j) + 1] += keep
            by_hi[max(i, j) + 1] += keep
    return examined


@compiled(nogil=True)
def _sweep_fill(q: np.ndarray, order: np.ndarray, xs: np.ndarray, radius: float, by_hi: np.ndarray,
                lo: np.ndarray, sq: np.ndarray) -> None:
    """The pairs of `_sweep_count` (the same test) bucketed by their second member: lo and d2 in
    [by_hi[j], by_hi[j + 1]); a pair beyond the radius goes to the spare last slot."""
    m, r2, spare = order.shape[0], radius * radius, lo.shape[0] - 1
    fill = by_hi[:m].copy()
    for a in range(m):
        i = order[a]
        for b in range(a + 1, m):
            if xs[b] - xs[a] > radius:
                break
            j = order[b]
            dx, dy, dz = q[i, 0] - q[j, 0], q[i, 1] - q[j, 1], q[i, 2] - q[j, 2]
            s = (dx * dx + dy * dy) + dz * dz
            hi, keep = max(i, j), np.intp(s <= r2)
            f = fill[hi]
            p = spare + keep * (f - spare)          # branch-free: most candidates decide unpredictably
            lo[p], sq[p] = min(i, j), s
            fill[hi] = f + keep


@compiled(nogil=True)
def _by_first(by_hi: np.ndarray, lo: np.ndarray, sq: np.ndarray, by_lo: np.ndarray, first: np.ndarray,
              second: np.ndarray, d2: np.ndarray) -> None:
    """The bucketed pairs in lexicographic order: taken by ascending second member into their first's row (a
    counting sort, stable: each row ends up ascending)."""
    m = by_hi.shape[0] - 1
    fill = by_lo[:m].copy()
    for j in range(m):
        for k in range(by_hi[j], by_hi[j + 1]):
            p = fill[lo[k]]
            first[p], second[p], d2[p] = lo[k], j, sq[k]
            fill[lo[k]] += 1


def sweep_min_sq(q: np.ndarray) -> float:
    """The smallest (dx² + dy²) + dz² over the pairs of the (M, 3) positions (+inf below 2 points), exactly."""
    q = np.ascontiguousarray(q, dtype=float).reshape(-1, 3)
    if q.shape[0] < 2:
        return math.inf
    order, xs = sweep_order(q)
    return float(_sweep_min(q, order, xs))


@compiled(nogil=True)
def _sweep_min(q: np.ndarray, order: np.ndarray, xs: np.ndarray) -> float:
    """The smallest squared distance: the sweep with the best one found so far as its bound on the axis."""
    m, best = order.shape[0], np.inf
    for a in range(m):
        i = order[a]
        for b in range(a + 1, m):
            gap = xs[b] - xs[a]
            if gap * gap > best:
                break
            j = order[b]
            dx, dy, dz = q[i, 0] - q[j, 0], q[i, 1] - q[j, 1], q[i, 2] - q[j, 2]
            d2 = (dx * dx + dy * dy) + dz * dz
            if d2 < best:
                best = d2
    return best


def pair_rows_of(first: np.ndarray, second: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(start (m+1,), others): eVTOL i's partners in the pairs (first, second) are others[start[i]:start[i+1]]."""
    start = np.zeros(m + 1, dtype=np.intp)
    np.cumsum(np.bincount(first, minlength=m) + np.bincount(second, minlength=m), out=start[1:])
    others = np.empty(2 * first.size, dtype=np.intp)
    _fill_rows(first, second, start, others)
    return start, others


@compiled(nogil=True)
def _fill_rows(first: np.ndarray, second: np.ndarray, start: np.ndarray, others: np.ndarray) -> None:
    fill = start[:-1].copy()
    for p in range(first.shape[0]):
        a, b = first[p], second[p]
        others[fill[a]] = b
        fill[a] += 1
        others[fill[b]] = a
        fill[b] += 1


@compiled(nogil=True)
def nearest_in_rows(q: np.ndarray, start: np.ndarray, others: np.ndarray, radius: float, out: np.ndarray) -> bool:
    """out (M, n): each eVTOL's n nearest among its row of others, by (distance, index), in index order; False (out
    unfinished) when some row has fewer than n others or its n-th distance exceeds `radius` (then others beyond
    the rows could be nearer)."""
    m, n = q.shape[0], out.shape[1]
    dist = np.empty(n)
    idx = np.empty(n, dtype=np.intp)
    for i in range(m):
        if start[i + 1] - start[i] < n:
            return False
        kept = 0
        for p in range(start[i], start[i + 1]):
            j = others[p]
            dx, dy, dz = q[i, 0] - q[j, 0], q[i, 1] - q[j, 1], q[i, 2] - q[j, 2]
            d = math.sqrt((dx * dx + dy * dy) + dz * dz)
            if kept < n:
                pos = kept
                kept += 1
            elif d < dist[n - 1] or (d == dist[n - 1] and j < idx[n - 1]):
                pos = n - 1
            else:
                continue
            while pos > 0 and (dist[pos - 1] > d or (dist[pos - 1] == d and idx[pos - 1] > j)):
                dist[pos], idx[pos] = dist[pos - 1], idx[pos - 1]
                pos -= 1
            dist[pos], idx[pos] = d, j
        if not dist[n - 1] <= radius:
            return False
        for k in range(n):                  # the kept indices, ascending
            j, p = idx[k], k
            while p > 0 and out[i, p - 1] > j:
                out[i, p] = out[i, p - 1]
                p -= 1
            out[i, p] = j
    return True
