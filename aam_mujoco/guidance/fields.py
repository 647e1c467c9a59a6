"""Composite potential field (CPF) guidance of an eVTOL platoon, vectorised over the M eVTOLs.

Each eVTOL i descends its own potential F_i(q_i; the others held fixed): every ``<term>_potential`` returns F_i (M,)
and every ``<term>_gradient`` ∇_{q_i} F_i (M,3). Gains (M,3) multiply the stiffnesses c_tar, c_sep, c_com of
:class:`FieldParams` (columns k_tar, k_sep, k_com); the obstacle, corridor and ground terms have fixed constants.
The pair terms (separation, communication) sum over one :class:`PairGeometry`, the obstacle term and the bypass
over one :class:`ObstacleGeometry`. :func:`acceleration` is composed of these same functions:
limit(a_nav + bypass(a_nav) + a_safe) with a_nav = −∇(target + communication) + damping and
a_safe = −∇(separation + obstacle + corridor + ground).

The formulas, their edges and floors, the target modes, the bypass law, the limits and where the pairs come from:
docs/fields.md.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from aam_mujoco.guidance.corridor import Corridor, CorridorPoint, lateral_axes
from aam_mujoco.guidance.geometry import close_pairs

__all__ = [
    "FieldParams", "TARGET_MODES", "PairGeometry", "pair_geometry", "field_pairs", "PAIRS_FROM", "ObstacleGeometry",
    "obstacle_geometry",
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
def _positions(q: ArrayLike) -> np.ndarray:
    """(M,3) float view of q (q itself when it already is one: the terms are called many times per step)."""
    if type(q) is np.ndarray and q.dtype == np.float64 and q.ndim == 2 and q.shape[1] == 3:
        return q
    return np.asarray(q, dtype=float).reshape(-1, 3)


def _gains(gains: ArrayLike, m: int) -> np.ndarray:
    g = np.asarray(gains, dtype=float)
    if g.shape == (3,):
        g = np.broadcast_to(g, (m, 3))
    if g.shape != (m, 3):
        raise ValueError(f"gains: expected shape ({m}, 3) (columns k_tar, k_sep, k_com), got {g.shape}")
    return g


def _barrier_slope(x: np.ndarray, x0: float, floor: float, c: float) -> np.ndarray:
    """dφ/dx of φ(x) = ½ c (1/x − 1/x0)² (x < x0, else 0), held at its value at the floor below it."""
    xe = np.maximum(x, floor)
    return np.where(x < x0, -c * (1.0 / xe - 1.0 / x0) / (xe * xe), 0.0)


def _barrier_potential(x: np.ndarray, x0: float, floor: float, c: float) -> np.ndarray:
    """φ(x) = ½ c (1/x − 1/x0)² for floor <= x < x0, continued linearly below the floor, 0 beyond x0."""
    xe = np.maximum(x, floor)
    inv = 1.0 / xe - 1.0 / x0
    phi = 0.5 * c * inv * inv + _barrier_slope(x, x0, floor, c) * np.minimum(x - floor, 0.0)
    return np.where(x < x0, phi, 0.0)


# ---------------------------------------------------------------------------------------------------- geometry
class PairGeometry(NamedTuple):
    """Each eVTOL's row of candidate neighbours j: ``offset`` q_i − q_j by component (3,M,K) and ``distance`` (M,K),
    m, +inf where j = i or the slot is padding. Built by :func:`pair_geometry`; the pair terms sum along the rows."""

    offset: np.ndarray
    distance: np.ndarray


def pair_geometry(q: ArrayLike, pairs: tuple[ArrayLike, ArrayLike] | None = None) -> PairGeometry:
    """Rows of every eVTOL (K = M), or of the candidate ``pairs`` (i, j) (P,) each, i < j, each pair once
    (e.g. ``geometry.close_pairs``; K = the largest neighbour count)."""
    q = _positions(q)
    m = q.shape[0]
    if pairs is None:                                                 # component-major: rows of K contiguous
        offset = q.T[:, :, None] - q.T[:, None, :]
        distance = np.sqrt(np.einsum("cij,cij->ij", offset, offset))
        distance.flat[:: m + 1] = np.inf
        return PairGeometry(offset, distance)
    i, j = np.asarray(pairs[0], dtype=np.intp).reshape(-1), np.asarray(pairs[1], dtype=np.intp).reshape(-1)
    if i.shape != j.shape:
        raise ValueError(f"pairs: expected two index arrays of one length, got {i.shape} and {j.shape}")
    src, dst = np.concatenate((i, j)), np.concatenate((j, i))
    order = np.argsort(src.astype(np.int16) if m < 32768 else src, kind="stable")   # 16-bit keys: a radix sort
    src, dst = src[order], dst[order]
    count = np.bincount(src, minlength=m)
    start = np.cumsum(count) - count
    k = int(count.max()) if src.size else 1
    index = np.repeat(np.arange(m)[:, None], k, axis=1)               # padding: the eVTOL itself
    index.ravel()[src * k + np.arange(src.size) - start[src]] = dst
    qt = np.ascontiguousarray(q.T)
    offset = qt[:, :, None] - qt.take(index, axis=1)
    distance = np.sqrt(np.einsum("cmk,cmk->mk", offset, offset))
    distance[np.arange(k) >= count[:, None]] = np.inf
    return PairGeometry(offset, distance)


class ObstacleGeometry(NamedTuple):
    """The present obstacles, ``centres`` (O,3) and ``radii`` (O,), and each eVTOL's ``offset`` q − c (M,O,3),
    centre ``distance`` (M,O) and surface ``clearance`` (M,O), m. Built by :func:`obstacle_geometry`."""

    centres: np.ndarray
    radii: np.ndarray
    offset: np.ndarray
    distance: np.ndarray
    clearance: np.ndarray


def obstacle_geometry(q: ArrayLike, centres: ArrayLike | None, radii: ArrayLike | None,
                      active: ArrayLike | None = None) -> ObstacleGeometry:
    """Offsets of the M positions (M,3) to the spheres ``centres`` (O,3), ``radii`` (O,) flagged ``active`` (O,)
    bool (default: all; ``centres`` None: none)."""
    q = _positions(q)
    if centres is None:
        empty = np.zeros((q.shape[0], 0))
        return ObstacleGeometry(np.zeros((0, 3)), np.zeros(0), np.zeros((q.shape[0], 0, 3)), empty, empty)
    c = np.asarray(centres, dtype=float).reshape(-1, 3)
    r = np.asarray(radii, dtype=float).reshape(-1)
    if r.shape[0] != c.shape[0]:
        raise ValueError(f"obstacles_radii: expected {c.shape[0]} radii (one per centre), got {r.shape[0]}")
    if active is not None:
        mask = np.asarray(active, dtype=bool).reshape(-1)
        if mask.shape[0] != c.shape[0]:
            raise ValueError(f"active: expected {c.shape[0]} flags (one per obstacle), got {mask.shape[0]}")
        c, r = c[mask], r[mask]
    offset = q[:, None, :] - c[None, :, :]
    distance = np.sqrt(np.einsum("mok,mok->mo", offset, offset))
    return ObstacleGeometry(c, r, offset, distance, distance - r)


# ---------------------------------------------------------------------------------------------------- target
def target_points(q: ArrayLike, corridor: Corridor, params: FieldParams, lanes: ArrayLike | None = None,
                  closest: CorridorPoint | None = None) -> np.ndarray:
    """q_tar (M,3): look-ahead points on each eVTOL's lane (``target = "lookahead"``) or its exit f_m[N]."""
    q = _positions(q)
    m = q.shape[0]
    lanes_arr = np.zeros((m, 2)) if lanes is None else np.asarray(lanes, dtype=float).reshape(m, 2)
    if params.target == "exit":
        return corridor.lane_points(np.full(m, corridor.length), lanes_arr)
    cp = corridor.closest(q) if closest is None else closest
    return corridor.lane_points(cp.s + params.lookahead_m, lanes_arr)


def target_potential(q: ArrayLike, gains: ArrayLike, targets: ArrayLike, params: FieldParams) -> np.ndarray:
    """½ k_tar c_tar ‖q − q_tar‖² per eVTOL (M,), m²/s²."""
    q = _positions(q)
    e = q - _positions(targets)
    return 0.5 * params.c_tar * _gains(gains, q.shape[0])[:, 0] * np.einsum("ik,ik->i", e, e)


def target_gradient(q: ArrayLike, gains: ArrayLike, targets: ArrayLike, params: FieldParams) -> np.ndarray:
    """k_tar c_tar (q − q_tar) (M,3), m/s², with q_tar (M,3) held fixed."""
    q = _positions(q)
    return (params.c_tar * _gains(gains, q.shape[0])[:, 0])[:, None] * (q - _positions(targets))


# ---------------------------------------------------------------------------------------------------- pair terms
def separation_potential(q: ArrayLike, gains: ArrayLike, params: FieldParams,
                         geometry: PairGeometry | None = None) -> np.ndarray:
    """Σ_{j: d_ij <= d_sep} ½ k_sep c_sep (d_sep/d_ij)², linear below sep_floor_m, per eVTOL (M,), m²/s²."""
    q = _positions(q)
    d = (pair_geometry(q) if geometry is None else geometry).distance
    de = np.maximum(d, params.sep_floor_m)
    scale = params.c_sep * params.d_sep ** 2
    phi = 0.5 * scale / (de * de) - scale / (de * de * de) * np.minimum(d - params.sep_floor_m, 0.0)
    return _gains(gains, q.shape[0])[:, 1] * np.where(d <= params.d_sep, phi, 0.0).sum(axis=1)


def separation_gradient(q: ArrayLike, gains: ArrayLike, params: FieldParams,
                        geometry: PairGeometry | None = None) -> np.ndarray:
    """∇_{q_i} of the separation potential (M,3), m/s²: −Σ_j k_sep c_sep d_sep² (q_i − q_j) / (max(d, floor)³ d)."""
    q = _positions(q)
    geo = pair_geometry(q) if geometry is None else geometry
    d = geo.distance
    near = d <= params.d_sep
    if not np.count_nonzero(near):
        return np.zeros(q.shape)
    de = np.maximum(d, params.sep_floor_m)
    g = _gains(gains, q.shape[0])
    coef = np.where(near, (-params.c_sep * params.d_sep ** 2) * g[:, 1:2] / (de * de * de * np.maximum(d, 1e-12)),
                    0.0)                                              # (dφ/dd)/d per pair
    return np.einsum("ij,cij->ic", coef, geo.offset)


def _band(d: np.ndarray, params: FieldParams) -> np.ndarray:
    return (d >= params.d_com) & (d <= params.d_max)


def communication_potential(q: ArrayLike, gains: ArrayLike, params: FieldParams,
                            geometry: PairGeometry | None = None) -> np.ndarray:
    """Σ_{j: d_com <= d_ij <= d_max} ½ k_com c_com d_ij² per eVTOL (M,), m²/s²."""
    q = _positions(q)
    d = (pair_geometry(q) if geometry is None else geometry).distance
    band_d2 = np.where(_band(d, params), d * d, 0.0).sum(axis=1)
    return 0.5 * params.c_com * _gains(gains, q.shape[0])[:, 2] * band_d2


def communication_gradient(q: ArrayLike, gains: ArrayLike, params: FieldParams,
                           geometry: PairGeometry | None = None) -> np.ndarray:
    """∇_{q_i} of the communication potential (M,3), m/s²: k_com c_com Σ_band (q_i − q_j)."""
    q = _positions(q)
    if params.c_com == 0.0:
        return np.zeros(q.shape)
    geo = pair_geometry(q) if geometry is None else geometry
    band = _band(geo.distance, params)
    if not np.count_nonzero(band):
        return np.zeros(q.shape)
    return np.einsum("ij,cij->ic", band * (params.c_com * _gains(gains, q.shape[0])[:, 2:3]), geo.offset)


def _communicates(g: np.ndarray, params: FieldParams) -> bool:
    """Whether the communication term is nonzero anywhere (c_com > 0 and some k_com != 0)."""
    return params.c_com != 0.0 and bool(np.count_nonzero(g[:, 2]))


# ---------------------------------------------------------------------------------------------------- obstacles
def obstacle_potential(q: ArrayLike, obstacles_centres: ArrayLike | None, obstacles_radii: ArrayLike | None,
                       params: FieldParams, active: ArrayLike | None = None, *,
                       geometry: ObstacleGeometry | None = None) -> np.ndarray:
    """Σ_o ½ c_obs (1/δ − 1/δ0)² over the present spheres, δ their surface distance, per eVTOL (M,), m²/s²."""
    geo = obstacle_geometry(q, obstacles_centres, obstacles_radii, active) if geometry is None else geometry
    return _barrier_potential(geo.clearance, params.obstacle_range_m, params.obstacle_floor_m,
                              params.c_obs).sum(axis=1)


def obstacle_gradient(q: ArrayLike, obstacles_centres: ArrayLike | None, obstacles_radii: ArrayLike | None,
                      params: FieldParams, active: ArrayLike | None = None, *,
                      geometry: ObstacleGeometry | None = None) -> np.ndarray:
    """∇ of the obstacle potential (M,3), m/s² (``geometry``: the positions' :func:`obstacle_geometry`)."""
    geo = obstacle_geometry(q, obstacles_centres, obstacles_radii, active) if geometry is None else geometry
    if not geo.radii.size or not np.count_nonzero(geo.clearance < params.obstacle_range_m):
        return np.zeros((geo.offset.shape[0], 3))
    dphi = _barrier_slope(geo.clearance, params.obstacle_range_m, params.obstacle_floor_m, params.c_obs)
    return np.einsum("mo,mok->mk", dphi / np.maximum(geo.distance, 1e-12), geo.offset)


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
    """Corridor-keeping barrier in the deviation (M,), m²/s²; zero inside ``corridor_inner``·radius."""
    cp = corridor.closest(q) if closest is None else closest
    return _corridor_terms(cp.deviation, corridor.radius, params)[0]


def corridor_gradient(q: ArrayLike, corridor: Corridor, params: FieldParams,
                      closest: CorridorPoint | None = None) -> np.ndarray:
    """∇ of the corridor barrier (M,3), m/s²: dφ/de times the unit offset from the centreline."""
    cp = corridor.closest(q) if closest is None else closest
    dev = cp.deviation
    if not np.count_nonzero(dev > params.corridor_inner * corridor.radius):
        return np.zeros(cp.offset.shape)
    _, dphi = _corridor_terms(dev, corridor.radius, params)
    return (dphi / np.maximum(dev, 1e-12))[:, None] * cp.offset


# ---------------------------------------------------------------------------------------------------- ground
def ground_potential(q: ArrayLike, params: FieldParams) -> np.ndarray:
    """½ c_ground (1/h − 1/h0)² for the height h = z − floor_z below ground_range_m (M,), m²/s²."""
    q = _positions(q)
    return _barrier_potential(q[:, 2] - params.floor_z, params.ground_range_m, params.ground_floor_m,
                              params.c_ground)


def ground_gradient(q: ArrayLike, params: FieldParams) -> np.ndarray:
    """∇ of the ground barrier (M,3), m/s² (vertical)."""
    q = _positions(q)
    out = np.zeros(q.shape)
    h = q[:, 2] - params.floor_z
    if np.count_nonzero(h < params.ground_range_m):
        out[:, 2] = _barrier_slope(h, params.ground_range_m, params.ground_floor_m, params.c_ground)
    return out


# ---------------------------------------------------------------------------------------------------- totals
def total_potential(q: ArrayLike, gains: ArrayLike, corridor: Corridor, params: FieldParams,
                    obstacles_centres: ArrayLike | None = None, obstacles_radii: ArrayLike | None = None,
                    targets: ArrayLike | None = None, *, lanes: ArrayLike | None = None,
                    active: ArrayLike | None = None) -> np.ndarray:
    """Sum of the conservative terms per eVTOL (M,), m²/s² (q_tar evaluated at q, as ``acceleration`` does)."""
    q = _positions(q)
    cp = corridor.closest(q)
    tg = target_points(q, corridor, params, lanes, cp) if targets is None else targets
    pg = pair_geometry(q)
    return (target_potential(q, gains, tg, params) + separation_potential(q, gains, params, pg)
            + communication_potential(q, gains, params, pg)
            + obstacle_potential(q, obstacles_centres, obstacles_radii, params, active)
            + corridor_potential(q, corridor, params, cp) + ground_potential(q, params))


def total_gradient(q: ArrayLike, gains: ArrayLike, corridor: Corridor, params: FieldParams,
                   obstacles_centres: ArrayLike | None = None, obstacles_radii: ArrayLike | None = None,
                   targets: ArrayLike | None = None, *, lanes: ArrayLike | None = None,
                   active: ArrayLike | None = None) -> np.ndarray:
    """Sum of the conservative gradients (M,3), m/s², q_tar held fixed."""
    q = _positions(q)
    cp = corridor.closest(q)
    tg = target_points(q, corridor, params, lanes, cp) if targets is None else targets
    pg = pair_geometry(q)
    return (target_gradient(q, gains, tg, params) + separation_gradient(q, gains, params, pg)
            + communication_gradient(q, gains, params, pg)
            + obstacle_gradient(q, obstacles_centres, obstacles_radii, params, active)
            + corridor_gradient(q, corridor, params, cp) + ground_gradient(q, params))


# ---------------------------------------------------------------------------------------------------- non-conservative
def bypass_acceleration(a: ArrayLike, q: ArrayLike, v: ArrayLike, closest: CorridorPoint,
                        obstacles_centres: ArrayLike | None, obstacles_radii: ArrayLike | None, params: FieldParams,
                        active: ArrayLike | None = None, *, geometry: ObstacleGeometry | None = None) -> np.ndarray:
    """Collision-cone correction (M,3), m/s², to add to the acceleration ``a`` (M,3) of the navigation terms
    (docs/fields.md); ``closest`` = ``corridor.closest(q)``."""
    v = _positions(v)
    geo = obstacle_geometry(q, obstacles_centres, obstacles_radii, active) if geometry is None else geometry
    acc = np.zeros(v.shape)
    if not geo.radii.size or params.c_bypass <= 0.0:
        return acc
    speed = np.sqrt(np.einsum("mk,mk->m", v, v))
    reach = np.einsum("mok,mk->mo", geo.offset, v)                     # −(distance ahead)·speed, (M,O)
    cand = (reach < 0.0) & (reach > (-params.bypass_horizon_s) * (speed * speed)[:, None])
    if not np.count_nonzero(cand):
        return acc
    sp = np.maximum(speed, 1e-12)[:, None]                            # (M,1); a candidate moves
    v_hat = v / sp
    al = reach / sp                                                   # along-track position, < 0
    miss = geo.offset - al[:, :, None] * v_hat[:, None, :]
    shortfall = (geo.radii + params.bypass_clearance_m) - np.sqrt(np.einsum("mok,mok->mo", miss, miss))
    act = cand & (shortfall > 0.0)                                    # the straight path falls short
    if not np.count_nonzero(act):
        return acc
    tau = al / (-sp)
    p = miss + np.multiply(params.bypass_bias_m, params.bypass_bias)
    if params.bypass_centre_weight:
        p -= params.bypass_centre_weight * (geo.centres[None, :, :] - closest.point[:, None, :])
    p -= np.einsum("mok,mk->mo", p, v_hat)[:, :, None] * v_hat[:, None, :]   # ⊥ to the velocity
    pn = np.sqrt(np.einsum("mok,mok->mo", p, p))
    degenerate = pn < 1e-9
    if np.count_nonzero(degenerate):                                    # no side and no usable bias: use w
        _, w = lateral_axes(v_hat)
        p[degenerate] = np.broadcast_to(w[:, None, :], p.shape)[degenerate]
        pn[degenerate] = 1.0
    p /= pn[:, :, None]
    tau_e = np.maximum(tau, 1.0)
    u = np.einsum("mok,mk->mo", p, v)
    a_req = np.minimum((6.0 * shortfall / tau_e + 2.0 * u) / tau_e, params.c_bypass)
    a_req *= np.minimum((params.bypass_horizon_s - tau) * (4.0 / params.bypass_horizon_s), 1.0)
    lift = np.where(act, np.maximum(a_req - np.einsum("mok,mk->mo", p, _positions(a)), 0.0), 0.0)
    return np.einsum("mo,mok->mk", lift, p)


def reference_speed(s: ArrayLike, corridor_length: float, params: FieldParams) -> np.ndarray:
    """Along-track reference speed (M,), m/s, at arc lengths ``s`` (M,): v_cruise, ramped to 0 at the exit in
    ``"exit"`` mode."""
    s = np.asarray(s, dtype=float)
    if params.target != "exit":
        return np.full(s.shape, params.v_cruise)
    d_brake = params.v_cruise ** 2 / (2.0 * params.brake_decel)
    return params.v_cruise * np.sqrt(np.clip((corridor_length - s) / d_brake, 0.0, 1.0))


def damping_acceleration(v: ArrayLike, tangents: ArrayLike, v_ref: ArrayLike, params: FieldParams,
                         curvature: ArrayLike | None = None) -> np.ndarray:
    """Cruise along the corridor (M,3), m/s²: −c_along (v·t − v_ref) t − c_cross (v − (v·t) t) + (v·t)² κ, at
    velocities v and unit tangents t (M,3), the last term for a ``curvature`` κ (M,3) 1/m given."""
    v = _positions(v)
    t = _positions(tangents)
    vt = np.einsum("mk,mk->m", v, t)
    acc = ((params.c_cross - params.c_along) * vt + params.c_along * np.asarray(v_ref, dtype=float))[:, None] * t
    acc -= params.c_cross * v
    if curvature is not None:
        acc += (vt * vt)[:, None] * _positions(curvature)
    return acc


def limit_acceleration(a: ArrayLike, v: ArrayLike, params: FieldParams) -> np.ndarray:
    """Speed governor (C4: the component along v (M,3) is at most c_governor (v_max − |v|)) then ‖a‖ <= a_max, for
    the accelerations ``a`` (M,3), m/s²; returns a new array."""
    a = np.array(a, dtype=float).reshape(-1, 3)
    _limit(a, _positions(v), params)
    return a


def _limit(a: np.ndarray, v: np.ndarray, params: FieldParams) -> None:
    """limit_acceleration in place."""
    speed = np.sqrt(np.einsum("mk,mk->m", v, v))
    floored = np.maximum(speed, 1e-9)
    excess = np.einsum("mk,mk->m", a, v) / floored - params.c_governor * (params.v_max - speed)
    if np.count_nonzero(excess > 0.0):
        a -= (np.maximum(excess, 0.0) / floored)[:, None] * v
    norm = np.sqrt(np.einsum("mk,mk->m", a, a))
    over = norm > params.a_max
    if np.count_nonzero(over):
        a *= np.where(over, params.a_max / np.maximum(norm, 1e-12), 1.0)[:, None]


# ---------------------------------------------------------------------------------------------------- acceleration
PAIRS_FROM = 40     # eVTOLs from which, communication off, only the pairs within d_sep are formed (fewer: every pair)


def field_pairs(q: ArrayLike, gains: ArrayLike, params: FieldParams,
                pairs: tuple[ArrayLike, ArrayLike] | None = None) -> PairGeometry:
    """The pair geometry ``acceleration`` sums over: every pair while the communication term is on (its band
    reaches d_max) or below PAIRS_FROM eVTOLs (cheaper than a query), else the candidate ``pairs`` (i, j) within at
    least d_sep, by default ``close_pairs``."""
    q = _positions(q)
    if q.shape[0] < PAIRS_FROM or _communicates(_gains(gains, q.shape[0]), params):
        return pair_geometry(q)
    return pair_geometry(q, close_pairs(q, params.d_sep) if pairs is None else pairs)


def acceleration(q: ArrayLike, v: ArrayLike, gains: ArrayLike, corridor: Corridor, params: FieldParams,
                 obstacles_centres: ArrayLike | None = None, obstacles_radii: ArrayLike | None = None,
                 targets: ArrayLike | None = None, *, lanes: ArrayLike | None = None,
                 active: ArrayLike | None = None, closest: CorridorPoint | None = None,
                 pairs: tuple[ArrayLike, ArrayLike] | None = None) -> np.ndarray:
    """The composite field's desired acceleration (M,3), m/s² (world frame, excluding gravity), at positions q and
    velocities v (M,3) for gains (M,3).

    ``closest``: ``corridor.closest(q)`` when the caller has it; ``lanes`` (M,2): lane offsets (default: all on the
    centreline); ``active`` (O,) bool: obstacles present now (default: all); ``targets`` (M,3) overrides q_tar;
    ``pairs`` (i, j): candidate neighbour pairs within at least d_sep (the flight's one query), used from PAIRS_FROM
    eVTOLs while the communication term is off (see :func:`field_pairs`). The result is
    limit(a_nav + bypass(a_nav) + a_safe)."""
    q, v = _positions(q), _positions(v)
    m = q.shape[0]
    g = _gains(gains, m)
    cp = corridor.closest(q) if closest is None else closest
    tg = target_points(q, corridor, params, lanes, cp) if targets is None else _positions(targets).reshape(m, 3)
    nav = damping_acceleration(v, cp.tangent, reference_speed(cp.s, corridor.length, params), params,
                               cp.curvature if corridor.corner_radius > 0.0 else None)
    nav -= target_gradient(q, g, tg, params)
    pg = field_pairs(q, g, params, pairs)
    nav -= communication_gradient(q, g, params, pg)
    grad_safe = separation_gradient(q, g, params, pg)
    obstacles = None if obstacles_centres is None else obstacle_geometry(q, obstacles_centres, obstacles_radii, active)
    if obstacles is not None:
        grad_safe += obstacle_gradient(q, None, None, params, geometry=obstacles)
    grad_safe += corridor_gradient(q, corridor, params, cp)
    grad_safe += ground_gradient(q, params)
    acc = nav - grad_safe
    if obstacles is not None:
        acc += bypass_acceleration(nav, q, v, cp, None, None, params, geometry=obstacles)
    _limit(acc, v, params)
    return acc
