"""The fast path at fleet size: one L-BFGS ascent (compiled, ``comm/lbfgs.py``) over phases and powers together, x =
(θ, z) with p = P_ATC softmax(z) (every start on the budget face, where a monotone objective's optimum lies), on the
exact gradient of the same objective. Why and how it compares with the block-coordinate ascent: docs/sim.md,
"Fleet-size optimisation"."""

from __future__ import annotations

import numpy as np

from aam_mujoco.comm.channel import SimChannel
from aam_mujoco.comm.lbfgs import lbfgs_ascent
from aam_mujoco.comm.phase import wrap_phase

__all__ = ["joint_lbfgs"]

#: Log-power floor below the largest, in nepers: a stream at p = 0 starts (and stays) at e^-700 of the largest.
_Z_FLOOR = -700.0
#: The joint ascent stops after this many iterations in a row that each gain at most tol · max(1, |f|): one short
#: quasi-Newton step is no sign of convergence on a flat proportional-fair objective.
JOINT_PATIENCE = 10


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
    lk = L * K
    theta = wrap_phase(theta)
    start = channel._value(theta, p, hh, w, objective, False)[0]
    x0 = np.concatenate([theta.reshape(n, lk), _log_powers(p)], axis=1)
    x, pw, value, history, iters = lbfgs_ascent(channel, x0, p, hh, w, objective, joint=True, max_iter=max_iter,
                                                tol=tol, patience=patience)
    th = x[:, :lk].reshape(n, L, K)
    back = value < start                          # the renormalised start rounded below it and nothing was gained
    th[back], pw[back], value[back] = theta[back], p[back], start[back]
    history[-1] = value
    return th, pw, value, history, iters, iters < max_iter

