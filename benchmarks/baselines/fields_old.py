"""Frozen baseline for benchmarks/fields.py: aam_mujoco/guidance/fields.py as of commit c1ee980 (before issue 25 item 3).

Only the corridor import is adapted (``_lateral_axes`` became the public ``lateral_axes``). Not part of the package;
do not edit: it is what the new field is timed against.
"""
# ruff: noqa

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike

from aam_mujoco.guidance.corridor import Corridor, CorridorPoint
from aam_mujoco.guidance.corridor import lateral_axes as _lateral_axes
from aam_mujoco.guidance.geometry import close_pairs

__all__ = [
    "FieldParams", "TARGET_MODES",
    "target_points", "target_potential", "target_gradient",
    "separation_potential", "separation_gradient",
    "communication_potential", "communication_gradient",
    "obstacle_potential", "obstacle_gradient",
    "corridor_potential", "corridor_gradient",
    "ground_potential", "ground_gradient",
    "total_potential", "total_gradient",
    "bypass_acceleration", "damping_acceleration", "reference_speed", "limit_acceleration",
    "acceleration",
]

TARGET_MODES = ("lookahead", "exit")


@dataclass(frozen=True)
class FieldParams:
    """Constants of the composite field. Lengths in m, speeds m/s, accelerations m/s²; see the module docstring."""

    # target field
    target: str = "lookahead"          # "lookahead" (default) | "exit": what q_tar is
    lookahead_m: float = 40.0          # distance of the look-ahead target ahead of the eVTOL along its lane
    c_tar: float = 0.04                # 1/s²: reference stiffness of the target field (k_tar multiplies it)
    # separation field
    d_sep: float = 60.0                # separation field acts for d <= d_sep
    c_sep: float = 20.0                # m²/s²: reference strength (force c_sep/d_sep at d = d_sep)
    sep_floor_m: float = 1.0           # below this distance the separation potential continues linearly
    # communication field (errata 12: acts for d_com <= d <= d_max)
    d_com: float = 150.0
    d_max: float = 400.0
    c_com: float = 0.002               # 1/s²
    # obstacle repulsion (sphere surfaces)
    c_obs: float = 15000.0             # m⁴/s²
    obstacle_range_m: float = 80.0     # δ0: acts for surface distance < δ0
    obstacle_floor_m: float = 2.0      # hard floor of the surface distance
    # bypass (non-conservative: steers round the obstacles ahead, resolves the saddle of a centred sphere)
    c_bypass: float = 3.0              # m/s²: largest bypass acceleration
    bypass_clearance_m: float = 30.0   # aimed miss distance beyond the sphere's surface
    bypass_horizon_s: float = 10.0     # acts on obstacles reached within this time at the current velocity
    bypass_bias: tuple[float, float, float] = (0.0, 0.0, 1.0)   # preferred side for an eVTOL dead on a centre
    bypass_bias_m: float = 10.0        # weight of the bias, as a miss distance in metres
    bypass_centre_weight: float = 0.3  # preference for the side towards the corridor's centreline
    # corridor keeping (barrier in the deviation, zero in the inner tube)
    c_cor: float = 30.0                # m²/s²
    corridor_inner: float = 0.6        # fraction of the radius where the barrier starts
    corridor_cap: float = 0.95         # fraction of the radius beyond which it continues linearly
    # ground
    floor_z: float = 0.0
    c_ground: float = 15000.0          # m⁴/s²
    ground_range_m: float = 40.0
    ground_floor_m: float = 2.0
    # damping towards cruise along the corridor
    v_cruise: float = 33.0
    c_along: float = 1.0               # 1/s
    c_cross: float = 0.45              # 1/s
    brake_decel: float = 1.5           # deceleration of the "exit" mode's speed ramp
    # limits (constraint C4 and the vehicle)
    v_max: float = 42.0
    a_max: float = 3.5
    c_governor: float = 1.0            # 1/s

    def __post_init__(self) -> None:
        if self.target not in TARGET_MODES:
            raise ValueError(f"target: must be one of {', '.join(TARGET_MODES)}, got {self.target!r}")
        bias = tuple(self.bypass_bias)
        if len(bias) != 3 or not all(_is_real(b) for b in bias) or not np.all(np.isfinite(bias)):
            raise ValueError(f"bypass_bias: must be 3 finite numbers, got {self.bypass_bias!r}")
        object.__setattr__(self, "bypass_bias", tuple(float(b) for b in bias))
        for f in fields(self):
            if f.name in ("target", "bypass_bias"):
                continue
            value = getattr(self, f.name)
            if not _is_real(value) or not np.isfinite(value):
                raise ValueError(f"{f.name}: must be a finite number, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        positive = ("lookahead_m", "c_tar", "d_sep", "c_sep", "sep_floor_m", "d_com", "d_max", "obstacle_range_m",
                    "obstacle_floor_m", "bypass_horizon_s", "ground_range_m", "ground_floor_m", "v_cruise",
                    "brake_decel", "v_max", "a_max", "c_governor")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        for name in ("c_com", "c_obs", "c_bypass", "bypass_clearance_m", "bypass_bias_m", "bypass_centre_weight",
                     "c_cor", "c_ground", "c_along", "c_cross"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if self.d_com >= self.d_max:
            raise ValueError(f"d_com: must be < d_max ({self.d_max}), got {self.d_com}")
        if self.sep_floor_m >= self.d_sep:
            raise ValueError(f"sep_floor_m: must be < d_sep ({self.d_sep}), got {self.sep_floor_m}")
        if self.obstacle_floor_m >= self.obstacle_range_m:
            raise ValueError(f"obstacle_floor_m: must be < obstacle_range_m ({self.obstacle_range_m}), "
                             f"got {self.obstacle_floor_m}")
        if self.ground_floor_m >= self.ground_range_m:
            raise ValueError(f"ground_floor_m: must be < ground_range_m ({self.ground_range_m}), "
                             f"got {self.ground_floor_m}")
        if not 0.0 <= self.corridor_inner < self.corridor_cap < 1.0:
            raise ValueError("corridor_inner, corridor_cap: need 0 <= corridor_inner < corridor_cap < 1, got "
                             f"{self.corridor_inner}, {self.corridor_cap}")
        if self.v_cruise > self.v_max:
            raise ValueError(f"v_cruise: must be <= v_max ({self.v_max}), got {self.v_cruise}")


def _is_real(x: object) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


# ---------------------------------------------------------------------------------------------------- helpers
def _gains(gains: ArrayLike, m: int) -> np.ndarray:
    g = np.asarray(gains, dtype=float)
    if g.shape == (3,):
        g = np.broadcast_to(g, (m, 3))
    if g.shape != (m, 3):
        raise ValueError(f"gains: expected shape ({m}, 3) (columns k_tar, k_sep, k_com), got {g.shape}")
    return g


def _obstacles(centres: ArrayLike | None, radii: ArrayLike | None, active: ArrayLike | None
               ) -> tuple[np.ndarray, np.ndarray]:
    if centres is None:
        return np.zeros((0, 3)), np.zeros(0)
    c = np.asarray(centres, dtype=float).reshape(-1, 3)
    r = np.asarray(radii, dtype=float).reshape(-1)
    if r.shape[0] != c.shape[0]:
        raise ValueError(f"obstacles_radii: expected {c.shape[0]} radii (one per centre), got {r.shape[0]}")
    if active is not None:
        mask = np.asarray(active, dtype=bool).reshape(-1)
        if mask.shape[0] != c.shape[0]:
            raise ValueError(f"active: expected {c.shape[0]} flags (one per obstacle), got {mask.shape[0]}")
        c, r = c[mask], r[mask]
    return c, r


def _pairwise(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """diff[i, j] = q_i - q_j (M,M,3) and distances (M,M) with +inf on the diagonal."""
    diff = q[:, None, :] - q[None, :, :]
    d = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    np.fill_diagonal(d, np.inf)
    return diff, d


def _inverse_barrier(x: np.ndarray, x0: float, floor: float, c: float) -> tuple[np.ndarray, np.ndarray]:
    """φ(x) = ½ c (1/x − 1/x0)² for floor <= x < x0, linear below the floor, 0 beyond x0; returns (φ, dφ/dx)."""
    xe = np.maximum(x, floor)
    inv = 1.0 / xe - 1.0 / x0
    phi = 0.5 * c * inv * inv
    dphi = -c * inv / (xe * xe)
    phi = phi + dphi * np.minimum(x - floor, 0.0)     # linear continuation below the floor
    act = x < x0
    return np.where(act, phi, 0.0), np.where(act, dphi, 0.0)


# ---------------------------------------------------------------------------------------------------- target
def target_points(q: ArrayLike, corridor: Corridor, params: FieldParams, lanes: ArrayLike | None = None,
                  closest: CorridorPoint | None = None) -> np.ndarray:
    """q_tar (M,3): look-ahead points on each eVTOL's lane (``target = "lookahead"``) or its exit f_m[N]."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    m = q.shape[0]
    lanes_arr = np.zeros((m, 2)) if lanes is None else np.asarray(lanes, dtype=float).reshape(m, 2)
    if params.target == "exit":
        return corridor.lane_points(np.full(m, corridor.length), lanes_arr)
    cp = corridor.closest(q) if closest is None else closest
    return corridor.lane_points(cp.s + params.lookahead_m, lanes_arr)


def target_potential(q: ArrayLike, gains: ArrayLike, targets: ArrayLike, params: FieldParams) -> np.ndarray:
    """½ k_tar c_tar ‖q − q_tar‖² per eVTOL (M,)."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    g = _gains(gains, q.shape[0])
    e = q - np.asarray(targets, dtype=float).reshape(-1, 3)
    return 0.5 * params.c_tar * g[:, 0] * np.einsum("ik,ik->i", e, e)


def target_gradient(q: ArrayLike, gains: ArrayLike, targets: ArrayLike, params: FieldParams) -> np.ndarray:
    """k_tar c_tar (q − q_tar) (M,3), with q_tar held fixed."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    g = _gains(gains, q.shape[0])
    return (params.c_tar * g[:, 0])[:, None] * (q - np.asarray(targets, dtype=float).reshape(-1, 3))


# ---------------------------------------------------------------------------------------------------- separation
def _sep_terms(d: np.ndarray, params: FieldParams) -> tuple[np.ndarray, np.ndarray]:
    """Per pair (φ/k_sep, dφ/dd /k_sep): ½ c (d_sep/d)² for d <= d_sep, linear below sep_floor_m."""
    de = np.maximum(d, params.sep_floor_m)
    ratio2 = (params.d_sep / de) ** 2
    phi = 0.5 * params.c_sep * ratio2
    dphi = -params.c_sep * ratio2 / de
    phi = phi + dphi * np.minimum(d - params.sep_floor_m, 0.0)
    act = d <= params.d_sep
    return np.where(act, phi, 0.0), np.where(act, dphi, 0.0)


def separation_potential(q: ArrayLike, gains: ArrayLike, params: FieldParams) -> np.ndarray:
    """Σ_{j≠i, d_ij <= d_sep} ½ k_sep c_sep (d_sep/d_ij)² per eVTOL (M,)."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    g = _gains(gains, q.shape[0])
    _, d = _pairwise(q)
    phi, _ = _sep_terms(d, params)
    return g[:, 1] * phi.sum(axis=1)


def separation_gradient(q: ArrayLike, gains: ArrayLike, params: FieldParams) -> np.ndarray:
    """∇_{q_i} of the separation potential (M,3)."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    g = _gains(gains, q.shape[0])
    diff, d = _pairwise(q)
    _, dphi = _sep_terms(d, params)
    return g[:, 1:2] * np.einsum("ij,ijk->ik", dphi / d, diff)


# ---------------------------------------------------------------------------------------------------- communication
def _com_band(d: np.ndarray, params: FieldParams) -> np.ndarray:
    return (d >= params.d_com) & (d <= params.d_max)


def communication_potential(q: ArrayLike, gains: ArrayLike, params: FieldParams) -> np.ndarray:
    """Σ_{j: d_com <= d_ij <= d_max} ½ k_com c_com d_ij² per eVTOL (M,)."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    g = _gains(gains, q.shape[0])
    _, d = _pairwise(q)
    band = _com_band(d, params)
    return 0.5 * params.c_com * g[:, 2] * np.where(band, d * d, 0.0).sum(axis=1)


def communication_gradient(q: ArrayLike, gains: ArrayLike, params: FieldParams) -> np.ndarray:
    """∇_{q_i} of the communication potential (M,3): k_com c_com Σ_band (q_i − q_j)."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    g = _gains(gains, q.shape[0])
    diff, d = _pairwise(q)
    band = _com_band(d, params).astype(float)
    return (params.c_com * g[:, 2])[:, None] * np.einsum("ij,ijk->ik", band, diff)


# ---------------------------------------------------------------------------------------------------- obstacles
def _obstacle_geometry(q: np.ndarray, c: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rel = q[:, None, :] - c[None, :, :]                          # (M,O,3)
    dist = np.sqrt(np.einsum("mok,mok->mo", rel, rel))
    return rel, dist, dist - r[None, :]


def obstacle_potential(q: ArrayLike, obstacles_centres: ArrayLike | None, obstacles_radii: ArrayLike | None,
                       params: FieldParams, active: ArrayLike | None = None) -> np.ndarray:
    """Σ_o ½ c_obs (1/δ − 1/δ0)² over the active spheres, δ = surface distance (M,)."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    c, r = _obstacles(obstacles_centres, obstacles_radii, active)
    if c.shape[0] == 0:
        return np.zeros(q.shape[0])
    _, _, delta = _obstacle_geometry(q, c, r)
    phi, _ = _inverse_barrier(delta, params.obstacle_range_m, params.obstacle_floor_m, params.c_obs)
    return phi.sum(axis=1)


def obstacle_gradient(q: ArrayLike, obstacles_centres: ArrayLike | None, obstacles_radii: ArrayLike | None,
                      params: FieldParams, active: ArrayLike | None = None) -> np.ndarray:
    """∇ of the obstacle potential (M,3)."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    c, r = _obstacles(obstacles_centres, obstacles_radii, active)
    if c.shape[0] == 0:
        return np.zeros((q.shape[0], 3))
    rel, dist, delta = _obstacle_geometry(q, c, r)
    _, dphi = _inverse_barrier(delta, params.obstacle_range_m, params.obstacle_floor_m, params.c_obs)
    return np.einsum("mo,mok->mk", dphi / np.maximum(dist, 1e-12), rel)


# ---------------------------------------------------------------------------------------------------- corridor
def _corridor_terms(dev: np.ndarray, radius: float, params: FieldParams) -> tuple[np.ndarray, np.ndarray]:
    """(φ, dφ/de) of ½ c_cor ((e − e_in)/(R − e))², zero for e <= e_in, linear beyond e_cap."""
    e_in = params.corridor_inner * radius
    e_cap = params.corridor_cap * radius
    ee = np.minimum(dev, e_cap)
    x = np.maximum(ee - e_in, 0.0) / (radius - ee)
    phi = 0.5 * params.c_cor * x * x
    dphi = params.c_cor * x * (radius - e_in) / (radius - ee) ** 2
    return phi + dphi * np.maximum(dev - e_cap, 0.0), dphi


def corridor_potential(q: ArrayLike, corridor: Corridor, params: FieldParams,
                       closest: CorridorPoint | None = None) -> np.ndarray:
    """Corridor-keeping barrier in the deviation (M,); zero inside ``corridor_inner``·radius."""
    cp = corridor.closest(q) if closest is None else closest
    return _corridor_terms(cp.deviation, corridor.radius, params)[0]


def corridor_gradient(q: ArrayLike, corridor: Corridor, params: FieldParams,
                      closest: CorridorPoint | None = None) -> np.ndarray:
    """∇ of the corridor barrier (M,3): dφ/de times the unit offset from the centreline."""
    cp = corridor.closest(q) if closest is None else closest
    _, dphi = _corridor_terms(cp.deviation, corridor.radius, params)
    return (dphi / np.maximum(cp.deviation, 1e-12))[:, None] * cp.offset


# ---------------------------------------------------------------------------------------------------- ground
def ground_potential(q: ArrayLike, params: FieldParams) -> np.ndarray:
    """½ c_ground (1/h − 1/h0)² for the height h = z − floor_z below ground_range_m (M,)."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    return _inverse_barrier(q[:, 2] - params.floor_z, params.ground_range_m, params.ground_floor_m,
                            params.c_ground)[0]


def ground_gradient(q: ArrayLike, params: FieldParams) -> np.ndarray:
    """∇ of the ground barrier (M,3) (vertical)."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    out = np.zeros((q.shape[0], 3))
    out[:, 2] = _inverse_barrier(q[:, 2] - params.floor_z, params.ground_range_m, params.ground_floor_m,
                                 params.c_ground)[1]
    return out


# ---------------------------------------------------------------------------------------------------- totals
def total_potential(q: ArrayLike, gains: ArrayLike, corridor: Corridor, params: FieldParams,
                    obstacles_centres: ArrayLike | None = None, obstacles_radii: ArrayLike | None = None,
                    targets: ArrayLike | None = None, *, lanes: ArrayLike | None = None,
                    active: ArrayLike | None = None) -> np.ndarray:
    """Sum of the conservative terms per eVTOL (M,) (q_tar evaluated at q, as ``acceleration`` does)."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    cp = corridor.closest(q)
    tg = target_points(q, corridor, params, lanes, cp) if targets is None else targets
    return (target_potential(q, gains, tg, params) + separation_potential(q, gains, params)
            + communication_potential(q, gains, params)
            + obstacle_potential(q, obstacles_centres, obstacles_radii, params, active)
            + corridor_potential(q, corridor, params, cp) + ground_potential(q, params))


def total_gradient(q: ArrayLike, gains: ArrayLike, corridor: Corridor, params: FieldParams,
                   obstacles_centres: ArrayLike | None = None, obstacles_radii: ArrayLike | None = None,
                   targets: ArrayLike | None = None, *, lanes: ArrayLike | None = None,
                   active: ArrayLike | None = None) -> np.ndarray:
    """Sum of the conservative gradients (M,3), q_tar held fixed."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    cp = corridor.closest(q)
    tg = target_points(q, corridor, params, lanes, cp) if targets is None else targets
    return (target_gradient(q, gains, tg, params) + separation_gradient(q, gains, params)
            + communication_gradient(q, gains, params)
            + obstacle_gradient(q, obstacles_centres, obstacles_radii, params, active)
            + corridor_gradient(q, corridor, params, cp) + ground_gradient(q, params))


# ---------------------------------------------------------------------------------------------------- non-conservative
def bypass_acceleration(a: ArrayLike, q: ArrayLike, v: ArrayLike, closest: CorridorPoint,
                        obstacles_centres: ArrayLike | None, obstacles_radii: ArrayLike | None, params: FieldParams,
                        active: ArrayLike | None = None) -> np.ndarray:
    """Non-conservative bypass correction (M,3) to add to the acceleration ``a`` (M,3) of the other terms;
    ``closest`` = ``corridor.closest(q)``. See ``_bypass``."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    v = np.asarray(v, dtype=float).reshape(-1, 3)
    c, r = _obstacles(obstacles_centres, obstacles_radii, active)
    out = np.zeros((q.shape[0], 3))
    if c.shape[0] and params.c_bypass > 0.0:
        _bypass(out, np.asarray(a, dtype=float).reshape(-1, 3), q[:, None, :] - c[None, :, :], v, c, r,
                closest.point, params)
    return out


def _bypass(out: np.ndarray, a: np.ndarray, rel: np.ndarray, v: np.ndarray, c: np.ndarray, r: np.ndarray,
            centre_pts: np.ndarray, params: FieldParams) -> None:
    """Collision-cone steering, added into ``out`` (M,3).

    For each obstacle reached within ``bypass_horizon_s`` at the current velocity whose predicted miss distance
    (closest approach of the straight-line path, ``miss``) is short of R + bypass_clearance_m by ``shortfall``, the
    component of the eVTOL's acceleration along its side p̂ is raised to at least
    a_req = min(6·shortfall/τ² + 2·u/τ, c_bypass) (τ: time to the closest approach, at least 1 s; u = v·p̂): the
    minimum-effort command that reaches the aimed miss distance with no sideways velocity left at the closest
    approach (so the eVTOL does not overshoot), faded in over the first quarter of the horizon. The side is
    p = miss + bypass_bias_m·bias⊥ − bypass_centre_weight·(obstacle offset from the centreline)⊥ (⊥: perpendicular
    to the velocity): an eVTOL heading at the centre goes round on the bias side, one already off-centre keeps its
    side, and an obstacle near the corridor wall is preferably passed on its inner side."""
    speed = np.sqrt(np.einsum("mk,mk->m", v, v))
    reach = np.einsum("mok,mk->mo", rel, v)                 # −(distance ahead)·speed
    cand = (reach < 0.0) & (reach > (-params.bypass_horizon_s) * (speed * speed)[:, None])
    if not np.count_nonzero(cand):
        return
    mi, oi = np.nonzero(cand)
    sp = speed[mi]
    vk = v[mi]
    v_hat = vk / sp[:, None]                                            # (K,3)
    al = reach[mi, oi] / sp                                             # along-track position, < 0
    miss = rel[mi, oi] - al[:, None] * v_hat
    shortfall = (r[oi] + params.bypass_clearance_m) - np.sqrt(np.einsum("kj,kj->k", miss, miss))
    if not np.count_nonzero(shortfall > 0.0):
        return
    tau = al / (-sp)
    p = miss + np.multiply(params.bypass_bias_m, params.bypass_bias)
    if params.bypass_centre_weight:
        p -= params.bypass_centre_weight * (c[oi] - centre_pts[mi])
    p -= np.einsum("kj,kj->k", p, v_hat)[:, None] * v_hat              # ⊥ to the velocity (miss already is)
    pn = np.sqrt(np.einsum("kj,kj->k", p, p))
    degenerate = pn < 1e-9
    if np.count_nonzero(degenerate):                                    # no side and no usable bias: use w
        _, w = _lateral_axes(v_hat)
        p[degenerate] = w[degenerate]
        pn[degenerate] = 1.0
    p /= pn[:, None]
    tau_e = np.maximum(tau, 1.0)
    u = np.einsum("kj,kj->k", vk, p)
    a_req = np.minimum((6.0 * shortfall / tau_e + 2.0 * u) / tau_e, params.c_bypass)
    a_req *= np.minimum((params.bypass_horizon_s - tau) * (4.0 / params.bypass_horizon_s), 1.0)
    lift = np.maximum(a_req - np.einsum("kj,kj->k", a[mi], p), 0.0)
    lift[shortfall <= 0.0] = 0.0                                        # the straight path already clears it
    np.add.at(out, mi, lift[:, None] * p)


def reference_speed(s: ArrayLike, corridor_length: float, params: FieldParams) -> np.ndarray:
    """Along-track reference speed (M,): v_cruise, ramped to 0 at the exit in ``"exit"`` mode."""
    s = np.asarray(s, dtype=float)
    if params.target != "exit":
        return np.full(s.shape, params.v_cruise)
    d_brake = params.v_cruise ** 2 / (2.0 * params.brake_decel)
    return params.v_cruise * np.sqrt(np.clip((corridor_length - s) / d_brake, 0.0, 1.0))


def damping_acceleration(v: ArrayLike, tangents: ArrayLike, v_ref: ArrayLike, params: FieldParams,
                         curvature: ArrayLike | None = None) -> np.ndarray:
    """Cruise along the corridor (M,3): −c_along (v·t − v_ref) t − c_cross (v − (v·t) t) + (v·t)² κ, the last
    term (``curvature`` κ (M,3), optional) the centripetal feed-forward that turns with a curved centreline."""
    v = np.asarray(v, dtype=float).reshape(-1, 3)
    t = np.asarray(tangents, dtype=float).reshape(-1, 3)
    vt = np.einsum("mk,mk->m", v, t)
    along = (-params.c_along * (vt - v_ref) + params.c_cross * vt)[:, None] * t
    out = along - params.c_cross * v
    if curvature is not None:
        out += (vt * vt)[:, None] * np.asarray(curvature, dtype=float).reshape(-1, 3)
    return out


def limit_acceleration(a: ArrayLike, v: ArrayLike, params: FieldParams) -> np.ndarray:
    """Speed governor (C4: the component along v is at most c_governor (v_max − |v|)) then ‖a‖ <= a_max (M,3)."""
    a = np.array(a, dtype=float).reshape(-1, 3)
    v = np.asarray(v, dtype=float).reshape(-1, 3)
    _limit(a, v, params)
    return a


def _limit(a: np.ndarray, v: np.ndarray, params: FieldParams) -> None:
    """limit_acceleration in place."""
    speed = np.sqrt(np.einsum("mk,mk->m", v, v))
    a_par = np.einsum("mk,mk->m", a, v) / np.maximum(speed, 1e-9)
    excess = a_par - params.c_governor * (params.v_max - speed)
    if np.count_nonzero(excess > 0.0):
        a -= (np.maximum(excess, 0.0) / np.maximum(speed, 1e-9))[:, None] * v
    norm = np.sqrt(np.einsum("mk,mk->m", a, a))
    over = norm > params.a_max
    if np.count_nonzero(over):
        a *= np.where(over, params.a_max / np.maximum(norm, 1e-12), 1.0)[:, None]


# ---------------------------------------------------------------------------------------------------- acceleration
SPARSE_FROM = 40    # eVTOLs from which, communication term off, separation pairs come from geometry.close_pairs


def _pair_terms(q: np.ndarray, g: np.ndarray, params: FieldParams, nav: np.ndarray, safe: np.ndarray) -> None:
    """Adds −∇ separation to `safe` and −∇ communication to `nav` (M,3), in place. From SPARSE_FROM eVTOLs with
    c_com = 0 or every k_com = 0 (the communication term is then zero) only the pairs within d_sep are formed."""
    m = q.shape[0]
    if m >= SPARSE_FROM and (params.c_com == 0.0 or not np.count_nonzero(g[:, 2])):
        _sparse_separation(q, g, params, safe)
        return
    diff = q[:, None, :] - q[None, :, :]
    d = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    d.flat[:: m + 1] = np.inf
    sep = d <= params.d_sep
    if np.count_nonzero(sep):
        de = np.maximum(d, params.sep_floor_m)
        coef = np.where(sep, (params.c_sep * params.d_sep ** 2) * g[:, 1:2] / (de * de * de * d), 0.0)
        safe += np.einsum("ij,ijk->ik", coef, diff)
    band = (d >= params.d_com) & (d <= params.d_max)
    if np.count_nonzero(band):
        nav -= np.einsum("ij,ijk->ik", band * (params.c_com * g[:, 2:3]), diff)


def _sparse_separation(q: np.ndarray, g: np.ndarray, params: FieldParams, safe: np.ndarray) -> None:
    """−∇ separation over the pairs within d_sep only (the dense path's terms, summed per eVTOL by bincount)."""
    i, j = close_pairs(q, params.d_sep)
    diff = q[i] - q[j]
    d = np.sqrt(np.einsum("pk,pk->p", diff, diff))
    sep = d <= params.d_sep
    i, j, diff, d = i[sep], j[sep], diff[sep], d[sep]
    w = (params.c_sep * params.d_sep ** 2) / (np.maximum(d, params.sep_floor_m) ** 3 * d)
    wi, wj = g[i, 1] * w, g[j, 1] * w                                # (i, j) pulls on i, (j, i) = −diff on j
    m3, k3 = 3 * q.shape[0], np.arange(3)             # bin 3 i + k: each component's pairs in the same order
    safe += (np.bincount((3 * i[:, None] + k3).ravel(), (wi[:, None] * diff).ravel(), m3)
             - np.bincount((3 * j[:, None] + k3).ravel(), (wj[:, None] * diff).ravel(), m3)).reshape(-1, 3)


def acceleration(q: ArrayLike, v: ArrayLike, gains: ArrayLike, corridor: Corridor, params: FieldParams,
                 obstacles_centres: ArrayLike | None = None, obstacles_radii: ArrayLike | None = None,
                 targets: ArrayLike | None = None, *, lanes: ArrayLike | None = None,
                 active: ArrayLike | None = None, closest: CorridorPoint | None = None) -> np.ndarray:
    """The composite field's desired acceleration (M,3) (world frame, excluding gravity).

    ``closest``: ``corridor.closest(q)`` when the caller already has it (it is the costliest part of a call).
    ``lanes`` (M,2): the members' lane offsets (default: all on the centreline); ``active`` (O,) bool: obstacles
    present now (default: all); ``targets`` (M,3) overrides q_tar. With a_nav = −∇(target + communication) +
    damping and a_safe = −∇(separation + obstacle + corridor + ground), the result is
    limit_acceleration(a_nav + bypass_acceleration(a_nav, ...) + a_safe): the bypass may override the navigation
    terms along its side but never the safety terms. Terms that are zero everywhere are skipped."""
    q = np.asarray(q, dtype=float).reshape(-1, 3)
    v = np.asarray(v, dtype=float).reshape(-1, 3)
    m = q.shape[0]
    g = _gains(gains, m)
    cp = corridor.closest(q) if closest is None else closest
    t = cp.tangent
    if targets is None:
        tg = target_points(q, corridor, params, lanes, cp)
    else:
        tg = np.asarray(targets, dtype=float).reshape(m, 3)
    nav = (-params.c_tar * g[:, 0])[:, None] * (q - tg)              # −∇ target
    vt = np.einsum("mk,mk->m", v, t)                                   # damping towards cruise (+ curvature)
    v_ref = params.v_cruise if params.target != "exit" else reference_speed(cp.s, corridor.length, params)
    nav += ((params.c_cross - params.c_along) * vt + params.c_along * v_ref)[:, None] * t
    nav -= params.c_cross * v
    if corridor.corner_radius > 0.0:
        nav += (vt * vt)[:, None] * cp.curvature
    safe = np.zeros((m, 3))
    if m > 1:                                                          # −∇ separation, −∇ communication
        _pair_terms(q, g, params, nav, safe)
    c, r = _obstacles(obstacles_centres, obstacles_radii, active)
    if c.shape[0]:                                                     # −∇ obstacles
        rel = q[:, None, :] - c[None, :, :]
        dist = np.sqrt(np.einsum("mok,mok->mo", rel, rel))
        delta = dist - r
        near = delta < params.obstacle_range_m
        if np.count_nonzero(near):
            de = np.maximum(delta, params.obstacle_floor_m)
            slope = np.where(near, params.c_obs * (1.0 / de - 1.0 / params.obstacle_range_m) / (de * de), 0.0)
            safe += np.einsum("mo,mok->mk", slope / np.maximum(dist, 1e-12), rel)
    dev = cp.deviation                                                 # −∇ corridor
    if np.count_nonzero(dev > params.corridor_inner * corridor.radius):
        _, dphi_c = _corridor_terms(dev, corridor.radius, params)
        safe -= (dphi_c / np.maximum(dev, 1e-12))[:, None] * cp.offset
    h = q[:, 2] - params.floor_z                                       # −∇ ground
    if np.count_nonzero(h < params.ground_range_m):
        safe[:, 2] -= _inverse_barrier(h, params.ground_range_m, params.ground_floor_m, params.c_ground)[1]
    acc = nav + safe
    if c.shape[0] and params.c_bypass > 0.0:                           # bypass (non-conservative)
        _bypass(acc, nav, rel, v, c, r, cp.point, params)
    _limit(acc, v, params)
    return acc
