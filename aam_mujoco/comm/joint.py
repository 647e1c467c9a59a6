"""The fast path at fleet size: one batched L-BFGS ascent over phases and powers together, x = (θ, z) with
p = P_ATC softmax(z) (every start on the budget face, where a monotone objective's optimum lies), on the exact
gradient of the same objective. Why and how it compares with the block-coordinate ascent: docs/sim.md,
"Fleet-size optimisation"."""

from __future__ import annotations

import numpy as np

from aam_mujoco.comm.channel import SimChannel
from aam_mujoco.comm.lbfgs import lbfgs_ascent
from aam_mujoco.comm.phase import wrap_phase
from aam_mujoco.comm.power import _fit_budget
from aam_mujoco.util.scratch import Scratch

__all__ = ["joint_lbfgs", "softmax_powers"]

#: Log-power floor below the largest, in nepers: a stream at p = 0 starts (and stays) at e^-700 of the largest.
_Z_FLOOR = -700.0
#: The joint ascent stops after this many iterations in a row that each gain at most tol · max(1, |f|): one short
#: quasi-Newton step is no sign of convergence on a flat proportional-fair objective.
JOINT_PATIENCE = 10


def softmax_powers(z: np.ndarray, p_total: float) -> np.ndarray:
    """p = p_total · softmax(z) per slot (N, M), fitted so that Σ p ≤ p_total as computed."""
    e = np.exp(z - z.max(axis=1, keepdims=True))
    return _fit_budget(p_total * e / e.sum(axis=1, keepdims=True), p_total)


def _log_powers(p: np.ndarray) -> np.ndarray:
    top = p.max(axis=1, keepdims=True)
    safe = np.where(p > 0.0, p, 1.0)
    return np.where(p > 0.0, np.maximum(np.log(safe / np.where(top > 0.0, top, 1.0)), _Z_FLOOR), _Z_FLOOR)


Solution = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def joint_lbfgs(channel: SimChannel, theta: np.ndarray, p: np.ndarray, hh: np.ndarray, w: np.ndarray, objective: str,
                *, max_iter: int, tol: float, patience: int = JOINT_PATIENCE) -> Solution:
    """Joint L-BFGS on validated, flattened inputs (theta (N, L, K), p (N, M), hh = conj(h) (N, M, K)).

    The start's powers are first scaled onto the budget face (which cannot lower a monotone objective); a slot
    that ends below its given start keeps it. Returns (theta, p, value, history (I+1, N): the value from the scaled
    start on, iterations (N,), converged (N,): stopped on ``tol`` before ``max_iter``)."""
    n, L, K = theta.shape
    lk, ptot = L * K, channel.config.p_total
    theta = wrap_phase(theta)
    scratch = Scratch()

    def fg(x: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th, pw = x[:, :lk].reshape(-1, L, K), softmax_powers(x[:, lk:], ptot)
        value, g_th, dfdp = channel._joint_terms(th, pw, hh[rows], w[rows], objective, scratch)
        g_z = pw * (dfdp - (pw * dfdp).sum(axis=1, keepdims=True) / ptot)
        return value, np.concatenate([g_th.reshape(-1, lk), g_z], axis=1)

    def wrap(x: np.ndarray) -> np.ndarray:
        return np.concatenate([wrap_phase(x[:, :lk]), x[:, lk:]], axis=1)

    start = channel._value(theta, p, hh, w, objective, False)[0]
    x0 = np.concatenate([theta.reshape(n, lk), _log_powers(p)], axis=1)
    x, value, history, iters = lbfgs_ascent(fg, x0, wrap, max_iter=max_iter, tol=tol, patience=patience)
    th, pw = x[:, :lk].reshape(n, L, K), softmax_powers(x[:, lk:], ptot)
    back = value < start                          # the renormalised start rounded below it and nothing was gained
    th[back], pw[back], value[back] = theta[back], p[back], start[back]
    history[-1] = value
    return th, pw, value, history, iters, iters < max_iter
