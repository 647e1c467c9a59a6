"""SimChannel against physics, with the truth computed from distances alone (no SimChannel in the truth).

ERRATA 4 (corrected sign): every hop antenna → layer 1 → … → layer L → eVTOL advances the phase by +2π d/λ, as one
wave does; the row h_m^H that multiplies G carries e^{+j2π r/λ}. The truth below builds the geometry from the
errata's conventions, writes each hop's factor from its distance and sums over every path.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from aam_mujoco.comm import SimChannel, SimConfig

LAM = 0.01
RHO0, KAPPA, NOISE = 1e-3, 10.0, 1e-12


def atoms_of_layer(layer: int, kx: int, thickness: float, layers: int) -> list[tuple[float, float, float]]:
    """Atom centres of layer l = 1..L (station at the origin): pitch λ/2, centred on z, k = iy*Kx + ix."""
    z = thickness / layers * layer
    return [((ix - (kx - 1) / 2) * (LAM / 2), (iy - (kx - 1) / 2) * (LAM / 2), z)
            for iy in range(kx) for ix in range(kx)]


def antennas(m: int) -> list[tuple[float, float, float]]:
    return [((a - (m - 1) / 2) * (LAM / 2), 0.0, 0.0) for a in range(m)]


def rs_hop(dst, src) -> complex:
    """One Rayleigh-Sommerfeld hop (antenna → layer 1, or layer l−1 → layer l) from its distance."""
    d = math.dist(dst, src)
    return (LAM / 2) ** 2 * (dst[2] - src[2]) / d / d * (1 / (2 * math.pi * d) - 1j / LAM) \
        * complex(math.cos(2 * math.pi * d / LAM), math.sin(2 * math.pi * d / LAM))


def last_hop(q, atom, sign: float = 1.0) -> complex:
    """The entry of h_m^H (the row that multiplies G) for atom → eVTOL: √(ρ0/d²) √(κ/(κ+1)) e^{+j2π r/λ}.
    ``sign=-1`` is the old (wrong) reading of ERRATA 4, h ∝ e^{+j2π r/λ}, whose h^H runs backwards."""
    amp = math.sqrt(RHO0 / math.dist(q, (0.0, 0.0, 0.0)) ** 2) * math.sqrt(KAPPA / (KAPPA + 1))
    r = math.dist(q, atom)
    return amp * complex(math.cos(2 * math.pi * r / LAM), sign * math.sin(2 * math.pi * r / LAM))


def path_terms(theta: np.ndarray, q, m_ant: int, kx: int, layers: int, thickness: float) -> np.ndarray:
    """Every path's term, shape (M_ant, K, ..., K) (one K axis per layer): antenna a → atom k1 → … → atom kL → q."""
    layer_atoms = [atoms_of_layer(l + 1, kx, thickness, layers) for l in range(layers)]
    k = kx * kx
    out = np.zeros((m_ant,) + (k,) * layers, dtype=complex)
    for a, ant in enumerate(antennas(m_ant)):
        for path in itertools.product(range(k), repeat=layers):
            term = rs_hop(layer_atoms[0][path[0]], ant) * np.exp(1j * theta[0, path[0]])
            for l in range(1, layers):
                hop = rs_hop(layer_atoms[l][path[l]], layer_atoms[l - 1][path[l - 1]])
                term *= hop * np.exp(1j * theta[l, path[l]])
            out[(a,) + path] = term * last_hop(q, layer_atoms[-1][path[-1]])
    return out


# ---------------------------------------------------------------------------------------------------- focusing
def focusing_setup():
    """One layer of K = 64 atoms, one antenna; q 40° off the axis (≈ 3 half-power beamwidths of the 8×8 array:
    0.886 λ / (4 λ) ≈ 12.7°) at 300 m, and a grid of candidates on the 300 m sphere covering q and its mirror."""
    kx, thickness, dist = 8, 0.05, 300.0
    atoms = np.array(atoms_of_layer(1, kx, thickness, 1))
    ant = np.zeros(3)

    def direction(polar_deg, azimuth_deg):
        a, b = np.radians(polar_deg), np.radians(azimuth_deg)
        return np.stack([np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a) * np.ones_like(b)], axis=-1)

    q = dist * direction(40.0, 30.0)
    polar, azimuth = np.meshgrid(np.arange(0.0, 62.0, 2.0), np.arange(0.0, 360.0, 2.0), indexing="ij")
    cand = dist * direction(polar.ravel(), azimuth.ravel())
    d1 = np.linalg.norm(atoms - ant, axis=1)
    r_q = np.linalg.norm(atoms - q, axis=1)
    theta = -2 * np.pi * (d1 + r_q) / LAM                         # every path to q: the same length-phase
    return atoms, ant, q, cand, theta, d1


def truth_gains_one_layer(atoms, ant, cand, theta, d1, sign: float) -> np.ndarray:
    """g(q') = Σ_k [h^H]_k e^{jθ_k} w_k from distances alone, for candidates (P, 3)."""
    w = (LAM / 2) ** 2 * (atoms[:, 2] - ant[2]) / d1 / d1 * (1 / (2 * np.pi * d1) - 1j / LAM) \
        * np.exp(1j * 2 * np.pi * d1 / LAM)
    r = np.linalg.norm(cand[:, None, :] - atoms[None, :, :], axis=-1)                   # (P, K)
    amp = np.sqrt(RHO0 / np.linalg.norm(cand, axis=1) ** 2) * math.sqrt(KAPPA / (KAPPA + 1))
    hh = amp[:, None] * np.exp(sign * 1j * 2 * np.pi * r / LAM)
    return (hh * np.exp(1j * theta) * w).sum(axis=1)


def _angle_deg(u, v) -> float:
    return math.degrees(math.acos(np.clip(np.dot(u, v) / np.linalg.norm(u) / np.linalg.norm(v), -1.0, 1.0)))


def test_phase_conjugate_focusing_peaks_at_the_chosen_point():
    atoms, ant, q, cand, theta, d1 = focusing_setup()
    ch = SimChannel(SimConfig(layers=1, atoms_per_layer=64, antennas=1, thickness=0.05))
    np.testing.assert_allclose(ch.atom_positions[0], atoms, rtol=0, atol=1e-15)
    g = ch.gains(np.broadcast_to(theta, (cand.shape[0], 1, 64)), cand[:, None, :])[:, 0, 0]
    truth = truth_gains_one_layer(atoms, ant, cand, theta, d1, +1.0)
    np.testing.assert_allclose(g, truth, rtol=1e-9)
    peak = cand[np.argmax(np.abs(g))]
    assert _angle_deg(peak, q) < 1e-6                              # |g| peaks at q itself
    coherent = np.abs(truth_gains_one_layer(atoms, ant, q[None], np.zeros(64), d1, +1.0)[0])
    at_q = np.abs(ch.gains(theta[None, None], q[None, None])[0, 0, 0])
    w_abs = np.abs((LAM / 2) ** 2 * 0.05 / d1**2 * (1 / (2 * np.pi * d1) - 1j / LAM))
    amp = math.sqrt(RHO0 / 300.0**2) * math.sqrt(KAPPA / (KAPPA + 1))
    assert at_q == pytest.approx(amp * w_abs.sum(), rel=1e-4)      # all 64 paths add in phase
    assert at_q > 5 * coherent


def test_with_the_old_sign_the_focus_lands_elsewhere():
    atoms, ant, q, cand, theta, d1 = focusing_setup()
    old = np.abs(truth_gains_one_layer(atoms, ant, cand, theta, d1, -1.0))
    new = np.abs(truth_gains_one_layer(atoms, ant, cand, theta, d1, +1.0))
    peak_old = cand[np.argmax(old)]
    mirror = q * np.array([-1.0, -1.0, 1.0])
    assert _angle_deg(peak_old, q) > 2 * 12.7                      # more than two beamwidths away from q
    assert _angle_deg(peak_old, mirror) < 5.0                      # it focuses on the mirror direction
    i_q = np.argmin(np.linalg.norm(cand - q, axis=1))
    assert old[i_q] < 0.05 * new[i_q]
    ch = SimChannel(SimConfig(layers=1, atoms_per_layer=64, antennas=1, thickness=0.05))
    g = np.abs(ch.gains(np.broadcast_to(theta, (cand.shape[0], 1, 64)), cand[:, None, :])[:, 0, 0])
    assert not np.allclose(g, old, rtol=1e-3)


# ---------------------------------------------------------------------------------------------------- path sum
# eVTOLs a few metres away: the phase 2π r/λ itself then rounds to < 1e-12 rad, so 1e-12 is meaningful.
NEAR = np.array([[[1.5, 2.0, 4.0], [-2.5, 1.0, 3.0], [0.5, -1.2, 5.5]]])
FAR = np.array([[[-600.0, 100.0, 100.0], [-560.0, 100.0, 100.0], [-520.0, 100.0, 100.0]]])


@pytest.mark.parametrize(("q", "rtol"), [(NEAR, 1e-12), (FAR, 1e-9)])
def test_brute_force_path_sum_equals_gains(q, rtol):
    layers, kx, thickness = 2, 2, 0.05
    ch = SimChannel(SimConfig(layers=layers, atoms_per_layer=4, antennas=3, thickness=thickness))
    theta = np.random.default_rng(7).uniform(0, 2 * np.pi, (1, layers, 4))
    g = ch.gains(theta, q)[0]
    h = ch.downlink(q)[0]
    for m in range(3):
        terms = path_terms(theta[0], q[0, m], 3, kx, layers, thickness)
        for a in range(3):
            want = terms[a].sum()
            assert abs(g[m, a] - want) <= rtol * abs(want), (m, a)
        for k, atom in enumerate(atoms_of_layer(layers, kx, thickness, layers)):
            assert abs(np.conj(h[m, k]) - last_hop(q[0, m], atom)) <= rtol * abs(h[m, k])
    p = np.array([[0.002, 0.005, 0.003]])
    r = ch.rates(theta, p, q)[0]
    g2 = np.array([[abs(path_terms(theta[0], q[0, m], 3, kx, layers, thickness)[a].sum()) ** 2 for a in range(3)]
                   for m in range(3)])
    for m in range(3):
        interference = sum(g2[m, a] * p[0, a] for a in range(3) if a != m)
        assert r[m] == pytest.approx(math.log2(1 + g2[m, m] * p[0, m] / (interference + NOISE)), rel=rtol)


@pytest.mark.parametrize("q", [NEAR, FAR])
def test_gradient_equals_the_derivative_of_the_path_sum(q):
    """∂g/∂θ_k^l = j Σ (paths through atom k of layer l); the rate gradient by the chain rule from it."""
    layers, kx, thickness = 2, 2, 0.05
    ch = SimChannel(SimConfig(layers=layers, atoms_per_layer=4, antennas=3, thickness=thickness))
    theta = np.random.default_rng(3).uniform(0, 2 * np.pi, (1, layers, 4))
    p = np.array([[0.004, 0.001, 0.005]])
    terms = [path_terms(theta[0], q[0, m], 3, kx, layers, thickness) for m in range(3)]   # (A, K1, K2) each
    g = np.array([[t[a].sum() for a in range(3)] for t in terms])                         # [m, a]
    dg = np.zeros((3, 3, layers, 4), dtype=complex)
    for m in range(3):
        dg[m, :, 0, :] = 1j * terms[m].sum(axis=2)
        dg[m, :, 1, :] = 1j * terms[m].sum(axis=1)
    dg2 = 2 * (np.conj(g)[..., None, None] * dg).real                                     # ∂|g_ma|²/∂θ
    grad = np.zeros((layers, 4))
    for m in range(3):
        total = sum(abs(g[m, a]) ** 2 * p[0, a] for a in range(3)) + NOISE
        interference = total - abs(g[m, m]) ** 2 * p[0, m]
        d_total = sum(dg2[m, a] * p[0, a] for a in range(3))
        grad += (d_total / total - (d_total - dg2[m, m] * p[0, m]) / interference) / math.log(2)
    got = ch.sum_rate_gradient(theta, p, q)[0]
    assert np.abs(got - grad).max() <= 1e-9 * np.abs(grad).max()
