"""`aam view RECORD [--out OUT.rrd] [--no-spawn]`: a flight record (`aam run --record`) as a 3D Rerun recording
(aam_mujoco.viz.rerun_log), opened in the Rerun viewer where a display is there, else written with a line saying how
to open it. Exits 0 written; 2 a user's mistake (a record that is truncated, of another schema version or missing
variables; a bad output path; no rerun-sdk), one line on stderr, nothing written. See docs/viewer.md."""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from aam_mujoco.cli.common import EXIT_OK, EXIT_USAGE

__all__ = ["add_parser", "cmd_view", "has_display", "open_record", "viewer_command"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Adds the `view` subcommand to the `aam` subparsers."""
    p = sub.add_parser("view", help="turn a flight record into a 3D Rerun recording (.rrd) and open the Rerun viewer",
                       description="aam view RECORD: the corridor, obstacles, eVTOLs with their attitude and trail, "
                                   "station links coloured by rate, the safety filter's corrections, plots and events "
                                   "on the simulation time-line, written to a .rrd and opened in the Rerun viewer "
                                   "where a display is there (needs the viewer extra: pip install "
                                   "'aam-mujoco[viewer]').")
    p.add_argument("record", type=Path, help="flight record (netCDF) written by `aam run --record`")
    p.add_argument("--out", type=Path, default=None,
                   help="write the recording here (default: the record's path with the suffix .rrd)")
    p.add_argument("--no-spawn", action="store_true", help="only write the recording; do not open the viewer")
    p.set_defaults(func=cmd_view)


def has_display(environ: Mapping[str, str] | None = None, platform: str | None = None) -> bool:
    """Whether a viewer window can open here: always on macOS and Windows, elsewhere with an X11 or Wayland display."""
    environ = os.environ if environ is None else environ
    if (platform or sys.platform) in ("darwin", "win32"):
        return True
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


def viewer_command(path: Path) -> list[str]:
    """The command that opens a recording in the Rerun viewer shipped with rerun-sdk."""
    return [sys.executable, "-m", "rerun", str(path)]


def open_record(path: Path) -> Any:
    """The flight record at `path` (xarray.Dataset); RecordError (a ValueError: one line, naming the file) if it
    cannot be read."""
    from aam_mujoco.util.record import open_record as reader

    return reader(path)


def _write(args: argparse.Namespace) -> tuple[Path, str]:
    """Checks rerun-sdk, the output and the record (ValueError naming what is wrong), then writes the recording."""
    from aam_mujoco.util.inputs import check_input_file
    from aam_mujoco.util.io import OutputPathError, check_distinct, check_output_file

    if os.path.exists(args.record):   # a FIFO blocks, /dev/zero never ends: regular files only (absent: below)
        check_input_file(args.record, "RECORD")
    if importlib.util.find_spec("rerun") is None:
        raise ValueError("rerun-sdk is not installed: pip install 'aam-mujoco[viewer]'")
    from aam_mujoco.viz.rerun_log import check_record, write_rerun

    out = args.out if args.out is not None else args.record.with_suffix(".rrd")
    try:
        check_distinct({"RECORD": args.record}, {"--out": out})
    except OutputPathError:
        raise ValueError(f"--out {out}: is the record itself (the same file, or a link to it); give another "
                         "file") from None
    check_output_file(out, what="--out")
    ds = open_record(args.record)
    try:
        check_record(ds)
        try:
            write_rerun(ds, out)
        except (OSError, RuntimeError) as err:  # a record whose data cannot be read past its header
            raise ValueError(f"{args.record}: not a readable flight record ({str(err).splitlines()[0]})") from None
        summary = f"{ds.sizes['time']} samples, {ds.sizes['evtol']} eVTOLs, {ds.sizes.get('obstacle', 0)} obstacles"
    except ValueError as err:
        raise ValueError(f"{args.record}: {err}") from None
    finally:
        ds.close()
    return out, summary


def cmd_view(args: argparse.Namespace) -> int:
    """`aam view`: 0 written (and the viewer opened where it can), 2 a user's mistake (one line on stderr)."""
    try:
        out, summary = _write(args)
    except ValueError as err:  # RecordError, OutputPathError, an unreadable record, no rerun-sdk
        print(f"aam view: {err}", file=sys.stderr)
        return EXIT_USAGE
    print(f"recording written to {out} ({summary}, {out.stat().st_size / 1e6:.1f} MB)")
    how = f"open it with: rerun {out}  (or {Path(sys.executable).name} -m rerun {out})"
    if args.no_spawn or not has_display():
        print(how if args.no_spawn else f"no display here; {how}")
        return EXIT_OK
    try:
        subprocess.Popen(viewer_command(out), start_new_session=True, stdin=subprocess.DEVNULL,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError as err:
        print(f"aam view: the viewer did not start ({err}); {how}", file=sys.stderr)
        return EXIT_OK
    print("opening the Rerun viewer")
    return EXIT_OK
