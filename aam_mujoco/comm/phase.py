"""Phase-shift optimisation (the paper's Alg. 3): gradient ascent with Armijo backtracking, batched over slots, each
slot with its own step; or L-BFGS on the same exact gradient (compiled, or scipy's, per slot). Step rules and
stopping tests: docs/sim.md, "Phases"."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from aam_mujoco.comm.channel import TWO_PI, SimChannel
from aam_mujoco.comm.config import check_objective
from aam_mujoco.comm.lbfgs import LBFGS_MEMORY, lbfgs_ascent
from aam_mujoco.comm.rates import check_power, check_weights
from aam_mujoco.util.checks import check_int

PHASE_METHODS = ("armijo", "lbfgs", "lbfgs_scipy")
#: L-BFGS stops once the largest entry of ∂f/∂θ is at most this (bit/s/Hz per rad, or its PF counterpart).
LBFGS_GTOL = 1e-9


@dataclass(frozen=True, eq=False)
class PhaseResult:
    """Result of ``optimize_phases``: phases (N, L, K) in [0, 2π), per-slot objective (N,) (the solver's value,
    the last row of history), rates (N, M), history (I+1, N) of the per-slot objective (carried forward once a slot
    stops), iterations (N,)."""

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


def check_phase_method(method: object, paper_literal: bool = False) -> str:
    """Validate a phase method name ("armijo": Alg. 3, the paper's; "lbfgs": quasi-Newton on the exact gradient)."""
    if not isinstance(method, str) or method not in PHASE_METHODS:
        raise ValueError(f"phase_method: must be one of {', '.join(repr(m) for m in PHASE_METHODS)}, got {method!r}")
    if method == "lbfgs" and paper_literal:
        raise ValueError("phase_method: 'lbfgs' needs the exact gradient; the paper_literal baseline uses 'armijo'")
    return method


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


def lbfgs_phases(channel: SimChannel, theta: np.ndarray, p: np.ndarray, hh: np.ndarray, w: np.ndarray,
                 objective: str, *, max_iter: int, tol: float, memory: int = LBFGS_MEMORY, armijo_c: float = 1e-4,
                 max_backtracks: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The compiled L-BFGS ascent (``lbfgs.lbfgs_ascent``) over the phases on validated inputs (hh = conj(h));
    every slot keeps its own memory and step, and stops as Alg. 3 does. Returns (theta, value, history, iterations)."""
    n, L, K = theta.shape
    x, _, value, history, iters = lbfgs_ascent(channel, wrap_phase(theta).reshape(n, L * K), p, hh, w, objective,
                                               joint=False, max_iter=max_iter, tol=tol, memory=memory,
                                               armijo_c=armijo_c, max_backtracks=max_backtracks)
    return x.reshape(n, L, K), value, history, iters


def scipy_lbfgs_phases(channel: SimChannel, theta: np.ndarray, p: np.ndarray, hh: np.ndarray, w: np.ndarray,
                       objective: str, *, max_iter: int, tol: float, gtol: float = LBFGS_GTOL
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``scipy.optimize.minimize(method="L-BFGS-B")`` on −f, one slot at a time (a reference for ``lbfgs``).

    Returns (theta (N, L, K) in [0, 2π), value (N,), history (2, N): the objective at the start and at the end,
    iterations (N,)). A slot whose solve does not raise its objective keeps its start.
    """
    n, L, K = theta.shape
    theta = wrap_phase(theta)
    start = channel._value(theta, p, hh, w, objective, False)[0]
    value = start.copy()
    iters = np.zeros(n, dtype=int)
    for i in range(n if max_iter > 0 else 0):
        rows = slice(i, i + 1)
        p_i, hh_i, w_i = p[rows], hh[rows], w[rows]

        def negative(x: np.ndarray, p_i=p_i, hh_i=hh_i, w_i=w_i) -> tuple[float, np.ndarray]:
            f, g, _ = channel._value_and_gradient(x.reshape(1, L, K), p_i, hh_i, w_i, objective, False)
            return -float(f[0]), -g.ravel()

        res = minimize(negative, theta[i].ravel(), jac=True, method="L-BFGS-B",
                       options={"maxiter": max_iter, "ftol": tol, "gtol": gtol})
        trial = wrap_phase(res.x.reshape(1, L, K))
        f = channel._value(trial, p_i, hh_i, w_i, objective, False)[0][0]
        iters[i] = res.nit
        if f > value[i]:
            theta[i], value[i] = trial[0], f
    return theta, value, np.stack([start, value]), iters


def optimize_phases(channel: SimChannel, theta0: np.ndarray, p: np.ndarray, positions: np.ndarray, *,
                    weights: np.ndarray | None = None, objective: str = "sum_rate", max_iter: int = 200,
                    tol: float = 1e-7, armijo_c: float = 1e-3, shrink: float = 0.5, max_backtracks: int = 40,
                    grow: float = 2.0, paper_literal: bool = False, method: str = "armijo") -> PhaseResult:
    """Alg. 3: maximise the objective over θ for fixed powers p (N, M) at eVTOL positions (N, M, 3).

    ``theta0`` (N, L, K) is the start (the paper draws it uniformly). ``objective``: "sum_rate" (weighted by
    ``weights``, default 1) or "proportional_fair". ``method``: "armijo" (Alg. 3) or "lbfgs" (see docs/sim.md; the
    Armijo options do not apply to it). Returns a ``PhaseResult``.
    """
    q = channel.check_positions(positions)
    n = q.shape[0]
    th = channel.check_theta(theta0, n)
    pw = check_power(p, n, channel.M)
    w = check_weights(weights, n, channel.M)
    obj = check_objective(objective)
    max_iter = check_int("max_iter", max_iter, ge=0)
    max_backtracks = check_int("max_backtracks", max_backtracks, ge=1)
    armijo_c = _check_float("armijo_c", armijo_c, 0.0, 1.0)
    shrink = _check_float("shrink", shrink, 0.0, 1.0)
    grow = _check_float("grow", grow, 0.0, math.inf)
    method = check_phase_method(method, paper_literal)
    hh = np.conj(channel.downlink(q))
    if method != "armijo":
        solve = lbfgs_phases if method == "lbfgs" else scipy_lbfgs_phases
        theta, value, hist, iters = solve(channel, th, pw, hh, w, obj, max_iter=max_iter, tol=float(tol))
    else:
        theta, value, hist, iters, _ = ascend_phases(channel, th, pw, hh, w, obj, max_iter=max_iter,
                                                     tol=float(tol), armijo_c=armijo_c, shrink=shrink,
                                                     max_backtracks=max_backtracks, grow=grow,
                                                     paper_literal=paper_literal)
    rates = channel._value(theta, pw, hh, w, obj, paper_literal)[1]        # the objective is the solver's own
    return PhaseResult(theta=theta, objective=value, rates=rates, history=hist, iterations=iters)
