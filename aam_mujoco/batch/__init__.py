"""Headless batch evaluator: runs every case of a grid (see `aam_mujoco.batch.grid`) and appends its result to JSONL.

    aam batch GRID.toml [--workers N] [--backend local|ray] [--address auto] [--out DIR] [--retry-failed]
    aam batch summarize DIR

Modules: grid (grid files, the case space, case ids), cases (the default case space: a shipped scenario flown under
a scheme with parameter overrides), executors (one case in a worker; in-process, process pool, Ray), store (the
output folder: grid.json, results.jsonl, its lock), run (`run_batch`), summary (statistics per setting).

Execution. The local backend runs cases on a `concurrent.futures.ProcessPoolExecutor` (spawn context: each worker starts
with the thread variables in its environment); each worker ignores SIGINT (the parent coordinates the stop) and, unless
told otherwise, limits BLAS/OpenMP to one thread. `workers=1` runs the cases in-process, one after the other (no pool:
least overhead, easiest to debug). The Ray backend (`backend="ray"`) starts a local Ray with N CPUs, or with
`address="auto"` (or HOST:PORT) joins a running cluster, shipping the source checkout as the job's working_dir; N is
then the number of cases in flight (default: the cluster's CPUs). Every case is self-describing (its seed and parameters
are in the case, see grid.py), so results do not depend on the backend, the worker count or the order.

Files in DIR (default runs/<grid name>):
- grid.json: the expanded grid, written atomically at the start. A rerun into a DIR whose grid differs is refused,
  naming what differs.
- results.jsonl: one JSON object per finished case, each appended with a single `os.write` on an O_APPEND fd and
  then fsync'd (so lines stay whole even with concurrent writers):
      {"id": "3f2a...", "status": "ok", "case": {"id", "scenario", "scheme", "seed", "params"},
       "result": {...recorded part...}, "missing": [...record paths the result lacked; only when some],
       "wall_s": 1.23, "pid": 4711, "host": "node1", "started": "2026-01-01T12:00:00.000Z"}
  with "status": "error" a line has "error" ("ValueError: message") and "traceback" instead of "result".
  The last line of an id is its state. A rerun skips every id that has a line; ids whose last line is an error are
  rerun only with `retry_failed` (a new line is appended).
- summary.csv: written by `aam batch summarize DIR` (see `summarize`).

Ctrl-C stops cleanly: finished results are already on disk, queued cases are cancelled, running workers are
terminated (their cases rerun on the next run), the pool or Ray is shut down. The command line (`aam batch`, in
aam_mujoco.cli.app) exits 0 when every case is ok, 1 when some case recorded an error, 2 on bad input, 130 when
interrupted.

Layer 3 (faces). Importing this package imports only the standard library: a worker imports nothing else until its
first case, after its thread limits are set.
"""

from __future__ import annotations

from aam_mujoco.batch.driver import BatchReport, run_batch
from aam_mujoco.batch.executors import BACKENDS, THREAD_VARS, load_case_fn, run_one
from aam_mujoco.batch.grid import (
    DEFAULT_SPACE_MODULE,
    CaseSpace,
    Grid,
    GridError,
    canonical_json,
    load_grid,
    parse_grid,
)
from aam_mujoco.batch.store import GRID_JSON, RESULTS, SUMMARY, append_jsonl, read_results
from aam_mujoco.batch.summary import SummaryRow, flatten_numeric, format_summary, summarize, write_summary

__all__ = ["BACKENDS", "DEFAULT_SPACE_MODULE", "GRID_JSON", "RESULTS", "SUMMARY", "THREAD_VARS", "BatchReport",
           "CaseSpace", "Grid", "GridError", "SummaryRow", "append_jsonl", "canonical_json", "flatten_numeric",
           "format_summary", "load_case_fn", "load_grid", "parse_grid", "read_results", "run_batch", "run_one",
           "summarize", "write_summary"]
