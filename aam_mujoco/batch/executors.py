"""Running cases: one case in a worker (`run_one`), and the executors that run many (in-process, a local process
pool, Ray tasks).

An executor has `window` (cases it wants in flight), `in_flight()`, `submit(case)`, `wait(timeout)`, `collect()`
(the results lines finished since the last call) and `close(interrupted)`. Pool workers ignore SIGINT (the parent
coordinates the stop) and cap BLAS/OpenMP threads: the thread variables are in the environment a worker is spawned
with (`child_environment`), so they are in place before anything in it loads numpy or torch (unpickling its
initializer imports `aam_mujoco`, which imports gymnasium, hence numpy).
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import signal
import socket
import time
import traceback
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Protocol

from aam_mujoco.batch.grid import import_module

__all__ = ["BACKENDS", "OUTCOMES", "THREAD_VARS", "child_environment", "die_with_parent", "watch_process",
           "Executor", "InlineExecutor", "PoolExecutor", "RayExecutor", "error_line",
           "load_case_fn", "make_executor", "run_one"]

BACKENDS = ("local", "ray")
OUTCOMES = ("diverged", "collided")
"""Statuses a case function may report in its result's "status" (beside "ok"): recorded as the line's status."""
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")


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
        from aam_mujoco.util.io import to_jsonable

        kept, missing = _select(to_jsonable(result), record)
        json.dumps(kept, allow_nan=False)
        if result.get("status") in OUTCOMES:  # a flight that diverged (or collided) is a result, kept as such
            line["status"] = str(result["status"])
            line["message"] = str(result.get("message", ""))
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


def error_line(case: Mapping[str, Any], message: str, tb: str = "") -> dict[str, Any]:
    """An error line written by the parent for a case whose worker could not report (pid unknown: null)."""
    return {"id": case["id"], "status": "error", "case": dict(case), "error": message, "traceback": tb,
            "wall_s": None, "pid": None, "host": socket.gethostname(), "started": _now_iso()}



def die_with_parent() -> bool:
    """Linux: asks the kernel to SIGKILL this process when its parent dies (prctl PR_SET_PDEATHSIG), and exits at
    once if the parent is already gone (reparented to init). Returns whether the request was made (False on other
    systems, or without libc)."""
    import ctypes
    import ctypes.util
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        ok = libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False
    if os.getppid() == 1:
        os._exit(1)  # the parent died before the request was made: nothing would ever kill this process
    return ok


_PR_SET_PDEATHSIG = 1


def watch_process(pid: int, poll_s: float = 1.0) -> None:
    """Starts a daemon thread that ends this process (os._exit) as soon as process `pid` is gone: a pool worker's watch
    on the batch process (under a forkserver context that process is not the worker's parent: the forkserver is, and it
    outlives a killed batch; under spawn the watch costs nothing and covers a re-parented worker). Uses a pidfd where
    the kernel has them, else polls."""
    import threading

    def wait_pidfd(fd: int) -> None:
        import select

        select.select([fd], [], [])  # readable when the process exits
        os._exit(1)

    def poll() -> None:
        while True:
            with contextlib.suppress(PermissionError):  # exists (another user's pid): keep watching
                try:
                    os.kill(pid, 0)
                except ProcessLookupError:
                    os._exit(1)
            time.sleep(poll_s)

    try:
        fd = os.pidfd_open(pid)  # type: ignore[attr-defined]  # Linux >= 5.3, Python >= 3.9
        target, args = wait_pidfd, (fd,)
    except (AttributeError, OSError):
        target, args = poll, ()
    threading.Thread(target=target, args=args, name="aam-parent-watch", daemon=True).start()


def _init_worker(threads: int | None, batch_pid: int | None = None) -> None:
    """Process-pool worker start: die with the process that forked it and with the batch process `batch_pid`
    (killed outright too), ignore SIGINT (the parent stops the batch) and cap BLAS/OpenMP threads."""
    die_with_parent()
    if batch_pid is not None:
        try:
            os.kill(batch_pid, 0)
        except ProcessLookupError:
            os._exit(1)  # the batch is already gone
        watch_process(batch_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    os.environ.update(child_environment(threads))  # already there (spawned with them): for the record only


def child_environment(threads: int | None) -> dict[str, str]:
    """The thread variables a pool worker starts with: `threads` for each of THREAD_VARS that this process's
    environment does not set already (a user's own setting wins); nothing when `threads` is None."""
    if threads is None:
        return {}
    return {var: str(threads) for var in THREAD_VARS if var not in os.environ}


@contextlib.contextmanager
def _environment(updates: Mapping[str, str]):
    """This process's environment with `updates` set for the duration (what a spawned child inherits), restored
    afterwards."""
    saved = {var: os.environ.get(var) for var in updates}
    os.environ.update(updates)
    try:
        yield
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value


class InlineExecutor:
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


class PoolExecutor:
    """The local process pool. When a worker dies (a crash in native code, os._exit, the OOM killer), the cases
    that were in flight are rerun one at a time in a fresh pool, so that only the case that kills its worker when
    running alone is recorded as an error; the rest carry on."""

    def __init__(self, workers: int, case_fn: str, record: Sequence[str], threads: int | None) -> None:
        import multiprocessing

        self.workers, self.case_fn, self.record, self.threads = workers, case_fn, tuple(record), threads
        # spawn, not forkserver: a spawned worker inherits this process's environment as it is when the worker
        # starts (with the thread variables, see submit), a forkserver's worker the environment of whenever the
        # process-wide forkserver started (and the modules it preloaded, numpy among them under `aam`).
        self.context = multiprocessing.get_context("spawn")
        self.environment = child_environment(threads)
        self.futures: dict[Any, dict] = {}
        self.done: set = set()
        self.suspects: deque[dict] = deque()  # in flight when a worker died: rerun alone
        self.alone: Any = None  # the future of a suspect running alone
        self.lines: list[dict] = []  # error lines made outside collect, returned by the next collect
        self.executor = self._new_executor()

    def _new_executor(self):
        from concurrent.futures import ProcessPoolExecutor

        with _environment(self.environment):
            return ProcessPoolExecutor(max_workers=self.workers, mp_context=self.context, initializer=_init_worker,
                                       initargs=(self.threads, os.getpid()))

    @property
    def window(self) -> int:
        return 1 if self.suspects or self.alone is not None else 2 * self.workers

    def in_flight(self) -> int:
        return len(self.futures) + len(self.suspects)

    def submit(self, case: dict) -> None:
        from concurrent.futures.process import BrokenProcessPool

        try:
            with _environment(self.environment):  # workers start on demand, in submit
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
            self.lines.append(error_line(lost[0][1], "worker process died while running this case (killed, or a "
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
                out.append(error_line(case, f"{type(err).__name__}: {err}", traceback.format_exc()))
        self.done = set()
        if lost:
            self._broken(lost)
            out += self.lines
            self.lines = []
        elif self.alone is not None and self.alone not in self.futures:
            self.alone = None
        return out

    def drain(self) -> list[dict]:
        """The lines of the cases that finished but were not collected yet (on a stop: kept, not rerun)."""
        out = []
        for fut in list(self.futures):
            if fut.done() and not fut.cancelled() and fut.exception() is None:
                out.append(fut.result())
                del self.futures[fut]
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
    package = Path(__file__).resolve().parents[1]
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


def _child_pids() -> set[int]:
    """The pids of this process's children (Linux /proc; empty elsewhere)."""
    try:
        with open(f"/proc/{os.getpid()}/task/{os.getpid()}/children") as fh:
            return {int(x) for x in fh.read().split()}
    except OSError:
        return set()


def _start_reaper(roots: set[int]) -> Any:
    """Starts `reaper.py` watching this process and the trees under `roots` (None when there is nothing to watch):
    the local Ray a batch started dies with the batch, even when the batch is SIGKILLed."""
    import subprocess
    import sys

    if not roots:
        return None
    script = Path(__file__).with_name("reaper.py")
    return subprocess.Popen([sys.executable, str(script), str(os.getpid()), *map(str, sorted(roots))],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)


class RayExecutor:
    """Ray tasks, one CPU each, at most `window` in flight."""

    def __init__(self, workers: int | None, address: str | None, case_fn: str, record: Sequence[str]) -> None:
        try:
            import ray
        except ImportError as err:
            raise ValueError("backend 'ray' needs the ray package: pip install 'aam-mujoco[distributed]'") from err
        self.ray = ray
        self.reaper: Any = None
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
                before = _child_pids()
                ray.init(num_cpus=workers or os.cpu_count() or 1, include_dashboard=False, log_to_driver=False)
                self.reaper = _start_reaper(_child_pids() - before)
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
                out.append(error_line(case, f"{type(err).__name__}: {err}", traceback.format_exc()))
        self.done = []
        return out

    def drain(self) -> list[dict]:
        """The lines of the tasks that finished but were not collected yet."""
        if not self.refs:
            return []
        ready, _ = self.ray.wait(list(self.refs), num_returns=len(self.refs), timeout=0)
        out = []
        for ref in ready:
            with contextlib.suppress(Exception):
                out.append(self.ray.get(ref, timeout=0))
                del self.refs[ref]
        return out

    def close(self, interrupted: bool) -> None:
        if interrupted:
            for ref in self.refs:
                with contextlib.suppress(Exception):
                    self.ray.cancel(ref, force=True)
        self.refs.clear()
        if self.owned:
            self.ray.shutdown()
        if self.reaper is not None:
            self.reaper.terminate()
            self.reaper.wait()
            self.reaper = None



class Executor(Protocol):
    """What the run loop needs of an executor."""

    @property
    def window(self) -> int:
        """How many cases it wants in flight."""

    def in_flight(self) -> int:
        """Cases submitted and not yet collected."""

    def submit(self, case: dict) -> None:
        """Queues one case."""

    def wait(self, timeout: float) -> None:
        """Blocks until a case finishes or `timeout` seconds pass."""

    def collect(self) -> list[dict]:
        """The results lines finished since the last call."""

    def close(self, interrupted: bool) -> None:
        """Shuts down; `interrupted`: cancel queued cases and stop running ones."""


def make_executor(backend: str, workers: int | None, case_fn: str, record: Sequence[str],
                  threads_per_worker: int | None = 1, address: str | None = None) -> Executor:
    """Ray tasks (backend "ray"), the in-process executor (one worker) or a process pool (None: all CPUs)."""
    if backend == "ray":
        return RayExecutor(workers, address, case_fn, record)
    count = workers or os.cpu_count() or 1
    if count == 1:
        return InlineExecutor(case_fn, record)
    return PoolExecutor(count, case_fn, record, threads_per_worker)
