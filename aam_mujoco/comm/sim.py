"""SIM (stacked intelligent metasurface) downlink model: configuration, geometry, cascade, gains, rates, gradient.

Conventions (binding, from the paper's ERRATA, so that every implementation agrees to rounding):

* ATCo station at ``B``. The ``M`` antennas lie on a line along x at spacing λ/2, centred on B, at B's height.
* Layer ``l = 1..L`` is parallel to the x-y plane at height ``l * thickness / L`` above B (the antenna-to-first-layer
  gap equals the layer spacing). Each layer holds ``K = Kx * Kx`` meta-atoms at pitch λ/2 centred on the vertical
  line through B; atom ``k = iy * Kx + ix`` (x varies fastest); each atom has area (λ/2)².
* Rayleigh-Sommerfeld transfer from a source point to a destination point at distance ``d`` and height difference
  ``Δz``: ``(λ/2)² cos χ / d · (1/(2πd) − j/λ) · e^{+j2πd/λ}`` with ``cos χ = Δz/d``. ``W^l`` (l = 2..L) is stored
  ``[destination atom of layer l, source atom of layer l−1]``; ``w_m^1`` (column m of ``w1``) is the transfer from
  antenna m to the atoms of layer 1. All layer gaps are equal, so ``W^2 = … = W^L``.
* Cascade ``G = Ψ^L W^L Ψ^{L−1} ⋯ W^2 Ψ^1`` with ``Ψ^l = diag(e^{jθ^l})``.
* Last-layer-to-eVTOL channel ``h_{m,k} = √(ρ0/d_m^α) [√(κ/(κ+1)) e^{−j2π r_mk/λ} + √(1/(κ+1)) ñ_mk]`` with
  ``d_m = ‖q_m − B‖`` and ``r_mk`` the distance from atom k of layer L to eVTOL m. ``channel="los"`` (default) sets
  ñ = 0; ``"rician"`` draws ñ ~ CN(0, 1); ``"paper_literal"`` is the paper's h̄ = 1 (the bracket is √(κ/(κ+1))).
  Sign (ERRATA 4, corrected): the row that multiplies G is h_m^H, which carries e^{+j2π r_mk/λ} like W^l and w^1,
  so every hop antenna → layer 1 → … → layer L → eVTOL advances the phase alike, as one wave does.
* Gain of stream m′ at eVTOL m: ``g[n, m, m′] = h_m^H G w_{m′}^1`` (h_m^H is the conjugate transpose of h_m).
* MIMO baseline (no SIM): ``antenna_links`` is the entry H[m, a] of the received signal y_m = Σ_a H[m, a] x_a, so
  it carries e^{+j2π d_ma/λ} (plus √(1/(κ+1)) ñ_ma under ``"rician"``); only |H|² enters its rates.
* ``SINR_m = |g_mm|² p_m / (Σ_{m′≠m} |g_mm′|² p_m′ + σ²)``; ``R_m = log2(1 + SINR_m)`` in bit/s/Hz. The paper's
  literal SINR (interference ``Σ_{m′≠m} |g_{m′m′}|² p_m′``) is available behind ``paper_literal=True``.

Rician draws are deterministic: the ñ of slot ``n`` (an (M, K) array) comes from
``numpy.random.default_rng([config.seed, 0, n])`` (real and imaginary parts standard normal over √2), and the
antenna-to-eVTOL draws of the MIMO baseline from ``default_rng([config.seed, 1, n])``. A given configuration and
slot index therefore always sees the same fading, whatever the number of slots passed (slot ``n`` of a batch equals
slot ``n`` of any longer batch).

Array shapes: phases θ (N, L, K); powers p (N, M); positions (N, M, 3); gains (N, M, M); rates (N, M).
A slot's numbers do not depend on the other slots of a batch, to the bit: every matrix product is one BLAS call
per slot, of a shape that does not depend on N.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi
LN2 = math.log(2.0)
CHANNEL_MODELS = ("los", "rician", "paper_literal")
OBJECTIVES = ("sum_rate", "proportional_fair")
#: Rates below this (bit/s/Hz) are floored inside the proportional-fair logarithm.
PF_RATE_FLOOR = 1e-12

_SIM_KEYS = (
    "layers", "atoms_per_layer", "wavelength_m", "thickness_m", "antennas", "p_total_dbm", "rho0_db",
    "noise_dbm", "path_loss_exp", "rician_db", "channel", "seed", "station", "objective",
)


# ----------------------------------------------------------------------------------------------------------------
# scalar validation helpers (shared with the other comm modules)
# ----------------------------------------------------------------------------------------------------------------
def _is_int(value: object) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _is_real(value: object) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _int(name: str, value: object, minimum: int, maximum: int | None = None) -> int:
    if not _is_int(value) or int(value) < minimum or (maximum is not None and int(value) > maximum):
        upto = "" if maximum is None else f" and <= {maximum}"
        raise ValueError(f"{name}: must be an integer >= {minimum}{upto}, got {value!r}")
    return int(value)


def _positive(name: str, value: object, maximum: float = math.inf) -> float:
    if not _is_real(value) or not math.isfinite(float(value)) or not 0.0 < float(value) <= maximum:
        upto = "" if maximum == math.inf else f" and <= {maximum:g}"
        raise ValueError(f"{name}: must be a finite number > 0{upto}, got {value!r}")
    return float(value)


def _nonnegative(name: str, value: object, maximum: float = math.inf) -> float:
    if not _is_real(value) or not math.isfinite(float(value)) or not 0.0 <= float(value) <= maximum:
        upto = "" if maximum == math.inf else f" and <= {maximum:g}"
        raise ValueError(f"{name}: must be a finite number >= 0{upto}, got {value!r}")
    return float(value)


# Upper bounds of the [sim] table: a SIM of at most 100 layers of 100 x 100 atoms, at most 10 m thick, wavelengths
# up to 10 m (30 MHz); at most 1000 antennas (one per eVTOL, as many as a platoon may have); the transmit power up
# to 60 dBm (1 kW); a reference gain up to 0 dB (no gain at 1 m); noise up to 30 dBm (1 W); path-loss exponents
# up to 10; a Rician factor within +-100 dB; the station within 1000 km of the origin.
SIM_BOUNDS: dict[str, tuple[float, float]] = {
    "layers": (1, 100), "atoms_per_layer": (1, 10_000), "wavelength_m": (0.0, 10.0), "thickness_m": (0.0, 10.0),
    "antennas": (1, 1000), "p_total_dbm": (-100.0, 60.0), "rho0_db": (-200.0, 0.0), "noise_dbm": (-250.0, 30.0),
    "path_loss_exp": (0.0, 10.0), "rician_db": (-100.0, 100.0), "station": (-1.0e6, 1.0e6),
}
_DB_KEYS = {"p_total_dbm": ("p_total", 30.0), "rho0_db": ("rho0", 0.0), "noise_dbm": ("noise", 30.0),
            "rician_db": ("rician", 0.0)}


def _db_in_bounds(name: str, value: object, offset_db: float) -> float:
    """`_from_db` of a dB value within SIM_BOUNDS[name]."""
    lo, hi = SIM_BOUNDS[name]
    db = _finite(name, value)
    if not lo <= db <= hi:
        raise ValueError(f"{name}: must be in [{lo:g}, {hi:g}], got {db:g}")
    return _from_db(name, db, offset_db)


def _finite(name: str, value: object) -> float:
    if not _is_real(value) or not math.isfinite(float(value)):
        raise ValueError(f"{name}: must be a finite number, got {value!r}")
    return float(value)


def _from_db(name: str, value: object, offset_db: float) -> float:
    """Linear value of a dB (offset 0) or dBm (offset 30: result in W) number; it must be finite and > 0."""
    db = _finite(name, value)
    try:
        linear = 10.0 ** ((db - offset_db) / 10.0)
    except OverflowError:
        linear = math.inf
    if not 0.0 < linear < math.inf:
        raise ValueError(f"{name}: {value!r} gives a linear value outside (0, inf); use a smaller magnitude")
    return linear


def _square(name: str, value: object) -> int:
    k = _int(name, value, 1, 10_000)
    root = math.isqrt(k)
    if root * root != k:
        raise ValueError(f"{name}: must be a square number (K = Kx*Kx: 1, 4, 9, 16, ...), got {k}")
    return k


def _channel_model(name: str, value: object) -> str:
    if not isinstance(value, str) or value not in CHANNEL_MODELS:
        raise ValueError(f"{name}: must be one of {', '.join(repr(c) for c in CHANNEL_MODELS)}, got {value!r}")
    return value


def _station(name: str, value: object) -> tuple[float, float, float]:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 3:  # type: ignore[arg-type]
        raise ValueError(f"{name}: must be a 3-vector [x, y, z] of finite numbers in metres, got {value!r}")
    out = []
    bound = SIM_BOUNDS["station"][1]
    for item in value:  # type: ignore[union-attr]
        if not _is_real(item) or not math.isfinite(float(item)) or abs(float(item)) > bound:
            raise ValueError(f"{name}: must be a 3-vector [x, y, z] of finite numbers in metres, each of magnitude "
                             f"<= {bound:g}, got {value!r}")
        out.append(float(item))
    return (out[0], out[1], out[2])


def check_objective(objective: object) -> str:
    """Validate an objective name ("sum_rate" or "proportional_fair")."""
    if not isinstance(objective, str) or objective not in OBJECTIVES:
        raise ValueError(f"objective: must be one of {', '.join(repr(o) for o in OBJECTIVES)}, got {objective!r}")
    return objective


def check_weights(weights: object, n: int, m: int) -> np.ndarray:
    """Validate per-eVTOL weights, shape (M,) or (N, M), all finite and > 0; returns an (N, M) float array."""
    if weights is None:
        return np.ones((n, m))
    w = np.asarray(weights, dtype=float)
    if w.shape not in ((m,), (n, m)):
        raise ValueError(f"weights: must have shape ({m},) or ({n}, {m}), got {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w <= 0.0):
        raise ValueError("weights: must be finite and > 0")
    return np.array(np.broadcast_to(w, (n, m)))


def check_power(p: object, n: int, m: int, p_total: float | None = None, name: str = "p") -> np.ndarray:
    """Validate powers of shape (N, M): finite, >= 0 and (if p_total is given) summing to at most p_total per slot."""
    arr = np.asarray(p, dtype=float)
    if arr.shape != (n, m):
        raise ValueError(f"{name}: must have shape ({n}, {m}) (slots, eVTOLs), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
        raise ValueError(f"{name}: powers must be finite and >= 0 W")
    if p_total is not None and np.any(arr.sum(axis=1) > p_total * (1.0 + 1e-12)):
        raise ValueError(f"{name}: the powers of a slot sum to more than p_total = {p_total} W")
    return np.array(arr)


# ----------------------------------------------------------------------------------------------------------------
# configuration
# ----------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SimConfig:
    """SIM and link parameters in linear SI units; defaults are the paper's Table "Simulation parameters".

    layers: L; atoms_per_layer: K (a square number); wavelength, thickness: m; antennas: M (one per eVTOL);
    p_total: P_ATC in W; rho0: reference gain at 1 m (linear); noise: σ² in W; path_loss_exp: α; rician: κ
    (linear); channel: "los" | "rician" | "paper_literal"; seed: seeds the Rician draws; station: B in metres;
    objective: what the station optimises, "sum_rate" (the paper, its figures) | "proportional_fair" (ERRATA 11).
    """

    layers: int = 5
    atoms_per_layer: int = 4
    wavelength: float = 0.01
    thickness: float = 0.05
    antennas: int = 3
    p_total: float = 0.01
    rho0: float = 1e-3
    noise: float = 1e-12
    path_loss_exp: float = 2.0
    rician: float = 10.0
    channel: str = "los"
    seed: int = 0
    station: tuple[float, float, float] = (0.0, 0.0, 0.0)
    objective: str = "sum_rate"

    def __post_init__(self) -> None:
        values = {
            "layers": _int("layers", self.layers, 1, 100),
            "atoms_per_layer": _square("atoms_per_layer", self.atoms_per_layer),
            "wavelength": _positive("wavelength", self.wavelength, 10.0),
            "thickness": _positive("thickness", self.thickness, 10.0),
            "antennas": _int("antennas", self.antennas, *SIM_BOUNDS["antennas"]),
            "p_total": _positive("p_total", self.p_total, 1.0e3),  # W: 60 dBm
            "rho0": _positive("rho0", self.rho0, 1.0),
            "noise": _positive("noise", self.noise, 1.0),
            "path_loss_exp": _nonnegative("path_loss_exp", self.path_loss_exp, 10.0),
            "rician": _nonnegative("rician", self.rician, 1.0e10),
            "channel": _channel_model("channel", self.channel),
            "seed": _int("seed", self.seed, 0, 2**63 - 1),
            "station": _station("station", self.station),
            "objective": check_objective(self.objective),
        }
        for key, value in values.items():
            object.__setattr__(self, key, value)

    @property
    def atoms_per_side(self) -> int:
        """Kx = √K."""
        return math.isqrt(self.atoms_per_layer)

    @property
    def layer_spacing(self) -> float:
        """Gap between adjacent layers (and from the antennas to layer 1): thickness / L, in metres."""
        return self.thickness / self.layers

    @classmethod
    def from_scenario(cls, table: Mapping[str, object]) -> SimConfig:
        """Build from a scenario's ``[sim]`` table (dB/dBm units; keys as in the contract; all optional).

        Raises ValueError naming the key for an unknown key, a wrong type or a bad value.
        """
        if not isinstance(table, Mapping):
            raise ValueError(f"[sim] must be a table (mapping), got {type(table).__name__}")
        unknown = sorted(str(k) for k in table if k not in _SIM_KEYS)
        if unknown:
            raise ValueError(f"unknown key(s) {', '.join(repr(k) for k in unknown)}; allowed: {', '.join(_SIM_KEYS)}")
        kw: dict[str, object] = {}
        t = table
        if "layers" in t:
            kw["layers"] = _int("layers", t["layers"], 1, 100)
        if "atoms_per_layer" in t:
            kw["atoms_per_layer"] = _square("atoms_per_layer", t["atoms_per_layer"])
        if "wavelength_m" in t:
            kw["wavelength"] = _positive("wavelength_m", t["wavelength_m"], 10.0)
        if "thickness_m" in t:
            kw["thickness"] = _positive("thickness_m", t["thickness_m"], 10.0)
        if "antennas" in t:
            kw["antennas"] = _int("antennas", t["antennas"], *SIM_BOUNDS["antennas"])
        for key, (attr, offset) in _DB_KEYS.items():
            if key in t:
                kw[attr] = _db_in_bounds(key, t[key], offset)
        if "path_loss_exp" in t:
            kw["path_loss_exp"] = _nonnegative("path_loss_exp", t["path_loss_exp"], 10.0)
        if "channel" in t:
            kw["channel"] = _channel_model("channel", t["channel"])
        if "seed" in t:
            kw["seed"] = _int("seed", t["seed"], 0, 2**63 - 1)
        if "station" in t:
            kw["station"] = _station("station", t["station"])
        if "objective" in t:
            kw["objective"] = check_objective(t["objective"])
        return cls(**kw)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------------------------------------------
# link-level helpers on gain matrices
# ----------------------------------------------------------------------------------------------------------------
def literal_gains2(gains2: np.ndarray) -> np.ndarray:
    """Cross-gain matrix that reproduces the paper's literal SINR: entry [m, m′] = |g_{m′m′}|²."""
    diag = np.diagonal(gains2, axis1=-2, axis2=-1)
    return np.array(np.broadcast_to(diag[..., None, :], gains2.shape))


def sinr_terms(gains2: np.ndarray, p: np.ndarray, noise: float) -> tuple[np.ndarray, np.ndarray]:
    """Signal S_m = |g_mm|² p_m and interference-plus-noise I_m = Σ_{m′≠m} |g_mm′|² p_m′ + σ², each (N, M)."""
    m = gains2.shape[-1]
    diag = np.diagonal(gains2, axis1=-2, axis2=-1)
    signal = diag * p
    off = gains2 * (1.0 - np.eye(m))
    interference = np.matmul(off, p[..., None])[..., 0] + noise
    return signal, interference


def rates_from_gains(gains2: np.ndarray, p: np.ndarray, noise: float, paper_literal: bool = False) -> np.ndarray:
    """Per-eVTOL rates (N, M) in bit/s/Hz from |g|² (N, M, M) (row: receiving eVTOL, column: stream) and p (N, M)."""
    g2 = literal_gains2(gains2) if paper_literal else gains2
    signal, interference = sinr_terms(g2, p, noise)
    return np.log1p(signal / interference) / LN2


def slot_objective(rates: np.ndarray, weights: np.ndarray | None = None, objective: str = "sum_rate") -> np.ndarray:
    """Per-slot objective (N,): Σ_m w_m R_m ("sum_rate") or Σ_m w_m ln(max(R_m, floor)) ("proportional_fair")."""
    w = np.ones_like(rates) if weights is None else weights
    if objective == "proportional_fair":
        return (w * np.log(np.maximum(rates, PF_RATE_FLOOR))).sum(axis=-1)
    return (w * rates).sum(axis=-1)


def rate_sensitivity(rates: np.ndarray, weights: np.ndarray, objective: str) -> np.ndarray:
    """∂(objective)/∂R_m per slot (N, M): w_m for the sum rate, w_m/R_m for proportional fairness."""
    if objective == "proportional_fair":
        return np.where(rates > PF_RATE_FLOOR, weights / np.maximum(rates, PF_RATE_FLOOR), 0.0)
    return weights


def _slots_times(x: np.ndarray, mat: np.ndarray) -> np.ndarray:
    """x (N, M, K) @ mat (K, K), one BLAS call per slot: every call has the same shape (M, K) @ (K, K), so a slot's
    result does not depend on how many slots are batched. (One (N·M, K) product would not do: OpenBLAS computes
    the rows left over from its row blocks with other kernels, whose rounding differs, so a row's last bits would
    depend on N·M; its blocking depends on the CPU.)"""
    return np.matmul(x, mat)


# ----------------------------------------------------------------------------------------------------------------
# Rayleigh-Sommerfeld transfer
# ----------------------------------------------------------------------------------------------------------------
def rayleigh_sommerfeld(dst: np.ndarray, src: np.ndarray, wavelength: float) -> np.ndarray:
    """Transfer matrix [dst, src] between point sets (D, 3) and (S, 3) (ERRATA formula; atom area (λ/2)²)."""
    delta = dst[:, None, :] - src[None, :, :]
    d = np.sqrt((delta**2).sum(axis=-1))
    cos_chi = delta[..., 2] / d
    area = (wavelength / 2.0) ** 2
    return area * cos_chi / d * (1.0 / (TWO_PI * d) - 1j / wavelength) * np.exp(1j * TWO_PI * d / wavelength)


# ----------------------------------------------------------------------------------------------------------------
# the channel
# ----------------------------------------------------------------------------------------------------------------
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
    w_m^1.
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
    def _fading(self, n: int, width: int, stream: int) -> np.ndarray:
        out = np.empty((n, self.M, width), dtype=complex)
        for i in range(n):
            z = np.random.default_rng([self.config.seed, stream, i]).standard_normal((self.M, width, 2))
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
            h = h + amp * math.sqrt(1.0 / (cfg.rician + 1.0)) * self._fading(q.shape[0], points.shape[0], stream)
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
        n = ph.shape[0]
        m, k = self.M, self.K
        out = np.empty((self.L, n, m, k), dtype=complex)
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
