"""The batched L-BFGS ascent shared by the phase block (``phase.lbfgs_phases``) and the joint fast path
(``joint.joint_lbfgs``): every slot keeps its own memory, step and stopping test. Step rule: docs/sim.md, "Phases"."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

#: Pairs (s, y) kept by the batched L-BFGS.
LBFGS_MEMORY = 10

#: fg(x (n, D), rows (n,)) -> (value (n,), gradient (n, D)) at the points x of slots ``rows``.
ValueGrad = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def two_loop(g: np.ndarray, s_hist: np.ndarray, y_hist: np.ndarray, count: np.ndarray) -> np.ndarray:
    """L-BFGS direction H g per slot (N, D) from each slot's pairs (s, y), newest first (N, mem, D), of which the
    first ``count`` (N,) are valid; with no pair the direction is g itself. Computed as the two-loop recursion's
    compact form (Byrd, Nocedal and Schnabel 1994), pairs oldest first: H g = γ g + S p₁ + γ Y p₂ with
    p₂ = −R⁻¹ Sᵀg and p₁ = R⁻ᵀ(−(D + γ YᵀY) p₂ − γ Yᵀg), R the upper triangle of SᵀY and D its diagonal: a fixed
    number of batched products instead of a loop over the memory (docs/sim.md, "Fleet-size optimisation")."""
    mem = s_hist.shape[1]
    valid = (np.arange(mem)[::-1] < count[:, None])[:, :, None]                  # oldest first
    s_o, y_o = s_hist[:, ::-1] * valid, y_hist[:, ::-1] * valid                  # invalid pairs: zero
    sy = np.matmul(s_o, y_o.transpose(0, 2, 1))                                 # [i, j] = s_i · y_j
    yy = np.matmul(y_o, y_o.transpose(0, 2, 1))
    diag = np.diagonal(sy, axis1=1, axis2=2)
    gamma = np.where(count > 0, diag[:, -1] / np.where(count > 0, yy[:, -1, -1], 1.0), 1.0)[:, None, None]
    r = np.triu(sy) + np.eye(mem) * ~valid                                     # identity rows for invalid pairs
    p2 = -np.linalg.solve(r, np.matmul(s_o, g[:, :, None]))
    p1 = np.linalg.solve(r.transpose(0, 2, 1), -(diag[:, :, None] * p2 + gamma * np.matmul(yy, p2))
                         - gamma * np.matmul(y_o, g[:, :, None]))
    return (gamma[:, :, 0] * g + np.matmul(s_o.transpose(0, 2, 1), p1)[:, :, 0]
            + gamma[:, :, 0] * np.matmul(y_o.transpose(0, 2, 1), p2)[:, :, 0])


def lbfgs_ascent(fg: ValueGrad, x: np.ndarray, wrap: Callable[[np.ndarray], np.ndarray], *, max_iter: int,
                 tol: float, memory: int = LBFGS_MEMORY, armijo_c: float = 1e-4, max_backtracks: int = 40,
                 patience: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Maximise per slot from x (N, D) (already wrapped); ``wrap`` maps a trial point into the domain's chart.

    Direction H∇f from the last ``memory`` pairs (s, y = ∇f_old − ∇f_new) with s·y > 0 (others are skipped); the
    first direction and any non-ascent one fall back to the gradient (memory cleared) with the trial step that moves
    the largest entry by π; otherwise the trial step is 1, capped so that no entry moves by more than π; it is halved
    until f(wrap(x + t d)) ≥ f(x) + c t ∇f·d. A slot stops once ``patience`` iterations in a row each gain at most
    ``tol * max(1, |f|)``, once it finds no acceptable step, or after ``max_iter``.
    Returns (x, value, history (I+1, N), iterations (N,))."""
    n, dim = x.shape
    value, g = fg(x, np.arange(n))
    x, g = x.copy(), g.copy()
    s_hist, y_hist = np.zeros((n, memory, dim)), np.zeros((n, memory, dim))
    count = np.zeros(n, dtype=int)
    history, iters = [value], np.zeros(n, dtype=int)
    active = np.ones(n, dtype=bool)
    small = np.zeros(n, dtype=int)                                   # iterations in a row with a small gain
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        d, slope, step = _direction(g, s_hist, y_hist, count, idx)
        f0, new_value = value[idx], value[idx].copy()
        pending = step > 0.0
        moving = pending.copy()
        value = value.copy()
        for _b in range(max_backtracks):
            sel = np.flatnonzero(pending)
            if sel.size == 0:
                break
            rows = idx[sel]
            trial = wrap(x[rows] + step[sel, None] * d[sel])
            ft, gt = fg(trial, rows)
            ok = ft >= f0[sel] + armijo_c * step[sel] * slope[sel]
            good, acc = sel[ok], rows[ok]
            _store_pairs(s_hist, y_hist, count, acc, step[good, None] * d[good], g[acc] - gt[ok])
            x[acc], g[acc], value[acc] = trial[ok], gt[ok], ft[ok]
            new_value[good] = ft[ok]
            pending[good] = False
            if not ok.all():
                step[sel[~ok]] *= 0.5
        moved = ~pending & moving
        iters[idx[moved]] += 1
        small[idx] = np.where(new_value - f0 > tol * np.maximum(1.0, np.abs(new_value)), 0, small[idx] + 1)
        active[idx] = moved & (small[idx] < patience)
        history.append(value)
        if not np.any(active):
            break
    return x, value, np.array(history), iters


def _direction(g: np.ndarray, s_hist: np.ndarray, y_hist: np.ndarray, count: np.ndarray, idx: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(direction, slope ∇f·d, trial step; 0 where d = 0) of the slots ``idx``; a non-ascent direction falls back
    to the gradient and clears that slot's memory (``count`` in place)."""
    whole = idx.size == count.size
    gi = g if whole else g[idx]
    d = two_loop(gi, s_hist if whole else s_hist[idx], y_hist if whole else y_hist[idx], count[idx])
    slope = (d * gi).sum(axis=1)
    reset = ~(slope > 0.0)
    if reset.any():
        count[idx[reset]] = 0
        d[reset] = gi[reset]
        slope[reset] = (gi[reset] ** 2).sum(axis=1)
    dmax = np.abs(d).max(axis=1)
    cap = math.pi / np.where(dmax > 0.0, dmax, 1.0)                 # no entry moves by more than π
    return d, slope, np.where(dmax > 0.0, np.where(count[idx] == 0, cap, np.minimum(1.0, cap)), 0.0)


def _store_pairs(s_hist: np.ndarray, y_hist: np.ndarray, count: np.ndarray, rows: np.ndarray, s_new: np.ndarray,
                 y_new: np.ndarray) -> None:
    """Push the pairs (s, y) of slots ``rows`` newest first (in place), those with s·y > 0 (relative to |s||y|)."""
    curv = (s_new * y_new).sum(axis=1) > 1e-12 * np.sqrt((s_new**2).sum(axis=1) * (y_new**2).sum(axis=1))
    if not curv.all():
        rows, s_new, y_new = rows[curv], s_new[curv], y_new[curv]
    for hist, new in ((s_hist, s_new), (y_hist, y_new)):
        hist[rows, 1:] = hist[rows, :-1]
        hist[rows, 0] = new
    count[rows] = np.minimum(count[rows] + 1, s_hist.shape[1])
