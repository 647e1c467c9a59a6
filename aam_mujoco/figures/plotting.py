"""Plotting and CSV helpers shared by the figures: matplotlib through the Agg canvas (imported lazily, without
pyplot), the corridor and platoon drawings, PNG bytes and CSV text in full precision."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from aam_mujoco.figures.common import (
    DPI,
    EVTOL_COLOURS,
    EVTOL_MARKERS,
    FORMATS,
    GEOMETRY_COLOURS,
    MATPLOTLIB_HINT,
    FiguresError,
)

__all__ = ["csv_text", "draw_geometry", "draw_platoon", "finish_view", "image_bytes", "markevery", "matplotlib_classes",
           "new_figure", "png_bytes", "position_columns"]


def matplotlib_classes() -> tuple[Any, Any]:
    """(Figure, FigureCanvasAgg) from matplotlib, or FiguresError with the install hint."""
    try:
        import matplotlib  # noqa: F401
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise FiguresError(f"matplotlib is not installed; the figures need it: {MATPLOTLIB_HINT}") from None
    return Figure, FigureCanvasAgg


def new_figure(nrows: int, ncols: int, size: tuple[float, float], **kwargs: Any) -> tuple[Any, np.ndarray]:
    """A constrained-layout Figure on an Agg canvas and its (nrows, ncols) axes."""
    figure_cls, canvas_cls = matplotlib_classes()
    fig = figure_cls(figsize=size, layout="constrained")
    canvas_cls(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kwargs)
    return fig, axes


def png_bytes(fig: Any) -> bytes:
    """The figure as PNG bytes."""
    return image_bytes(fig, "png")


def image_bytes(fig: Any, fmt: str) -> bytes:
    """The figure as `fmt` (one of FORMATS) bytes; vector formats carry no creation date (reproducible files)."""
    if fmt not in FORMATS:
        raise ValueError(f"format: must be one of {', '.join(FORMATS)}, got {fmt!r}")
    buf = io.BytesIO()
    metadata = {"CreationDate": None} if fmt == "pdf" else {"Date": None} if fmt == "svg" else None
    fig.savefig(buf, format=fmt, dpi=DPI, metadata=metadata)
    return buf.getvalue()


def markevery(n: int, marks: int = 12) -> int:
    """Every how many points a marker goes on a series of n points (about `marks` markers)."""
    return max(1, int(n) // marks)


def _above_ground(points: np.ndarray, j: int) -> np.ndarray:
    """points (n,3) with those below the ground (z < 0) blanked (NaN) in a side view; a top view is unchanged."""
    if j != 2:
        return points
    out = np.array(points, dtype=float)
    out[out[:, 2] < 0.0] = np.nan
    return out


def draw_geometry(ax: Any, scenario: Any, view: str) -> None:
    """Corridor boundary (centreline ± radius along the lateral axis h (x-y) or the normal axis w (x-z)),
    centreline and obstacles (circles at t = 0), at equal aspect (a sphere is a circle); the side view (x-z) has a
    ground line at z = 0 and nothing of the corridor below it."""
    from matplotlib.patches import Circle

    corridor = scenario.build_corridor()
    s = np.linspace(0.0, corridor.length, 400)
    point = corridor.point_at(s)
    _, h, w = corridor.frame_at(s)
    axis = h if view == "xy" else w
    j = 1 if view == "xy" else 2
    for sign in (1.0, -1.0):
        edge = _above_ground(point + sign * corridor.radius * axis, j)
        ax.plot(edge[:, 0], edge[:, j], color=GEOMETRY_COLOURS["corridor"], lw=1.0, ls="--",
                label="corridor boundary" if sign > 0 else None)
    centre_line = _above_ground(point, j)
    ax.plot(centre_line[:, 0], centre_line[:, j], color=GEOMETRY_COLOURS["centreline"], lw=0.8, ls=":",
            label="centreline")
    for i, ob in enumerate(scenario.obstacles):
        centre = ob.position_at(0.0)
        ax.add_patch(Circle((centre[0], centre[j]), ob.radius, color=GEOMETRY_COLOURS["obstacle"], alpha=0.45, lw=0,
                            label="obstacle" if i == 0 else None))
    if view == "xz":
        ax.axhline(0.0, color=GEOMETRY_COLOURS["ground"], lw=1.6, label="ground", gid="ground")
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)" if view == "xy" else "z (m)")


def finish_view(ax: Any, view: str) -> None:
    """After everything is drawn: a side view shows a strip of ground below z = 0 (shaded) and nothing deeper."""
    if view != "xz":
        return
    ax.autoscale_view()
    _, top = ax.get_ylim()
    bottom = -0.05 * max(top, 1.0)
    ax.set_ylim(bottom, top)
    ax.axhspan(bottom, 0.0, color=GEOMETRY_COLOURS["ground"], alpha=0.15, lw=0)


def draw_platoon(ax: Any, positions: np.ndarray, view: str) -> None:
    """One line per eVTOL of positions (T, M, 3), each with its own colour and marker (EVTOL_COLOURS,
    EVTOL_MARKERS)."""
    j = 1 if view == "xy" else 2
    every = markevery(positions.shape[0])
    for i in range(positions.shape[1]):
        ax.plot(positions[:, i, 0], positions[:, i, j], lw=1.2, marker=EVTOL_MARKERS[i % len(EVTOL_MARKERS)],
                ms=3.5, markevery=every, color=EVTOL_COLOURS[i % len(EVTOL_COLOURS)], label=f"eVTOL {i}")



def _cell(value: Any) -> str:
    """A CSV cell: empty for None and non-finite numbers, full precision (repr) for floats."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return repr(f) if math.isfinite(f) else ""
    return str(value)


def csv_text(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """The CSV text of a table (rows of the header's length)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        if len(row) != len(header):
            raise AssertionError(f"CSV row of {len(row)} cells for {len(header)} columns")
        writer.writerow([_cell(v) for v in row])
    return buf.getvalue()


def position_columns(m: int) -> list[str]:
    """x0_m, y0_m, z0_m, x1_m, ... for m eVTOLs."""
    return [f"{a}{i}_m" for i in range(m) for a in "xyz"]

