"""The `aam` command: run a scenario (fixed gains, a DQN policy or a digital-twin scheme), train the DQN, optimise a
SIM, run batches of cases, make the paper's figures and compare the digital-twin schemes. All of its argument
parsing is here; the commands call the library (runner, learn, comm, batch, figures, twin)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from . import paths


def _add_run(sub: argparse._SubParsersAction) -> None:
    from .scenario import FLIGHT_SCHEMES

    p = sub.add_parser("run", help="fly a scenario headless; optionally render an MP4 and write metrics JSON",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog="exit codes: 0 flown without contact; 2 bad input; 3 the flight diverged (partial JSON "
                              "written);\n4 collided: the run flew to the end but an eVTOL touched the ground, an "
                              "obstacle or another eVTOL\n(the contacts are listed; the JSON and the video are "
                              "written). The safety filter is the scenario's [safety] table.")
    p.add_argument("scenario", help="scenario file, or the name of a shipped one (e.g. three_obstacles)")
    p.add_argument("--video", type=Path, default=None, help="write an MP4 here (H.264)")
    p.add_argument("--json", type=Path, default=None, help="write the result (series and metrics) as JSON here")
    p.add_argument("--seed", type=int, default=None, help="override the scenario seed")
    p.add_argument("--slots", type=int, default=None, help="fly only the first N slots")
    p.add_argument("--no-comm", action="store_true", help="skip the SIM optimisation (no rates)")
    p.add_argument("--policy", type=Path, default=None,
                   help="fly the gains of a trained DQN checkpoint (e.g. assets/policies/three_obstacles.pt)")
    p.add_argument("--scheme", default="fixed", choices=FLIGHT_SCHEMES,
                   help="fixed gains (default), dqn (needs --policy or a committed policy), or a digital-twin "
                        "scheme of Alg. 5: dt, predetermined, no_comm")
    p.add_argument("--sync-every", type=int, default=None, help="digital-twin sync period f_re in slots (dt)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_run)


def _cmd_run(args: argparse.Namespace) -> int:
    from .batch.cases import policy_path
    from .runner import DivergenceError, run
    from .scenario import TWIN_SCHEMES, ScenarioError, load

    try:
        scenario = load(paths.scenario_path(args.scenario))
    except (ScenarioError, FileNotFoundError) as err:
        print(f"aam run: {err}", file=sys.stderr)
        return 2

    scheme = "dqn" if args.policy is not None and args.scheme == "fixed" else args.scheme
    policy_file = args.policy
    if policy_file is None and scheme != "fixed":
        policy_file = policy_path(scenario.name)
        if policy_file is None and scheme == "dqn":
            print("aam run: --scheme dqn needs --policy (no committed policy in assets/policies/)", file=sys.stderr)
            return 2
    try:
        if scheme in TWIN_SCHEMES:
            from .twin import run_twin

            result = run_twin(scenario, scheme=scheme, seed=args.seed, sync_every=args.sync_every,
                              policy=policy_file, policy_no_comm=policy_path(scenario.name, no_comm=True),
                              slots=args.slots, video=args.video, progress=not args.quiet)
        else:
            policy = None
            if scheme == "dqn":
                from .retune import RetunePolicy

                policy = RetunePolicy(policy_file, scenario)
            result = run(scenario, seed=args.seed, slots=args.slots, video=args.video, comm=not args.no_comm,
                         progress=not args.quiet, policy=policy, scheme=scheme)
    except (ValueError, FileNotFoundError) as err:  # CheckpointError and bad settings are ValueErrors
        print(f"aam run: {err}", file=sys.stderr)
        return 2
    except DivergenceError as err:
        if args.json is not None and err.result is not None:
            err.result.write_json(args.json)
            print(f"partial result written to {args.json}", file=sys.stderr)
        print(f"aam run: {err}", file=sys.stderr)
        return 3
    print(result.summary())
    if args.json is not None:
        result.write_json(args.json)
        print(f"metrics written to {args.json}")
    if args.video is not None:
        print(f"video written to {args.video}")
    if result.status == "collided":
        print(f"aam run: collided: {result.message}", file=sys.stderr)
        return 4
    return 0


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the DQN that retunes the field gains (Alg. 4) on a scenario")
    p.add_argument("scenario", help="scenario file, or the name of a shipped one")
    p.add_argument("--episodes", type=int, default=300, help="episodes in total (a resume runs the remaining ones)")
    p.add_argument("--out", type=Path, required=True, help="output folder: train_log.csv, checkpoint.pt, PNG")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-comm", action="store_true", help="drop the SIM-rate term of the reward (without Comm)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument("--eps-decay-steps", type=int, default=None, help="steps over which epsilon decays")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)


def _cmd_train(args: argparse.Namespace) -> int:
    from .envs.corridor_env import CorridorFieldsEnv
    from .learn import CheckpointError, DQNConfig, train
    from .scenario import ScenarioError, load

    try:
        scenario = load(paths.scenario_path(args.scenario))
    except (ScenarioError, FileNotFoundError) as err:
        print(f"aam train: {err}", file=sys.stderr)
        return 2
    if args.episodes < 1:
        print(f"aam train: --episodes must be >= 1, got {args.episodes}", file=sys.stderr)
        return 2
    config = None
    if not args.resume:
        steps = args.eps_decay_steps or max(200, args.episodes * scenario.time.slots // 2)
        config = DQNConfig(eps_decay_steps=steps)
    comm = not args.no_comm

    def make_env():
        return CorridorFieldsEnv(scenario, comm=comm)

    try:
        summary = train(make_env, args.episodes, args.out, config=config, seed=args.seed, resume=args.resume,
                        progress=not args.quiet, torch_threads=1)
    except CheckpointError as err:
        print(f"aam train: {err}", file=sys.stderr)
        return 2
    print(summary)
    return 0


def _add_sim(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="optimise the SIM for positions and compare joint, phase-only, power-only, MIMO "
                                   "under each objective (sum rate, proportional fairness)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--scenario", help="use this scenario's [sim] settings and its corridor centreline")
    src.add_argument("--positions", type=Path, help=".npy or .csv file of positions, shape (N, M, 3) or (N, 3M)")
    p.add_argument("--slots", type=int, default=None, help="number of slots along the centreline (default: scenario)")
    p.add_argument("--restarts", type=int, default=3, help="seeded random restarts of the joint optimisation")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=None, help="write the comparison as JSON here")
    p.set_defaults(func=_cmd_sim)


def _load_positions(path: Path):
    import numpy as np

    if path.suffix == ".npy":
        arr = np.load(path, allow_pickle=False)
    else:
        arr = np.loadtxt(path, delimiter=",", ndmin=2)
    if arr.ndim == 2:
        if arr.shape[1] % 3:
            raise ValueError(f"{path}: positions need 3 columns per eVTOL, got {arr.shape[1]} columns")
        arr = arr.reshape(arr.shape[0], -1, 3)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"{path}: positions must have shape (N, M, 3) or (N, 3M), got {arr.shape}")
    return arr


def _cmd_sim(args: argparse.Namespace) -> int:
    import numpy as np

    from .comm import OBJECTIVES, SimChannel, SimConfig
    from .comm.compare import compare_sim_schemes, format_table
    from .scenario import ScenarioError, load

    try:
        if args.scenario:
            scenario = load(paths.scenario_path(args.scenario))
            config = scenario.sim
            n = scenario.time.slots if args.slots is None else int(args.slots)
            if n < 1:
                raise ValueError(f"--slots must be >= 1, got {n}")
            positions = scenario.lane_positions(np.linspace(0.0, scenario.build_corridor().length, n))
        else:
            config = SimConfig()
            positions = _load_positions(args.positions)
        channel = SimChannel(config)
        comparisons = {objective: compare_sim_schemes(channel, positions, objective=objective,
                                                      restarts=args.restarts, seed=args.seed)
                       for objective in OBJECTIVES}
    except (ScenarioError, FileNotFoundError, ValueError) as err:
        print(f"aam sim: {err}", file=sys.stderr)
        return 2
    for objective, comparison in comparisons.items():
        station = " (the station's)" if objective == config.objective else ""
        print(f"objective: {objective}{station}\n{format_table(comparison)}\n")
    if args.json is not None:
        from .io import write_json_atomic

        write_json_atomic(args.json, {k: c.to_dict() for k, c in comparisons.items()})
    return 0


_BATCH_EPILOG = """grid file (TOML): name, description, scenarios = [...], schemes = [...], seeds = N | [s, ...] |
{start = S, count = N}, record = ["metrics"] (dotted paths into each case result, or ["all"]),
[sweep] "dotted.param" = [v1, v2, ...] (cartesian product), [fixed] "dotted.param" = v (every case).
A case's seed is the listed seed; its id hashes its content, so results do not depend on workers or backend.
A rerun into the same DIR skips finished cases (failed ones too, unless --retry-failed); Ctrl-C keeps every
finished result. Exit codes: 0 all ok, 1 some case failed, 2 bad input, 130 interrupted."""


def _add_batch(sub: argparse._SubParsersAction) -> None:
    from .batch import BACKENDS, DEFAULT_SPACE_MODULE

    p = sub.add_parser(
        "batch", help="run a grid of cases headless (process pool or Ray), resumable; or summarize a batch folder",
        description="aam batch GRID.toml [options]: run the grid's cases into DIR/results.jsonl (resumable).\n"
                    "aam batch summarize DIR: statistics per scheme and setting into DIR/summary.csv.",
        epilog=_BATCH_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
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
    p.set_defaults(func=_cmd_batch)


def _cmd_batch_summarize(args: argparse.Namespace) -> int:
    from .batch import format_summary, summarize, write_summary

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


def _cmd_batch(args: argparse.Namespace) -> int:
    """`aam batch`: exit code 0 every case ok, 1 some case failed, 2 bad input, 130 interrupted."""
    from .batch import RESULTS, CaseSpace, load_grid, run_batch

    if args.grid == "summarize":
        return _cmd_batch_summarize(args)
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


def _add_figures(sub: argparse._SubParsersAction) -> None:
    from .figures import FIGURES

    p = sub.add_parser(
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
    p.set_defaults(func=_cmd_figures)


def _cmd_figures(args: argparse.Namespace) -> int:
    """`aam figures`: exit code 0 every figure made, 1 some figure not made (see figures.json), 2 bad input or
    matplotlib missing, 130 interrupted."""
    from .figures import FiguresError, FigureSettings, run_figures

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
    except (FiguresError, ValueError) as err:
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


def _add_twin(sub: argparse._SubParsersAction) -> None:
    from .comm import OBJECTIVES

    p = sub.add_parser("twin", help="digital-twin tools: `aam twin compare` (dt / predetermined / no_comm)")
    twin_sub = p.add_subparsers(dest="twin_command", required=True)
    c = twin_sub.add_parser(
        "compare", help="compare dt, predetermined and no_comm over seeds, and the deviation against the syncs",
        description="aam twin compare: dt / predetermined / no_comm on each scenario over seeds 0..N-1 (sum rate, "
                    "mean deviation, link statistics, paired differences) and the mean deviation against the "
                    "number of syncs on three_obstacles.")
    c.add_argument("--scenarios", nargs="+", default=["three_obstacles", "five_obstacles"])
    c.add_argument("--seeds", type=int, default=10, help="number of seeds (0..n-1)")
    c.add_argument("--policy", default="auto", help="auto | rule | fixed | PATH to a DQN checkpoint")
    c.add_argument("--policy-no-comm", default="auto", help="auto | fixed | PATH (used by no_comm)")
    c.add_argument("--objective", default=None, choices=OBJECTIVES,
                   help="the station's SIM objective (default: each scenario's [sim] objective)")
    c.add_argument("--sync-every", type=int, default=10)
    c.add_argument("--slots", type=int, default=None)
    c.add_argument("--no-disturbances", action="store_true", help="keep the scenarios' own disturbances")
    c.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    c.set_defaults(func=_cmd_twin_compare)


def _cmd_twin_compare(args: argparse.Namespace) -> int:
    import json

    from .io import to_jsonable
    from .twin import COMPARE_DISTURBANCES, compare_schemes, format_comparison

    pol: object = None if args.policy == "fixed" else args.policy
    pol_nc: object = None if args.policy_no_comm == "fixed" else args.policy_no_comm
    res = compare_schemes(args.scenarios, tuple(range(args.seeds)),
                          disturbances=None if args.no_disturbances else COMPARE_DISTURBANCES, policy=pol,
                          policy_no_comm=pol_nc, objective=args.objective, sync_every=args.sync_every,
                          slots=args.slots, progress=not args.json)
    if args.json:
        print(json.dumps(to_jsonable(res)))
    else:
        print(format_comparison(res))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the `aam` command."""
    parser = argparse.ArgumentParser(prog="aam", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    _add_run(sub)
    _add_train(sub)
    _add_sim(sub)
    _add_batch(sub)
    _add_figures(sub)
    _add_twin(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `aam` console script."""
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())

