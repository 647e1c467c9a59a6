"""The composite field's compiled math (numba): one function per term, the loops of its public wrappers, one pass.

Each ``*_term`` gives one eVTOL's (potential, coefficient of its gradient along an offset) for one pair, obstacle,
the corridor or the ground; :func:`damping`, :func:`bypass_evtol` and :func:`limit` are the non-conservative laws.
``guidance.fields``' public ``*_potential`` / ``*_gradient`` functions run them through the ``*_rows`` loops, and
:func:`field_pass` is ``fields.acceleration``: one loop over the eVTOLs calling the same functions. Constants reach
the loops packed in one array (indices: :data:`PARAMS`). The formulas: docs/fields.md; compiled on first use and
cached, IEEE division (see :mod:`aam_mujoco.util.jit`).
"""

from __future__ import annotations

import math

import numpy as np

from aam_mujoco.util.jit import compiled, nan_max, nan_min

__all__ = ["PARAMS", "SEPARATION", "COMMUNICATION", "barrier", "target_term", "separation_term",
           "communication_term", "obstacle_term", "corridor_term", "damping", "bypass_term", "bypass_evtol", "limit",
           "obstacle_evtol", "pair_sums", "navigation", "target_rows", "pair_rows", "obstacle_rows", "corridor_rows",
           "ground_rows", "bypass_rows", "damping_rows", "limit_rows", "neighbour_rows", "field_pass"]

# the packed constants (``fields._packed``): FieldParams' names, the bias as the vector bypass_bias_m · bypass_bias
PARAMS = ("c_tar", "c_sep", "d_sep", "sep_floor_m", "d_com", "d_max", "c_com", "c_obs", "obstacle_range_m",
          "obstacle_floor_m", "c_bypass", "bypass_clearance_m", "bypass_horizon_s", "bias_x", "bias_y", "bias_z",
          "bypass_centre_weight", "c_cor", "corridor_inner", "corridor_cap", "floor_z", "c_ground", "ground_range_m",
          "ground_floor_m", "c_along", "c_cross", "v_max", "a_max", "c_governor")
(C_TAR, C_SEP, D_SEP, SEP_FLOOR, D_COM, D_MAX, C_COM, C_OBS, OBS_RANGE, OBS_FLOOR, C_BYPASS, BYP_CLEAR, BYP_HORIZON,
 BIAS_X, BIAS_Y, BIAS_Z, CENTRE_W, C_COR, COR_INNER, COR_CAP, FLOOR_Z, C_GROUND, GROUND_RANGE, GROUND_FLOOR, C_ALONG,
 C_CROSS, V_MAX, A_MAX, C_GOV) = range(len(PARAMS))
SEPARATION, COMMUNICATION = 0, 1      # pair_rows' kinds


# ---------------------------------------------------------------------------------------------------- terms
@compiled()
def barrier(x: float, x0: float, floor: float, c: float) -> tuple[float, float]:
    """(φ, dφ/dx) of φ(x) = ½ c (1/x − 1/x0)² for floor <= x < x0, continued linearly below the floor, 0 beyond x0."""
    if not x < x0:
        return 0.0, 0.0
    xe = nan_max(x, floor)
    inv = 1.0 / xe - 1.0 / x0
    slope = -c * inv / (xe * xe)
    return 0.5 * c * inv * inv + slope * nan_min(x - floor, 0.0), slope


@compiled()
def target_term(k: float, c_tar: float, ex: float, ey: float, ez: float) -> tuple[float, float]:
    """(½ k c_tar ‖e‖², k c_tar) for the offset e = q − q_tar (m): the gradient is the coefficient times e."""
    return 0.5 * c_tar * k * ((ex * ex + ey * ey) + ez * ez), c_tar * k


@compiled()
def separation_term(d: float, k: float, c_sep: float, d_sep: float, floor: float) -> tuple[float, float]:
    """(k ½ c_sep (d_sep/d)², linear below the floor, and k (dφ/dd)/d) of one pair d (m) apart, 0 beyond d_sep
    (the gradient on i is the coefficient times q_i − q_j)."""
    if not d <= d_sep:
        return 0.0, 0.0
    de = nan_max(d, floor)
    scale = c_sep * (d_sep * d_sep)
    de3 = de * de * de
    phi = 0.5 * scale / (de * de) - scale / de3 * nan_min(d - floor, 0.0)
    return k * phi, -scale * k / (de3 * nan_max(d, 1e-12))


@compiled()
def communication_term(d: float, k: float, c_com: float, d_com: float, d_max: float) -> tuple[float, float]:
    """(½ k c_com d², k c_com) of one pair d (m) apart in the band d_com <= d <= d_max, else (0, 0)."""
    if not (d >= d_com and d <= d_max):
        return 0.0, 0.0
    return 0.5 * c_com * k * (d * d), c_com * k


@compiled()
def obstacle_term(distance: float, radius: float, c_obs: float, x0: float, floor: float) -> tuple[float, float]:
    """(φ, (dφ/dδ)/distance) of a sphere whose centre is ``distance`` (m) away, δ = distance − radius: the gradient
    is the coefficient times q − centre."""
    phi, slope = barrier(distance - radius, x0, floor, c_obs)
    return phi, slope / nan_max(distance, 1e-12)


@compiled()
def corridor_term(dev: float, radius: float, c_cor: float, inner: float, cap: float) -> tuple[float, float]:
    """(½ c_cor ((e − e_in)/(R − e))², linear beyond e_cap, and (dφ/de)/e) at the deviation e (m): the gradient is
    the coefficient times the offset from the centreline."""
    e_in = inner * radius
    e_cap = cap * radius
    ee = nan_min(dev, e_cap)
    x = nan_max(ee - e_in, 0.0) / (radius - ee)
    rest = radius - ee
    slope = c_cor * x * (radius - e_in) / (rest * rest)
    return 0.5 * c_cor * x * x + slope * nan_max(dev - e_cap, 0.0), slope / nan_max(dev, 1e-12)


@compiled()
def damping(vx: float, vy: float, vz: float, tx: float, ty: float, tz: float, v_ref: float, kx: float, ky: float,
            kz: float, c_along: float, c_cross: float) -> tuple[float, float, float]:
    """−c_along (v·t − v_ref) t − c_cross (v − (v·t) t) + (v·t)² κ (m/s²) at the velocity v, unit tangent t and
    curvature κ (1/m; zeros for none)."""
    vt = (vx * tx + vy * ty) + vz * tz
    f = (c_cross - c_along) * vt + c_along * v_ref
    vt2 = vt * vt
    return (f * tx - c_cross * vx + vt2 * kx, f * ty - c_cross * vy + vt2 * ky, f * tz - c_cross * vz + vt2 * kz)


@compiled()
def limit(ax: float, ay: float, az: float, vx: float, vy: float, vz: float, v_max: float, a_max: float,
          c_gov: float) -> tuple[float, float, float]:
    """The speed governor (component along v at most c_gov (v_max − |v|)), then ‖a‖ <= a_max, of one a (m/s²)."""
    speed = math.sqrt((vx * vx + vy * vy) + vz * vz)
    floored = nan_max(speed, 1e-9)
    excess = ((ax * vx + ay * vy) + az * vz) / floored - c_gov * (v_max - speed)
    if excess > 0.0:
        f = excess / floored
        ax, ay, az = ax - f * vx, ay - f * vy, az - f * vz
    norm = math.sqrt((ax * ax + ay * ay) + az * az)
    if norm > a_max:
        s = a_max / nan_max(norm, 1e-12)
        ax, ay, az = ax * s, ay * s, az * s
    return ax, ay, az


@compiled()
def bypass_term(ox: float, oy: float, oz: float, radius: float, sx: float, sy: float, sz: float, vx: float, vy: float,
                vz: float, ax: float, ay: float, az: float, wx: float, wy: float, wz: float, has_w: bool,
                prm: np.ndarray) -> tuple[float, float, float, float, bool]:
    """(lift, p̂) of one sphere at the offset o = q − centre (m), s its centre's offset from the corridor point, for
    the velocity v and acceleration a: the bypass adds lift · p̂ (m/s²); lift 0 where the sphere needs none. The
    bool is False where p vanishes and no fallback axis w is given (``has_w`` False)."""
    speed = math.sqrt((vx * vx + vy * vy) + vz * vz)
    reach = (ox * vx + oy * vy) + oz * vz                            # −(distance ahead)·speed
    horizon = prm[BYP_HORIZON]
    if not (reach < 0.0 and reach > -horizon * (speed * speed)):
        return 0.0, 0.0, 0.0, 0.0, True
    sp = nan_max(speed, 1e-12)
    hx, hy, hz = vx / sp, vy / sp, vz / sp
    al = reach / sp                                                  # along-track position, < 0
    mx, my, mz = ox - al * hx, oy - al * hy, oz - al * hz            # miss vector
    shortfall = (radius + prm[BYP_CLEAR]) - math.sqrt((mx * mx + my * my) + mz * mz)
    if not shortfall > 0.0:
        return 0.0, 0.0, 0.0, 0.0, True
    px, py, pz = mx + prm[BIAS_X], my + prm[BIAS_Y], mz + prm[BIAS_Z]
    cw = prm[CENTRE_W]
    if cw != 0.0:
        px, py, pz = px - cw * sx, py - cw * sy, pz - cw * sz
    pv = (px * hx + py * hy) + pz * hz
    px, py, pz = px - pv * hx, py - pv * hy, pz - pv * hz            # ⊥ to the velocity
    pn = math.sqrt((px * px + py * py) + pz * pz)
    if pn < 1e-9:
        if not has_w:
            return 0.0, 0.0, 0.0, 0.0, False
        px, py, pz, pn = wx, wy, wz, 1.0
    px, py, pz = px / pn, py / pn, pz / pn
    tau = al / -sp
    tau_e = nan_max(tau, 1.0)
    u = (px * vx + py * vy) + pz * vz
    a_req = nan_min((6.0 * shortfall / tau_e + 2.0 * u) / tau_e, prm[C_BYPASS])
    a_req *= nan_min((horizon - tau) * (4.0 / horizon), 1.0)
    return nan_max(a_req - ((px * ax + py * ay) + pz * az), 0.0), px, py, pz, True


@compiled()
def bypass_evtol(i: int, ax: float, ay: float, az: float, q: np.ndarray, v: np.ndarray, centres: np.ndarray,
                 radii: np.ndarray, points: np.ndarray, w: np.ndarray,
                 prm: np.ndarray) -> tuple[float, float, float, bool]:
    """Σ_o lift_o p̂_o (m/s²) of eVTOL i at acceleration a over the spheres ``centres`` (O,3), ``radii`` (O,), its
    corridor point ``points[i]``; ``w`` (M,3) fallback axes or (0,3): then False where one is needed."""
    bx = by = bz = 0.0
    if prm[C_BYPASS] <= 0.0:
        return bx, by, bz, True
    has_w = w.shape[0] > 0
    wx, wy, wz = (w[i, 0], w[i, 1], w[i, 2]) if has_w else (0.0, 0.0, 0.0)
    for o in range(centres.shape[0]):
        lift, px, py, pz, ok = bypass_term(
            q[i, 0] - centres[o, 0], q[i, 1] - centres[o, 1], q[i, 2] - centres[o, 2], radii[o],
            centres[o, 0] - points[i, 0], centres[o, 1] - points[i, 1], centres[o, 2] - points[i, 2],
            v[i, 0], v[i, 1], v[i, 2], ax, ay, az, wx, wy, wz, has_w, prm)
        if not ok:
            return bx, by, bz, False
        bx, by, bz = bx + lift * px, by + lift * py, bz + lift * pz
    return bx, by, bz, True


@compiled()
def obstacle_evtol(i: int, q: np.ndarray, centres: np.ndarray, radii: np.ndarray, c_obs: float, x0: float,
                   floor: float) -> tuple[float, float, float, float]:
    """(Σ_o φ_o, ∇ Σ_o φ_o (3 floats)) of eVTOL i (q (M,3) m) over the spheres ``centres`` (O,3), ``radii`` (O,)."""
    phi = gx = gy = gz = 0.0
    for o in range(centres.shape[0]):
        ox, oy, oz = q[i, 0] - centres[o, 0], q[i, 1] - centres[o, 1], q[i, 2] - centres[o, 2]
        f, c = obstacle_term(math.sqrt((ox * ox + oy * oy) + oz * oz), radii[o], c_obs, x0, floor)
        phi, gx, gy, gz = phi + f, gx + c * ox, gy + c * oy, gz + c * oz
    return phi, gx, gy, gz


@compiled()
def pair_sums(i: int, q: np.ndarray, start: np.ndarray, neighbours: np.ndarray, com_rows: np.ndarray, k_sep: float,
              k_com: float, prm: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """The separation and communication gradients (3 floats each, m/s²) on eVTOL i over its neighbours
    ``neighbours[start[i]:start[i + 1]]`` (:func:`neighbour_rows`), or over every other eVTOL where start is empty;
    the communication term over ``com_rows[i]`` instead where com_rows (M,k) has rows."""
    sx = sy = sz = cx = cy = cz = 0.0
    every = start.shape[0] == 0
    n = q.shape[0] if every else start[i + 1] - start[i]
    apart = com_rows.shape[0] > 0
    talk = prm[C_COM] != 0.0 and not apart
    for s in range(n):
        j = s if every else neighbours[start[i] + s]
        if j == i:
            continue
        ox, oy, oz = q[i, 0] - q[j, 0], q[i, 1] - q[j, 1], q[i, 2] - q[j, 2]
        d = math.sqrt((ox * ox + oy * oy) + oz * oz)
        _, c = separation_term(d, k_sep, prm[C_SEP], prm[D_SEP], prm[SEP_FLOOR])
        sx, sy, sz = sx + c * ox, sy + c * oy, sz + c * oz
        if talk:
            _, c = communication_term(d, k_com, prm[C_COM], prm[D_COM], prm[D_MAX])
            cx, cy, cz = cx + c * ox, cy + c * oy, cz + c * oz
    if apart and prm[C_COM] != 0.0:
        for s in range(com_rows.shape[1]):
            j = com_rows[i, s]
            ox, oy, oz = q[i, 0] - q[j, 0], q[i, 1] - q[j, 1], q[i, 2] - q[j, 2]
            _, c = communication_term(math.sqrt((ox * ox + oy * oy) + oz * oz), k_com, prm[C_COM], prm[D_COM],
                                      prm[D_MAX])
            cx, cy, cz = cx + c * ox, cy + c * oy, cz + c * oz
    return sx, sy, sz, cx, cy, cz


# --------------------------------------------------------------------------------- the wrappers' loops
@compiled(nogil=True)
def target_rows(q: np.ndarray, targets: np.ndarray, k: np.ndarray, c_tar: float, pot: np.ndarray,
                grad: np.ndarray) -> None:
    """target_term of every eVTOL (q, targets (M,3), gains k (M,)) into pot (M,) and grad (M,3)."""
    for i in range(q.shape[0]):
        ex, ey, ez = q[i, 0] - targets[i, 0], q[i, 1] - targets[i, 1], q[i, 2] - targets[i, 2]
        pot[i], c = target_term(k[i], c_tar, ex, ey, ez)
        grad[i, 0], grad[i, 1], grad[i, 2] = c * ex, c * ey, c * ez


@compiled(nogil=True)
def pair_rows(offset: np.ndarray, distance: np.ndarray, k: np.ndarray, kind: int, p0: float, p1: float, p2: float,
              pot: np.ndarray, grad: np.ndarray) -> None:
    """separation_term (kind SEPARATION: c_sep, d_sep, floor) or communication_term (COMMUNICATION: c_com, d_com,
    d_max) summed along each row of offsets (3,M,K) and distances (M,K), gains k (M,), into pot (M,), grad (M,3)."""
    for i in range(distance.shape[0]):
        phi = gx = gy = gz = 0.0
        for s in range(distance.shape[1]):
            if kind == SEPARATION:
                f, c = separation_term(distance[i, s], k[i], p0, p1, p2)
            else:
                f, c = communication_term(distance[i, s], k[i], p0, p1, p2)
            phi, gx, gy, gz = phi + f, gx + c * offset[0, i, s], gy + c * offset[1, i, s], gz + c * offset[2, i, s]
        pot[i], grad[i, 0], grad[i, 1], grad[i, 2] = phi, gx, gy, gz


@compiled(nogil=True)
def obstacle_rows(q: np.ndarray, centres: np.ndarray, radii: np.ndarray, c_obs: float, x0: float, floor: float,
                  pot: np.ndarray, grad: np.ndarray) -> None:
    """obstacle_evtol of every eVTOL into pot (M,) and grad (M,3)."""
    for i in range(q.shape[0]):
        pot[i], grad[i, 0], grad[i, 1], grad[i, 2] = obstacle_evtol(i, q, centres, radii, c_obs, x0, floor)


@compiled(nogil=True)
def corridor_rows(offset: np.ndarray, deviation: np.ndarray, radius: float, c_cor: float, inner: float, cap: float,
                  pot: np.ndarray, grad: np.ndarray) -> None:
    """corridor_term of every eVTOL (offsets from the centreline (M,3), deviations (M,)) into pot (M,), grad (M,3)."""
    for i in range(deviation.shape[0]):
        pot[i], c = corridor_term(deviation[i], radius, c_cor, inner, cap)
        grad[i, 0], grad[i, 1], grad[i, 2] = c * offset[i, 0], c * offset[i, 1], c * offset[i, 2]


@compiled(nogil=True)
def ground_rows(q: np.ndarray, floor_z: float, c: float, x0: float, floor: float, pot: np.ndarray,
                grad: np.ndarray) -> None:
    """The ground barrier of every eVTOL (q (M,3)) at heights z − floor_z into pot (M,) and grad (M,3) (vertical)."""
    for i in range(q.shape[0]):
        pot[i], grad[i, 2] = barrier(q[i, 2] - floor_z, x0, floor, c)
        grad[i, 0] = grad[i, 1] = 0.0


@compiled(nogil=True)
def bypass_rows(a: np.ndarray, q: np.ndarray, v: np.ndarray, centres: np.ndarray, radii: np.ndarray,
                points: np.ndarray, w: np.ndarray, prm: np.ndarray, out: np.ndarray) -> bool:
    """bypass_evtol of every eVTOL into out (M,3); False (out incomplete) where a fallback axis w is needed."""
    for i in range(q.shape[0]):
        bx, by, bz, ok = bypass_evtol(i, a[i, 0], a[i, 1], a[i, 2], q, v, centres, radii, points, w, prm)
        if not ok:
            return False
        out[i, 0], out[i, 1], out[i, 2] = bx, by, bz
    return True


@compiled(nogil=True)
def damping_rows(v: np.ndarray, t: np.ndarray, v_ref: np.ndarray, kappa: np.ndarray, c_along: float, c_cross: float,
                 out: np.ndarray) -> None:
    """damping of every eVTOL (v, t (M,3), v_ref (M,), curvature κ (M,3) or (0,3) for none) into out (M,3)."""
    curved = kappa.shape[0] > 0
    for i in range(v.shape[0]):
        kx, ky, kz = (kappa[i, 0], kappa[i, 1], kappa[i, 2]) if curved else (0.0, 0.0, 0.0)
        out[i, 0], out[i, 1], out[i, 2] = damping(v[i, 0], v[i, 1], v[i, 2], t[i, 0], t[i, 1], t[i, 2], v_ref[i],
                                                  kx, ky, kz, c_along, c_cross)


@compiled(nogil=True)
def limit_rows(a: np.ndarray, v: np.ndarray, v_max: float, a_max: float, c_gov: float) -> None:
    """limit of every eVTOL's a (M,3) at v (M,3), in place."""
    for i in range(a.shape[0]):
        a[i, 0], a[i, 1], a[i, 2] = limit(a[i, 0], a[i, 1], a[i, 2], v[i, 0], v[i, 1], v[i, 2], v_max, a_max, c_gov)


@compiled(nogil=True)
def neighbour_rows(first: np.ndarray, second: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(start (m+1,), neighbours (2P,)) of the P pairs (first, second): eVTOL i's neighbours are
    neighbours[start[i]:start[i+1]], its pairs as first member then as second, each in the order given."""
    start = np.zeros(m + 1, dtype=np.intp)
    for p in range(first.shape[0]):
        a, b = first[p], second[p]
        if a < 0 or a >= m or b < 0 or b >= m:
            raise ValueError("pairs: an index is outside 0..M-1")
        start[a + 1] += 1
        start[b + 1] += 1
    for i in range(m):
        start[i + 1] += start[i]
    fill = start[:m].copy()
    neighbours = np.empty(2 * first.shape[0], dtype=np.intp)
    for side in range(2):
        src, dst = (first, second) if side == 0 else (second, first)
        for p in range(src.shape[0]):
            neighbours[fill[src[p]]] = dst[p]
            fill[src[p]] += 1
    return start, neighbours


# ---------------------------------------------------------------------------------------------------- the pass
@compiled()
def navigation(i: int, q: np.ndarray, v: np.ndarray, gains: np.ndarray, targets: np.ndarray, tangent: np.ndarray,
               curvature: np.ndarray, v_ref: np.ndarray, prm: np.ndarray) -> tuple[float, float, float]:
    """a_nav of eVTOL i without the communication term: damping − ∇target (m/s²)."""
    kx, ky, kz = (curvature[i, 0], curvature[i, 1], curvature[i, 2]) if curvature.shape[0] else (0.0, 0.0, 0.0)
    nx, ny, nz = damping(v[i, 0], v[i, 1], v[i, 2], tangent[i, 0], tangent[i, 1], tangent[i, 2], v_ref[i], kx, ky, kz,
                         prm[C_ALONG], prm[C_CROSS])
    ex, ey, ez = q[i, 0] - targets[i, 0], q[i, 1] - targets[i, 1], q[i, 2] - targets[i, 2]
    _, c = target_term(gains[i, 0], prm[C_TAR], ex, ey, ez)
    return nx - c * ex, ny - c * ey, nz - c * ez


@compiled(nogil=True)
def field_pass(q: np.ndarray, v: np.ndarray, gains: np.ndarray, targets: np.ndarray, points: np.ndarray,
               offset: np.ndarray, deviation: np.ndarray, tangent: np.ndarray, curvature: np.ndarray,
               v_ref: np.ndarray, radius: float, centres: np.ndarray, radii: np.ndarray, start: np.ndarray,
               neighbours: np.ndarray, com_rows: np.ndarray, w: np.ndarray, prm: np.ndarray, out: np.ndarray) -> bool:
    """fields.acceleration into out (M,3), m/s²: limit(a_nav + bypass(a_nav) + a_safe) of every eVTOL (q, v, gains,
    targets (M,3)) from its corridor point, offset, deviation, tangent and curvature (M,3) or (0,3), its reference
    speed (M,), the spheres (O,3), (O,), the pairs of :func:`neighbour_rows` (start empty: every pair), the
    communication rows (M,k) or (0,0) (:func:`pair_sums`) and the fallback axes w (M,3) of the bypass or (0,3):
    then False (out incomplete) where one is needed."""
    for i in range(q.shape[0]):
        nx, ny, nz = navigation(i, q, v, gains, targets, tangent, curvature, v_ref, prm)
        sx, sy, sz, cx, cy, cz = pair_sums(i, q, start, neighbours, com_rows, gains[i, 1], gains[i, 2], prm)
        nx, ny, nz = nx - cx, ny - cy, nz - cz
        _, ox, oy, oz = obstacle_evtol(i, q, centres, radii, prm[C_OBS], prm[OBS_RANGE], prm[OBS_FLOOR])
        sx, sy, sz = sx + ox, sy + oy, sz + oz
        _, c = corridor_term(deviation[i], radius, prm[C_COR], prm[COR_INNER], prm[COR_CAP])
        sx, sy, sz = sx + c * offset[i, 0], sy + c * offset[i, 1], sz + c * offset[i, 2]
        _, gz = barrier(q[i, 2] - prm[FLOOR_Z], prm[GROUND_RANGE], prm[GROUND_FLOOR], prm[C_GROUND])
        ax, ay, az = nx - sx, ny - sy, nz - (sz + gz)
        bx, by, bz, ok = bypass_evtol(i, nx, ny, nz, q, v, centres, radii, points, w, prm)
        if not ok:
            return False
        out[i, 0], out[i, 1], out[i, 2] = limit(ax + bx, ay + by, az + bz, v[i, 0], v[i, 1], v[i, 2], prm[V_MAX],
                                                prm[A_MAX], prm[C_GOV])
    return True
