"""Reading a user's input files (grids, positions): regular files only (a FIFO blocks forever, /dev/zero never
ends), and never more than a bound of bytes; errors are one line naming the file and what is wrong with it."""

from __future__ import annotations

import os
import stat
from pathlib import Path

__all__ = ["GRID_MAX_BYTES", "InputFileError", "POSITIONS_MAX_BYTES", "check_input_file", "read_input_bytes"]

GRID_MAX_BYTES = 4 * 2**20          # a grid file: a few kB in practice
POSITIONS_MAX_BYTES = 512 * 2**20   # a positions file: 2.2 million eVTOL-slots of float64


class InputFileError(ValueError):
    """An input path that is not a readable regular file of bounded size."""


def _kind(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def check_input_file(path: str | Path, what: str) -> os.stat_result:
    """The stat of `path` if it is a regular file (links followed), else InputFileError naming `what`."""
    name = str(path)
    shown = repr(name[:80] + ("..." if len(name) > 80 else ""))
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputFileError(f"{what} {shown}: no such file") from None
    except (OSError, RuntimeError) as err:  # ELOOP (a loop of links), ENAMETOOLONG, ENOTDIR, EACCES
        raise InputFileError(f"{what} {shown}: cannot be opened ({getattr(err, 'strerror', None) or err})") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputFileError(f"{what} {shown}: is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise InputFileError(f"{what} {shown}: is {_kind(st.st_mode)}; give a regular file")
    return st


def read_input_bytes(path: str | Path, what: str, limit: int) -> bytes:
    """The bytes of the regular file `path`, at most `limit` of them (InputFileError beyond, or if not regular)."""
    check_input_file(path, what)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))   # swapped for a FIFO since: no block
    except OSError as err:
        raise InputFileError(f"{what} {str(path)!r}: cannot be opened ({err.strerror or err})") from None
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
            raise InputFileError(f"{what} {str(path)!r}: is not a regular file; give a regular file")
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise InputFileError(f"{what} {str(path)!r}: larger than {limit // 2**20} MiB; refusing to read it")
    return data
