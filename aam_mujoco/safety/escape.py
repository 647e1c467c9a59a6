"""The safety filter's escape check: a short look-ahead that the one-step barrier QP cannot make (numpy only).

For the eVTOLs the filter names (the QP changed their command, or they are near the ground or two obstacles),
:func:`escape` asks whether, after flying the filtered command for ``COMMIT_S``, at least one of 105 backup
manoeuvres (a new velocity reached at a_max and held: hover, the current speed or half of it along the 26 directions
of a cube, or the current velocity turned by a_max for each of ``TURN_S``) keeps the obstacles and the ground clear
over the horizon (to within ``TOLERANCE_M``, sampled every ``STEP_S``); an eVTOL for which none does steers at
a_max towards the backup that stays clear longest. Clearances, the ranking of the backups and the designs that were
tried and rejected: docs/safety.md ("Escape check").
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

__all__ = ["COMMIT_S", "STEP_S", "TOLERANCE_M", "TURN_S", "BACKUP_DIRECTIONS", "Threats", "backup_targets",
           "clearances", "trajectory_clearance", "escape"]

COMMIT_S = 0.25     # s: how long a kept command is flown before a backup could take over (guidance + margin)
STEP_S = 0.25       # s: sampling of the look-ahead
MIN_BACKUP_SPEED = 10.0  # m/s: the backups' speed floor (a hovering eVTOL must still be able to sidestep)
TURN_S = (2.0, 4.0)  # s: the turning backups change the velocity by a_max for this long
TOLERANCE_M = 0.1   # m: a kept command may graze D by this much (the QP holds a vehicle pressed on a barrier at h ≈ 0)


def _directions() -> np.ndarray:
    """(26,3): the unit directions of the cube's faces, edges and corners."""
    cube = np.array([d for d in itertools.product((-1.0, 0.0, 1.0), repeat=3) if any(d)])
    return cube / np.linalg.norm(cube, axis=1, keepdims=True)


BACKUP_DIRECTIONS = _directions()


@dataclass(frozen=True)
class Threats:
    """What the look-ahead keeps clear of: obstacles (present and sensed) and eVTOLs at constant velocity, the
    ground."""

    centres: np.ndarray      # (O,3) obstacle centres
    velocities: np.ndarray   # (O,3)
    safe: np.ndarray         # (O,) D_o: radius + body radius + margin
    positions: np.ndarray    # (M,3) every eVTOL
    evtol_velocities: np.ndarray  # (M,3)
    separation: float        # D_sep: safety separation + margin
    floor_z: float
    ground_pad: float        # body radius + margin


def backup_targets(v: np.ndarray, a_max: float) -> np.ndarray:
    """(E,U,3) backup velocities of E eVTOLs flying at v (E,3): hover (0), then the current speed (at least
    ``MIN_BACKUP_SPEED``) and half of it along each of the 26 directions, then v turned by a_max for each of
    ``TURN_S`` along each direction."""
    speed = np.maximum(np.sqrt((v * v).sum(axis=1)), MIN_BACKUP_SPEED)[:, None, None]
    dirs = BACKUP_DIRECTIONS[None]
    turns = [v[:, None, :] + (a_max * t) * dirs for t in TURN_S]
    return np.concatenate([np.zeros((v.shape[0], 1, 3)), speed * dirs, 0.5 * speed * dirs, *turns], axis=1)


def _towards(v: np.ndarray, w: np.ndarray, a_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The acceleration (…,3) of magnitude a_max from velocity v towards w, and the time (…) it takes."""
    dv = w - v
    n = np.sqrt((dv * dv).sum(axis=-1))
    return dv * (a_max / np.maximum(n, 1e-12))[..., None], n / a_max


def trajectory_clearance(p0: np.ndarray, v0: np.ndarray, first: np.ndarray, targets: np.ndarray, switch_s: float,
                         times: np.ndarray, own: np.ndarray, threats: Threats, a_max: float,
                         neighbours: bool = True) -> np.ndarray:
    """Worst clearance (E,U) over `times` (N,) of the trajectories of E eVTOLs (indices `own` (E,) into the
    fleet) from p0, v0 (E,3): acceleration `first` (E,3) until `switch_s`, then a_max towards the backup velocity
    `targets` (E,U,3) and that velocity once reached (one trajectory per target); the other eVTOLs count only when
    `neighbours`."""
    return clearances(p0, v0, first, targets, switch_s, times, own, threats, a_max, neighbours).min(axis=-1)


def clearances(p0: np.ndarray, v0: np.ndarray, first: np.ndarray, targets: np.ndarray, switch_s: float,
               times: np.ndarray, own: np.ndarray, threats: Threats, a_max: float,
               neighbours: bool = True) -> np.ndarray:
    """The clearance (E,U,N) at each of `times` (ascending) of the trajectories of `trajectory_clearance`."""
    ps = p0 + v0 * switch_s + (0.5 * switch_s * switch_s) * first                     # state at the switch
    vs = v0 + switch_s * first
    a, T = _towards(vs[:, None, :], targets, a_max)                                   # (E,U,3), (E,U)
    tau = np.maximum(times - switch_s, 0.0)[None, None, :]
    ta = np.minimum(tau, T[:, :, None])[..., None]                                     # (E,U,N,1)
    tc = np.maximum(tau - T[:, :, None], 0.0)[..., None]
    p = (ps[:, None, None, :] + vs[:, None, None, :] * ta + 0.5 * a[:, :, None, :] * ta * ta
         + targets[:, :, None, :] * tc)                                               # (E,U,N,3)
    k = int(np.searchsorted(times, switch_s, side="right"))                           # samples before the switch
    if k:
        t = times[None, :k, None]
        p[:, :, :k] = (p0[:, None, :] + v0[:, None, :] * t + 0.5 * first[:, None, :] * t * t)[:, None]
    worst = p[..., 2] - threats.floor_z - threats.ground_pad                          # (E,U,N)
    if threats.safe.size:
        c = threats.centres[:, None, :] + threats.velocities[:, None, :] * times[None, :, None]     # (O,N,3)
        d = np.sqrt(((p[:, :, :, None, :] - np.swapaxes(c, 0, 1)[None, None]) ** 2).sum(axis=-1))  # (E,U,N,O)
        worst = np.minimum(worst, (d - threats.safe).min(axis=-1))
    M = threats.positions.shape[0]
    if neighbours and M > 1:
        q = threats.positions[:, None, :] + threats.evtol_velocities[:, None, :] * times[None, :, None]  # (M,N,3)
        d = np.sqrt(((p[:, :, :, None, :] - np.swapaxes(q, 0, 1)[None, None]) ** 2).sum(axis=-1))     # (E,U,N,M)
        d[np.arange(own.size), :, :, own] = np.inf
        worst = np.minimum(worst, d.min(axis=-1) - threats.separation)
    return worst


def _lasts(clearance: np.ndarray) -> np.ndarray:
    """(…) the number of samples of `clearance` (…,N) before the first one below ``-TOLERANCE_M`` (N: none)."""
    clear = clearance >= -TOLERANCE_M
    return np.where(clear.all(axis=-1), clear.shape[-1], np.argmin(clear, axis=-1))


def escape(accel: np.ndarray, q: np.ndarray, v: np.ndarray, candidates: np.ndarray, threats: Threats, *,
           a_max: float, horizon_s: float) -> np.ndarray:
    """Indices (of `candidates`, eVTOL indices) whose filtered `accel` (M,3) fails the escape check, and writes
    their emergency command (a_max towards the best backup velocity, from now) into `accel` in place. q, v (M,3):
    the state the rows were taken at."""
    if candidates.size == 0 or horizon_s <= 0.0:
        return candidates[:0]
    times = np.arange(1, int(round(horizon_s / STEP_S)) + 1) * STEP_S
    p0, v0, a0 = q[candidates], v[candidates], accel[candidates]
    hover = trajectory_clearance(p0, v0, a0, np.zeros((candidates.size, 1, 3)), COMMIT_S, times, candidates,
                                 threats, a_max, neighbours=False)[:, 0]
    fail = hover < -TOLERANCE_M                    # hover first: it is the usual escape, and one is enough
    if not fail.any():
        return candidates[:0]
    targets = backup_targets(v0[fail], a_max)
    rest = trajectory_clearance(p0[fail], v0[fail], a0[fail], targets[:, 1:], COMMIT_S, times, candidates[fail],
                                threats, a_max, neighbours=False)
    keep = rest.max(axis=1) >= -TOLERANCE_M
    fail[fail] = ~keep
    if not fail.any():
        return candidates[:0]
    idx = candidates[fail]
    v0, targets = v0[fail], targets[~keep]
    none = np.zeros((idx.size, 3))                                                    # from now: no commit
    things = clearances(p0[fail], v0, none, targets, 0.0, times, idx, threats, a_max, neighbours=False)  # (F,U,N)
    now = clearances(p0[fail], v0, none, targets, 0.0, times, idx, threats, a_max)
    lasts_things, lasts = _lasts(things), _lasts(now)
    first, _ = _towards(v0[:, None, :], targets, a_max)                                # (F,U,3)
    closeness = np.sqrt(((first - a0[fail][:, None, :]) ** 2).sum(axis=-1))
    score = now.min(axis=-1) - 1e-3 * closeness
    best = np.lexsort((-score, -lasts, -lasts_things), axis=-1)[:, 0]
    accel[idx] = first[np.arange(idx.size), best]
    return idx
