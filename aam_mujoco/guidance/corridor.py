"""Air corridor: a tube of constant radius around a centreline polyline whose corners are rounded by circular arcs.

`Corridor` answers closest-point queries (arc length, deviation, inside), gives points, tangents and the
cross-section frame at an arc length (extrapolated along the end rays), samples the centreline for the tube, and
places the platoon's lanes at entry and exit for the line, triangle, grid and trail formations. The conventions
(rounded corners, end caps, the frame, the formations) are in docs/corridor.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from aam_mujoco.guidance.corridor_kernel import closest_rows

__all__ = ["Corridor", "CorridorPoint", "FORMATIONS", "GRID_ROW", "lateral_axes"]

FORMATIONS = ("line", "triangle", "grid", "trail")
GRID_ROW = 10           # members abreast in one row of a "grid" formation
_INSIDE_TOL = 1e-6      # metres: tolerance of the end planes in inside()


@dataclass(frozen=True)
class CorridorPoint:
    """Closest centreline point of M query points (all arrays have leading dimension M)."""

    s: np.ndarray           # (M,) arc-length position of the closest point (negative / > length on the end rays)
    point: np.ndarray       # (M,3) closest point on the (extended) centreline
    tangent: np.ndarray     # (M,3) unit tangent there
    offset: np.ndarray      # (M,3) q - point, perpendicular to the tangent
    deviation: np.ndarray   # (M,) |offset|: distance from the centreline (the paper's deviation)
    curvature: np.ndarray   # (M,3) curvature vector there: κ n (towards the arc's centre, |κ| = 1/corner_radius), 0 on
                            # straight pieces


class Corridor:
    """A tube of radius ``radius`` around a polyline centreline with corners rounded to ``corner_radius``."""

    def __init__(self, points: ArrayLike, radius: float, corner_radius: float = 0.0) -> None:
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points: expected an array of shape (P, 3) with P >= 2, got shape {pts.shape}")
        if pts.shape[0] < 2:
            raise ValueError(f"points: need at least 2 points, got {pts.shape[0]}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("points: all coordinates must be finite")
        radius = float(radius)
        if not np.isfinite(radius) or radius <= 0.0:
            raise ValueError(f"radius: must be a finite number > 0 (metres), got {radius}")
        corner_radius = float(corner_radius)
        if not np.isfinite(corner_radius) or corner_radius < 0.0:
            raise ValueError(f"corner_radius: must be a finite number >= 0 (metres), got {corner_radius}")
        seg = np.diff(pts, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        scale = max(float(np.max(np.abs(pts))), 1.0)
        for i, length in enumerate(seg_len):
            if length <= 1e-9 * scale:
                raise ValueError(f"points: points {i} and {i + 1} coincide (repeated point {pts[i].tolist()}); "
                                 "consecutive points must be distinct")
        self._points = pts
        self._radius = radius
        self._corner_radius = corner_radius
        self._build(pts, seg / seg_len[:, None], seg_len, corner_radius)

    # ------------------------------------------------------------------ construction
    def _build(self, pts: np.ndarray, u: np.ndarray, seg_len: np.ndarray, rc: float) -> None:
        tan_len, phis = _corner_tangents(pts, u, seg_len, rc)
        p = _pieces(pts, u, seg_len, rc, tan_len, phis)
        kinds_arr = np.array(p.kinds)
        lengths = np.empty(len(p.kinds))
        li = ai = 0
        for k, kind in enumerate(p.kinds):
            if kind == 0:
                lengths[k] = p.line_len[li]
                li += 1
            else:
                lengths[k] = rc * p.arc_phi[ai]
                ai += 1
        starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
        self._length = float(np.sum(lengths))
        self._piece_start = starts
        self._piece_kind = kinds_arr
        # lines
        self._la = np.array(p.line_start)
        self._lu = np.array(p.line_dir)
        self._llen = np.array(p.line_len)
        self._ls0 = starts[kinds_arr == 0]
        self._llo = np.zeros(len(p.line_start))
        self._lhi = self._llen.copy()
        self._llo[0] = -np.inf          # entry ray
        self._lhi[-1] = np.inf          # exit ray
        # arcs
        n_arc = len(p.arc_centre)
        self._n_arc = n_arc
        self._ac = np.array(p.arc_centre).reshape(n_arc, 3)
        self._ae1 = np.array(p.arc_e1).reshape(n_arc, 3)
        self._ae2 = np.array(p.arc_e2).reshape(n_arc, 3)
        self._aphi = np.array(p.arc_phi)
        self._as0 = starts[kinds_arr == 1]
        self._build_piece_tables(kinds_arr, rc)

    def _build_piece_tables(self, kinds_arr: np.ndarray, rc: float) -> None:
        """Per-piece evaluation tables for point_at: start point, start tangent (lines), centre/e1/e2 (arcs)."""
        n = len(kinds_arr)
        n_arc = self._n_arc
        self._pa = np.zeros((n, 3))
        self._pu = np.zeros((n, 3))
        self._pc = np.zeros((n, 3))
        self._pe1 = np.zeros((n, 3))
        self._pe2 = np.zeros((n, 3))
        self._pr = np.ones(n)
        self._pa[kinds_arr == 0] = self._la
        self._pu[kinds_arr == 0] = self._lu
        if n_arc:
            self._pc[kinds_arr == 1] = self._ac
            self._pe1[kinds_arr == 1] = self._ae1
            self._pe2[kinds_arr == 1] = self._ae2
            self._pr[kinds_arr == 1] = rc
        self._is_arc = kinds_arr == 1
        self._ph, self._pw = lateral_axes(self._pu)    # cross-section axes of the straight pieces
        self._start_point = self._la[0].copy()
        self._end_point = self._la[-1] + self._lu[-1] * self._llen[-1]

    # ------------------------------------------------------------------ properties
    @property
    def length(self) -> float:
        """Arc length of the centreline, entry to exit (m)."""
        return self._length

    @property
    def radius(self) -> float:
        """Tube radius (m)."""
        return self._radius

    @property
    def corner_radius(self) -> float:
        """Radius of the corner arcs (m); 0 for sharp corners."""
        return self._corner_radius

    @property
    def points(self) -> np.ndarray:
        """The polyline's points (P,3) (a copy)."""
        return self._points.copy()

    @property
    def start(self) -> np.ndarray:
        """Centreline point at s = 0 (3,)."""
        return self._start_point.copy()

    @property
    def end(self) -> np.ndarray:
        """Centreline point at s = length (3,)."""
        return self._end_point.copy()

    def __repr__(self) -> str:
        return (f"Corridor(points={self._points.tolist()}, radius={self._radius}, "
                f"corner_radius={self._corner_radius}; length={self._length:.3f})")

    # ------------------------------------------------------------------ queries
    def closest(self, q: ArrayLike, *, compiled: bool = False) -> CorridorPoint:
        """Closest point of the (ray-extended) centreline to each of M points (M,3): s, point, tangent, offset,
        deviation. Vectorised: a minimum over all straight pieces and arcs; `compiled`: one compiled pass
        (`corridor_kernel`, a fleet's guidance step: the same minimum to the last bits, a sharp corner's tie
        possibly to the other piece)."""
        q = _as_points(q)
        if compiled:
            return self._closest_compiled(q)
        rel = q[:, None, :] - self._la[None, :, :]                       # (M,L,3)
        t = np.minimum(np.maximum(np.einsum("mlk,lk->ml", rel, self._lu), self._llo), self._lhi)
        diff = rel - t[:, :, None] * self._lu[None, :, :]               # q - foot
        d2 = np.einsum("mlk,mlk->ml", diff, diff)
        best_l = np.argmin(d2, axis=1)
        rows = np.arange(q.shape[0])
        d2_line = d2[rows, best_l]
        s = self._ls0[best_l] + t[rows, best_l]
        offset = diff[rows, best_l]
        tangent = self._lu[best_l]
        curvature = np.zeros_like(offset)
        if self._n_arc:
            rel_a = q[:, None, :] - self._ac[None, :, :]                  # (M,A,3)
            a = np.einsum("mak,ak->ma", rel_a, self._ae1)
            b = np.einsum("mak,ak->ma", rel_a, self._ae2)
            th = np.minimum(np.maximum(np.arctan2(b, a), 0.0), self._aphi)
            cos_t, sin_t = np.cos(th), np.sin(th)
            radial = cos_t[:, :, None] * self._ae1[None] + sin_t[:, :, None] * self._ae2[None]
            diff_a = rel_a - self._corner_radius * radial
            d2a = np.einsum("mak,mak->ma", diff_a, diff_a)
            best_a = np.argmin(d2a, axis=1)
            use_arc = d2a[rows, best_a] < d2_line
            if np.count_nonzero(use_arc):
                ba = best_a[use_arc]
                ra = rows[use_arc]
                s = s.copy()
                s[use_arc] = self._as0[ba] + self._corner_radius * th[ra, ba]
                offset = offset.copy()
                offset[use_arc] = diff_a[ra, ba]
                tangent = tangent.copy()
                tangent[use_arc] = (-sin_t[ra, ba][:, None] * self._ae1[ba]
                                    + cos_t[ra, ba][:, None] * self._ae2[ba])
                curvature[use_arc] = -radial[ra, ba] / self._corner_radius
        deviation = np.sqrt(np.einsum("mk,mk->m", offset, offset))
        return CorridorPoint(s=s, point=q - offset, tangent=tangent, offset=offset, deviation=deviation,
                             curvature=curvature)

    def _closest_compiled(self, q: np.ndarray) -> CorridorPoint:
        m = q.shape[0]
        s, offset, tangent, curvature = np.empty(m), np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3))
        closest_rows(np.ascontiguousarray(q), self._la, self._lu, self._llo, self._lhi, self._ls0, self._ac,
                     self._ae1, self._ae2, self._aphi, self._as0, float(self._corner_radius), s, offset, tangent,
                     curvature)
        deviation = np.sqrt(np.einsum("mk,mk->m", offset, offset))
        return CorridorPoint(s=s, point=q - offset, tangent=tangent, offset=offset, deviation=deviation,
                             curvature=curvature)

    def deviation(self, q: ArrayLike) -> np.ndarray:
        """Distance (M,) from each point to the (ray-extended) centreline."""
        return self.closest(q).deviation

    def inside(self, q: ArrayLike) -> np.ndarray:
        """(M,) bool: deviation <= radius and 0 <= s <= length (flat end caps at the entry and exit planes)."""
        cp = self.closest(q)
        return ((cp.deviation <= self._radius + _INSIDE_TOL) & (cp.s >= -_INSIDE_TOL)
                & (cp.s <= self._length + _INSIDE_TOL))

    def _evaluate(self, s: np.ndarray, curvature: bool = False, frame: bool = False) -> tuple[np.ndarray, ...]:
        """(point, tangent[, curvature][, h, w]) at arc lengths s (M,), one piece lookup."""
        idx = np.searchsorted(self._piece_start, s, side="right") - 1
        np.maximum(idx, 0, out=idx)
        sig = s - self._piece_start[idx]
        point = self._pa[idx] + sig[:, None] * self._pu[idx]
        tangent = self._pu[idx]
        kappa = np.zeros_like(point) if curvature else None
        arc = self._is_arc[idx] if self._n_arc else None
        if arc is not None and np.count_nonzero(arc):
            ia = idx[arc]
            r = self._pr[ia][:, None]
            th = sig[arc] / self._pr[ia]
            cos_t, sin_t = np.cos(th)[:, None], np.sin(th)[:, None]
            radial = cos_t * self._pe1[ia] + sin_t * self._pe2[ia]
            point[arc] = self._pc[ia] + r * radial
            tangent[arc] = cos_t * self._pe2[ia] - sin_t * self._pe1[ia]
            if kappa is not None:
                kappa[arc] = -radial / r
        else:
            arc = None
        out: tuple[np.ndarray, ...] = (point, tangent) if kappa is None else (point, tangent, kappa)
        if frame:
            if arc is None:
                out += (self._ph[idx], self._pw[idx])
            else:
                out += lateral_axes(tangent)
        return out

    @staticmethod
    def _s(s: ArrayLike) -> np.ndarray:
        return np.atleast_1d(np.asarray(s, dtype=float))

    def point_at(self, s: ArrayLike) -> np.ndarray:
        """Centreline points (M,3) at arc lengths s (M,); extrapolated along the end rays outside [0, length]."""
        return self._evaluate(self._s(s))[0]

    def tangent_at(self, s: ArrayLike) -> np.ndarray:
        """Unit tangents (M,3) at arc lengths s (M,)."""
        return self._evaluate(self._s(s))[1]

    def curvature_at(self, s: ArrayLike) -> np.ndarray:
        """Curvature vectors (M,3) at arc lengths s (M,): towards the centre, 1/corner_radius on arcs, 0 on lines."""
        return self._evaluate(self._s(s), curvature=True)[2]

    def frame_at(self, s: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cross-section frames at s (M,): tangent t, lateral h = normalise(z × t), w = t × h (each (M,3))."""
        _, t, h, w = self._evaluate(self._s(s), frame=True)
        return t, h, w

    def sample(self, n: int) -> np.ndarray:
        """n points (n,3) equally spaced in arc length from the entry (s = 0) to the exit (s = length)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
            raise ValueError(f"n: must be an integer >= 2, got {n!r}")
        return self.point_at(np.linspace(0.0, self._length, int(n)))

    # ------------------------------------------------------------------ platoon
    @staticmethod
    def lane_offsets(count: int, spacing: float, formation: str = "line") -> np.ndarray:
        """Cross-section offsets (M,2) (along h, along w) of the platoon members; see the module docstring."""
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
            raise ValueError(f"count: must be an integer >= 1, got {count!r}")
        spacing = float(spacing)
        if not np.isfinite(spacing) or spacing < 0.0:
            raise ValueError(f"spacing: must be a finite number >= 0 (metres), got {spacing}")
        if formation == "line":
            h = (np.arange(count) - (count - 1) / 2.0) * spacing
            return np.stack([h, np.zeros(count)], axis=1)
        if formation == "triangle":
            cells = []
            row = 0
            while len(cells) < count:
                for j in range(row + 1):
                    cells.append(((j - row / 2.0) * spacing, -row * spacing * np.sqrt(3.0) / 2.0))
                row += 1
            off = np.array(cells[:count])
            return off - off.mean(axis=0)
        if formation == "grid":
            col = np.arange(count) % GRID_ROW
            in_row = np.minimum(GRID_ROW, count - (np.arange(count) // GRID_ROW) * GRID_ROW)
            return np.stack([(col - (in_row - 1) / 2.0) * spacing, np.zeros(count)], axis=1)
        if formation == "trail":
            return np.zeros((count, 2))
        raise ValueError(f"formation: must be one of {', '.join(FORMATIONS)}, got {formation!r}")

    def lane_points(self, s: ArrayLike, lanes: ArrayLike) -> np.ndarray:
        """Points (M,3) at arc length s (M,) displaced by the lane offsets (M,2) in the cross-section frame."""
        s = self._s(s)
        lanes = np.asarray(lanes, dtype=float).reshape(-1, 2)
        point, _, h, w = self._evaluate(s, frame=True)
        return point + lanes[:, :1] * h + lanes[:, 1:2] * w

    @staticmethod
    def entry_arc_lengths(count: int, spacing: float, formation: str = "line") -> np.ndarray:
        """(M,) arc length at which each member enters: 0, but row r of a grid enters (rows − 1 − r)·spacing ahead
        and member k of a trail k·spacing behind (s_k = −k·spacing)."""
        lanes = Corridor.lane_offsets(count, spacing, formation)        # validates the arguments
        if formation == "trail":
            return -np.arange(count) * float(spacing)
        if formation != "grid":
            return np.zeros(lanes.shape[0])
        row = np.arange(count) // GRID_ROW
        return (row.max() - row) * float(spacing)

    def entry_exit(self, count: int, spacing: float, formation: str = "line") -> tuple[np.ndarray, np.ndarray]:
        """Entry f_m[0] and exit f_m[N] positions (M,3) each of a platoon of ``count`` members."""
        lanes = self.lane_offsets(count, spacing, formation)
        entry = self.lane_points(self.entry_arc_lengths(count, spacing, formation), lanes)
        exit_ = self.lane_points(np.full(count, self._length), lanes)
        return entry, exit_


@dataclass
class _Pieces:
    """The centreline's pieces in order (line 0, arc 0, line 1, ..., line P-2; arcs of zero angle dropped)."""

    kinds: list[int] = field(default_factory=list)              # 0 = line, 1 = arc
    line_start: list[np.ndarray] = field(default_factory=list)
    line_dir: list[np.ndarray] = field(default_factory=list)
    line_len: list[float] = field(default_factory=list)
    arc_centre: list[np.ndarray] = field(default_factory=list)
    arc_e1: list[np.ndarray] = field(default_factory=list)      # from the centre to the arc's start, unit
    arc_e2: list[np.ndarray] = field(default_factory=list)      # the tangent at the arc's start
    arc_phi: list[float] = field(default_factory=list)


def _corner_tangents(pts: np.ndarray, u: np.ndarray, seg_len: np.ndarray, rc: float) -> tuple[np.ndarray, np.ndarray]:
    """Distance from each interior point to its arc's tangent points, rc·tan(φ/2), and the turn angles φ.

    Refuses (ValueError) a reversal and a corner radius whose arcs do not fit on their segments.
    """
    n_corner = len(pts) - 2
    tan_len = np.zeros(n_corner)
    phis = np.zeros(n_corner)
    for c in range(n_corner):
        cos_phi = float(np.clip(u[c] @ u[c + 1], -1.0, 1.0))
        phi = float(np.arccos(cos_phi))
        if phi > np.pi - 1e-6:
            raise ValueError(f"points: the centreline reverses at point {c + 1} ({pts[c + 1].tolist()}); "
                             "a turn of 180 degrees cannot be rounded")
        phis[c] = phi
        tan_len[c] = rc * np.tan(phi / 2.0) if phi > 1e-12 else 0.0
    for i, length in enumerate(seg_len):
        used = (tan_len[i - 1] if i >= 1 else 0.0) + (tan_len[i] if i < n_corner else 0.0)
        if used > length * (1.0 + 1e-9):
            raise ValueError(f"corner_radius: {rc} m is too big for segment {i} (points {i}->{i + 1}, length "
                             f"{length:.3f} m): its rounded corners need {used:.3f} m; use a smaller "
                             "corner_radius or longer segments")
    return tan_len, phis


def _pieces(pts: np.ndarray, u: np.ndarray, seg_len: np.ndarray, rc: float, tan_len: np.ndarray,
            phis: np.ndarray) -> _Pieces:
    """The straight pieces between the tangent points and the corner arcs of radius ``rc``, in order."""
    n_corner = len(pts) - 2
    p = _Pieces()
    for i in range(len(seg_len)):
        start = pts[i] + u[i] * (tan_len[i - 1] if i >= 1 else 0.0)
        end = pts[i + 1] - u[i] * (tan_len[i] if i < n_corner else 0.0)
        p.kinds.append(0)
        p.line_start.append(start)
        p.line_dir.append(u[i])
        p.line_len.append(max(float(np.dot(end - start, u[i])), 0.0))
        if i < n_corner and tan_len[i] > 0.0:
            phi = phis[i]
            bis = u[i + 1] - u[i]
            bis /= np.linalg.norm(bis)
            centre = pts[i + 1] + bis * (rc / np.cos(phi / 2.0))
            t1 = pts[i + 1] - u[i] * tan_len[i]
            e1 = (t1 - centre) / rc
            e1 -= u[i] * (e1 @ u[i])
            e1 /= np.linalg.norm(e1)
            p.kinds.append(1)
            p.arc_centre.append(centre)
            p.arc_e1.append(e1)
            p.arc_e2.append(u[i].copy())
            p.arc_phi.append(phi)
    return p


def _as_points(q: ArrayLike) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q.reshape(1, 3)
    if q.ndim != 2 or q.shape[1] != 3:
        raise ValueError(f"q: expected points of shape (M, 3), got shape {q.shape}")
    return q


def lateral_axes(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal lateral axis h = normalise(z × t) (x where t is vertical) and w = t × h, for unit tangents (M,3)."""
    tx, ty, tz = t[:, 0], t[:, 1], t[:, 2]
    n = np.sqrt(tx * tx + ty * ty)
    vertical = n < 1e-9
    if np.count_nonzero(vertical):
        n = np.where(vertical, 1.0, n)
        hx = np.where(vertical, 1.0, -ty / n)
        hy = np.where(vertical, 0.0, tx / n)
    else:
        hx = -ty / n
        hy = tx / n
    h = np.zeros_like(t)
    h[:, 0] = hx
    h[:, 1] = hy
    w = np.empty_like(t)
    w[:, 0] = -tz * hy
    w[:, 1] = tz * hx
    w[:, 2] = tx * hy - ty * hx
    return h, w
