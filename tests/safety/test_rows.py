"""The safety filter's compact rows for fleets (aam_mujoco.safety.rows) against the dense rows of
SafetyFilter.rows: a culled neighbour row holds on the whole ball ‖a‖ ≤ a_max (checked on the dense row itself),
every row that can bind is kept unchanged, and the filtered accelerations and counts are the dense ones; the
vectorised ground and wall rows equal the Python-float loop."""

from __future__ import annotations

import numpy as np
import pytest

from aam_mujoco.guidance.corridor import Corridor
from aam_mujoco.safety import filter as safety
from aam_mujoco.safety.filter import SafetyConfig, SafetyFilter

A_MAX = 3.5
ARC = Corridor([[-800.0, -200.0, 100.0], [-300.0, -200.0, 100.0], [300.0, 200.0, 100.0]], 250.0, 400.0)
SHARP = Corridor([[-800.0, 0.0, 100.0], [0.0, 0.0, 100.0], [600.0, 400.0, 100.0]], 250.0, 0.0)


def make(count: int, radii: np.ndarray, corridor: Corridor) -> SafetyFilter:
    """A filter without the escape check (these tests compare row sets, and the check comes after the rows)."""
    return SafetyFilter(count, radii, a_max=A_MAX, config=SafetyConfig(escape_horizon_s=0.0), separation_m=20.0,
                        body_radius_m=4.7, floor_z=0.0, corridor_radius=corridor.radius)


def fleet(rng: np.random.Generator, M: int, corridor: Corridor, spread: float) -> tuple[np.ndarray, ...]:
    """A random fleet along the corridor: positions (some pairs close), velocities (cruise plus noise), commands
    (some beyond a_max), obstacles (some absent, some moving)."""
    s = rng.uniform(50.0, corridor.length - 50.0, M)
    q = corridor.point_at(s) + rng.normal(0.0, spread, (M, 3))
    q[:, 2] = np.abs(q[:, 2] - 100.0) + rng.uniform(2.0, 40.0, M)      # some near the ground
    close = rng.choice(M, M // 3, replace=False)
    q[close] = q[rng.choice(M, close.size)] + rng.normal(0.0, 20.0, (close.size, 3))
    v = rng.normal(0.0, 1.0, (M, 3)) * rng.uniform(0.5, 15.0, (M, 1)) + [20.0, 0.0, 0.0]
    accel = rng.normal(0.0, 1.0, (M, 3)) * rng.uniform(0.5, 4.5, (M, 1))
    O = int(rng.integers(0, 4))
    centres = corridor.point_at(rng.uniform(0.0, corridor.length, O)) + rng.normal(0.0, 60.0, (O, 3))
    velocities = rng.normal(0.0, 8.0, (O, 3)) if rng.random() < 0.5 else None
    active = rng.random(O) < 0.8 if rng.random() < 0.5 else None
    radii = rng.uniform(20.0, 60.0, O)
    return q, v, accel, centres, velocities, active, radii


@pytest.mark.parametrize("seed", range(12))
def test_compact_rows_filter_exactly_like_the_dense_rows(seed: int) -> None:
    rng = np.random.default_rng(seed)
    corridor = (ARC, SHARP)[seed % 2]
    M = int(rng.integers(2, 60))
    q, v, accel, centres, velocities, active, radii = fleet(rng, M, corridor, rng.uniform(30.0, 150.0))
    cp = corridor.closest(q)
    dense_f, compact_f = make(M, radii, corridor), make(M, radii, corridor)
    dense = dense_f.rows(q, v, centres, velocities, active, cp)
    compact = compact_f.compact_rows(q, v, centres, velocities, active, cp)
    O = radii.size
    np.testing.assert_array_equal(compact.kinds[:O], 0)
    np.testing.assert_array_equal(compact.kinds[-2:], [2, 3])
    k = compact.bounds.shape[1] - O - 2
    for i in range(M):
        # obstacle, ground and wall rows: the dense ones
        for cols_c, cols_d in ((slice(0, O), slice(0, O)), (slice(O + k, None), slice(O + M, None))):
            np.testing.assert_allclose(compact.normals[i, cols_c], dense.normals[i, cols_d], rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(compact.bounds[i, cols_c], dense.bounds[i, cols_d], rtol=1e-13)
        # neighbour rows: the kept ones equal dense rows in index order; every dropped one holds on the ball
        g, b = dense.normals[i, O:O + M], dense.bounds[i, O:O + M]
        live = compact.bounds[i, O:O + k] > -1e29
        kept_b, kept_g = compact.bounds[i, O:O + k][live], compact.normals[i, O:O + k][live]
        can_bind = b > -np.linalg.norm(g, axis=1) * A_MAX
        match = [int(np.flatnonzero((b == bb) & np.all(g == gg, axis=1))[0]) for bb, gg in zip(kept_b, kept_g,
                                                                                               strict=True)]
        assert match == sorted(match) and i not in match
        dropped = np.setdiff1d(np.delete(np.arange(M), i), match)
        assert not can_bind[dropped].any()
        assert set(np.flatnonzero(can_bind)) <= set(match)
    out_d, out_c = dense_f.apply(accel, dense), compact_f.apply(accel, compact)
    np.testing.assert_allclose(out_c, out_d, rtol=0.0, atol=1e-12)
    assert (compact_f.active, compact_f.fallbacks, compact_f.calls) == (dense_f.active, dense_f.fallbacks,
                                                                         dense_f.calls)
    np.testing.assert_array_equal(compact_f.last_fallback, dense_f.last_fallback)


def test_call_takes_the_compact_rows_for_a_fleet(monkeypatch: pytest.MonkeyPatch) -> None:
    """__call__ from COMPACT_FROM eVTOLs (with the predictor) equals the dense path; culling drops rows."""
    rng = np.random.default_rng(99)
    M = 40
    q, v, accel, centres, velocities, active, radii = fleet(rng, M, ARC, 200.0)
    measured = rng.normal(0.0, 1.0, (M, 3))
    cp = ARC.closest(q)
    f = make(M, radii, ARC)
    out_c = f(accel, q, v, centres, velocities, active, cp, measured)
    monkeypatch.setattr(safety, "COMPACT_FROM", 10 ** 6)
    out_d = make(M, radii, ARC)(accel, q, v, centres, velocities, active, cp, measured)
    np.testing.assert_allclose(out_c, out_d, rtol=0.0, atol=1e-12)
    assert f.compact_rows(q, v, centres, velocities, active, cp).bounds.shape[1] < radii.size + M + 2


@pytest.mark.parametrize("corridor", [ARC, SHARP])
def test_vectorised_ground_and_wall_rows_equal_the_loop(monkeypatch: pytest.MonkeyPatch,
                                                        corridor: Corridor) -> None:
    rng = np.random.default_rng(5)
    M = 30
    q, v, _, centres, velocities, active, radii = fleet(rng, M, corridor, 120.0)
    q[0] = corridor.point_at(np.array([corridor.length / 2]))[0]       # on the centreline: e = 0
    cp = corridor.closest(q)
    vec = make(M, radii, corridor).rows(q, v, centres, velocities, active, cp)
    monkeypatch.setattr(safety, "VECTOR_1D_FROM", 10 ** 6)
    loop = make(M, radii, corridor).rows(q, v, centres, velocities, active, cp)
    np.testing.assert_allclose(vec.g[:, :, -2:], loop.g[:, :, -2:], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(vec.bounds[:, -2:], loop.bounds[:, -2:], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(vec.values[:, -2:], loop.values[:, -2:], rtol=1e-12, atol=1e-12)


def test_small_fleet_gate_filters_like_the_dense_rows(monkeypatch: pytest.MonkeyPatch) -> None:
    """M <= 6 with a few obstacles: __call__ (the Python-float gate, then ground and wall rows only) equals the
    dense rows on random states, and the gate's verdict agrees with the dense rows' own cull test."""
    from aam_mujoco.safety.rows import spheres_can_bind

    rng = np.random.default_rng(7)
    passed = 0
    for trial in range(60):
        M = int(rng.integers(1, 7))
        q, v, accel, centres, velocities, active, radii = fleet(rng, M, (ARC, SHARP)[trial % 2],
                                                                rng.uniform(60.0, 400.0))
        cp = ARC.closest(q)
        f, ref = make(M, radii, ARC), make(M, radii, ARC)
        dense = ref.rows(q, v, centres, velocities, active, cp)
        K = dense.bounds.shape[1]
        n = np.linalg.norm(dense.normals[:, :K - 2], axis=2)
        can = (dense.bounds[:, :K - 2] > -A_MAX * n).any()
        gate = spheres_can_bind(q, v, centres, velocities, active, f._compact.obstacle_safe,
                                f._compact.obstacle_reach2, f._compact.pair_safe, f._compact.abar, 1.0, A_MAX)
        assert gate or not can                                       # never culls a row that can bind
        passed += not gate
        out = f(accel, q, v, centres, velocities, active, cp)
        np.testing.assert_allclose(out, ref.apply(accel, dense), rtol=0.0, atol=1e-12)
        assert (f.active, f.fallbacks, f.calls) == (ref.active, ref.fallbacks, ref.calls)
    assert 5 <= passed < 60


def test_small_fleet_quick_verdict_changes_no_bit() -> None:
    """The quick verdict in Python floats (safety_small.SmallFleet.verdict, with the predictor and the escape check
    on) against the same filter without it: the same accelerations to the bit and the same counts, on random
    states where the command holds every row (with and without an eVTOL near enough the ground or an obstacle for
    the escape check) and where it does not."""
    rng = np.random.default_rng(11)
    verdicts = []
    for trial in range(80):
        M = int(rng.integers(1, 7))
        corridor = (ARC, SHARP)[trial % 2]
        q, v, accel, centres, velocities, active, radii = fleet(rng, M, corridor, rng.uniform(20.0, 300.0))
        accel *= rng.choice([0.05, 1.0])                     # small commands pass more often
        measured = rng.normal(0.0, 1.0, (M, 3)) if trial % 3 else None
        cp = corridor.closest(q)
        filters = [SafetyFilter(M, radii, a_max=A_MAX, config=SafetyConfig(), separation_m=20.0, body_radius_m=4.7,
                                floor_z=0.0, corridor_radius=corridor.radius) for _ in range(2)]
        quick, ref = filters
        ref._small = None
        verdict = quick._small.verdict(accel, q, v, centres, velocities, active, cp, measured)
        verdicts.append("rows" if verdict is None else "check" if verdict else "unchanged")
        for _ in range(2):                                   # twice: the counts accumulate
            out_q = quick(accel, q, v, centres, velocities, active, cp, measured)
            out_r = ref(accel, q, v, centres, velocities, active, cp, measured)
            np.testing.assert_array_equal(out_q, out_r)
        assert (quick.calls, quick.active, quick.fallbacks, quick.escapes, quick.correction_sum) == (
            ref.calls, ref.active, ref.fallbacks, ref.escapes, ref.correction_sum)
        np.testing.assert_array_equal(quick.last_correction, ref.last_correction)
        np.testing.assert_array_equal(quick.last_fallback, ref.last_fallback)
    assert 10 <= verdicts.count("unchanged") <= 70 and verdicts.count("check") >= 3
