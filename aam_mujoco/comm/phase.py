"""Phase-shift optimisation (the paper's Alg. 3): gradient ascent with Armijo backtracking, batched over slots.

Each slot keeps its own step. A slot's first trial step moves its largest phase by π (ξ₀ = π / max|∇|); later
iterations start from twice the slot's last accepted step (never beyond the π step); the step then halves
(shrink 0.5) until the Armijo condition
``f(wrap(θ + ξ∇)) ≥ f(θ) + c ξ ‖∇‖²`` (c = 1e-3) holds; phases are wrapped into [0, 2π). A slot stops when its
objective gains at most ``tol * max(1, |f|)`` in an iteration, when no step passes within ``max_backtracks``
halvings, or after ``max_iter`` iterations. The gradient is the exact one (ERRATA 9, see
``SimChannel.sum_rate_gradient``); ``paper_literal=True`` ascends along the paper's gradient on the paper's literal
sum rate instead (a baseline: that direction need not be an ascent direction, and the line search then stops).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .sim import TWO_PI, SimChannel, check_objective, check_power, check_weights


@dataclass(frozen=True, eq=False)
class PhaseResult:
    """Result of ``optimize_phases``: phases (N, L, K) in [0, 2π), per-slot objective (N,), rates (N, M),
    history (I+1, N) of the per-slot objective (carried forward once a slot stops), iterations (N,)."""

    theta: np.ndarray
    objective: np.ndarray
    rates: np.ndarray
    history: np.ndarray
    iterations: np.ndarray = field(repr=False)


def wrap_phase(theta: np.ndarray) -> np.ndarray:
    """Phases wrapped into [0, 2π); values already in range are returned unchanged (a wrapped value that rounds
    onto 2π, or just below 0, becomes 0)."""
    t = theta - TWO_PI * np.floor(theta * (1.0 / TWO_PI))
    t = np.where((t >= 0.0) & (t < TWO_PI), t, 0.0)
    return np.where((theta >= 0.0) & (theta < TWO_PI), theta, t)


def _check_iter(name: str, value: object, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}: must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_float(name: str, value: object, low: float, high: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not (low < float(value) < high):
        raise ValueError(f"{name}: must be a number in ({low}, {high}), got {value!r}")
    return float(value)


def ascend_phases(channel: SimChannel, theta: np.ndarray, p: np.ndarray, hh: np.ndarray, w: np.ndarray,
                  objective: str, *, max_iter: int, tol: float, armijo_c: float = 1e-3, shrink: float = 0.5,
                  max_backtracks: int = 40, grow: float = 2.0, paper_literal: bool = False,
                  last_step: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Alg. 3 on validated inputs (hh = conj(h), (N, M, K)).

    Returns (theta, value (N,), history (I+1, N), iterations (N,), last accepted step (N,)). The first trial step
    of a slot moves its largest phase by π; later trials start from ``grow`` times the slot's last accepted step
    (``last_step`` carries it in from an earlier call; inf = none yet), never beyond the π step.
    """
    n = theta.shape[0]
    theta = wrap_phase(theta)
    value, rates, state = channel._evaluate(theta, p, hh, w, objective, paper_literal)
    history = [value]
    iters = np.zeros(n, dtype=int)
    active = np.ones(n, dtype=bool)
    last = np.full(n, np.inf) if last_step is None else np.array(last_step, dtype=float)
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        th_a, p_a, hh_a, w_a = theta[idx], p[idx], hh[idx], w[idx]
        whole = idx.size == n
        grad = channel._gradient(state if whole else state.take(idx), rates[idx], p_a, hh_a, w_a, objective,
                                 paper_literal)
        f0 = value[idx]
        gmax = np.abs(grad).max(axis=(1, 2))
        gnorm2 = (grad**2).sum(axis=(1, 2))
        movable = gmax > 0.0
        step = np.where(movable, np.minimum(math.pi / np.where(movable, gmax, 1.0), grow * last[idx]), 0.0)
        new_value = f0.copy()
        value = value.copy()
        pending = movable.copy()
        for _b in range(max_backtracks):
            sel = np.flatnonzero(pending)
            if sel.size == 0:
                break
            trial = wrap_phase(th_a[sel] + step[sel, None, None] * grad[sel])
            ft, rt, st = channel._evaluate(trial, p_a[sel], hh_a[sel], w_a[sel], objective, paper_literal)
            ok = ft >= f0[sel] + armijo_c * step[sel] * gnorm2[sel]
            good = sel[ok]
            rows = idx[good]
            theta[rows] = trial[ok]
            value[rows] = ft[ok]
            rates[rows] = rt[ok]
            state.put(rows, st, np.flatnonzero(ok))
            new_value[good] = ft[ok]
            pending[good] = False
            step[sel[~ok]] *= shrink
        moved = movable & ~pending
        last[idx[moved]] = step[moved]
        iters[idx[moved]] += 1
        gain = new_value - f0
        active[idx] = moved & (gain > tol * np.maximum(1.0, np.abs(new_value)))
        history.append(value)
        if not np.any(active):
            break
    return theta, value, np.array(history), iters, last


def optimize_phases(channel: SimChannel, theta0: np.ndarray, p: np.ndarray, positions: np.ndarray, *,
                    weights: np.ndarray | None = None, objective: str = "sum_rate", max_iter: int = 200,
                    tol: float = 1e-7, armijo_c: float = 1e-3, shrink: float = 0.5, max_backtracks: int = 40,
                    grow: float = 2.0, paper_literal: bool = False) -> PhaseResult:
    """Alg. 3: maximise the objective over θ for fixed powers p (N, M) at eVTOL positions (N, M, 3).

    ``theta0`` (N, L, K) is the start (the paper draws it uniformly). ``objective``: "sum_rate" (weighted by
    ``weights``, default 1) or "proportional_fair". Returns a ``PhaseResult``.
    """
    q = channel.check_positions(positions)
    n = q.shape[0]
    th = channel.check_theta(theta0, n)
    pw = check_power(p, n, channel.M)
    w = check_weights(weights, n, channel.M)
    obj = check_objective(objective)
    max_iter = _check_iter("max_iter", max_iter)
    max_backtracks = _check_iter("max_backtracks", max_backtracks, 1)
    armijo_c = _check_float("armijo_c", armijo_c, 0.0, 1.0)
    shrink = _check_float("shrink", shrink, 0.0, 1.0)
    grow = _check_float("grow", grow, 0.0, math.inf)
    hh = np.conj(channel.downlink(q))
    theta, _, hist, iters, _ = ascend_phases(channel, th, pw, hh, w, obj, max_iter=max_iter, tol=float(tol),
                                          armijo_c=armijo_c, shrink=shrink, max_backtracks=max_backtracks,
                                          grow=grow, paper_literal=paper_literal)
    value, rates = channel._value(theta, pw, hh, w, obj, paper_literal)
    return PhaseResult(theta=theta, objective=value, rates=rates, history=hist, iterations=iters)
