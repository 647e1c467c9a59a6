"""Locations of the shipped data: MJCF assets and scenario files, in a source checkout or an installed wheel."""

from __future__ import annotations

import os
import stat
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parents[1]


def _data_dir(name: str) -> Path:
    """The folder `name` inside the installed package, else at the top of the source checkout."""
    for candidate in (_PACKAGE / name, _PACKAGE.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"aam_mujoco data folder {name!r} not found beside {_PACKAGE} or in {_PACKAGE.parent}")


def assets_dir() -> Path:
    """Folder holding the MJCF models (assets/)."""
    return _data_dir("assets")


def scenarios_dir() -> Path:
    """Folder holding the shipped scenario files (scenarios/)."""
    return _data_dir("scenarios")


def asset(name: str) -> Path:
    """Path of a shipped asset file, e.g. ``asset("evtol.xml")``."""
    return assets_dir() / name


def _is_bare_name(text: str) -> bool:
    """A name without a folder part ("three_obstacles" or "three_obstacles.toml")."""
    return "/" not in text and os.sep not in text and (os.altsep is None or os.altsep not in text)


def _check_file(path: Path, given: str) -> Path:
    """`path` if it is a readable regular file, else FileNotFoundError naming what is wrong with it."""
    try:
        st = path.stat()
    except FileNotFoundError:
        folder = path.parent
        if not folder.is_dir():
            raise FileNotFoundError(f"scenario {given!r}: folder {str(folder)!r} does not exist") from None
        raise FileNotFoundError(f"scenario {given!r}: no such file") from None
    except OSError as err:  # ENAMETOOLONG, ENOTDIR, ELOOP, EACCES, ...
        raise FileNotFoundError(f"scenario {given[:80]!r}{'...' if len(given) > 80 else ''}: cannot be opened "
                                f"({err.strerror or err})") from None
    if stat.S_ISDIR(st.st_mode):
        raise FileNotFoundError(f"scenario {given!r}: is a folder, not a scenario file")
    if not stat.S_ISREG(st.st_mode):
        raise FileNotFoundError(f"scenario {given!r}: is not a regular file")
    return path


def scenario_path(name_or_path: str | Path) -> Path:
    """A scenario file given as a path, or as the bare name of a shipped scenario (``"three_obstacles"``).

    A path with a folder part must exist (``nowhere/three_obstacles.toml`` never falls back to the shipped file);
    a bare name is a file in the current folder if there is one, else a shipped scenario. FileNotFoundError
    otherwise (empty, a folder, too long a name, ...)."""
    given = str(name_or_path)
    if not given.strip():
        raise FileNotFoundError("scenario '': give a scenario file or the name of a shipped scenario")
    path = Path(name_or_path)
    if not _is_bare_name(given):
        return _check_file(path, given)
    if len(given.encode(errors="surrogateescape")) > 255:
        raise FileNotFoundError(f"scenario {given[:80]!r}...: name longer than 255 bytes")
    if path.suffix == ".toml" and path.is_file():
        return path
    shipped = scenarios_dir() / f"{path.stem if path.suffix == '.toml' else given}.toml"
    if shipped.is_file():
        return shipped
    if path.exists():
        return _check_file(path, given)
    known = sorted(p.stem for p in scenarios_dir().glob("*.toml"))
    raise FileNotFoundError(f"scenario {given!r} not found: no such file, and no shipped scenario of "
                            f"that name (shipped: {', '.join(known) or 'none'})")
