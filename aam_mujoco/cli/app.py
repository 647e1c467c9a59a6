"""The `aam` command's parser, assembled from one module per subcommand (cli/run.py, train.py, sim.py, batch.py,
figures.py, twin.py, render.py), and `main`, its console entry point. See docs/cli.md."""

from __future__ import annotations

import argparse
import sys

from aam_mujoco._version import __version__
from aam_mujoco.cli import batch, figures, render, run, sim, train, twin, view
from aam_mujoco.cli.common import EXIT_INTERRUPTED, EXIT_USAGE, EXIT_WRITE, Parser, UsageError, write_failure
from aam_mujoco.cli.signals import interrupt_cause, sigterm_as_interrupt

__all__ = ["DESCRIPTION", "build_parser", "main"]

DESCRIPTION = ("The `aam` command: run a scenario (fixed gains, a DQN policy or a digital-twin scheme), train the DQN, "
               "optimise a SIM, run batches of cases, make the paper's figures, compare the digital-twin schemes and "
               "render a saved run.")
"""What `aam --help` says first."""

SUBCOMMANDS = (run, train, sim, batch, figures, twin, render, view)
"""The subcommand modules, in the order `aam --help` lists them; each has add_parser(subparsers)."""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the `aam` command."""
    parser = Parser(prog="aam", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"aam {__version__}",
                        help="print the aam-mujoco version and exit")
    sub = parser.add_subparsers(dest="command", required=True)
    for module in SUBCOMMANDS:
        module.add_parser(sub)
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
        with sigterm_as_interrupt():    # every subcommand: SIGTERM as Ctrl-C (the long ones also clean up)
            return int(args.func(args) or 0)
    except (UsageError, OutputPathError) as err:
        print(f"{name}: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as err:
        print(f"{name}: interrupted ({interrupt_cause(err)})", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as err:  # ENOSPC, EIO, EDQUOT, EROFS, EPIPE after the work: the finished work is kept
        if isinstance(err, BrokenPipeError) and not err.filename:   # `aam ... | head`: the reader went away
            _quiet_stdout()
            print(f"{name}: stdout closed (broken pipe); what was still to be printed or written after it was "
                  f"not", file=sys.stderr)
            return EXIT_WRITE
        print(f"{name}: {write_failure(err)}", file=sys.stderr)
        return EXIT_WRITE


def _quiet_stdout() -> None:
    """Points a closed stdout at /dev/null, so that Python's flush at exit raises no second error."""
    import os

    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
