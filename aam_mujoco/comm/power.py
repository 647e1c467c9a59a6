"""Fractional-programming power allocation (the paper's Alg. 2, corrected as in ERRATA 6-8), batched over slots:
per slot μ (dual transform) → y (quadratic transform) → p (closed form, the budget met by a safeguarded root search
on β), for the weighted sum rate or, with backtracking, proportional fairness. The iteration and why it never
lowers the objective: docs/sim.md, "Power"."""

from __future__ import annotations

import numpy as np

from aam_mujoco.comm.config import check_objective
from aam_mujoco.comm.rates import (
    check_power,
    check_weights,
    literal_gains2,
    rate_sensitivity,
    rates_from_gains,
    slot_objective,
)
from aam_mujoco.util.checks import check_int, check_num

_ROOT_RTOL = 1e-14
_EPS = float(np.finfo(float).eps)


def _check_gains2(gains2: object) -> np.ndarray:
    g2 = np.asarray(gains2, dtype=float)
    if g2.ndim != 3 or g2.shape[1] != g2.shape[2] or g2.shape[0] < 1 or g2.shape[1] < 1:
        raise ValueError(f"gains2: must have shape (N, M, M) (|g|² of stream m′ at eVTOL m), got {g2.shape}")
    if not np.all(np.isfinite(g2)) or np.any(g2 < 0.0):
        raise ValueError("gains2: must be finite and >= 0")
    return g2


def _fit_budget(p: np.ndarray, p_total: float) -> np.ndarray:
    """p (N, M), each slot whose powers sum above p_total as computed (by rounding) scaled down until they do not
    (in place); the scale's margin doubles each pass, so the loop ends."""
    for k in range(53):
        s = p.sum(axis=1)
        over = s > p_total
        if not np.any(over):
            break
        p[over] *= (p_total / s[over] * (1.0 - _EPS * 2.0**k))[:, None]
    return p


def _equal_split(shape: tuple[int, ...], p_total: float) -> np.ndarray:
    """p_total / M in every entry of ``shape`` (M its last axis), fitted to the budget: M · (p_total / M) can round
    above p_total (M = 7, 10, 11, ...)."""
    row = _fit_budget(np.full((1, shape[-1]), p_total / shape[-1]), p_total)[0]
    return np.array(np.broadcast_to(row, shape))


def _budget_powers(num: np.ndarray, den: np.ndarray, p_total: float, bisect_only: bool = False) -> np.ndarray:
    """p = num/(den+β)² per slot with the smallest β >= 0 that meets Σ p ≤ p_total (num, den: (N, M))."""
    pos = num > 0.0
    safe_den = np.where(pos, den, 1.0)

    def powers(beta: np.ndarray) -> np.ndarray:
        return np.where(pos, num / (safe_den + beta[:, None]) ** 2, 0.0)

    zero = np.zeros(num.shape[0])
    p = powers(zero)
    over = p.sum(axis=1) > p_total
    if not np.any(over):
        return p
    idx = np.flatnonzero(over)
    nu, de, ps = num[idx], safe_den[idx], pos[idx]
    root = np.sqrt(nu.sum(axis=1) / p_total)
    dmin = np.where(ps, de, np.inf).min(axis=1)
    dmax = np.where(ps, de, -np.inf).max(axis=1)
    lo = np.maximum(root - dmax, 0.0)                       # Σ p(lo) >= p_total (or lo = 0, where it is > p_total)
    hi = np.maximum(root - dmin, 0.0)                       # Σ p(hi) <= p_total
    target = p_total ** -0.5
    beta = lo.copy()
    live = np.ones(idx.size, dtype=bool)                     # per-slot state: a slot's result never depends on others
    for _ in range(200):
        pb = np.where(ps, nu / (de + beta[:, None]) ** 2, 0.0)
        s = pb.sum(axis=1)
        feasible = s <= p_total
        hi = np.where(live & feasible, np.minimum(hi, beta), hi)
        lo = np.where(live & ~feasible, np.maximum(lo, beta), lo)
        live &= hi - lo > _ROOT_RTOL * hi
        if not np.any(live):
            break
        if bisect_only:
            beta = np.where(live, 0.5 * (lo + hi), beta)
            continue
        # Newton on ψ(β) = s^{-1/2}: ψ' = s^{-3/2} Σ num/(den+β)³, kept inside the bracket, else bisection
        ds = np.where(ps, nu / (de + beta[:, None]) ** 3, 0.0).sum(axis=1)
        cand = beta + (target - s**-0.5) / (s**-1.5 * ds)
        inside = (cand > lo) & (cand < hi) & np.isfinite(cand)
        beta = np.where(live, np.where(inside, cand, 0.5 * (lo + hi)), beta)
    p[idx] = _fit_budget(np.where(ps, nu / (de + hi[:, None]) ** 2, 0.0), p_total)
    return p


def _pf_value(g2: np.ndarray, p: np.ndarray, noise: float, w: np.ndarray) -> np.ndarray:
    return slot_objective(rates_from_gains(g2, p, noise), w, "proportional_fair")


def optimize_power(gains2: np.ndarray, p_total: float, noise: float, weights: np.ndarray | None = None,
                   p0: np.ndarray | None = None, *, objective: str = "sum_rate", max_iter: int = 200,
                   tol: float = 1e-9, paper_literal: bool = False, bisect_only: bool = False,
                   return_history: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Alg. 2: powers (N, M) with Σ_m p_m ≤ p_total per slot for fixed |g|² (N, M, M) [eVTOL m, stream m′].

    ``p0`` (N, M) starts the iteration (default: the equal split p_total/M; entries at 0 stay 0). A slot stops when
    its objective (bit/s/Hz, or the proportional-fair value) gains at most ``tol * max(1, |value|)`` in an iteration,
    or after ``max_iter`` iterations. ``paper_literal`` optimises the paper's literal SINR instead.
    ``bisect_only`` turns off the Newton acceleration of the β search (for checking). With
    ``return_history=True`` also returns the per-slot objective before and after each iteration, shape (I+1, N),
    carried forward once a slot has stopped.
    """
    g2 = _check_gains2(gains2)
    n, m = g2.shape[:2]
    p_total = check_num("p_total", p_total, gt=0.0, say="whole")
    noise = check_num("noise", noise, gt=0.0, say="whole")
    obj = check_objective(objective)
    check_int("max_iter", max_iter, ge=0)
    w = check_weights(weights, n, m)
    p = _equal_split((n, m), p_total) if p0 is None else check_power(p0, n, m, p_total, "p0")
    p, hist, _ = _fp_iterate(literal_gains2(g2) if paper_literal else g2, p_total, noise, w, p, obj,
                             int(max_iter), float(tol), bisect_only)
    return (p, hist) if return_history else p


def _fp_iterate(g2: np.ndarray, p_total: float, noise: float, w: np.ndarray, p: np.ndarray, objective: str,
                max_iter: int, tol: float, bisect_only: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The FP loop on validated inputs; returns (p, history (I+1, N), iterations run per slot (N,))."""
    n, m = p.shape
    diag = np.diagonal(g2, axis1=1, axis2=2)
    off = g2 * (1.0 - np.eye(m))
    g2t = np.ascontiguousarray(g2.transpose(0, 2, 1))

    def evaluate(pw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        signal = diag * pw
        interference = np.matmul(off, pw[:, :, None])[:, :, 0] + noise
        rates = np.log1p(signal / interference) / np.log(2.0)
        return slot_objective(rates, w, objective), signal, interference

    value, signal, interference = evaluate(p)
    history = [value]
    active = np.ones(n, dtype=bool)
    iters = np.zeros(n, dtype=int)
    for _ in range(max_iter):
        rates = np.log1p(signal / interference) / np.log(2.0)
        ww = rate_sensitivity(rates, w, objective)
        mu = signal / interference
        t = signal + interference
        y = np.sqrt(ww * (1.0 + mu) * signal) / t
        num = ww * y**2 * (1.0 + mu) * diag
        den = np.matmul(g2t, (y**2)[:, :, None])[:, :, 0]            # Σ_j y_j² |g_jm|²
        p_new = _budget_powers(num, den, p_total, bisect_only)
        new_value, new_signal, new_interference = evaluate(p_new)
        if objective == "proportional_fair":
            step = 1.0
            worse = new_value < value
            for _ in range(30):
                if not np.any(worse & active):
                    break
                step *= 0.5
                trial = _fit_budget(p + step * (p_new - p), p_total)
                tv, ts, ti = evaluate(trial)
                fix = worse & (tv >= value)
                p_new = np.where(worse[:, None], trial, p_new)
                new_value = np.where(worse, tv, new_value)
                new_signal = np.where(worse[:, None], ts, new_signal)
                new_interference = np.where(worse[:, None], ti, new_interference)
                worse = worse & ~fix
            keep = worse                                               # no improving step on the segment
            p_new = np.where(keep[:, None], p, p_new)
            new_value = np.where(keep, value, new_value)
            new_signal = np.where(keep[:, None], signal, new_signal)
            new_interference = np.where(keep[:, None], interference, new_interference)
        gain = new_value - value
        upd = active
        p = np.where(upd[:, None], p_new, p)
        signal = np.where(upd[:, None], new_signal, signal)
        interference = np.where(upd[:, None], new_interference, interference)
        value = np.where(upd, new_value, value)
        history.append(value)
        iters += upd
        active = active & (gain > tol * np.maximum(1.0, np.abs(value)))
        if not np.any(active):
            break
    return p, np.array(history), iters
