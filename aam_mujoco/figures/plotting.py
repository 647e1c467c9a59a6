"""Plotting and CSV helpers shared by the figures: matplotlib through the Agg canvas (imported lazily, without
pyplot), the corridor and platoon drawings, PNG bytes and CSV text in full precision."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .common import DPI, MATPLOTLIB_HINT, FiguresError

__all__ = ["csv_text", "draw_geometry", "draw_platoon", "matplotlib_classes", "new_figure", "png_bytes",
           "position_columns"]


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
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def draw_geometry(ax: Any, scenario: Any, view: str) -> None:
    """Corridor boundary (centreline ± radius along the lateral axis h (x-y) or the normal axis w (x-z)),
    centreline and obstacles (circles at t = 0 in data units; the axes are not equal-aspect, so that the
    deviations across the 300 m wide, 1.6 km long corridor stay visible)."""
    from matplotlib.patches import Circle

    corridor = scenario.build_corridor()
    s = np.linspace(0.0, corridor.length, 400)
    point = corridor.point_at(s)
    _, h, w = corridor.frame_at(s)
    axis = h if view == "xy" else w
    j = 1 if view == "xy" else 2
    for sign in (1.0, -1.0):
        edge = point + sign * corridor.radius * axis
        ax.plot(edge[:, 0], edge[:, j], color="0.45", lw=1.0, ls="--",
                label="corridor boundary" if sign > 0 else None)
    ax.plot(point[:, 0], point[:, j], color="0.65", lw=0.8, ls=":", label="centreline")
    for i, ob in enumerate(scenario.obstacles):
        centre = ob.position_at(0.0)
        ax.add_patch(Circle((centre[0], centre[j]), ob.radius, color="tab:blue", alpha=0.35, lw=0,
                            label="obstacle" if i == 0 else None))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)" if view == "xy" else "z (m)")


def draw_platoon(ax: Any, positions: np.ndarray, view: str, marker: str = "") -> None:
    """One line per eVTOL of positions (T, M, 3)."""
    j = 1 if view == "xy" else 2
    for i in range(positions.shape[1]):
        ax.plot(positions[:, i, 0], positions[:, i, j], lw=1.2, marker=marker, ms=2.5, color=f"C{(i + 1) % 10}",
                label=f"eVTOL {i}")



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

