"""What the figures compute from: the figure context (scenarios, SIM comparisons on the centreline trajectory and
batch results, each cached per call of run_figures) and the helpers that pick result lines of a batch."""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from aam_mujoco.batch import cases
from aam_mujoco.batch.driver import run_batch
from aam_mujoco.batch.grid import CASE_IDS, CaseSpace, Grid, canonical_json, load_grid
from aam_mujoco.batch.store import GRID_JSON, RESULTS, append_jsonl, folder_lock, prepare_folder, read_results
from aam_mujoco.figures.common import DEFAULT_CASE_FN, SIM_SCENARIO, FiguresError, FigureSettings
from aam_mujoco.scenario import load
from aam_mujoco.util.paths import scenario_path, scenarios_dir

__all__ = ["BatchData", "Context", "by_seed", "failure_note", "matching", "metric", "slot_positions", "slot_sums"]


@dataclass
class BatchData:
    """Ok result lines of a grid (id -> line), the failed lines and where they came from."""

    grid: Any
    ok: dict[str, dict]
    failed: dict[str, dict]
    source: str


@dataclass
class Context:
    out: Path
    settings: FigureSettings
    from_batch: Path | None
    progress: TextIO | None
    _scenarios: dict[str, Any] = field(default_factory=dict)
    _sim: dict[tuple, Any] = field(default_factory=dict)
    _positions: Any = None
    _batches: dict[str, BatchData] = field(default_factory=dict)
    _collected: tuple[dict[str, dict], dict[str, dict]] | None = None

    def say(self, text: str) -> None:
        """Prints a progress line (when there is a progress stream)."""
        if self.progress is not None:
            print(text, file=self.progress, flush=True)

    # -- scenarios and SIM comparisons --------------------------------------------------------------------------
    def scenario(self, name: str) -> Any:
        """The shipped scenario `name` (loaded once)."""
        if name not in self._scenarios:
            self._scenarios[name] = load(scenario_path(name))
        return self._scenarios[name]

    def positions(self) -> np.ndarray:
        """(N, M, 3): the SIM scenario's platoon along its lanes, evenly over N slots (settings.sim_slots or the
        scenario's)."""
        if self._positions is None:
            scenario = self.scenario(SIM_SCENARIO)
            n = scenario.time.slots if self.settings.sim_slots is None else self.settings.sim_slots
            self._positions = scenario.lane_positions(np.linspace(0.0, scenario.build_corridor().length, n))
        return self._positions

    def comparison(self, layers: int, atoms: int, thickness: float, objective: str = "sum_rate") -> Any:
        """compare_sim_schemes on the centreline trajectory for one SIM configuration and objective (the paper's
        sum rate by default; cached per call of make)."""
        key = (int(layers), int(atoms), round(float(thickness), 12), objective)
        if key not in self._sim:
            from aam_mujoco.comm import SimChannel, compare_sim_schemes

            base = self.scenario(SIM_SCENARIO).sim
            config = dataclasses.replace(base, layers=key[0], atoms_per_layer=key[1], thickness=key[2])
            self._sim[key] = compare_sim_schemes(SimChannel(config), self.positions(), objective=objective,
                                                 restarts=self.settings.restarts, seed=self.settings.sim_seed)
        return self._sim[key]

    # -- batches ------------------------------------------------------------------------------------------------
    def grid(self, name: str) -> Grid:
        """The grid file scenarios/grids/<name>.toml validated against the case space, with the settings' seeds
        (and, for sync_frequency, sync_every values) applied."""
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

    def batch(self, name: str) -> BatchData:
        """Runs (or, with from_batch, reads) the grid `name`; cached per call of make."""
        if name in self._batches:
            return self._batches[name]
        grid = self.grid(name)
        if self.from_batch is not None:
            ok, failed = self._collect()
            data = BatchData(grid, ok, failed, str(self.from_batch))
        else:
            data = self._run_grid(grid)
        self._batches[name] = data
        return data

    def _run_grid(self, grid: Grid) -> BatchData:
        if self.settings.case_fn == DEFAULT_CASE_FN and importlib.util.find_spec("aam_mujoco.twin") is None:
            raise FiguresError("the digital-twin schemes need aam_mujoco.twin, which is not importable in this "
                               "checkout; this figure cannot be made yet")
        policies = _policy_fingerprint(grid.scenarios) if self.settings.case_fn == DEFAULT_CASE_FN else []
        ids = [c["id"] for c in grid.cases()]
        digest = hashlib.sha256(canonical_json({"ids": ids, "case_fn": grid.case_fn, "record": list(grid.record),
                                                "policies": policies}).encode()).hexdigest()[:10]
        folder = self.out / "batch" / f"{grid.name}-{len(grid.seeds)}seeds-{digest}"
        self.say(f"batch {grid.name}: {len(ids)} cases into {folder} ({self.settings.workers} workers)")
        old = _path_keyed_folders(folder)
        if old:
            self.say(f"batch {grid.name}: {len(old)} earlier folder(s) ({old[0].name}, ...) keyed their cases by "
                     f"scenario path (before case ids hashed the scenario's content): not reused, run again")
        reused = self._reuse(grid, folder)
        if reused:
            self.say(f"batch {grid.name}: {reused} case(s) taken from an earlier grid of this run (the same case id, "
                     f"case function and record)")
        report = run_batch(grid, folder, workers=self.settings.workers, retry_failed=True, progress=self.progress)
        if report.interrupted:
            raise KeyboardInterrupt(f"batch {grid.name} interrupted; rerun to resume from {folder}")
        records = read_results(folder)
        wanted = set(ids)
        ok = {i: r for i, r in records.items() if i in wanted and r["status"] == "ok"}
        failed = {i: r for i, r in records.items() if i in wanted and r["status"] != "ok"}
        return BatchData(grid, ok, failed, str(folder))

    def _reuse(self, grid: Grid, folder: Path) -> int:
        """Copies into `folder` the ok lines of the grids already run in this call whose case is one of `grid`'s
        (a case id is a hash of the scenario's content, scheme, seed and params; case function and record match),
        so the batch resumes past them; returns how many."""
        wanted = {c["id"] for c in grid.cases()}
        earlier = [d for d in self._batches.values()
                   if d.grid.case_fn == grid.case_fn and tuple(d.grid.record) == tuple(grid.record)]
        found = {i: line for d in earlier for i, line in d.ok.items() if i in wanted}
        if not found:
            return 0
        folder.mkdir(parents=True, exist_ok=True)
        with folder_lock(folder):
            prepare_folder(grid, folder)
            results = folder / RESULTS
            have = read_results(results) if results.exists() else {}
            new = [line for i, line in found.items() if i not in have]
            for line in new:
                append_jsonl(results, line)
        return len(new)

    def _collect(self) -> tuple[dict[str, dict], dict[str, dict]]:
        """Every results line under from_batch (the folder, its subfolders, theirs): (ok by id, failed by id)."""
        if self._collected is not None:
            return self._collected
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
    """[[file name, sha256]] of the DQN checkpoints batch.cases.run_case flies on these scenarios (empty: none)."""
    seen: dict[str, str] = {}
    for name in scenarios:
        for no_comm in (False, True):
            path = cases.policy_path(name, no_comm=no_comm)
            if path is not None and path.name not in seen:
                seen[path.name] = hashlib.sha256(path.read_bytes()).hexdigest()
    return [[k, v] for k, v in sorted(seen.items())]


def _params_match(params: Mapping[str, Any], want: Mapping[str, Any], ignore: Sequence[str] = ()) -> bool:
    """Whether `params`, less the keys `ignore`, equal `want` (canonical JSON)."""
    rest = {k: v for k, v in params.items() if k not in ignore}
    return canonical_json(rest) == canonical_json({k: v for k, v in want.items() if k not in ignore})


def matching(data: BatchData, scenario: str, scheme: str, params: Mapping[str, Any],
              ignore: Sequence[str] = ()) -> tuple[list[dict], list[dict]]:
    """(ok lines, failed lines) of the cases of (scenario, scheme) whose params, less the keys `ignore`, equal
    `params` (less the same keys)."""
    def match(rec: dict) -> bool:
        case = rec["case"]
        return (case["scenario"] == scenario and case["scheme"] == scheme
                and _params_match(case["params"], params, ignore))

    return [r for r in data.ok.values() if match(r)], [r for r in data.failed.values() if match(r)]


def by_seed(lines: Sequence[dict]) -> dict[int, dict]:
    """Result lines by their case's seed."""
    return {int(r["case"]["seed"]): r for r in lines}


def slot_sums(rec: dict, where: str) -> np.ndarray:
    """Per-slot sum rates (N,) of a result line."""
    traj = rec.get("result", {}).get("trajectory")
    rates = None if traj is None else traj.get("rates")
    if rates is None:
        raise FiguresError(f"{where}: case {rec['id']} has no recorded per-slot rates (result.trajectory.rates); "
                           f"the grid must record 'trajectory'")
    return np.asarray(rates, dtype=float).sum(axis=1)


def slot_positions(rec: dict, where: str) -> np.ndarray:
    """Slot-boundary positions (N + 1, M, 3) of a result line."""
    traj = rec.get("result", {}).get("trajectory")
    pos = None if traj is None else traj.get("slot_positions")
    if pos is None:
        raise FiguresError(f"{where}: case {rec['id']} has no recorded trajectory (result.trajectory.slot_positions)")
    return np.asarray(pos, dtype=float)


def metric(rec: dict, key: str, where: str) -> float:
    """metrics.<key> of a result line."""
    value = rec.get("result", {}).get("metrics", {}).get(key)
    if value is None:
        raise FiguresError(f"{where}: case {rec['id']} has no metrics.{key}")
    return float(value)


def failure_note(failed: Sequence[dict]) -> dict[str, Any]:
    """{"count"} of failed lines, with the first error when there is one."""
    if not failed:
        return {"count": 0}
    return {"count": len(failed), "first_error": failed[0].get("error", "")}


def _path_keyed_folders(folder: Path) -> list[Path]:
    """The sibling batch folders of the same grid and seeds whose grid.json predates content-keyed case ids."""
    stem = folder.name.rsplit("-", 1)[0]
    out = []
    for other in sorted(folder.parent.glob(f"{stem}-*")) if folder.parent.is_dir() else []:
        try:
            grid = json.loads((other / GRID_JSON).read_text())
        except (OSError, ValueError):
            continue
        if other != folder and grid.get("case_ids") != CASE_IDS:
            out.append(other)
    return out
