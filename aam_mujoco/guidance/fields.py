"""Composite potential field (CPF) guidance of an eVTOL platoon: the public face of its compiled math.

Each eVTOL i descends its own potential F_i(q_i; the others held fixed): every ``<term>_potential`` returns F_i (M,)
and every ``<term>_gradient`` ∇_{q_i} F_i (M,3). Gains (M,3) multiply the stiffnesses c_tar, c_sep, c_com of
:class:`FieldParams` (columns k_tar, k_sep, k_com); the obstacle, corridor and ground terms have fixed constants.
The pair terms (separation, communication) sum over one :class:`PairGeometry`, the obstacle term and the bypass
over one :class:`ObstacleGeometry`. Each term is one numba function of :mod:`aam_mujoco.guidance.field_kernel`;
the functions here are thin wrappers over them, and :func:`acceleration` is the kernel's one pass over the eVTOLs
calling the same functions: limit(a_nav + bypass(a_nav) + a_safe) with a_nav = −∇(target + communication) +
damping and a_safe = −∇(separation + obstacle + corridor + ground).

The formulas, their edges and floors, the target modes, the bypass law, the limits and where the pairs come from:
docs/fields.md.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from aam_mujoco.guidance import field_kernel as K
from aam_mujoco.guidance.corridor import Corridor, CorridorPoint, lateral_axes
from aam_mujoco.guidance.geometry import close_pairs, nearest_in_lists, nearest_others, nearest_within

__all__ = [
    "FieldParams", "TARGET_MODES", "MAX_COM_NEIGHBOURS", "PairGeometry", "pair_geometry", "communication_geometry",
    "communication_rows", "field_pairs", "PAIRS_FROM", "ObstacleGeometry",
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
MAX_COM_NEIGHBOURS = 1000   # [fields] com_neighbours at most (the largest platoon has 1000 eVTOLs)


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
    com_neighbours: int = 2            # it acts on each eVTOL's nearest com_neighbours others (0: every other one)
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
        k = self.com_neighbours
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k <= MAX_COM_NEIGHBOURS:
            raise ValueError(f"com_neighbours: must be an integer in 0..{MAX_COM_NEIGHBOURS} (0: every other "
                             f"eVTOL), got {k!r}")
        object.__setattr__(self, "com_neighbours", int(k))
        for f in fields(self):
            if f.name in ("target", "bypass_bias", "com_neighbours"):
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


def _c(a: ArrayLike, dtype: type = np.float64) -> np.ndarray:
    """a as a writeable C-contiguous array (a itself when it is one): the one layout the kernels are compiled for."""
    out = np.ascontiguousarray(a, dtype=dtype)
    return out if out.flags.writeable else out.copy()


def _gains(gains: ArrayLike, m: int) -> np.ndarray:
    g = np.asarray(gains, dtype=float)
    if g.shape == (3,):
        g = np.broadcast_to(g, (m, 3))
    if g.shape != (m, 3):
        raise ValueError(f"gains: expected shape ({m}, 3) (columns k_tar, k_sep, k_com), got {g.shape}")
    return g


def _packed(p: FieldParams) -> np.ndarray:
    """The constants the kernel's loops read, in the order of ``field_kernel.PARAMS``."""
    b = p.bypass_bias
    return np.array([p.c_tar, p.c_sep, p.d_sep, p.sep_floor_m, p.d_com, p.d_max, p.c_com, p.c_obs, p.obstacle_range_m,
                     p.obstacle_floor_m, p.c_bypass, p.bypass_clearance_m, p.bypass_horizon_s, p.bypass_bias_m * b[0],
                     p.bypass_bias_m * b[1], p.bypass_bias_m * b[2], p.bypass_centre_weight, p.c_cor,
                     p.corridor_inner, p.corridor_cap, p.floor_z, p.c_ground, p.ground_range_m, p.ground_floor_m,
                     p.c_along, p.c_cross, p.v_max, p.a_max, p.c_governor])


def _pair_indices(pairs: tuple[ArrayLike, ArrayLike]) -> tuple[np.ndarray, np.ndarray]:
    i, j = _c(np.reshape(pairs[0], -1), np.intp), _c(np.reshape(pairs[1], -1), np.intp)
    if i.shape != j.shape:
        raise ValueError(f"pairs: expected two index arrays of one length, got {i.shape} and {j.shape}")
    return i, j


def _spheres(centres: ArrayLike | None, radii: ArrayLike | None,
             active: ArrayLike | None) -> tuple[np.ndarray, np.ndarray]:
    """The present spheres: centres (O,3) and radii (O,) (``active`` applied; none where ``centres`` is None)."""
    if centres is None:
        return np.zeros((0, 3)), np.zeros(0)
    c = _c(np.asarray(centres, dtype=float).reshape(-1, 3))
    r = _c(np.asarray(radii, dtype=float).reshape(-1))
    if r.shape[0] != c.shape[0]:
        raise ValueError(f"obstacles_radii: expected {c.shape[0]} radii (one per centre), got {r.shape[0]}")
    if active is not None:
        mask = np.asarray(active, dtype=bool).reshape(-1)
        if mask.shape[0] != c.shape[0]:
            raise ValueError(f"active: expected {c.shape[0]} flags (one per obstacle), got {mask.shape[0]}")
        c, r = c[mask], r[mask]
    return c, r


def _fallback_axes(v: np.ndarray) -> np.ndarray:
    """The bypass's side where p vanishes: w of ``corridor.lateral_axes`` at the unit velocities (M,3)."""
    v_hat = v / np.maximum(np.sqrt(np.einsum("mk,mk->m", v, v)), 1e-12)[:, None]
    return _c(lateral_axes(v_hat)[1])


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
    start, neighbours = K.neighbour_rows(*_pair_indices(pairs), m)
    count = np.diff(start)
    k = max(int(count.max()), 1) if m else 1
    index = np.repeat(np.arange(m)[:, None], k, axis=1)               # padding: the eVTOL itself
    index[np.repeat(np.arange(m), count), np.arange(neighbours.size) - np.repeat(start[:-1], count)] = neighbours
    return _rows_geometry(q, index, count)


def communication_rows(q: ArrayLike, params: FieldParams, tree=None) -> np.ndarray | None:
    """(M, k) int: the others the communication term of each eVTOL acts on, its ``com_neighbours`` nearest in
    index order (``geometry.nearest_others``, from the k-d `tree` when given); None where that is every other eVTOL
    (k = 0 or M <= k + 1)."""
    q = _positions(q)
    return None if _com_every(q.shape[0], params) else nearest_others(q, params.com_neighbours, tree)


def _com_every(m: int, params: FieldParams) -> bool:
    """Whether the communication term of M eVTOLs sums over every other one (com_neighbours 0 or >= M - 1)."""
    return params.com_neighbours == 0 or m <= params.com_neighbours + 1


def communication_geometry(q: ArrayLike, params: FieldParams) -> PairGeometry:
    """The rows the communication term sums along: :func:`communication_rows`, or every pair."""
    q = _positions(q)
    rows = communication_rows(q, params)
    if rows is None:
        return pair_geometry(q)
    return _rows_geometry(q, rows, np.full(q.shape[0], rows.shape[1]))


def _rows_geometry(q: np.ndarray, index: np.ndarray, count: np.ndarray) -> PairGeometry:
    """PairGeometry of the rows ``index`` (M,K) whose first ``count`` (M,) entries are neighbours (rest padding)."""
    k = index.shape[1]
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
    c, r = _spheres(centres, radii, active)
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


def _target(q: ArrayLike, gains: ArrayLike, targets: ArrayLike, params: FieldParams) -> tuple[np.ndarray, np.ndarray]:
    q = _c(_positions(q))
    pot, grad = np.empty(q.shape[0]), np.empty(q.shape)
    K.target_rows(q, _c(_positions(targets)), _c(_gains(gains, q.shape[0])[:, 0]), params.c_tar, pot, grad)
    return pot, grad


def target_potential(q: ArrayLike, gains: ArrayLike, targets: ArrayLike, params: FieldParams) -> np.ndarray:
    """½ k_tar c_tar ‖q − q_tar‖² per eVTOL (M,), m²/s²."""
    return _target(q, gains, targets, params)[0]


def target_gradient(q: ArrayLike, gains: ArrayLike, targets: ArrayLike, params: FieldParams) -> np.ndarray:
    """k_tar c_tar (q − q_tar) (M,3), m/s², with q_tar (M,3) held fixed."""
    return _target(q, gains, targets, params)[1]


# ---------------------------------------------------------------------------------------------------- pair terms
def _pair_term(kind: int, q: ArrayLike, gains: ArrayLike, params: FieldParams,
               geometry: PairGeometry | None) -> tuple[np.ndarray, np.ndarray]:
    q = _positions(q)
    if geometry is None:
        geo = pair_geometry(q) if kind == K.SEPARATION else communication_geometry(q, params)
    else:
        geo = geometry
    m = q.shape[0]
    if kind == K.SEPARATION:
        k, consts = _gains(gains, m)[:, 1], (params.c_sep, params.d_sep, params.sep_floor_m)
    else:
        k, consts = _gains(gains, m)[:, 2], (params.c_com, params.d_com, params.d_max)
    pot, grad = np.empty(m), np.empty((m, 3))
    K.pair_rows(_c(geo.offset), _c(geo.distance), _c(k), kind, *consts, pot, grad)
    return pot, grad


def separation_potential(q: ArrayLike, gains: ArrayLike, params: FieldParams,
                         geometry: PairGeometry | None = None) -> np.ndarray:
    """Σ_{j: d_ij <= d_sep} ½ k_sep c_sep (d_sep/d_ij)², linear below sep_floor_m, per eVTOL (M,), m²/s²."""
    return _pair_term(K.SEPARATION, q, gains, params, geometry)[0]


def separation_gradient(q: ArrayLike, gains: ArrayLike, params: FieldParams,
                        geometry: PairGeometry | None = None) -> np.ndarray:
    """∇_{q_i} of the separation potential (M,3), m/s²: −Σ_j k_sep c_sep d_sep² (q_i − q_j) / (max(d, floor)³ d)."""
    return _pair_term(K.SEPARATION, q, gains, params, geometry)[1]


def communication_potential(q: ArrayLike, gains: ArrayLike, params: FieldParams,
                            geometry: PairGeometry | None = None) -> np.ndarray:
    """Σ_{j: d_com <= d_ij <= d_max} ½ k_com c_com d_ij² per eVTOL (M,), m²/s², over its ``com_neighbours``
    nearest others (``geometry`` default: :func:`communication_geometry`)."""
    return _pair_term(K.COMMUNICATION, q, gains, params, geometry)[0]


def communication_gradient(q: ArrayLike, gains: ArrayLike, params: FieldParams,
                           geometry: PairGeometry | None = None) -> np.ndarray:
    """∇_{q_i} of the communication potential (M,3), m/s²: k_com c_com Σ_band (q_i − q_j)."""
    return _pair_term(K.COMMUNICATION, q, gains, params, geometry)[1]


def _communicates(g: np.ndarray, params: FieldParams) -> bool:
    """Whether the communication term is nonzero anywhere (c_com > 0 and some k_com != 0)."""
    return params.c_com != 0.0 and bool(np.count_nonzero(g[:, 2]))


# ---------------------------------------------------------------------------------------------------- obstacles
def _obstacle(q: ArrayLike, centres: ArrayLike | None, radii: ArrayLike | None, params: FieldParams,
              active: ArrayLike | None, geometry: ObstacleGeometry | None) -> tuple[np.ndarray, np.ndarray]:
    q = _c(_positions(q))
    c, r = _spheres(centres, radii, active) if geometry is None else (_c(geometry.centres), _c(geometry.radii))
    pot, grad = np.empty(q.shape[0]), np.empty(q.shape)
    K.obstacle_rows(q, c, r, params.c_obs, params.obstacle_range_m, params.obstacle_floor_m, pot, grad)
    return pot, grad


def obstacle_potential(q: ArrayLike, obstacles_centres: ArrayLike | None, obstacles_radii: ArrayLike | None,
                       params: FieldParams, active: ArrayLike | None = None, *,
                       geometry: ObstacleGeometry | None = None) -> np.ndarray:
    """Σ_o ½ c_obs (1/δ − 1/δ0)² over the present spheres, δ their surface distance, per eVTOL (M,), m²/s²."""
    return _obstacle(q, obstacles_centres, obstacles_radii, params, active, geometry)[0]


def obstacle_gradient(q: ArrayLike, obstacles_centres: ArrayLike | None, obstacles_radii: ArrayLike | None,
                      params: FieldParams, active: ArrayLike | None = None, *,
                      geometry: ObstacleGeometry | None = None) -> np.ndarray:
    """∇ of the obstacle potential (M,3), m/s² (``geometry``: the positions' :func:`obstacle_geometry`)."""
    return _obstacle(q, obstacles_centres, obstacles_radii, params, active, geometry)[1]


# ---------------------------------------------------------------------------------------------------- corridor
def _corridor(q: ArrayLike, corridor: Corridor, params: FieldParams,
              closest: CorridorPoint | None) -> tuple[np.ndarray, np.ndarray]:
    cp = corridor.closest(q) if closest is None else closest
    dev = _c(cp.deviation)
    pot, grad = np.empty(dev.shape[0]), np.empty((dev.shape[0], 3))
    K.corridor_rows(_c(cp.offset), dev, corridor.radius, params.c_cor, params.corridor_inner, params.corridor_cap,
                    pot, grad)
    return pot, grad


def corridor_potential(q: ArrayLike, corridor: Corridor, params: FieldParams,
                       closest: CorridorPoint | None = None) -> np.ndarray:
    """Corridor-keeping barrier in the deviation (M,), m²/s²; zero inside ``corridor_inner``·radius."""
    return _corridor(q, corridor, params, closest)[0]


def corridor_gradient(q: ArrayLike, corridor: Corridor, params: FieldParams,
                      closest: CorridorPoint | None = None) -> np.ndarray:
    """∇ of the corridor barrier (M,3), m/s²: dφ/de times the unit offset from the centreline."""
    return _corridor(q, corridor, params, closest)[1]


# ---------------------------------------------------------------------------------------------------- ground
def _ground(q: ArrayLike, params: FieldParams) -> tuple[np.ndarray, np.ndarray]:
    q = _c(_positions(q))
    pot, grad = np.empty(q.shape[0]), np.empty(q.shape)
    K.ground_rows(q, params.floor_z, params.c_ground, params.ground_range_m, params.ground_floor_m, pot, grad)
    return pot, grad


def ground_potential(q: ArrayLike, params: FieldParams) -> np.ndarray:
    """½ c_ground (1/h − 1/h0)² for the height h = z − floor_z below ground_range_m (M,), m²/s²."""
    return _ground(q, params)[0]


def ground_gradient(q: ArrayLike, params: FieldParams) -> np.ndarray:
    """∇ of the ground barrier (M,3), m/s² (vertical)."""
    return _ground(q, params)[1]


# ---------------------------------------------------------------------------------------------------- totals
def total_potential(q: ArrayLike, gains: ArrayLike, corridor: Corridor, params: FieldParams,
                    obstacles_centres: ArrayLike | None = None, obstacles_radii: ArrayLike | None = None,
                    targets: ArrayLike | None = None, *, lanes: ArrayLike | None = None,
                    active: ArrayLike | None = None) -> np.ndarray:
    """Sum of the conservative terms per eVTOL (M,), m²/s² (q_tar evaluated at q, as ``acceleration`` does)."""
    return _totals(q, gains, corridor, params, obstacles_centres, obstacles_radii, targets, lanes, active)[0]


def total_gradient(q: ArrayLike, gains: ArrayLike, corridor: Corridor, params: FieldParams,
                   obstacles_centres: ArrayLike | None = None, obstacles_radii: ArrayLike | None = None,
                   targets: ArrayLike | None = None, *, lanes: ArrayLike | None = None,
                   active: ArrayLike | None = None) -> np.ndarray:
    """Sum of the conservative gradients (M,3), m/s², q_tar held fixed."""
    return _totals(q, gains, corridor, params, obstacles_centres, obstacles_radii, targets, lanes, active)[1]


def _totals(q: ArrayLike, gains: ArrayLike, corridor: Corridor, params: FieldParams, centres: ArrayLike | None,
            radii: ArrayLike | None, targets: ArrayLike | None, lanes: ArrayLike | None,
            active: ArrayLike | None) -> tuple[np.ndarray, np.ndarray]:
    """(potential (M,), gradient (M,3)) summed over the conservative terms, in the order target, separation,
    communication, obstacle, corridor, ground."""
    q = _positions(q)
    cp = corridor.closest(q)
    tg = target_points(q, corridor, params, lanes, cp) if targets is None else targets
    terms = (_target(q, gains, tg, params), _pair_term(K.SEPARATION, q, gains, params, pair_geometry(q)),
             _pair_term(K.COMMUNICATION, q, gains, params, None), _obstacle(q, centres, radii, params, active, None),
             _corridor(q, corridor, params, cp), _ground(q, params))
    pot, grad = terms[0]
    for p, g in terms[1:]:
        pot, grad = pot + p, grad + g
    return pot, grad


# ---------------------------------------------------------------------------------------------------- non-conservative
def bypass_acceleration(a: ArrayLike, q: ArrayLike, v: ArrayLike, closest: CorridorPoint,
                        obstacles_centres: ArrayLike | None, obstacles_radii: ArrayLike | None, params: FieldParams,
                        active: ArrayLike | None = None, *, geometry: ObstacleGeometry | None = None) -> np.ndarray:
    """Collision-cone correction (M,3), m/s², to add to the acceleration ``a`` (M,3) of the navigation terms
    (docs/fields.md); ``closest`` = ``corridor.closest(q)``."""
    q, v = _c(_positions(q)), _c(_positions(v))
    c, r = (_spheres(obstacles_centres, obstacles_radii, active) if geometry is None
            else (_c(geometry.centres), _c(geometry.radii)))
    out = np.zeros(v.shape)
    if not r.size or params.c_bypass <= 0.0:
        return out
    args = (_c(_positions(a)), q, v, c, r, _c(closest.point))
    prm = _packed(params)
    if not K.bypass_rows(*args, np.zeros((0, 3)), prm, out):
        K.bypass_rows(*args, _fallback_axes(v), prm, out)
    return out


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
    v = _c(_positions(v))
    m = v.shape[0]
    kappa = np.zeros((0, 3)) if curvature is None else _c(_positions(curvature))
    out = np.empty(v.shape)
    K.damping_rows(v, _c(_positions(tangents)), _c(np.broadcast_to(np.asarray(v_ref, dtype=float), (m,))), kappa,
                   params.c_along, params.c_cross, out)
    return out


def limit_acceleration(a: ArrayLike, v: ArrayLike, params: FieldParams) -> np.ndarray:
    """Speed governor (C4: the component along v (M,3) is at most c_governor (v_max − |v|)) then ‖a‖ <= a_max, for
    the accelerations ``a`` (M,3), m/s²; returns a new array."""
    a = np.array(a, dtype=float).reshape(-1, 3)
    K.limit_rows(a, _c(_positions(v)), params.v_max, params.a_max, params.c_governor)
    return a


# ---------------------------------------------------------------------------------------------------- acceleration
PAIRS_FROM = 40     # eVTOLs from which, communication off, only the pairs within d_sep are formed (fewer: every pair)


def _pair_source(q: np.ndarray, g: np.ndarray, params: FieldParams, pairs: tuple[ArrayLike, ArrayLike] | None,
                 tree=None) -> tuple[ArrayLike, ArrayLike] | None:
    """The pairs ``acceleration`` sums over (None: every pair); see :func:`field_pairs`."""
    if q.shape[0] < PAIRS_FROM or (_communicates(g, params) and _com_every(q.shape[0], params)):
        return None
    return close_pairs(q, params.d_sep, tree) if pairs is None else pairs


def field_pairs(q: ArrayLike, gains: ArrayLike, params: FieldParams,
                pairs: tuple[ArrayLike, ArrayLike] | None = None) -> PairGeometry:
    """The pair geometry of the separation term in ``acceleration``: every pair below PAIRS_FROM eVTOLs (cheaper
    than a query) or while the communication term sums over every pair (``com_neighbours`` = 0, or M <= it + 1:
    its band reaches d_max), else the candidate ``pairs`` (i, j) within at least d_sep, by default ``close_pairs``."""
    q = _positions(q)
    return pair_geometry(q, _pair_source(q, _gains(gains, q.shape[0]), params, pairs))


def acceleration(q: ArrayLike, v: ArrayLike, gains: ArrayLike, corridor: Corridor, params: FieldParams,
                 obstacles_centres: ArrayLike | None = None, obstacles_radii: ArrayLike | None = None,
                 targets: ArrayLike | None = None, *, lanes: ArrayLike | None = None,
                 active: ArrayLike | None = None, closest: CorridorPoint | None = None,
                 pairs: tuple[ArrayLike, ArrayLike] | None = None, only_pairs: bool = False, tree=None) -> np.ndarray:
    """The composite field's desired acceleration (M,3), m/s² (world frame, excluding gravity), at positions q and
    velocities v (M,3) for gains (M,3); ``only_pairs``: sum over exactly ``pairs`` (the batched world's pairs
    within each platoon), whatever the platoon size and the communication term (its rows: the ``com_neighbours``
    nearest among each eVTOL's pairs).

    ``closest``: ``corridor.closest(q)`` when the caller has it; ``lanes`` (M,2): lane offsets (default: all on the
    centreline); ``active`` (O,) bool: obstacles present now (default: all); ``targets`` (M,3) overrides q_tar;
    ``pairs`` (i, j): candidate neighbour pairs within at least d_sep (the flight's one query), used from PAIRS_FROM
    eVTOLs unless the communication term sums over every pair (see :func:`field_pairs`); the communication term
    acts on each eVTOL's ``com_neighbours`` nearest others (:func:`communication_rows`); ``tree``: the flight's
    k-d tree of q (``geometry.pair_tree``) for both queries (default: built where needed). The result is
    limit(a_nav + bypass(a_nav) + a_safe), one compiled pass (``field_kernel.field_pass``)."""
    q, v = _c(_positions(q)), _c(_positions(v))
    m = q.shape[0]
    g = _c(_gains(gains, m))
    cp = corridor.closest(q) if closest is None else closest
    tg = target_points(q, corridor, params, lanes, cp) if targets is None else _positions(targets).reshape(m, 3)
    source = pairs if only_pairs else _pair_source(q, g, params, pairs, tree)
    start, neighbours = (np.zeros(0, np.intp),) * 2 if source is None else K.neighbour_rows(*_pair_indices(source), m)
    rows = None
    if _communicates(g, params):
        k = params.com_neighbours
        if not only_pairs:                  # the k nearest among the pairs within d_sep, when they hold them
            rows = None if source is None else nearest_within(q, start, neighbours, params.d_sep, k)
            rows = communication_rows(q, params, tree) if rows is None else rows
        elif k and np.diff(start).max(initial=0) > k:          # the k nearest among the pairs given
            rows = nearest_in_lists(q, start, neighbours, k)
    com_rows = np.zeros((0, 0), np.intp) if rows is None else _c(rows, np.intp)
    args = (q, v, g, _c(tg), _c(cp.point), _c(cp.offset), _c(cp.deviation), _c(cp.tangent),
            _c(cp.curvature) if corridor.corner_radius > 0.0 else np.zeros((0, 3)),
            _c(reference_speed(cp.s, corridor.length, params)), corridor.radius,
            *_spheres(obstacles_centres, obstacles_radii, active), start, neighbours, com_rows)
    out = np.empty((m, 3))
    prm = _packed(params)
    if not K.field_pass(*args, np.zeros((0, 3)), prm, out):
        K.field_pass(*args, _fallback_axes(v), prm, out)
    return out
