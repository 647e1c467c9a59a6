"""Hardening, issue 30 items 1, 2, 6, 12 (records), 15: an output over an input or over another output (through
symlinks and hard links) refused before work in one line; long names; FIFOs and devices as a RECORD; exit 5 for an
output that cannot be written (/dev/full, a write raising ENOSPC, a batch on a full disk), finished work kept."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import numpy as np
import pytest

from aam_mujoco.batch import read_results
from aam_mujoco.cli.app import main
from aam_mujoco.cli.common import EXIT_OK, EXIT_USAGE, EXIT_WRITE
from aam_mujoco.util.paths import scenario_path

TOY = ["--workers", "1", "--quiet", "--space", "tests.helpers.batch_toy", "--case-fn",
       "tests.helpers.batch_toy:sleep_case"]
HAS_FULL = os.path.exists("/dev/full")


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


def _temps(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(".") and not p.name.endswith(".lock"))


@pytest.fixture
def no_work(monkeypatch):
    """Fails the test if a flight or a SIM optimisation starts (every refusal comes before any work)."""
    import aam_mujoco.comm.comparison as compare
    import aam_mujoco.flight.runner as runner
    import aam_mujoco.twin as twin

    def refuse(*a, **k):
        raise AssertionError("work started")

    for mod, name in ((runner, "run"), (twin, "run_twin"), (compare, "compare_sim_schemes")):
        monkeypatch.setattr(mod, name, refuse)


def _positions(tmp_path: Path) -> Path:
    path = tmp_path / "in.csv"
    np.savetxt(path, np.zeros((2, 9)) + [0, 0, 100, 10, 0, 100, 20, 0, 100], delimiter=",")
    return path


def _alias(tmp_path: Path, target: Path, how: str) -> Path:
    """`target` itself, a symlink to it, a link to that link, or a hard link to it."""
    if how == "same":
        return target
    alias = tmp_path / f"alias_{how}"
    if how == "symlink":
        alias.symlink_to(target)
    elif how == "chain":
        (tmp_path / "mid").symlink_to(target)
        alias.symlink_to(tmp_path / "mid")
    else:
        os.link(target, alias)
    return alias


HOWS = ["same", "symlink", "chain", "hard"]


# ------------------------------------------------------------------------------------------- 1: outputs over inputs
@pytest.mark.parametrize("how", HOWS)
def test_sim_json_over_the_positions_is_refused(tmp_path, capsys, no_work, how) -> None:
    src = _positions(tmp_path)
    before = src.read_bytes()
    assert main(["sim", "--positions", str(src), "--json", str(_alias(tmp_path, src, how))]) == EXIT_USAGE
    err = _one_line(capsys)
    assert "--json" in err and "--positions" in err and "same file" in err
    assert src.read_bytes() == before and _temps(tmp_path) == []


def test_sim_json_over_the_scenario_is_refused(tmp_path, capsys, no_work) -> None:
    scen = tmp_path / "s.toml"
    scen.write_text(scenario_path("no_obstacles").read_text())
    assert main(["sim", "--scenario", str(scen), "--json", str(scen)]) == EXIT_USAGE
    assert "--scenario" in _one_line(capsys) and scen.read_text() == scenario_path("no_obstacles").read_text()


@pytest.mark.parametrize("name", ["results.jsonl", "grid.json", "summary.csv"])
def test_batch_out_whose_files_are_the_grid_is_refused(tmp_path, capsys, name) -> None:
    out = tmp_path / "b"
    out.mkdir()
    grid = tmp_path / "g.toml"
    grid.write_text('scenarios = ["toy"]\nschemes = ["fixed"]\nseeds = 2\n')
    (out / name).symlink_to(grid)
    assert main(["batch", str(grid), "--out", str(out), *TOY]) == EXIT_USAGE
    err = _one_line(capsys)
    assert "GRID" in err and name in err
    assert grid.read_text().startswith("scenarios") and sorted(p.name for p in out.iterdir()) == [name]


def test_summarize_over_the_results_is_refused(tmp_path, capsys) -> None:
    out = tmp_path / "b"
    grid = tmp_path / "g.toml"
    grid.write_text('scenarios = ["toy"]\nschemes = ["fixed"]\nseeds = 2\n[fixed]\n"toy.sleep_s" = 0.0\n')
    assert main(["batch", str(grid), "--out", str(out), *TOY]) == EXIT_OK
    capsys.readouterr()
    before = (out / "results.jsonl").read_bytes()
    (out / "summary.csv").symlink_to(out / "results.jsonl")
    assert main(["batch", "summarize", str(out)]) == EXIT_USAGE
    assert "summary.csv" in _one_line(capsys) and (out / "results.jsonl").read_bytes() == before


@pytest.mark.parametrize("how", HOWS)
def test_view_out_over_the_record_is_refused(tmp_path, capsys, how) -> None:
    rec = tmp_path / "r.nc"
    rec.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
    assert main(["view", str(rec), "--out", str(_alias(tmp_path, rec, how)), "--no-spawn"]) == EXIT_USAGE
    err = _one_line(capsys)
    assert "--out" in err and "the record itself" in err and rec.read_bytes().startswith(b"\x89HDF")


@pytest.mark.parametrize("option", ["--json", "--record", "--video"])
@pytest.mark.parametrize("how", ["same", "symlink", "hard"])
def test_run_outputs_over_the_scenario_or_the_policy_are_refused(tmp_path, capsys, no_work, option, how) -> None:
    scen = tmp_path / "my.toml"
    scen.write_text(scenario_path("no_obstacles").read_text())
    policy = tmp_path / "p.pt"
    policy.write_bytes(b"checkpoint")
    for victim, argv in ((scen, []), (policy, ["--policy", str(policy)])):
        alias = _alias(tmp_path, victim, how)
        assert main(["run", str(scen), *argv, option, str(alias), "--quiet"]) == EXIT_USAGE
        err = _one_line(capsys)
        assert option in err and "same file" in err
        if how != "same":
            alias.unlink()
    assert policy.read_bytes() == b"checkpoint" and scen.read_text() == scenario_path("no_obstacles").read_text()


def test_render_video_over_the_record_is_refused(tmp_path, capsys) -> None:
    rec = tmp_path / "r.nc"
    rec.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)
    assert main(["render", str(rec), "--video", str(rec)]) == EXIT_USAGE
    assert "--video" in _one_line(capsys) and rec.read_bytes().startswith(b"\x89HDF")


def test_train_out_over_the_scenario_is_refused(tmp_path, capsys, monkeypatch) -> None:
    import aam_mujoco.learn as learn

    monkeypatch.setattr(learn, "train", lambda *a, **k: pytest.fail("trained"))
    out = tmp_path / "t"
    out.mkdir()
    scen = out / "convergence.png"          # what `aam train` writes last, over the scenario it trained on
    scen.write_text(scenario_path("no_obstacles").read_text())
    assert main(["train", str(scen), "--out", str(out), "--episodes", "1", "--quiet"]) == EXIT_USAGE
    assert "convergence.png" in _one_line(capsys) and scen.read_text() == scenario_path("no_obstacles").read_text()


# ------------------------------------------------------------------------------------------- 2: two outputs, one file
@pytest.mark.parametrize("how", HOWS)
def test_two_run_outputs_on_one_file_are_refused(tmp_path, capsys, no_work, how) -> None:
    first = tmp_path / "same.out"
    first.write_text("kept")
    second = _alias(tmp_path, first, how)
    assert main(["run", "no_obstacles", "--json", str(first), "--record", str(second), "--quiet"]) == EXIT_USAGE
    err = _one_line(capsys)
    assert "--record" in err and "--json" in err and first.read_text() == "kept"


def test_dev_null_may_take_two_outputs(tmp_path, monkeypatch) -> None:
    import aam_mujoco.flight.runner as runner

    class Flew(Exception):
        pass

    def fly(*a, **k):
        raise Flew

    monkeypatch.setattr(runner, "run", fly)
    with pytest.raises(Flew):
        main(["run", "no_obstacles", "--json", "/dev/null", "--record", "/dev/null", "--quiet"])


# ------------------------------------------------------------------------------------------- 6: long names
def test_a_name_too_long_is_refused_before_work_and_a_long_one_is_written(tmp_path, capsys, monkeypatch) -> None:
    import aam_mujoco.comm.comparison as compare

    src = _positions(tmp_path)
    limit = os.pathconf(tmp_path, "PC_NAME_MAX")
    with monkeypatch.context() as m:
        m.setattr(compare, "compare_sim_schemes", lambda *a, **k: pytest.fail("optimised"))
        assert main(["sim", "--positions", str(src), "--json", str(tmp_path / ("x" * (limit + 45)))]) == EXIT_USAGE
        assert f"{limit} bytes" in _one_line(capsys)
    long = tmp_path / ("y" * (limit - 10) + ".json")
    assert main(["sim", "--positions", str(src), "--json", str(long), "--restarts", "0"]) == EXIT_OK
    assert long.read_text().startswith("{") and _temps(tmp_path) == []


# ------------------------------------------------------------------------------------------- 12: RECORD not regular
@pytest.mark.parametrize("kind", ["fifo", "zero"])
@pytest.mark.parametrize("command", ["view", "render"])
def test_a_fifo_or_dev_zero_as_record_is_refused(tmp_path, capsys, kind, command) -> None:
    path = Path("/dev/zero") if kind == "zero" else tmp_path / "r.nc"
    if kind == "fifo":
        os.mkfifo(path)
    argv = ["--no-spawn", "--out", str(tmp_path / "o.rrd")] if command == "view" else ["--video", str(tmp_path / "o")]
    assert main([command, str(path), *argv]) == EXIT_USAGE        # a FIFO would block: the test would hang
    err = _one_line(capsys)
    assert "RECORD" in err and ("FIFO" if kind == "fifo" else "device") in err
    assert sorted(p.name for p in tmp_path.iterdir()) == (["r.nc"] if kind == "fifo" else [])


# ------------------------------------------------------------------------------------------- 15: exit 5
@pytest.mark.skipif(not HAS_FULL, reason="no /dev/full here")
def test_json_on_dev_full_is_exit_5_in_one_line(tmp_path, capsys) -> None:
    src = _positions(tmp_path)
    assert main(["sim", "--positions", str(src), "--json", "/dev/full", "--restarts", "0"]) == EXIT_WRITE
    err = _one_line(capsys)
    assert "/dev/full" in err and "No space left on device" in err and "finished work kept" in err


def test_enospc_on_the_atomic_path_is_exit_5_and_the_old_file_stays(tmp_path, capsys, monkeypatch) -> None:
    import aam_mujoco.util.io as io

    src = _positions(tmp_path)
    out = tmp_path / "cmp.json"
    out.write_text("previous")

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(io.os, "fsync", full)
    assert main(["sim", "--positions", str(src), "--json", str(out), "--restarts", "0"]) == EXIT_WRITE
    err = _one_line(capsys)
    assert str(out) in err and "No space left" in err
    assert out.read_text() == "previous" and _temps(tmp_path) == []


def test_batch_on_a_full_disk_after_some_cases_is_exit_5_and_keeps_them(tmp_path, capsys, monkeypatch) -> None:
    import aam_mujoco.batch.driver as driver

    real = driver.append_jsonl
    written = []

    def fills_up(path, record) -> None:
        if len(written) == 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        real(path, record)
        written.append(record["id"])

    monkeypatch.setattr(driver, "append_jsonl", fills_up)
    out = tmp_path / "b"
    grid = tmp_path / "g.toml"
    grid.write_text('scenarios = ["toy"]\nschemes = ["fixed", "dqn"]\nseeds = 3\n[fixed]\n"toy.sleep_s" = 0.0\n')
    assert main(["batch", str(grid), "--out", str(out), *TOY]) == EXIT_WRITE
    err = _one_line(capsys)
    assert "results.jsonl" in err and "No space left" in err and "3 cases have results" in err
    lines = (out / "results.jsonl").read_text().splitlines()
    assert len(lines) == 3
    monkeypatch.setattr(driver, "append_jsonl", real)          # space freed: the rerun runs the other 3
    assert main(["batch", str(grid), "--out", str(out), *TOY]) == EXIT_OK
    assert "3 already done, 3 run now" in capsys.readouterr().out


@pytest.fixture
def tiny_fs(tmp_path):
    """A real tmpfs of 64 KiB (needs root, as in the CI container; else skipped), unmounted after the test."""
    import shutil
    import subprocess

    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def _fill(mnt: Path, leave: int) -> None:
    """Fills the file system at `mnt` but `leave` bytes (in pages)."""
    st = os.statvfs(mnt)
    with open(mnt / "filler", "wb") as fh:
        fh.write(b"\0" * max(st.f_bavail * st.f_frsize - leave, 0))


def test_batch_on_a_real_full_tmpfs_is_exit_5_and_resumes_after_space_is_freed(tiny_fs, tmp_path, capsys) -> None:
    out = tiny_fs / "b"
    grid = tmp_path / "g.toml"
    grid.write_text('scenarios = ["toy"]\nschemes = ["fixed"]\nseeds = 40\n[fixed]\n"toy.sleep_s" = 0.0\n')
    _fill(tiny_fs, 5 * 4096)                          # room for grid.json and about one page of results
    assert main(["batch", str(grid), "--out", str(out), *TOY]) == EXIT_WRITE
    err = _one_line(capsys)
    assert str(out) in err and "No space left on device" in err and "run the same command again" in err
    kept = len(read_results(out))                     # whole lines only: a line cut by the full disk is not one
    assert 0 < kept < 40 and f"{kept} cases have results" in err
    (tiny_fs / "filler").unlink()                     # space freed: the rerun keeps them and runs the rest
    assert main(["batch", str(grid), "--out", str(out), *TOY]) == EXIT_OK
    assert f"{kept} already done, {40 - kept} run now" in capsys.readouterr().out


@pytest.mark.skipif(not HAS_FULL, reason="no /dev/full here")
def test_json_on_a_real_full_tmpfs_keeps_the_previous_file(tiny_fs, tmp_path, capsys) -> None:
    src = _positions(tmp_path)
    out = tiny_fs / "cmp.json"
    out.write_text("previous")
    _fill(tiny_fs, 0)
    assert main(["sim", "--positions", str(src), "--json", str(out), "--restarts", "0"]) == EXIT_WRITE
    err = _one_line(capsys)
    assert str(out) in err and "No space left on device" in err
    assert out.read_text() == "previous" and _temps(tiny_fs) == []
