"""The safety filter: the exact QP against SLSQP and the KKT conditions, the barrier rows against finite differences
of their own definitions, hand cases with known answers, closed-loop point masses that must not touch anything,
and the [safety] table."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize, nnls

from aam_mujoco import scenario as S
from aam_mujoco.guidance.corridor import Corridor
from aam_mujoco.guidance.limits import deliverable_acceleration
from aam_mujoco.safety import filter as safety
from aam_mujoco.safety.filter import SafetyConfig, SafetyFilter, solve_qp

A_MAX = 3.5
CFG = SafetyConfig()
ABAR = CFG.brake_fraction * A_MAX
BODY = 4.7
SEP = 20.0
STRAIGHT = Corridor([[-2000.0, 0.0, 100.0], [4000.0, 0.0, 100.0]], 150.0)


def make_filter(radii=(), count: int = 1, corridor: Corridor = STRAIGHT, config: SafetyConfig = CFG) -> SafetyFilter:
    return SafetyFilter(count, np.asarray(radii, dtype=float), a_max=A_MAX, config=config, separation_m=SEP,
                        body_radius_m=BODY, floor_z=0.0, corridor_radius=corridor.radius)


def filt(f: SafetyFilter, accel, q, v, centres=(), velocities=None, active=None,
         corridor: Corridor = STRAIGHT) -> np.ndarray:
    q, v = np.atleast_2d(np.asarray(q, float)), np.atleast_2d(np.asarray(v, float))
    cp = corridor.closest(q)
    return f(np.atleast_2d(np.asarray(accel, float)), q, v, np.asarray(centres, float).reshape(-1, 3), velocities,
             active, cp)


# ------------------------------------------------------------------------------------------------ the QP itself
def random_problems(rng: np.random.Generator, n: int, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a0 = rng.normal(size=(n, 3))
    a0 *= (rng.uniform(0.2, 1.3, n) * A_MAX / np.linalg.norm(a0, axis=1))[:, None]
    G = rng.normal(size=(n, k, 3)) * rng.uniform(0.3, 2.0, (n, k, 1))
    b = np.einsum("nkj,nj->nk", G, a0) + rng.uniform(-2.0, 1.5, (n, k))     # some rows violated by a0
    return a0, G, b


def slsqp(a0: np.ndarray, G: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    cons = [{"type": "ineq", "fun": lambda a, g=g, bb=bb: g @ a - bb, "jac": lambda a, g=g: g}
            for g, bb in zip(G, b, strict=True)]
    cons.append({"type": "ineq", "fun": lambda a: A_MAX**2 - a @ a, "jac": lambda a: -2.0 * a})
    best = None
    for start in (a0 * min(1.0, A_MAX / max(np.linalg.norm(a0), 1e-9)), np.zeros(3)):
        res = minimize(lambda a: (a - a0) @ (a - a0), start, jac=lambda a: 2.0 * (a - a0), constraints=cons,
                       method="SLSQP", options={"ftol": 1e-15, "maxiter": 1000})
        ok = res.success and (G @ res.x >= b - 1e-8).all() and res.x @ res.x <= A_MAX**2 + 1e-8
        if ok and (best is None or res.fun < (best - a0) @ (best - a0)):
            best = res.x
    return best


def kkt_holds(a: np.ndarray, a0: np.ndarray, G: np.ndarray, b: np.ndarray, tol: float = 1e-7) -> bool:
    """Feasible, and a0 − a a non-negative combination of the active constraints' inward normals (optimality of a
    convex QP, checked independently of the solver with non-negative least squares)."""
    if (G @ a < b - tol).any() or a @ a > A_MAX**2 * (1 + 1e-9):
        return False
    act = [g for g, bb in zip(G, b, strict=True) if g @ a - bb < 1e-7]
    if abs(a @ a - A_MAX**2) < 1e-6:
        act.append(-2.0 * a)
    if not act:
        return bool(np.allclose(a, a0, atol=tol))
    lam, resid = nnls(np.array(act).T, a - a0)
    return resid < 1e-6


@pytest.mark.parametrize("k", [1, 2, 3, 5, 8])
def test_qp_matches_slsqp_and_kkt(k: int) -> None:
    rng = np.random.default_rng(k)
    a0, G, b = random_problems(rng, 40, k)
    a, ok = solve_qp(a0, G, b, A_MAX)
    compared = 0
    for i in range(len(a0)):
        ref = slsqp(a0[i], G[i], b[i])
        if ok[i]:
            assert kkt_holds(a[i], a0[i], G[i], b[i]), (k, i)
            if ref is not None:
                np.testing.assert_allclose(a[i], ref, atol=1e-6)
                compared += 1
        else:
            assert ref is None, (k, i, ref)          # SLSQP finds no feasible point either
    assert compared >= 10


def test_qp_vectorised_equals_loop_and_known_answers() -> None:
    rng = np.random.default_rng(7)
    a0, G, b = random_problems(rng, 30, 6)
    a, ok = solve_qp(a0, G, b, A_MAX)
    for i in range(30):
        ai, oki = solve_qp(a0[i:i + 1], G[i:i + 1], b[i:i + 1], A_MAX)
        assert oki[0] == ok[i]
        np.testing.assert_allclose(ai[0], a[i], atol=1e-12)
    # one halfspace: the projection; the ball alone: the radial scaling; two opposite halfspaces: infeasible
    a, ok = solve_qp([[0.0, 0.0, 0.0]], [[[1.0, 0.0, 0.0]]], [[1.0]], A_MAX)
    np.testing.assert_allclose(a[0], [1.0, 0.0, 0.0])
    assert ok[0]
    a, ok = solve_qp([[3.0, 4.0, 0.0]], np.zeros((1, 0, 3)), np.zeros((1, 0)), A_MAX)
    np.testing.assert_allclose(a[0], [2.1, 2.8, 0.0])
    a, ok = solve_qp([[0.0, 0.0, 0.0]], [[[1.0, 0, 0], [-1.0, 0, 0]]], [[1.0, 1.0]], A_MAX)
    assert not ok[0]
    a, ok = solve_qp([[0.0, 1.0, 0.0]], [[[1.0, 0, 0]]], [[A_MAX]], A_MAX)      # only the point (a_max, 0, 0)
    np.testing.assert_allclose(a[0], [A_MAX, 0.0, 0.0], atol=1e-9)
    assert ok[0]


# ------------------------------------------------------------------------------------------------ the rows
def barrier_values(t: float, q, v, a, c, w, corridor: Corridor) -> np.ndarray:
    """h of the obstacle, pair, ground and wall rows of eVTOL 0 at time t along the double integrator, from the
    definitions (the wall's ė by a central difference of the corridor's deviation)."""
    qt, vt, ct = q + v * t + 0.5 * a * t * t, v + a * t, c + w * t
    dp, dv = qt[0] - ct, vt[0] - w
    d, D = np.linalg.norm(dp), 50 + BODY + CFG.margin_m
    L2 = np.cross(dp, dv) @ np.cross(dp, dv)               # relative angular momentum², conserved under braking
    h_obs = math.sqrt(2 * ABAR * (d - D) + L2 * (1 / D**2 - 1 / d**2)) + dp @ dv / d
    pp, pv = qt[0] - qt[1], vt[0] - vt[1]
    dd, Dp = np.linalg.norm(pp), SEP + CFG.margin_m
    L2 = np.cross(pp, pv) @ np.cross(pp, pv)
    h_pair = math.sqrt(4 * ABAR * (dd - Dp) + L2 * (1 / Dp**2 - 1 / dd**2)) + pp @ pv / dd
    e = corridor.deviation(qt[:1])[0]
    edot = (corridor.deviation((qt + vt * 1e-6)[:1])[0] - corridor.deviation((qt - vt * 1e-6)[:1])[0]) / 2e-6
    h_wall = math.sqrt(2 * ABAR * (150 - e - BODY - CFG.margin_m)) - edot
    h_gnd = math.sqrt(2 * ABAR * (qt[0, 2] - BODY - CFG.margin_m)) + vt[0, 2]
    return np.array([h_obs, h_pair, h_gnd, h_wall])


def test_rows_are_the_barrier_condition() -> None:
    """g·a − b = ḣ + γh (obstacle, ground, wall; a pair: both sides) with ḣ by central differences of h along the
    double integrator, h computed from its definition."""
    rng = np.random.default_rng(3)
    arc = Corridor([[-800.0, -200.0, 100.0], [-300.0, -200.0, 100.0], [300.0, 200.0, 100.0]], 150.0, 400.0)
    checked = 0
    for corridor in (STRAIGHT, arc):
        f = make_filter([50.0], count=2, corridor=corridor, config=SafetyConfig(sense_range_m=1e4))
        for _ in range(40):
            q = corridor.point_at(rng.uniform(100, 600, 2)) + rng.normal(0, 50, (2, 3))
            v = rng.normal(0, 15, (2, 3))
            c, w = q[0] + rng.normal(0, 150, 3), rng.normal(0, 10, 3)
            a = rng.normal(0, 2, (2, 3))
            cp = corridor.closest(q)
            try:
                h0 = barrier_values(0.0, q, v, a, c, w, corridor)
            except ValueError:              # inside a margin: nothing to compare
                continue
            if cp.deviation[0] < 75.0:      # e < R/2: the wall row uses e = R/2 (see the module docstring)
                continue
            rows = f.rows(q, v, c[None], w[None], None, cp, cull=False)
            dt = 1e-3
            hdot = (barrier_values(dt, q, v, a, c, w, corridor) - barrier_values(-dt, q, v, a, c, w, corridor)) / (
                2 * dt)
            lhs = hdot + CFG.gamma_per_s * h0
            g, b = rows.normals[0], rows.bounds[0]
            obs, pair, gnd, wall = 0, 1, 2, 3
            assert rows.kinds[0].tolist() == [0, 1, 2, 3] and rows.index[0, :2].tolist() == [0, 1]
            np.testing.assert_allclose(rows.values[0, [obs, pair, gnd]], h0[:3], rtol=1e-6)
            np.testing.assert_allclose(rows.values[0, wall], h0[3], rtol=1e-5, atol=1e-4)
            np.testing.assert_allclose(g[obs] @ a[0] - b[obs], lhs[0], rtol=1e-4, atol=1e-3)
            both = (g[pair] @ a[0] - b[pair]) + (rows.normals[1, 1] @ a[1] - rows.bounds[1, 1])
            np.testing.assert_allclose(both, lhs[1], rtol=1e-4, atol=1e-3)
            np.testing.assert_allclose(g[gnd] @ a[0] - b[gnd], lhs[2], rtol=1e-4, atol=1e-3)
            np.testing.assert_allclose(g[wall] @ a[0] - b[wall], lhs[3], rtol=1e-3, atol=2e-3)
            checked += 1
    assert checked >= 15


# ------------------------------------------------------------------------------------------------ hand cases
def test_unchanged_when_no_barrier_is_near() -> None:
    f = make_filter([50.0, 30.0], count=3)
    q = np.array([[0.0, -30.0, 100.0], [0.0, 0.0, 100.0], [0.0, 30.0, 100.0]])
    v = np.tile([33.0, 0.0, 0.0], (3, 1))
    cmd = np.array([[0.3, 0.2, -0.1], [1.0, 0.0, 0.5], [-0.4, -0.3, 0.0]])
    centres = np.array([[1500.0, 0.0, 100.0], [200.0, 0.0, 100.0]])   # far ahead; absent
    out = filt(f, cmd, q, v, centres, np.zeros((2, 3)), np.array([True, False]))
    assert np.array_equal(out, cmd)
    assert f.active == 0 and f.fallbacks == 0 and f.calls == 3


def test_head_on_obstacle_at_closing_speed() -> None:
    """30 m/s at a static sphere: braking along the line of sight by exactly −b, nothing else; too close: the
    fallback's full braking, counted."""
    f = make_filter([50.0])
    D = 50.0 + BODY + CFG.margin_m
    q, v = [0.0, 0.0, 100.0], [30.0, 0.0, 0.0]
    x = 200.0
    s = math.sqrt(2 * ABAR * x)
    brake = ABAR * 30.0 / s - CFG.gamma_per_s * (s - 30.0)             # −b of n·a ≥ b, n = −x̂
    assert 0 < brake < A_MAX
    out = filt(f, [0.0, 0.0, 0.0], q, v, [[x + D, 0.0, 100.0]])
    np.testing.assert_allclose(out[0], [-brake, 0.0, 0.0], atol=1e-12)
    out = filt(f, [1.0, 0.5, 0.0], q, v, [[x + D, 0.0, 100.0]])       # forward command: same along x, y kept
    np.testing.assert_allclose(out[0], [-brake, 0.5, 0.0], atol=1e-12)
    f = make_filter([50.0], config=dataclasses.replace(CFG, escape_horizon_s=0.0))    # the QP and its fallback
    out = filt(f, [0.0, 0.0, 0.0], q, v, [[140.0 + D, 0.0, 100.0]])  # needs 6.6 m/s²: conflict
    np.testing.assert_allclose(out[0], [-A_MAX, 0.0, 0.0])
    assert f.fallbacks == 1 and f.active == 1 and f.last_fallback[0]


def pointmass(f: SafetyFilter, q, v, command, *, seconds: float, obstacles=None, corridor: Corridor = STRAIGHT,
              lag_s: float = 0.2, dt: float = 0.01, filtered: bool = True) -> dict[str, np.ndarray]:
    """Double integrator whose acceleration follows the 20 Hz filtered command through a first-order lag."""
    q, v = np.array(q, float).reshape(-1, 3), np.array(v, float).reshape(-1, 3)
    acc = np.zeros_like(q)
    held = np.zeros_like(q)
    obstacles = obstacles or (lambda t: (np.zeros((0, 3)), np.zeros((0, 3))))
    out = {"q": [], "c": [], "a": []}
    for step in range(int(seconds / dt)):
        t = step * dt
        c, w = obstacles(t)
        if step % 5 == 0:
            cmd = command(q, v)
            held = filt(f, cmd, q, v, c, w, None, corridor) if filtered else cmd
        acc += (held - acc) * (dt / lag_s)
        q = q + v * dt + 0.5 * acc * dt * dt
        v = v + acc * dt
        out["q"].append(q.copy())
        out["c"].append(np.array(c, float).reshape(-1, 3))
        out["a"].append(held.copy())
    return {k: np.array(val) for k, val in out.items()}


def test_head_on_closed_loop_stops_short() -> None:
    f = make_filter([50.0])
    centre = np.array([[700.0, 0.0, 100.0]])
    run = pointmass(f, [0.0, 0.0, 100.0], [33.0, 0.0, 0.0], lambda q, v: np.array([[1.0, 0.0, 0.0]]), seconds=40,
                    obstacles=lambda t: (centre, np.zeros((1, 3))))
    d = np.linalg.norm(run["q"][:, 0] - centre[0], axis=1)
    assert d.min() > 50.0 + BODY + 0.5 * CFG.margin_m
    assert np.linalg.norm(run["a"], axis=2).max() <= A_MAX * (1 + 1e-9)
    assert f.fallbacks == 0


def test_crossing_mover_closed_loop() -> None:
    """The issue's case: a 40 m sphere crossing the corridor at 15 m/s, timed to hit an eVTOL flying straight."""
    f = make_filter([40.0])
    hit = np.array([600.0, 0.0, 100.0])             # reached by the eVTOL at t = 20 s, by the sphere too
    start = hit - np.array([0.0, -15.0 * 20.0, 0.0])
    run = pointmass(f, [0.0, 0.0, 100.0], [30.0, 0.0, 0.0], lambda q, v: np.zeros((1, 3)), seconds=35,
                    obstacles=lambda t: ((start + [0.0, -15.0 * t, 0.0])[None], np.array([[0.0, -15.0, 0.0]])))
    d = np.linalg.norm(run["q"][:, 0] - run["c"][:, 0], axis=1)
    assert d.min() > 40.0 + BODY
    free = pointmass(make_filter([40.0]), [0.0, 0.0, 100.0], [30.0, 0.0, 0.0], lambda q, v: np.zeros((1, 3)),
                     seconds=35, filtered=False,
                     obstacles=lambda t: ((start + [0.0, -15.0 * t, 0.0])[None], np.array([[0.0, -15.0, 0.0]])))
    assert np.linalg.norm(free["q"][:, 0] - free["c"][:, 0], axis=1).min() < 40.0    # without it: a hit


def test_two_evtols_head_to_head() -> None:
    f = make_filter([], count=2)
    q = [[0.0, 0.0, 100.0], [400.0, 0.0, 100.0]]
    v = [[20.0, 0.0, 0.0], [-20.0, 0.0, 0.0]]
    run = pointmass(f, q, v, lambda q, v: np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]), seconds=30)
    sep = np.linalg.norm(run["q"][:, 0] - run["q"][:, 1], axis=1)
    assert sep.min() > SEP
    np.testing.assert_allclose(run["a"][:, 0, 0], -run["a"][:, 1, 0], atol=1e-9)   # each takes its share


def test_descent_towards_the_ground() -> None:
    f = make_filter([])
    run = pointmass(f, [0.0, 0.0, 100.0], [30.0, 0.0, -15.0], lambda q, v: np.array([[0.0, 0.0, -A_MAX]]),
                    seconds=30)
    z = run["q"][:, 0, 2]
    assert z.min() > BODY + 0.5 * CFG.margin_m
    assert abs(z[-1] - (BODY + CFG.margin_m)) < 2.0          # holds just above the floor margin


def test_turn_pressing_on_the_wall() -> None:
    arc = Corridor([[0.0, 0.0, 100.0], [1000.0, 0.0, 100.0], [1800.0, 800.0, 100.0]], 150.0, 600.0)
    f = make_filter([], corridor=arc)
    kw = dict(seconds=50, corridor=arc)
    run = pointmass(f, [0.0, 0.0, 100.0], [25.0, 0.0, 0.0], lambda q, v: np.zeros((1, 3)), **kw)
    free = pointmass(f, [0.0, 0.0, 100.0], [25.0, 0.0, 0.0], lambda q, v: np.zeros((1, 3)), filtered=False, **kw)
    assert arc.deviation(free["q"][:, 0]).max() > 150.0                   # flying straight leaves the corridor
    assert arc.deviation(run["q"][:, 0]).max() < 150.0 - BODY


def test_output_never_exceeds_a_max() -> None:
    rng = np.random.default_rng(11)
    f = make_filter([50.0, 40.0, 60.0], count=4)
    for _ in range(200):
        q = rng.uniform([-100, -150, 5], [900, 150, 250], (4, 3))
        v = rng.normal(0, 20, (4, 3))
        c = rng.uniform([-100, -150, 0], [900, 150, 200], (3, 3))
        cmd = rng.normal(0, 2, (4, 3))
        cmd *= np.minimum(1.0, A_MAX / np.linalg.norm(cmd, axis=1))[:, None]
        out = filt(f, cmd, q, v, c, rng.normal(0, 10, (3, 3)))
        assert (np.linalg.norm(out, axis=1) <= A_MAX * (1 + 1e-9)).all()
    assert f.fallbacks > 0 and f.active > 0


# ------------------------------------------------------------------------------------------------ [safety]
MINIMAL = '''
name = "t"
[corridor]
points = [[-800.0, 0.0, 100.0], [800.0, 0.0, 100.0]]
radius = 150.0
'''


@pytest.mark.parametrize("body, fragments", [
    ("[safety]\nbogus = 1\n", ("safety.bogus", "unknown key", "margin_m", "sense_range_m")),
    ("[safety]\nenabled = 1\n", ("safety.enabled", "true or false")),
    ("[safety]\nmargin_m = -1.0\n", ("safety.margin_m", ">= 0 and <= 1000")),
    ("[safety]\nbrake_fraction = 1.5\n", ("safety.brake_fraction", "> 0 and <= 1")),
    ("[safety]\ngamma_per_s = 0.0\n", ("safety.gamma_per_s", "> 0 and <= 100")),
    ("[safety]\nsense_range_m = 1e9\n", ("safety.sense_range_m", "<= 50000")),
    ("[twin]\nsense_range_m = 300.0\n", ("twin.sense_range_m", "unknown key")),
    ("[fields]\na_max = 5.5\n", ("fields.a_max", "4.905", "tilt")),
    ("[platoon]\nspacing = 24.0\n", ("platoon.spacing", "25 m")),
])
def test_safety_table_refuses(tmp_path, body: str, fragments: tuple[str, ...]) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(MINIMAL + body)
    with pytest.raises(S.ScenarioError) as info:
        S.load(path, with_sim=False)
    msg = str(info.value)
    assert str(path) in msg
    for frag in fragments:
        assert frag in msg, (frag, msg)


def test_safety_table_reads(tmp_path) -> None:
    path = tmp_path / "ok.toml"
    path.write_text(MINIMAL + "[platoon]\nspacing = 24.0\n[safety]\nenabled = false\nmargin_m = 3.0\n"
                    "sense_range_m = 250.0\n")
    sc = S.load(path, with_sim=False)
    assert sc.safety == SafetyConfig(enabled=False, margin_m=3.0, sense_range_m=250.0)
    assert S.load(S.shipped()[0], with_sim=False).safety == SafetyConfig()
    assert deliverable_acceleration() == pytest.approx(9.81 * 0.5)


def test_an_agents_command_beyond_a_max_is_brought_into_the_ball() -> None:
    f = make_filter([], count=1)
    out = filt(f, [[4.0, 4.0, 0.0]], [0.0, 0.0, 100.0], [30.0, 0.0, 0.0])
    np.testing.assert_allclose(out[0], [A_MAX / math.sqrt(2), A_MAX / math.sqrt(2), 0.0])


# ------------------------------------------------------------------------------------------------ in the flight
def crossing_scenario(enabled: bool) -> S.Scenario:
    """The issue's case: a 40 m sphere crossing the straight corridor at 15 m/s, timed to meet the platoon."""
    sc = S.load("no_obstacles")
    meet_x, meet_t = 0.0, 800.0 / 34.0                       # the platoon reaches x = 0 after about 23.5 s
    mover = S.ObstacleConfig(radius=40.0, position=(meet_x, -15.0 * meet_t, 100.0), velocity=(0.0, 15.0, 0.0),
                             name="crosser")
    return sc.replace(obstacles=(mover,), time=dataclasses.replace(sc.time, slots=16),
                      safety=dataclasses.replace(sc.safety, enabled=enabled))


@pytest.mark.parametrize("enabled", [True, False])
def test_crossing_mover_in_mujoco(enabled: bool) -> None:
    from aam_mujoco.flight.runner import run

    result = run(crossing_scenario(enabled), comm=False)
    m = result.metrics
    if enabled:
        assert result.status == "ok" and m["contacts"] == [] and m["losses_of_separation"] == []
        assert m["min_obstacle_clearance_m"] > 4.0 and m["filter_active_fraction"] > 0.0
    else:                                                       # the raw field flies into it
        assert result.status == "collided" and m["contacts"]
        hit = {c["evtol"] for c in m["contacts"]}
        assert {c["other"] for c in m["contacts"]} == {"crosser"}        # named as in the scenario
        assert m["contacts"][0]["closing_speed_mps"] > 1.0
        assert not any(m["arrived"][i] for i in hit) and m["filter_active_fraction"] is None


def test_aam_run_exits_4_on_contact(tmp_path, capsys) -> None:
    from aam_mujoco.cli.app import main

    src = (Path(S.__file__).resolve().parents[2] / "scenarios" / "no_obstacles.toml").read_text()
    src = src.replace("slots = 30", "slots = 16")
    src += ('\n[safety]\nenabled = false\n\n[[obstacles]]\nname = "crosser"\nradius = 40.0\n'
            f'position = [0.0, {-15.0 * 800.0 / 34.0}, 100.0]\nvelocity = [0.0, 15.0, 0.0]\n')
    path = tmp_path / "crossing.toml"
    path.write_text(src)
    assert main(["run", str(path), "--no-comm", "--quiet", "--json", str(tmp_path / "r.json")]) == 4
    err = capsys.readouterr().err
    assert "collided" in err and "crosser" in err
    assert json.loads((tmp_path / "r.json").read_text())["status"] == "collided"


# ------------------------------------------------------------------------------------ fallback and predictor
def violation_cost(a: np.ndarray, a0: np.ndarray, G: np.ndarray, b: np.ndarray, weight: float) -> float:
    n = np.linalg.norm(G, axis=1)
    gap = np.maximum(b / n - (G / n[:, None]) @ a, 0.0)
    return float(gap @ gap + weight * (a - a0) @ (a - a0))


@pytest.mark.parametrize("k", [2, 4, 7])
def test_least_violation_matches_slsqp_on_infeasible_rows(k: int) -> None:
    """Rows no acceleration in the ball satisfies: the fallback's compromise is the constrained minimiser of the
    squared normalised violations (SLSQP from several starts is the reference), and it stays in the ball."""
    rng = np.random.default_rng(100 + k)
    a0, G, b = random_problems(rng, 60, k)
    b = b + rng.uniform(0.0, 6.0, b.shape)                 # push rows out of reach: most become infeasible
    _, ok = solve_qp(a0, G, b, A_MAX)
    bad = np.flatnonzero(~ok)
    assert bad.size >= 10
    w = 1e-3
    a = safety.least_violation(a0[bad], G[bad], b[bad], A_MAX, weight=w)
    assert (np.linalg.norm(a, axis=1) <= A_MAX * (1 + 1e-9)).all()
    for j, i in enumerate(bad):
        cons = [{"type": "ineq", "fun": lambda x: A_MAX**2 - x @ x, "jac": lambda x: -2.0 * x}]
        ref = min((minimize(violation_cost, start, args=(a0[i], G[i], b[i], w), constraints=cons, method="SLSQP",
                            options={"ftol": 1e-14, "maxiter": 500}) for start in (np.zeros(3), a[j], -a0[i])),
                  key=lambda r: r.fun)
        assert violation_cost(a[j], a0[i], G[i], b[i], w) <= ref.fun + 1e-6, (k, i)


def test_least_violation_of_two_opposite_threats_is_the_compromise() -> None:
    """Two spheres on either side asking for more than a_max each: not full braking away from one (the old
    fallback, which chattered), but the balance between them (zero across, by symmetry)."""
    G = np.array([[[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]])
    b = np.array([[5.0, 5.0]])
    a = safety.least_violation([[0.0, 2.0, 0.0]], G, b, A_MAX)
    np.testing.assert_allclose(a[0], [0.0, 0.0, 0.0], atol=1e-2)


def test_predict_moves_every_input_by_the_closed_form() -> None:
    """q + vτ + ½aτ², v + aτ, obstacles at their velocity; on a straight corridor the predicted closest point is
    the exact closest point of the predicted position."""
    rng = np.random.default_rng(3)
    q = rng.uniform(-100, 100, (4, 3)) + [0.0, 0.0, 100.0]
    v, a = rng.normal(0, 10, (4, 3)), rng.normal(0, 2, (4, 3))
    c, w = rng.uniform(-300, 300, (2, 3)), rng.normal(0, 5, (2, 3))
    tau = 0.6
    qn, vn, cn, cpn = safety.predict(q, v, a, c, w, STRAIGHT.closest(q), tau)
    np.testing.assert_allclose(qn, q + v * tau + 0.5 * a * tau**2, atol=1e-12)
    np.testing.assert_allclose(vn, v + a * tau, atol=1e-12)
    np.testing.assert_allclose(cn, c + w * tau, atol=1e-12)
    exact = STRAIGHT.closest(qn)
    np.testing.assert_allclose(cpn.offset, exact.offset, atol=1e-9)
    np.testing.assert_allclose(cpn.deviation, exact.deviation, atol=1e-9)


def test_filter_with_measured_acceleration_uses_the_predicted_rows() -> None:
    """With a measured acceleration the filter's output is the one for the predicted state (lag_s = 0: now)."""
    f = make_filter([50.0])
    q, v, meas = np.array([[0.0, 0.0, 100.0]]), np.array([[30.0, 0.0, 0.0]]), np.array([[1.0, 0.5, 0.0]])
    c, w = np.array([[260.0, 5.0, 100.0]]), np.zeros((1, 3))
    cmd = np.array([[1.0, 0.0, 0.0]])
    tau = CFG.lag_s
    out = f(cmd, q, v, c, w, None, STRAIGHT.closest(q), meas)
    qn, vn = q + v * tau + 0.5 * meas * tau**2, v + meas * tau
    ref = make_filter([50.0])(cmd, qn, vn, c, w, None, STRAIGHT.closest(qn))
    np.testing.assert_allclose(out, ref, atol=1e-9)
    now = make_filter([50.0], config=dataclasses.replace(CFG, lag_s=0.0))(cmd, q, v, c, w, None,
                                                                           STRAIGHT.closest(q), meas)
    np.testing.assert_allclose(now, make_filter([50.0])(cmd, q, v, c, w, None, STRAIGHT.closest(q)), atol=1e-12)
    assert not np.allclose(out, now)
