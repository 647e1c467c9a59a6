"""`aam render RECORD --video OUT.mp4 [--scenario S] [--video-size WxH]`: a flight record (`aam run --record`)
rendered without flying it again, with the recorded attitudes (aam_mujoco.viz.replay). Exits 0 written; 2 a user's
mistake (a run JSON, a bad or truncated record, a bad scenario, size or output path), one line on stderr, nothing
rendered. See docs/cli.md."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

from aam_mujoco.cli.common import check_distinct, check_input, check_video_backend, scenario_input
from aam_mujoco.cli.signals import interruptible

__all__ = ["add_parser", "cmd_render", "scenario_differences", "with_video_size"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Adds the `render` subcommand to the `aam` subparsers."""
    p = sub.add_parser("render", help="render a flight record (`aam run --record`) to an MP4 without flying it",
                       description="aam render RECORD --video OUT.mp4: set each recorded state and attitude into "
                                   "the scenario's MuJoCo model (mj_forward only, no stepping) and render the frames "
                                   "the live video draws, with each eVTOL's index and rate bar. A run JSON is "
                                   "refused: re-run with --record.")
    p.add_argument("result", type=Path, metavar="record", help="flight record written by `aam run --record`")
    p.add_argument("--video", type=Path, required=True, help="write the MP4 here (H.264)")
    p.add_argument("--scenario", default=None,
                   help="scenario file or shipped name it was flown with (default: the record's scenario_toml)")
    p.add_argument("--video-size", default=None, metavar="WxH",
                   help="frame size in pixels, e.g. 1280x720 (default: the scenario's [render] width x height)")
    p.set_defaults(func=cmd_render)


def with_video_size(scenario: Any, size: str | None) -> Any:
    """The scenario with its [render] frame size set from a `--video-size WxH` text (None: unchanged); ValueError
    naming the option."""
    from aam_mujoco.viz.render import parse_size

    if size is None:
        return scenario
    try:
        width, height = parse_size(size)
        return scenario.replace(render=dataclasses.replace(scenario.render, width=width, height=height))
    except ValueError as err:
        raise ValueError(f"--video-size: {err}") from None


def _io_failure_code() -> int:
    """The exit code of a command whose video (or another output) could not be written, the rest of its work kept:
    cli/common.py's EXIT_IO or EXIT_WRITE (5) where it has one, else EXIT_FAILED (1)."""
    from aam_mujoco.cli import common

    return int(getattr(common, "EXIT_IO", None) or getattr(common, "EXIT_WRITE", None) or common.EXIT_FAILED)


def scenario_differences(a: Any, b: Any) -> list[str]:
    """The top-level fields (names) in which two Scenarios differ, their `source` aside ([] when equal)."""
    from aam_mujoco.scenario.dump import dumps

    if dumps(a) == dumps(b):
        return []
    names = [f.name for f in dataclasses.fields(a) if f.name not in ("source", "sim")]
    return [n for n in names if repr(getattr(a, n)) != repr(getattr(b, n))] or ["sim"]


def _record_scenario(args: argparse.Namespace, rec: Any) -> Any:
    """The scenario stored in the record; a --scenario is accepted only when it equals it (ValueError, one line)."""
    from aam_mujoco.scenario import from_dict, load, tomllib
    from aam_mujoco.util.paths import scenario_path

    stored = None
    if rec.scenario_toml.strip():
        try:
            stored = from_dict(tomllib.loads(rec.scenario_toml), source=f"{args.result} (scenario_toml)")
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"{args.result}: its scenario_toml is not valid TOML ({err})") from None
    if args.scenario is None:
        if stored is None:
            raise ValueError(f"{args.result}: the record stores no scenario (empty scenario_toml); give --scenario")
        return stored
    try:
        given = load(scenario_path(args.scenario))
    except OSError as err:
        raise ValueError(str(err)) from None
    if stored is not None:
        differ = scenario_differences(given, stored)
        if differ:
            raise ValueError(f"--scenario {args.scenario} differs from the scenario stored in {args.result} "
                             f"({stored.name!r}) in {', '.join(differ)}; leave --scenario out to render the "
                             "flown one")
    return given


def _render(args: argparse.Namespace) -> str:
    """Checks the output, the size, the result and the scenario (ValueError naming what is wrong), then renders."""
    from aam_mujoco.util.io import check_output_file
    from aam_mujoco.viz.render import parse_size, render_options
    from aam_mujoco.viz.replay import read_recording, replay_video

    check_input("RECORD", args.result)
    check_output_file(args.video, what="--video")
    check_distinct({"RECORD": args.result, "--scenario": scenario_input(args.scenario)}, {"--video": args.video})
    try:
        size = None if args.video_size is None else parse_size(args.video_size)
    except ValueError as err:
        raise ValueError(f"--video-size: {err}") from None
    check_video_backend(args.video)
    rec = read_recording(args.result)
    scenario = _record_scenario(args, rec)
    opts = render_options(scenario)
    if size is not None:
        opts = dataclasses.replace(opts, width=size[0], height=size[1])
    frames = replay_video(scenario, rec, args.video, opts)
    return (f"video written to {args.video} ({frames} frames, {frames / opts.fps:.1f} s at {opts.fps} fps, "
            f"{opts.width}x{opts.height})")


@interruptible("aam render")
def cmd_render(args: argparse.Namespace) -> int:
    """`aam render`: 0 written, 2 a user's mistake, 5 (EXIT_IO; 1 before it exists) the video could not be written
    (one line on stderr each)."""
    from aam_mujoco.viz.render import VideoWriteError

    try:
        print(_render(args))
    except ValueError as err:  # ReplayError, ScenarioError, OutputPathError, a bad --video-size
        print(f"aam render: {err}", file=sys.stderr)
        return 2
    except VideoWriteError as err:
        print(f"aam render: {err}", file=sys.stderr)
        return _io_failure_code()
    return 0
