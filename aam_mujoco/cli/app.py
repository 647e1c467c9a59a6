"""The `aam` command: run a scenario (fixed gains, a DQN policy or a digital-twin scheme), train the DQN, optimise a
SIM, run batches of cases, make the paper's figures and compare the digital-twin schemes. All of its argument
parsing is here; the commands call the library (runner, learn, comm, batch, figures, twin)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from aam_mujoco._version import __version__
from aam_mujoco.util import paths

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_DIVERGED, EXIT_COLLIDED, EXIT_INTERRUPTED = 0, 1, 2, 3, 4, 130
EXIT_CODES: tuple[tuple[int, str], ...] = (
    (EXIT_OK, "ok"),
    (EXIT_FAILED, "some cases of a batch, or some figures, failed (the rest is kept)"),
    (EXIT_USAGE, "a user's mistake (arguments, scenario, grid, output path): one line on stderr, nothing run"),
    (EXIT_DIVERGED, "a flight diverged (its partial JSON and video are kept); batch: some case diverged"),
    (EXIT_COLLIDED, "a flight collided: an eVTOL touched something (it flew on; contacts listed, JSON and video kept)"),
    (EXIT_INTERRUPTED, "interrupted (Ctrl-C, SIGTERM): finished work kept; rerun (train: --resume) to go on"),
)
"""The exit codes of every `aam` subcommand; printed by `aam --help` and copied into README.md (a test compares)."""


def exit_code_table() -> str:
    """EXIT_CODES as the plain-text table shown in `aam --help` and in the README."""
    return "exit codes:\n" + "\n".join(f"  {code:<3}  {text}" for code, text in EXIT_CODES)


class UsageError(Exception):
    """A user's mistake found by a command: `main` prints it as one line and returns EXIT_USAGE."""


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default; wraps one-paragraph texts; keeps texts with line breaks (epilogs, tables)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False:  # unset options and flags: the help says what
            return action.help
        return super()._get_help_string(action)

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if "\n" in text:
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (naming the option) and exit code 2."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        kwargs.setdefault("epilog", exit_code_table())
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> Any:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: {message} (see {self.prog} --help)\n")


def _int_at_least(low: int) -> Any:
    """An argparse type: an integer >= low (argparse names the option in its error)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {value}")
        return value

    parse.__name__ = f"integer >= {low}"
    return parse


_NONNEG, _POS = _int_at_least(0), _int_at_least(1)


def _load_scenario(name: str) -> Any:
    """The validated scenario, or UsageError with the file, the field and what is allowed."""
    from aam_mujoco.scenario import ScenarioError, load

    try:
        return load(paths.scenario_path(name))
    except (ScenarioError, OSError) as err:
        raise UsageError(str(err)) from None


def _check_outputs(**outputs: Path | None) -> None:
    """Checks every output file path given (option name -> path) before any work: UsageError if one cannot be
    written (a folder, a FIFO, a dangling link, an unwritable place)."""
    from aam_mujoco.util.io import OutputPathError, check_output_file

    for option, path in outputs.items():
        if path is not None:
            try:
                check_output_file(path, what=f"--{option.replace('_', '-')}")
            except OutputPathError as err:
                raise UsageError(str(err)) from None


def _check_out_folder(option: str, folder: Path | None) -> None:
    """Checks an output folder option before any work (UsageError if it is a file or cannot be written)."""
    from aam_mujoco.util.io import OutputPathError, check_output_folder

    if folder is not None:
        try:
            check_output_folder(folder, what=option)
        except OutputPathError as err:
            raise UsageError(str(err)) from None


def _add_run(sub: argparse._SubParsersAction) -> None:
    from aam_mujoco.scenario import FLIGHT_SCHEMES

    p = sub.add_parser("run", help="fly a scenario headless; optionally render an MP4 and write metrics JSON",
                       description="aam run SCENARIO: fly a scenario file (a path) or a shipped scenario (a bare "
                                   "name) headless; optionally render an MP4 and write the result as JSON. A run "
                                   "whose eVTOLs touched the ground, an obstacle or another eVTOL flies to the end "
                                   "and exits 4 (collided; the contacts are listed, the JSON and the video written); "
                                   "the safety filter is the scenario's [safety] table.")
    p.add_argument("scenario", help="scenario file, or the name of a shipped one (e.g. three_obstacles)")
    p.add_argument("--video", type=Path, default=None, help="write an MP4 here (H.264)")
    p.add_argument("--video-size", default=None, metavar="WxH",
                   help="frame size of --video, e.g. 1280x720 (default: the scenario's [render] width x height)")
    p.add_argument("--json", type=Path, default=None,
                   help="write the result (metrics, events, series) as JSON here; keys: docs/run-json.md")
    p.add_argument("--no-series", action="store_true",
                   help="leave the slot and guidance-rate series out of the JSON (metrics and events only)")
    p.add_argument("--seed", type=_NONNEG, default=None, help="override the scenario seed")
    p.add_argument("--slots", type=_POS, default=None, help="fly only the first N slots")
    p.add_argument("--no-comm", action="store_true", help="skip the SIM optimisation (no rates)")
    p.add_argument("--policy", type=Path, default=None,
                   help="fly the gains of a trained DQN checkpoint (e.g. assets/policies/three_obstacles.pt)")
    p.add_argument("--scheme", default=None, choices=FLIGHT_SCHEMES,
                   help="fixed gains (default; dqn with --policy), dqn (needs --policy or a committed policy), or "
                        "a digital-twin scheme of Alg. 5: dt, predetermined, no_comm")
    p.add_argument("--sync-every", type=_POS, default=None,
                   help="digital-twin sync period f_re in slots (only with --scheme dt)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_run)


def _run_scheme(args: argparse.Namespace) -> str:
    """The scheme `aam run` flies; UsageError for flags that conflict with it (never silently ignored)."""
    from aam_mujoco.scenario import TWIN_SCHEMES

    if args.scheme == "fixed" and args.policy is not None:
        raise UsageError("--policy conflicts with --scheme fixed (the fixed scheme flies the scenario's gains); "
                         "leave --scheme out or give --scheme dqn")
    scheme = args.scheme or ("dqn" if args.policy is not None else "fixed")
    if args.sync_every is not None and scheme != "dt":
        raise UsageError(f"--sync-every is the digital twin's sync period: it needs --scheme dt, not {scheme}")
    if args.no_comm and scheme in TWIN_SCHEMES:
        raise UsageError(f"--no-comm conflicts with --scheme {scheme}: the digital-twin schemes serve the SIM "
                         "(--scheme no_comm is the twin without communication)")
    return scheme


def _check_run_slots(args: argparse.Namespace, scenario: Any, scheme: str) -> None:
    """UsageError when --slots does not fit the scenario, or (dt) the sync period."""
    n = scenario.time.slots if args.slots is None else args.slots
    if n > scenario.time.slots:
        raise UsageError(f"--slots {n}: the scenario {scenario.name!r} has {scenario.time.slots} slots "
                         f"(time.slots); give at most that")
    if scheme == "dt":
        f_re = scenario.twin.sync_every if args.sync_every is None else args.sync_every
        if f_re > n:
            where = "--sync-every" if args.sync_every is not None else f"the scenario's twin.sync_every ({f_re})"
            raise UsageError(f"--slots {n}: fewer slots than {where} for --scheme dt; fly more slots or give "
                             f"--sync-every <= {n}")


def _report_partial(args: argparse.Namespace, err: Any) -> None:
    """Writes a diverged run's partial result and names the partial video (kept by the runner)."""
    from aam_mujoco.cli.reports import write_run_json

    if args.json is not None and err.result is not None:
        write_run_json(args.json, err.result, series=not args.no_series)
        print(f"partial result written to {args.json}", file=sys.stderr)
    if args.video is not None and Path(args.video).exists():
        print(f"partial video (up to the divergence) written to {args.video}", file=sys.stderr)


def _cmd_run(args: argparse.Namespace) -> int:
    from aam_mujoco.batch.cases import policy_path
    from aam_mujoco.cli.render import with_video_size
    from aam_mujoco.cli.reports import write_run_json
    from aam_mujoco.flight.runner import DivergenceError, run
    from aam_mujoco.scenario import TWIN_SCHEMES

    scheme = _run_scheme(args)
    _check_outputs(json=args.json, video=args.video)
    scenario = _load_scenario(args.scenario)
    try:
        scenario = with_video_size(scenario, args.video_size)
    except ValueError as err:
        raise UsageError(str(err)) from None
    _check_run_slots(args, scenario, scheme)
    policy_file = args.policy
    if policy_file is None and scheme != "fixed":
        policy_file = policy_path(scenario.name)
        if policy_file is None and scheme == "dqn":
            raise UsageError("--scheme dqn needs --policy (no committed policy in assets/policies/)")
    try:
        if scheme in TWIN_SCHEMES:
            from aam_mujoco.twin import run_twin

            result = run_twin(scenario, scheme=scheme, seed=args.seed, sync_every=args.sync_every,
                              policy=policy_file, policy_no_comm=policy_path(scenario.name, no_comm=True),
                              slots=args.slots, video=args.video, progress=not args.quiet)
        else:
            policy = None
            if scheme == "dqn":
                from aam_mujoco.flight.retune import RetunePolicy

                policy = RetunePolicy(policy_file, scenario)
            result = run(scenario, seed=args.seed, slots=args.slots, video=args.video, comm=not args.no_comm,
                         progress=not args.quiet, policy=policy, scheme=scheme)
    except (ValueError, FileNotFoundError) as err:  # CheckpointError and bad settings are ValueErrors
        raise UsageError(str(err)) from None
    except DivergenceError as err:
        _report_partial(args, err)
        print(f"aam run: {err}", file=sys.stderr)
        return EXIT_DIVERGED
    print(result.summary())
    if args.json is not None:
        write_run_json(args.json, result, series=not args.no_series)
        print(f"metrics written to {args.json}")
    if args.video is not None:
        print(f"video written to {args.video}")
    if result.status == "collided":
        print(f"aam run: collided: {result.message}", file=sys.stderr)
        return EXIT_COLLIDED
    return EXIT_OK


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the DQN that retunes the field gains (Alg. 4) on a scenario",
                       description="aam train SCENARIO --out DIR: train the DQN (Alg. 4); Ctrl-C saves the "
                                   "checkpoint and --resume continues. A folder holding a trained run is refused "
                                   "unless --resume or --overwrite is given.")
    p.add_argument("scenario", help="scenario file, or the name of a shipped one")
    p.add_argument("--episodes", type=_POS, default=300,
                   help="episodes in total (a resume runs the remaining ones)")
    p.add_argument("--out", type=Path, required=True, help="output folder: train_log.csv, checkpoint.pt, PNG")
    p.add_argument("--seed", type=_NONNEG, default=0, help="training seed (agent, replay, episode seeds)")
    p.add_argument("--no-comm", action="store_true", help="drop the SIM-rate term of the reward (without Comm)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument("--overwrite", action="store_true", help="replace the trained run in OUT (its files are lost)")
    p.add_argument("--eps-decay-steps", type=_POS, default=None,
                   help="steps over which epsilon decays (on --resume: applied from the next episode, recorded)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)


def _scenario_digest(scenario: Any) -> str:
    """A digest of the validated scenario (every field but the file it came from)."""
    import dataclasses
    import hashlib

    text = repr([getattr(scenario, f.name) for f in dataclasses.fields(scenario) if f.name != "source"])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _check_train_out(args: argparse.Namespace) -> None:
    """UsageError for an --out that is not a writable folder, or that holds a trained run without --resume or
    --overwrite (which would be deleted)."""
    from aam_mujoco.learn import trained_run

    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite conflict: continue the run in --out, or replace it")
    _check_out_folder("--out", args.out)
    held = trained_run(args.out)
    if held and not (args.resume or args.overwrite):
        raise UsageError(f"--out {args.out} holds a trained run ({held}); give --resume to continue it or "
                         f"--overwrite to replace it")


def _cmd_train(args: argparse.Namespace) -> int:
    from aam_mujoco.cli.reports import train_summary_table
    from aam_mujoco.envs.corridor_env import CorridorFieldsEnv
    from aam_mujoco.learn import DQNConfig, TrainingInterrupted, train

    _check_train_out(args)
    scenario = _load_scenario(args.scenario)
    config = None
    if not args.resume:
        steps = args.eps_decay_steps or max(200, args.episodes * scenario.time.slots // 2)
        config = DQNConfig(eps_decay_steps=steps)
    changes = {"eps_decay_steps": args.eps_decay_steps} if args.resume and args.eps_decay_steps else None
    comm = not args.no_comm
    info = {"scenario": scenario.name, "scenario_digest": _scenario_digest(scenario), "comm": comm}

    def make_env():
        return CorridorFieldsEnv(scenario, comm=comm)

    try:
        summary = train(make_env, args.episodes, args.out, config=config, seed=args.seed, resume=args.resume,
                        progress=not args.quiet, torch_threads=1, run_info=info, resume_changes=changes)
    except TrainingInterrupted as err:
        print(f"aam train: {err}; rerun with --resume to continue", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ValueError as err:  # CheckpointError, another seed, scenario or reward than the checkpoint's
        raise UsageError(str(err)) from None
    for change in summary.config_changes:
        print(f"aam train: on resume, {change}; recorded in the checkpoint", file=sys.stderr)
    print(train_summary_table(summary))
    return EXIT_OK


def _add_sim(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="optimise the SIM for positions and compare joint, phase-only, power-only, MIMO "
                                   "under each objective (sum rate, proportional fairness)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--scenario", help="use this scenario's [sim] settings and its corridor centreline")
    src.add_argument("--positions", type=Path, help=".npy or .csv file of positions, shape (N, M, 3) or (N, 3M)")
    p.add_argument("--slots", type=_POS, default=None,
                   help="number of slots along the centreline (default: scenario)")
    p.add_argument("--restarts", type=_NONNEG, default=3, help="seeded random restarts of the joint optimisation")
    p.add_argument("--seed", type=_NONNEG, default=0, help="seed of the random restarts")
    p.add_argument("--json", type=Path, default=None, help="write the comparison as JSON here")
    p.set_defaults(func=_cmd_sim)


def _cmd_sim(args: argparse.Namespace) -> int:
    import numpy as np

    from aam_mujoco.comm import OBJECTIVES, SimChannel, SimConfig
    from aam_mujoco.comm.comparison import compare_sim_schemes, format_table
    from aam_mujoco.util.io import load_positions
    _check_outputs(json=args.json)
    if args.positions is not None and args.slots is not None:
        raise UsageError("--slots conflicts with --positions (the positions file gives the slots)")
    try:
        if args.scenario:
            scenario = _load_scenario(args.scenario)
            config = scenario.sim
            n = scenario.time.slots if args.slots is None else int(args.slots)
            positions = scenario.lane_positions(np.linspace(0.0, scenario.build_corridor().length, n))
        else:
            config = SimConfig()
            positions = load_positions(args.positions)
        channel = SimChannel(config)
        comparisons = {objective: compare_sim_schemes(channel, positions, objective=objective,
                                                      restarts=args.restarts, seed=args.seed)
                       for objective in OBJECTIVES}
    except (OSError, ValueError) as err:
        raise UsageError(str(err)) from None
    for objective, comparison in comparisons.items():
        station = " (the station's)" if objective == config.objective else ""
        print(f"objective: {objective}{station}\n{format_table(comparison)}\n")
    if args.json is not None:
        from aam_mujoco.util.io import write_json_atomic

        write_json_atomic(args.json, {k: c.to_dict() for k, c in comparisons.items()})
    return 0


_BATCH_EPILOG = """grid file (TOML): name, description, scenarios = [...] (names, or .toml files relative to the grid
file), schemes = [...], seeds = N | [s, ...] | {start = S, count = N}, record = ["metrics"] (dotted paths into
each case result, or ["all"]), [sweep] "dotted.param" = [v1, ...] (cartesian product), [fixed] "dotted.param" = v.
A case's seed is the listed seed; its id hashes its content, so results do not depend on workers or backend.
A rerun into the same DIR skips finished cases (failed ones too, unless --retry-failed); Ctrl-C keeps every
finished result, and so does SIGTERM (a scheduler's timeout): the workers are stopped with the batch.
A case whose flight diverges is kept with its metrics (status "diverged"); summarize counts the failed and the
diverged cases per setting beside the statistics, which are over the cases that flew to the end.
"""


def _add_batch(sub: argparse._SubParsersAction) -> None:
    from aam_mujoco.batch import BACKENDS, DEFAULT_SPACE_MODULE

    p = sub.add_parser(
        "batch", help="run a grid of cases headless (process pool or Ray), resumable; or summarize a batch folder",
        description="aam batch GRID.toml [options]: run the grid's cases into DIR/results.jsonl (resumable).\n"
                    "aam batch summarize DIR: statistics per scheme and setting into DIR/summary.csv.",
        epilog=_BATCH_EPILOG + exit_code_table())
    p.add_argument("grid", metavar="GRID.toml|summarize", help="grid file to run, or the word summarize")
    p.add_argument("dir", nargs="?", metavar="DIR", help="with summarize: the batch output folder")
    p.add_argument("--workers", type=_POS, default=None,
                   help="worker processes (local; 1 runs in-process) or Ray tasks in flight (default: all CPUs)")
    p.add_argument("--backend", choices=BACKENDS, default="local", help="local process pool or ray")
    p.add_argument("--address", default=None,
                   help="with --backend ray: join this cluster ('auto' or HOST:PORT); default: start a local Ray")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: runs/<grid name>)")
    p.add_argument("--retry-failed", action="store_true", help="rerun cases whose last result is an error")
    p.add_argument("--threads-per-worker", type=_POS, default=1,
                   help="BLAS/OpenMP threads in each pool worker")
    p.add_argument("--space", default=DEFAULT_SPACE_MODULE,
                   help="module declaring SCHEMES, PARAMETERS, scenario_names()")
    p.add_argument("--case-fn", default=None, help="case function 'module:function' or 'file.py:function' "
                                                    "(default: SPACE:run_case)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_batch)


def _cmd_batch_summarize(args: argparse.Namespace) -> int:
    from aam_mujoco.batch import format_summary, summarize, write_summary

    if args.dir is None:
        raise UsageError("give the batch folder: aam batch summarize DIR")
    try:
        rows = summarize(args.dir)
        path = write_summary(args.dir, rows)
    except (ValueError, OSError) as err:
        raise UsageError(f"summarize: {err}") from None
    print(format_summary(rows))
    print(f"summary written to {path}")
    return EXIT_OK


def _cmd_batch(args: argparse.Namespace) -> int:
    """`aam batch`: exit code 0 every case ok, 1 some case failed, 3 some case diverged (none failed), 2 bad input,
    130 interrupted (Ctrl-C or SIGTERM)."""
    from aam_mujoco.batch import RESULTS, CaseSpace, load_grid, run_batch

    if args.grid == "summarize":
        return _cmd_batch_summarize(args)
    if args.dir is not None:
        raise UsageError(f"unexpected argument {args.dir!r} (use --out DIR for the output folder)")
    if args.address is not None and args.backend != "ray":
        raise UsageError("--address is the Ray cluster to join: it needs --backend ray")
    _check_out_folder("--out", args.out)
    try:
        space = CaseSpace.from_module(args.space, args.case_fn)
        grid = load_grid(args.grid, space)
        out = args.out if args.out is not None else Path("runs") / grid.name
        _check_out_folder("--out", out)
        report = run_batch(grid, out, workers=args.workers, backend=args.backend, address=args.address,
                           retry_failed=args.retry_failed, threads_per_worker=args.threads_per_worker,
                           progress=None if args.quiet else sys.stderr)
    except (ValueError, OSError) as err:
        raise UsageError(str(err)) from None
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


def _add_figures(sub: argparse._SubParsersAction) -> None:
    from aam_mujoco.figures import FIGURES

    p = sub.add_parser(
        "figures", help="make the paper's Section V figures (PNG + CSV each, figures.json with the headline numbers)",
        description="aam figures: run (or read from a batch folder) what each figure of the paper's Section V "
                    "needs and write <out>/<name>.png, <out>/<name>.csv and <out>/figures.json. Figures: "
                    + ", ".join(FIGURES) + ".")
    p.add_argument("--quick", action="store_true",
                   help="2 seeds, 1 SIM restart, fewer L/spacing values, 0/2/4 syncs (a few minutes on 2 cores)")
    p.add_argument("--out", type=Path, default=Path("render") / "figures",
                   help="output folder")
    p.add_argument("--from-batch", type=Path, default=None, metavar="DIR",
                   help="read the multi-seed figures' results from the batch folder(s) in DIR, run nothing for them")
    p.add_argument("--seeds", type=_POS, default=None,
                   help="seeds of the multi-seed figures (default 10; --quick 2)")
    p.add_argument("--workers", type=_POS, default=2, help="batch worker processes (1 runs in-process)")
    p.add_argument("--only", default=None, metavar="NAME[,NAME]", help="make only these figures")
    p.add_argument("--logs", type=Path, default=None, metavar="DIR",
                   help="training logs for dqn_convergence (default assets/policies)")
    p.add_argument("--policy", type=Path, default=None, metavar="PATH",
                   help="DQN checkpoint for trajectories_dqn (default assets/policies/three_obstacles.pt)")
    p.add_argument("--format", default="png", choices=("png", "pdf", "svg"), help="image format (default png)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_figures)


def _cmd_figures(args: argparse.Namespace) -> int:
    """`aam figures`: exit code 0 every figure made, 1 some figure not made (see figures.json), 2 bad input or
    matplotlib missing, 130 interrupted."""
    from aam_mujoco.figures import FiguresError, FigureSettings, run_figures

    _check_out_folder("--out", args.out)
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
                             progress=None if args.quiet else sys.stderr, fmt=args.format)
    except (FiguresError, ValueError) as err:
        raise UsageError(str(err)) from None
    except KeyboardInterrupt as err:
        print(f"aam figures: interrupted{f': {err}' if str(err) else ''}; rerun the same command to resume",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    for name, (png, csv_path) in report.made.items():
        print(f"{name}: {png} {csv_path}")
    for name, message in report.errors.items():
        print(f"{name}: NOT MADE: {message}")
    print(f"{len(report.made)} figure(s) made, {len(report.errors)} not made, {report.wall_s:.1f} s; "
          f"headline numbers in {report.summary}")
    return 1 if report.errors else 0


def _add_twin(sub: argparse._SubParsersAction) -> None:
    from aam_mujoco.comm import OBJECTIVES

    p = sub.add_parser("twin", help="digital-twin tools: `aam twin compare` (dt / predetermined / no_comm)")
    twin_sub = p.add_subparsers(dest="twin_command", required=True)
    c = twin_sub.add_parser(
        "compare", help="compare dt, predetermined and no_comm over seeds, and the deviation against the syncs",
        description="aam twin compare: dt / predetermined / no_comm on each scenario over seeds 0..N-1 (sum rate, "
                    "mean deviation, link statistics, paired differences) and the mean deviation against the "
                    "number of syncs on three_obstacles.")
    c.add_argument("--scenarios", nargs="+", default=["three_obstacles", "five_obstacles"],
                   help="scenario files or shipped scenarios' names")
    c.add_argument("--seeds", type=_POS, default=10, help="number of seeds (0..n-1)")
    c.add_argument("--policy", default="auto", help="auto | rule | fixed | PATH to a DQN checkpoint")
    c.add_argument("--policy-no-comm", default="auto", help="auto | fixed | PATH (used by no_comm)")
    c.add_argument("--objective", default=None, choices=OBJECTIVES,
                   help="the station's SIM objective (default: each scenario's [sim] objective)")
    c.add_argument("--sync-every", type=_POS, default=10, help="sync period f_re of the dt scheme, in slots")
    c.add_argument("--slots", type=_POS, default=None, help="fly only the first N slots (default: every slot)")
    c.add_argument("--no-disturbances", action="store_true", help="keep the scenarios' own disturbances")
    c.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    c.set_defaults(func=_cmd_twin_compare)


def _cmd_twin_compare(args: argparse.Namespace) -> int:
    import json

    from aam_mujoco.twin import COMPARE_DISTURBANCES, compare_schemes, format_comparison
    from aam_mujoco.util.io import to_jsonable

    pol: object = None if args.policy == "fixed" else args.policy
    pol_nc: object = None if args.policy_no_comm == "fixed" else args.policy_no_comm
    for name in args.scenarios:
        _load_scenario(name)  # every scenario checked before the first flight
    try:
        res = compare_schemes(args.scenarios, tuple(range(args.seeds)),
                              disturbances=None if args.no_disturbances else COMPARE_DISTURBANCES, policy=pol,
                              policy_no_comm=pol_nc, objective=args.objective, sync_every=args.sync_every,
                              slots=args.slots, progress=not args.json)
    except (ValueError, FileNotFoundError) as err:
        raise UsageError(str(err)) from None
    if args.json:
        print(json.dumps(to_jsonable(res)))
    else:
        print(format_comparison(res))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the `aam` command."""
    parser = _Parser(prog="aam", description=__doc__.replace("\n", " "))
    parser.add_argument("--version", action="version", version=f"aam {__version__}",
                        help="print the aam-mujoco version and exit")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_run(sub)
    _add_train(sub)
    _add_sim(sub)
    _add_batch(sub)
    _add_figures(sub)
    _add_twin(sub)
    from aam_mujoco.cli.render import add_render_parser  # `aam render`: its own module (cli.py is at the size limit)
    add_render_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `aam` console script; returns one of EXIT_CODES (see `aam --help`)."""
    from aam_mujoco.util.io import OutputPathError

    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad option (one line printed, 2): a code, also in-process
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    name = " ".join(n for n in ("aam", args.command, getattr(args, "twin_command", None)) if n)
    try:
        return int(args.func(args) or 0)
    except (UsageError, OutputPathError) as err:
        print(f"{name}: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())

