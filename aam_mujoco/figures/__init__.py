"""The figures of the paper's Section V, each as an image (PNG, PDF or SVG) and a CSV (`aam figures`).

`run_figures` computes every registered figure (or reads batch results), writes `<out>/<name>.<format>`,
`<out>/<name>.csv` and `<out>/figures.json` (status, files and headline numbers per figure); a figure whose input is
missing is reported as an error, never drawn from made-up data. Modules: registry (`@figure("name")`), common
(settings, FiguresError), plotting (matplotlib and CSV helpers), context (what the figures compute from), one module
per figure family (sim, dqn, trajectories, schemes, sync, energy, stations) and make (`run_figures`, `make_figures`).

Every figure, its CSV columns, the keys of figures.json and the batches behind them: docs/figures.md.
"""


from __future__ import annotations

from aam_mujoco.figures.common import DEFAULT_CASE_FN, FiguresError, FigureSettings
from aam_mujoco.figures.dqn import moving_average
from aam_mujoco.figures.make import FiguresReport, make_figures, run_figures
from aam_mujoco.figures.registry import FIGURES, builder, figure

__all__ = ["DEFAULT_CASE_FN", "FIGURES", "FigureSettings", "FiguresError", "FiguresReport", "builder", "figure",
           "make_figures", "moving_average", "run_figures"]
