"""Headless batch evaluator: runs every case of a grid (see `aam_mujoco.grid`) and appends its result to JSONL.

    aam batch GRID.toml [--workers N] [--backend local|ray] [--address auto] [--out DIR] [--retry-failed]
    aam batch summarize DIR

Execution. The local backend runs cases on a `concurrent.futures.ProcessPoolExecutor` (forkserver context where the
platform has it, else spawn); each worker ignores SIGINT (the parent coordinates the stop) and, unless told
otherwise, limits BLAS/OpenMP to one thread. `--workers 1` runs the cases in-process, one after the other (no pool:
least overhead, easiest to debug). The Ray backend (`--backend ray`) starts a local Ray with N CPUs, or with
`--address auto` (or HOST:PORT) joins a running cluster, shipping the source checkout as the job's working_dir;
N is then the number of cases in flight (default: the cluster's CPUs). Every case is self-describing (its seed and
parameters are in the case, see grid.py), so results do not depend on the backend, the worker count or the order.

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
  rerun only with `--retry-failed` (a new line is appended).
- summary.csv: written by `aam batch summarize DIR` (see `summarize`).

Ctrl-C stops cleanly: finished results are already on disk, queued cases are cancelled, running workers are
terminated (their cases rerun on the next run), the pool or Ray is shut down, and the command exits with 130.
Exit codes: 0 every case ok, 1 some case recorded an error, 2 bad input (grid, folder, options), 130 interrupted.

Layer 3 (faces). Imports are lazy where they matter: a worker imports only stdlib until its first case, after its
thread limits are set.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import csv
import io
import json
import math
import os
import signal
import socket
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, TextIO

from .grid import (
    DEFAULT_SPACE_MODULE,
    CaseSpace,
    Grid,
    GridError,
    canonical_json,
    describe_differences,
    import_module,
    load_grid,
)

__all__ = ["BACKENDS", "GRID_JSON", "RESULTS", "SUMMARY", "THREAD_VARS", "BatchReport", "CaseSpace", "Grid",
           "GridError", "SummaryRow", "add_batch_parser", "append_jsonl", "flatten_numeric", "format_summary",
           "load_case_fn", "load_grid", "main", "main_batch", "mean_std_ci", "read_results", "run_batch", "run_one",
           "student_t_cdf", "student_t_ppf", "summarize", "write_summary"]

RESULTS = "results.jsonl"
GRID_JSON = "grid.json"
SUMMARY = "summary.csv"
LOCK = ".batch.lock"
BACKENDS = ("local", "ray")
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")


# ----------------------------------------------------------------------------------------------------------------
# One case
# ----------------------------------------------------------------------------------------------------------------

def load_case_fn(spec: str) -> Callable[[dict], dict]:
    """Resolves "package.module:function" or "path/to/file.py:function" (a module-level function)."""
    module_part, sep, attr = spec.rpartition(":")
    if not sep or not module_part or not attr:
        raise ValueError(f"case_fn must be 'module:function' or 'file.py:function', got {spec!r}")
    try:
        module = import_module(module_part)
    except ValueError as err:
        raise ValueError(f"case_fn {spec!r}: {err}") from None
    fn = module
    for part in attr.split("."):
        fn = getattr(fn, part, None)
        if fn is None:
            raise ValueError(f"case_fn {spec!r}: {module_part} has no attribute {attr!r}")
    if not callable(fn):
        raise ValueError(f"case_fn {spec!r} is not callable")
    return fn


def _select(result: Mapping[str, Any], record: Sequence[str]) -> tuple[dict, list[str]]:
    """The recorded part of a result (nested dicts kept along each dotted path) and the paths it lacks."""
    if tuple(record) == ("all",):
        return dict(result), []
    kept: dict[str, Any] = {}
    missing = []
    for path in record:
        node: Any = result
        parts = path.split(".")
        for part in parts:
            if not isinstance(node, Mapping) or part not in node:
                missing.append(path)
                break
            node = node[part]
        else:
            target = kept
            for part in parts[:-1]:
                target = target.setdefault(part, {})
            target[parts[-1]] = node
    return kept, missing


def _now_iso() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


def run_one(case: Mapping[str, Any], case_fn: str, record: Sequence[str] = ("metrics",)) -> dict[str, Any]:
    """Runs one case and returns its results line (as a dict); an exception in the case becomes an error line."""
    started = _now_iso()
    t0 = time.perf_counter()
    line: dict[str, Any] = {"id": case["id"], "status": "ok", "case": dict(case)}
    try:
        fn = load_case_fn(case_fn)
        result = fn(copy.deepcopy(dict(case)))  # the case function may not change the grid's case
        if not isinstance(result, Mapping):
            raise TypeError(f"case function {case_fn} returned {type(result).__name__}, expected a dict")
        from .io import to_jsonable

        kept, missing = _select(to_jsonable(result), record)
        json.dumps(kept, allow_nan=False)
        line["result"] = kept
        if missing:
            line["missing"] = missing
    except Exception as err:  # a failing case is recorded and the batch goes on
        line["status"] = "error"
        line["error"] = f"{type(err).__name__}: {err}"
        line["traceback"] = traceback.format_exc()
        line.pop("result", None)
    line.update(wall_s=time.perf_counter() - t0, pid=os.getpid(), host=socket.gethostname(), started=started)
    return line


def _error_line(case: Mapping[str, Any], message: str, tb: str = "") -> dict[str, Any]:
    """An error line written by the parent for a case whose worker could not report (pid unknown: null)."""
    return {"id": case["id"], "status": "error", "case": dict(case), "error": message, "traceback": tb,
            "wall_s": None, "pid": None, "host": socket.gethostname(), "started": _now_iso()}


# ----------------------------------------------------------------------------------------------------------------
# Results file
# ----------------------------------------------------------------------------------------------------------------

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


def _repair_tail(path: Path) -> None:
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


@contextlib.contextmanager
def _folder_lock(folder: Path) -> Iterator[None]:
    """Holds an exclusive lock on DIR/.batch.lock so that two batches never run into the same folder."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    fd = os.open(folder / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ValueError(f"{folder}: another batch is running into this folder (lock {folder / LOCK})") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        os.close(fd)


# ----------------------------------------------------------------------------------------------------------------
# Backends
# ----------------------------------------------------------------------------------------------------------------

def _init_worker(threads: int | None) -> None:
    """Process-pool worker start: ignore SIGINT (the parent stops the batch) and cap BLAS/OpenMP threads."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if threads is not None:
        for var in THREAD_VARS:
            os.environ.setdefault(var, str(threads))


class _Inline:
    """workers=1: cases run in this process, one at a time."""

    window = 1

    def __init__(self, case_fn: str, record: Sequence[str]) -> None:
        self.case_fn, self.record = case_fn, tuple(record)
        self.queue: deque[dict] = deque()
        self.done: list[dict] = []

    def in_flight(self) -> int:
        return len(self.queue) + len(self.done)

    def submit(self, case: dict) -> None:
        self.queue.append(case)

    def wait(self, timeout: float) -> None:
        if self.queue and not self.done:
            case = self.queue[0]
            self.done.append(run_one(case, self.case_fn, self.record))
            self.queue.popleft()

    def collect(self) -> list[dict]:
        out, self.done = self.done, []
        return out

    def close(self, interrupted: bool) -> None:
        self.queue.clear()


class _Pool:
    """The local process pool. When a worker dies (a crash in native code, os._exit, the OOM killer), the cases
    that were in flight are rerun one at a time in a fresh pool, so that only the case that kills its worker when
    running alone is recorded as an error; the rest carry on."""

    def __init__(self, workers: int, case_fn: str, record: Sequence[str], threads: int | None) -> None:
        import multiprocessing

        self.workers, self.case_fn, self.record, self.threads = workers, case_fn, tuple(record), threads
        methods = multiprocessing.get_all_start_methods()
        self.context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
        self.futures: dict[Any, dict] = {}
        self.done: set = set()
        self.suspects: deque[dict] = deque()  # in flight when a worker died: rerun alone
        self.alone: Any = None  # the future of a suspect running alone
        self.lines: list[dict] = []  # error lines made outside collect, returned by the next collect
        self.executor = self._new_executor()

    def _new_executor(self):
        from concurrent.futures import ProcessPoolExecutor

        return ProcessPoolExecutor(max_workers=self.workers, mp_context=self.context, initializer=_init_worker,
                                   initargs=(self.threads,))

    @property
    def window(self) -> int:
        return 1 if self.suspects or self.alone is not None else 2 * self.workers

    def in_flight(self) -> int:
        return len(self.futures) + len(self.suspects)

    def submit(self, case: dict) -> None:
        from concurrent.futures.process import BrokenProcessPool

        try:
            fut = self.executor.submit(run_one, case, self.case_fn, self.record)
        except BrokenProcessPool:  # a worker died since the last collect: this case never ran
            self._broken([])
            self.suspects.append(case)
            return
        self.futures[fut] = case

    def wait(self, timeout: float) -> None:
        from concurrent.futures import FIRST_COMPLETED, wait

        if not self.futures and self.suspects:
            self.submit(self.suspects.popleft())
            self.alone = next(iter(self.futures), None)
        if self.futures:
            self.done, _ = wait(list(self.futures), timeout=timeout, return_when=FIRST_COMPLETED)

    def _broken(self, lost: list[tuple[Any, dict]]) -> None:
        """After a worker died: every case of the dead pool is rerun alone, unless it was the only one (then it
        is the one that killed its worker: an error line); then a new pool."""
        lost = lost + list(self.futures.items())  # still pending: they fail with the pool
        self.futures.clear()
        if len(lost) == 1:
            self.lines.append(_error_line(lost[0][1], "worker process died while running this case (killed, or a "
                                                      "crash in native code); the batch went on in a new pool"))
        else:
            self.suspects.extend(case for _, case in lost)
        self.alone = None
        self.executor.shutdown(wait=True, cancel_futures=True)
        self.executor = self._new_executor()

    def collect(self) -> list[dict]:
        from concurrent.futures.process import BrokenProcessPool

        out, self.lines = self.lines, []
        lost: list[tuple[Any, dict]] = []  # futures the dead worker took down
        for fut in self.done:
            case = self.futures.pop(fut)
            try:
                out.append(fut.result())
            except BrokenProcessPool:
                lost.append((fut, case))
            except BaseException as err:  # anything the worker could not return as a line
                out.append(_error_line(case, f"{type(err).__name__}: {err}", traceback.format_exc()))
        self.done = set()
        if lost:
            self._broken(lost)
            out += self.lines
            self.lines = []
        elif self.alone is not None and self.alone not in self.futures:
            self.alone = None
        return out

    def close(self, interrupted: bool) -> None:
        if not interrupted:
            self.executor.shutdown(wait=True)
            return
        for fut in self.futures:
            fut.cancel()
        terminate = getattr(self.executor, "terminate_workers", None)
        if terminate is not None:  # Python >= 3.14
            terminate()
        else:
            procs = list((getattr(self.executor, "_processes", None) or {}).values())
            for proc in procs:
                if proc.is_alive():
                    proc.terminate()
        self.executor.shutdown(wait=True, cancel_futures=True)


def _checkout_root() -> Path | None:
    """The source checkout holding aam_mujoco/ and assets/ (None for an installed wheel)."""
    package = Path(__file__).resolve().parent
    root = package.parent
    if (root / "assets").is_dir() and (root / "pyproject.toml").is_file() and "site-packages" not in package.parts:
        return root
    return None


def _ray_runtime_env(case_fn: str) -> dict[str, Any]:
    """Runtime env for joining a cluster: the source checkout as working_dir, or nothing for an installed wheel."""
    root = _checkout_root()
    if root is None:
        return {}
    return {"working_dir": str(root),
            "excludes": [".venv", ".git", "render", "runs", "**/__pycache__", "*.mp4", "*.npz", ".pytest_cache",
                         ".ruff_cache", "build", "dist"]}


class _Ray:
    """Ray tasks, one CPU each, at most `window` in flight."""

    def __init__(self, workers: int | None, address: str | None, case_fn: str, record: Sequence[str]) -> None:
        try:
            import ray
        except ImportError as err:
            raise ValueError("backend 'ray' needs the ray package: pip install 'aam-mujoco[distributed]'") from err
        self.ray = ray
        self.owned = not ray.is_initialized()
        if self.owned:
            if address:
                try:
                    ray.init(address=address, include_dashboard=False, log_to_driver=False,
                             runtime_env=_ray_runtime_env(case_fn))
                except ConnectionError as err:
                    raise ValueError(f"--address {address}: no Ray cluster to join ({err}); start one with "
                                     f"`ray start --head`, or leave --address out to start a local Ray") from err
            else:
                ray.init(num_cpus=workers or os.cpu_count() or 1, include_dashboard=False, log_to_driver=False)
        self.window = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.remote = ray.remote(num_cpus=1, max_retries=0)(run_one)
        self.case_fn, self.record = case_fn, tuple(record)
        self.refs: dict[Any, dict] = {}
        self.done: list = []

    def in_flight(self) -> int:
        return len(self.refs)

    def submit(self, case: dict) -> None:
        self.refs[self.remote.remote(case, self.case_fn, self.record)] = case

    def wait(self, timeout: float) -> None:
        if self.refs:
            self.done, _ = self.ray.wait(list(self.refs), num_returns=1, timeout=timeout)

    def collect(self) -> list[dict]:
        out = []
        for ref in self.done:
            case = self.refs.pop(ref)
            try:
                out.append(self.ray.get(ref))
            except Exception as err:  # worker crash, cancellation, object loss
                out.append(_error_line(case, f"{type(err).__name__}: {err}", traceback.format_exc()))
        self.done = []
        return out

    def close(self, interrupted: bool) -> None:
        if interrupted:
            for ref in self.refs:
                with contextlib.suppress(Exception):
                    self.ray.cancel(ref, force=True)
        self.refs.clear()
        if self.owned:
            self.ray.shutdown()


# ----------------------------------------------------------------------------------------------------------------
# Progress and the run loop
# ----------------------------------------------------------------------------------------------------------------

def _hms(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s" if m else f"{s}s"


class _Progress:
    """A one-line progress bar on a stream: cases done/total, failed, running, elapsed, ETA."""

    def __init__(self, label: str, total: int, resumed: int, failed: int, stream: TextIO | None) -> None:
        self.label, self.total, self.resumed = label, total, resumed
        self.done, self.failed, self.running = resumed, failed, 0
        self.stream = stream
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())
        self.t0 = time.monotonic()
        self.t_run: float | None = None  # when the first case was submitted (the ETA ignores start-up)
        self.last = -math.inf

    def line(self) -> str:
        width = 24
        filled = int(width * self.done / self.total) if self.total else width
        elapsed = time.monotonic() - self.t0
        new = self.done - self.resumed
        remaining = self.total - self.done
        running = time.monotonic() - (self.t_run if self.t_run is not None else self.t0)
        eta = _hms(running / new * remaining) if new and remaining else ("0s" if not remaining else "--")
        resumed = f" ({self.resumed} resumed)" if self.resumed else ""
        return (f"{self.label} [{'#' * filled}{'-' * (width - filled)}] {self.done}/{self.total} done{resumed}, "
                f"{self.failed} failed, {self.running} running, elapsed {_hms(elapsed)}, ETA {eta}")

    def show(self, force: bool = False) -> None:
        if self.stream is None:
            return
        now = time.monotonic()
        if not force and now - self.last < (0.2 if self.tty else 10.0):
            return
        self.last = now
        if self.tty:
            self.stream.write("\r\x1b[K" + self.line())
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.stream is not None:
            self.show(force=True)
            if self.tty:
                self.stream.write("\n")
                self.stream.flush()


class _StopFlag:
    """SIGINT handler for the run loop: sets `stop`; raises KeyboardInterrupt only while the loop is blocked in a
    wait (or an in-process case), never while a finished result is being written."""

    def __init__(self) -> None:
        self.stop = False
        self.interruptible = False

    def __call__(self, signum: int, frame: Any) -> None:
        self.stop = True
        if self.interruptible:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def installed(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        previous = signal.signal(signal.SIGINT, self)
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, previous)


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

    @property
    def complete(self) -> bool:
        """True when every case of the grid has a line."""
        return not self.interrupted and self.skipped + self.ran == self.total


def _prepare_folder(grid: Grid, out: Path) -> None:
    expanded = grid.to_json()
    grid_file = out / GRID_JSON
    if grid_file.exists():
        try:
            old = json.loads(grid_file.read_text())
        except ValueError as err:
            raise ValueError(f"{grid_file}: unreadable ({err}); move it away or choose another --out") from None
        diffs = describe_differences(old, expanded)
        if diffs:
            raise GridError(f"{out} holds the results of a different grid; refusing to resume into it "
                            f"(choose another --out). Differences: " + "; ".join(diffs))
    elif (out / RESULTS).exists():
        raise ValueError(f"{out} has {RESULTS} but no {GRID_JSON}; refusing to add to results of an unknown grid")
    from .io import write_json_atomic

    write_json_atomic(grid_file, expanded)


def run_batch(grid: Grid, out_dir: str | Path, *, workers: int | None = 1, backend: str = "local",
              address: str | None = None, retry_failed: bool = False, threads_per_worker: int | None = 1,
              progress: TextIO | None = None) -> BatchReport:
    """Runs the grid's unfinished cases into out_dir (grid.json, results.jsonl); resumable; Ctrl-C safe.

    workers: processes (local; 1 = in-process) or Ray tasks in flight (None: all CPUs). threads_per_worker: the
    BLAS/OpenMP thread cap set in pool workers (None: leave the environment alone). progress: stream for the
    progress bar (None: silent)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if threads_per_worker is not None and (not isinstance(threads_per_worker, int) or threads_per_worker < 1):
        raise ValueError(f"threads_per_worker must be an integer >= 1 or None, got {threads_per_worker!r}")
    if address is not None and backend != "ray":
        raise ValueError("address is only used with backend 'ray'")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    with _folder_lock(out):
        _prepare_folder(grid, out)
        results_path = out / RESULTS
        _repair_tail(results_path)
        previous = read_results(results_path)
        cases = grid.cases()
        ids = {c["id"] for c in cases}
        todo = [c for c in cases
                if c["id"] not in previous or (retry_failed and previous[c["id"]]["status"] == "error")]
        state = {i: previous[i]["status"] for i in ids if i in previous}
        skipped = len(cases) - len(todo)
        failed_before = sum(1 for i in ids if state.get(i) == "error" and not retry_failed)
        bar = _Progress(grid.name, len(cases), skipped, failed_before, progress)
        stop = _StopFlag()
        ran = 0
        interrupted = False
        runner: _Inline | _Pool | _Ray | None = None
        with stop.installed():
            try:
                stop.interruptible = True
                if todo:
                    if backend == "ray":
                        runner = _Ray(workers, address, grid.case_fn, grid.record)
                    elif (workers or os.cpu_count() or 1) == 1:
                        runner = _Inline(grid.case_fn, grid.record)
                    else:
                        runner = _Pool(workers or os.cpu_count() or 1, grid.case_fn, grid.record, threads_per_worker)
                queue = deque(todo)
                bar.show(force=True)
                while runner is not None and (queue or runner.in_flight()) and not stop.stop:
                    stop.interruptible = False
                    while queue and runner.in_flight() < runner.window:
                        runner.submit(queue.popleft())
                        if bar.t_run is None:
                            bar.t_run = time.monotonic()
                    bar.running = min(runner.in_flight(), getattr(runner, "workers", runner.window))
                    stop.interruptible = True
                    runner.wait(0.25)
                    stop.interruptible = False
                    for line in runner.collect():
                        append_jsonl(results_path, line)
                        ran += 1
                        state[line["id"]] = line["status"]
                        bar.done += 1
                        bar.failed += line["status"] == "error"
                        bar.running = min(runner.in_flight(), getattr(runner, "workers", runner.window))
                        bar.show(force=bar.tty)
                    bar.show()
                interrupted = stop.stop
            except KeyboardInterrupt:
                interrupted = True
            finally:
                stop.interruptible = False
                if runner is not None:
                    runner.close(interrupted)
                bar.running = 0
                bar.close()
    failed = sum(1 for i in ids if state.get(i) == "error")
    return BatchReport(out_dir=out, total=len(cases), skipped=skipped, ran=ran, failed=failed,
                       interrupted=interrupted, wall_s=time.monotonic() - t0)


# ----------------------------------------------------------------------------------------------------------------
# Statistics
# ----------------------------------------------------------------------------------------------------------------

def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the regularised incomplete beta function (modified Lentz)."""
    tiny, eps = 1e-300, 1e-16
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 10_000):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < eps:
            break
    return h


def _betainc(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta I_x(a, b) for a, b > 0 and 0 <= x <= 1."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    front = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def student_t_cdf(t: float, df: float) -> float:
    """P(T <= t) for Student's t with df > 0 degrees of freedom (through the incomplete beta function)."""
    if df <= 0:
        raise ValueError(f"df must be > 0, got {df}")
    tail = 0.5 * _betainc(0.5 * df, 0.5, df / (df + t * t))
    return 1.0 - tail if t >= 0 else tail


def student_t_ppf(p: float, df: float) -> float:
    """The p-quantile of Student's t with df > 0: exact inversion of `student_t_cdf` by bisection (~1e-12)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must be in (0, 1), got {p}")
    if df <= 0:
        raise ValueError(f"df must be > 0, got {df}")
    if p < 0.5:
        return -student_t_ppf(1.0 - p, df)
    if p == 0.5:
        return 0.0
    lo, hi = 0.0, 1.0
    while student_t_cdf(hi, df) < p:
        lo, hi = hi, 2.0 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if student_t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-13 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


def mean_std_ci(values: Sequence[float], confidence: float = 0.95) -> tuple[int, float, float, float, float]:
    """(n, mean, sample std (ddof 1), CI low, CI high): mean +- t_{(1+c)/2, n-1} s / sqrt(n); NaN where n < 2."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    n = len(values)
    if n == 0:
        return 0, math.nan, math.nan, math.nan, math.nan
    mean = math.fsum(values) / n
    if n < 2:
        return n, mean, math.nan, math.nan, math.nan
    std = math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (n - 1))
    half = student_t_ppf(0.5 * (1.0 + confidence), n - 1) * std / math.sqrt(n)
    return n, mean, std, mean - half, mean + half


def _numbers(value: Any) -> list[float] | None:
    """All numbers of a (nested) list, or None when it holds anything else."""
    out: list[float] = []
    for item in value:
        if isinstance(item, list):
            inner = _numbers(item)
            if inner is None:
                return None
            out.extend(inner)
        elif isinstance(item, (int, float)):
            out.append(float(item))
        elif item is not None:
            return None
    return out


def flatten_numeric(obj: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """Numeric leaves of a nested dict under dotted names: numbers as floats, bools as 0/1, (nested) lists of
    numbers as their mean; None, NaN, strings, empty lists and lists of other things are left out."""
    out: dict[str, float] = {}
    for key, value in obj.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten_numeric(value, f"{name}."))
            continue
        if isinstance(value, list):
            nums = _numbers(value)
            if not nums:
                continue
            x = math.fsum(nums) / len(nums)
        elif isinstance(value, (int, float)):
            x = float(value)
        else:
            continue
        if math.isfinite(x):
            out[name] = x
    return out


@dataclass(frozen=True)
class SummaryRow:
    """Statistics of one metric over the seeds of one (scenario, scheme, swept setting)."""

    scenario: str
    scheme: str
    setting: tuple[tuple[str, Any], ...]  # swept parameter values
    metric: str
    n: int
    mean: float
    std: float
    ci_low: float
    ci_high: float
    cases_ok: int
    cases_failed: int


def summarize(out_dir: str | Path, confidence: float = 0.95) -> list[SummaryRow]:
    """Mean, sample std and a Student-t confidence interval of every numeric metric of the ok cases, per scheme and
    setting (scenario + swept parameters from grid.json; without it, the parameters that vary)."""
    out = Path(out_dir)
    if not (out / RESULTS).exists():
        raise ValueError(f"{out}: no {RESULTS} (is this a batch output folder?)")
    records = read_results(out)
    grid_file = out / GRID_JSON
    if grid_file.exists():
        grid = json.loads(grid_file.read_text())
        sweep_keys = list(grid.get("sweep", {}))
        order = [c["id"] for c in grid.get("cases", [])]
        in_grid = set(order)
        records = {i: r for i, r in records.items() if i in in_grid} if order else records
    else:
        order = []
        values: dict[str, set] = {}
        for rec in records.values():
            for k, v in rec["case"]["params"].items():
                values.setdefault(k, set()).add(canonical_json(v))
        sweep_keys = [k for k, v in values.items() if len(v) > 1]
    known = set(order)
    ordered = [records[i] for i in order if i in records] + [r for i, r in records.items() if i not in known]

    groups: dict[tuple, dict[str, Any]] = {}
    for rec in ordered:
        case = rec["case"]
        setting = tuple((k, case["params"].get(k)) for k in sweep_keys)
        key = (case["scenario"], case["scheme"], canonical_json(setting))
        group = groups.setdefault(key, {"setting": setting, "ok": 0, "failed": 0, "metrics": {}})
        if rec["status"] != "ok":
            group["failed"] += 1
            continue
        group["ok"] += 1
        for name, x in flatten_numeric(rec.get("result", {})).items():
            group["metrics"].setdefault(name, []).append(x)
    rows = []
    for (scenario, scheme, _), group in groups.items():
        for metric, xs in group["metrics"].items():
            n, mean, std, lo, hi = mean_std_ci(xs, confidence)
            rows.append(SummaryRow(scenario, scheme, group["setting"], metric, n, mean, std, lo, hi,
                                   group["ok"], group["failed"]))
        if not group["metrics"]:
            rows.append(SummaryRow(scenario, scheme, group["setting"], "", 0, math.nan, math.nan, math.nan,
                                   math.nan, group["ok"], group["failed"]))
    return rows


def _cell(x: Any) -> str:
    if isinstance(x, float):
        return "" if not math.isfinite(x) else repr(x)
    return str(x)


def write_summary(out_dir: str | Path, rows: Sequence[SummaryRow] | None = None, confidence: float = 0.95) -> Path:
    """Writes DIR/summary.csv atomically: scenario, scheme, swept parameters, metric, n, mean, std, ci95_low,
    ci95_high, cases_ok, cases_failed (one row per setting and metric; empty cells where undefined)."""
    from .io import write_text_atomic

    out = Path(out_dir)
    rows = summarize(out, confidence) if rows is None else rows
    keys = list(dict.fromkeys(k for r in rows for k, _ in r.setting))
    pct = f"{100 * confidence:g}"
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["scenario", "scheme", *keys, "metric", "n", "mean", "std", f"ci{pct}_low", f"ci{pct}_high",
                     "cases_ok", "cases_failed"])
    for r in rows:
        setting = dict(r.setting)
        writer.writerow([r.scenario, r.scheme, *(_cell(setting.get(k, "")) for k in keys), r.metric, r.n,
                         _cell(r.mean), _cell(r.std), _cell(r.ci_low), _cell(r.ci_high), r.cases_ok,
                         r.cases_failed])
    return write_text_atomic(out / SUMMARY, buf.getvalue())


def format_summary(rows: Iterable[SummaryRow]) -> str:
    """A plain-text table of summary rows: setting, metric, n, mean, std and the 95 % CI."""
    table = [("scenario", "scheme", "setting", "metric", "n", "mean", "std", "95% CI", "ok", "failed")]

    def g(x: float) -> str:
        return f"{x:.4g}" if math.isfinite(x) else "-"

    for r in rows:
        setting = " ".join(f"{k}={v}" for k, v in r.setting) or "-"
        ci = f"[{g(r.ci_low)}, {g(r.ci_high)}]" if math.isfinite(r.ci_low) else "-"
        table.append((r.scenario, r.scheme, setting, r.metric or "-", str(r.n), g(r.mean), g(r.std), ci,
                      str(r.cases_ok), str(r.cases_failed)))
    widths = [max(len(row[i]) for row in table) for i in range(len(table[0]))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
                     for row in table)


# ----------------------------------------------------------------------------------------------------------------
# Command line
# ----------------------------------------------------------------------------------------------------------------

_EPILOG = """grid file (TOML): name, description, scenarios = [...], schemes = [...], seeds = N | [s, ...] |
{start = S, count = N}, record = ["metrics"] (dotted paths into each case result, or ["all"]),
[sweep] "dotted.param" = [v1, v2, ...] (cartesian product), [fixed] "dotted.param" = v (every case).
A case's seed is the listed seed; its id hashes its content, so results do not depend on workers or backend.
A rerun into the same DIR skips finished cases (failed ones too, unless --retry-failed); Ctrl-C keeps every
finished result. Exit codes: 0 all ok, 1 some case failed, 2 bad input, 130 interrupted."""


def add_batch_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Adds `batch` (run a grid, or `batch summarize DIR`) to an argparse subparsers object."""
    p = subparsers.add_parser(
        "batch", help="run a grid of cases headless (process pool or Ray), resumable; or summarize a batch folder",
        description="aam batch GRID.toml [options]: run the grid's cases into DIR/results.jsonl (resumable).\n"
                    "aam batch summarize DIR: statistics per scheme and setting into DIR/summary.csv.",
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("grid", metavar="GRID.toml|summarize", help="grid file to run, or the word summarize")
    p.add_argument("dir", nargs="?", metavar="DIR", help="with summarize: the batch output folder")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes (local; 1 runs in-process) or Ray tasks in flight (default: all CPUs)")
    p.add_argument("--backend", choices=BACKENDS, default="local", help="local process pool (default) or ray")
    p.add_argument("--address", default=None,
                   help="with --backend ray: join this cluster ('auto' or HOST:PORT); default: start a local Ray")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: runs/<grid name>)")
    p.add_argument("--retry-failed", action="store_true", help="rerun cases whose last result is an error")
    p.add_argument("--threads-per-worker", type=int, default=1,
                   help="BLAS/OpenMP threads in each pool worker (default 1)")
    p.add_argument("--space", default=DEFAULT_SPACE_MODULE,
                   help=f"module declaring SCHEMES, PARAMETERS, scenario_names() (default {DEFAULT_SPACE_MODULE})")
    p.add_argument("--case-fn", default=None, help="case function 'module:function' or 'file.py:function' "
                                                    "(default: SPACE:run_case)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=main_batch)
    return p


def main_batch(args: argparse.Namespace) -> int:
    """Runs `aam batch` from parsed arguments; returns the exit code (0 ok, 1 failed cases, 2 bad input, 130 ^C)."""
    if args.grid == "summarize":
        if args.dir is None:
            print("aam batch summarize: give the batch folder: aam batch summarize DIR", file=sys.stderr)
            return 2
        try:
            rows = summarize(args.dir)
            path = write_summary(args.dir, rows)
        except (ValueError, OSError) as err:
            print(f"aam batch summarize: {err}", file=sys.stderr)
            return 2
        print(format_summary(rows))
        print(f"summary written to {path}")
        return 0
    if args.dir is not None:
        print(f"aam batch: unexpected argument {args.dir!r} (use --out DIR for the output folder)", file=sys.stderr)
        return 2
    try:
        space = CaseSpace.from_module(args.space, args.case_fn)
        grid = load_grid(args.grid, space)
        out = args.out if args.out is not None else Path("runs") / grid.name
        report = run_batch(grid, out, workers=args.workers, backend=args.backend, address=args.address,
                           retry_failed=args.retry_failed, threads_per_worker=args.threads_per_worker,
                           progress=None if args.quiet else sys.stderr)
    except (ValueError, OSError) as err:
        print(f"aam batch: {err}", file=sys.stderr)
        return 2
    if report.interrupted:
        print(f"aam batch: interrupted; {report.skipped + report.ran}/{report.total} cases have results in "
              f"{report.out_dir / RESULTS}; run the same command again to resume", file=sys.stderr)
        return 130
    print(f"{grid.name}: {report.total} cases, {report.skipped} already done, {report.ran} run now, "
          f"{report.failed} failed, {report.wall_s:.1f} s; results in {report.out_dir / RESULTS}"
          + (" (rerun with --retry-failed to retry the failed ones)" if report.failed else "")
          + f"; statistics: aam batch summarize {report.out_dir}")
    return 1 if report.failed else 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point (`python -m aam_mujoco.batch ...`), the same as `aam batch ...`."""
    parser = argparse.ArgumentParser(prog="aam")
    add_batch_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["batch", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)


if __name__ == "__main__":
    from aam_mujoco.batch import main as _main  # the package's module, not __main__, so workers can unpickle

    sys.exit(_main())
