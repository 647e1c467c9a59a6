"""The SIM channel: geometry, the Rayleigh-Sommerfeld transfer between layers, the batched cascade
G = Ψ^L W^L ⋯ W^2 Ψ^1, the gains h_m^H G w_m'^1, and the exact gradient of the objective in the phases (a forward
and a backward pass). Conventions, shapes and the Rician draws: docs/sim.md."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aam_mujoco.comm.config import SimConfig, check_objective
from aam_mujoco.comm.rates import (
    LN2,
    check_power,
    check_weights,
    rate_sensitivity,
    rates_from_gains,
    sinr_terms,
    slot_objective,
)

__all__ = ["TWO_PI", "CascadeState", "SimChannel", "rayleigh_sommerfeld"]

TWO_PI = 2.0 * math.pi


def _slots_times(x: np.ndarray, mat: np.ndarray) -> np.ndarray:
    """x (N, M, K) @ mat (K, K), one BLAS call per slot: every call has the same shape (M, K) @ (K, K), so a slot's
    result does not depend on how many slots are batched. (One (N·M, K) product would not do: OpenBLAS computes
    the rows left over from its row blocks with other kernels, whose rounding differs, so a row's last bits would
    depend on N·M; its blocking depends on the CPU.)"""
    return np.matmul(x, mat)



def _row_basis(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(basis (r, K), coef (M, r)) with rows (M, K) = coef · basis to rounding: the singular directions above ε times
    the largest; (rows, identity) where that keeps them all (docs/sim.md, "Fleet-size optimisation")."""
    u, s, vh = np.linalg.svd(rows, full_matrices=False)
    r = int(np.count_nonzero(s > s[0] * np.finfo(float).eps))
    if r >= rows.shape[0] or s[0] == 0.0:
        return rows, np.eye(rows.shape[0], dtype=complex)
    return np.ascontiguousarray(s[:r, None] * vh[:r]), np.ascontiguousarray(u[:, :r])


def rayleigh_sommerfeld(dst: np.ndarray, src: np.ndarray, wavelength: float) -> np.ndarray:
    """Transfer matrix [dst, src] between point sets (D, 3) and (S, 3) (ERRATA formula; atom area (λ/2)²)."""
    delta = dst[:, None, :] - src[None, :, :]
    d = np.sqrt((delta**2).sum(axis=-1))
    cos_chi = delta[..., 2] / d
    area = (wavelength / 2.0) ** 2
    return area * cos_chi / d * (1.0 / (TWO_PI * d) - 1j / wavelength) * np.exp(1j * TWO_PI * d / wavelength)



@dataclass(frozen=True, eq=False)
class CascadeState:
    """What a forward pass leaves for the backward pass: phasors e^{jθ} (N, L, K), forward states (L, N, M, K),
    gains (N, M, M). ``take(rows)`` selects slots."""

    phasors: np.ndarray
    forward: np.ndarray
    gains: np.ndarray

    def take(self, rows: np.ndarray) -> CascadeState:
        return CascadeState(self.phasors[rows], self.forward[:, rows], self.gains[rows])

    def put(self, rows: np.ndarray, other: CascadeState, src: np.ndarray) -> None:
        """Overwrite slots ``rows`` with slots ``src`` of ``other`` (in place)."""
        self.phasors[rows] = other.phasors[src]
        self.forward[:, rows] = other.forward[:, src]
        self.gains[rows] = other.gains[src]


class SimChannel:
    """Geometry, inter-layer transfer and the batched downlink of a SIM-equipped ATCo station.

    Attributes built once: ``atom_positions`` (L, K, 3), ``antenna_positions`` (M, 3), ``inter_layer``
    (L−1, K, K) = W^2..W^L stored [dst, src] (all equal: the layer gaps are equal), ``w1`` (K, M) whose column m is
    w_m^1, ``antenna_basis`` = (basis (r, K), coef (M, r)): the rows w_m^1ᵀ = coef · basis to rounding, r ≤ M their
    numerical rank (the compiled ascent propagates r rows instead of M).
    """

    def __init__(self, config: SimConfig | None = None) -> None:
        cfg = SimConfig() if config is None else config
        if not isinstance(cfg, SimConfig):
            raise ValueError(f"config: must be a SimConfig, got {type(cfg).__name__}")
        self.config = cfg
        self.L = cfg.layers
        self.K = cfg.atoms_per_layer
        self.M = cfg.antennas
        lam = cfg.wavelength
        self.station = np.array(cfg.station, dtype=float)
        kx = cfg.atoms_per_side
        offsets = (np.arange(kx) - (kx - 1) / 2.0) * (lam / 2.0)
        ix = np.tile(np.arange(kx), kx)       # k = iy*Kx + ix: x varies fastest
        iy = np.repeat(np.arange(kx), kx)
        atoms = np.empty((self.L, self.K, 3))
        atoms[:, :, 0] = self.station[0] + offsets[ix]
        atoms[:, :, 1] = self.station[1] + offsets[iy]
        atoms[:, :, 2] = self.station[2] + cfg.layer_spacing * np.arange(1, self.L + 1)[:, None]
        self.atom_positions = atoms
        ant = np.tile(self.station, (self.M, 1))
        ant[:, 0] += (np.arange(self.M) - (self.M - 1) / 2.0) * (lam / 2.0)
        self.antenna_positions = ant
        self.w1 = rayleigh_sommerfeld(atoms[0], ant, lam)                      # (K, M)
        w = rayleigh_sommerfeld(atoms[1], atoms[0], lam) if self.L > 1 else np.zeros((self.K, self.K), complex)
        self._w = w                                                            # W^l, [dst, src]
        self._wt = np.ascontiguousarray(w.T)                                   # for row-vector propagation
        self._w1t = np.ascontiguousarray(self.w1.T)                            # (M, K): row m' = w_{m'}^1
        self.antenna_basis = _row_basis(self._w1t)
        self.inter_layer = np.repeat(w[None], self.L - 1, axis=0)
        for arr in (self.atom_positions, self.antenna_positions, self.w1, self.inter_layer, self.station):
            arr.setflags(write=False)

    def __repr__(self) -> str:
        return f"SimChannel({self.config!r})"

    # ---------------------------------------------------------------- validation
    def check_positions(self, positions: object) -> np.ndarray:
        """Validate eVTOL positions (N, M, 3) in metres (finite, none at the station); returns a float copy."""
        q = np.asarray(positions, dtype=float)
        if q.ndim != 3 or q.shape[1] != self.M or q.shape[2] != 3 or q.shape[0] < 1:
            raise ValueError(f"positions: must have shape (N, {self.M}, 3) (slots, eVTOLs = antennas, xyz), "
                             f"got {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError("positions: must be finite")
        d = np.sqrt(((q - self.station) ** 2).sum(axis=-1))
        if np.any(d == 0.0):
            n, m = np.argwhere(d == 0.0)[0]
            raise ValueError(f"positions: eVTOL {m} at slot {n} is exactly at the station B = {tuple(self.station)} "
                             "(distance 0: the path loss is undefined)")
        return np.array(q)

    def check_theta(self, theta: object, n: int | None = None) -> np.ndarray:
        """Validate phases (N, L, K) in rad (finite); returns a float copy."""
        th = np.asarray(theta, dtype=float)
        if th.ndim != 3 or th.shape[1:] != (self.L, self.K) or (n is not None and th.shape[0] != n):
            want = f"({'N' if n is None else n}, {self.L}, {self.K})"
            raise ValueError(f"theta: must have shape {want} (slots, layers, atoms), got {th.shape}")
        if not np.all(np.isfinite(th)):
            raise ValueError("theta: must be finite")
        return np.array(th)

    # ---------------------------------------------------------------- channels
    def _fading(self, n: int, m: int, width: int, stream: int) -> np.ndarray:
        out = np.empty((n, m, width), dtype=complex)
        for i in range(n):
            z = np.random.default_rng([self.config.seed, stream, i]).standard_normal((m, width, 2))
            out[i] = (z[..., 0] + 1j * z[..., 1]) / math.sqrt(2.0)
        return out

    def _links(self, q: np.ndarray, points: np.ndarray, stream: int, sign: float) -> np.ndarray:
        """√(ρ0/d^α) [√(κ/(κ+1)) e^{sign·j2π r/λ} + √(1/(κ+1)) ñ] from ``points`` (P, 3) to each eVTOL: (N, M, P)."""
        cfg = self.config
        d = np.sqrt(((q - self.station) ** 2).sum(axis=-1))                         # (N, M)
        amp = np.sqrt(cfg.rho0 / d**cfg.path_loss_exp)[..., None]                   # (N, M, 1)
        los = math.sqrt(cfg.rician / (cfg.rician + 1.0))
        if cfg.channel == "paper_literal":
            return np.broadcast_to(amp * los, q.shape[:2] + (points.shape[0],)).astype(complex)
        r = np.sqrt(((q[:, :, None, :] - points[None, None, :, :]) ** 2).sum(axis=-1))   # (N, M, P)
        h = amp * los * np.exp(sign * 1j * TWO_PI * r / cfg.wavelength)
        if cfg.channel == "rician":
            h = h + amp * math.sqrt(1.0 / (cfg.rician + 1.0)) * self._fading(q.shape[0], q.shape[1], points.shape[0],
                                                                               stream)
        return h

    def downlink(self, positions: np.ndarray) -> np.ndarray:
        """Channel h (N, M, K) from the atoms of the last layer to each eVTOL (not conjugated: h carries
        e^{−j2π r/λ}, so the row h_m^H that multiplies G carries e^{+j2π r/λ}, ERRATA 4)."""
        q = self.check_positions(positions)
        return self._links(q, self.atom_positions[-1], 0, -1.0)

    def antenna_links(self, positions: np.ndarray) -> np.ndarray:
        """MIMO-baseline channel (N, M, M) [eVTOL m, antenna a], the entry of the received signal: the same LoS/Rician
        model from the antenna positions, carrying e^{+j2π d/λ} (ERRATA 4)."""
        q = self.check_positions(positions)
        return self._links(q, self.antenna_positions, 1, 1.0)

    # ---------------------------------------------------------------- cascade
    def beamformer(self, theta: np.ndarray) -> np.ndarray:
        """The explicit cascade G = Ψ^L W^L ⋯ W^2 Ψ^1, shape (N, K, K) (for inspection; the hot path avoids it)."""
        th = self.check_theta(theta)
        ph = np.exp(1j * th)
        g = ph[:, 0, :, None] * np.eye(self.K)
        for l in range(1, self.L):
            g = ph[:, l, :, None] * np.matmul(self._w, g)
        return g

    def _forward(self, ph: np.ndarray) -> np.ndarray:
        """Row-form forward pass (L, N, M, K): out[l−1, n, m′, k] = [Ψ^l W^l ⋯ W^2 Ψ^1 w_{m′}^1]_k, l = 1..L."""
        out = np.empty((self.L, ph.shape[0], self.M, self.K), dtype=complex)
        np.multiply(self._w1t[None, :, :], ph[:, None, 0, :], out=out[0])
        for l in range(1, self.L):
            np.multiply(_slots_times(out[l - 1], self._wt), ph[:, None, l, :], out=out[l])
        return out

    @staticmethod
    def _gains_from(hh: np.ndarray, a_last: np.ndarray) -> np.ndarray:
        return np.matmul(hh, a_last.transpose(0, 2, 1))

    def _gains_links(self, theta: np.ndarray, hh: np.ndarray) -> np.ndarray:
        return self._gains_from(hh, self._forward(np.exp(1j * theta))[-1])

    # ---------------------------------------------------------------- public evaluation
    def gains(self, theta: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """Complex gains g (N, M, M), g[n, m, m′] = h_m^H G w_{m′}^1 (stream m′ as received by eVTOL m)."""
        q = self.check_positions(positions)
        th = self.check_theta(theta, q.shape[0])
        hh = np.conj(self._links(q, self.atom_positions[-1], 0, -1.0))
        return self._gains_links(th, hh)

    def rates(self, theta: np.ndarray, p: np.ndarray, positions: np.ndarray, paper_literal: bool = False
              ) -> np.ndarray:
        """Per-eVTOL rates (N, M) in bit/s/Hz (``paper_literal``: the paper's literal interference term)."""
        g = self.gains(theta, positions)
        pw = check_power(p, g.shape[0], self.M)
        return rates_from_gains(g.real**2 + g.imag**2, pw, self.config.noise, paper_literal)

    def sum_rate(self, theta: np.ndarray, p: np.ndarray, positions: np.ndarray, weights: np.ndarray | None = None,
                 paper_literal: bool = False) -> float:
        """Σ_n Σ_m w_m R_m[n] in bit/s/Hz (weights (M,) or (N, M); default 1 = the paper's sum rate)."""
        r = self.rates(theta, p, positions, paper_literal)
        w = check_weights(weights, r.shape[0], self.M)
        return float((w * r).sum())

    def objective(self, theta: np.ndarray, p: np.ndarray, positions: np.ndarray, weights: np.ndarray | None = None,
                  objective: str = "sum_rate", paper_literal: bool = False) -> np.ndarray:
        """Per-slot objective (N,): weighted sum rate, or Σ_m w_m ln R_m for ``objective="proportional_fair"``."""
        obj = check_objective(objective)
        r = self.rates(theta, p, positions, paper_literal)
        return slot_objective(r, check_weights(weights, r.shape[0], self.M), obj)

    def sum_rate_gradient(self, theta: np.ndarray, p: np.ndarray, positions: np.ndarray,
                          weights: np.ndarray | None = None, objective: str = "sum_rate",
                          paper_literal: bool = False) -> np.ndarray:
        """Exact gradient (N, L, K) of the objective w.r.t. θ (ERRATA 9), by a forward and a backward pass.

        Default: ∂(Σ_m R_m)/∂θ. ``weights``/``objective`` select the weighted sum rate or proportional fairness;
        ``paper_literal=True`` returns the paper's Σ_m γ_m p_m η_m instead (the gradient of ln(Σ p_m|g_mm|² + σ²)).
        """
        q = self.check_positions(positions)
        th = self.check_theta(theta, q.shape[0])
        pw = check_power(p, q.shape[0], self.M)
        w = check_weights(weights, q.shape[0], self.M)
        obj = check_objective(objective)
        hh = np.conj(self._links(q, self.atom_positions[-1], 0, -1.0))
        return self._value_and_gradient(th, pw, hh, w, obj, paper_literal)[1]

    # ---------------------------------------------------------------- hot-path internals (validated inputs)
    def _evaluate(self, theta: np.ndarray, p: np.ndarray, hh: np.ndarray, w: np.ndarray, objective: str,
                  paper_literal: bool) -> tuple[np.ndarray, np.ndarray, CascadeState]:
        """(per-slot objective (N,), rates (N, M), cascade state for the gradient) for validated inputs."""
        ph = np.exp(1j * theta)
        fwd = self._forward(ph)
        g = self._gains_from(hh, fwd[-1])
        r = rates_from_gains(g.real**2 + g.imag**2, p, self.config.noise, paper_literal)
        return slot_objective(r, w, objective), r, CascadeState(ph, fwd, g)

    def _value(self, theta: np.ndarray, p: np.ndarray, hh: np.ndarray, w: np.ndarray, objective: str,
               paper_literal: bool) -> tuple[np.ndarray, np.ndarray]:
        """(per-slot objective (N,), rates (N, M)) for validated inputs; hh = conj(h)."""
        value, r, _ = self._evaluate(theta, p, hh, w, objective, paper_literal)
        return value, r

    def _value_and_gradient(self, theta: np.ndarray, p: np.ndarray, hh: np.ndarray, w: np.ndarray, objective: str,
                            paper_literal: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(per-slot objective (N,), gradient (N, L, K), rates (N, M)) for validated inputs."""
        value, r, state = self._evaluate(theta, p, hh, w, objective, paper_literal)
        return value, self._gradient(state, r, p, hh, w, objective, paper_literal), r

    def _gradient(self, state: CascadeState, rates: np.ndarray, p: np.ndarray, hh: np.ndarray, w: np.ndarray,
                  objective: str, paper_literal: bool) -> np.ndarray:
        """Backward pass: ∂f/∂θ (N, L, K) from the cascade state of a forward pass at θ (ERRATA 9).

        ∂f/∂θ_k^l = Σ_{m,m′} C_mm′ 2 Re{g*_mm′ · j [h_m^H V^l]_k a^l_{km′}} with a^l = Ψ^l W^l ⋯ Ψ^1 w^1 the
        forward state and c^l = h^H V^l propagated backwards (c^L = h^H, c^{l−1} = (c^l Ψ^l) W^l).
        """
        ph, fwd, g = state.phasors, state.forward, state.gains
        n, m, k = hh.shape
        g2 = g.real**2 + g.imag**2
        noise = self.config.noise
        eye = np.eye(m)
        if paper_literal:
            total = (np.diagonal(g2, axis1=1, axis2=2) * p).sum(axis=-1, keepdims=True) + noise
            coef = eye * (w * p / total)[:, :, None]                         # γ p_m on the diagonal (no 1/ln 2)
        else:
            signal, interference = sinr_terms(g2, p, noise)
            t = signal + interference
            sens = rate_sensitivity(rates, w, objective) / LN2               # (N, M)
            coef = sens[:, :, None] * (p[:, None, :] / t[:, :, None] - (1.0 - eye) * p[:, None, :]
                                       / interference[:, :, None])
        d = coef * np.conj(g)                                                # (N, M, M')
        grad = np.empty((n, self.L, k))
        c = hh                                                               # c^L = h^H
        for l in range(self.L - 1, -1, -1):
            e = np.matmul(d, fwd[l])                                         # (N, M, K)
            grad[:, l, :] = -2.0 * (c * e).imag.sum(axis=1)
            if l > 0:
                c = _slots_times(c * ph[:, None, l, :], self._w)
        return grad
