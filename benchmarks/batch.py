"""Batch evaluator throughput: cases per minute on 1 and on 2 workers for one scenario, headless, and their ratio.

    PYTHONPATH=. .venv/bin/python benchmarks/batch.py [--quick] [--json]
    PYTHONPATH=. .venv/bin/python benchmarks/batch.py --space tests.helpers.batch_toy \
        --case-fn tests.helpers.batch_toy:busy_case

Both runs fly the same cases (scenario three_obstacles, one scheme, seeds 0..N-1) through `run_batch` into fresh
folders: 1 worker runs in-process (the baseline), 2 workers use the process pool, whose start-up is included in
its time. BLAS/OpenMP are limited to one thread per process in both runs (set here before numpy loads), so the
ratio measures process parallelism, not threads. The aim is >= 1.8x on 2 free cores. The two runs must give the
same results (checked and reported). By default the cases come from `aam_mujoco.batch.cases.run_case`; `--space` and
`--case-fn` swap in another case space (e.g. the CPU-bound toy `tests.helpers.batch_toy:busy_case`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from aam_mujoco.batch import THREAD_VARS, read_results, run_batch
from aam_mujoco.batch.grid import DEFAULT_SPACE_MODULE, CaseSpace, parse_grid

for _var in THREAD_VARS:  # before anything imports numpy, in this process and (inherited) in the pool workers
    os.environ.setdefault(_var, "1")


def _value(text: str):
    try:
        return json.loads(text)
    except ValueError:
        return text


def measure(space: CaseSpace, scenario: str, scheme: str, cases: int, workers: int, fixed: dict,
            folder: Path) -> dict:
    """Runs the grid on `workers` workers into `folder`; returns its figures and results."""
    grid = parse_grid({"name": f"bench_w{workers}", "scenarios": [scenario], "schemes": [scheme], "seeds": cases,
                       "fixed": fixed}, space, source="<benchmark>")
    t0 = time.perf_counter()
    report = run_batch(grid, folder, workers=workers)
    wall = time.perf_counter() - t0
    lines = read_results(folder)
    errors = [x["error"] for x in lines.values() if x["status"] == "error"]
    return {"workers": workers, "cases": report.total, "failed": report.failed, "wall_s": wall,
            "cases_per_min": 60.0 * report.total / wall,
            "mean_case_s": sum(x["wall_s"] or 0.0 for x in lines.values()) / max(1, len(lines)),
            "first_error": errors[0] if errors else None,
            "results": {i: x.get("result") for i, x in lines.items()}}


def main(argv: list[str] | None = None) -> int:
    """Measures and prints cases/min on 1 and 2 workers and the ratio; --json prints one JSON object."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer cases (finishes in under a minute for short cases)")
    p.add_argument("--json", action="store_true", help="print one JSON object with the figures")
    p.add_argument("--space", default=DEFAULT_SPACE_MODULE, help="case space module (or .py file)")
    p.add_argument("--case-fn", default=None, help="case function MODULE:FUNC (default SPACE:run_case)")
    p.add_argument("--scenario", default="three_obstacles")
    p.add_argument("--scheme", default=None, help="default: 'dt' if the space has it, else its first scheme")
    p.add_argument("--cases", type=int, default=None, help="cases per run (default 8; 4 with --quick)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="fixed parameter override for every case (repeatable), e.g. --set toy.work=20000")
    args = p.parse_args(argv)
    try:
        space = CaseSpace.from_module(args.space, args.case_fn)
    except ValueError as err:
        print(f"benchmarks/batch.py: {err}\nthe real case function is not available yet; measure the evaluator "
              f"itself with --space tests.helpers.batch_toy --case-fn tests.helpers.batch_toy:busy_case",
              file=sys.stderr)
        return 2
    scheme = args.scheme or ("dt" if "dt" in space.schemes else space.schemes[0])
    cases = args.cases or (4 if args.quick else 8)
    fixed = {}
    for item in args.set:
        key, sep, text = item.partition("=")
        if not sep:
            p.error(f"--set expects KEY=VALUE, got {item!r}")
        fixed[key] = _value(text)
    with tempfile.TemporaryDirectory(prefix="aam-batch-bench-") as tmp:
        try:
            runs = [measure(space, args.scenario, scheme, cases, w, fixed, Path(tmp) / f"w{w}") for w in (1, 2)]
        except ValueError as err:
            print(f"benchmarks/batch.py: {err}", file=sys.stderr)
            return 2
    one, two = runs
    figures = {"benchmark": "batch", "case_fn": space.case_fn, "scenario": args.scenario, "scheme": scheme,
               "cases": cases, "cpu_count": os.cpu_count(), "fixed": fixed,
               "workers_1": {k: v for k, v in one.items() if k != "results"},
               "workers_2": {k: v for k, v in two.items() if k != "results"},
               "ratio": two["cases_per_min"] / one["cases_per_min"],
               "identical_results": one["results"] == two["results"]}
    if args.json:
        print(json.dumps(figures))
    else:
        print(f"batch throughput: {args.scenario} / {scheme}, {cases} cases, case_fn {space.case_fn}, "
              f"{os.cpu_count()} CPUs")
        for run in runs:
            mode = "in-process (baseline)" if run["workers"] == 1 else "process pool"
            print(f"  {run['workers']} worker(s), {mode:<21}: {run['wall_s']:7.2f} s  {run['cases_per_min']:8.1f} "
                  f"cases/min  (mean case {run['mean_case_s']:.2f} s, {run['failed']} failed)")
        print(f"  ratio 2 workers / 1 worker: {figures['ratio']:.2f}x  (aim >= 1.8x on 2 free cores); identical "
              f"results: {figures['identical_results']}")
        for run in runs:
            if run["first_error"]:
                print(f"  first error ({run['workers']} worker(s)): {run['first_error']}")
    return 0 if one["failed"] == two["failed"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
