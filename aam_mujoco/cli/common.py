"""What every `aam` subcommand shares: the exit codes, the argument parser whose errors are one line, the integer
option types, and the checks made before any work (scenario, input and output files and folders, an output over an
input). See docs/cli.md."""

from __future__ import annotations

import argparse
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from aam_mujoco.util import paths

__all__ = ["EXIT_CODES", "EXIT_COLLIDED", "EXIT_DIVERGED", "EXIT_FAILED", "EXIT_INTERRUPTED", "EXIT_OK",
           "EXIT_USAGE", "EXIT_WRITE", "NONNEG", "POS", "Parser", "UsageError", "check_distinct", "check_input",
           "check_out_folder", "check_outputs", "check_video_backend", "exit_code_table", "folder_outputs",
           "int_at_least", "load_scenario", "scenario_input", "write_failure"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_DIVERGED, EXIT_COLLIDED, EXIT_WRITE, EXIT_INTERRUPTED = 0, 1, 2, 3, 4, 5, 130
EXIT_CODES: tuple[tuple[int, str], ...] = (
    (EXIT_OK, "ok"),
    (EXIT_FAILED, "some cases of a batch, or some figures, failed (the rest is kept)"),
    (EXIT_USAGE, "a user's mistake (arguments, scenario, grid, output path): one line on stderr, nothing run"),
    (EXIT_DIVERGED, "a flight diverged (its partial JSON and video are kept); batch: some case diverged"),
    (EXIT_COLLIDED, "a flight collided: an eVTOL touched something (it flew on; contacts listed, JSON and video kept)"),
    (EXIT_WRITE, "an output could not be written: disk full or I/O error; finished work kept"),
    (EXIT_INTERRUPTED, "interrupted (Ctrl-C, SIGTERM): finished work kept; rerun (train: --resume) to go on"),
)
"""The exit codes of every `aam` subcommand; printed by `aam --help` and copied into docs/cli.md (a test compares)."""


def exit_code_table() -> str:
    """EXIT_CODES as the plain-text table shown in `aam --help` and in docs/cli.md."""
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


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (naming the option) and exit code 2; its epilog is the exit
    code table. Subparsers made from it are Parsers too."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        kwargs.setdefault("epilog", exit_code_table())
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> Any:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: {message} (see {self.prog} --help)\n")


def int_at_least(low: int) -> Any:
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


NONNEG, POS = int_at_least(0), int_at_least(1)
"""Option types: an integer >= 0, an integer >= 1."""


def load_scenario(name: str) -> Any:
    """The validated scenario (a file, or a shipped scenario's name), or UsageError with the file, the field and
    what is allowed."""
    from aam_mujoco.scenario import ScenarioError, load

    try:
        return load(paths.scenario_path(name))
    except (ScenarioError, OSError) as err:
        raise UsageError(str(err)) from None


def check_outputs(**outputs: Path | None) -> None:
    """Checks every output file path given (option name -> path) before any work: UsageError if one cannot be
    written (a folder, a FIFO, a dangling link, an unwritable place, a name too long) or two name one file."""
    from aam_mujoco.util.io import OutputPathError, check_output_file

    named = {f"--{option.replace('_', '-')}": path for option, path in outputs.items()}
    for option, path in named.items():
        if path is not None:
            try:
                check_output_file(path, what=option)
            except OutputPathError as err:
                raise UsageError(str(err)) from None
    check_distinct({}, named)


def check_distinct(inputs: Mapping[str, Path | str | None], outputs: Mapping[str, Path | str | None]) -> None:
    """Before any work: UsageError (one line naming both options) when an output names an input or two outputs
    name one file, through symlinks and hard links too. Keys are option names ("--json", "SCENARIO")."""
    from aam_mujoco.util.io import OutputPathError
    from aam_mujoco.util.io import check_distinct as distinct

    try:
        distinct(inputs, outputs)
    except OutputPathError as err:
        raise UsageError(str(err)) from None


def scenario_input(name: str | None) -> Path | None:
    """The file a SCENARIO argument (a path or a shipped name) reads, for `check_distinct`; None if there is none
    (load_scenario then says what is wrong)."""
    if name is None:
        return None
    try:
        return paths.scenario_path(name)
    except (OSError, ValueError):
        return None


def folder_outputs(option: str, folder: Path | None, names: Iterable[str]) -> dict[str, Path]:
    """The files a command writes into an output folder, keyed "--out DIR/NAME", for `check_distinct`."""
    if folder is None:
        return {}
    return {f"{option} {folder / name}": folder / name for name in names}


def write_failure(err: OSError) -> str:
    """The one line of an output that could not be written (exit EXIT_WRITE): the file and the reason."""
    reason = err.strerror or str(err) or type(err).__name__
    where = f"{err.filename}: " if err.filename else ""
    return (f"{where}could not be written ({reason}); finished work kept, a file it replaces is intact; free space "
            f"or fix the disk and run again")


def check_out_folder(option: str, folder: Path | None) -> None:
    """Checks an output folder option before any work (UsageError if it is a file or cannot be written)."""
    from aam_mujoco.util.io import OutputPathError, check_output_folder

    if folder is not None:
        try:
            check_output_folder(folder, what=option)
        except OutputPathError as err:
            raise UsageError(str(err)) from None


def check_input(option: str, path: Path | None) -> None:
    """Checks an input file option before any work (a --policy): UsageError unless it is a regular file (a FIFO,
    a device, a folder, a loop of links or a missing file, each said as such)."""
    from aam_mujoco.util.inputs import InputFileError, check_input_file

    if path is not None:
        try:
            check_input_file(path, option)
        except InputFileError as err:
            raise UsageError(str(err)) from None


def check_video_backend(video: Path | None) -> None:
    """With a --video, probes MuJoCo's GL backend (MUJOCO_GL) in a subprocess before any work: UsageError, one line
    naming the backends that work here, when it cannot render."""
    from aam_mujoco.viz.gl import GLBackendError, check_backend

    if video is not None:
        try:
            check_backend()
        except GLBackendError as err:
            raise UsageError(f"--video {video}: {err}") from None
