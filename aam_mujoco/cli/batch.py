"""`aam batch GRID.toml` runs a grid of cases (process pool or Ray, resumable) and `aam batch summarize DIR` writes
the statistics per scheme and setting. See docs/cli.md."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from aam_mujoco.cli.common import (
    EXIT_DIVERGED,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_WRITE,
    POS,
    UsageError,
    check_distinct,
    check_out_folder,
    exit_code_table,
    folder_outputs,
    scenario_input,
    write_failure,
)

__all__ = ["add_parser"]


_BATCH_EPILOG = """grid file (TOML): name, description, scenarios = [...] (names, or .toml files relative to the grid
file), schemes = [...], seeds = N | [s, ...] | {start = S, count = N}, record = ["metrics"] (dotted paths into
each case result, or ["all"]), [sweep] "dotted.param" = [v1, ...] (cartesian product), [fixed] "dotted.param" = v.
A case's seed is the listed seed; its id hashes its content, so results do not depend on workers or backend.
A rerun into the same DIR skips finished cases (failed ones too, unless --retry-failed); Ctrl-C keeps every
finished result, and so does SIGTERM (a scheduler's timeout): the workers are stopped with the batch.
A case whose flight diverges is kept with its metrics (status "diverged"); summarize counts the failed and the
diverged cases per setting beside the statistics, which are over the cases that flew to the end.
"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Adds `aam batch` to the `aam` subparsers."""
    from aam_mujoco.batch import BACKENDS, DEFAULT_SPACE_MODULE

    p = sub.add_parser(
        "batch", help="run a grid of cases headless (process pool or Ray), resumable; or summarize a batch folder",
        description="aam batch GRID.toml [options]: run the grid's cases into DIR/results.jsonl (resumable).\n"
                    "aam batch summarize DIR: statistics per scheme and setting into DIR/summary.csv.",
        epilog=_BATCH_EPILOG + exit_code_table())
    p.add_argument("grid", metavar="GRID.toml|summarize", help="grid file to run, or the word summarize")
    p.add_argument("dir", nargs="?", metavar="DIR", help="with summarize: the batch output folder")
    p.add_argument("--workers", type=POS, default=None,
                   help="worker processes (local; 1 runs in-process) or Ray tasks in flight (default: all CPUs)")
    p.add_argument("--backend", choices=BACKENDS, default="local", help="local process pool or ray")
    p.add_argument("--address", default=None,
                   help="with --backend ray: join this cluster ('auto' or HOST:PORT); default: start a local Ray")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: runs/<grid name>)")
    p.add_argument("--retry-failed", action="store_true", help="rerun cases whose last result is an error")
    p.add_argument("--threads-per-worker", type=POS, default=1,
                   help="BLAS/OpenMP threads in each pool worker")
    p.add_argument("--space", default=DEFAULT_SPACE_MODULE,
                   help="module declaring SCHEMES, PARAMETERS, scenario_names()")
    p.add_argument("--case-fn", default=None, help="case function 'module:function' or 'file.py:function' "
                                                    "(default: SPACE:run_case)")
    p.add_argument("--records", action="store_true",
                   help="keep each case's flight record in DIR/records/<case id>.nc (named in its results line)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_batch)


def _cmd_batch_summarize(args: argparse.Namespace) -> int:
    from aam_mujoco.batch import format_summary, summarize, write_summary

    if args.dir is None:
        raise UsageError("give the batch folder: aam batch summarize DIR")
    from aam_mujoco.batch import RESULTS, SUMMARY

    folder = Path(args.dir)
    check_distinct({f"DIR {folder / RESULTS}": folder / RESULTS}, folder_outputs("DIR", folder, [SUMMARY]))
    try:
        rows = summarize(args.dir)
    except (ValueError, OSError) as err:
        raise UsageError(f"summarize: {err}") from None
    path = write_summary(args.dir, rows)   # an OSError here (a full disk): exit 5, the results untouched
    try:
        print(format_summary(rows))
        print(f"summary written to {path}", flush=True)
    except BrokenPipeError:  # `aam batch summarize DIR | head`: the reader has what it wanted; the CSV is written
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())   # no second error when Python flushes
    return EXIT_OK


def _check_batch_outputs(grid_file: str, grid: object, out: Path) -> None:
    """UsageError when a file `aam batch` writes into `out` is the grid file or a scenario file the grid names."""
    from aam_mujoco.batch import GRID_JSON, RESULTS, SUMMARY
    from aam_mujoco.batch.store import LOCK

    inputs: dict[str, Path | None] = {"GRID": Path(grid_file)}
    inputs.update({f"scenario {name}": scenario_input(name) for name in getattr(grid, "scenarios", ())})
    check_distinct(inputs, folder_outputs("--out", out, [RESULTS, GRID_JSON, SUMMARY, LOCK]))


def _kept(out: Path) -> str:
    """How many cases have results in `out` (after a failed write), and how to go on."""
    from aam_mujoco.batch import RESULTS, read_results

    try:
        done = len(read_results(out / RESULTS))
    except (OSError, ValueError):
        done = 0
    return f"{done} cases have results in {out / RESULTS}; run the same command again to resume"


def _cmd_batch(args: argparse.Namespace) -> int:
    """`aam batch`: exit code 0 every case ok, 1 some case failed, 3 some case diverged (none failed), 2 bad input,
    5 an output could not be written (the finished cases kept), 130 interrupted (Ctrl-C or SIGTERM)."""
    from aam_mujoco.batch import RESULTS, CaseSpace, load_grid, run_batch

    if args.grid == "summarize":
        return _cmd_batch_summarize(args)
    if args.dir is not None:
        raise UsageError(f"unexpected argument {args.dir!r} (use --out DIR for the output folder)")
    if args.address is not None and args.backend != "ray":
        raise UsageError("--address is the Ray cluster to join: it needs --backend ray")
    check_out_folder("--out", args.out)
    try:
        space = CaseSpace.from_module(args.space, args.case_fn)
        grid = load_grid(args.grid, space)
    except (ValueError, OSError) as err:
        raise UsageError(str(err)) from None
    out = args.out if args.out is not None else Path("runs") / grid.name
    check_out_folder("--out", out)
    _check_batch_outputs(args.grid, grid, out)
    try:
        report = run_batch(grid, out, workers=args.workers, backend=args.backend, address=args.address,
                           retry_failed=args.retry_failed, threads_per_worker=args.threads_per_worker,
                           progress=None if args.quiet else sys.stderr, records=args.records)
    except ValueError as err:  # the folder holds another grid, or another batch runs into it
        raise UsageError(str(err)) from None
    except OSError as err:  # a full disk or an I/O error after some cases ran: they are kept, resumable
        err.filename = err.filename or str(out)   # an append to results.jsonl names no file: say the folder
        print(f"aam batch: {write_failure(err)}; {_kept(out)}", file=sys.stderr)
        return EXIT_WRITE
    if report.note:
        print(f"aam batch: {report.note}", file=sys.stderr)
    if report.interrupted:
        print(f"aam batch: interrupted; {report.skipped + report.ran}/{report.total} cases have results in "
              f"{report.out_dir / RESULTS}; run the same command again to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(f"{grid.name}: {report.total} cases, {report.skipped} already done, {report.ran} run now, "
          f"{report.failed} failed, {report.diverged} diverged, {report.wall_s:.1f} s; results in "
          f"{report.out_dir / RESULTS}"
          + (" (rerun with --retry-failed to retry the failed ones)" if report.failed else "")
          + f"; statistics: aam batch summarize {report.out_dir}")
    return EXIT_FAILED if report.failed else EXIT_DIVERGED if report.diverged else EXIT_OK
