"""Batch grid files: the case space (schemes, parameters, scenarios, case function), grid parsing and case ids.

A grid file (TOML) names the scenarios, schemes, seeds and parameter sweeps of a batch; `load_grid` validates it
against a `CaseSpace` before anything runs and `Grid.cases()` expands it into the cartesian product of cases.
Each case is `{"id", "scenario", "scheme", "seed", "params"}`; its seed is the listed seed itself (paired
comparisons), and its id the first 16 hex digits of the SHA-256 of the canonical JSON of the other four fields, the
scenario taken by its content (`scenario_key`: its TOML table's canonical JSON), not its path, so a batch is
reproducible and resumable whatever runs it, and an edited scenario is never mixed with its old results. A
`scenarios` entry with a folder part or ending in `.toml` is a scenario file, resolved against the grid file's folder.

The grid file's keys, with an example: docs/batch.md. Layer 3, stdlib only at import (the default space imports
`aam_mujoco.batch.cases` lazily).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import itertools
import json
import os
import re
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

from aam_mujoco.util.inputs import GRID_MAX_BYTES, InputFileError, read_input_bytes

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["CASE_IDS", "DEFAULT_SPACE_MODULE", "GRID_KEYS", "CaseSpace", "Grid", "GridError", "canonical_json",
           "case_id", "describe_differences", "import_module", "load_grid", "parse_grid", "scenario_key"]

CASE_IDS = "scenario-content"
"""How case ids key the scenario (grid.json "case_ids"); a folder without it keyed them by the scenario's path."""

DEFAULT_SPACE_MODULE = "aam_mujoco.batch.cases"
GRID_KEYS = ("name", "description", "scenarios", "schemes", "seeds", "record", "sweep", "fixed")
"""The top-level keys a grid file may have."""


class GridError(ValueError):
    """A grid file that cannot run: names the file, the entry and what is allowed."""


@dataclass(frozen=True)
class CaseSpace:
    """What a batch may vary and the function that runs one case.

    `case_fn` is an import spec, "package.module:function" or "path/to/file.py:function", resolved in each worker
    (so it must name a module-level function); the function takes a case dict and returns a JSON-able dict."""

    schemes: tuple[str, ...]
    parameters: Mapping[str, type]
    scenarios: tuple[str, ...]
    case_fn: str = f"{DEFAULT_SPACE_MODULE}:run_case"
    scenario_check: str | None = None  # "module:function" validating a scenario file; None: names only

    def __post_init__(self) -> None:
        object.__setattr__(self, "schemes", tuple(self.schemes))
        object.__setattr__(self, "scenarios", tuple(self.scenarios))
        object.__setattr__(self, "parameters", dict(self.parameters))
        module, sep, attr = self.case_fn.rpartition(":")
        if not sep or not module or not attr:
            raise ValueError(f"case_fn must be 'module:function' or 'file.py:function', got {self.case_fn!r}")
        if _is_path(module):  # absolute, so that workers with another working directory find the same file
            object.__setattr__(self, "case_fn", f"{Path(module).resolve()}:{attr}")
        for key, typ in self.parameters.items():
            if not isinstance(typ, type):
                raise ValueError(f"parameter {key!r}: type must be a class (int, float, str, bool), got {typ!r}")

    @classmethod
    def from_module(cls, module: str = DEFAULT_SPACE_MODULE, case_fn: str | None = None) -> CaseSpace:
        """The space a module (dotted name or .py path) declares: SCHEMES, PARAMETERS, scenario_names() and, by
        default, its run_case as the case function."""
        try:
            mod = import_module(module)
        except ModuleNotFoundError as err:
            if err.name is not None and module.startswith(err.name):
                raise ValueError(f"case space module {module!r} not found ({err}); pass another one "
                                 f"(aam batch --space MODULE)") from err
            raise
        missing = [name for name in ("SCHEMES", "PARAMETERS", "scenario_names") if not hasattr(mod, name)]
        if missing:
            raise ValueError(f"case space module {module!r} lacks {', '.join(missing)} (it needs SCHEMES, "
                             f"PARAMETERS, scenario_names() and a case function)")
        check = f"{module}:check_scenario" if callable(getattr(mod, "check_scenario", None)) else None
        return cls(schemes=tuple(mod.SCHEMES), parameters=dict(mod.PARAMETERS),
                   scenarios=tuple(mod.scenario_names()), case_fn=case_fn or f"{module}:run_case",
                   scenario_check=check)


def _is_path(module: str) -> bool:
    return module.endswith(".py") or "/" in module or os.sep in module


def _is_scenario_file(entry: str) -> bool:
    """A grid's scenarios entry that names a file (a folder part, or the .toml suffix), not a scenario name."""
    return entry.endswith(".toml") or "/" in entry or os.sep in entry


def import_module(module: str) -> ModuleType:
    """Imports a dotted module name, or a Python file by path (cached in sys.modules under a name from its path)."""
    if not _is_path(module):
        return importlib.import_module(module)
    path = Path(module).resolve()
    name = "_aam_module_" + hashlib.sha1(str(path).encode()).hexdigest()[:12]
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None or not path.is_file():
        raise ValueError(f"no Python file at {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        sys.modules.pop(name, None)
        raise
    return mod


def canonical_json(obj: Any) -> str:
    """Compact JSON with sorted keys: the form that case ids and grid comparisons hash."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def case_id(case: Mapping[str, Any], scenario: str | None = None) -> str:
    """Stable id of a case: 16 hex digits of SHA-256 over its scenario (`scenario`: its content key, see
    scenario_key; default: the case's entry), scheme, seed and params (canonical JSON)."""
    core = {k: case[k] for k in ("scenario", "scheme", "seed", "params")}
    if scenario is not None:
        core["scenario"] = scenario
    return hashlib.sha256(canonical_json(core).encode()).hexdigest()[:16]


def scenario_key(entry: str, takes_files: bool) -> str:
    """What a case id hashes for a scenarios entry: "toml:" and 16 hex digits of the SHA-256 of its scenario file's
    TOML table as canonical JSON (the file's content, comments and layout aside) when the space takes scenario
    files and the entry is, or names, one; else the entry itself."""
    if not takes_files:
        return entry
    from aam_mujoco.util.inputs import GRID_MAX_BYTES, read_input_bytes
    from aam_mujoco.util.paths import scenario_path

    try:
        path = Path(entry) if _is_scenario_file(entry) else scenario_path(entry)
        table = tomllib.loads(read_input_bytes(path, "scenario file", GRID_MAX_BYTES).decode("utf-8"))
    except (OSError, ValueError):  # a name with no file: keyed by the name (the case function says what is wrong)
        return entry
    text = json.dumps(table, sort_keys=True, separators=(",", ":"), ensure_ascii=True, default=str)
    return "toml:" + hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Grid:
    """A validated grid: the axes of the cartesian product and what to record."""

    name: str
    scenarios: tuple[str, ...]
    schemes: tuple[str, ...]
    seeds: tuple[int, ...]
    sweep: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    fixed: Mapping[str, Any] = field(default_factory=dict)
    record: tuple[str, ...] = ("metrics",)
    description: str = ""
    source: str = ""
    case_fn: str = f"{DEFAULT_SPACE_MODULE}:run_case"
    scenario_keys: Mapping[str, str] = field(default_factory=dict)   # entry -> scenario_key (parse_grid fills it)

    @property
    def sweep_keys(self) -> tuple[str, ...]:
        """The swept parameter names, in file order."""
        return tuple(k for k, _ in self.sweep)

    def cases(self) -> list[dict[str, Any]]:
        """The cartesian product scenarios x schemes x sweep x seeds, each case with its id."""
        out = []
        values = [v for _, v in self.sweep]
        for scenario, scheme, combo, seed in itertools.product(self.scenarios, self.schemes,
                                                               itertools.product(*values), self.seeds):
            params = dict(self.fixed)
            params.update(zip(self.sweep_keys, combo, strict=True))
            case = {"scenario": scenario, "scheme": scheme, "seed": seed, "params": dict(sorted(params.items()))}
            out.append({"id": case_id(case, self.scenario_keys.get(scenario, scenario)), **case})
        return out

    def to_json(self) -> dict[str, Any]:
        """The expanded grid (axes and every case) as written to DIR/grid.json."""
        return {"name": self.name, "description": self.description, "source": self.source,
                "case_fn": self.case_fn, "scenarios": list(self.scenarios), "schemes": list(self.schemes),
                "seeds": list(self.seeds), "sweep": {k: list(v) for k, v in self.sweep},
                "fixed": dict(self.fixed), "record": list(self.record), "case_ids": CASE_IDS,
                "scenario_keys": {k: self.scenario_keys.get(k, k) for k in self.scenarios}, "cases": self.cases()}


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def _type_name(typ: type) -> str:
    return typ.__name__


def _coerce(value: Any, typ: type) -> Any:
    """`value` as a `typ` parameter value, or raise TypeError. bool is not an int; int is accepted as float; a
    list or tuple parameter takes a TOML array (in [sweep]: an array of arrays)."""
    if typ is bool:
        if isinstance(value, bool):
            return value
    elif typ is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif typ is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif typ in (list, tuple):  # e.g. a vector such as a wind velocity: kept as a JSON list
        if isinstance(value, list):
            return list(value)
    elif isinstance(value, typ) and not isinstance(value, (list, dict)):
        return value
    raise TypeError(f"expected {_type_name(typ)}, got {type(value).__name__} {value!r}")


class _Checker:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, entry: str, message: str) -> GridError:
        return GridError(f"{self.source}: {entry}: {message}")

    def scenario_file(self, entry: str, space: CaseSpace) -> str:
        """The absolute path of a scenarios entry naming a file (relative: to the grid file's folder), checked by
        the space's scenario_check; GridError naming the grid file, the field and the entry."""
        base = Path.cwd() if self.source.startswith("<") else Path(self.source).parent
        try:
            path = (base / entry).resolve()
            found = path.is_file()
        except (OSError, RuntimeError) as err:  # a name too long, a loop of links (RuntimeError before 3.13), ...
            why = getattr(err, "strerror", None) or ("a loop of symbolic links" if isinstance(err, RuntimeError)
                                                     else err)
            raise self.fail("scenarios", f"scenario file {entry[:80]!r}: cannot be opened ({why})") from None
        if not found:
            raise self.fail("scenarios", f"scenario file {entry!r} not found (looked for {path}; a relative path "
                                         f"is taken from the grid file's folder)")
        if space.scenario_check is not None:
            module, _, attr = space.scenario_check.rpartition(":")
            try:
                getattr(import_module(module), attr)(path)
            except (ValueError, OSError) as err:
                raise self.fail("scenarios", f"scenario file {entry!r}: {err}") from None
        return path.as_posix()

    def scenarios(self, table: Mapping[str, Any], space: CaseSpace) -> tuple[str, ...]:
        """The scenarios entry: shipped names as they are, scenario files (when the space takes files) as their
        absolute paths."""
        if space.scenario_check is None:
            return self.names(table, "scenarios", space.scenarios)
        return self.names(table, "scenarios", space.scenarios, resolve=lambda v: self.scenario_file(v, space),
                          hint=" or a scenario file (a path ending in .toml, relative to the grid file's folder)")

    def names(self, table: Mapping[str, Any], key: str, allowed: Sequence[str],
              resolve: Callable[[str], str] | None = None, hint: str = "") -> tuple[str, ...]:
        """A non-empty list of distinct allowed names; with `resolve`, an entry naming a file is resolved by it."""
        listed = f"{', '.join(allowed) or 'none'}{hint}"
        if key not in table:
            raise self.fail(key, f"missing; allowed values: {listed}")
        raw = table[key]
        if isinstance(raw, str):
            raw = [raw]
        if not isinstance(raw, list) or not raw or not all(isinstance(v, str) for v in raw):
            raise self.fail(key, f"must be a non-empty list of strings, got {raw!r}; allowed values: {listed}")
        out = []
        for value in raw:
            if value not in allowed and resolve is not None and _is_scenario_file(value):
                out.append(resolve(value))
            elif value not in allowed:
                raise self.fail(key, f"unknown {key[:-1]} {value!r}; allowed values: {listed}")
            else:
                out.append(value)
        dupes = sorted({v for v in out if out.count(v) > 1})
        if dupes:
            raise self.fail(key, f"listed more than once: {', '.join(dupes)}")
        return tuple(out)

    def seeds(self, raw: Any) -> tuple[int, ...]:
        def is_int(v: Any) -> bool:
            return isinstance(v, int) and not isinstance(v, bool)

        allowed = "a count (seeds = 10 gives 0..9), a list of integers, or a table {start = S, count = N}"
        if is_int(raw):
            if raw < 1:
                raise self.fail("seeds", f"count must be >= 1, got {raw}")
            return tuple(range(raw))
        if isinstance(raw, list):
            if not raw or not all(is_int(v) and v >= 0 for v in raw):
                raise self.fail("seeds", f"a list must be non-empty integers >= 0, got {raw!r}")
            if len(set(raw)) != len(raw):
                raise self.fail("seeds", f"listed more than once: {sorted({v for v in raw if raw.count(v) > 1})}")
            return tuple(raw)
        if isinstance(raw, Mapping):
            extra = sorted(set(raw) - {"start", "count"})
            if extra:
                raise self.fail("seeds", f"unknown key(s) {', '.join(extra)}; allowed: start, count")
            start, count = raw.get("start", 0), raw.get("count")
            if not is_int(start) or start < 0 or not is_int(count) or count < 1:
                raise self.fail("seeds", f"needs integer start >= 0 and count >= 1, got {dict(raw)!r}")
            return tuple(range(start, start + count))
        raise self.fail("seeds", f"wrong type {type(raw).__name__} {raw!r}; allowed: {allowed}")

    def param(self, section: str, key: str, value: Any, parameters: Mapping[str, type]) -> Any:
        allowed = ", ".join(f"{k} ({_type_name(t)})" for k, t in sorted(parameters.items())) or "none"
        if key not in parameters:
            raise self.fail(f"[{section}] {key!r}", f"unknown parameter; allowed parameters: {allowed}")
        try:
            return _coerce(value, parameters[key])
        except TypeError as err:
            raise self.fail(f"[{section}] {key!r}", str(err)) from None

    def record(self, raw: Any) -> tuple[str, ...]:
        allowed = "'all' (the whole result), or dotted paths into the result such as 'metrics' or 'metrics.sum_rate'"
        if isinstance(raw, str):
            raw = [raw]
        if (not isinstance(raw, list) or not raw
                or not all(isinstance(v, str) and v and all(v.split(".")) for v in raw)):
            raise self.fail("record", f"must be a non-empty list of strings, got {raw!r}; allowed: {allowed}")
        if "all" in raw and len(raw) > 1:
            raise self.fail("record", f"'all' keeps everything and cannot be combined with {raw!r}")
        return tuple(raw)


def parse_grid(table: Mapping[str, Any], space: CaseSpace, source: str = "<grid>") -> Grid:
    """Validates a grid table (as read from TOML) against `space`; raises GridError naming source and entry."""
    check = _Checker(source)
    if not isinstance(table, Mapping):
        raise check.fail("grid", f"must be a table, got {type(table).__name__}")
    unknown = [k for k in table if k not in GRID_KEYS]
    if unknown:
        raise check.fail(repr(unknown[0]), f"unknown top-level key; allowed keys: {', '.join(GRID_KEYS)}")
    name = table.get("name", Path(source).stem if source and not source.startswith("<") else "grid")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.-]*", name):
        raise check.fail("name", f"must be a non-empty string of letters, digits, '_', '.', '-' (it names the "
                                 f"default output folder runs/<name>), got {name!r}")
    description = table.get("description", "")
    if not isinstance(description, str):
        raise check.fail("description", f"must be a string, got {description!r}")
    scenarios = check.scenarios(table, space)
    schemes = check.names(table, "schemes", space.schemes)
    seeds = check.seeds(table.get("seeds", 1))
    record = check.record(table.get("record", ["metrics"]))

    sections: dict[str, dict[str, Any]] = {}
    for section in ("sweep", "fixed"):
        raw = table.get(section, {})
        if not isinstance(raw, Mapping):
            raise check.fail(f"[{section}]", f"must be a table of dotted parameter keys, got {raw!r}")
        sections[section] = _flatten(raw)

    sweep: list[tuple[str, tuple[Any, ...]]] = []
    for key, values in sections["sweep"].items():
        if not isinstance(values, list) or not values:
            raise check.fail(f"[sweep] {key!r}", f"must be a non-empty list of values, got {values!r} "
                                                 f"(put a single value under [fixed])")
        coerced = tuple(check.param("sweep", key, v, space.parameters) for v in values)
        if len(set(map(canonical_json, coerced))) != len(coerced):
            raise check.fail(f"[sweep] {key!r}", f"a value is listed more than once: {list(coerced)!r}")
        sweep.append((key, coerced))
    fixed = {key: check.param("fixed", key, v, space.parameters) for key, v in sections["fixed"].items()}
    both = sorted(set(fixed) & {k for k, _ in sweep})
    if both:
        raise check.fail("[fixed]", f"{', '.join(both)} also swept in [sweep]; a key goes in one section only")
    keys = {entry: scenario_key(entry, space.scenario_check is not None) for entry in scenarios}
    return Grid(name=name, scenarios=scenarios, schemes=schemes, seeds=seeds, sweep=tuple(sweep), fixed=fixed,
                record=record, description=description, source=source, case_fn=space.case_fn, scenario_keys=keys)


def load_grid(path: str | Path, space: CaseSpace) -> Grid:
    """Reads and validates a grid TOML file; raises GridError (a ValueError) naming the file and the entry."""
    path = Path(path)
    try:
        if not path.exists() and not path.is_symlink():
            raise GridError(f"{path}: grid file not found")
        table = tomllib.loads(read_input_bytes(path, "grid file", GRID_MAX_BYTES).decode("utf-8"))
    except InputFileError as err:
        raise GridError(str(err)) from None
    except UnicodeDecodeError as err:
        raise GridError(f"{path}: not valid TOML: not UTF-8 text ({err.reason} at byte {err.start})") from None
    except tomllib.TOMLDecodeError as err:
        raise GridError(f"{path}: not valid TOML: {err}") from None
    return parse_grid(table, space, source=str(path))


def describe_differences(old: Mapping[str, Any], new: Mapping[str, Any],
                         keys: Iterable[str] = ("name", "case_fn", "scenarios", "schemes", "seeds", "sweep",
                                                "fixed", "record")) -> list[str]:
    """Human-readable differences between two expanded grids (grid.json form); empty when they run the same."""
    diffs = []
    for key in keys:
        if canonical_json(old.get(key)) != canonical_json(new.get(key)):
            diffs.append(f"{key}: {old.get(key)!r} (in the folder) != {new.get(key)!r} (now)")
    if old.get("case_ids") != new.get("case_ids"):
        return diffs             # ids keyed another way: the cases cannot be compared (the caller says so)
    before, now = old.get("scenario_keys") or {}, new.get("scenario_keys") or {}
    edited = [entry for entry in now if entry in before and before[entry] != now[entry]]
    if edited:
        diffs.append(f"scenario {', '.join(map(repr, edited))} edited since the folder's cases ran (its content "
                     f"differs; its old and new results would be mixed)")
    old_ids = {c["id"] for c in old.get("cases", [])}
    new_ids = {c["id"] for c in new.get("cases", [])}
    if old_ids != new_ids:
        diffs.append(f"cases: {len(new_ids - old_ids)} new, {len(old_ids - new_ids)} no longer in the grid")
    return diffs
