"""Property: a scenario file with one field corrupted (wrong type, out of range, NaN, inf, beyond its documented
bound, a required key missing, an unknown key) always gives exit code 2 and one line naming the file and the field,
never a traceback and never a flight; and an output path related to an input or another output (the same file,
links, folders, devices, FIFOs, long names) never loses an input nor leaves a temporary. Run in-process through
cli.main."""

from __future__ import annotations

import copy
import math
import os
import sys
from pathlib import Path

import pytest

from aam_mujoco.cli.app import main
from aam_mujoco.util.checks import FIELD_UPPER_BOUNDS
from aam_mujoco.util.paths import scenario_path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

BASE = tomllib.loads(scenario_path("three_obstacles").read_text())
BIG = 2**62

# (table, key) -> (kind, documented lower bound or None, upper bound, lower bound exclusive). Tables: "" is the top
# level, "obstacles" the first obstacle.
NUM: dict[tuple[str, str], tuple[str, float | None, float, bool]] = {
    ("time", "slots"): ("int", 1, 10_000, False), ("time", "slot_s"): ("float", 0.0, 60.0, True),
    ("time", "physics_dt"): ("float", 1e-4, 0.05, False), ("time", "guidance_hz"): ("float", 0.0, 1000.0, True),
    ("corridor", "radius"): ("float", None, 50_000.0, False),
    ("corridor", "corner_radius"): ("float", None, 50_000.0, False),
    ("platoon", "count"): ("int", 1, 64, False), ("platoon", "spacing"): ("float", 0.0, 50_000.0, False),
    ("platoon", "entry_speed"): ("float", 0.0, 340.0, False),
    ("platoon", "safety_separation"): ("float", 0.0, 50_000.0, False),
    ("platoon", "arrival_radius"): ("float", 0.0, 50_000.0, True),
    ("obstacles", "radius"): ("float", 0.0, 50_000.0, True), ("obstacles", "appear_time"): ("float", 0.0, 1e6, False),
    ("disturbances", "gust_std"): ("float", 0.0, 50.0, False),
    ("disturbances", "gust_tau_s"): ("float", 0.0, 3600.0, True),
    ("disturbances", "sensor_noise_m"): ("float", 0.0, 1000.0, False),
    ("render", "width"): ("int", 16, 7680, False), ("render", "height"): ("int", 16, 4320, False),
    ("render", "fps"): ("int", 1, 240, False), ("render", "speed"): ("float", 0.0, 1000.0, True),
    ("twin", "sync_every"): ("int", 1, 10_000, False), ("twin", "min_rate_bps_hz"): ("float", 0.0, 100.0, False),
    ("twin", "max_iterations"): ("int", 1, 1000, False), ("twin", "trajectory_tol_m"): ("float", 0.0, 5e4, True),
    ("twin", "eps_thr"): ("float", 0.0, 1.0, True), ("twin", "sense_range_m"): ("float", 0.0, 5e4, False),
    ("twin", "restarts"): ("int", 0, 1000, False),
    ("sim", "layers"): ("int", 1, 100, False), ("sim", "atoms_per_layer"): ("int", 1, 10_000, False),
    ("sim", "wavelength_m"): ("float", 0.0, 10.0, True), ("sim", "thickness_m"): ("float", 0.0, 10.0, True),
    ("sim", "antennas"): ("int", 1, 1000, False), ("sim", "p_total_dbm"): ("float", -100.0, 60.0, False),
    ("sim", "rho0_db"): ("float", -200.0, 0.0, False), ("sim", "noise_dbm"): ("float", -250.0, 30.0, False),
    ("sim", "path_loss_exp"): ("float", 0.0, 10.0, False), ("sim", "rician_db"): ("float", -100.0, 100.0, False),
    ("sim", "pf_window_slots"): ("int", 1, 10_000, False),
    ("", "seed"): ("int", 0, BIG, False),
    **{("fields", k): ("float", None, v, False) for k, v in FIELD_UPPER_BOUNDS.items()
       if k not in ("corridor_inner", "corridor_cap", "floor_z")},
}
CHOICES = {("platoon", "formation"), ("fields", "target"), ("sim", "channel"), ("sim", "objective"),
           ("sim", "phase_method"), ("sim", "scheduler"), ("twin", "scheme")}
TABLES = ("time", "corridor", "platoon", "fields", "obstacles", "disturbances", "render", "twin", "sim")


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(table: dict) -> str:
    """A minimal TOML writer for scenario tables (scalars, arrays, tables, arrays of tables)."""
    head = [f"{k} = {_toml_value(v)}" for k, v in table.items() if not isinstance(v, (dict, list))
            or (isinstance(v, list) and not (v and isinstance(v[0], dict)))]
    body = []
    for k, v in table.items():
        if isinstance(v, dict) and k not in ("",):
            body.append(f"\n[{k}]\n" + "\n".join(f'"{kk}" = {_toml_value(vv)}' for kk, vv in v.items()))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            body += [f"\n[[{k}]]\n" + "\n".join(f'"{kk}" = {_toml_value(vv)}' for kk, vv in e.items()) for e in v]
    return "\n".join(head) + "\n" + "\n".join(body) + "\n"


def _section(table: dict, name: str) -> dict:
    if name == "":
        return table
    if name == "obstacles":
        return table["obstacles"][0]
    return table.setdefault(name, {})


@st.composite
def corruption(draw) -> tuple[dict, str]:
    """(a corrupted scenario table, the name its error must mention)."""
    table = copy.deepcopy(BASE)
    how = draw(st.sampled_from(["type", "range", "nan", "inf", "missing", "unknown", "choice"]))
    if how == "missing":
        del table["corridor"]["points"]
        return table, "corridor.points"
    if how == "unknown":
        name = draw(st.sampled_from(TABLES))
        key = "zz_" + draw(st.text("abcdefghij", min_size=1, max_size=6))
        _section(table, name)[key] = 1
        return table, key
    if how == "choice":
        name, key = draw(st.sampled_from(sorted(CHOICES)))
        _section(table, name)[key] = draw(st.sampled_from(["", "bogus", 3, 1.5, True, [1]]))
        return table, key
    (name, key) = draw(st.sampled_from(sorted(NUM)))
    kind, low, high, low_open = NUM[(name, key)]
    if how == "type":
        value = draw(st.sampled_from(["1", "abc", True, [1, 2], {"a": 1}] + (["x"] if kind == "float" else [2.5])))
    elif how == "nan":
        value = math.nan
    elif how == "inf":
        value = draw(st.sampled_from([math.inf, -math.inf]))
    else:  # beyond the documented bound, above or below
        below = low is not None and draw(st.booleans())
        if below:
            gap = draw(st.floats(0.0 if not low_open else 0.0, 1e6, allow_nan=False))
            value = low - gap if (low_open or gap > 0) else low - 1
            value = int(math.floor(value)) - (0 if low_open else 1) if kind == "int" else value
        else:
            if high >= BIG:
                value = -1
            else:
                gap = draw(st.floats(1e-9 * max(abs(high), 1.0), 1e300, allow_nan=False))
                value = int(high) + 1 + int(min(gap, 1e12)) if kind == "int" else high + gap
    if name == "fields" and key in ("v_max", "v_cruise") and how == "range":
        pass  # v_cruise <= v_max: a bound break on either still names the field given
    _section(table, name)[key] = value
    return table, key


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("corrupt")


@pytest.fixture(autouse=True)
def no_flight(monkeypatch):
    import aam_mujoco.flight.runner as runner

    monkeypatch.setattr(runner, "run", lambda *a, **k: pytest.fail("a flight started"))


def test_the_base_scenario_is_valid_and_writes_back(folder) -> None:
    from aam_mujoco.scenario import load

    path = folder / "base.toml"
    path.write_text(to_toml(BASE))
    assert load(path).name == BASE["name"]


@settings(max_examples=400, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow,
                                                                                     HealthCheck.function_scoped_fixture])
@given(corruption())
def test_one_corrupted_field_is_one_line_naming_file_and_field(folder, capsys, case) -> None:
    table, field = case
    path = folder / "corrupt.toml"
    path.write_text(to_toml(table))
    capsys.readouterr()
    code = main(["run", str(path), "--slots", "1", "--no-comm", "--quiet"])
    out = capsys.readouterr()
    err = out.err.strip()
    assert code == 2, (field, out)
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert str(path) in err and field in err, (field, err)


# ------------------------------------------------------------------------------------------------ output paths
# Property (issue 30): an output path related to an input (the same file, a symlink, a chain of links, a hard link),
# or to another output, or odd in itself (a folder, a FIFO, a device, a dangling link, a path under a file, a name
# of 240 or 300 bytes) never loses an input and never leaves a temporary; a refusal is exit 2 and one line, before
# any work; a path that names no input is written (or flown to). No flight: `aam run` stops where it would fly.
RELATIONS = ("same", "symlink", "chain", "hard", "folder", "fifo", "dev_null", "dev_zero", "dangling",
             "under_file", "long_ok", "too_long", "fresh")
REFUSED = {"same", "symlink", "chain", "hard", "folder", "fifo", "dangling", "under_file", "too_long"}


class _Flew(Exception):
    """Raised where `aam run` would start flying: every check passed."""


def _related(folder: Path, target: Path, relation: str) -> Path:
    """A path standing in `relation` to the existing file `target`, made in `folder`."""
    made = {"same": target, "folder": folder, "dev_null": Path("/dev/null"), "dev_zero": Path("/dev/zero"),
            "under_file": target / "x.json", "long_ok": folder / ("l" * 235 + ".json"),
            "too_long": folder / ("t" * 295 + ".json"), "fresh": folder / "fresh.json"}
    if relation in made:
        return made[relation]
    path = folder / f"{relation}.out"
    if relation == "symlink":
        path.symlink_to(target)
    elif relation == "chain":
        (folder / "mid.out").symlink_to(target)
        path.symlink_to(folder / "mid.out")
    elif relation == "hard":
        os.link(target, path)
    elif relation == "fifo":
        os.mkfifo(path)
    else:  # dangling
        path.symlink_to(folder / "nowhere" / "x")
    return path


def _fake_sim(monkeypatch) -> None:
    import aam_mujoco.comm.comparison as compare

    class Comparison:
        def to_dict(self) -> dict:
            return {"joint": 1.0}

    monkeypatch.setattr(compare, "compare_sim_schemes", lambda *a, **k: Comparison())
    monkeypatch.setattr(compare, "format_table", lambda c: "table")


def _argv(command: str, src: Path, out: Path) -> list[str]:
    if command == "sim":
        return ["sim", "--positions", str(src), "--json", str(out)]
    if command == "view":
        return ["view", str(src), "--out", str(out), "--no-spawn"]
    return ["run", "no_obstacles", "--json", str(src), "--record", str(out), "--quiet"]  # two outputs, one kept


@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow,
                                                                                    HealthCheck.function_scoped_fixture])
@given(st.sampled_from(("sim", "view", "run")), st.sampled_from(RELATIONS))
def test_output_paths_never_lose_an_input_nor_leave_a_temporary(capsys, monkeypatch, command, relation) -> None:
    import tempfile

    import aam_mujoco.flight.runner as runner

    _fake_sim(monkeypatch)
    monkeypatch.setattr(runner, "run", lambda *a, **k: (_ for _ in ()).throw(_Flew()))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        src = folder / ("in.csv" if command == "sim" else "in.nc")
        data = b"0,0,100,10,0,100,20,0,100\n" * 2 if command == "sim" else b"\x89HDF\r\n\x1a\n" + b"\0" * 64
        src.write_bytes(data)
        out = _related(folder, src, relation)
        capsys.readouterr()
        try:
            code = main(_argv(command, src, out))
        except _Flew:
            code = None
        err = capsys.readouterr().err.strip()
        assert src.is_file() and src.read_bytes() == data, (command, relation)
        assert not [p.name for p in folder.iterdir() if p.name.startswith(".")], (command, relation)
        if relation in REFUSED:
            assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, (command, relation, err)
        elif command == "sim":
            assert code == 0, err
            if not str(out).startswith("/dev/"):
                assert out.read_text().startswith("{")
        elif command == "run":
            assert code is None, err  # every check passed: it would fly
