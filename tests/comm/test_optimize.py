"""optimize_joint and the baselines: monotone BCD, joint >= baselines, batching, restarts, MIMO, SIM configurations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aam_mujoco.comm import (
    SimChannel,
    SimConfig,
    compare_sim_schemes,
    format_table,
    mimo_baseline,
    optimize_joint,
    phase_only,
    power_only,
)
from tests.helpers.platoon_positions import corridor


def check_solution(ch: SimChannel, res, q, objective="sum_rate"):
    assert np.all(res.p >= 0) and np.all(res.p.sum(axis=1) <= ch.config.p_total)
    assert np.all(res.theta >= 0) and np.all(res.theta < 2 * np.pi)
    np.testing.assert_allclose(res.rates, ch.rates(res.theta, res.p, q), rtol=1e-12)
    np.testing.assert_allclose(res.objective, ch.objective(res.theta, res.p, q, objective=objective), rtol=1e-12)
    assert np.all(np.diff(res.history, axis=0) >= 0)
    np.testing.assert_array_equal(res.history[-1], res.objective)


@pytest.mark.parametrize("objective", ["sum_rate", "proportional_fair"])
def test_joint_is_at_least_both_baselines_on_every_slot(objective):
    ch = SimChannel()
    q = corridor(12)
    cmp = compare_sim_schemes(ch, q, objective=objective, restarts=1)
    joint = cmp.results["joint"]
    check_solution(ch, joint, q, objective)
    for name in ("power_only", "phase_only"):
        assert np.all(joint.objective >= cmp.results[name].objective), name
    assert np.all(np.isfinite(cmp.results["mimo"].rates))
    table = format_table(cmp, per_slot=True)
    for name in ("joint", "phase_only", "power_only", "mimo", "eVTOL2"):
        assert name in table
    assert set(cmp.to_dict()) == {"joint", "phase_only", "power_only", "mimo"}


def test_joint_started_at_a_baseline_improves_it():
    ch = SimChannel(SimConfig(layers=3, atoms_per_layer=9))
    q = corridor(6)
    for base in (power_only(ch, q), phase_only(ch, q, theta0=np.random.default_rng(0).uniform(0, 6, (6, 3, 9)))):
        res = optimize_joint(ch, q, theta0=base.theta, p0=base.p)
        check_solution(ch, res, q)
        np.testing.assert_array_equal(res.history[0], base.objective)
        assert np.all(res.objective >= base.objective)


def test_default_joint_beats_power_only_and_baselines_are_what_they_say():
    ch = SimChannel()
    q = corridor(8)
    joint, pw, ph = optimize_joint(ch, q), power_only(ch, q), phase_only(ch, q)
    check_solution(ch, joint, q)
    assert np.all(joint.objective >= pw.objective)                  # joint from θ = 0 starts with power-only's step
    assert np.all(pw.theta == 0.0)
    np.testing.assert_array_equal(ph.p, np.full((8, 3), 0.01 / 3))
    assert joint.psi.shape == (8, 5, 4) and np.allclose(np.abs(joint.psi), 1.0)
    assert joint.sum_rate == pytest.approx(joint.rates.sum())


def test_batched_joint_equals_per_slot_exactly():
    ch = SimChannel(SimConfig(layers=3, atoms_per_layer=9))
    q = corridor(5)
    theta0 = np.random.default_rng(1).uniform(0, 2 * np.pi, (2, 5, 3, 9))
    for kw in ({}, {"theta0": theta0}, {"objective": "proportional_fair"}):
        res = optimize_joint(ch, q, **kw)
        for n in range(5):
            one_kw = dict(kw)
            if "theta0" in kw:
                one_kw["theta0"] = theta0[:, n:n + 1]
            one = optimize_joint(ch, q[n:n + 1], **one_kw)
            np.testing.assert_array_equal(one.theta[0], res.theta[n])
            np.testing.assert_array_equal(one.p[0], res.p[n])
            np.testing.assert_array_equal(one.rates[0], res.rates[n])


def test_the_equal_split_fits_the_budget():
    """M · (P/M) rounds above P for M = 10, P = 0.01 W: every scheme's start and the phase-only powers fit it."""
    ch = SimChannel(SimConfig(layers=2, atoms_per_layer=4, antennas=10))
    q = corridor(2, 10)
    assert np.full(10, 0.01 / 10).sum() > 0.01
    for res in (phase_only(ch, q, max_iter=2), optimize_joint(ch, q, max_iter=0), power_only(ch, q, max_iter=0),
                mimo_baseline(ch, q, max_iter=0)):
        assert np.all(res.p.sum(axis=1) <= 0.01), res.scheme
        np.testing.assert_allclose(res.p, 0.001, rtol=1e-15)


def test_restarts_are_seeded_and_only_help():
    ch = SimChannel(SimConfig(layers=3, atoms_per_layer=4))
    q = corridor(6)
    plain = optimize_joint(ch, q)
    a = optimize_joint(ch, q, restarts=3, seed=5)
    b = optimize_joint(ch, q, restarts=3, seed=5)
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.p, b.p)
    assert np.all(a.objective >= plain.objective)


def test_warm_start_tracking_only_helps_and_twin_restart_keeps_the_solution():
    ch = SimChannel()
    q = corridor(10, x0=-300, x1=300)
    cold = optimize_joint(ch, q)
    warm = optimize_joint(ch, q, warm_start=True)
    assert np.all(warm.objective >= cold.objective)
    check_solution(ch, warm, q)
    again = optimize_joint(ch, q, theta0=cold.theta, p0=cold.p)      # the twin's warm start from its last solution
    assert np.all(again.objective >= cold.objective)
    assert again.iterations.max() <= 2


def test_rician_channel_is_reproducible():
    ch = SimChannel(SimConfig(channel="rician", seed=11))
    q = corridor(4)
    a, b = optimize_joint(ch, q), optimize_joint(SimChannel(SimConfig(channel="rician", seed=11)), q)
    np.testing.assert_array_equal(a.rates, b.rates)
    check_solution(ch, a, q)


def test_mimo_baseline_is_the_papers_formula_in_line_of_sight():
    cfg = SimConfig()
    ch = SimChannel(cfg)
    q = corridor(5)
    res = mimo_baseline(ch, q)
    assert res.theta is None and res.psi is None
    d = np.linalg.norm(q, axis=-1)
    h2 = cfg.rho0 / d**2 * cfg.rician / (cfg.rician + 1)                 # |h_m|², the same from every antenna
    p = res.p
    for n in range(5):
        for m in range(3):
            interf = h2[n, m] * (p[n].sum() - p[n, m])
            assert res.rates[n, m] == pytest.approx(math.log2(1 + h2[n, m] * p[n, m] / (interf + cfg.noise)),
                                                    rel=1e-12)
    assert np.all(p.sum(axis=1) <= cfg.p_total)
    eq = np.full((5, 3), cfg.p_total / 3)
    eq_rates = np.log2(1 + h2 * eq / (h2 * (eq.sum(1, keepdims=True) - eq) + cfg.noise))
    assert np.all(res.slot_sum_rates >= eq_rates.sum(axis=1))
    rician = mimo_baseline(SimChannel(SimConfig(channel="rician")), q)
    assert not np.allclose(rician.rates, res.rates)


def _best_rate(q, **cfg) -> float:
    ch = SimChannel(SimConfig(**cfg))
    return optimize_joint(ch, q, restarts=2, seed=0).sum_rate


def test_sim_configurations_follow_the_papers_trends():
    """More meta-atoms per layer at fixed L raise the rate; a thinner layer spacing at fixed K raises it."""
    q = corridor(6)
    k4, k9, k16 = (_best_rate(q, atoms_per_layer=k) for k in (4, 9, 16))
    assert k4 < k9 < k16
    thick, thin = (_best_rate(q, layers=3, thickness=t) for t in (0.05, 0.03))
    assert thick < thin
    wide, narrow = (_best_rate(q, thickness=t) for t in (0.05, 0.025))
    assert wide < narrow


def test_bad_inputs_raise_naming_the_parameter():
    ch = SimChannel()
    q = corridor(2)
    with pytest.raises(ValueError, match="positions"):
        optimize_joint(ch, q[:, :1])
    at_station = q.copy()
    at_station[0, 0] = ch.station
    with pytest.raises(ValueError, match="station"):
        optimize_joint(ch, at_station)
    with pytest.raises(ValueError, match="theta"):
        optimize_joint(ch, q, theta0=np.zeros((2, 5, 9)))
    with pytest.raises(ValueError, match="p0"):
        optimize_joint(ch, q, p0=np.full((2, 3), 1.0))
    with pytest.raises(ValueError, match="restarts"):
        optimize_joint(ch, q, restarts=-1)
    with pytest.raises(ValueError, match="objective"):
        optimize_joint(ch, q, objective="fair")
    with pytest.raises(ValueError, match="weights"):
        power_only(ch, q, weights=np.array([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="seed"):
        compare_sim_schemes(ch, q, seed=-3)


@pytest.mark.parametrize(("layers", "atoms"), [(5, 16), (5, 100)])
@pytest.mark.parametrize("method", ["armijo", "lbfgs"])
def test_large_surfaces_stop_on_the_tolerance(layers, atoms, method):
    """K >= 16 used to stop at the 30-round cap; both phase methods now converge (the cap is only a safety net)."""
    ch = SimChannel(SimConfig(layers=layers, atoms_per_layer=atoms))
    q = corridor(2, x0=-600.0, x1=300.0)
    res = optimize_joint(ch, q, phase_method=method)
    check_solution(ch, res, q)
    assert np.all(res.converged) and res.iterations.max() < 1000
    capped = optimize_joint(ch, q, phase_method=method, max_iter=min(3, int(res.iterations.max()) - 1))
    assert np.all(res.objective >= capped.objective)


def test_lbfgs_joint_batches_exactly_and_keeps_the_objective():
    ch = SimChannel(SimConfig(layers=3, atoms_per_layer=9))
    q = corridor(4)
    for obj in ("sum_rate", "proportional_fair"):
        res = optimize_joint(ch, q, objective=obj, phase_method="lbfgs")
        check_solution(ch, res, q, obj)
        for n in range(4):
            one = optimize_joint(ch, q[n:n + 1], objective=obj, phase_method="lbfgs")
            np.testing.assert_array_equal(one.theta[0], res.theta[n])
            np.testing.assert_array_equal(one.p[0], res.p[n])
    with pytest.raises(ValueError, match="phase_method"):
        optimize_joint(ch, q, phase_method="bfgs")
    cmp = compare_sim_schemes(ch, q, phase_method="lbfgs", restarts=0)
    assert np.all(cmp.results["joint"].objective >= cmp.results["phase_only"].objective)
