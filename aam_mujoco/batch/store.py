"""The batch output folder: grid.json, the append-only results.jsonl (whole lines with concurrent writers, a tail
left mid-line by a crash repaired), and the lock that keeps two batches out of one folder.

results.jsonl holds one JSON object per finished case, each appended with a single `os.write` on an O_APPEND fd and
then fsync'd. The last line of an id is its state.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from aam_mujoco.batch.grid import CASE_IDS, Grid, GridError, describe_differences

__all__ = ["GRID_JSON", "LOCK", "RECORDS", "RESULTS", "SUMMARY", "append_jsonl", "folder_lock", "prepare_folder",
           "read_results", "repair_tail"]

RESULTS = "results.jsonl"
RECORDS = "records"  # with --records: one flight record per case, records/<case id>.nc
GRID_JSON = "grid.json"
SUMMARY = "summary.csv"
LOCK = ".batch.lock"


def append_jsonl(path: str | Path, record: Mapping[str, Any]) -> None:
    """Appends `record` as one JSON line: a single os.write of the whole line on an O_APPEND fd, then fsync."""
    data = (json.dumps(record, allow_nan=False, separators=(",", ":"), ensure_ascii=False) + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        view = memoryview(data)
        while view:  # a regular file takes the whole line in one write; the loop only guards a short write
            view = view[os.write(fd, view):]
        os.fsync(fd)
    finally:
        os.close(fd)


def _scan_results(path: Path) -> tuple[dict[str, dict], int]:
    records: dict[str, dict] = {}
    bad = 0
    if not path.exists():
        return records, bad
    with path.open("rb") as fh:
        for raw in fh:
            if not raw.strip():
                continue
            try:
                rec = json.loads(raw)
            except ValueError:
                bad += 1
                continue
            if not raw.endswith(b"\n") or not isinstance(rec, dict) or "id" not in rec or "status" not in rec:
                bad += 1
                continue
            records[rec["id"]] = rec
    return records, bad


def read_results(path: str | Path) -> dict[str, dict]:
    """The state of each case in a results.jsonl (or its folder): id -> its last whole line."""
    path = Path(path)
    if path.is_dir():
        path = path / RESULTS
    return _scan_results(path)[0]


def repair_tail(path: Path) -> None:
    """Ends a results file that a crash left mid-line with a newline, so the next line starts whole."""
    if not path.exists() or path.stat().st_size == 0:
        return
    with path.open("rb") as fh:
        fh.seek(-1, os.SEEK_END)
        last = fh.read(1)
    if last != b"\n":
        append_raw = os.open(path, os.O_WRONLY | os.O_APPEND)
        try:
            os.write(append_raw, b"\n")
            os.fsync(append_raw)
        finally:
            os.close(append_raw)


def folder_lock(folder: Path) -> contextlib.AbstractContextManager[None]:
    """Holds an exclusive lock on DIR/.batch.lock so that two batches never run into the same folder
    (:func:`aam_mujoco.util.io.folder_lock`)."""
    from aam_mujoco.util.io import folder_lock as lock  # numpy: not at the package's import (workers)

    return lock(folder, LOCK, "another batch")


def prepare_folder(grid: Grid, out: Path) -> str | None:
    """Writes out/grid.json, refusing a folder that holds the results of another grid (or of an unknown one);
    returns a one-line note when the folder's case ids were keyed by scenario path (its cases run again)."""
    expanded = grid.to_json()
    grid_file = out / GRID_JSON
    note = None
    if grid_file.exists():
        try:
            old = json.loads(grid_file.read_text())
        except ValueError as err:
            raise ValueError(f"{grid_file}: unreadable ({err}); move it away or choose another --out") from None
        diffs = describe_differences(old, expanded)
        if diffs:
            raise GridError(f"{out} holds the results of a different grid; refusing to resume into it "
                            f"(choose another --out). Differences: " + "; ".join(diffs))
        if old.get("case_ids") != CASE_IDS:
            note = (f"{out}: its results were keyed by scenario path (aam-mujoco before case ids hashed the "
                    f"scenario's content); all {len(expanded['cases'])} cases run again (the old lines stay in "
                    f"{RESULTS}, unused)")
    elif (out / RESULTS).exists():
        raise ValueError(f"{out} has {RESULTS} but no {GRID_JSON}; refusing to add to results of an unknown grid")
    from aam_mujoco.util.io import write_json_atomic

    write_json_atomic(grid_file, expanded)
    return note

