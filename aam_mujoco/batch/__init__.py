"""Headless batch evaluator: runs every case of a grid (see `aam_mujoco.batch.grid`) and appends its result to JSONL.

    aam batch GRID.toml [--workers N] [--backend local|ray] [--address auto] [--out DIR] [--retry-failed]
    aam batch summarize DIR

Modules: grid (grid files, the case space, case ids), cases (the default case space: a shipped scenario flown under
a scheme with parameter overrides), executors (one case in a worker; in-process, process pool, Ray), reaper (ends a
local Ray's processes when the driver dies), store (the output folder: grid.json, results.jsonl, its lock), driver
(`run_batch`), summary (statistics per setting). Every case is self-describing (seed and parameters), so results do
not depend on the backend, the worker count or the order; a rerun resumes from results.jsonl.

Importing this package imports only the standard library (a worker imports nothing else until its first case).
The backends, the output folder, stopping and Ray clusters: docs/batch.md.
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
from aam_mujoco.batch.store import GRID_JSON, RECORDS, RESULTS, SUMMARY, append_jsonl, read_results
from aam_mujoco.batch.summary import SummaryRow, flatten_numeric, format_summary, summarize, write_summary

__all__ = ["BACKENDS", "DEFAULT_SPACE_MODULE", "GRID_JSON", "RECORDS", "RESULTS", "SUMMARY", "THREAD_VARS",
           "BatchReport", "CaseSpace", "Grid", "GridError", "SummaryRow", "append_jsonl", "canonical_json",
           "flatten_numeric", "format_summary", "load_case_fn", "load_grid", "parse_grid", "read_results",
           "run_batch", "run_one", "summarize", "write_summary"]
