"""Composite potential field: each term's gradient against central finite differences of its potential (also over
the candidate pairs of a k-d tree), acceleration against finite differences of the total potential, and the
behaviour of the non-conservative terms (bypass, damping, limits)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from aam_mujoco.guidance import field_kernel as K
from aam_mujoco.guidance import fields as F
from aam_mujoco.guidance.corridor import Corridor
from aam_mujoco.guidance.geometry import close_pairs

P = F.FieldParams()
CURVED = Corridor([[-800, -200, 100], [-300, -200, 100], [300, 200, 100], [800, 200, 100]], 150.0, 400.0)
STRAIGHT = Corridor([[-800, 0, 100], [800, 0, 100]], 150.0)
H = 1e-3          # finite-difference step (m)


def fd_gradient(potential, q: np.ndarray) -> np.ndarray:
    """Central differences of F_i with respect to q_i (the others held fixed)."""
    g = np.zeros_like(q)
    for i in range(q.shape[0]):
        for k in range(3):
            qp, qm = q.copy(), q.copy()
            qp[i, k] += H
            qm[i, k] -= H
            g[i, k] = (potential(qp)[i] - potential(qm)[i]) / (2 * H)
    return g


def assert_gradient(potential, gradient, q: np.ndarray) -> None:
    an = gradient(q)
    fd = fd_gradient(potential, q)
    scale = np.maximum(np.linalg.norm(an, axis=1, keepdims=True), 1e-300)
    rel = np.linalg.norm(fd - an, axis=1) / scale[:, 0]
    assert np.all(np.linalg.norm(an, axis=1) > 0), "test points must feel the term"
    assert np.max(rel) < 1e-6, (rel, an, fd)


def away(x: np.ndarray, edges: list[float], margin: float) -> bool:
    return all(np.all(np.abs(x - e) > margin) for e in edges)


def random_platoon(rng, m: int, spread: float, edges: list[float]) -> np.ndarray:
    while True:
        q = rng.normal(0.0, spread, (m, 3)) + [0.0, 0.0, 100.0]
        d = np.linalg.norm(q[:, None] - q[None], axis=2)[np.triu_indices(m, 1)]
        if np.all(d > 2.0) and away(d, edges, 0.5):
            return q


def test_target_gradient():
    rng = np.random.default_rng(0)
    q = rng.normal(0, 200, (5, 3))
    gains = rng.uniform(0.5, 2.0, (5, 3))
    targets = rng.normal(0, 200, (5, 3))
    assert_gradient(lambda x: F.target_potential(x, gains, targets, P),
                    lambda x: F.target_gradient(x, gains, targets, P), q)


def test_separation_gradient():
    rng = np.random.default_rng(1)
    gains = rng.uniform(0.5, 2.0, (6, 3))
    for _ in range(5):
        q = random_platoon(rng, 6, 30.0, [P.d_sep, P.sep_floor_m])
        if np.any(F.separation_gradient(q, gains, P).any(axis=1) == 0):
            continue
        assert_gradient(lambda x: F.separation_potential(x, gains, P),
                        lambda x: F.separation_gradient(x, gains, P), q)


def test_separation_linear_below_floor():
    p = dataclasses.replace(P, sep_floor_m=10.0)
    q = np.array([[0.0, 0.0, 100.0], [6.0, 0.0, 100.0]])
    g = np.ones((2, 3))
    assert_gradient(lambda x: F.separation_potential(x, g, p), lambda x: F.separation_gradient(x, g, p), q)
    slope = p.c_sep * (p.d_sep / 10.0) ** 2 / 10.0        # saturated at its value at the floor
    np.testing.assert_allclose(F.separation_gradient(q, g, p)[0], [slope, 0, 0])


def test_separation_jump_at_d_sep_is_the_papers():
    g = np.ones((2, 3))
    inside = np.array([[0.0, 0.0, 0.0], [P.d_sep - 1e-9, 0.0, 0.0]])
    outside = np.array([[0.0, 0.0, 0.0], [P.d_sep + 1e-9, 0.0, 0.0]])
    assert F.separation_potential(inside, g, P)[0] == pytest.approx(0.5 * P.c_sep)
    assert F.separation_potential(outside, g, P)[0] == 0.0
    np.testing.assert_allclose(F.separation_gradient(inside, g, P)[0], [P.c_sep / P.d_sep, 0, 0], rtol=1e-6)


def test_communication_gradient_and_band():
    rng = np.random.default_rng(2)
    gains = rng.uniform(0.5, 2.0, (5, 3))
    q = random_platoon(rng, 5, 150.0, [P.d_com, P.d_max])
    if np.any(np.linalg.norm(F.communication_gradient(q, gains, P), axis=1) == 0):
        q[0] = q[1] + [P.d_com + 20.0, 0.0, 0.0]
        q[2] = q[3] + [0.0, P.d_com + 40.0, 0.0]
        q[4] = q[3] + [0.0, 0.0, -P.d_com - 30.0]
    assert_gradient(lambda x: F.communication_potential(x, gains, P),
                    lambda x: F.communication_gradient(x, gains, P), q)
    g = np.ones((2, 3))
    for d, expected in ((P.d_com - 1.0, 0.0), (P.d_com + 1.0, 1.0), (P.d_max - 1.0, 1.0), (P.d_max + 1.0, 0.0)):
        two = np.array([[0.0, 0.0, 0.0], [d, 0.0, 0.0]])
        assert F.communication_potential(two, g, P)[0] == pytest.approx(expected * 0.5 * P.c_com * d * d)


def test_obstacle_gradient_including_floor():
    rng = np.random.default_rng(3)
    centres = np.array([[0.0, 0.0, 100.0], [200.0, 40.0, 110.0], [-300.0, -30.0, 90.0]])
    radii = np.array([50.0, 30.0, 60.0])
    q = []
    while len(q) < 8:
        o = rng.integers(3)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        delta = rng.uniform(0.5, P.obstacle_range_m - 1.0)
        if not away(np.array([delta]), [P.obstacle_floor_m], 0.1):
            continue
        q.append(centres[o] + (radii[o] + delta) * direction)
    q = np.array(q)
    assert_gradient(lambda x: F.obstacle_potential(x, centres, radii, P),
                    lambda x: F.obstacle_gradient(x, centres, radii, P), q)
    # inactive obstacles are ignored; none at all gives zeros
    active = np.array([True, False, False])
    pot_all = F.obstacle_potential(q, centres[:1], radii[:1], P)
    np.testing.assert_allclose(F.obstacle_potential(q, centres, radii, P, active), pot_all)
    np.testing.assert_array_equal(F.obstacle_gradient(q, None, None, P), 0.0)


def test_corridor_gradient_on_lines_and_arcs():
    rng = np.random.default_rng(4)
    cor = CURVED
    s = rng.uniform(0, cor.length, 400)
    t, h, w = cor.frame_at(s)
    ang = rng.uniform(0, 2 * np.pi, s.shape)
    dev = rng.uniform(P.corridor_inner * cor.radius, 1.2 * cor.radius, s.shape)
    q = cor.point_at(s) + dev[:, None] * (np.cos(ang)[:, None] * h + np.sin(ang)[:, None] * w)
    cp = cor.closest(q)
    ok = (np.abs(cp.deviation - dev) < 1e-6)                       # unique closest point as constructed
    ok &= np.abs(cp.deviation - P.corridor_inner * cor.radius) > 1.0
    ok &= np.abs(cp.deviation - P.corridor_cap * cor.radius) > 1.0
    on_arc = np.linalg.norm(cp.curvature, axis=1) > 0
    q = np.concatenate([q[ok & on_arc][:6], q[ok & ~on_arc][:6]])    # closest points on arcs and on lines
    assert len(q) == 12
    assert_gradient(lambda x: F.corridor_potential(x, cor, P), lambda x: F.corridor_gradient(x, cor, P), q)
    inner = cor.point_at(s[:3]) + 0.3 * cor.radius * h[:3]
    np.testing.assert_array_equal(F.corridor_gradient(inner, cor, P), 0.0)


def test_ground_gradient():
    q = np.array([[0, 0, 30.0], [5, 5, 10.0], [1, 2, 1.0], [3, 3, -4.0], [0, 0, 39.0]])
    assert_gradient(lambda x: F.ground_potential(x, P), lambda x: F.ground_gradient(x, P), q)
    np.testing.assert_array_equal(F.ground_gradient(np.array([[0, 0, 50.0]]), P), 0.0)


def test_total_gradient_with_targets_fixed():
    rng = np.random.default_rng(5)
    centres = np.array([[0.0, 0.0, 100.0], [300.0, 10.0, 100.0]])
    radii = np.array([50.0, 50.0])
    lanes = Corridor.lane_offsets(4, 70.0)
    for _ in range(20):
        q = np.array([[-60, 0, 150], [-20, 80, 60], [0, -100, 120], [260, 0, 100]], float)
        q += rng.normal(0, 3.0, q.shape)
        targets = F.target_points(q, CURVED, P, lanes)
        gains = rng.uniform(0.5, 2.0, (4, 3))

        def pot(x, gains=gains, targets=targets):
            return F.total_potential(x, gains, CURVED, P, centres, radii, targets)

        an = F.total_gradient(q, gains, CURVED, P, centres, radii, targets)
        fd = fd_gradient(pot, q)
        rel = np.linalg.norm(fd - an, axis=1) / np.linalg.norm(an, axis=1)
        assert np.max(rel) < 1e-6


def test_lookahead_and_exit_targets():
    lanes = Corridor.lane_offsets(3, 70.0)
    q = np.array([[-500.0, -70.0, 100.0], [-400.0, 20.0, 130.0], [790.0, 70.0, 100.0]])
    tg = F.target_points(q, STRAIGHT, P, lanes)
    np.testing.assert_allclose(tg, [[-460, -70, 100], [-360, 0, 100], [830, 70, 100]])
    ex = F.target_points(q, STRAIGHT, dataclasses.replace(P, target="exit"), lanes)
    np.testing.assert_allclose(ex, STRAIGHT.entry_exit(3, 70.0)[1])


def _state_behind_obstacles():
    q = np.array([[-600.0, -70.0, 100.0], [-610.0, 0.0, 100.0], [-600.0, 70.0, 100.0]])
    v = np.array([[33.0, 0.0, 0.0], [33.0, 1.0, -0.5], [30.0, -2.0, 0.0]])
    return q, v


def test_acceleration_is_minus_the_total_gradient_plus_damping():
    rng = np.random.default_rng(6)
    lanes = Corridor.lane_offsets(3, 70.0)
    centres = np.array([[200.0, 0.0, 100.0], [-700.0, 0.0, 100.0]])  # one far ahead, one behind: no bypass
    radii = np.array([50.0, 50.0])
    p = dataclasses.replace(P, a_max=1e6, v_max=1e6)                # limits out of the way
    for _ in range(5):
        q, v = _state_behind_obstacles()
        q = q + rng.normal(0, 20.0, q.shape)
        gains = rng.uniform(0.5, 2.0, (3, 3))
        targets = F.target_points(q, STRAIGHT, p, lanes)
        acc = F.acceleration(q, v, gains, STRAIGHT, p, centres, radii, lanes=lanes)
        cp = STRAIGHT.closest(q)
        damping = F.damping_acceleration(v, cp.tangent, F.reference_speed(cp.s, STRAIGHT.length, p), p, cp.curvature)
        fd = fd_gradient(lambda x, g=gains, t=targets: F.total_potential(x, g, STRAIGHT, p, centres, radii, t), q)
        np.testing.assert_allclose(acc, damping - fd, rtol=1e-6, atol=1e-7)
        limited = F.acceleration(q, v, gains, STRAIGHT, P, centres, radii, lanes=lanes)
        np.testing.assert_allclose(limited, F.limit_acceleration(acc, v, P), rtol=1e-12, atol=1e-12)


# ------------------------------------------------------------------------------ the k-nearest communication term
def _spread(rng, m: int) -> np.ndarray:
    """A loose fleet: many members' nearest others in the communication band (beyond d_com)."""
    return rng.uniform(-1.0, 1.0, (m, 3)) * 200.0 * m ** (1 / 3) + [0.0, 0.0, 900.0]


@pytest.mark.parametrize("k", [1, 2, 5])
def test_k_nearest_field_is_the_all_pairs_field_up_to_k_plus_one_evtols(k: int) -> None:
    rng = np.random.default_rng(k)
    for m in range(2, k + 2):
        q, v = _spread(rng, m), rng.normal(0.0, 3.0, (m, 3)) + [30.0, 0.0, 0.0]
        gains = rng.uniform(0.5, 2.0, (m, 3))
        every = F.acceleration(q, v, gains, STRAIGHT, dataclasses.replace(P, com_neighbours=0))
        near = F.acceleration(q, v, gains, STRAIGHT, dataclasses.replace(P, com_neighbours=k))
        np.testing.assert_array_equal(near, every)                      # the same sums in the same order


@pytest.mark.parametrize("m", [6, 45])
def test_k_nearest_communication_against_finite_differences_and_its_rows(m: int) -> None:
    rng = np.random.default_rng(m)
    q, gains = _spread(rng, m), rng.uniform(0.5, 2.0, (m, 3))
    rows = F.communication_rows(q, P)
    assert rows.shape == (m, P.com_neighbours)
    d = np.linalg.norm(q[:, None] - q[None], axis=2) + np.diag(np.full(m, np.inf))
    assert np.all(np.take_along_axis(d, rows, 1).max(axis=1) <= np.sort(d, axis=1)[:, P.com_neighbours - 1])
    pot = F.communication_potential(q, gains, P)
    band = (np.take_along_axis(d, rows, 1) >= P.d_com) & (np.take_along_axis(d, rows, 1) <= P.d_max)
    want = 0.5 * gains[:, 2] * P.c_com * np.where(band, np.take_along_axis(d, rows, 1) ** 2, 0.0).sum(axis=1)
    np.testing.assert_allclose(pot, want, rtol=1e-12)                   # the definition, from geometry alone
    keep = band.any(axis=1)
    assert keep.sum() >= m // 3
    an = F.communication_gradient(q, gains, P)
    fd = fd_gradient(lambda x: F.communication_potential(x, gains, P), q)
    np.testing.assert_allclose(an[keep], fd[keep], rtol=1e-6, atol=1e-9)
    empty = np.zeros(0, np.intp)                                        # the kernel's own sum over the rows
    for i in range(m):
        *_, cx, cy, cz = K.pair_sums(i, q, empty, empty, rows, gains[i, 1], gains[i, 2], F._packed(P))
        np.testing.assert_allclose([cx, cy, cz], an[i], rtol=1e-12, atol=1e-15)


def test_a_fleet_whose_nearest_are_in_range_feels_no_communication_pull() -> None:
    q, _ = _fleet(np.random.default_rng(4), 100)                        # 30 m apart: nearest within d_com
    gains = np.ones((100, 3))
    assert not np.any(F.communication_gradient(q, gains, P))
    assert np.all(np.linalg.norm(F.communication_gradient(q, gains, dataclasses.replace(P, com_neighbours=0)),
                                 axis=1) > 0)                           # the paper's sum pulls everyone
    q[7] += [0.0, 0.0, P.d_com + 100.0]                                 # one drifts away: pulled back alone
    g = F.communication_gradient(q, gains, P)
    assert np.flatnonzero(np.linalg.norm(g, axis=1)).tolist() == [7] and g[7, 2] > 0.0


def _fleet(rng, m: int) -> tuple[np.ndarray, np.ndarray]:
    """A 10-abreast grid 30 m apart, jittered: every member has neighbours within d_sep and beyond it."""
    ix = np.arange(m)
    q = np.stack([ix // 10 * -30.0, (ix % 10 - 4.5) * 30.0, np.full(m, 150.0)], 1) + rng.normal(0, 8, (m, 3))
    return q, rng.normal(0.0, 3.0, (m, 3)) + [33.0, 0.0, 0.0]


def test_close_pairs_is_every_pair_within_the_radius() -> None:
    rng = np.random.default_rng(1)
    q = rng.uniform(-200.0, 200.0, (150, 3))
    q[1] = q[0] + [60.0, 0.0, 0.0]                                   # exactly at the radius
    i, j = close_pairs(q, 60.0)
    got = set(zip(i.tolist(), j.tolist(), strict=True))
    d = np.linalg.norm(q[:, None] - q[None], axis=2)
    want = {(a, b) for a in range(150) for b in range(a + 1, 150) if d[a, b] <= 60.0}
    assert want <= got and all(d[a, b] <= 60.0 * (1 + 1e-8) for a, b in got) and (0, 1) in got


def test_pair_geometry_rows_are_the_candidate_neighbours() -> None:
    rng = np.random.default_rng(8)
    q = rng.normal(0.0, 50.0, (30, 3))
    i, j = close_pairs(q, 40.0)
    geo = F.pair_geometry(q, (i, j))
    d = np.linalg.norm(q[:, None] - q[None], axis=2)
    given = set(zip(i.tolist(), j.tolist(), strict=True))
    for a in range(30):
        row = np.sort(geo.distance[a][np.isfinite(geo.distance[a])])
        want = np.sort([d[a, b] for b in range(30) if (a, b) in given or (b, a) in given])
        np.testing.assert_allclose(row, want, rtol=1e-12)
    finite = np.isfinite(geo.distance)
    np.testing.assert_allclose(np.linalg.norm(geo.offset, axis=0)[finite], geo.distance[finite], rtol=1e-12)
    assert np.all(geo.offset[:, ~finite] == 0.0)                     # padding: the eVTOL itself


@pytest.mark.parametrize("seed", range(2))
def test_separation_over_close_pairs_against_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q, _ = _fleet(rng, 60)
    gains = rng.uniform(0.5, 2.0, (60, 3))
    sparse = F.pair_geometry(q, close_pairs(q, P.d_sep))
    fd = fd_gradient(lambda x: F.separation_potential(x, gains, P), q)     # every pair (brute force)
    an = F.separation_gradient(q, gains, P, sparse)
    assert np.all(np.linalg.norm(an, axis=1) > 1e-3)
    np.testing.assert_allclose(an, fd, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(F.separation_potential(q, gains, P, sparse), F.separation_potential(q, gains, P),
                               rtol=1e-12)


@pytest.mark.parametrize("off", ["c_com", "k_com"])
def test_fleet_acceleration_without_communication_against_finite_differences(off: str) -> None:
    rng = np.random.default_rng(9)
    m = 40
    q, v = _fleet(rng, m)
    gains = rng.uniform(0.5, 2.0, (m, 3))
    p = dataclasses.replace(P, a_max=1e6, v_max=1e6)
    if off == "c_com":
        p = dataclasses.replace(p, c_com=0.0)
    else:
        gains[:, 2] = 0.0
    cor = Corridor([[-600.0, 0.0, 150.0], [600.0, 0.0, 150.0]], 250.0)
    targets = F.target_points(q, cor, p)
    cp = cor.closest(q)
    damping = F.damping_acceleration(v, cp.tangent, p.v_cruise, p)
    fd = fd_gradient(lambda x: F.total_potential(x, gains, cor, p, targets=targets), q)
    for pairs in (None, close_pairs(q, 2.0 * p.d_sep)):                # the field's query, a wider candidate set
        acc = F.acceleration(q, v, gains, cor, p, pairs=pairs)
        np.testing.assert_allclose(acc, damping - fd, rtol=1e-6, atol=1e-7)


def test_coincident_evtols_give_a_finite_field() -> None:
    q = np.array([[0.0, 0.0, 100.0], [0.0, 0.0, 100.0], [30.0, 0.0, 100.0]])
    grad = F.separation_gradient(q, np.ones((3, 3)), P)
    assert np.all(np.isfinite(grad)) and grad[2, 0] < 0.0            # the third is pushed away by both


def test_acceleration_with_bypass_equals_terms():
    lanes = Corridor.lane_offsets(3, 70.0)
    centres = np.array([[-400.0, 0.0, 100.0]])
    radii = np.array([50.0])
    q, v = _state_behind_obstacles()
    gains = np.ones((3, 3))
    cp = STRAIGHT.closest(q)
    tg = F.target_points(q, STRAIGHT, P, lanes)
    nav = -F.target_gradient(q, gains, tg, P) - F.communication_gradient(q, gains, P)
    nav += F.damping_acceleration(v, cp.tangent, P.v_cruise, P, cp.curvature)
    safe = -(F.separation_gradient(q, gains, P) + F.obstacle_gradient(q, centres, radii, P)
             + F.corridor_gradient(q, STRAIGHT, P) + F.ground_gradient(q, P))
    lift = F.bypass_acceleration(nav, q, v, cp, centres, radii, P)
    assert np.linalg.norm(lift[1]) > 0.1
    expected = F.limit_acceleration(nav + lift + safe, v, P)
    np.testing.assert_allclose(F.acceleration(q, v, gains, STRAIGHT, P, centres, radii, lanes=lanes), expected,
                               rtol=1e-12, atol=1e-12)


def test_bypass_resolves_the_saddle():
    centre = np.array([[0.0, 0.0, 100.0]])
    radius = np.array([50.0])
    v = np.array([[33.0, 0.0, 0.0]])
    cp = STRAIGHT.closest(np.array([[-250.0, 0.0, 100.0]]))
    zero = np.zeros((1, 3))
    # dead on the centre: the conservative terms push straight back, the bypass goes round on the bias side (up)
    q = np.array([[-250.0, 0.0, 100.0]])
    grad = F.obstacle_gradient(q + [150.0, 0, 0], centre, radius, P)
    assert abs(grad[0, 1]) < 1e-12 and abs(grad[0, 2]) < 1e-12
    lift = F.bypass_acceleration(zero, q, v, cp, centre, radius, P)
    assert abs(lift[0, 0]) < 1e-9 and abs(lift[0, 1]) < 1e-9
    tau = 250.0 / 33.0                                               # closest approach; the shortfall is R + 30 m
    a_req = min((6.0 * (50.0 + P.bypass_clearance_m) / tau) / tau, P.c_bypass)
    assert lift[0, 2] == pytest.approx(a_req * min((P.bypass_horizon_s - tau) * 4.0 / P.bypass_horizon_s, 1.0))
    # already to one side: it keeps that side
    side = F.bypass_acceleration(zero, q + [0, 20.0, 0], v, cp, centre, radius, P)
    assert side[0, 1] > 1.0
    # obstacle behind, beyond the horizon, or already missed by R + clearance: nothing
    for q_far in ([[100.0, 0.0, 100.0]], [[-600.0, 0.0, 100.0]], [[-250.0, 85.0, 100.0]]):
        np.testing.assert_array_equal(F.bypass_acceleration(zero, np.array(q_far), v, cp, centre, radius, P), 0)
    # the required sideways acceleration is already there: no extra lift
    np.testing.assert_array_equal(F.bypass_acceleration(np.array([[0.0, 0.0, 5.0]]), q, v, cp, centre, radius, P),
                                  0.0)


def test_bypass_falls_back_to_the_lateral_axis_where_no_side_is_preferred():
    p = dataclasses.replace(P, bypass_bias_m=0.0, bypass_centre_weight=0.0)     # dead on the centre: p = 0
    centre, radius = np.array([[0.0, 0.0, 100.0]]), np.array([50.0])
    q, v = np.array([[-250.0, 0.0, 100.0]]), np.array([[33.0, 0.0, 0.0]])
    cp = STRAIGHT.closest(q)
    lift = F.bypass_acceleration(np.zeros((1, 3)), q, v, cp, centre, radius, p)
    tau = 250.0 / 33.0
    a_req = min((6.0 * (50.0 + p.bypass_clearance_m) / tau) / tau, p.c_bypass)
    w = [0.0, 0.0, 1.0]                                              # t × normalise(z × t) for t = x
    fade = min((p.bypass_horizon_s - tau) * 4.0 / p.bypass_horizon_s, 1.0)
    np.testing.assert_allclose(lift[0], np.multiply(a_req * fade, w), rtol=1e-12, atol=1e-15)
    gains = np.ones((1, 3))
    nav = -F.target_gradient(q, gains, F.target_points(q, STRAIGHT, p), p)
    nav += F.damping_acceleration(v, cp.tangent, p.v_cruise, p, cp.curvature)
    safe = -(F.obstacle_gradient(q, centre, radius, p) + F.corridor_gradient(q, STRAIGHT, p)
             + F.ground_gradient(q, p))
    expected = F.limit_acceleration(nav + F.bypass_acceleration(nav, q, v, cp, centre, radius, p) + safe, v, p)
    np.testing.assert_allclose(F.acceleration(q, v, gains, STRAIGHT, p, centre, radius), expected, rtol=1e-12,
                               atol=1e-12)


def test_acceleration_over_given_pairs_is_the_terms_over_every_pair() -> None:
    rng = np.random.default_rng(11)
    m = 60
    q, v = _fleet(rng, m)
    gains = rng.uniform(0.5, 2.0, (m, 3))
    p = dataclasses.replace(P, c_com=0.0)
    cor = Corridor([[-600.0, 0.0, 150.0], [600.0, 0.0, 150.0]], 250.0)
    cp = cor.closest(q)
    nav = F.damping_acceleration(v, cp.tangent, p.v_cruise, p)
    nav -= F.target_gradient(q, gains, F.target_points(q, cor, p), p)
    safe = F.separation_gradient(q, gains, p) + F.corridor_gradient(q, cor, p) + F.ground_gradient(q, p)
    expected = F.limit_acceleration(nav - safe, v, p)                  # every pair, term by term
    i, j = close_pairs(q, 1.5 * p.d_sep)
    order = rng.permutation(i.size)
    for pairs in (None, (i, j), (j[order], i[order])):               # the field's query; given, in any order
        np.testing.assert_allclose(F.acceleration(q, v, gains, cor, p, pairs=pairs), expected, rtol=1e-12,
                                   atol=1e-12)


def test_pairs_out_of_range_are_refused() -> None:
    q = np.zeros((3, 3))
    with pytest.raises(ValueError, match="pairs"):
        F.pair_geometry(q, ([0, 1], [1, 3]))
    with pytest.raises(ValueError, match="pairs"):
        F.pair_geometry(q, ([0, 1], [1]))
    fleet, v = _fleet(np.random.default_rng(0), 40)
    with pytest.raises(ValueError, match="pairs"):
        F.acceleration(fleet, v, np.ones((40, 3)), STRAIGHT, dataclasses.replace(P, c_com=0.0), pairs=([0], [-1]))


def test_the_packed_constants_are_the_kernels() -> None:
    values = {f.name: getattr(P, f.name) for f in dataclasses.fields(P)
              if f.name not in ("target", "bypass_bias", "com_neighbours")}
    p = F.FieldParams(**{n: x + 1e-3 * (k + 1) for k, (n, x) in enumerate(values.items())}, bypass_bias=(1, 2, 3))
    packed = F._packed(p)
    assert packed.shape == (len(K.PARAMS),)
    for k, name in enumerate(K.PARAMS):
        want = p.bypass_bias_m * p.bypass_bias["xyz".index(name[-1])] if name.startswith("bias_") else getattr(p, name)
        assert packed[k] == want, name


def test_damping_cruise_and_limits():
    t = np.array([[1.0, 0.0, 0.0]])
    np.testing.assert_allclose(F.damping_acceleration(np.array([[P.v_cruise, 0.0, 0.0]]), t, P.v_cruise, P), 0.0,
                               atol=1e-12)
    a = F.damping_acceleration(np.array([[P.v_cruise - 2.0, 4.0, -1.0]]), t, P.v_cruise, P)
    np.testing.assert_allclose(a, [[2.0 * P.c_along, -4.0 * P.c_cross, 1.0 * P.c_cross]])
    rng = np.random.default_rng(7)
    a = rng.normal(0, 20, (50, 3))
    v = rng.normal(0, 30, (50, 3))
    lim = F.limit_acceleration(a, v, P)
    assert np.all(np.linalg.norm(lim, axis=1) <= P.a_max * (1 + 1e-12))
    v_hat = v / np.linalg.norm(v, axis=1, keepdims=True)
    speed = np.linalg.norm(v, axis=1)
    cap = P.c_governor * (P.v_max - speed)
    assert np.all(np.einsum("ij,ij->i", lim, v_hat) <= np.maximum(cap, np.einsum("ij,ij->i", lim, v_hat)) + 1e-12)
    at_limit = F.limit_acceleration(np.array([[3.0, 1.0, 0.0]]), np.array([[P.v_max, 0.0, 0.0]]), P)
    np.testing.assert_allclose(at_limit, [[0.0, 1.0, 0.0]], atol=1e-12)        # no push beyond V_max
    above = F.limit_acceleration(np.array([[0.0, 0.0, 0.0]]), np.array([[P.v_max + 2.0, 0.0, 0.0]]), P)
    assert above[0, 0] == pytest.approx(-2.0 * P.c_governor)                    # brakes back to V_max


def test_exit_mode_reference_speed():
    p = dataclasses.replace(P, target="exit")
    d_brake = p.v_cruise ** 2 / (2 * p.brake_decel)
    s = np.array([0.0, 1600.0 - d_brake, 1600.0 - d_brake / 4, 1600.0, 1700.0])
    np.testing.assert_allclose(F.reference_speed(s, 1600.0, p), p.v_cruise * np.array([1, 1, 0.5, 0, 0]))
    np.testing.assert_allclose(F.reference_speed(s, 1600.0, P), P.v_cruise)


def test_single_evtol_and_no_obstacles():
    q = np.array([[-500.0, 10.0, 100.0]])
    v = np.array([[30.0, 0.0, 0.0]])
    a = F.acceleration(q, v, [1.0, 1.0, 1.0], STRAIGHT, P)
    assert a.shape == (1, 3) and np.all(np.isfinite(a))
    assert a[0, 0] > 0 and a[0, 1] < 0            # speeds up towards cruise, pulled back to the centreline


@pytest.mark.parametrize(("change", "field"), [
    ({"target": "somewhere"}, "target"), ({"d_sep": -1.0}, "d_sep"), ({"d_com": 500.0}, "d_com"),
    ({"a_max": 0.0}, "a_max"), ({"v_cruise": 50.0}, "v_cruise"), ({"c_obs": float("nan")}, "c_obs"),
    ({"bypass_bias": (0.0, 1.0)}, "bypass_bias"), ({"corridor_cap": 1.0}, "corridor_inner, corridor_cap"),
    ({"lookahead_m": "far"}, "lookahead_m"), ({"com_neighbours": -1}, "com_neighbours"),
    ({"com_neighbours": 1.5}, "com_neighbours"), ({"com_neighbours": True}, "com_neighbours"),
    ({"com_neighbours": F.MAX_COM_NEIGHBOURS + 1}, "com_neighbours"),
])
def test_field_params_validation(change, field):
    with pytest.raises(ValueError, match=rf"^{field}:"):
        dataclasses.replace(P, **change)


def test_gains_shape_checked():
    q = np.zeros((3, 3)) + [0, 0, 100.0]
    with pytest.raises(ValueError, match="gains"):
        F.acceleration(q, np.zeros((3, 3)), np.ones((2, 3)), STRAIGHT, P)


@pytest.mark.parametrize("spread", [25.0, 400.0])
def test_k_nearest_from_the_pairs_within_d_sep_is_the_full_pass(spread: float, monkeypatch) -> None:
    """From PAIRS_FROM eVTOLs the communication rows come from the pairs within d_sep when every eVTOL's k nearest
    lie there (a dense fleet), else from the pass over every pair (a sparse one): the same field to the bit."""
    from aam_mujoco.guidance import geometry as G

    rng = np.random.default_rng(5)
    m = 80
    q = np.column_stack([rng.uniform(-spread, spread, (m, 2)), rng.uniform(90.0, 110.0, m)])
    v = rng.normal(0.0, 2.0, (m, 3)) + [20.0, 0.0, 0.0]
    gains = rng.uniform(0.5, 2.0, (m, 3))
    cor = Corridor([[-600.0, 0.0, 100.0], [600.0, 0.0, 100.0]], 500.0)
    found = G.nearest_within(q, *K.neighbour_rows(*close_pairs(q, P.d_sep), m), P.d_sep, P.com_neighbours)
    assert (found is not None) == (spread < 100.0)
    got = F.acceleration(q, v, gains, cor, P)
    monkeypatch.setattr(F, "nearest_within", lambda *args: None)
    np.testing.assert_array_equal(got, F.acceleration(q, v, gains, cor, P))
