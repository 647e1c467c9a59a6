"""Corridor geometry against hand-computed cases and brute-force sampling."""

from __future__ import annotations

import numpy as np
import pytest

from aam_mujoco.guidance.corridor import Corridor

L_POINTS = [[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [100.0, 100.0, 0.0]]


def l_corridor(rc: float = 20.0, radius: float = 10.0) -> Corridor:
    return Corridor(L_POINTS, radius, rc)


def test_straight_closest_and_inside():
    c = Corridor([[-800, 0, 100], [800, 0, 100]], 150.0)
    assert c.length == pytest.approx(1600.0)
    q = np.array([[0.0, 30.0, 140.0], [-900.0, 0.0, 100.0], [900.0, 10.0, 100.0], [0.0, 0.0, 251.0],
                  [-800.0, 0.0, 100.0], [800.0, 150.0, 100.0]])
    cp = c.closest(q)
    np.testing.assert_allclose(cp.s, [800.0, -100.0, 1700.0, 800.0, 0.0, 1600.0])
    np.testing.assert_allclose(cp.deviation, [50.0, 0.0, 10.0, 151.0, 0.0, 150.0])
    np.testing.assert_allclose(cp.point, [[0, 0, 100], [-900, 0, 100], [900, 0, 100], [0, 0, 100],
                                          [-800, 0, 100], [800, 0, 100]], atol=1e-12)
    np.testing.assert_allclose(cp.tangent, np.tile([1.0, 0.0, 0.0], (6, 1)))
    np.testing.assert_allclose(cp.offset, q - cp.point)
    np.testing.assert_allclose(cp.curvature, 0.0)
    # flat end caps: before the entry plane / past the exit plane is outside even on the centreline's rays
    assert c.inside(q).tolist() == [True, False, False, False, True, True]


def test_l_shape_arc_length_and_pieces():
    rc = 20.0
    c = l_corridor(rc)
    # two straight legs shortened by the tangent length rc·tan(45°) = rc, plus a quarter circle
    assert c.length == pytest.approx(2 * (100.0 - rc) + rc * np.pi / 2, rel=1e-14)
    np.testing.assert_allclose(c.point_at([0.0, 80.0, 80.0 + rc * np.pi / 2, c.length]),
                               [[0, 0, 0], [80, 0, 0], [100, 20, 0], [100, 100, 0]], atol=1e-12)
    # sharp corners: plain polyline length
    assert Corridor(L_POINTS, 10.0, 0.0).length == pytest.approx(200.0)


def test_point_inside_rounded_corner():
    rc = 20.0
    c = l_corridor(rc, radius=30.0)
    centre = np.array([80.0, 20.0, 0.0])               # arc centre: (100 - rc, rc)
    direction = np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0)
    q = centre + 10.0 * direction                      # inside the corner, 10 m from the arc
    cp = c.closest(q)
    assert cp.deviation[0] == pytest.approx(10.0, rel=1e-12)
    assert cp.s[0] == pytest.approx(80.0 + rc * np.pi / 4, rel=1e-12)
    np.testing.assert_allclose(cp.point[0], centre + rc * direction, atol=1e-12)
    np.testing.assert_allclose(cp.tangent[0], [np.sqrt(0.5), np.sqrt(0.5), 0.0], atol=1e-12)
    np.testing.assert_allclose(cp.curvature[0], -direction / rc, atol=1e-12)
    # the sharp corner point itself lies rc·(√2 − 1) outside the arc
    assert c.deviation([[100.0, 0.0, 0.0]])[0] == pytest.approx(rc * (np.sqrt(2) - 1), rel=1e-12)
    assert c.inside([[100.0, 0.0, 0.0]])[0]


def test_tangent_continuity_and_unit_speed():
    c = Corridor([[0, 0, 0], [300, 0, 0], [500, 200, 50], [500, 500, 50]], 50.0, 80.0)
    s = np.linspace(0.0, c.length, 20001)
    t = c.tangent_at(s)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-12)
    ds = s[1] - s[0]
    assert np.max(np.linalg.norm(np.diff(t, axis=0), axis=1)) < 2.0 * ds / 80.0   # |dt/ds| <= 1/rc, no jumps
    p = c.point_at(s)
    chord = np.linalg.norm(np.diff(p, axis=0), axis=1)
    np.testing.assert_allclose(chord, ds, rtol=1e-6)                           # arc-length parametrised
    np.testing.assert_allclose(np.diff(p, axis=0) / ds, 0.5 * (t[1:] + t[:-1]), atol=1e-4)
    kappa = np.linalg.norm(c.curvature_at(s), axis=1)
    assert set(np.round(kappa * 80.0, 9)) <= {0.0, 1.0}


def test_closest_matches_brute_force():
    rng = np.random.default_rng(0)
    c = Corridor([[0, 0, 0], [300, 0, 0], [500, 200, 50], [500, 500, 50]], 150.0, 200.0)
    dense = c.point_at(np.linspace(0.0, c.length, 400001))
    q = c.point_at(rng.uniform(0, c.length, 200)) + rng.normal(0, 60.0, (200, 3))
    cp = c.closest(q)
    brute = np.min(np.linalg.norm(q[:, None, :] - dense[None, ::20], axis=2), axis=1)
    inner = cp.s > 1.0                                   # inside [0, L]: the finite curve is the truth
    inner &= cp.s < c.length - 1.0
    assert np.all(cp.deviation[inner] <= brute[inner] + 1e-9)
    assert np.max(brute[inner] - cp.deviation[inner]) < 0.02
    np.testing.assert_allclose(np.einsum("ij,ij->i", cp.offset, cp.tangent), 0.0, atol=1e-9)
    np.testing.assert_allclose(c.point_at(cp.s), cp.point, atol=1e-9)


def test_round_trip_point_at_closest():
    rng = np.random.default_rng(1)
    c = Corridor([[0, 0, 100], [400, 0, 100], [700, 300, 100]], 150.0, 300.0)
    s = rng.uniform(-100.0, c.length + 100.0, 500)
    cp = c.closest(c.point_at(s))
    np.testing.assert_allclose(cp.s, s, atol=1e-8)
    np.testing.assert_allclose(cp.deviation, 0.0, atol=1e-8)


def test_sample_equal_spacing():
    c = Corridor([[-800, 0, 100], [800, 0, 100]], 150.0)
    p = c.sample(5)
    np.testing.assert_allclose(p[:, 0], [-800, -400, 0, 400, 800])
    with pytest.raises(ValueError, match="n"):
        c.sample(1)


def test_frame_orthonormal():
    c = Corridor([[0, 0, 0], [300, 0, 0], [500, 200, 150], [500, 200, 600]], 50.0, 60.0)
    t, h, w = c.frame_at(np.linspace(0, c.length, 200))
    for a in (t, h, w):
        np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", t, h), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", t, w), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(t, h), w, atol=1e-12)
    np.testing.assert_allclose(h[:, 2], 0.0, atol=1e-12)   # h horizontal (x on the vertical leg)


def test_entry_exit_line_and_triangle():
    c = Corridor([[-800, 0, 100], [800, 0, 100]], 150.0)
    entry, exit_ = c.entry_exit(3, 40.0)
    np.testing.assert_allclose(entry, [[-800, -40, 100], [-800, 0, 100], [-800, 40, 100]])
    np.testing.assert_allclose(exit_, [[800, -40, 100], [800, 0, 100], [800, 40, 100]])
    tri = Corridor.lane_offsets(3, 50.0, "triangle")
    d = np.linalg.norm(tri[:, None] - tri[None], axis=2)[np.triu_indices(3, 1)]
    np.testing.assert_allclose(d, 50.0)
    np.testing.assert_allclose(tri.mean(axis=0), 0.0, atol=1e-12)
    six = Corridor.lane_offsets(6, 30.0, "triangle")
    d6 = np.linalg.norm(six[:, None] - six[None], axis=2) + np.eye(6) * 1e9
    assert np.min(d6) == pytest.approx(30.0)
    # bent corridor: exit lanes perpendicular to the exit tangent
    b = Corridor([[0, 0, 100], [500, 0, 100], [500, 500, 100]], 150.0, 200.0)
    entry, exit_ = b.entry_exit(3, 70.0)
    np.testing.assert_allclose(exit_, [[570, 500, 100], [500, 500, 100], [430, 500, 100]], atol=1e-9)
    assert np.all(b.inside(entry)) and np.all(b.inside(exit_))
    with pytest.raises(ValueError, match="formation"):
        Corridor.lane_offsets(3, 10.0, "diamond")
    with pytest.raises(ValueError, match="count"):
        Corridor.lane_offsets(0, 10.0)


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"points": [[0, 0, 0]], "radius": 10.0}, "points"),
    ({"points": [[0, 0, 0], [0, 0, 0], [1, 0, 0]], "radius": 10.0}, "points"),
    ({"points": [[0, 0], [1, 0]], "radius": 10.0}, "points"),
    ({"points": [[0, 0, 0], [np.nan, 0, 0]], "radius": 10.0}, "points"),
    ({"points": [[0, 0, 0], [1, 0, 0], [0, 0, 0]], "radius": 10.0, "corner_radius": 1.0}, "points"),
    ({"points": [[0, 0, 0], [1, 0, 0]], "radius": 0.0}, "radius"),
    ({"points": [[0, 0, 0], [1, 0, 0]], "radius": -5.0}, "radius"),
    ({"points": [[0, 0, 0], [1, 0, 0]], "radius": 5.0, "corner_radius": -1.0}, "corner_radius"),
    ({"points": L_POINTS, "radius": 5.0, "corner_radius": 101.0}, "corner_radius"),
])
def test_bad_input(kwargs, field):
    with pytest.raises(ValueError, match=rf"^{field}:"):
        Corridor(**kwargs)


def test_corner_radius_limit_is_exact():
    Corridor(L_POINTS, 5.0, 100.0)                     # tangent length 100 m = the whole leg: allowed
    # two corners sharing a segment: 2·rc·tan(45°) must fit in the 100 m middle leg
    pts = [[0, 0, 0], [100, 0, 0], [100, 100, 0], [200, 100, 0]]
    Corridor(pts, 5.0, 50.0)
    with pytest.raises(ValueError, match="corner_radius.*segment 1"):
        Corridor(pts, 5.0, 50.1)


def test_grid_formation_rows_of_ten_spaced_along_the_corridor():
    """"grid": rows of at most 10 abreast, `spacing` apart across and along; the first row leads."""
    from aam_mujoco.guidance.corridor import GRID_ROW

    lanes = Corridor.lane_offsets(23, 30.0, "grid")
    assert GRID_ROW == 10 and lanes.shape == (23, 2) and np.all(lanes[:, 1] == 0.0)
    np.testing.assert_allclose(lanes[:10, 0], (np.arange(10) - 4.5) * 30.0)
    np.testing.assert_allclose(lanes[20:, 0], (np.arange(3) - 1.0) * 30.0)      # the last row, centred
    s = Corridor.entry_arc_lengths(23, 30.0, "grid")
    assert s.tolist() == [60.0] * 10 + [30.0] * 10 + [0.0] * 3
    assert Corridor.entry_arc_lengths(3, 30.0, "line").tolist() == [0.0, 0.0, 0.0]
    c = Corridor([[0.0, 0.0, 100.0], [1000.0, 0.0, 100.0]], 200.0)
    entry, exit_ = c.entry_exit(23, 30.0, "grid")
    np.testing.assert_allclose(entry[:, 0], s)
    np.testing.assert_allclose(exit_[:, 0], 1000.0)
    np.testing.assert_allclose(entry[:, 1], lanes[:, 0])
    with pytest.raises(ValueError, match="formation: must be one of line, triangle, grid"):
        Corridor.lane_offsets(3, 30.0, "square")


@pytest.mark.parametrize("corner_radius", [0.0, 80.0])
def test_compiled_closest_is_the_vectorised_query(corner_radius: float) -> None:
    """The compiled pass (a fleet's guidance step): the vectorised query's s, points, offsets, deviations and
    curvatures to rounding, its tangents exactly but where the closest point is a sharp corner (two pieces tie)."""
    cor = Corridor([[0, 0, 100], [1000, 0, 100], [1000, 800, 150], [0, 900, 100]], 200.0, corner_radius)
    q = np.random.default_rng(3).uniform(-500.0, 1500.0, (4000, 3))
    got = cor.closest(q, compiled=True)
    want = cor.closest(q)
    for name in ("s", "point", "offset", "deviation", "curvature"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=0, atol=1e-9, err_msg=name)
    corner = np.isin(np.round(want.point, 6), np.round(cor.points, 6)).all(axis=1)
    np.testing.assert_allclose(got.tangent[~corner], want.tangent[~corner], rtol=0, atol=1e-12)
    assert corner.mean() < 0.5 and (corner_radius == 0.0 or not corner.any())
