"""The compiled kernel's rows (aam_mujoco.safety.kernel) against a plain per-row Python transcription of the formulas
of docs/safety.md, its cull against the closed-form test on every row, and the neighbour-pair radius against the
rows of all pairs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aam_mujoco.guidance.corridor import Corridor
from aam_mujoco.guidance.geometry import neighbour_pairs
from aam_mujoco.safety import kernel
from aam_mujoco.safety.filter import (
    FINITE_RADIUS_FROM,
    NEAR_GROUND_H,
    NEAR_OBSTACLE_COUNT,
    NEAR_OBSTACLE_H,
    SafetyConfig,
    SafetyFilter,
)

A_MAX, BODY, SEP = 3.5, 4.7, 20.0
CFG = SafetyConfig()
ABAR, GAMMA, TAU = CFG.brake_fraction * A_MAX, CFG.gamma_per_s, CFG.lag_s
PAD, D_PAIR = BODY + CFG.margin_m, SEP + CFG.margin_m
ARC = Corridor([[-800.0, -200.0, 60.0], [-300.0, -200.0, 60.0], [300.0, 200.0, 60.0]], 150.0, 400.0)
SHARP = Corridor([[-800.0, 0.0, 60.0], [0.0, 0.0, 60.0], [600.0, 400.0, 60.0]], 150.0, 0.0)


def make(count: int, radii) -> SafetyFilter:
    return SafetyFilter(count, np.asarray(radii, float), a_max=A_MAX, config=CFG, separation_m=SEP,
                        body_radius_m=BODY, floor_z=0.0, corridor_radius=150.0)


# ------------------------------------------------------------------------ the formulas of docs/safety.md, per row
def ref_sphere(dp: np.ndarray, dv: np.ndarray, D: float, abar: float, share: float) -> tuple[float, float, np.ndarray]:
    """(h, b, g) of a spherical threat at relative position dp, relative velocity dv ("Barriers")."""
    d = float(np.linalg.norm(dp))
    n = dp / d
    ddot = float(dv @ n)
    L2 = float(np.cross(dp, dv) @ np.cross(dp, dv))
    q = max(0.0, 1.0 / D**2 - 1.0 / d**2)
    s = math.sqrt(max(2.0 * abar * (d - D) + L2 * q, 2.0 * abar * 1e-3))
    v_t = dv - ddot * n
    g = n + (q * d * d * v_t / s if d > D else 0.0)
    return s + ddot, share * (-GAMMA * (s + ddot) - (abar * ddot + ddot * L2 / d**3) / s - L2 / d**3), g


def ref_line(d: float, ddot: float, c: float) -> tuple[float, float]:
    """(h, b) of a one-dimensional row ("Rows": ground and wall)."""
    s = math.sqrt(max(2.0 * ABAR * (d - PAD), 2.0 * ABAR * 1e-3))
    return s + ddot, -GAMMA * (s + ddot) - ABAR * ddot / s - c


def ref_wall(v: np.ndarray, o: np.ndarray, t: np.ndarray, k: np.ndarray) -> tuple[float, float, float, np.ndarray]:
    """(d, ḋ, c, n) of the corridor wall from the velocity, offset, tangent and curvature vector ("Rows")."""
    e = float(np.linalg.norm(o))
    u = o / e
    edot = float(v @ u)
    sdot = 0.0 if abs(t @ u) > 1e-6 else float(v @ t) / (1.0 - float(k @ o))
    c = -(float((v - sdot * t) @ (v - sdot * t)) - edot**2) / max(e, 75.0) + sdot**2 * float(k @ u)
    return 150.0 - e, -edot, c, -u


def reference_rows(q, v, meas, centres, w, active, radii, cp) -> list[list[tuple]]:
    """Every eVTOL's rows [(kind, index, h, b, g)] at the state predicted τ ahead ("Actuation lag")."""
    s = v * TAU + 0.5 * TAU**2 * meas
    qp, vp, cpred = q + s, v + TAU * meas, centres + TAU * w
    out = []
    for i in range(q.shape[0]):
        rows = []
        for o in range(len(radii)):
            if active[o] and np.linalg.norm(qp[i] - cpred[o]) <= radii[o] + CFG.sense_range_m:
                rows.append((0, o, *ref_sphere(qp[i] - cpred[o], vp[i] - w[o], radii[o] + PAD, ABAR, 1.0)))
        for j in range(q.shape[0]):
            if j != i:
                rows.append((1, j, *ref_sphere(qp[i] - qp[j], vp[i] - vp[j], D_PAIR, 2.0 * ABAR, 0.5)))
        rows.append((2, -1, *ref_line(qp[i, 2], vp[i, 2], 0.0), np.array([0.0, 0.0, 1.0])))
        t = cp.tangent[i]
        o = cp.offset[i] + s[i] - (s[i] @ t) * t
        d, ddot, c, n = ref_wall(vp[i], o, t, cp.curvature[i])
        rows.append((3, -1, *ref_line(d, ddot, c), n))
        out.append(rows)
    return out


def fleet(rng: np.random.Generator, M: int, O: int, corridor: Corridor):
    s = rng.uniform(100.0, corridor.length - 100.0, M)
    q = corridor.point_at(s) + rng.normal(0.0, 50.0, (M, 3))
    q[:, 2] = np.abs(q[:, 2]) + rng.uniform(12.0, 30.0, M)          # some near the ground
    v = rng.normal(0.0, 6.0, (M, 3)) + [25.0, 0.0, 0.0]
    meas = rng.normal(0.0, 1.0, (M, 3))
    centres = corridor.point_at(rng.uniform(0.0, corridor.length, O)) + rng.normal(0.0, 80.0, (O, 3))
    centres[:1] += [0.0, 3000.0, 0.0]                                # one beyond the sensing range
    w = rng.normal(0.0, 8.0, (O, 3))
    active = rng.random(O) < 0.8
    radii = rng.uniform(20.0, 60.0, O)
    return q, v, meas, centres, w, active, radii


@pytest.mark.parametrize("seed", range(6))
def test_kernel_rows_are_the_formulas_of_the_docs(seed: int) -> None:
    """Every row (uncull), in order, with h, b and g of the per-row transcription; the escape check's candidates
    from the reference h."""
    rng = np.random.default_rng(seed)
    corridor = (ARC, SHARP)[seed % 2]
    M, O = int(rng.integers(2, 7)), int(rng.integers(1, 5))
    q, v, meas, centres, w, active, radii = fleet(rng, M, O, corridor)
    cp = corridor.closest(q)
    rows = make(M, radii).rows(q, v, centres, w, active, cp, meas, cull=False)
    ref = reference_rows(q, v, meas, centres, w, active, radii, cp)
    for i in range(M):
        assert rows.count[i] == len(ref[i])
        assert [(int(k), int(j)) for k, j in zip(rows.kinds[i, :rows.count[i]], rows.index[i, :rows.count[i]],
                                                 strict=True)] == [r[:2] for r in ref[i]]
        for r, (_, _, h, b, g) in enumerate(ref[i]):
            np.testing.assert_allclose(rows.values[i, r], h, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(rows.bounds[i, r], b, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(rows.normals[i, r], g, rtol=1e-9, atol=1e-9)
        assert (rows.kinds[i, rows.count[i]:] == -1).all() and (rows.bounds[i, rows.count[i]:] == -1e30).all()
        close = sum(h < NEAR_OBSTACLE_H for k, _, h, _, _ in ref[i] if k == 0)
        assert rows.near[i] == (close >= NEAR_OBSTACLE_COUNT or ref[i][-2][2] < NEAR_GROUND_H)


@pytest.mark.parametrize("seed", range(6))
def test_cull_drops_exactly_rows_that_hold_on_the_ball(seed: int) -> None:
    """Culled rows satisfy b ≤ −‖g‖ a_max (they hold for every ‖a‖ ≤ a_max), every row that can bind is kept,
    and `holds` is the brute-force check of the command against every row and the ball."""
    rng = np.random.default_rng(100 + seed)
    M, O = int(rng.integers(2, 30)), int(rng.integers(0, 5))
    q, v, meas, centres, w, active, radii = fleet(rng, M, O, ARC)
    q[: M // 2] = q[M // 2: 2 * (M // 2)] + rng.normal(0.0, 25.0, (M // 2, 3))    # close pairs
    accel = rng.normal(0.0, 1.5, (M, 3))
    cp = ARC.closest(q)
    f = make(M, radii)
    full = f.rows(q, v, centres, w, active, cp, meas, accel=accel, cull=False)
    kept = f.rows(q, v, centres, w, active, cp, meas, accel=accel)
    dropped = 0
    for i in range(M):
        n = full.count[i]
        g, b = full.normals[i, :n], full.bounds[i, :n]
        binds = b > -np.linalg.norm(g, axis=1) * A_MAX
        keys = list(zip(full.kinds[i, :n].tolist(), full.index[i, :n].tolist(), strict=True))
        kept_keys = list(zip(kept.kinds[i, :kept.count[i]].tolist(), kept.index[i, :kept.count[i]].tolist(),
                             strict=True))
        assert kept_keys == [k for k in keys if k in kept_keys]              # the order of the full rows
        for r, key in enumerate(keys):
            if key in kept_keys:
                np.testing.assert_array_equal(kept.bounds[i, kept_keys.index(key)], b[r])
            else:
                assert not binds[r]
                dropped += 1
        assert all(keys[r] in kept_keys for r in np.flatnonzero(binds))
        holds = (g @ accel[i] >= b).all() and accel[i] @ accel[i] <= A_MAX**2 * (1 + 1e-12)
        assert kept.holds[i] == full.holds[i] == holds
    assert dropped > 0


def test_pair_radius_gives_the_rows_of_all_pairs() -> None:
    """A fleet at one predicted velocity (measured accelerations differ, the velocities make up for them): the
    finite pair radius; the rows (and the filtered commands) from the pairs within it equal those of all pairs."""
    rng = np.random.default_rng(4)
    M = 40
    q = ARC.point_at(rng.uniform(100.0, 900.0, M)) + rng.normal(0.0, 30.0, (M, 3))
    q[:, 2] = 60.0 + rng.uniform(-20.0, 20.0, M)
    meas = rng.normal(0.0, 1.0, (M, 3))
    v = np.array([25.0, 3.0, 0.0]) - TAU * meas                    # v + τ a is the same for every eVTOL
    f = make(M, [40.0])
    centres, cp = np.array([[0.0, 0.0, 60.0]]), ARC.closest(q)
    radius = f.pair_radius(v, meas)
    assert 30.0 < radius < 60.0
    pairs = neighbour_pairs(q, radius)
    every = np.triu_indices(M, 1)
    assert 0 < pairs[0].size < every[0].size / 4
    near = f.rows(q, v, centres, None, None, cp, meas, pairs)
    assert (near.kinds == 1).any()                                   # some neighbour rows bind
    full = f.rows(q, v, centres, None, None, cp, meas, every)
    for x, y in ((near.normals, full.normals), (near.bounds, full.bounds), (near.kinds, full.kinds),
                 (near.index, full.index), (near.count, full.count)):
        np.testing.assert_array_equal(x, y)
    accel = rng.normal(0.0, 2.0, (M, 3))
    np.testing.assert_array_equal(make(M, [40.0])(accel, q, v, centres, None, None, cp, meas, pairs),
                                  make(M, [40.0])(accel, q, v, centres, None, None, cp, meas))


def test_no_finite_radius_once_eVTOLs_move_relative_to_each_other() -> None:
    """Two eVTOLs 10 km apart, 0.5 m/s of tangential relative speed: the neighbour row binds (docs/safety.md,
    "Neighbour pairs"), so the radius is infinite as soon as the velocities differ (below FINITE_RADIUS_FROM
    eVTOLs; from it, the finite radius leaves this miss-distance term out)."""
    q = np.array([[0.0, 0.0, 60.0], [10_000.0, 0.0, 60.0]])
    v = np.array([[25.0, 0.0, 0.0], [25.0, 0.5, 0.0]])
    corridor = Corridor([[-1000.0, 0.0, 60.0], [12_000.0, 0.0, 60.0]], 150.0)
    f = make(2, [])
    rows = f.rows(q, v, np.zeros((0, 3)), None, None, corridor.closest(q))
    h, b, g = ref_sphere(q[0] - q[1], v[0] - v[1], D_PAIR, 2.0 * ABAR, 0.5)
    assert b > -np.linalg.norm(g) * A_MAX and rows.kinds[0].tolist()[:1] == [1]
    assert f.pair_radius(v) == math.inf and f.pair_radius(np.tile(v[:1], (2, 1))) < 40.0
    big = make(FINITE_RADIUS_FROM, [])
    fleet = np.tile(v[:1], (FINITE_RADIUS_FROM, 1))
    fleet[1] = v[1]
    assert D_PAIR + 0.5 * CFG.escape_horizon_s <= big.pair_radius(fleet) < 100.0


@pytest.mark.parametrize("seed", range(4))
def test_beyond_the_radius_no_closing_row_binds(seed: int) -> None:
    """Brute force over pairs closing or opening along their line of centres at up to V (0-60 m/s) from the radius
    to 4 times it: no neighbour row survives the cull (none can bind on the ball), and h > 0 at the radius."""
    rng = np.random.default_rng(seed)
    corridor = Corridor([[-1000.0, 0.0, 60.0], [40_000.0, 0.0, 60.0]], 150.0)
    M = FINITE_RADIUS_FROM                                   # the others parked at eVTOL 0's velocity
    f = make(M, [])
    for _ in range(200):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        s = rng.uniform(-60.0, 60.0) * rng.choice([1.0, 1e-3])
        v = np.tile([25.0, 0.0, 0.0], (M, 1))
        v[1] += s * n
        radius = f.pair_radius(v)
        q = np.tile([0.0, 0.0, 60.0], (M, 1))
        q[1] += rng.uniform(1.0, 4.0) * radius * n
        rows = f.rows(q, v, np.zeros((0, 3)), None, None, corridor.closest(q), pairs=(np.array([0]), np.array([1])))
        assert not (rows.kinds == 1).any(), (s, radius)
        h, _, _ = ref_sphere(radius * n, -abs(s) * n, D_PAIR, 2.0 * ABAR, 0.5)
        assert h > 0.0


def test_a_fleet_filtered_within_the_radius_as_with_all_pairs() -> None:
    """A grid of 200 at 30 m in cruise with 1 m/s of velocity spread, measured accelerations and random commands
    (1.5 m/s² a component): the commands filtered with the pairs within the radius equal those with every pair but
    for a few eVTOLs (< 3 %: a far row's miss-distance term binds), and every pair beyond the radius is in the
    safe set (h > 0) with the margin the filter needs to take it over at the radius."""
    rng = np.random.default_rng(11)
    M = 200
    x, y = np.meshgrid(np.arange(20) * 30.0, np.arange(10) * 30.0 - 135.0)
    q = np.column_stack([x.ravel() - 600.0, y.ravel(), np.full(M, 60.0)])
    v = np.array([25.0, 0.0, 0.0]) + rng.normal(0.0, 1.0, (M, 3))
    meas = rng.normal(0.0, 0.3, (M, 3))
    accel = rng.normal(0.0, 1.5, (M, 3))
    corridor = Corridor([[-1000.0, 0.0, 60.0], [3000.0, 0.0, 60.0]], 150.0)
    cp, none = corridor.closest(q), np.zeros((0, 3))
    f = make(M, [])
    radius = f.pair_radius(v, meas)
    near = neighbour_pairs(q, radius)
    every = np.triu_indices(M, 1)
    assert 0 < near[0].size < every[0].size / 4
    out = f(accel, q, v, none, None, None, cp, meas, near)
    assert f.active > 0
    full = make(M, [])(accel, q, v, none, None, None, cp, meas, every)
    assert (np.abs(out - full) > 1e-9).any(axis=1).mean() < 0.03
    d = np.linalg.norm(q[every[0]] - q[every[1]], axis=1)
    far = (every[0][d > radius], every[1][d > radius])
    rows = f.rows(q, v, none, None, None, cp, meas, far, cull=False)
    pair = rows.kinds == 1
    assert pair.any() and (rows.values[pair] > 5.0).all()


@pytest.mark.parametrize("tau", [0.0, 0.57])
def test_spreads_are_numpys_per_axis_spreads(tau: float) -> None:
    """kernel.spreads (the fleet's pair radius in one pass): the norms of np.ptp of the predicted velocities and of
    the prediction's displacements, as the filter computed them below FINITE_RADIUS_FROM."""
    rng = np.random.default_rng(4)
    v, a = rng.normal(20.0, 3.0, (300, 3)), rng.normal(0.0, 1.0, (300, 3))
    speed, shift = kernel.spreads(v, a if tau else np.zeros((0, 3)), tau)
    assert speed == pytest.approx(float(np.linalg.norm(np.ptp(v + tau * a, axis=0))), rel=1e-15)
    assert shift == pytest.approx(float(np.linalg.norm(np.ptp(v * tau + (0.5 * tau * tau) * a, axis=0))), rel=1e-15,
                                  abs=0.0 if tau else 1e-300)
