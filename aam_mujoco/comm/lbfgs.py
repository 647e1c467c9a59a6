"""The L-BFGS ascent of the SIM's phases (the "lbfgs" phase block) and of its fast path (phases and powers together,
``joint.joint_lbfgs``), compiled: one slot at a time, over x = θ at fixed powers or x = (θ, z) with
p = P_ATC softmax(z); the value by a forward pass of the cascade and the exact gradient by a backward pass (BLAS
products over the r basis rows of the antennas, ``SimChannel.antenna_basis``), a rejected line-search trial without
its gradient. Step rule and stop: docs/sim.md, "Phases" and "Fleet-size optimisation"."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from aam_mujoco.comm.rates import LN2, PF_RATE_FLOOR
from aam_mujoco.util.jit import compiled

if TYPE_CHECKING:
    from aam_mujoco.comm.channel import SimChannel

__all__ = ["BUDGET_MARGIN", "LBFGS_MEMORY", "channel_link", "lbfgs_ascent"]

#: Pairs (s, y) kept by the L-BFGS.
LBFGS_MEMORY = 10

TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / TWO_PI
_EPS = float(np.finfo(float).eps)
#: The compiled softmax fits Σ p to P_ATC (1 − BUDGET_MARGIN · M): numpy's pairwise sum then stays within the budget
#: too, since two summation orders of M positive terms differ by less than 2 (M − 1) ε of the sum.
BUDGET_MARGIN = 2.0 * _EPS


@compiled(inline="always")
def _wrap(t: float) -> float:
    """``phase.wrap_phase`` on one value."""
    if 0.0 <= t < TWO_PI:
        return t
    u = t - TWO_PI * math.floor(t * _INV_TWO_PI)
    return u if 0.0 <= u < TWO_PI else 0.0


@compiled()
def _softmax(z: np.ndarray, p_total: float, out: np.ndarray) -> None:
    """out = p_total softmax(z), scaled down until its sum is at most p_total (1 − BUDGET_MARGIN · M)."""
    m = z.shape[0]
    top = z.max()
    total = 0.0
    for j in range(m):
        out[j] = math.exp(z[j] - top)
        total += out[j]
    for j in range(m):
        out[j] = p_total * out[j] / total
    cap = p_total * (1.0 - BUDGET_MARGIN * m)
    for k in range(53):
        total = out.sum()
        if not total > cap:
            break
        scale = cap / total * (1.0 - _EPS * 2.0**k)
        for j in range(m):
            out[j] *= scale


@compiled()
def _buffers(n_layers: int, m: int, k: int, rows: int) -> tuple:
    """The evaluation's arrays, allocated once per ascent (``_value``, ``_gradient``); ``rows`` propagated states."""
    c = np.complex128
    return (np.empty((n_layers, k)), np.empty((n_layers, k), c), np.empty((n_layers, rows, k), c),
            np.empty((rows, k), c), np.empty((rows, k), c), np.empty((m, m), c), np.empty((m, m), c), np.empty((m, m)),
            np.empty((m, m)), np.empty((4, m)), np.empty((n_layers, k)), np.empty((m, rows), c))


@compiled()
def _value(x: np.ndarray, p_fixed: np.ndarray, joint: bool, hh: np.ndarray, w: np.ndarray, link: tuple,
           pf: bool, buf: tuple) -> float:
    """The objective at the point x (θ, then z when ``joint``; else powers ``p_fixed``); leaves θ, p, the cascade
    and the SINR terms in ``buf`` for ``_gradient``; ``link``: ``channel_link``. With fewer basis rows than antennas
    the gains are (h^H b^Lᵀ) coefᵀ."""
    th, ph, fwd, tmp, _, g, _, g2, _, terms, _, hb = buf
    basis, _, coef_t, wt, _, noise, p_total = link
    reduced = basis.shape[0] < coef_t.shape[1]
    n_layers, k_atoms = th.shape
    m_streams = hh.shape[0]
    p, sig, intf, rate = terms[0], terms[1], terms[2], terms[3]
    for l in range(n_layers):
        for k in range(k_atoms):
            th[l, k] = x[l * k_atoms + k]
            ph[l, k] = complex(math.cos(th[l, k]), math.sin(th[l, k]))
    if joint:
        _softmax(x[n_layers * k_atoms:], p_total, p)
    else:
        p[:] = p_fixed
    rows = basis.shape[0]
    for r in range(rows):
        for k in range(k_atoms):
            fwd[0, r, k] = basis[r, k] * ph[0, k]
    for l in range(1, n_layers):
        np.dot(fwd[l - 1], wt, tmp)
        for r in range(rows):
            for k in range(k_atoms):
                fwd[l, r, k] = tmp[r, k] * ph[l, k]
    if reduced:
        np.dot(hh, fwd[n_layers - 1].T, hb)
        np.dot(hb, coef_t, g)
    else:
        np.dot(hh, fwd[n_layers - 1].T, g)
    value = 0.0
    for m in range(m_streams):
        acc = 0.0
        for j in range(m_streams):
            g2[m, j] = g[m, j].real ** 2 + g[m, j].imag ** 2
            if j != m:
                acc += g2[m, j] * p[j]
        sig[m] = g2[m, m] * p[m]
        intf[m] = acc + noise
        rate[m] = math.log1p(sig[m] / intf[m]) / LN2
        value += w[m] * (math.log(max(rate[m], PF_RATE_FLOOR)) if pf else rate[m])
    return value


@compiled()
def _gradient(joint: bool, hh: np.ndarray, w: np.ndarray, link: tuple, pf: bool, buf: tuple, out: np.ndarray
              ) -> None:
    """∇f in x into ``out`` from the ``buf`` of ``_value`` at the same point: the backward pass with its stream sum
    first, and ∂f/∂z_j = p_j (∂f/∂p_j − Σ_i p_i ∂f/∂p_i / P_ATC) (docs/sim.md, "Fleet-size optimisation")."""
    _, ph, fwd, u, u2, g, d, g2, b, terms, g_th, dc = buf
    _, coef, _, _, wd, _, p_total = link
    reduced = coef.shape[1] < coef.shape[0]
    n_layers, k_atoms = g_th.shape
    m_streams = hh.shape[0]
    p, sig, intf, rate = terms[0], terms[1], terms[2], terms[3]
    for m in range(m_streams):
        sens = w[m]
        if pf:
            sens = w[m] / max(rate[m], PF_RATE_FLOOR) if rate[m] > PF_RATE_FLOOR else 0.0
        scale = sens / LN2 / (sig[m] + intf[m])
        off = scale * (-sig[m] / intf[m])
        for j in range(m_streams):
            b[m, j] = scale if j == m else off
            d[m, j] = g[m, j].conjugate() * (b[m, j] * p[j])
    if reduced:
        np.dot(d, coef, dc)
        np.dot(dc.T, hh, u)
    else:
        np.dot(d.T, hh, u)
    for l in range(n_layers - 1, -1, -1):
        g_th[l] = 0.0
        for r in range(u.shape[0]):
            for k in range(k_atoms):
                g_th[l, k] += (fwd[l, r, k] * u[r, k]).imag
        for k in range(k_atoms):
            out[l * k_atoms + k] = -2.0 * g_th[l, k]
        if l > 0:
            for r in range(u.shape[0]):
                for k in range(k_atoms):
                    u2[r, k] = u[r, k] * ph[l, k]
            np.dot(u2, wd, u)
    if joint:
        lk = n_layers * k_atoms
        for j in range(m_streams):
            dfdp = 0.0
            for m in range(m_streams):
                dfdp += b[m, j] * g2[m, j]
            out[lk + j] = dfdp
        share = np.dot(p, out[lk:]) / p_total
        for j in range(m_streams):
            out[lk + j] = p[j] * (out[lk + j] - share)


@compiled()
def _direction(g: np.ndarray, pairs: tuple, count: int, head: int, out: np.ndarray) -> None:
    """The L-BFGS direction H g into ``out`` by the two-loop recursion over the ``count`` newest pairs
    (``pairs`` = (s, y, ρ = 1/s·y, scratch), a ring whose newest pair is at ``head``); g itself without pairs."""
    s_hist, y_hist, rho, alpha = pairs
    mem = s_hist.shape[0]
    out[:] = g
    for j in range(count):
        i = (head - j) % mem
        alpha[j] = rho[i] * np.dot(s_hist[i], out)
        out -= alpha[j] * y_hist[i]
    if count > 0:
        out *= np.dot(s_hist[head], y_hist[head]) / np.dot(y_hist[head], y_hist[head])
    for j in range(count - 1, -1, -1):
        i = (head - j) % mem
        out += (alpha[j] - rho[i] * np.dot(y_hist[i], out)) * s_hist[i]


@compiled()
def _store_pair(pairs: tuple, count: int, head: int, s: np.ndarray, y: np.ndarray) -> tuple[int, int]:
    """Push (s, y) as the newest pair if s·y > 0 (relative to |s||y|); returns (count, head)."""
    s_hist, y_hist, rho, _ = pairs
    sy = np.dot(s, y)
    if not sy > 1e-12 * math.sqrt(np.dot(s, s) * np.dot(y, y)):
        return count, head
    head = (head + 1) % s_hist.shape[0]
    s_hist[head] = s
    y_hist[head] = y
    rho[head] = 1.0 / sy
    return min(count + 1, s_hist.shape[0]), head


@compiled()
def _trial_step(g: np.ndarray, count: int, d: np.ndarray) -> tuple[float, float, int]:
    """(slope ∇f·d, trial step, count): a non-ascent d becomes g with the memory cleared (count 0); the step moves
    the largest entry by π from no pairs, else is 1 capped there; 0 where d = 0."""
    slope = np.dot(d, g)
    if not slope > 0.0:
        count = 0
        d[:] = g
        slope = np.dot(g, g)
    dmax = np.abs(d).max()
    if not dmax > 0.0:
        return slope, 0.0, count
    cap = math.pi / dmax
    return slope, cap if count == 0 else min(1.0, cap), count


@compiled(nogil=True)
def _ascend(x: np.ndarray, p_fixed: np.ndarray, hh: np.ndarray, w: np.ndarray, link: tuple, pf: bool, joint: bool,
            n_layers: int, rule: tuple, p_out: np.ndarray, values: np.ndarray, history: np.ndarray,
            counts: np.ndarray) -> None:
    """Each slot of x (N, D) in place; ``rule`` = (max_iter, tol, memory, armijo_c, max_backtracks, patience).
    Writes the final powers (N, M), values (N,), the value after each pass (max_iter + 1, N; rows past a slot's
    passes unset) and counts (2, N): accepted steps, passes."""
    max_iter, tol, memory, armijo_c, max_backtracks, patience = rule
    n, dim = x.shape
    lk = n_layers * hh.shape[2]
    buf = _buffers(n_layers, hh.shape[1], hh.shape[2], link[0].shape[0])
    pairs = (np.empty((memory, dim)), np.empty((memory, dim)), np.empty(memory), np.empty(memory))
    grad, trial, g_trial, d = np.empty(dim), np.empty(dim), np.empty(dim), np.empty(dim)
    for i in range(n):
        xi, hi, wi, pi = x[i], hh[i], w[i], p_fixed[i]
        f = _value(xi, pi, joint, hi, wi, link, pf, buf)
        _gradient(joint, hi, wi, link, pf, buf, grad)
        p_out[i] = buf[9][0]
        history[0, i] = f
        count, head, small, accepted, passes = 0, 0, 0, 0, 0
        for _ in range(max_iter):
            _direction(grad, pairs, count, head, d)
            slope, step, count = _trial_step(grad, count, d)
            f0, moved = f, False
            for _b in range(max_backtracks if step > 0.0 else 0):
                for j in range(dim):
                    trial[j] = _wrap(xi[j] + step * d[j]) if j < lk else xi[j] + step * d[j]
                ft = _value(trial, pi, joint, hi, wi, link, pf, buf)
                if ft >= f0 + armijo_c * step * slope:
                    _gradient(joint, hi, wi, link, pf, buf, g_trial)
                    count, head = _store_pair(pairs, count, head, step * d, grad - g_trial)
                    xi[:] = trial
                    grad[:] = g_trial
                    p_out[i] = buf[9][0]
                    f, moved = ft, True
                    break
                step *= 0.5
            passes += 1
            accepted += moved
            history[passes, i] = f
            small = 0 if f - f0 > tol * max(1.0, abs(f)) else small + 1
            if not (moved and small < patience):
                break
        values[i], counts[0, i], counts[1, i] = f, accepted, passes


def lbfgs_ascent(channel: SimChannel, x: np.ndarray, p: np.ndarray, hh: np.ndarray, w: np.ndarray, objective: str,
                 *, joint: bool, max_iter: int, tol: float, patience: int = 1, memory: int = LBFGS_MEMORY,
                 armijo_c: float = 1e-4, max_backtracks: int = 40
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Maximise each slot's objective from x (N, D), θ already wrapped (D = L K, or L K + M for ``joint``: z after
    θ), at powers p (N, M) unless ``joint``; hh = conj(h) (N, M, K), weights w (N, M).

    Direction H∇f from the last ``memory`` pairs (s, y = ∇f_old − ∇f_new) with s·y > 0 (others are skipped); the
    first direction and any non-ascent one fall back to the gradient (memory cleared) with the trial step that moves
    the largest entry by π; otherwise the trial step is 1, capped so that no entry moves by more than π; it is halved
    until f(x + t d) ≥ f(x) + c t ∇f·d, θ wrapped into [0, 2π). A slot stops once ``patience`` iterations in a row
    each gain at most ``tol * max(1, |f|)``, once it finds no acceptable step, or after ``max_iter``.
    Returns (x, powers (N, M), value (N,), history (I+1, N): the value after each pass, carried forward once a slot
    stops, iterations (N,))."""
    n = x.shape[0]
    x = np.array(x, dtype=float, order="C")
    p_out, value, history = np.empty((n, channel.M)), np.empty(n), np.empty((max_iter + 1, n))
    counts = np.empty((2, n), dtype=np.int64)
    link = channel_link(channel)
    rule = (int(max_iter), float(tol), int(memory), float(armijo_c), int(max_backtracks), int(patience))
    _ascend(x, _frozen(p, float), _frozen(hh, complex), _frozen(w, float), link, objective == "proportional_fair",
            joint, channel.L, rule, p_out, value, history, counts)
    iters, passes = counts
    history = history[:passes.max() + 1]
    for i, last in enumerate(passes):
        history[last + 1:, i] = history[last, i]
    return x, p_out, value, history, iters


def channel_link(channel: SimChannel) -> tuple:
    """What the compiled evaluation takes of a channel: (basis, coef, coefᵀ, Wᵀ, W, noise, P_ATC), the antennas'
    rows w1ᵀ = coef · basis (``SimChannel.antenna_basis``)."""
    basis, coef = channel.antenna_basis
    return (_frozen(basis, complex), _frozen(coef, complex), _frozen(coef.T, complex), _frozen(channel._wt, complex),
            _frozen(channel._w, complex), float(channel.config.noise), float(channel.config.p_total))


def _frozen(a: np.ndarray, dtype: type) -> np.ndarray:
    """A C-contiguous read-only view (or copy) of an input: one compiled signature whether or not the caller's array
    is writeable."""
    out = np.ascontiguousarray(a, dtype=dtype).view()
    out.flags.writeable = False
    return out
