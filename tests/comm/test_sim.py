"""SimChannel: ERRATA geometry and transfer, channels, gains, rates, and the analytic gradient (finite differences)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aam_mujoco.comm import SimChannel, SimConfig, optimize_phases
from tests.helpers.platoon_positions import corridor

LAM = 0.01



def rs(dst, src, lam):
    """Rayleigh-Sommerfeld entry, written out scalar by scalar from the ERRATA."""
    d = math.dist(dst, src)
    cos_chi = (dst[2] - src[2]) / d
    return (lam / 2) ** 2 * cos_chi / d * (1 / (2 * math.pi * d) - 1j / lam) * np.exp(1j * 2 * math.pi * d / lam)


def test_geometry_follows_the_errata():
    cfg = SimConfig(layers=3, atoms_per_layer=9, antennas=4, thickness=0.06, station=(1.0, -2.0, 0.5))
    ch = SimChannel(cfg)
    bx, by, bz = cfg.station
    for m in range(4):                                      # antennas along x, λ/2 apart, centred on B
        assert ch.antenna_positions[m] == pytest.approx([bx + (m - 1.5) * LAM / 2, by, bz], abs=1e-15)
    for layer in range(3):
        for iy in range(3):
            for ix in range(3):
                k = iy * 3 + ix                             # x varies fastest
                want = [bx + (ix - 1) * LAM / 2, by + (iy - 1) * LAM / 2, bz + (layer + 1) * 0.06 / 3]
                assert ch.atom_positions[layer, k] == pytest.approx(want, abs=1e-15)


def test_transfer_matrices_follow_rayleigh_sommerfeld():
    ch = SimChannel(SimConfig(layers=3, atoms_per_layer=4, antennas=3))
    atoms, ant = ch.atom_positions, ch.antenna_positions
    assert ch.inter_layer.shape == (2, 4, 4) and ch.w1.shape == (4, 3)
    for layer in range(2):
        for dst in range(4):
            for src in range(4):
                want = rs(atoms[layer + 1, dst], atoms[layer, src], LAM)
                assert ch.inter_layer[layer, dst, src] == pytest.approx(want, rel=1e-13)
    for k in range(4):
        for m in range(3):
            assert ch.w1[k, m] == pytest.approx(rs(atoms[0, k], ant[m], LAM), rel=1e-13)


def test_los_and_literal_channels_follow_the_formula():
    q = corridor(3)
    for model in ("los", "paper_literal"):
        cfg = SimConfig(channel=model)
        ch = SimChannel(cfg)
        h = ch.downlink(q)
        for n in range(3):
            for m in range(3):
                d = math.dist(q[n, m], cfg.station)
                amp = math.sqrt(cfg.rho0 / d**2) * math.sqrt(10 / 11)
                for k in range(4):
                    r = math.dist(q[n, m], ch.atom_positions[-1, k])
                    want = amp * (np.exp(-1j * 2 * math.pi * r / LAM) if model == "los" else 1.0)   # ERRATA 4
                    assert h[n, m, k] == pytest.approx(want, rel=1e-9)


def test_rician_draw_is_seeded_per_slot_and_prefix_stable():
    q = corridor(6)
    ch = SimChannel(SimConfig(channel="rician", seed=3))
    h = ch.downlink(q)
    np.testing.assert_array_equal(h, SimChannel(SimConfig(channel="rician", seed=3)).downlink(q))
    np.testing.assert_array_equal(h[:2], ch.downlink(q[:2]))            # slot n's draw does not depend on N
    assert not np.allclose(h, SimChannel(SimConfig(channel="rician", seed=4)).downlink(q))
    los = SimChannel(SimConfig(channel="los")).downlink(q)
    amp = np.sqrt(1e-3 / (np.linalg.norm(q, axis=-1) ** 2))[..., None]
    scatter = (h - los) / (amp * math.sqrt(1 / 11))                    # ñ, should be CN(0, 1)-like
    assert np.all(np.abs(scatter) > 0)
    big = SimChannel(SimConfig(channel="rician", atoms_per_layer=400, seed=1))
    qq = corridor(20)
    nt = (big.downlink(qq) - SimChannel(SimConfig(channel="los", atoms_per_layer=400)).downlink(qq))
    nt = nt / (np.sqrt(1e-3 / np.linalg.norm(qq, axis=-1) ** 2)[..., None] * math.sqrt(1 / 11))
    assert np.mean(np.abs(nt) ** 2) == pytest.approx(1.0, abs=0.03)
    assert abs(np.mean(nt)) < 0.02


def test_gains_equal_the_explicit_cascade():
    rng = np.random.default_rng(0)
    ch = SimChannel(SimConfig(layers=4, atoms_per_layer=9, channel="rician"))
    q = corridor(3)
    theta = rng.uniform(0, 2 * np.pi, (3, 4, 9))
    h = ch.downlink(q)
    g = ch.gains(theta, q)
    for n in range(3):
        big_g = np.diag(np.exp(1j * theta[n, 0]))
        for layer in range(1, 4):
            big_g = np.diag(np.exp(1j * theta[n, layer])) @ ch.inter_layer[layer - 1] @ big_g
        np.testing.assert_allclose(ch.beamformer(theta)[n], big_g, rtol=1e-12, atol=0)
        want = h[n].conj() @ big_g @ ch.w1                                    # [m, m'] = h_m^H G w_m'
        np.testing.assert_allclose(g[n], want, rtol=1e-11)


def test_one_layer_one_atom_closed_form():
    cfg = SimConfig(layers=1, atoms_per_layer=1, antennas=1, thickness=0.02)
    ch = SimChannel(cfg)
    q = np.array([[[30.0, 40.0, 120.0]]])
    theta = np.array([[[1.234]]])
    t = 0.02                                                  # antenna-to-atom distance, cos χ = 1
    w = (LAM / 2) ** 2 / t * (1 / (2 * math.pi * t) - 1j / LAM) * np.exp(1j * 2 * math.pi * t / LAM)
    d = math.sqrt(30**2 + 40**2 + 120**2)
    r = math.sqrt(30**2 + 40**2 + (120 - t) ** 2)
    h = math.sqrt(1e-3 / d**2) * math.sqrt(10 / 11) * np.exp(-1j * 2 * math.pi * r / LAM)   # h^H carries e^{+j2πr/λ}
    g = np.conj(h) * np.exp(1j * 1.234) * w
    assert ch.gains(theta, q)[0, 0, 0] == pytest.approx(g, rel=1e-12)
    rate = math.log2(1 + abs(g) ** 2 * 0.01 / 1e-12)
    assert ch.rates(theta, np.array([[0.01]]), q)[0, 0] == pytest.approx(rate, rel=1e-12)
    assert np.abs(ch.sum_rate_gradient(theta, np.array([[0.01]]), q)).max() < 1e-12   # one atom, one user: no steering


def test_rates_use_the_corrected_and_the_literal_sinr():
    rng = np.random.default_rng(1)
    ch = SimChannel()
    q = corridor(4)
    theta = rng.uniform(0, 2 * np.pi, (4, 5, 4))
    p = rng.uniform(0.001, 0.004, (4, 3))
    g2 = np.abs(ch.gains(theta, q)) ** 2
    r = ch.rates(theta, p, q)
    lit = ch.rates(theta, p, q, paper_literal=True)
    for n in range(4):
        for m in range(3):
            interf = sum(g2[n, m, j] * p[n, j] for j in range(3) if j != m)
            assert r[n, m] == pytest.approx(math.log2(1 + g2[n, m, m] * p[n, m] / (interf + 1e-12)), rel=1e-12)
            interf_lit = sum(g2[n, j, j] * p[n, j] for j in range(3) if j != m)
            assert lit[n, m] == pytest.approx(math.log2(1 + g2[n, m, m] * p[n, m] / (interf_lit + 1e-12)),
                                              rel=1e-12)
    assert ch.sum_rate(theta, p, q) == pytest.approx(r.sum(), rel=1e-14)
    w = np.array([1.0, 2.0, 0.5])
    assert ch.sum_rate(theta, p, q, weights=w) == pytest.approx((r * w).sum(), rel=1e-14)
    np.testing.assert_allclose(ch.objective(theta, p, q, objective="proportional_fair"), np.log(r).sum(1))


def _fd_gradient(ch, theta, p, q, step=1e-5, **kw):
    fd = np.zeros_like(theta)
    for layer in range(theta.shape[1]):
        for k in range(theta.shape[2]):
            e = np.zeros_like(theta)
            e[:, layer, k] = step
            fd[:, layer, k] = (ch.objective(theta + e, p, q, **kw) - ch.objective(theta - e, p, q, **kw)) / (2 * step)
    return fd


@pytest.mark.parametrize("layers", [1, 3, 5])
@pytest.mark.parametrize("atoms", [4, 9])
@pytest.mark.parametrize("antennas", [1, 3])
def test_gradient_matches_central_differences(layers, atoms, antennas):
    ch = SimChannel(SimConfig(layers=layers, atoms_per_layer=atoms, antennas=antennas))
    rng = np.random.default_rng(layers * 100 + atoms * 10 + antennas)
    q = corridor(3, antennas, -300.0, 300.0)
    theta = rng.uniform(0, 2 * np.pi, (3, layers, atoms))
    p = rng.dirichlet(np.ones(antennas), 3) * 0.01
    after = optimize_phases(ch, theta, p, q, max_iter=3).theta                 # and after a few ascent steps
    for th in (theta, after):
        g = ch.sum_rate_gradient(th, p, q)
        fd = _fd_gradient(ch, th, p, q)
        assert np.abs(g - fd).max() / np.abs(fd).max() < 1e-6


@pytest.mark.parametrize("mode", ["weighted", "proportional_fair", "rician"])
def test_gradient_of_the_other_objectives_matches_central_differences(mode):
    cfg = SimConfig(layers=3, atoms_per_layer=9, channel="rician" if mode == "rician" else "los")
    ch = SimChannel(cfg)
    rng = np.random.default_rng(5)
    q = corridor(3, 3, -300.0, 300.0)
    theta = rng.uniform(0, 2 * np.pi, (3, 3, 9))
    p = np.full((3, 3), 0.01 / 3)
    kw = {"weights": np.array([0.5, 2.0, 1.0])} if mode == "weighted" else {}
    if mode == "proportional_fair":
        kw = {"objective": "proportional_fair"}
    g = ch.sum_rate_gradient(theta, p, q, **kw)
    fd = _fd_gradient(ch, theta, p, q, **kw)
    assert np.abs(g - fd).max() / np.abs(fd).max() < 1e-6


def test_paper_literal_gradient_is_that_of_log_total_power():
    ch = SimChannel(SimConfig(layers=3, atoms_per_layer=4))
    rng = np.random.default_rng(2)
    q = corridor(2, 3, -200.0, 200.0)
    theta = rng.uniform(0, 2 * np.pi, (2, 3, 4))
    p = np.array([[0.002, 0.003, 0.005], [0.004, 0.004, 0.002]])

    def f(th):
        g2 = np.abs(ch.gains(th, q)) ** 2
        return np.log((np.diagonal(g2, axis1=1, axis2=2) * p).sum(1) + 1e-12)

    g = ch.sum_rate_gradient(theta, p, q, paper_literal=True)
    fd = np.zeros_like(theta)
    for layer in range(3):
        for k in range(4):
            e = np.zeros_like(theta)
            e[:, layer, k] = 1e-5
            fd[:, layer, k] = (f(theta + e) - f(theta - e)) / 2e-5
    assert np.abs(g - fd).max() / np.abs(fd).max() < 1e-6
    assert not np.allclose(g, ch.sum_rate_gradient(theta, p, q))      # and it is not the sum-rate gradient


@pytest.mark.parametrize(("layers", "atoms", "antennas"), [(5, 9, 3), (3, 4, 1), (5, 100, 3), (2, 25, 6)])
def test_batched_evaluation_equals_per_slot_exactly(layers, atoms, antennas):
    """Bit for bit on any CPU: every product is one BLAS call per slot. (With one (N·M, K) product per layer the
    gains of a slot alone and in a batch of 5 differed by up to 7.5e-16 relative on an AMD EPYC.)"""
    ch = SimChannel(SimConfig(layers=layers, atoms_per_layer=atoms, antennas=antennas))
    rng = np.random.default_rng(4)
    q = corridor(5, antennas)
    theta = rng.uniform(0, 2 * np.pi, (5, layers, atoms))
    p = rng.dirichlet(np.ones(antennas), 5) * 0.01
    g = ch.gains(theta, q)
    grad = ch.sum_rate_gradient(theta, p, q)
    for n in range(5):
        for rows in (slice(n, n + 1), slice(n, 5)):                    # alone, and first of a shorter batch
            np.testing.assert_array_equal(g[n], ch.gains(theta[rows], q[rows])[0])
            np.testing.assert_array_equal(grad[n], ch.sum_rate_gradient(theta[rows], p[rows], q[rows])[0])


def test_bad_inputs_raise_naming_the_parameter():
    ch = SimChannel()
    q = corridor(2)
    theta = np.zeros((2, 5, 4))
    p = np.full((2, 3), 0.001)
    with pytest.raises(ValueError, match="positions"):
        ch.gains(theta, q[:, :2])                      # wrong M
    with pytest.raises(ValueError, match="positions"):
        ch.gains(theta, q[0])                          # missing slot axis
    with pytest.raises(ValueError, match="positions"):
        ch.gains(theta, np.full((2, 3, 3), np.nan))
    at_station = q.copy()
    at_station[1, 2] = 0.0
    with pytest.raises(ValueError, match="positions: eVTOL 2 at slot 1 is exactly at the station"):
        ch.rates(theta, p, at_station)
    with pytest.raises(ValueError, match="theta"):
        ch.gains(np.zeros((2, 4, 4)), q)
    with pytest.raises(ValueError, match="theta"):
        ch.gains(np.zeros((3, 5, 4)), q)
    with pytest.raises(ValueError, match="p"):
        ch.rates(theta, -p, q)
    with pytest.raises(ValueError, match="p"):
        ch.rates(theta, p[:, :2], q)
    with pytest.raises(ValueError, match="weights"):
        ch.sum_rate(theta, p, q, weights=np.array([1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="objective"):
        ch.objective(theta, p, q, objective="max_min")
