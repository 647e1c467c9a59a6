"""`aam figures`: the figures of the paper's Section V (Performance Evaluation), each as a PNG and a CSV.

    aam figures [--quick] [--out render/figures] [--from-batch DIR] [--seeds N] [--workers N] [--only NAME,...]
                [--logs DIR] [--policy PATH]

Every figure is computed here (or read from batch results) and written as ``<out>/<name>.png`` and
``<out>/<name>.csv``; ``<out>/figures.json`` holds, per figure, its status ("ok" or "error" with the reason), its
files and its headline numbers (what the README's results table quotes). A figure whose input is missing (no
training log, no trained policy, failed batch cases) is reported as an error and not drawn: no curve is ever made
up. Rates are in bit/s/Hz; a "sum rate" is Σ_m R_m of one slot, and a run's sum rate is the mean over its slots
(``metrics.sum_rate_bps_hz``). Standard deviations are sample standard deviations (ddof 1) over seeds, empty
where there is a single seed. CSV numbers are written in full precision (Python ``repr``); an empty cell is
undefined.

Figures and the columns of their CSV (one row per plotted point):

``sim_optimisation`` — Fig. "Transmission rate comparison of different SIM communication optimizations". One
    ``comm.compare_sim_schemes`` call on the three_obstacles centreline trajectory (``cli.centreline_positions``: the
    platoon flown along its lanes, evenly over N slots) with the scenario's SIM (L = 5, K = 4). Left panel: mean
    over the slots of the slot sum rate against the iteration of each scheme's own algorithm (joint: block-
    coordinate rounds of Alg. 2 + Alg. 3, started from the best of the baselines' solutions and the restarts;
    phase-only: Alg. 3 steps; power-only: Alg. 2 iterations; a scheme that has stopped keeps its final value).
    Right panel: the converged slot sum rate against the slot.
    Columns: ``panel`` ("iteration" | "slot"), ``x`` (iteration or slot index), ``joint_bps_hz``,
    ``phase_only_bps_hz``, ``power_only_bps_hz``.
``dqn_convergence`` — Fig. "Mean distance deviation of the eVTOL with the proposed DQN-based flight control". The
    committed training logs (``assets/policies/<name>.csv``, or ``--logs DIR``: ``DIR/*.csv`` and
    ``DIR/*/train_log.csv``): each episode's mean deviation and its trailing moving average over the last
    ``moving_average`` episodes (fewer at the start). Columns: ``log``, ``episode``, ``mean_deviation_m``,
    ``moving_average_m``.
``sim_vs_mimo`` — Fig. "Transmission rate of SIM v.s. that of without SIM". Slot sum rate against the slot on the
    same trajectory for the SIM configurations (L, K) = (3, 4), (5, 4), (7, 4), (5, 9), (5, 16) (thickness 0.05 m,
    joint optimisation) and the MIMO station without SIM (Alg. 2 powers). Columns: ``slot``,
    ``L<L>_K<K>_bps_hz`` per configuration, ``mimo_bps_hz``.
``rate_vs_config`` — Fig. "Transmission rate v.s. different SIM configurations". The run's sum rate (mean over
    slots of the slot sum rate, joint optimisation) against L (K = 4, thickness 0.05 m), against K (L = 5,
    thickness 0.05 m) and against the layer spacing Thick/L for several L (K = 4; thickness = L · spacing). Columns:
    ``panel`` ("layers" | "atoms" | "spacing"), ``layers``, ``atoms_per_layer``, ``thickness_m``, ``spacing_m``,
    ``sum_rate_bps_hz``.
``trajectories_dqn`` — Fig. "DQN-based CPF method can maintain the eVTOL trajectory in the corridor". three_obstacles
    flown by ``runner.run`` with the committed DQN (``cases.policy_path``) and with the fixed initial gains (CPF
    without DQN), top view (x-y) and side view (x-z), positions at the guidance rate. The corridor boundary
    (centreline ± radius along the cross-section axes) and the obstacles (at t = 0) come from the scenario file.
    Columns: ``scheme`` ("dqn" | "fixed"), ``time_s``, then ``x<i>_m``, ``y<i>_m``, ``z<i>_m`` per eVTOL i.
``schemes_three`` / ``schemes_five`` — Figs. "Transmission rate with different flight control schemes" and
    "Different flight control schemes with 5 obstacles". The batch grid ``scenarios/grids/schemes.toml`` (dt,
    predetermined, no_comm; dt syncs every 10 slots; crosswind, gusts and sensor noise): the slot sum rate, mean
    over the seeds with a ± 1 std band, and the slot-boundary trajectories (top view) of the lowest seed. Only
    seeds with ok results for all three schemes are used (paired comparison). Columns: ``scheme``, ``slot``
    (0..N: slot n's rate and the positions at its start; on row N, the final positions, the rate cells are
    empty), ``time_s``, ``sum_rate_mean_bps_hz``, ``sum_rate_std_bps_hz``, ``n_seeds``, ``trajectory_seed``,
    then ``x<i>_m``, ``y<i>_m``, ``z<i>_m`` per eVTOL i.
``sync_frequency`` — Fig. "Impact of DT synchronization in a corridor with three obstacles". The batch grid
    ``scenarios/grids/sync_frequency.toml``: dt on three_obstacles with sync_every f, which gives
    floor((N − 1)/f) syncs at n = f, 2f, ... < N (``twin.syncs_for``); on N = 30 slots f = 30, 15, 10, 8, 6, 5 is
    0, 1, 2, 3, 4, 5 syncs (0 syncs: the plan made before entry, i.e. the predetermined scheme); ``--quick`` runs
    f = 30, 10, 6 (the paper's 0, 2, 4). Run sum rate and mean deviation, mean ± std over the seeds, against the
    number of syncs (points with ± 1 std error bars). Columns: ``syncs``, ``sync_every``,
    ``sum_rate_mean_bps_hz``, ``sum_rate_std_bps_hz``, ``mean_deviation_mean_m``, ``mean_deviation_std_m``,
    ``n_seeds``.

figures.json: ``{"out", "quick", "from_batch", "settings", "wall_s", "figures": {name: {"status", "png", "csv",
"wall_s", "headline"} | {"status": "error", "error"}}}``; file names are relative to ``out``. Headline keys:

* sim_optimisation: ``final_bps_hz`` {joint, phase_only, power_only, mimo} (mean over slots of the converged slot
  sum rate), ``total_bps_hz`` (Σ over slots), ``iterations`` per scheme, ``slots``, ``restarts``, ``paper``.
* dqn_convergence: per log {``episodes``, ``first_m``, ``moving_average_at_50_m``, ``final_moving_average_m``
  (the converged deviation), ``min_moving_average_m``}, ``window``, ``paper``.
* sim_vs_mimo: ``mean_bps_hz`` and ``total_bps_hz`` per configuration and mimo, ``better_than_mimo``, ``paper``.
* rate_vs_config: ``vs_layers`` {L: rate}, ``vs_atoms`` {K: rate}, ``vs_spacing`` {"L<L>": {spacing: rate}},
  ``paper``.
* trajectories_dqn: per scheme (dqn, fixed) ``mean_deviation_m``, ``max_deviation_m``, ``time_outside_corridor_s``,
  ``collisions``, ``min_obstacle_clearance_m``, ``sum_rate_bps_hz``, ``path_length_m``; ``policy``.
* schemes_three / schemes_five: per scheme {``sum_rate_bps_hz``, ``mean_deviation_m``: {n, mean, std, ci95_low,
  ci95_high}, ``collisions``, ``policy``}, ``seeds``, ``dt_gain_over_no_comm_pct``,
  ``dt_gain_over_predetermined_pct``, ``failed_cases``, ``source``.
* sync_frequency: ``by_syncs`` {syncs: {sync_every, sum_rate_bps_hz, mean_deviation_m (as above), syncs_recorded}},
  ``deviation_change_pct`` (most syncs against none), ``seeds``, ``failed_cases``, ``source``.

Batches: the multi-seed figures run their grid with ``batch.run_batch`` (``--workers`` processes) into
``<out>/batch/<grid>-<n>seeds-<digest>``, where the digest covers the cases, the case function and the policy
checkpoints that ``cases.run_case`` flies (a new checkpoint gets a fresh folder instead of stale results); a
rerun resumes (finished cases are skipped, failed ones retried). ``--from-batch DIR`` runs nothing for these
figures: it reads every ``results.jsonl`` in DIR and in its subfolders (two levels) and uses the cases that match
the grid's scenarios, schemes and fixed parameters, with whatever seeds (and, for sync_frequency, whatever
sync_every values) it finds. The other figures are always computed (seconds).

``--quick``: 2 seeds, 1 restart, fewer L and spacing values, sync_every 30, 10, 6 (a few minutes on 2 cores); the
full set uses the grid files' 10 seeds. matplotlib (the ``figures`` extra) is imported lazily and drawn through
the Agg canvas without pyplot.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import hashlib
import importlib.util
import io
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

__all__ = ["DEFAULT_CASE_FN", "FIGURES", "FigureSettings", "FiguresError", "FiguresReport", "add_figures_parser",
           "main_figures", "make_figures", "moving_average", "run_figures"]

FIGURES: tuple[str, ...] = ("sim_optimisation", "dqn_convergence", "sim_vs_mimo", "rate_vs_config",
                            "trajectories_dqn", "schemes_three", "schemes_five", "sync_frequency")
"""The figures, in the order they are made."""

DEFAULT_CASE_FN = "aam_mujoco.cases:run_case"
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


class FiguresError(RuntimeError):
    """A figure that cannot be made: names the missing input and how to provide it."""


# ---------------------------------------------------------------------------------------------------- settings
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
    """What the figures compute. Defaults: the full set; :meth:`quick` gives the ``--quick`` set.

    seeds: seeds of the batch figures (None: the grid files' own, 10); restarts, sim_seed: of the SIM comparisons
    (``compare_sim_schemes``); sim_slots: slots of the centreline trajectory (None: the scenario's 30); sim_configs:
    (L, K) of sim_vs_mimo; layers_sweep, atoms_sweep (at ``atoms_layers`` layers), spacing_sweep (m, for each of
    ``spacing_layers``): the axes of rate_vs_config; flight_slots: slots flown by trajectories_dqn (None: all);
    sync_every: the values of sync_frequency (None: the grid file's); moving_average: window (episodes) of
    dqn_convergence; workers: batch processes; logs_dir: training logs (None: assets/policies); policy: the DQN
    checkpoint of trajectories_dqn (None: ``cases.policy_path``); case_fn: the batch case function; grids_dir:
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
        """The ``--quick`` set (2 seeds, 1 restart, fewer L and spacings, sync_every 30/10/6), with `changes`."""
        base: dict[str, Any] = {"seeds": 2, "restarts": 1, "layers_sweep": (1, 3, 5, 7),
                                "spacing_sweep": (0.01, 0.03, 0.05), "sync_every": (30, 10, 6)}
        base.update(changes)
        return cls(**base)

    def to_json(self) -> dict[str, Any]:
        """The settings as JSON-ready values (paths as strings)."""
        out = dataclasses.asdict(self)
        return {k: (str(v) if isinstance(v, Path) else v) for k, v in out.items()}


# ---------------------------------------------------------------------------------------------------- plotting
def _matplotlib() -> tuple[Any, Any]:
    """(Figure, FigureCanvasAgg) from matplotlib, or FiguresError with the install hint."""
    try:
        import matplotlib  # noqa: F401
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise FiguresError(f"matplotlib is not installed; the figures need it: {MATPLOTLIB_HINT}") from None
    return Figure, FigureCanvasAgg


def _new_figure(nrows: int, ncols: int, size: tuple[float, float], **kwargs: Any) -> tuple[Any, np.ndarray]:
    figure_cls, canvas_cls = _matplotlib()
    fig = figure_cls(figsize=size, layout="constrained")
    canvas_cls(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kwargs)
    return fig, axes


def _png_bytes(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def _draw_geometry(ax: Any, scenario: Any, view: str) -> None:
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


def _draw_platoon(ax: Any, positions: np.ndarray, view: str, marker: str = "") -> None:
    """One line per eVTOL of positions (T, M, 3)."""
    j = 1 if view == "xy" else 2
    for i in range(positions.shape[1]):
        ax.plot(positions[:, i, 0], positions[:, i, j], lw=1.2, marker=marker, ms=2.5, color=f"C{(i + 1) % 10}",
                label=f"eVTOL {i}")


# ---------------------------------------------------------------------------------------------------- CSV
def _cell(value: Any) -> str:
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


def _csv_text(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        if len(row) != len(header):
            raise AssertionError(f"CSV row of {len(row)} cells for {len(header)} columns")
        writer.writerow([_cell(v) for v in row])
    return buf.getvalue()


def _position_columns(m: int) -> list[str]:
    return [f"{a}{i}_m" for i in range(m) for a in "xyz"]


@dataclass
class _Drawn:
    """A computed figure: the matplotlib figure, the CSV table and the headline numbers."""

    figure: Any
    header: list[str]
    rows: list[list[Any]]
    headline: dict[str, Any]


# ---------------------------------------------------------------------------------------------------- context
def _stats(values: Sequence[float]) -> dict[str, Any]:
    """n, mean, sample std and the 95 % Student-t interval (batch.mean_std_ci; None where undefined)."""
    from .batch import mean_std_ci

    n, mean, std, lo, hi = mean_std_ci([float(v) for v in values])

    def clean(x: float) -> float | None:
        return float(x) if math.isfinite(x) else None

    return {"n": n, "mean": clean(mean), "std": clean(std), "ci95_low": clean(lo), "ci95_high": clean(hi)}


@dataclass
class _BatchData:
    """Ok result lines of a grid (id -> line), the failed lines and where they came from."""

    grid: Any
    ok: dict[str, dict]
    failed: dict[str, dict]
    source: str


@dataclass
class _Context:
    out: Path
    settings: FigureSettings
    from_batch: Path | None
    progress: TextIO | None
    _scenarios: dict[str, Any] = field(default_factory=dict)
    _sim: dict[tuple, Any] = field(default_factory=dict)
    _positions: Any = None
    _batches: dict[str, _BatchData] = field(default_factory=dict)
    _collected: tuple[dict[str, dict], dict[str, dict]] | None = None

    def say(self, text: str) -> None:
        if self.progress is not None:
            print(text, file=self.progress, flush=True)

    # -- scenarios and SIM comparisons --------------------------------------------------------------------------
    def scenario(self, name: str) -> Any:
        if name not in self._scenarios:
            from .paths import scenario_path
            from .scenario import load

            self._scenarios[name] = load(scenario_path(name))
        return self._scenarios[name]

    def positions(self) -> np.ndarray:
        if self._positions is None:
            from .cli import centreline_positions

            self._positions = centreline_positions(self.scenario(SIM_SCENARIO), self.settings.sim_slots)
        return self._positions

    def comparison(self, layers: int, atoms: int, thickness: float) -> Any:
        """compare_sim_schemes on the centreline trajectory for one SIM configuration (cached per call of make)."""
        key = (int(layers), int(atoms), round(float(thickness), 12))
        if key not in self._sim:
            from .comm import SimChannel, compare_sim_schemes

            base = self.scenario(SIM_SCENARIO).sim
            config = dataclasses.replace(base, layers=key[0], atoms_per_layer=key[1], thickness=key[2])
            self._sim[key] = compare_sim_schemes(SimChannel(config), self.positions(), restarts=self.settings.restarts,
                                             seed=self.settings.sim_seed)
        return self._sim[key]

    # -- batches ------------------------------------------------------------------------------------------------
    def grid(self, name: str) -> Any:
        """The grid file scenarios/grids/<name>.toml validated against the case space, with the settings' seeds
        (and, for sync_frequency, sync_every values) applied."""
        from . import cases
        from .grid import CaseSpace, load_grid
        from .paths import scenarios_dir

        folder = self.settings.grids_dir or scenarios_dir() / "grids"
        space = CaseSpace(schemes=cases.SCHEMES, parameters=cases.PARAMETERS, scenarios=tuple(cases.scenario_names()),
                          case_fn=self.settings.case_fn)
        grid = load_grid(folder / f"{name}.toml", space)
        if self.settings.seeds is not None:
            grid = dataclasses.replace(grid, seeds=tuple(range(self.settings.seeds)))
        if name == "sync_frequency" and self.settings.sync_every is not None:
            sweep = tuple((k, v) for k, v in grid.sweep if k != "twin.sync_every")
            grid = dataclasses.replace(grid, sweep=(("twin.sync_every", tuple(self.settings.sync_every)),) + sweep)
        return grid

    def batch(self, name: str) -> _BatchData:
        """Runs (or, with from_batch, reads) the grid `name`; cached per call of make."""
        if name in self._batches:
            return self._batches[name]
        grid = self.grid(name)
        if self.from_batch is not None:
            ok, failed = self._collect()
            data = _BatchData(grid, ok, failed, str(self.from_batch))
        else:
            data = self._run_grid(grid)
        self._batches[name] = data
        return data

    def _run_grid(self, grid: Any) -> _BatchData:
        from .batch import read_results, run_batch
        from .grid import canonical_json

        if self.settings.case_fn == DEFAULT_CASE_FN and importlib.util.find_spec("aam_mujoco.twin") is None:
            raise FiguresError("the digital-twin schemes need aam_mujoco.twin, which is not importable in this "
                               "checkout; this figure cannot be made yet")
        policies = _policy_fingerprint(grid.scenarios) if self.settings.case_fn == DEFAULT_CASE_FN else []
        ids = [c["id"] for c in grid.cases()]
        digest = hashlib.sha256(canonical_json({"ids": ids, "case_fn": grid.case_fn, "record": list(grid.record),
                                                "policies": policies}).encode()).hexdigest()[:10]
        folder = self.out / "batch" / f"{grid.name}-{len(grid.seeds)}seeds-{digest}"
        self.say(f"batch {grid.name}: {len(ids)} cases into {folder} ({self.settings.workers} workers)")
        report = run_batch(grid, folder, workers=self.settings.workers, retry_failed=True, progress=self.progress)
        if report.interrupted:
            raise KeyboardInterrupt(f"batch {grid.name} interrupted; rerun to resume from {folder}")
        records = read_results(folder)
        wanted = set(ids)
        ok = {i: r for i, r in records.items() if i in wanted and r["status"] == "ok"}
        failed = {i: r for i, r in records.items() if i in wanted and r["status"] != "ok"}
        return _BatchData(grid, ok, failed, str(folder))

    def _collect(self) -> tuple[dict[str, dict], dict[str, dict]]:
        """Every results line under from_batch (the folder, its subfolders, theirs): (ok by id, failed by id)."""
        if self._collected is not None:
            return self._collected
        from .batch import RESULTS, read_results

        root = self.from_batch
        assert root is not None
        if not root.is_dir():
            raise FiguresError(f"--from-batch {root}: no such folder")
        files = sorted({p for p in (root / RESULTS, *root.glob(f"*/{RESULTS}"), *root.glob(f"*/*/{RESULTS}"))
                        if p.is_file()})
        if not files:
            raise FiguresError(f"--from-batch {root}: no {RESULTS} in it or in its subfolders (run `aam figures` "
                               f"or `aam batch scenarios/grids/<grid>.toml --out DIR` first)")
        ok: dict[str, dict] = {}
        origin: dict[str, Path] = {}
        failed: dict[str, dict] = {}
        for path in files:
            for cid, rec in read_results(path).items():
                if rec["status"] != "ok":
                    failed.setdefault(cid, rec)
                    continue
                if cid in ok and ok[cid].get("result") != rec.get("result"):
                    raise FiguresError(f"--from-batch {root}: case {cid} has different results in {origin[cid]} and "
                                       f"{path} (batches flown with different policies or code?); point "
                                       f"--from-batch at one batch folder")
                ok[cid] = rec
                origin[cid] = path
        failed = {i: r for i, r in failed.items() if i not in ok}
        self._collected = (ok, failed)
        return self._collected


def _policy_fingerprint(scenarios: Sequence[str]) -> list[list[str]]:
    """[[file name, sha256]] of the DQN checkpoints cases.run_case flies on these scenarios (empty: fixed gains)."""
    from .cases import policy_path

    seen: dict[str, str] = {}
    for name in scenarios:
        for no_comm in (False, True):
            path = policy_path(name, no_comm=no_comm)
            if path is not None and path.name not in seen:
                seen[path.name] = hashlib.sha256(path.read_bytes()).hexdigest()
    return [[k, v] for k, v in sorted(seen.items())]


def _params_match(params: Mapping[str, Any], want: Mapping[str, Any], ignore: Sequence[str] = ()) -> bool:
    """Whether `params`, less the keys `ignore`, equal `want` (canonical JSON)."""
    from .grid import canonical_json

    rest = {k: v for k, v in params.items() if k not in ignore}
    return canonical_json(rest) == canonical_json({k: v for k, v in want.items() if k not in ignore})


def _matching(data: _BatchData, scenario: str, scheme: str, params: Mapping[str, Any],
              ignore: Sequence[str] = ()) -> tuple[list[dict], list[dict]]:
    """(ok lines, failed lines) of the cases of (scenario, scheme) whose params, less the keys `ignore`, equal
    `params` (less the same keys)."""
    def match(rec: dict) -> bool:
        case = rec["case"]
        return (case["scenario"] == scenario and case["scheme"] == scheme
                and _params_match(case["params"], params, ignore))

    return [r for r in data.ok.values() if match(r)], [r for r in data.failed.values() if match(r)]


def _by_seed(lines: Sequence[dict]) -> dict[int, dict]:
    return {int(r["case"]["seed"]): r for r in lines}


def _slot_sums(rec: dict, where: str) -> np.ndarray:
    """Per-slot sum rates (N,) of a result line."""
    traj = rec.get("result", {}).get("trajectory")
    rates = None if traj is None else traj.get("rates")
    if rates is None:
        raise FiguresError(f"{where}: case {rec['id']} has no recorded per-slot rates (result.trajectory.rates); "
                           f"the grid must record 'trajectory'")
    return np.asarray(rates, dtype=float).sum(axis=1)


def _slot_positions(rec: dict, where: str) -> np.ndarray:
    traj = rec.get("result", {}).get("trajectory")
    pos = None if traj is None else traj.get("slot_positions")
    if pos is None:
        raise FiguresError(f"{where}: case {rec['id']} has no recorded trajectory (result.trajectory.slot_positions)")
    return np.asarray(pos, dtype=float)


def _metric(rec: dict, key: str, where: str) -> float:
    value = rec.get("result", {}).get("metrics", {}).get(key)
    if value is None:
        raise FiguresError(f"{where}: case {rec['id']} has no metrics.{key}")
    return float(value)


def _failure_note(failed: Sequence[dict]) -> dict[str, Any]:
    if not failed:
        return {"count": 0}
    return {"count": len(failed), "first_error": failed[0].get("error", "")}


# ---------------------------------------------------------------------------------------------------- figures
def _fig_sim_optimisation(ctx: _Context) -> _Drawn:
    scenario = ctx.scenario(SIM_SCENARIO)
    cfg = scenario.sim
    comp = ctx.comparison(cfg.layers, cfg.atoms_per_layer, cfg.thickness)
    schemes = ("joint", "phase_only", "power_only")
    hist = {k: comp.results[k].history.mean(axis=1) for k in schemes}
    length = max(len(h) for h in hist.values())
    filled = {k: np.concatenate([h, np.full(length - len(h), h[-1])]) for k, h in hist.items()}
    slots = {k: comp.results[k].slot_sum_rates for k in schemes}
    n = len(slots["joint"])
    header = ["panel", "x"] + [f"{k}_bps_hz" for k in schemes]
    rows = [["iteration", i] + [filled[k][i] for k in schemes] for i in range(length)]
    rows += [["slot", i] + [slots[k][i] for k in schemes] for i in range(n)]

    fig, axes = _new_figure(1, 2, (11.0, 4.2))
    ax_it, ax_sl = axes[0]
    it = np.arange(length)
    for i, k in enumerate(schemes):
        ax_it.plot(it, filled[k], color=f"C{i}", lw=1.6, label=SIM_LABELS[k])
        ax_sl.plot(np.arange(n), slots[k], color=f"C{i}", lw=1.4, marker="o", ms=3, label=SIM_LABELS[k])
    ax_it.set_xscale("symlog", linthresh=1.0)
    ax_it.set_xlabel("iteration (joint: BCD round; phase only: Alg. 3 step; power only: Alg. 2 iteration)")
    ax_it.set_ylabel("sum rate, mean over slots (bit/s/Hz)")
    ax_it.set_title("(a) convergence")
    ax_sl.set_xlabel("slot")
    ax_sl.set_ylabel("slot sum rate (bit/s/Hz)")
    ax_sl.set_title("(b) along the trajectory")
    for ax in (ax_it, ax_sl):
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"SIM optimisation on the {SIM_SCENARIO} centreline (L={cfg.layers}, K={cfg.atoms_per_layer}, "
                 f"{n} slots)")
    headline = {
        "final_bps_hz": {k: float(comp.results[k].slot_sum_rates.mean()) for k in (*schemes, "mimo")},
        "total_bps_hz": {k: comp.results[k].sum_rate for k in (*schemes, "mimo")},
        "iterations": {k: len(hist[k]) - 1 for k in schemes},
        "slots": n, "restarts": ctx.settings.restarts, "paper": PAPER["sim_optimisation"],
    }
    return _Drawn(fig, header, rows, headline)


def _training_logs(folder: Path) -> dict[str, Path]:
    """name -> log file: folder/*.csv (name: the stem) and folder/*/train_log.csv (name: the subfolder)."""
    logs: dict[str, Path] = {}
    if folder.is_dir():
        for path in sorted(folder.glob("*.csv")):
            logs[path.stem] = path
        for path in sorted(folder.glob("*/train_log.csv")):
            logs.setdefault(path.parent.name, path)
    return logs


def _read_log(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(episode, mean_deviation_m) columns of a training log."""
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in ("episode", "mean_deviation_m") if c not in (reader.fieldnames or [])]
        if missing:
            raise FiguresError(f"training log {path}: no column {', '.join(missing)} (columns: "
                               f"{', '.join(reader.fieldnames or [])})")
        episodes, devs = [], []
        for line, row in enumerate(reader, start=2):
            try:
                episodes.append(int(row["episode"]))
                devs.append(float(row["mean_deviation_m"]))
            except (TypeError, ValueError):
                raise FiguresError(f"training log {path}, line {line}: episode and mean_deviation_m must be numbers, "
                                   f"got {row.get('episode')!r}, {row.get('mean_deviation_m')!r}") from None
    if not episodes:
        raise FiguresError(f"training log {path}: no episode rows")
    return np.asarray(episodes), np.asarray(devs, dtype=float)


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over the last `window` values (over all values so far for the first window − 1)."""
    x = np.asarray(values, dtype=float)
    c = np.concatenate([[0.0], np.cumsum(x)])
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def _fig_dqn_convergence(ctx: _Context) -> _Drawn:
    from .paths import assets_dir

    folder = ctx.settings.logs_dir or assets_dir() / "policies"
    logs = _training_logs(folder)
    if not logs:
        raise FiguresError(f"no DQN training log in {folder} (<name>.csv or <name>/train_log.csv with columns "
                           f"episode, mean_deviation_m): train a policy with `aam train` and commit its log there; "
                           f"the convergence figure is not drawn without one")
    w = ctx.settings.moving_average
    header = ["log", "episode", "mean_deviation_m", "moving_average_m"]
    rows: list[list[Any]] = []
    headline: dict[str, Any] = {"logs": {}, "window": w, "paper": PAPER["dqn_convergence"]}
    fig, axes = _new_figure(1, 1, (8.0, 4.5))
    ax = axes[0, 0]
    for i, (name, path) in enumerate(logs.items()):
        ep, dev = _read_log(path)
        ma = moving_average(dev, w)
        rows += [[name, int(e), float(d), float(m)] for e, d, m in zip(ep, dev, ma, strict=True)]
        ax.plot(ep, dev, color=f"C{i}", lw=0.7, alpha=0.35)
        ax.plot(ep, ma, color=f"C{i}", lw=2.0, label=f"{name} (moving average, {w} episodes)")
        at50 = ma[ep <= 50][-1] if np.any(ep <= 50) and ep.max() >= 50 else None
        headline["logs"][name] = {"file": str(path), "episodes": int(len(ep)), "first_m": float(dev[0]),
                                  "moving_average_at_50_m": None if at50 is None else float(at50),
                                  "final_moving_average_m": float(ma[-1]), "min_moving_average_m": float(ma.min())}
    ax.set_xlabel("training episode")
    ax.set_ylabel("mean distance deviation (m)")
    ax.set_title("DQN-based CPF flight control: convergence")
    ax.grid(alpha=0.3)
    ax.legend()
    return _Drawn(fig, header, rows, headline)


def _config_name(layers: int, atoms: int) -> str:
    return f"L{layers}_K{atoms}"


def _fig_sim_vs_mimo(ctx: _Context) -> _Drawn:
    thickness = ctx.scenario(SIM_SCENARIO).sim.thickness
    series = {}
    for layers, atoms in ctx.settings.sim_configs:
        series[_config_name(layers, atoms)] = ctx.comparison(layers, atoms, thickness).results["joint"].slot_sum_rates
    base = ctx.scenario(SIM_SCENARIO).sim
    mimo = ctx.comparison(base.layers, base.atoms_per_layer, thickness).results["mimo"].slot_sum_rates
    n = len(mimo)
    header = ["slot"] + [f"{k}_bps_hz" for k in series] + ["mimo_bps_hz"]
    rows = [[i] + [s[i] for s in series.values()] + [mimo[i]] for i in range(n)]
    fig, axes = _new_figure(1, 1, (8.0, 4.5))
    ax = axes[0, 0]
    for i, (name, s) in enumerate(series.items()):
        layers, atoms = name[1:].split("_K")
        ax.plot(np.arange(n), s, color=f"C{i}", lw=1.5, marker="o", ms=3, label=f"SIM L={layers}, K={atoms}")
    ax.plot(np.arange(n), mimo, color="k", lw=1.8, ls="--", label="MIMO without SIM")
    ax.set_xlabel("slot")
    ax.set_ylabel("slot sum rate (bit/s/Hz)")
    ax.set_title(f"SIM vs MIMO without SIM on the {SIM_SCENARIO} centreline (thickness {thickness:g} m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    means = {k: float(s.mean()) for k, s in series.items()}
    headline = {"mean_bps_hz": {**means, "mimo": float(mimo.mean())},
                "total_bps_hz": {**{k: float(s.sum()) for k, s in series.items()}, "mimo": float(mimo.sum())},
                "better_than_mimo": [k for k, v in means.items() if v > float(mimo.mean())],
                "paper": PAPER["sim_vs_mimo"]}
    return _Drawn(fig, header, rows, headline)


def _fig_rate_vs_config(ctx: _Context) -> _Drawn:
    s = ctx.settings
    thickness = ctx.scenario(SIM_SCENARIO).sim.thickness

    def rate(layers: int, atoms: int, thick: float) -> float:
        return float(ctx.comparison(layers, atoms, thick).results["joint"].slot_sum_rates.mean())

    header = ["panel", "layers", "atoms_per_layer", "thickness_m", "spacing_m", "sum_rate_bps_hz"]
    rows: list[list[Any]] = []
    for layers in s.layers_sweep:
        rows.append(["layers", layers, 4, thickness, thickness / layers, rate(layers, 4, thickness)])
    for atoms in s.atoms_sweep:
        rows.append(["atoms", s.atoms_layers, atoms, thickness, thickness / s.atoms_layers,
                     rate(s.atoms_layers, atoms, thickness)])
    for layers in s.spacing_layers:
        for spacing in s.spacing_sweep:
            thick = round(layers * spacing, 12)
            rows.append(["spacing", layers, 4, thick, spacing, rate(layers, 4, thick)])

    fig, axes = _new_figure(1, 3, (13.0, 4.0))
    a, b, c = axes[0]
    pa = [r for r in rows if r[0] == "layers"]
    a.plot([r[1] for r in pa], [r[5] for r in pa], "o-", color="C0")
    a.set_xlabel("layers L")
    a.set_title(f"(a) K = 4, Thick = {thickness:g} m")
    pb = [r for r in rows if r[0] == "atoms"]
    b.plot([r[2] for r in pb], [r[5] for r in pb], "s-", color="C1")
    b.set_xlabel("meta-atoms per layer K")
    b.set_title(f"(b) L = {s.atoms_layers}, Thick = {thickness:g} m")
    for i, layers in enumerate(s.spacing_layers):
        pc = [r for r in rows if r[0] == "spacing" and r[1] == layers]
        c.plot([r[4] for r in pc], [r[5] for r in pc], "^-", color=f"C{i + 2}", label=f"L = {layers}")
    c.set_xlabel("layer spacing Thick/L (m)")
    c.set_title("(c) K = 4, Thick = L x spacing")
    c.legend()
    for ax in (a, b, c):
        ax.set_ylabel("sum rate, mean over slots (bit/s/Hz)")
        ax.grid(alpha=0.3)
    headline = {
        "vs_layers": {str(r[1]): r[5] for r in pa},
        "vs_atoms": {str(r[2]): r[5] for r in pb},
        "vs_spacing": {f"L{layers}": {repr(r[4]): r[5] for r in rows if r[0] == "spacing" and r[1] == layers}
                       for layers in s.spacing_layers},
        "paper": PAPER["rate_vs_config"],
    }
    return _Drawn(fig, header, rows, headline)


def _fig_trajectories_dqn(ctx: _Context) -> _Drawn:
    from .cases import policy_path
    from .envs.policy import checkpoint_policy
    from .runner import DivergenceError, run

    scenario = ctx.scenario(SIM_SCENARIO)
    path = ctx.settings.policy or policy_path(SIM_SCENARIO)
    if path is None or not Path(path).is_file():
        where = path if path is not None else "assets/policies/three_obstacles.pt"
        raise FiguresError(f"no trained DQN checkpoint at {where}: train one (aam train three_obstacles --out DIR) "
                           f"and commit DIR/checkpoint.pt as assets/policies/three_obstacles.pt; the trajectory "
                           f"figure needs the DQN")
    results = {}
    try:
        results["dqn"] = run(scenario, slots=ctx.settings.flight_slots, scheme="dqn",
                             policy=checkpoint_policy(path, scenario))
        results["fixed"] = run(scenario, slots=ctx.settings.flight_slots, scheme="fixed")
    except DivergenceError as err:
        raise FiguresError(f"{SIM_SCENARIO}: a flight diverged: {err}") from None
    m = scenario.platoon.count
    header = ["scheme", "time_s"] + _position_columns(m)
    rows: list[list[Any]] = []
    for name, r in results.items():
        flat = r.positions.reshape(len(r.times), -1)
        rows += [[name, float(t)] + [float(v) for v in p] for t, p in zip(r.times, flat, strict=True)]
    fig, axes = _new_figure(2, 2, (13.0, 7.0))
    for col, name in enumerate(("dqn", "fixed")):
        for row, view in enumerate(("xy", "xz")):
            ax = axes[row, col]
            _draw_geometry(ax, scenario, view)
            _draw_platoon(ax, results[name].positions, view)
            ax.set_title(f"({'ab'[col]}) {SCHEME_LABELS[name]}: {'top view' if view == 'xy' else 'side view'}")
            ax.grid(alpha=0.2)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    keys = ("mean_deviation_m", "max_deviation_m", "time_outside_corridor_s", "collisions",
            "min_obstacle_clearance_m", "sum_rate_bps_hz", "path_length_m")
    headline: dict[str, Any] = {name: {k: r.metrics.get(k) for k in keys} for name, r in results.items()}
    headline["policy"] = str(path)
    headline["slots"] = results["dqn"].slots
    return _Drawn(fig, header, rows, headline)


def _fig_schemes(ctx: _Context, name: str) -> _Drawn:
    scenario_name = SCHEME_SCENARIOS[name]
    data = ctx.batch("schemes")
    grid = data.grid
    where = f"{name} ({data.source})"
    per_scheme, failed = {}, []
    for scheme in TWIN_SCHEME_ORDER:
        ok, bad = _matching(data, scenario_name, scheme, grid.fixed)
        per_scheme[scheme] = _by_seed(ok)
        failed += bad
    seeds = sorted(set.intersection(*(set(v) for v in per_scheme.values())))
    if not seeds:
        note = f"; {len(failed)} failed, first: {failed[0].get('error', '')}" if failed else ""
        raise FiguresError(f"{where}: no seed has ok results for all of {', '.join(TWIN_SCHEME_ORDER)} on "
                           f"{scenario_name} with {dict(grid.fixed)}{note}")
    scenario = ctx.scenario(scenario_name)
    rates = {k: np.stack([_slot_sums(per_scheme[k][s], where) for s in seeds]) for k in TWIN_SCHEME_ORDER}
    traj_seed = seeds[0]
    traj = {k: _slot_positions(per_scheme[k][traj_seed], where) for k in TWIN_SCHEME_ORDER}
    first = per_scheme["dt"][traj_seed]
    slot_s = float(first.get("result", {}).get("slot_s") or scenario.time.slot_s)
    m = traj["dt"].shape[1]
    header = ["scheme", "slot", "time_s", "sum_rate_mean_bps_hz", "sum_rate_std_bps_hz", "n_seeds",
              "trajectory_seed"] + _position_columns(m)
    rows: list[list[Any]] = []
    for k in TWIN_SCHEME_ORDER:
        r = rates[k]
        mean = r.mean(axis=0)
        std = r.std(axis=0, ddof=1) if len(seeds) > 1 else np.full(r.shape[1], np.nan)
        for n in range(traj[k].shape[0]):
            has = n < r.shape[1]
            rows.append([k, n, n * slot_s, mean[n] if has else None, std[n] if has else None, len(seeds),
                         traj_seed] + [float(v) for v in traj[k][n].ravel()])

    fig, axes = _new_figure(2, 2, (13.0, 7.5))
    ax = axes[0, 0]
    for i, k in enumerate(TWIN_SCHEME_ORDER):
        r = rates[k]
        x = np.arange(r.shape[1])
        mean = r.mean(axis=0)
        ax.plot(x, mean, color=f"C{i}", lw=1.6, label=f"{SCHEME_LABELS[k]}")
        if len(seeds) > 1:
            std = r.std(axis=0, ddof=1)
            ax.fill_between(x, mean - std, mean + std, color=f"C{i}", alpha=0.2, lw=0)
    ax.set_xlabel("slot")
    ax.set_ylabel("slot sum rate (bit/s/Hz)")
    ax.set_title(f"(a) transmission rate, mean ± std over {len(seeds)} seed(s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    for k, pos, label in zip(TWIN_SCHEME_ORDER, ((0, 1), (1, 0), (1, 1)), "bcd", strict=True):
        ax = axes[pos]
        _draw_geometry(ax, scenario, "xy")
        _draw_platoon(ax, traj[k], "xy", marker="o")
        ax.set_title(f"({label}) {SCHEME_LABELS[k]}: trajectory, seed {traj_seed}")
        ax.grid(alpha=0.2)
    axes[0, 1].legend(fontsize=7, loc="upper right")
    fig.suptitle(f"Flight control schemes on {scenario_name}")

    headline: dict[str, Any] = {"scenario": scenario_name, "seeds": seeds, "source": data.source}
    for k in TWIN_SCHEME_ORDER:
        recs = [per_scheme[k][s] for s in seeds]
        headline[k] = {
            "sum_rate_bps_hz": _stats([_metric(x, "sum_rate_bps_hz", where) for x in recs]),
            "mean_deviation_m": _stats([_metric(x, "mean_deviation_m", where) for x in recs]),
            "collisions": int(sum(_metric(x, "collisions", where) for x in recs)),
            "policy": sorted({str(x.get("result", {}).get("twin", {}).get("policy", "")) for x in recs}),
        }
    dt = headline["dt"]["sum_rate_bps_hz"]["mean"]
    for other in ("no_comm", "predetermined"):
        ref = headline[other]["sum_rate_bps_hz"]["mean"]
        headline[f"dt_gain_over_{other}_pct"] = 100.0 * (dt / ref - 1.0) if ref else None
    headline["failed_cases"] = _failure_note(failed)
    headline["paper"] = PAPER.get(name, {})
    return _Drawn(fig, header, rows, headline)


def _syncs(sync_every: int, slots: int) -> int:
    """Syncs of a dt run: the slot boundaries f, 2f, ... < N (twin.syncs_for)."""
    return len(range(int(sync_every), int(slots), int(sync_every)))


def _fig_sync_frequency(ctx: _Context) -> _Drawn:
    data = ctx.batch("sync_frequency")
    grid = data.grid
    where = f"sync_frequency ({data.source})"
    scenario_name = grid.scenarios[0]
    lines, failed = _matching(data, scenario_name, "dt", grid.fixed, ignore=("twin.sync_every",))
    wanted = dict(grid.sweep).get("twin.sync_every") if ctx.from_batch is None else None
    groups: dict[int, dict[int, dict]] = {}
    for rec in lines:
        f = rec["case"]["params"].get("twin.sync_every")
        if f is None or (wanted is not None and f not in wanted):
            continue
        groups.setdefault(int(f), {})[int(rec["case"]["seed"])] = rec
    if not groups:
        note = f"; {len(failed)} failed, first: {failed[0].get('error', '')}" if failed else ""
        raise FiguresError(f"{where}: no ok dt results on {scenario_name} with twin.sync_every set and "
                           f"{dict(grid.fixed)}{note}")
    seeds = sorted(set.intersection(*(set(v) for v in groups.values())))
    if not seeds:
        raise FiguresError(f"{where}: no seed has ok results for every sync_every in {sorted(groups)}")
    slots = len(_slot_sums(next(iter(groups.values()))[seeds[0]], where))
    order = sorted(groups, key=lambda f: (_syncs(f, slots), -f))
    header = ["syncs", "sync_every", "sum_rate_mean_bps_hz", "sum_rate_std_bps_hz", "mean_deviation_mean_m",
              "mean_deviation_std_m", "n_seeds"]
    rows: list[list[Any]] = []
    by_syncs: dict[str, Any] = {}
    for f in order:
        recs = [groups[f][s] for s in seeds]
        rate = _stats([_metric(x, "sum_rate_bps_hz", where) for x in recs])
        dev = _stats([_metric(x, "mean_deviation_m", where) for x in recs])
        k = _syncs(f, slots)
        rows.append([k, f, rate["mean"], rate["std"], dev["mean"], dev["std"], len(seeds)])
        recorded = sorted({x.get("result", {}).get("twin", {}).get("totals", {}).get("syncs") for x in recs},
                          key=lambda v: (v is None, v))
        key = str(k) if str(k) not in by_syncs else f"{k} (sync_every {f})"
        by_syncs[key] = {"sync_every": f, "sum_rate_bps_hz": rate, "mean_deviation_m": dev,
                         "syncs_recorded": recorded}
    fig, axes = _new_figure(1, 2, (11.0, 4.2))
    a, b = axes[0]
    ks = [r[0] for r in rows]
    xs = np.arange(len(rows))
    for ax, mean_i, std_i, label in ((a, 2, 3, "sum rate, mean over slots (bit/s/Hz)"),
                                     (b, 4, 5, "mean distance deviation (m)")):
        means = np.array([r[mean_i] for r in rows], dtype=float)
        stds = np.array([np.nan if r[std_i] is None else r[std_i] for r in rows], dtype=float)
        ax.errorbar(xs, means, yerr=None if np.all(np.isnan(stds)) else np.nan_to_num(stds), fmt="o-",
                    color="C0" if mean_i == 2 else "C1", capsize=4, lw=1.5, ms=6)
        ax.set_xticks(xs, [f"{r[0]}\n(every {r[1]})" for r in rows])
        ax.set_xlabel(f"DT synchronisations in {slots} slots (sync_every)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    a.set_title(f"(a) transmission rate ({len(seeds)} seed(s))")
    b.set_title("(b) mean distance deviation")
    fig.suptitle(f"Impact of DT synchronisation on {scenario_name}")
    none = by_syncs.get("0")
    most = by_syncs[str(max(ks))]
    change = None
    if none is not None and max(ks) > 0 and none["mean_deviation_m"]["mean"]:
        change = 100.0 * (most["mean_deviation_m"]["mean"] / none["mean_deviation_m"]["mean"] - 1.0)
    headline = {"scenario": scenario_name, "slots": slots, "seeds": seeds, "by_syncs": by_syncs,
                "deviation_change_pct": change, "failed_cases": _failure_note(failed), "source": data.source,
                "paper": PAPER["sync_frequency"]}
    return _Drawn(fig, header, rows, headline)


_BUILDERS: dict[str, Callable[[_Context], _Drawn]] = {
    "sim_optimisation": _fig_sim_optimisation,
    "dqn_convergence": _fig_dqn_convergence,
    "sim_vs_mimo": _fig_sim_vs_mimo,
    "rate_vs_config": _fig_rate_vs_config,
    "trajectories_dqn": _fig_trajectories_dqn,
    "schemes_three": lambda ctx: _fig_schemes(ctx, "schemes_three"),
    "schemes_five": lambda ctx: _fig_schemes(ctx, "schemes_five"),
    "sync_frequency": _fig_sync_frequency,
}


# ---------------------------------------------------------------------------------------------------- driver
@dataclass(frozen=True)
class FiguresReport:
    """What run_figures made: files per figure, errors per figure, the figures.json path."""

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
                progress: TextIO | None = None) -> FiguresReport:
    """Makes the figures (all, or `only`) into out_dir and writes figures.json; a figure that cannot be made is
    listed under errors (and in figures.json) and the others are still made. Raises FiguresError when matplotlib
    is missing, ValueError for bad settings, KeyboardInterrupt when a batch is interrupted."""
    from .io import write_bytes_atomic, write_json_atomic, write_text_atomic

    names = _check_only(only)
    if settings is None:
        settings = FigureSettings.quick() if quick else FigureSettings()
    elif not isinstance(settings, FigureSettings):
        raise ValueError(f"settings: must be a FigureSettings, got {type(settings).__name__}")
    _matplotlib()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ctx = _Context(out=out, settings=settings, from_batch=None if from_batch is None else Path(from_batch),
                   progress=progress)
    t_all = time.perf_counter()
    made: dict[str, tuple[Path, Path]] = {}
    errors: dict[str, str] = {}
    entries: dict[str, Any] = {}
    for name in names:
        t0 = time.perf_counter()
        ctx.say(f"figure {name} ...")
        try:
            drawn = _BUILDERS[name](ctx)
        except FiguresError as err:
            errors[name] = str(err)
            entries[name] = {"status": "error", "error": str(err), "wall_s": time.perf_counter() - t0}
            ctx.say(f"figure {name}: not made: {err}")
            continue
        png, csv_path = out / f"{name}.png", out / f"{name}.csv"
        write_bytes_atomic(png, _png_bytes(drawn.figure))
        write_text_atomic(csv_path, _csv_text(drawn.header, drawn.rows))
        made[name] = (png, csv_path)
        wall = time.perf_counter() - t0
        entries[name] = {"status": "ok", "png": png.name, "csv": csv_path.name, "columns": drawn.header,
                         "wall_s": wall, "headline": drawn.headline}
        ctx.say(f"figure {name}: {png} ({wall:.1f} s)")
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
    import json

    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    figs = data.get("figures") if isinstance(data, dict) else None
    return dict(figs) if isinstance(figs, dict) else {}


def make_figures(out_dir: str | Path, quick: bool = False, *, settings: FigureSettings | None = None,
                 from_batch: str | Path | None = None, only: Sequence[str] | None = None,
                 progress: TextIO | None = None) -> dict[str, tuple[Path, Path]]:
    """Makes the paper's figures into out_dir: {name: (png, csv)} of those made; the others, and why, are in
    out_dir/figures.json (see :func:`run_figures`)."""
    return run_figures(out_dir, quick, settings=settings, from_batch=from_batch, only=only, progress=progress).made


# ---------------------------------------------------------------------------------------------------- CLI
def add_figures_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Adds `figures` to an argparse subparsers object."""
    p = subparsers.add_parser(
        "figures", help="make the paper's Section V figures (PNG + CSV each, figures.json with the headline numbers)",
        description="aam figures: run (or read from a batch folder) what each figure of the paper's Section V "
                    "needs and write <out>/<name>.png, <out>/<name>.csv and <out>/figures.json. Figures: "
                    + ", ".join(FIGURES) + ".")
    p.add_argument("--quick", action="store_true",
                   help="2 seeds, 1 SIM restart, fewer L/spacing values, 0/2/4 syncs (a few minutes on 2 cores)")
    p.add_argument("--out", type=Path, default=Path("render") / "figures",
                   help="output folder (default render/figures)")
    p.add_argument("--from-batch", type=Path, default=None, metavar="DIR",
                   help="read the multi-seed figures' results from the batch folder(s) in DIR, run nothing for them")
    p.add_argument("--seeds", type=int, default=None, help="seeds of the multi-seed figures (default 10; --quick 2)")
    p.add_argument("--workers", type=int, default=2, help="batch worker processes (default 2; 1 runs in-process)")
    p.add_argument("--only", default=None, metavar="NAME[,NAME]", help="make only these figures")
    p.add_argument("--logs", type=Path, default=None, metavar="DIR",
                   help="training logs for dqn_convergence (default assets/policies)")
    p.add_argument("--policy", type=Path, default=None, metavar="PATH",
                   help="DQN checkpoint for trajectories_dqn (default assets/policies/three_obstacles.pt)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=main_figures)
    return p


def main_figures(args: argparse.Namespace) -> int:
    """Runs `aam figures`; exit code 0 every figure made, 1 some figure not made (see figures.json), 2 bad input
    or matplotlib missing, 130 interrupted."""
    try:
        changes: dict[str, Any] = {"workers": args.workers}
        if args.seeds is not None:
            changes["seeds"] = args.seeds
        if args.logs is not None:
            changes["logs_dir"] = args.logs
        if args.policy is not None:
            changes["policy"] = args.policy
        settings = FigureSettings.quick(**changes) if args.quick else FigureSettings(**changes)
        only = None if args.only is None else [s.strip() for s in args.only.split(",") if s.strip()]
        report = run_figures(args.out, args.quick, settings=settings, from_batch=args.from_batch, only=only,
                             progress=None if args.quiet else sys.stderr)
    except FiguresError as err:
        print(f"aam figures: {err}", file=sys.stderr)
        return 2
    except ValueError as err:
        print(f"aam figures: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        print(f"aam figures: interrupted{f': {err}' if str(err) else ''}; rerun the same command to resume",
              file=sys.stderr)
        return 130
    for name, (png, csv_path) in report.made.items():
        print(f"{name}: {png} {csv_path}")
    for name, message in report.errors.items():
        print(f"{name}: NOT MADE: {message}")
    print(f"{len(report.made)} figure(s) made, {len(report.errors)} not made, {report.wall_s:.1f} s; "
          f"headline numbers in {report.summary}")
    return 1 if report.errors else 0


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry point (`python -m aam_mujoco.figures ...`), the same as `aam figures ...`."""
    parser = argparse.ArgumentParser(prog="aam")
    add_figures_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["figures", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
