"""The batch run loop: the grid's unfinished cases through an executor into results.jsonl, resumable, Ctrl-C safe.

Ctrl-C (SIGINT) and SIGTERM (a scheduler's timeout) stop cleanly: finished results are already on disk (those
finished but not yet collected are written too), queued cases are cancelled, running workers are terminated (their
cases rerun on the next run) and the pool or Ray is shut down. Pool workers also die when the batch process is
killed outright (SIGKILL): see `executors.die_with_parent`.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from aam_mujoco.batch.executors import BACKENDS, OUTCOMES, Executor, make_executor
from aam_mujoco.batch.grid import Grid
from aam_mujoco.batch.store import (
    RECORDS,
    RESULTS,
    append_jsonl,
    folder_lock,
    prepare_folder,
    read_results,
    repair_tail,
)
from aam_mujoco.util.progress import Progress

__all__ = ["BatchReport", "run_batch"]


class _StopFlag:
    """SIGINT and SIGTERM handler for the run loop: sets `stop`; raises KeyboardInterrupt only while the loop is
    blocked in a wait (or an in-process case), never while a finished result is being written."""

    def __init__(self) -> None:
        self.stop = False
        self.interruptible = False

    def __call__(self, signum: int, frame: Any) -> None:
        self.stop = True
        if self.interruptible:
            raise KeyboardInterrupt

    def reinstall(self) -> None:
        """Takes SIGINT and SIGTERM back from a library that set its own handlers (ray.init installs a SIGTERM
        handler that exits at once with code 1, without the batch's clean stop)."""
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, self)

    @contextlib.contextmanager
    def installed(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        previous = {sig: signal.signal(sig, self) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


@dataclass(frozen=True)
class BatchReport:
    """What a run_batch call did."""

    out_dir: Path
    total: int  # cases in the grid
    skipped: int  # already finished before this run (resumed)
    ran: int  # cases finished in this run
    failed: int  # cases of the grid whose state is "error" at the end
    interrupted: bool
    wall_s: float
    diverged: int = 0  # cases of the grid whose state is "diverged" (or "collided") at the end
    note: str | None = None  # one line about the folder (e.g. results of old case ids, run again)

    @property
    def complete(self) -> bool:
        """True when every case of the grid has a line."""
        return not self.interrupted and self.skipped + self.ran == self.total


@dataclass
class _Tally:
    """Counts of the run shown beside the progress bar."""

    resumed: int
    failed: int
    running: int = 0
    ran: int = 0

    def note(self) -> str:
        resumed = f"{self.resumed} resumed, " if self.resumed else ""
        return f"{resumed}{self.failed} failed, {self.running} running"


def _check_options(backend: str, workers: int | None, threads_per_worker: int | None, address: str | None) -> None:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if threads_per_worker is not None and (not isinstance(threads_per_worker, int) or threads_per_worker < 1):
        raise ValueError(f"threads_per_worker must be an integer >= 1 or None, got {threads_per_worker!r}")
    if address is not None and backend != "ray":
        raise ValueError("address is only used with backend 'ray'")


def _running(runner: Executor) -> int:
    return min(runner.in_flight(), getattr(runner, "workers", runner.window))


def _drive(runner: Executor, todo: Sequence[dict], results: Path, state: dict[str, str], bar: Progress,
           tally: _Tally, stop: _StopFlag) -> None:
    """Submits, waits and records until every case has a line or a stop is asked for."""
    queue = deque(todo)
    note = tally.note()
    while (queue or runner.in_flight()) and not stop.stop:
        stop.interruptible = False
        while queue and runner.in_flight() < runner.window:
            runner.submit(queue.popleft())
        tally.running = _running(runner)
        if tally.note() != note:
            note = tally.note()
            bar.update(0, note)
        stop.interruptible = True
        runner.wait(0.25)
        stop.interruptible = False
        for line in runner.collect():
            _record(line, results, state, tally)
            tally.running = _running(runner)
            note = tally.note()
            bar.update(1, note)


def _record(line: dict, results: Path, state: dict[str, str], tally: _Tally) -> None:
    """Appends one finished case's line to results.jsonl and counts it."""
    append_jsonl(results, line)
    tally.ran += 1
    state[line["id"]] = line["status"]
    tally.failed += line["status"] == "error"


def _run_cases(grid: Grid, todo: Sequence[dict], results: Path, state: dict[str, str], bar: Progress,
               tally: _Tally, options: Mapping[str, Any]) -> bool:
    """Runs `todo` on the executor the options name; returns whether the run was interrupted."""
    stop = _StopFlag()
    interrupted = False
    runner: Executor | None = None
    with stop.installed():
        try:
            stop.interruptible = True
            if todo:
                runner = make_executor(options["backend"], options["workers"], grid.case_fn, grid.record,
                                       options["threads_per_worker"], options["address"])
                stop.reinstall()
                _drive(runner, todo, results, state, bar, tally, stop)
            interrupted = stop.stop
        except KeyboardInterrupt:
            interrupted = True
        finally:
            stop.interruptible = False
            if runner is not None:
                if interrupted:  # cases that finished while the stop came in: kept, not rerun
                    for line in getattr(runner, "drain", list)():
                        _record(line, results, state, tally)
                runner.close(interrupted)
            tally.running = 0
            bar.update(0, tally.note())
            bar.close()
    return interrupted


def run_batch(grid: Grid, out_dir: str | Path, *, workers: int | None = 1, backend: str = "local",
              address: str | None = None, retry_failed: bool = False, threads_per_worker: int | None = 1,
              progress: TextIO | None = None, records: bool = False) -> BatchReport:
    """Runs the grid's unfinished cases into out_dir (grid.json, results.jsonl); resumable; Ctrl-C safe.

    workers: processes (local; 1 = in-process) or Ray tasks in flight (None: all CPUs). threads_per_worker: the
    BLAS/OpenMP thread cap set in pool workers (None: leave the environment alone). progress: stream for the
    progress bar (None: silent). records: each case run now writes its flight record to
    out_dir/records/<case id>.nc (the case gets "record_path"; the case function writes it)."""
    _check_options(backend, workers, threads_per_worker, address)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    options = {"backend": backend, "workers": workers, "threads_per_worker": threads_per_worker, "address": address}
    with folder_lock(out):
        note = prepare_folder(grid, out)
        results = out / RESULTS
        repair_tail(results)
        previous = read_results(results)
        cases = grid.cases()
        ids = {c["id"] for c in cases}
        todo = [c for c in cases
                if c["id"] not in previous or (retry_failed and previous[c["id"]]["status"] == "error")]
        if records:
            (out / RECORDS).mkdir(exist_ok=True)
            todo = [{**c, "record_path": str((out / RECORDS / f"{c['id']}.nc").resolve())} for c in todo]
        state = {i: previous[i]["status"] for i in ids if i in previous}
        skipped = len(cases) - len(todo)
        tally = _Tally(resumed=skipped,
                       failed=sum(1 for i in ids if state.get(i) == "error" and not retry_failed))
        bar = Progress(len(cases), grid.name, unit="case", enabled=progress is not None, stream=progress,
                       initial=skipped)
        bar.update(0, tally.note())
        interrupted = _run_cases(grid, todo, results, state, bar, tally, options)
    failed = sum(1 for i in ids if state.get(i) == "error")
    diverged = sum(1 for i in ids if state.get(i) in OUTCOMES)
    return BatchReport(out_dir=out, total=len(cases), skipped=skipped, ran=tally.ran, failed=failed,
                       interrupted=interrupted, wall_s=time.monotonic() - t0, diverged=diverged, note=note)

