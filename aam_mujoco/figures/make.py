"""Making the figures: each registered figure's PNG and CSV into the output folder, and figures.json with every
figure's status, files and headline numbers."""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from aam_mujoco.figures import (  # noqa: F401  (each registers its figures)
    dqn,
    energy,
    schemes,
    sim,
    stations,
    sync,
    trajectories,
)
from aam_mujoco.figures.common import FORMATS, FiguresError, FigureSettings
from aam_mujoco.figures.context import Context
from aam_mujoco.figures.plotting import csv_text, image_bytes, matplotlib_classes
from aam_mujoco.figures.registry import FIGURES, builder
from aam_mujoco.util.io import write_bytes_atomic, write_json_atomic, write_text_atomic

__all__ = ["FiguresReport", "make_figures", "run_figures"]


@dataclass(frozen=True)
class FiguresReport:
    """What run_figures made: (image, csv) files per figure, errors per figure, the figures.json path."""

    made: dict[str, tuple[Path, Path]]
    errors: dict[str, str]
    summary: Path
    wall_s: float


def _check_only(only: Sequence[str] | None) -> tuple[str, ...]:
    if only is None:
        return FIGURES
    names = tuple(only)
    unknown = [n for n in names if n not in FIGURES]
    if unknown or not names:
        raise ValueError(f"only: unknown figure(s) {', '.join(map(repr, unknown)) or '(none given)'}; allowed: "
                         f"{', '.join(FIGURES)}")
    return tuple(n for n in FIGURES if n in names)


def run_figures(out_dir: str | Path, quick: bool = False, *, settings: FigureSettings | None = None,
                from_batch: str | Path | None = None, only: Sequence[str] | None = None,
                progress: TextIO | None = None, fmt: str = "png") -> FiguresReport:
    """Makes the figures (all, or `only`) into out_dir as `fmt` images (png, pdf or svg) and CSVs and writes
    figures.json; a figure that cannot be made is listed under errors (and in figures.json) and the others are still
    made. Raises FiguresError when matplotlib is missing, ValueError for bad settings or format, KeyboardInterrupt
    when a batch is interrupted."""
    names = _check_only(only)
    if fmt not in FORMATS:
        raise ValueError(f"format: must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if settings is None:
        settings = FigureSettings.quick() if quick else FigureSettings()
    elif not isinstance(settings, FigureSettings):
        raise ValueError(f"settings: must be a FigureSettings, got {type(settings).__name__}")
    matplotlib_classes()  # FiguresError with the install hint when matplotlib is missing
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ctx = Context(out=out, settings=settings, from_batch=None if from_batch is None else Path(from_batch),
                   progress=progress)
    t_all = time.perf_counter()
    made: dict[str, tuple[Path, Path]] = {}
    errors: dict[str, str] = {}
    entries: dict[str, Any] = {}
    for name in names:
        t0 = time.perf_counter()
        ctx.say(f"figure {name} ...")
        try:
            drawn = builder(name)(ctx)
        except FiguresError as err:
            errors[name] = str(err)
            entries[name] = {"status": "error", "error": str(err), "wall_s": time.perf_counter() - t0}
            ctx.say(f"figure {name}: not made: {err}")
            continue
        image, csv_path = out / f"{name}.{fmt}", out / f"{name}.csv"
        write_bytes_atomic(image, image_bytes(drawn.figure, fmt))
        write_text_atomic(csv_path, csv_text(drawn.header, drawn.rows))
        made[name] = (image, csv_path)
        wall = time.perf_counter() - t0
        entries[name] = {"status": "ok", "image": image.name, "format": fmt, fmt: image.name, "csv": csv_path.name,
                         "columns": drawn.header, "wall_s": wall, "headline": drawn.headline}
        ctx.say(f"figure {name}: {image} ({wall:.1f} s)")
    wall_all = time.perf_counter() - t_all
    summary_path = out / "figures.json"
    previous = _read_previous(summary_path)
    merged = {**previous, **entries} if only is not None else entries
    write_json_atomic(summary_path, {"out": str(out), "quick": bool(quick), "from_batch": None if from_batch is None
                                     else str(from_batch), "settings": settings.to_json(), "wall_s": wall_all,
                                     "figures": {k: merged[k] for k in FIGURES if k in merged}})
    return FiguresReport(made=made, errors=errors, summary=summary_path, wall_s=wall_all)


def _read_previous(path: Path) -> dict[str, Any]:
    """The figure entries of an existing figures.json (kept for the figures a run with `only` does not remake)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    figs = data.get("figures") if isinstance(data, dict) else None
    return dict(figs) if isinstance(figs, dict) else {}


def make_figures(out_dir: str | Path, quick: bool = False, *, settings: FigureSettings | None = None,
                 from_batch: str | Path | None = None, only: Sequence[str] | None = None,
                 progress: TextIO | None = None, fmt: str = "png") -> dict[str, tuple[Path, Path]]:
    """Makes the paper's figures into out_dir: {name: (image, csv)} of those made; the others, and why, are in
    out_dir/figures.json (see `run_figures`)."""
    return run_figures(out_dir, quick, settings=settings, from_batch=from_batch, only=only, progress=progress,
                       fmt=fmt).made
