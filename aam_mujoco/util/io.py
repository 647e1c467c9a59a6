"""Atomic file output (temporary names that fit NAME_MAX), the checks made on output paths before any work (an
output over an input, two outputs on one file, a name too long), JSON conversion of numpy data and the folder lock
of `aam batch` / `aam train` (layer 0: stdlib and numpy only). See docs/cli.md, "Mistakes and interruptions"."""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import stat
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np


def to_jsonable(value: Any) -> Any:
    """Converts numpy arrays and scalars, dataclass-like mappings and tuples into plain JSON types (NaN -> None)."""
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, Path):
        return str(value)
    return value


class OutputPathError(ValueError):
    """An output path that cannot be written: a folder, a FIFO or socket, a dangling link, an unwritable place."""


def output_target(path: str | Path) -> Path:
    """Where writing `path` puts the bytes: a symlink's final target, else the path itself (not resolved further).

    Refuses (OutputPathError) a dangling link, a folder and any special file but a character device (e.g.
    /dev/null, written through)."""
    path = Path(path)
    target = path
    if path.is_symlink():
        try:
            target = path.resolve(strict=True)
        except (OSError, RuntimeError) as err:
            raise OutputPathError(f"{path}: is a dangling or looping symbolic link ({err}); refusing to write "
                                  "through it") from None
    try:
        st = os.stat(target)
    except FileNotFoundError:
        return target
    except OSError as err:
        raise OutputPathError(f"{path}: cannot be written ({err.strerror or err})") from None
    if stat.S_ISDIR(st.st_mode):
        raise OutputPathError(f"{path}: is a folder; give a file name")
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISCHR(st.st_mode)):
        kind = "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode) else \
            "a block device" if stat.S_ISBLK(st.st_mode) else "a special file"
        raise OutputPathError(f"{path}: is {kind}; refusing to write to it (give a regular file)")
    return target


def is_char_device(path: str | Path) -> bool:
    """Whether `path` (a link followed) is a character device such as /dev/null."""
    try:
        return stat.S_ISCHR(os.stat(path).st_mode)
    except OSError:
        return False


def name_max(folder: str | Path) -> int:
    """The longest file name (bytes) the file system of `folder` (or of its nearest existing ancestor) allows."""
    probe = Path(folder) if str(folder) else Path(".")
    while not probe.is_dir() and probe.parent != probe:
        probe = probe.parent
    try:
        return int(os.pathconf(probe, "PC_NAME_MAX"))
    except (OSError, ValueError):  # no pathconf here, or the folder is unreadable: the POSIX usual
        return 255


def check_output_file(path: str | Path, what: str = "output") -> Path:
    """Checks before any work that `path` can be written as a file (see `output_target`), that its name fits the
    file system's NAME_MAX, that its folder exists or can be made and is writable; returns the target. Creates
    nothing."""
    limit = name_max(Path(path).parent)
    for part in Path(path).parts:
        size = len(os.fsencode(part))
        if size > limit:
            raise OutputPathError(f"{what} {str(path)[:60]}...: a name of {size} bytes, longer than this file "
                                  f"system allows ({limit} bytes); give a shorter name")
    try:
        target = output_target(path)
    except OutputPathError as err:
        raise OutputPathError(f"{what} {err}") from None
    if is_char_device(target):
        if not os.access(target, os.W_OK):
            raise OutputPathError(f"{what} {path}: is a device that cannot be written")
        return target
    check_output_folder(target.parent, what=f"{what} {path}: folder")
    return target


def file_identity(path: str | Path) -> tuple[str, tuple[int, int] | None]:
    """What two paths naming one file share: the resolved path (links followed) and (st_dev, st_ino) where the file
    exists (a hard link has its own path but the same pair)."""
    try:
        resolved = str(Path(path).resolve())
    except (OSError, RuntimeError):  # a loop of links: compared by its own name
        resolved = os.path.abspath(path)
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return resolved, None
    return resolved, (st.st_dev, st.st_ino)


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether the paths `a` and `b` name one file: the same resolved path, or the same (st_dev, st_ino)."""
    (pa, ia), (pb, ib) = file_identity(a), file_identity(b)
    return pa == pb or (ia is not None and ia == ib)


def check_distinct(inputs: Mapping[str, str | Path | None], outputs: Mapping[str, str | Path | None]) -> None:
    """OutputPathError (one line naming both options) when an output names an input, or two outputs one file,
    through symlinks or hard links too; character devices (/dev/null) may be shared. Options map to paths or None."""
    seen: list[tuple[str, str | Path]] = [(k, v) for k, v in inputs.items() if v is not None]
    n_inputs = len(seen)
    for option, path in outputs.items():
        if path is None:
            continue
        for i, (other, earlier) in enumerate(seen):
            if same_file(path, earlier) and not (i >= n_inputs and is_char_device(path)):
                how = "the input" if i < n_inputs else "the output"
                raise OutputPathError(f"{option} {path}: is {how} {other} {earlier} (the same file); writing it "
                                      f"would {'destroy the input' if i < n_inputs else 'lose one of them'}; give "
                                      f"another file")
        seen.append((option, path))


def check_output_folder(folder: str | Path, what: str = "output folder") -> Path:
    """Checks that `folder` is a writable folder, or that its nearest existing ancestor is one (the folder is made
    when the output is written); probes an existing folder with a temporary file. Creates nothing that stays."""
    folder = Path(folder) if str(folder) else Path(".")
    probe = folder
    while True:
        try:
            st = os.stat(probe)
            break
        except FileNotFoundError:
            if probe.parent == probe:
                raise OutputPathError(f"{what} {folder}: no existing folder above it") from None
            probe = probe.parent
        except OSError as err:
            raise OutputPathError(f"{what} {folder}: cannot be used ({err.strerror or err})") from None
    if not stat.S_ISDIR(st.st_mode):
        raise OutputPathError(f"{what} {folder}: {probe} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OutputPathError(f"{what} {folder}: {probe} is not writable")
    if probe == folder:
        try:
            fd, tmp = tempfile.mkstemp(prefix=".aam-probe.", dir=folder)
            os.close(fd)
            os.unlink(tmp)
        except OSError as err:
            raise OutputPathError(f"{what} {folder}: cannot write there ({err.strerror or err})") from None
    return folder


def _write_device(target: Path, data: bytes) -> None:
    with open(target, "wb", buffering=0) as fh:  # a character device: written through, never replaced
        fh.write(data)


def place_file(tmp: str | Path, path: str | Path) -> Path:
    """Moves a finished temporary file to the output `path`: atomically over a regular file (at a symlink's
    target), copied through a character device; the mode is the one a plain open() would give. Returns the path
    written."""
    target = output_target(path)
    tmp = Path(tmp)
    try:
        if is_char_device(target):
            _write_device(target, tmp.read_bytes())
            tmp.unlink()
            return target
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the file the mode a plain open() would
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target


_RANDOM_CHARS = 8  # what tempfile.mkstemp puts between the prefix and the suffix


def temp_prefix(name: str, suffix: str = "", limit: int = 255) -> str:
    """The prefix of the temporary names of the output file `name`: ".NAME.", or, where ".NAME.XXXXXXXX<suffix>"
    would exceed `limit` bytes, ".<NAME cut>~<8 hex of NAME's hash>." that fits (a long name stays recognisable)."""
    prefix = f".{name}."
    room = limit - _RANDOM_CHARS - len(os.fsencode(suffix))
    if len(os.fsencode(prefix)) <= room:
        return prefix
    digest = hashlib.sha256(os.fsencode(name)).hexdigest()[:8]
    head = os.fsencode(name)[:max(room - len(digest) - 3, 0)].decode(errors="ignore")  # no half UTF-8 character
    return f".{head}~{digest}."


def temp_file_for(path: str | Path, suffix: str = "") -> Path:
    """A new empty temporary file from which `place_file` can move into `path` (same folder as the target, which
    is made if missing; the system temporary folder for a character device); its name fits NAME_MAX and names this
    process (`util.stale.pid_suffix`), and the stale temporaries a killed writer left for `path` are removed first."""
    from aam_mujoco.util.stale import clean_stale, pid_suffix

    target = output_target(path)
    folder = None if is_char_device(target) else target.parent
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
        clean_stale(target, suffix)
    suffix = pid_suffix(suffix)
    limit = name_max(folder if folder is not None else tempfile.gettempdir())
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(target.name, suffix, limit), suffix=suffix, dir=folder)
    os.close(fd)
    return Path(tmp)


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Writes `data` to `path` through a temporary file in the same folder and an atomic rename. A symlink is
    written at its target (the link stays), a character device is written through; a dangling link, a folder and
    other special files are refused (OutputPathError)."""
    path = Path(path)
    target = output_target(path)
    try:
        if is_char_device(target):
            _write_device(target, data)
            return path
        tmp = temp_file_for(target)
        try:
            with open(tmp, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        place_file(tmp, target)
    except OSError as err:  # ENOSPC, EIO, EDQUOT, EROFS: named by the output, not by its temporary name
        raise OSError(err.errno, err.strerror or str(err), str(path)) from None
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Writes text (UTF-8) atomically."""
    return write_bytes_atomic(path, text.encode())


def write_json_atomic(path: str | Path, obj: Any, indent: int | None = 1) -> Path:
    """Writes `obj` as JSON atomically, converting numpy values."""
    return write_text_atomic(path, json.dumps(to_jsonable(obj), indent=indent) + "\n")

class FolderBusyError(ValueError):
    """Another process holds the folder's lock (another batch or training run into the same folder)."""


@contextlib.contextmanager
def folder_lock(folder: Path, lock_name: str, holder: str) -> Iterator[None]:
    """Holds an exclusive lock on folder/lock_name (flock, released when the process dies); FolderBusyError, saying
    that `holder` is running into the folder, when another process holds it. No lock where flock is missing."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    fd = os.open(Path(folder) / lock_name, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderBusyError(f"{folder}: {holder} is running into this folder (lock {Path(folder) / lock_name}"
                                  f"); wait for it to end or choose another folder") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        os.close(fd)
