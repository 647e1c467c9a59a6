"""Shared parts of the figures: the error type, the settings, the computed-figure record and the constants."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aam_mujoco.batch.grid import DEFAULT_SPACE_MODULE

__all__ = ["DEFAULT_CASE_FN", "EVTOL_COLOURS", "EVTOL_MARKERS", "FORMATS", "GEOMETRY_COLOURS", "PAPER",
           "SCHEME_LABELS", "SCHEME_SCENARIOS", "SCHEME_STYLE", "SERIES_COLOURS", "SERIES_MARKERS", "SIM_LABELS",
           "SIM_SCENARIO", "TWIN_SCHEME_ORDER", "Drawn", "FigureSettings", "FiguresError"]

DEFAULT_CASE_FN = f"{DEFAULT_SPACE_MODULE}:run_case"
MATPLOTLIB_HINT = "pip install aam-mujoco[figures]"
SIM_SCENARIO = "three_obstacles"
SCHEME_SCENARIOS = {"schemes_three": "three_obstacles", "schemes_five": "five_obstacles"}
TWIN_SCHEME_ORDER = ("dt", "predetermined", "no_comm")
SCHEME_LABELS = {"dt": "DT scheme (sync every 10 slots)", "predetermined": "predetermined (no DT sync)",
                 "no_comm": "without Comm", "dqn": "DQN-based CPF", "fixed": "CPF without DQN"}
SIM_LABELS = {"joint": "joint power & phase", "phase_only": "phase only", "power_only": "power only",
              "mimo": "MIMO without SIM"}
PAPER = {
    "sim_optimisation": {"joint": 3.0, "phase_only": 1.9, "power_only": 0.0},
    "dqn_convergence": {"at_50_m": 10.0, "converged_m": 4.0, "after_episode": 400, "corridor": "no obstacles"},
    "sim_vs_mimo": {"better_than_mimo": ["L5_K9", "L5_K16"], "worse_than_mimo": ["L3_K4", "L5_K4", "L7_K4"]},
    "rate_vs_config": {"L3_K4_spacing_0.05_bps": 1.5, "L3_K4_spacing_0.01_bps": 21.2},
    "schemes_five": {"dt_gain_over_no_comm_pct": 8.3},
    "sync_frequency": {"deviation_change_4_syncs_vs_0_pct": -10.0},
}
DPI = 110
FORMATS = ("png", "pdf", "svg")
"""The image formats of `aam figures --format`."""

EVTOL_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf",
                 "#aec7e8")
"""One colour per eVTOL (matplotlib's tab10, its grey replaced), cycled beyond ten."""
EVTOL_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">")
SERIES_COLOURS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02", "#a6761d", "#000000")
"""Colours of the compared series (schemes, SIM configurations, logs): ColorBrewer Dark2 and black, none of them an
eVTOL colour."""
SERIES_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
SCHEME_STYLE = {"dt": (SERIES_COLOURS[0], "o"), "predetermined": (SERIES_COLOURS[1], "s"),
                "no_comm": (SERIES_COLOURS[2], "^"), "dqn": (SERIES_COLOURS[0], "o"),
                "fixed": (SERIES_COLOURS[1], "s"), "joint": (SERIES_COLOURS[0], "o"),
                "phase_only": (SERIES_COLOURS[1], "s"), "power_only": (SERIES_COLOURS[2], "^"),
                "mimo": (SERIES_COLOURS[7], "x")}
"""(colour, marker) of each scheme's series."""
GEOMETRY_COLOURS = {"corridor": "0.45", "centreline": "0.65", "obstacle": "0.55", "ground": "#8b5a2b"}


class FiguresError(RuntimeError):
    """A figure that cannot be made: names the missing input and how to provide it."""



def _int_at_least(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < minimum:
        raise ValueError(f"{name}: must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _int_tuple(name: str, value: object, minimum: int, square: bool = False) -> tuple[int, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or not value:
        raise ValueError(f"{name}: must be a non-empty sequence of integers >= {minimum}, got {value!r}")
    out = tuple(_int_at_least(name, v, minimum) for v in value)
    if square and any(math.isqrt(v) ** 2 != v for v in out):
        raise ValueError(f"{name}: atoms per layer must be square numbers (1, 4, 9, 16, ...), got {list(out)}")
    if len(set(out)) != len(out):
        raise ValueError(f"{name}: a value is listed more than once: {list(out)}")
    return out


@dataclass(frozen=True)
class FigureSettings:
    """What the figures compute. Defaults: the full set; `quick` gives the ``--quick`` set.

    seeds: seeds of the batch figures (None: the grid files' own, 10); restarts, sim_seed: of the SIM comparisons
    (``compare_sim_schemes``); sim_slots: slots of the centreline trajectory (None: the scenario's 30); sim_configs:
    (L, K) of sim_vs_mimo; layers_sweep, atoms_sweep (at ``atoms_layers`` layers), spacing_sweep (m, for each of
    ``spacing_layers``): the axes of rate_vs_config; flight_slots: slots flown by trajectories_dqn (None: all);
    sync_every: the values of sync_frequency (None: the grid file's); moving_average: window (episodes) of
    dqn_convergence; workers: batch processes; logs_dir: training logs (None: assets/policies); policy: the DQN
    checkpoint of trajectories_dqn (None: ``batch.cases.policy_path``); case_fn: the batch case function; grids_dir:
    the grid files (None: scenarios/grids).
    """

    seeds: int | None = None
    restarts: int = 3
    sim_seed: int = 0
    sim_slots: int | None = None
    sim_configs: tuple[tuple[int, int], ...] = ((3, 4), (5, 4), (7, 4), (5, 9), (5, 16))
    layers_sweep: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7)
    atoms_sweep: tuple[int, ...] = (4, 9, 16)
    atoms_layers: int = 5
    spacing_sweep: tuple[float, ...] = (0.005, 0.01, 0.02, 0.03, 0.05)
    spacing_layers: tuple[int, ...] = (3, 5, 7)
    flight_slots: int | None = None
    sync_every: tuple[int, ...] | None = None
    moving_average: int = 20
    workers: int = 2
    logs_dir: Path | None = None
    policy: Path | None = None
    case_fn: str = DEFAULT_CASE_FN
    grids_dir: Path | None = None

    def __post_init__(self) -> None:
        if self.seeds is not None:
            object.__setattr__(self, "seeds", _int_at_least("seeds", self.seeds, 1))
        object.__setattr__(self, "restarts", _int_at_least("restarts", self.restarts, 0))
        object.__setattr__(self, "sim_seed", _int_at_least("sim_seed", self.sim_seed, 0))
        for name in ("sim_slots", "flight_slots"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _int_at_least(name, getattr(self, name), 1))
        configs = self.sim_configs
        if isinstance(configs, (str, bytes)) or not isinstance(configs, Sequence) or not configs \
                or not all(isinstance(c, Sequence) and len(c) == 2 for c in configs):
            raise ValueError(f"sim_configs: must be a non-empty sequence of (layers, atoms_per_layer) pairs, "
                             f"got {configs!r}")
        pairs = tuple((_int_at_least("sim_configs layers", c[0], 1),
                       _int_tuple("sim_configs atoms_per_layer", (c[1],), 1, square=True)[0]) for c in configs)
        if len(set(pairs)) != len(pairs):
            raise ValueError(f"sim_configs: a configuration is listed more than once: {list(pairs)}")
        object.__setattr__(self, "sim_configs", pairs)
        object.__setattr__(self, "layers_sweep", _int_tuple("layers_sweep", self.layers_sweep, 1))
        object.__setattr__(self, "atoms_sweep", _int_tuple("atoms_sweep", self.atoms_sweep, 1, square=True))
        object.__setattr__(self, "atoms_layers", _int_at_least("atoms_layers", self.atoms_layers, 1))
        object.__setattr__(self, "spacing_layers", _int_tuple("spacing_layers", self.spacing_layers, 1))
        sp = self.spacing_sweep
        if isinstance(sp, (str, bytes)) or not isinstance(sp, Sequence) or not sp or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0 for v in sp):
            raise ValueError(f"spacing_sweep: must be a non-empty sequence of layer spacings > 0 (m), got {sp!r}")
        object.__setattr__(self, "spacing_sweep", tuple(float(v) for v in sp))
        if self.sync_every is not None:
            object.__setattr__(self, "sync_every", _int_tuple("sync_every", self.sync_every, 1))
        object.__setattr__(self, "moving_average", _int_at_least("moving_average", self.moving_average, 1))
        object.__setattr__(self, "workers", _int_at_least("workers", self.workers, 1))
        for name in ("logs_dir", "policy", "grids_dir"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, Path(getattr(self, name)))
        if not isinstance(self.case_fn, str) or ":" not in self.case_fn:
            raise ValueError(f"case_fn: must be 'module:function' or 'file.py:function', got {self.case_fn!r}")

    @classmethod
    def quick(cls, **changes: Any) -> FigureSettings:
        """The ``--quick`` set (2 seeds, 1 restart, the SIM at 10 positions along the corridor instead of 30, fewer
        L and spacings, sync_every 30/10/6), with `changes`."""
        base: dict[str, Any] = {"seeds": 2, "restarts": 1, "sim_slots": 10, "layers_sweep": (1, 3, 5, 7),
                                "spacing_sweep": (0.01, 0.03, 0.05), "sync_every": (30, 10, 6)}
        base.update(changes)
        return cls(**base)

    def to_json(self) -> dict[str, Any]:
        """The settings as JSON-ready values (paths as strings)."""
        out = dataclasses.asdict(self)
        return {k: (str(v) if isinstance(v, Path) else v) for k, v in out.items()}


@dataclass
class Drawn:
    """A computed figure: the matplotlib figure, the CSV table and the headline numbers."""

    figure: Any
    header: list[str]
    rows: list[list[Any]]
    headline: dict[str, Any]
