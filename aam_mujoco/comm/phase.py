"""Phase-shift optimisation (the paper's Alg. 3): gradient ascent with Armijo backtracking, batched over slots, each
slot with its own step; or L-BFGS on the same exact gradient (batched, or scipy's per slot). Step rules and
stopping tests: docs/sim.md, "Phases"."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from aam_mujoco.comm.channel import TWO_PI, SimChannel
from aam_mujoco.comm.config import check_objective
from aam_mujoco.comm.rates import check_power, check_weights
from aam_mujoco.util.checks import check_int

PHASE_METHODS = ("armijo", "lbfgs", "lbfgs_scipy")
#: Pairs (s, y) kept by the batched L-BFGS.
LBFGS_MEMORY = 10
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


def _two_loop(g: np.ndarray, s_hist: np.ndarray, y_hist: np.ndarray, count: np.ndarray) -> np.ndarray:
    """L-BFGS direction H g per slot (N, D) from each slot's pairs (s, y), newest first (N, mem, D), of which the
    first ``count`` (N,) are valid; with no pair the direction is g itself."""
    mem = s_hist.shape[1]
    valid = np.arange(mem)[None, :] < count[:, None]
    sy = (s_hist * y_hist).sum(axis=2)
    rho = np.where(valid, 1.0 / np.where(valid, sy, 1.0), 0.0)
    q = g.copy()
    alpha = np.zeros(rho.shape)
    for j in range(mem):                                             # newest to oldest
        alpha[:, j] = rho[:, j] * (s_hist[:, j] * q).sum(axis=1)
        q -= alpha[:, j, None] * y_hist[:, j]
    yy = (y_hist[:, 0] ** 2).sum(axis=1)
    gamma = np.where(count > 0, sy[:, 0] / np.where(count > 0, yy, 1.0), 1.0)
    r = gamma[:, None] * q
    for j in range(mem - 1, -1, -1):                                 # oldest to newest
        beta = rho[:, j] * (y_hist[:, j] * r).sum(axis=1)
        r += s_hist[:, j] * (alpha[:, j] - beta)[:, None]
    return r


def lbfgs_phases(channel: SimChannel, theta: np.ndarray, p: np.ndarray, hh: np.ndarray, w: np.ndarray,
                 objective: str, *, max_iter: int, tol: float, memory: int = LBFGS_MEMORY, armijo_c: float = 1e-4,
                 max_backtracks: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Batched L-BFGS ascent on validated inputs (hh = conj(h)); every slot keeps its own memory and step.

    Direction H∇f from the last ``memory`` pairs (s, y = ∇f_old − ∇f_new) with s·y > 0 (others are skipped); the
    first direction and any non-ascent one fall back to the gradient (memory cleared), with Alg. 3's first trial
    step (the largest phase moves by π); otherwise the trial step is 1, capped so that no phase moves by more than
    π; it is halved until f(wrap(θ + t d)) ≥ f(θ) + c t ∇f·d. Stops as Alg. 3 does (gain at
    most ``tol * max(1, |f|)``, no acceptable step, or ``max_iter``). Returns (theta, value, history, iterations).
    """
    n, L, K = theta.shape
    dim = L * K
    theta = wrap_phase(theta)
    value, grad, _ = channel._value_and_gradient(theta, p, hh, w, objective, False)
    x, g = theta.reshape(n, dim).copy(), grad.reshape(n, dim)
    s_hist, y_hist = np.zeros((n, memory, dim)), np.zeros((n, memory, dim))
    count = np.zeros(n, dtype=int)
    history, iters = [value], np.zeros(n, dtype=int)
    active = np.ones(n, dtype=bool)
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        whole = idx.size == n
        d = _two_loop(g[idx], s_hist if whole else s_hist[idx], y_hist if whole else y_hist[idx], count[idx])
        slope = (d * g[idx]).sum(axis=1)
        reset = ~(slope > 0.0)
        count[idx[reset]] = 0
        d[reset] = g[idx[reset]]
        slope[reset] = (g[idx[reset]] ** 2).sum(axis=1)
        dmax = np.abs(d).max(axis=1)
        cap = math.pi / np.where(dmax > 0.0, dmax, 1.0)                 # no phase moves by more than π
        step = np.where(dmax > 0.0, np.where(count[idx] == 0, cap, np.minimum(1.0, cap)), 0.0)
        f0, new_value = value[idx], value[idx].copy()
        pending = dmax > 0.0
        value = value.copy()
        for _b in range(max_backtracks):
            sel = np.flatnonzero(pending)
            if sel.size == 0:
                break
            rows = idx[sel]
            trial = wrap_phase(x[rows] + step[sel, None] * d[sel]).reshape(-1, L, K)
            ft, gt, _ = channel._value_and_gradient(trial, p[rows], hh[rows], w[rows], objective, False)
            ok = ft >= f0[sel] + armijo_c * step[sel] * slope[sel]
            good, acc = sel[ok], rows[ok]
            s_new, y_new = step[good, None] * d[good], g[acc] - gt[ok].reshape(-1, dim)
            curv = (s_new * y_new).sum(axis=1) > 1e-12 * np.sqrt((s_new**2).sum(axis=1) * (y_new**2).sum(axis=1))
            store = acc[curv]
            for hist, new in ((s_hist, s_new[curv]), (y_hist, y_new[curv])):    # newest first
                hist[store, 1:] = hist[store, :-1]
                hist[store, 0] = new
            count[store] = np.minimum(count[store] + 1, memory)
            x[acc], g[acc], value[acc] = trial[ok].reshape(-1, dim), gt[ok].reshape(-1, dim), ft[ok]
            new_value[good] = ft[ok]
            pending[good] = False
            step[sel[~ok]] *= 0.5
        moved = ~pending & (dmax > 0.0)
        iters[idx[moved]] += 1
        active[idx] = moved & (new_value - f0 > tol * np.maximum(1.0, np.abs(new_value)))
        history.append(value)
        if not np.any(active):
            break
    return x.reshape(n, L, K), value, np.array(history), iters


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
