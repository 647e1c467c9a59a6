"""Locations of the shipped data: MJCF assets and scenario files, in a source checkout or an installed wheel."""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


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


def scenario_path(name_or_path: str | Path) -> Path:
    """A scenario file given as a path, or as the name of a shipped scenario (``"three_obstacles"``)."""
    path = Path(name_or_path)
    if path.suffix == ".toml" and path.exists():
        return path
    shipped = scenarios_dir() / f"{path.stem}.toml"
    if shipped.exists():
        return shipped
    if path.exists():
        return path
    known = sorted(p.stem for p in scenarios_dir().glob("*.toml"))
    raise FileNotFoundError(f"scenario {str(name_or_path)!r} not found: no such file, and no shipped scenario of "
                            f"that name (shipped: {', '.join(known) or 'none'})")
