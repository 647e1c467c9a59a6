"""Hardening: nothing lost, no silent wrong result, no traceback for a user's mistake (outputs, scenario paths,
flags, training folders, resume checks, interrupts, bounds, exit codes)."""

from __future__ import annotations

import json
import os
import re
import stat
from pathlib import Path

import numpy as np
import pytest

from aam_mujoco.cli import run as cli_run
from aam_mujoco.cli.app import main
from aam_mujoco.cli.common import EXIT_CODES, exit_code_table
from aam_mujoco.util.io import OutputPathError, check_output_file, write_json_atomic, write_text_atomic
from aam_mujoco.util.paths import scenario_path

ROOT = Path(__file__).resolve().parents[2]
NO_OBST = scenario_path("no_obstacles").read_text()


def _one_line_err(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


@pytest.fixture
def no_flight(monkeypatch):
    """Fails the test if a flight starts (every refusal must come before any work)."""
    import aam_mujoco.flight.runner as runner
    import aam_mujoco.twin as twin

    def refuse(*a, **k):
        raise AssertionError("a flight ran")

    monkeypatch.setattr(runner, "run", refuse)
    monkeypatch.setattr(twin, "run_twin", refuse)


# ------------------------------------------------------------------------------------------------ atomic outputs
def test_write_through_a_symlink_keeps_the_link_and_writes_its_target(tmp_path) -> None:
    target = tmp_path / "real.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    write_json_atomic(link, {"a": 1})
    assert link.is_symlink() and json.loads(target.read_text()) == {"a": 1}
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left


def test_write_through_a_character_device_keeps_the_device() -> None:
    write_text_atomic("/dev/null", "x" * 100)
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    check_output_file("/dev/null")


def test_dangling_links_fifos_and_folders_are_refused(tmp_path) -> None:
    dangling = tmp_path / "d.json"
    dangling.symlink_to(tmp_path / "missing" / "x.json")
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path, words in ((dangling, "dangling"), (fifo, "FIFO"), (tmp_path, "folder")):
        with pytest.raises(OutputPathError, match=words):
            write_text_atomic(path, "x")
        with pytest.raises(OutputPathError, match=words):
            check_output_file(path)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and not (tmp_path / "missing").exists()


def test_unwritable_places_are_refused_before_work(tmp_path, monkeypatch) -> None:
    afile = tmp_path / "file"
    afile.write_text("")
    with pytest.raises(OutputPathError, match="not a folder|Not a directory"):
        check_output_file(afile / "sub" / "x.json")
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if str(p) == str(tmp_path) else real_access(p, mode))
    with pytest.raises(OutputPathError, match="not writable"):
        check_output_file(tmp_path / "new" / "x.json")


@pytest.mark.parametrize("option", ["--json", "--video"])
@pytest.mark.parametrize("kind", ["folder", "fifo", "dangling", "under_a_file"])
def test_run_checks_output_paths_before_flying(tmp_path, capsys, no_flight, option, kind) -> None:
    path = {"folder": tmp_path, "fifo": tmp_path / "fifo", "dangling": tmp_path / "d",
            "under_a_file": tmp_path / "f" / "x"}[kind]
    if kind == "fifo":
        os.mkfifo(path)
    if kind == "dangling":
        path.symlink_to(tmp_path / "nowhere" / "x")
    if kind == "under_a_file":
        (tmp_path / "f").write_text("")
    assert main(["run", "no_obstacles", option, str(path), "--quiet"]) == 2
    assert option in _one_line_err(capsys)


def test_sim_json_checked_before_the_optimisation(tmp_path, capsys, monkeypatch) -> None:
    import aam_mujoco.comm.comparison as compare

    monkeypatch.setattr(compare, "compare_sim_schemes", lambda *a, **k: pytest.fail("optimised"))
    assert main(["sim", "--scenario", "three_obstacles", "--json", str(tmp_path)]) == 2
    assert "--json" in _one_line_err(capsys)


def test_video_writer_into_a_folder_is_refused_and_into_a_link_writes_the_target(tmp_path) -> None:
    from aam_mujoco.viz.render import VideoWriter

    with pytest.raises(OutputPathError, match="folder"):
        VideoWriter(tmp_path, 32, 32, 5)
    target = tmp_path / "real.mp4"
    target.write_bytes(b"old")
    link = tmp_path / "v.mp4"
    link.symlink_to(target)
    with VideoWriter(link, 32, 32, 5) as w:
        for _ in range(3):
            w.write(np.zeros((32, 32, 3), np.uint8))
    assert link.is_symlink() and target.stat().st_size > 100
    assert sorted(p.name for p in tmp_path.iterdir()) == ["real.mp4", "v.mp4"]  # no hidden temporary name


def test_a_diverged_flight_keeps_its_video() -> None:
    from aam_mujoco.flight.runner import SlotPlan, fly_slots
    from aam_mujoco.flight.step import DivergenceError

    class Recorder:
        def __init__(self) -> None:
            self.n = 0

        def add_plan(self, plan) -> None:
            pass

        def fly(self, gains, hook) -> None:
            self.n += 1
            if self.n == 2:
                raise DivergenceError("blew up", None)

    class Hook:
        slot, rate, closed = 0, None, None

        def close(self, ok: bool) -> None:
            self.closed = ok

    hook = Hook()
    status, _ = fly_slots(Recorder(), lambda n, g: SlotPlan(g), 5, np.ones((1, 3)), hook=hook)
    assert status == "diverged" and hook.closed is True  # the frames up to the blow-up are written, not dropped


# ------------------------------------------------------------------------------------------------ scenario paths
def test_a_path_with_a_missing_folder_never_falls_back_to_a_shipped_scenario(capsys, no_flight) -> None:
    assert main(["run", "nowhere/three_obstacles.toml", "--quiet"]) == 2
    assert "nowhere" in _one_line_err(capsys)
    assert scenario_path("three_obstacles") == scenario_path("three_obstacles.toml")  # bare names still work
    for cmd in (["train", "nowhere/three_obstacles.toml", "--out", "unused"],
                ["sim", "--scenario", "nowhere/three_obstacles.toml"]):
        assert main(cmd) == 2
        assert "nowhere" in _one_line_err(capsys)


@pytest.mark.parametrize("kind", ["folder", "empty", "long", "binary", "long_path"])
def test_unusable_scenario_files_give_one_line(tmp_path, capsys, no_flight, kind) -> None:
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00name = 1\n")
    arg = {"folder": str(tmp_path), "empty": "", "long": "x" * 300, "binary": str(binary),
           "long_path": str(tmp_path / ("y" * 300) / "s.toml")}[kind]
    assert main(["run", arg, "--quiet"]) == 2
    _one_line_err(capsys)


# ------------------------------------------------------------------------------------------------ flags
@pytest.mark.parametrize("argv, words", [
    (["--scheme", "dt", "--no-comm"], "--no-comm"),
    (["--sync-every", "3"], "--sync-every"),
    (["--scheme", "predetermined", "--sync-every", "3"], "--sync-every"),
    (["--scheme", "fixed", "--policy", "p.pt"], "--policy"),
    (["--seed", "-1"], "--seed"),
    (["--slots", "0"], "--slots"),
    (["--scheme", "dt", "--slots", "2"], "--slots 2"),
    (["--slots", "31"], "--slots 31"),
])
def test_conflicting_or_bad_run_flags_are_refused(capsys, no_flight, argv, words) -> None:
    assert main(["run", "three_obstacles", "--quiet", *argv]) == 2
    assert words in _one_line_err(capsys)


def test_policy_alone_still_means_dqn(monkeypatch) -> None:
    import argparse

    ns = argparse.Namespace(scheme=None, policy=Path("p.pt"), sync_every=None, no_comm=False)
    assert cli_run._run_scheme(ns) == "dqn"
    ns.policy = None
    assert cli_run._run_scheme(ns) == "fixed"


@pytest.mark.parametrize("argv", [
    ["train", "no_obstacles", "--out", "o", "--eps-decay-steps", "-5"],
    ["train", "no_obstacles", "--out", "o", "--episodes", "0"],
    ["sim", "--scenario", "three_obstacles", "--restarts", "-1"],
    ["batch", "g.toml", "--workers", "0"],
    ["twin", "compare", "--seeds", "0"],
])
def test_bad_numbers_name_the_option(capsys, argv) -> None:
    assert main(argv) == 2
    err = _one_line_err(capsys)
    assert re.search(r"argument --[a-z-]+: must be an integer >=", err)


# ------------------------------------------------------------------------------------------------ bounds
@pytest.mark.parametrize("old, new, field", [
    ("physics_dt = 0.01", "physics_dt = 1e-300", "time.physics_dt"),
    ("initial_gains = [1.0, 1.0, 1.0]", "initial_gains = [1e308, 1.0, 1.0]", "fields.initial_gains"),
    ("[fields]", "[fields]\nc_tar = 1e308", "fields.c_tar"),
    ("[-800.0, 0.0, 100.0], [800.0, 0.0, 100.0]", "[-800.0, 0.0, -500.0], [800.0, 0.0, -500.0]",
     "corridor.points[0][2]"),
])
def test_out_of_envelope_values_name_the_field(tmp_path, capsys, no_flight, old, new, field) -> None:
    assert old in NO_OBST
    path = tmp_path / "s.toml"
    path.write_text(NO_OBST.replace(old, new))
    assert main(["run", str(path), "--quiet"]) == 2
    err = _one_line_err(capsys)
    assert "s.toml" in err and field in err and "NaN" not in err and "diverged" not in err


def test_physics_steps_per_slot_are_bounded() -> None:
    from aam_mujoco.scenario import MAX_STEPS_PER_SLOT, TimeConfig

    with pytest.raises(ValueError, match="physics_dt.*steps per slot"):
        TimeConfig(slot_s=20.0, physics_dt=1e-4, guidance_hz=10.0)
    assert TimeConfig(slot_s=2.0, physics_dt=1e-4, guidance_hz=20.0).steps_per_slot <= MAX_STEPS_PER_SLOT


def test_the_gain_envelope_of_the_scenario_is_the_retuning_one() -> None:
    from aam_mujoco.flight import retune
    from aam_mujoco.scenario import GAIN_RANGE

    assert GAIN_RANGE == (retune.GAIN_MIN, retune.GAIN_MAX)


def test_one_evtol_scenario_prints_and_writes_its_summary(tmp_path, capsys) -> None:
    path = tmp_path / "solo.toml"
    path.write_text(NO_OBST.replace("count = 3", "count = 1").replace("slots = 30", "slots = 2")
                    .replace("antennas = 3", "antennas = 1"))
    out = tmp_path / "solo.json"
    assert main(["run", str(path), "--slots", "1", "--no-comm", "--quiet", "--json", str(out)]) == 0, \
        capsys.readouterr().err
    assert re.search(r"min separation\s+-", capsys.readouterr().out)
    assert json.loads(out.read_text())["metrics"]["min_separation_m"] is None


# ------------------------------------------------------------------------------------------------ exit codes
def test_exit_codes_are_in_every_help_and_in_the_cli_docs(capsys) -> None:
    table = exit_code_table()
    assert [c for c, _ in EXIT_CODES] == [0, 1, 2, 3, 4, 5, 130]
    for argv in ([], ["run"], ["train"], ["sim"], ["batch"], ["figures"], ["twin"], ["twin", "compare"], ["render"]):
        assert main([*argv, "--help"]) == 0
        assert table in capsys.readouterr().out, argv
    page = (ROOT / "docs" / "cli.md").read_text()
    assert f"```\n{table}\n```" in page
