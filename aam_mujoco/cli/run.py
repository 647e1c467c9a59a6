"""`aam run SCENARIO`: fly a scenario headless (fixed gains, a DQN policy or a digital-twin scheme), optionally
rendering an MP4, writing the run JSON (metrics, events: docs/run-json.md) and the flight record (every series:
docs/record.md); exits 3 when the flight diverged, 4 when it collided, 5 when the video could not be written (the
flight flew on, its JSON and record kept), 130 on Ctrl-C or SIGTERM. See docs/cli.md."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path
from typing import Any

from aam_mujoco.cli.common import (
    EXIT_COLLIDED,
    EXIT_DIVERGED,
    EXIT_OK,
    NONNEG,
    POS,
    UsageError,
    check_distinct,
    check_input,
    check_outputs,
    check_video_backend,
    load_scenario,
    scenario_input,
)
from aam_mujoco.cli.render import _io_failure_code
from aam_mujoco.cli.signals import interruptible

__all__ = ["add_parser"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Adds `aam run` to the `aam` subparsers."""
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
                   help="write the result (metrics, events) as JSON here; keys: docs/run-json.md")
    p.add_argument("--record", type=Path, default=None,
                   help="write the flight record (every series, netCDF-4) here, e.g. run.nc; docs/record.md")
    p.add_argument("--record-rate", default="guidance", choices=("guidance", "physics"),
                   help="sample the record after each guidance period or after every physics step")
    p.add_argument("--rerun", type=Path, default=None,
                   help="write a 3D Rerun recording of the flight here, e.g. run.rrd; open it with `rerun run.rrd` "
                        "(needs the viewer extra); docs/viewer.md")
    p.add_argument("--no-series", action="store_true",
                   help="no-op, kept for one release: the JSON no longer carries series (see --record)")
    p.add_argument("--seed", type=NONNEG, default=None, help="override the scenario seed")
    p.add_argument("--slots", type=POS, default=None, help="fly only the first N slots")
    p.add_argument("--no-comm", action="store_true", help="skip the SIM optimisation (no rates)")
    p.add_argument("--policy", type=Path, default=None,
                   help="fly the gains of a trained DQN checkpoint (e.g. assets/policies/three_obstacles.pt)")
    p.add_argument("--scheme", default=None, choices=FLIGHT_SCHEMES,
                   help="fixed gains (default; dqn with --policy), dqn (needs --policy or a committed policy), or "
                        "a digital-twin scheme of Alg. 5: dt, predetermined, no_comm")
    p.add_argument("--sync-every", type=POS, default=None,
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


def _check_record_rate(args: argparse.Namespace, scheme: str) -> None:
    """UsageError for --record-rate physics without --record or with a digital-twin scheme."""
    from aam_mujoco.scenario import TWIN_SCHEMES

    if args.record_rate != "guidance" and (scheme in TWIN_SCHEMES or args.record is None):
        raise UsageError(f"--record-rate {args.record_rate} needs --record and the fixed or dqn scheme (the "
                         f"digital-twin schemes record at the guidance rate)")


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


def _write_outputs(args: argparse.Namespace, result: Any, what: str, stream: Any) -> None:
    """Writes the record (first: the JSON names it) and the JSON of `--record` and `--json`."""
    from aam_mujoco.cli.reports import write_run_json

    if args.record is not None:
        result.write_record(args.record)
        print(f"{what}record written to {args.record}", file=stream)
    if args.rerun is not None:
        from aam_mujoco.util.record import record_dataset
        from aam_mujoco.viz.rerun_log import write_rerun

        print(f"{what}3D recording written to {write_rerun(record_dataset(result), args.rerun)}", file=stream)
    if args.json is not None:
        write_run_json(args.json, result, record=args.record)
        print(f"{what}metrics written to {args.json}", file=stream)


def _report_partial(args: argparse.Namespace, err: Any) -> None:
    """Writes a diverged run's partial result and names the partial video (kept by the runner)."""
    if err.result is not None:
        _write_outputs(args, err.result, "partial ", sys.stderr)
    if args.video is not None and Path(args.video).exists() and not getattr(args, "video_error", None):
        print(f"partial video (up to the divergence) written to {args.video}", file=sys.stderr)


def _fly(args: argparse.Namespace, scenario: Any, scheme: str, policy_file: Path | None) -> Any:
    """Flies the scheme; a video abandoned on the way (VideoAbandoned) is kept in args.video_error."""
    import warnings

    from aam_mujoco.batch.cases import policy_path
    from aam_mujoco.flight.runner import run
    from aam_mujoco.scenario import TWIN_SCHEMES
    from aam_mujoco.viz.render import VideoAbandoned

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", VideoAbandoned)
        try:
            if scheme in TWIN_SCHEMES:
                from aam_mujoco.twin import run_twin

                return run_twin(scenario, scheme=scheme, seed=args.seed, sync_every=args.sync_every,
                                policy=policy_file,
                                policy_no_comm=policy_path(scenario.name, no_comm=True, count=scenario.platoon.count),
                                slots=args.slots, video=args.video, progress=not args.quiet)
            policy = None
            if scheme == "dqn":
                from aam_mujoco.flight.retune import RetunePolicy

                policy = RetunePolicy(policy_file, scenario)
            return run(scenario, seed=args.seed, slots=args.slots, video=args.video, comm=not args.no_comm,
                       progress=not args.quiet, policy=policy, scheme=scheme, record_rate=args.record_rate)
        finally:
            for w in caught:
                if issubclass(w.category, VideoAbandoned):
                    args.video_error = str(w.message)
                    print(f"aam run: video abandoned, the flight went on: {w.message}", file=sys.stderr)
                else:
                    warnings.showwarning(w.message, w.category, w.filename, w.lineno)


@interruptible("aam run")
def _cmd_run(args: argparse.Namespace) -> int:
    from aam_mujoco.batch.cases import policy_path
    from aam_mujoco.cli.render import with_video_size
    from aam_mujoco.flight.runner import DivergenceError

    scheme = _run_scheme(args)
    _check_record_rate(args, scheme)
    check_outputs(json=args.json, video=args.video, record=args.record, rerun=args.rerun)
    check_distinct({"SCENARIO": scenario_input(args.scenario), "--policy": args.policy},
                   {"--json": args.json, "--video": args.video, "--record": args.record, "--rerun": args.rerun})
    if args.rerun is not None and importlib.util.find_spec("rerun") is None:
        raise UsageError("--rerun: rerun-sdk is not installed: pip install 'aam-mujoco[viewer]'")
    check_video_backend(args.video)
    check_input("--policy", args.policy)
    if args.no_series:
        print("aam run: --no-series is a no-op (the JSON carries no series now; --record writes them); it goes "
              "in the next release", file=sys.stderr)
    scenario = load_scenario(args.scenario)
    try:
        scenario = with_video_size(scenario, args.video_size)
    except ValueError as err:
        raise UsageError(str(err)) from None
    _check_run_slots(args, scenario, scheme)
    policy_file = args.policy
    if policy_file is None and scheme != "fixed":
        policy_file = policy_path(scenario.name, count=scenario.platoon.count)
        if policy_file is None and scheme == "dqn":
            raise UsageError("--scheme dqn needs --policy (no committed policy in assets/policies/ for a platoon "
                             f"of {scenario.platoon.count})")
    args.video_error = None
    try:
        result = _fly(args, scenario, scheme, policy_file)
    except (ValueError, FileNotFoundError) as err:  # CheckpointError and bad settings are ValueErrors
        raise UsageError(str(err)) from None
    except DivergenceError as err:
        _report_partial(args, err)
        print(f"aam run: {err}", file=sys.stderr)
        return _io_failure_code() if args.video_error else EXIT_DIVERGED
    print(result.summary())
    _write_outputs(args, result, "", sys.stdout)
    if args.video is not None and not args.video_error:
        print(f"video written to {args.video}")
    if result.status == "collided":
        print(f"aam run: collided: {result.message}", file=sys.stderr)
    if args.video_error:  # an output lost outranks the flight's own outcome (which the JSON and record keep)
        return _io_failure_code()
    return EXIT_COLLIDED if result.status == "collided" else EXIT_OK
