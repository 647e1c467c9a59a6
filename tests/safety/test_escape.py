"""The safety filter's escape check: the look-ahead against a brute-force time loop, a command kept when an escape
exists, and the case the one-step QP cannot solve (a sphere descending onto an eVTOL near the ground) flown as a
closed-loop point mass with and without the check."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aam_mujoco.safety.escape import (
    BACKUP_DIRECTIONS,
    COMMIT_S,
    TOLERANCE_M,
    Threats,
    backup_targets,
    clearances,
    escape,
    trajectory_clearance,
)
from aam_mujoco.safety.filter import SafetyConfig
from tests.safety.test_filter import A_MAX, ABAR, BODY, CFG, SEP, STRAIGHT, filt, make_filter, pointmass


def random_threats(rng: np.random.Generator, O: int, M: int) -> Threats:
    return Threats(centres=rng.uniform(-200, 200, (O, 3)), velocities=rng.uniform(-15, 15, (O, 3)),
                   safe=rng.uniform(20, 70, O), positions=rng.uniform(-200, 200, (M, 3)),
                   evtol_velocities=rng.uniform(-20, 20, (M, 3)), separation=25.0, floor_z=-150.0, ground_pad=9.7)


def brute_clearance(p0, v0, first, target, switch, times, own, th: Threats, neighbours: bool) -> float:
    """The worst clearance of one trajectory, integrated in small steps: `first` until `switch`, then a_max towards
    the velocity `target` until it is reached, then that velocity (no closed form used)."""
    worst = math.inf
    for t in times:
        p = np.array(p0, float)
        v = np.array(v0, float)
        n = 4000
        h = t / n
        for k in range(n):
            if (k + 0.5) * h < switch:
                a = np.asarray(first, float)
            else:
                dv = np.asarray(target, float) - v
                gap = np.linalg.norm(dv)
                a = dv / h if gap <= A_MAX * h else A_MAX * dv / gap
            p = p + v * h + 0.5 * a * h * h
            v = v + a * h
        worst = min(worst, p[2] - th.floor_z - th.ground_pad)
        for c, w, D in zip(th.centres, th.velocities, th.safe, strict=True):
            worst = min(worst, float(np.linalg.norm(p - c - w * t)) - D)
        if neighbours:
            for j, (q, u) in enumerate(zip(th.positions, th.evtol_velocities, strict=True)):
                if j != own:
                    worst = min(worst, float(np.linalg.norm(p - q - u * t)) - th.separation)
    return worst


@pytest.mark.parametrize("neighbours", [True, False])
def test_trajectory_clearance_matches_a_time_loop(neighbours: bool) -> None:
    rng = np.random.default_rng(3)
    th = random_threats(rng, 4, 3)
    own = np.array([0, 2])
    p0, v0 = th.positions[own], th.evtol_velocities[own]
    first = rng.uniform(-3, 3, (2, 3))
    targets = backup_targets(v0, 3.5)[:, rng.choice(105, 5, replace=False)]
    times = np.arange(1, 9) * 0.5                # switch at 1.2 s falls between samples
    got = trajectory_clearance(p0, v0, first, targets, 1.2, times, own, th, A_MAX, neighbours=neighbours)
    assert got.shape == (2, 5)
    for e in range(2):
        for u in range(5):
            want = brute_clearance(p0[e], v0[e], first[e], targets[e, u], 1.2, times, own[e], th, neighbours)
            assert got[e, u] == pytest.approx(want, abs=1e-3)


def test_a_command_with_an_escape_is_kept() -> None:
    """Far from everything, and close to a sphere but with room to turn away: nothing changes."""
    th = Threats(centres=np.array([[300.0, 0.0, 100.0]]), velocities=np.zeros((1, 3)), safe=np.array([60.0]),
                 positions=np.array([[0.0, 0.0, 100.0]]), evtol_velocities=np.array([[20.0, 0.0, 0.0]]),
                 separation=SEP, floor_z=0.0, ground_pad=BODY + CFG.margin_m)
    accel = np.array([[0.5, 0.0, 0.0]])
    idx = escape(accel, th.positions, th.evtol_velocities, np.array([0]), th, a_max=A_MAX, horizon_s=8.0)
    assert idx.size == 0 and np.array_equal(accel, [[0.5, 0.0, 0.0]])
    idx = escape(accel, th.positions, th.evtol_velocities, np.array([0]), th, a_max=A_MAX, horizon_s=0.0)
    assert idx.size == 0


def test_a_command_into_a_wall_of_threats_gets_the_best_backup() -> None:
    """Coasting at 30 m/s towards a sphere 70 m ahead of its safe distance: braking at a_max needs 129 m, so the
    check fails, and the emergency command heads for the best backup velocity of all (samples before the first
    violation, then the worst clearance, checked by brute force over every backup)."""
    th = Threats(centres=np.array([[130.0, 0.0, 100.0]]), velocities=np.zeros((1, 3)), safe=np.array([60.0]),
                 positions=np.array([[0.0, 0.0, 100.0]]), evtol_velocities=np.array([[30.0, 0.0, 0.0]]),
                 separation=SEP, floor_z=0.0, ground_pad=BODY + CFG.margin_m)
    accel = np.zeros((1, 3))
    idx = escape(accel, th.positions, th.evtol_velocities, np.array([0]), th, a_max=A_MAX, horizon_s=8.0)
    assert idx.tolist() == [0]
    assert np.linalg.norm(accel[0]) == pytest.approx(A_MAX)
    times = np.arange(1, 33) * 0.25
    targets = backup_targets(th.evtol_velocities, 3.5)

    def clear_for(u: int) -> tuple[int, float]:
        c = clearances(th.positions, th.evtol_velocities, np.zeros((1, 3)), targets[:, u:u + 1], 0.0, times,
                       np.array([0]), th, A_MAX)[0, 0]
        return int(np.argmax(c < -0.1)) if (c < -0.1).any() else c.size, float(c.min())

    scores = [clear_for(u) for u in range(targets.shape[1])]
    towards = targets[0] - th.evtol_velocities[0]
    heads = A_MAX * towards / np.maximum(np.linalg.norm(towards, axis=1, keepdims=True), 1e-12)
    chosen = [u for u in range(targets.shape[1]) if np.allclose(heads[u], accel[0], atol=1e-9)]
    assert chosen and scores[chosen[0]] == pytest.approx(max(scores))  # the best of all backups (ties: any of them)
    assert scores[chosen[0]] >= clear_for(0) and accel[0, 0] < 0.0   # at least as good as hovering; it brakes


def _descending_sphere(z0: float, vz: float, z_stop: float):
    start, w, t_stop = np.array([0.0, 0.0, z0]), np.array([0.0, 0.0, vz]), (z_stop - z0) / vz

    def obstacles(t: float) -> tuple[np.ndarray, np.ndarray]:
        if t < t_stop:
            return (start + w * t)[None], w[None]
        return np.array([[0.0, 0.0, z_stop]]), np.zeros((1, 3))
    return obstacles


@pytest.mark.parametrize("z0,vz", [(200.0, -10.0), (250.0, -15.0)])
def test_a_sphere_descending_onto_an_evtol_near_the_ground(z0: float, vz: float) -> None:
    """The stress test's pinned case: the ground row and the sphere's row point opposite ways and the one-step QP
    has no sideways gradient, so without the check the vehicle is pressed into the ground; with it, it sidesteps."""
    R = 40.0
    hold = np.array([0.0, 0.0, 15.0])
    def command(q, v):
        return -0.5 * v - 0.2 * (q - hold)
    runs = {}
    for horizon in (0.0, CFG.escape_horizon_s):
        f = make_filter([R], config=dataclasses.replace(CFG, escape_horizon_s=horizon))
        run = pointmass(f, hold, [0.0, 0.0, 0.0], command, seconds=40, obstacles=_descending_sphere(z0, vz, 30.0))
        clearance = np.linalg.norm(run["q"][:, 0] - run["c"][:, 0], axis=1) - R - BODY
        runs[horizon] = (clearance.min(), run["q"][:, 0, 2].min() - BODY, f, run)
    clear, ground, f, run = runs[CFG.escape_horizon_s]
    assert clear > 0.0 and ground > 0.0                    # no contact with the sphere or the ground
    assert f.escapes > 0 and f.fallbacks >= f.escapes
    assert np.linalg.norm(run["a"], axis=2).max() <= A_MAX * (1 + 1e-9)
    assert np.hypot(*run["q"][-1, 0, :2]) > 20.0           # it went sideways
    clear0, ground0, f0, _ = runs[0.0]
    assert min(clear0, ground0) < 0.0 and f0.escapes == 0  # without the check: a contact


def test_escape_horizon_is_validated() -> None:
    with pytest.raises(ValueError, match="escape_horizon_s"):
        SafetyConfig(escape_horizon_s=-1.0)
    with pytest.raises(ValueError, match="escape_horizon_s"):
        SafetyConfig(escape_horizon_s=31.0)


def test_turning_backups_find_the_escape_that_braking_and_held_velocities_miss() -> None:
    """Three spheres (two of them moving) around an eVTOL at 30 m/s: hover and every held velocity (the current
    speed or half of it in each of the 26 directions) fail, but turning by a_max for 2 or 4 s and holding clears
    every sphere (checked by brute-force integration), so the command is kept."""
    th = Threats(centres=np.array([[100.9, 90.1, 245.5], [248.0, -120.6, 142.5], [109.2, -57.2, 178.1]]),
                 velocities=np.array([[-3.9, 14.3, -3.3], [-11.8, -12.2, 9.6], [3.1, 11.4, -14.6]]),
                 safe=np.array([32.7, 33.1, 41.6]), positions=np.array([[0.0, 0.0, 100.0]]),
                 evtol_velocities=np.array([[30.0, 0.0, 0.0]]), separation=SEP, floor_z=0.0, ground_pad=9.7)
    times = np.arange(1, 33) * 0.25
    targets = backup_targets(th.evtol_velocities, A_MAX)
    held = 1 + 2 * len(BACKUP_DIRECTIONS)
    worst = trajectory_clearance(th.positions, th.evtol_velocities, np.zeros((1, 3)), targets, COMMIT_S, times,
                                 np.array([0]), th, A_MAX, neighbours=False)[0]
    assert (worst[:held] < -TOLERANCE_M).all()
    turn = held + int(np.argmax(worst[held:]))
    assert brute_clearance(th.positions[0], th.evtol_velocities[0], np.zeros(3), targets[0, turn], COMMIT_S, times,
                           0, th, neighbours=False) >= 0.0
    accel = np.zeros((1, 3))
    idx = escape(accel, th.positions, th.evtol_velocities, np.array([0]), th, a_max=A_MAX, horizon_s=8.0)
    assert idx.size == 0 and not accel.any()


def _lasts(c: np.ndarray) -> int:
    return int(np.argmax(c < -TOLERANCE_M)) if (c < -TOLERANCE_M).any() else c.size


def test_the_emergency_keeps_clear_of_things_before_neighbours() -> None:
    """Trapped before a sphere (as above) with a hovering neighbour placed on the path of an escape that stays
    clear of the sphere longest: the emergency still takes a backup that stays clear of the sphere longest (the
    neighbour, at constant velocity, is a guess: it takes its share of the separation in the QP), where ranking by
    the clearance of everything first would turn into the sphere sooner."""
    times = np.arange(1, 33) * 0.25
    p, v = np.array([[0.0, 0.0, 100.0]]), np.array([[30.0, 0.0, 0.0]])
    alone = Threats(centres=np.array([[130.0, 0.0, 100.0]]), velocities=np.zeros((1, 3)), safe=np.array([60.0]),
                    positions=p, evtol_velocities=v, separation=SEP, floor_z=0.0, ground_pad=BODY + CFG.margin_m)
    targets = backup_targets(v, A_MAX)
    things = clearances(p, v, np.zeros((1, 3)), targets, 0.0, times, np.array([0]), alone, A_MAX, False)[0]
    lasts = np.array([_lasts(c) for c in things])
    heads = A_MAX * (targets[0] - v[0]) / np.linalg.norm(targets[0] - v[0], axis=1, keepdims=True).clip(1e-12)
    path = p + 2.0 * v + 2.0 * heads[int(np.argmax(lasts))]          # where that backup is at 2 s
    th = dataclasses.replace(alone, positions=np.vstack([p, path]), evtol_velocities=np.vstack([v, np.zeros((1, 3))]))
    everything = clearances(p, v, np.zeros((1, 3)), targets, 0.0, times, np.array([0]), th, A_MAX)[0]
    ranked = np.lexsort((-everything.min(axis=1), -np.array([_lasts(c) for c in everything])))
    assert lasts[ranked[0]] < lasts.max()                           # everything first: towards the sphere sooner
    accel = np.zeros((1, 3))
    idx = escape(accel, p, v, np.array([0]), th, a_max=A_MAX, horizon_s=8.0)
    assert idx.tolist() == [0]
    chosen = [u for u in range(targets.shape[1]) if np.allclose(heads[u], accel[0], atol=1e-9)]
    assert chosen and lasts[chosen[0]] == lasts.max()


def test_an_evtol_close_to_two_obstacles_is_checked_even_when_its_command_holds(monkeypatch) -> None:
    """The check's candidates: an eVTOL braking between two spheres whose barriers h = sqrt(2ā(d − D)) + ḋ are both
    about 2 m/s (below NEAR_OBSTACLE_H) and whose command holds every row; not one as close to one sphere only
    (braking away escapes a single sphere), nor a hovering one far from both."""
    import aam_mujoco.safety.filter as SF

    seen = []

    def recording(accel, q, v, candidates, threats, **kw):
        seen.append(candidates.tolist())
        return escape(accel, q, v, candidates, threats, **kw)

    monkeypatch.setattr(SF, "escape", recording)
    assert SF.NEAR_OBSTACLE_COUNT == 2
    R = 40.0
    D = R + BODY + CFG.margin_m
    gap = 210.0                                    # h = sqrt(2 ā 210) − 30 for a sphere dead ahead
    assert 0.0 < math.sqrt(2.0 * ABAR * gap) - 30.0 < SF.NEAR_OBSTACLE_H
    v = [[30.0, 0.0, 0.0], [0.0, 0.0, 0.0], [30.0, 0.0, 0.0]]
    accel = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    # eVTOL 0 heads between spheres 0 and 1, 0.05 rad either side of its line of flight; eVTOL 2, 1.5 km back,
    # heads for sphere 2 alone; eVTOL 1 hovers 120 m to the side
    q = [[0.0, 0.0, 100.0], [0.0, -120.0, 100.0], [-1500.0, 100.0, 100.0]]
    d, side = (D + gap) * math.cos(0.05), (D + gap) * math.sin(0.05)
    centres = [[d, side, 100.0], [d, -side, 100.0], [-1500.0 + D + gap, 100.0, 100.0]]
    f = make_filter([R, R, R], count=3)
    rows = f.rows(*(np.asarray(x, float) for x in (q, v, centres)), None, None, STRAIGHT.closest(np.asarray(q, float)),
                  cull=False)
    near = rows.values[:, :3] < SF.NEAR_OBSTACLE_H
    assert near.sum(axis=1).tolist() == [2, 0, 1] and (rows.values[:, :3] > 0.0).all()
    out = filt(f, accel, q, v, centres)
    assert f.active == 0 and np.array_equal(out, accel)   # the commands hold every row and have an escape
    assert seen == [[0]]
