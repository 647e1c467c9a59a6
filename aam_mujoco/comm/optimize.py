"""Joint power and phase optimisation (block-coordinate ascent over Alg. 2 and Alg. 3, every slot's objective
non-decreasing from its start) and the baselines: power-only (θ = 0), phase-only (p = P_ATC/M) and MIMO without
the SIM. All slots, starts and restarts are one batch; a slot's result does not depend on the others.
See docs/sim.md, "Joint optimisation and the baselines"."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from aam_mujoco.comm.channel import SimChannel
from aam_mujoco.comm.config import check_objective
from aam_mujoco.comm.joint import joint_lbfgs
from aam_mujoco.comm.phase import (
    PHASE_METHODS,
    ascend_phases,
    check_phase_method,
    lbfgs_phases,
    scipy_lbfgs_phases,
    wrap_phase,
)
from aam_mujoco.comm.power import _equal_split, _fp_iterate
from aam_mujoco.comm.rates import check_power, check_weights, literal_gains2, rates_from_gains, slot_objective
from aam_mujoco.util.checks import check_int

SCHEMES = ("joint", "phase_only", "power_only", "mimo")
#: optimize_joint's methods: block-coordinate ascent with a phase method, or "joint" (L-BFGS over θ and p at once).
JOINT_METHODS = (*PHASE_METHODS, "joint")


@dataclass(frozen=True, eq=False)
class JointResult:
    """Outcome of a SIM optimisation scheme over N slots.

    p (N, M) powers in W; theta (N, L, K) phases in [0, 2π) (None for the MIMO baseline); rates (N, M) in
    bit/s/Hz (the corrected SINR, or the literal one where ``paper_literal``); objective (N,) per slot; history
    (I+1, N) per-slot objective at the start and after each round (carried forward once a slot stops);
    iterations (N,) rounds run; converged (N,) whether the slot met the tolerance before the iteration limit.
    """

    scheme: str
    p: np.ndarray
    theta: np.ndarray | None
    rates: np.ndarray
    objective: np.ndarray
    history: np.ndarray = field(repr=False)
    iterations: np.ndarray = field(repr=False)
    converged: np.ndarray = field(repr=False)

    @property
    def psi(self) -> np.ndarray | None:
        """Phase-shift coefficients e^{jθ} (N, L, K), the diagonals of Ψ^1..Ψ^L."""
        return None if self.theta is None else np.exp(1j * self.theta)

    @property
    def slot_sum_rates(self) -> np.ndarray:
        """Σ_m R_m per slot (N,), bit/s/Hz."""
        return self.rates.sum(axis=1)

    @property
    def sum_rate(self) -> float:
        """Σ_n Σ_m R_m[n], bit/s/Hz (the paper's objective g)."""
        return float(self.rates.sum())


def _forward_fill(history: np.ndarray, length: int) -> np.ndarray:
    if history.shape[0] >= length:
        return history
    pad = np.repeat(history[-1:], length - history.shape[0], axis=0)
    return np.concatenate([history, pad], axis=0)


def _gains2(channel: SimChannel, theta: np.ndarray, hh: np.ndarray, paper_literal: bool) -> np.ndarray:
    g = channel._gains_links(theta, hh)
    g2 = g.real**2 + g.imag**2
    return literal_gains2(g2) if paper_literal else g2


def _bcd(channel: SimChannel, theta: np.ndarray, p: np.ndarray, hh: np.ndarray, w: np.ndarray, objective: str,
         opts: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Block-coordinate ascent on validated, flattened inputs. Returns (theta, p, value, history, iters, conv)."""
    cfg = channel.config
    literal = opts["paper_literal"]
    n = theta.shape[0]
    theta = wrap_phase(theta)
    value = channel._value(theta, p, hh, w, objective, literal)[0]
    history = [value]
    iters = np.zeros(n, dtype=int)
    active = np.ones(n, dtype=bool)
    converged = np.zeros(n, dtype=bool)
    steps = np.full(n, np.inf)                                     # each slot keeps its own phase step
    for _ in range(opts["max_iter"]):
        idx = np.flatnonzero(active)
        th_a, hh_a, w_a = theta[idx], hh[idx], w[idx]
        p_a = _fp_iterate(_gains2(channel, th_a, hh_a, literal), cfg.p_total, cfg.noise, w_a, p[idx], objective,
                          opts["power_iter"], opts["power_tol"])[0]
        if opts["phase_method"] != "armijo":
            solve = lbfgs_phases if opts["phase_method"] == "lbfgs" else scipy_lbfgs_phases
            th_new, v_new, _, _ = solve(channel, th_a, p_a, hh_a, w_a, objective, max_iter=opts["phase_iter"],
                                        tol=opts["phase_tol"])
        else:
            th_new, v_new, _, _, steps[idx] = ascend_phases(channel, th_a, p_a, hh_a, w_a, objective,
                                                            max_iter=opts["phase_iter"], tol=opts["phase_tol"],
                                                            paper_literal=literal, last_step=steps[idx])
        old = value[idx]
        better = v_new >= old
        keep = idx[better]
        theta[keep] = th_new[better]
        p[keep] = p_a[better]
        value = value.copy()
        value[keep] = v_new[better]
        iters[idx] += 1
        done = better & (v_new - old <= opts["tol"] * np.maximum(1.0, np.abs(v_new)))
        converged[idx[done]] = True
        active[idx[~better | done]] = False
        history.append(value)
        if not np.any(active):
            break
    return theta, p, value, np.array(history), iters, converged


def _solve(channel: SimChannel, theta: np.ndarray, p: np.ndarray, hh: np.ndarray, w: np.ndarray, objective: str,
           opts: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The block-coordinate ascent, or the joint L-BFGS for ``phase_method="joint"``; same returns."""
    if opts["phase_method"] == "joint":
        return joint_lbfgs(channel, theta, p, hh, w, objective, max_iter=opts["max_iter"], tol=opts["tol"])
    return _bcd(channel, theta, p, hh, w, objective, opts)


def _check_method(method: object, paper_literal: bool) -> str:
    if method == "joint":
        if paper_literal:
            raise ValueError("phase_method: 'joint' needs the exact gradient; the paper_literal baseline uses 'armijo'")
        return "joint"
    if isinstance(method, str) and method not in JOINT_METHODS:
        raise ValueError(f"phase_method: must be one of {', '.join(repr(m) for m in JOINT_METHODS)}, got {method!r}")
    return check_phase_method(method, paper_literal)


def _joint_options(max_iter: int, tol: float, power_iter: int, power_tol: float, phase_iter: int, phase_tol: float,
                   paper_literal: bool, phase_method: str = "armijo") -> dict:
    return {
        "phase_method": _check_method(phase_method, bool(paper_literal)),
        "max_iter": check_int("max_iter", max_iter, ge=0), "tol": float(tol),
        "power_iter": check_int("power_iter", power_iter, ge=0), "power_tol": float(power_tol),
        "phase_iter": check_int("phase_iter", phase_iter, ge=0), "phase_tol": float(phase_tol),
        "paper_literal": bool(paper_literal),
    }


def _candidate_starts(channel: SimChannel, n: int, theta0: object, p0: object, restarts: int, seed: int
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Starting points (C, N, L, K) and (C, N, M): the given/default start(s), then the random restarts."""
    L, K, M, ptot = channel.L, channel.K, channel.M, channel.config.p_total
    if theta0 is None:
        th = np.zeros((1, n, L, K))
    else:
        arr = np.asarray(theta0, dtype=float)
        if arr.ndim == 3:
            arr = arr[None]
        if arr.ndim != 4 or arr.shape[0] == 0:
            raise ValueError(f"theta0: must have shape (N, L, K) or (C, N, L, K) with C >= 1, got {np.shape(theta0)}")
        th = np.stack([channel.check_theta(a, n) for a in arr])
    c = th.shape[0]
    if p0 is None:
        pw = _equal_split((c, n, M), ptot)
    else:
        arr = np.asarray(p0, dtype=float)
        if arr.ndim == 2:
            arr = np.broadcast_to(arr, (c,) + arr.shape)
        if arr.ndim != 3 or arr.shape[0] != c:
            raise ValueError(f"p0: must have shape (N, M) or ({c}, N, M) to match theta0, got {np.shape(p0)}")
        pw = np.stack([check_power(a, n, M, ptot, "p0") for a in arr])
    if restarts:
        rng = np.random.default_rng(seed)
        th = np.concatenate([th, rng.uniform(0.0, 2.0 * np.pi, (restarts, n, L, K))], axis=0)
        pw = np.concatenate([pw, _equal_split((restarts, n, M), ptot)], axis=0)
    return th, pw


def optimize_joint(channel: SimChannel, positions: np.ndarray, *, theta0: np.ndarray | None = None,
                   p0: np.ndarray | None = None, weights: np.ndarray | None = None, objective: str = "sum_rate",
                   restarts: int = 0, seed: int = 0, warm_start: bool = False, tol: float = 1e-6,
                   max_iter: int = 1000, power_iter: int = 30, power_tol: float = 1e-9, phase_iter: int = 30,
                   phase_tol: float = 1e-7, paper_literal: bool = False, phase_method: str = "armijo") -> JointResult:
    """Jointly optimise powers and phases for eVTOL positions (N, M, 3) by block-coordinate ascent.

    Starts: ``theta0`` (N, L, K) or several (C, N, L, K) (default θ = 0) with ``p0`` (N, M) or (C, N, M) (default
    the equal split) — the digital twin passes its previous solution here — plus ``restarts`` uniform random
    phase draws from ``numpy.random.default_rng(seed)`` (with the equal split). Each slot keeps its best start.
    ``warm_start`` (beam tracking) then restarts slot n from the solution of slot n−1 and keeps whichever is
    better, so it can only raise a slot's objective. ``objective``: "sum_rate" (weighted by ``weights`` (M,) or
    (N, M), default 1 = the paper) or "proportional_fair". ``tol`` is the joint threshold ε_thr on the per-round
    gain; ``power_iter``/``phase_iter`` cap the inner iterations of each block per round; ``max_iter`` is only a
    safety cap on the rounds (the slots stop on ``tol``: K = 100 needs up to about 300 Armijo rounds).
    ``phase_method``: "armijo" (Alg. 3, the paper's) or "lbfgs" (quasi-Newton on the same exact gradient, faster
    for large K; see ``aam_mujoco.comm.phase``) as the phase block, or "joint": no blocks, one L-BFGS ascent over
    phases and powers together (``aam_mujoco.comm.joint``; ``max_iter`` caps its iterations, the power and phase
    options do not apply), the fast path at fleet size.
    """
    q = channel.check_positions(positions)
    n = q.shape[0]
    w = check_weights(weights, n, channel.M)
    obj = check_objective(objective)
    restarts = check_int("restarts", restarts, ge=0)
    seed = check_int("seed", seed, ge=0)
    opts = _joint_options(max_iter, tol, power_iter, power_tol, phase_iter, phase_tol, paper_literal, phase_method)
    th0, pw0 = _candidate_starts(channel, n, theta0, p0, restarts, seed)
    c = th0.shape[0]
    hh = np.conj(channel.downlink(q))
    hh_c = np.broadcast_to(hh, (c,) + hh.shape).reshape(c * n, channel.M, channel.K)
    w_c = np.broadcast_to(w, (c, n, channel.M)).reshape(c * n, channel.M)
    theta, p, value, hist, iters, conv = _solve(channel, th0.reshape(c * n, channel.L, channel.K),
                                              pw0.reshape(c * n, channel.M), hh_c, w_c, obj, opts)
    best = np.argmax(value.reshape(c, n), axis=0)                  # first candidate on ties
    pick = best * n + np.arange(n)
    theta, p, value, iters, conv = theta[pick], p[pick], value[pick], iters[pick], conv[pick]
    hist = hist[:, pick]
    if warm_start and n > 1:
        t2, p2, v2, h2, i2, c2 = _solve(channel, theta[:-1].copy(), p[:-1].copy(), hh[1:], w[1:], obj, opts)
        length = max(hist.shape[0], h2.shape[0])
        hist, h2 = _forward_fill(hist, length), _forward_fill(h2, length)
        better = np.concatenate([[False], v2 > value[1:]])
        sel = better[1:]
        theta[better], p[better], value[better] = t2[sel], p2[sel], v2[sel]
        iters[better], conv[better] = i2[sel], c2[sel]
        hist[:, better] = h2[:, sel]
    rates = channel._value(theta, p, hh, w, obj, opts["paper_literal"])[1]
    return JointResult(scheme="joint", p=p, theta=theta, rates=rates, objective=value, history=hist,
                       iterations=iters, converged=conv)


def power_only(channel: SimChannel, positions: np.ndarray, *, weights: np.ndarray | None = None,
               objective: str = "sum_rate", max_iter: int = 500, tol: float = 1e-9,
               paper_literal: bool = False) -> JointResult:
    """Baseline: all phases 0, then Alg. 2 from the equal split."""
    q = channel.check_positions(positions)
    n = q.shape[0]
    w = check_weights(weights, n, channel.M)
    obj = check_objective(objective)
    max_iter = check_int("max_iter", max_iter, ge=0)
    hh = np.conj(channel.downlink(q))
    theta = np.zeros((n, channel.L, channel.K))
    cfg = channel.config
    p, hist, iters = _fp_iterate(_gains2(channel, theta, hh, paper_literal), cfg.p_total, cfg.noise, w,
                                 _equal_split((n, channel.M), cfg.p_total), obj, max_iter, float(tol))
    value, rates = channel._value(theta, p, hh, w, obj, paper_literal)
    return JointResult(scheme="power_only", p=p, theta=theta, rates=rates, objective=value, history=hist,
                       iterations=iters, converged=iters < max_iter)


def phase_only(channel: SimChannel, positions: np.ndarray, *, theta0: np.ndarray | None = None,
               weights: np.ndarray | None = None, objective: str = "sum_rate", max_iter: int = 500,
               tol: float = 1e-7, paper_literal: bool = False, phase_method: str = "armijo") -> JointResult:
    """Baseline: equal split p = P_ATC/M, then Alg. 3 (or ``phase_method="lbfgs"``) from ``theta0`` (default 0)."""
    q = channel.check_positions(positions)
    n = q.shape[0]
    w = check_weights(weights, n, channel.M)
    obj = check_objective(objective)
    max_iter = check_int("max_iter", max_iter, ge=0)
    th = np.zeros((n, channel.L, channel.K)) if theta0 is None else channel.check_theta(theta0, n)
    hh = np.conj(channel.downlink(q))
    p = _equal_split((n, channel.M), channel.config.p_total)
    method = check_phase_method(phase_method, paper_literal)
    if method == "armijo":
        theta, value, hist, iters, _ = ascend_phases(channel, th, p, hh, w, obj, max_iter=max_iter, tol=float(tol),
                                                     paper_literal=paper_literal)
    else:
        solve = lbfgs_phases if method == "lbfgs" else scipy_lbfgs_phases
        theta, value, hist, iters = solve(channel, th, p, hh, w, obj, max_iter=max_iter, tol=float(tol))
    rates = channel._value(theta, p, hh, w, obj, paper_literal)[1]          # the objective is the solver's own
    return JointResult(scheme="phase_only", p=p, theta=theta, rates=rates, objective=value, history=hist,
                       iterations=iters, converged=iters < max_iter)


def mimo_baseline(channel: SimChannel, positions: np.ndarray, *, weights: np.ndarray | None = None,
                  objective: str = "sum_rate", max_iter: int = 500, tol: float = 1e-9) -> JointResult:
    """Baseline without SIM: antenna a → eVTOL m over ``channel.antenna_links`` (|h|² (N, M, M)), Alg. 2 powers."""
    q = channel.check_positions(positions)
    n = q.shape[0]
    w = check_weights(weights, n, channel.M)
    obj = check_objective(objective)
    max_iter = check_int("max_iter", max_iter, ge=0)
    h = channel.antenna_links(q)
    g2 = h.real**2 + h.imag**2
    cfg = channel.config
    p, hist, iters = _fp_iterate(g2, cfg.p_total, cfg.noise, w, _equal_split((n, channel.M), cfg.p_total), obj,
                                 max_iter, float(tol))
    rates = rates_from_gains(g2, p, cfg.noise)
    return JointResult(scheme="mimo", p=p, theta=None, rates=rates, objective=slot_objective(rates, w, obj),
                       history=hist, iterations=iters, converged=iters < max_iter)
