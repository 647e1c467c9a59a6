"""Hardening, second round (issue 30): two `aam train` into one folder, FIFOs and devices as inputs, a grid naming a
loop of links, `summarize | head`, a FIFO as --policy, odd video sizes, a resume without a checkpoint, a layout
mismatch, batch case ids keyed by content. Each asserts the exit code, the one line, and that nothing is lost."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aam_mujoco.batch.grid import canonical_json
from aam_mujoco.batch.store import GRID_JSON, RESULTS
from aam_mujoco.cli.app import main
from aam_mujoco.cli.common import EXIT_OK, EXIT_USAGE, UsageError, check_input, load_scenario
from aam_mujoco.learn.resume import TRAIN_LOCK
from aam_mujoco.util.inputs import GRID_MAX_BYTES
from aam_mujoco.util.paths import scenario_path

ROOT = Path(__file__).resolve().parents[2]
TOY_CASE = f"{ROOT / 'tests' / 'helpers' / 'batch_toy.py'}:scenario_file_case"
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
AAM = "import sys\nfrom aam_mujoco.cli.app import main\nsys.exit(main())\n"     # the `aam` console script


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


def _aam(*argv: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", AAM, *argv], capture_output=True, text=True,
                          env=ENV, cwd=ROOT, timeout=timeout, stdin=subprocess.DEVNULL)


def _short_scenario(tmp_path: Path, slots: int = 2, name: str = "short.toml", width: int = 640) -> Path:
    text = scenario_path("no_obstacles").read_text().replace("slots = 30", f"slots = {slots}")
    path = tmp_path / name
    path.write_text(text.replace("width = 640", f"width = {width}"))
    return path


# ---------------------------------------------------------------------------------------------- 3: train lock
def test_second_train_into_the_same_out_is_refused(tmp_path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "train_log.csv").write_text("episode,return\n")
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time\nfrom pathlib import Path\nfrom aam_mujoco.util.io import folder_lock\n"
        f"with folder_lock(Path({str(out)!r}), {TRAIN_LOCK!r}, 'another aam train'):\n"
        "    print('locked', flush=True)\n    time.sleep(120)\n")], stdout=subprocess.PIPE, text=True, env=ENV)
    try:
        assert holder.stdout.readline().strip() == "locked"
        before = {p.name: p.read_bytes() for p in out.iterdir()}
        res = _aam("train", str(_short_scenario(tmp_path)), "--out", str(out), "--episodes", "1", "--quiet",
                   "--overwrite")
    finally:
        holder.kill()
        holder.wait()
    assert res.returncode == EXIT_USAGE, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "another aam train is running into this folder" in lines[0], res.stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before          # nothing of the first run touched


def test_resume_without_a_checkpoint_says_it_starts_from_episode_1(tmp_path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    res = _aam("train", str(_short_scenario(tmp_path)), "--out", str(out), "--episodes", "1", "--quiet",
               "--resume", timeout=600)
    assert res.returncode == EXIT_OK, res.stderr
    notes = [line for line in res.stderr.splitlines() if line.startswith("aam train:")]
    assert len(notes) == 1 and "starting from episode 1" in notes[0] and "no checkpoint.pt" in notes[0], res.stderr
    assert (out / "checkpoint.pt").is_file()


# ------------------------------------------------------------------------------ 12: FIFOs, devices, big files
@pytest.mark.parametrize("kind", ["fifo", "zero", "big"])
def test_grid_and_positions_that_are_not_bounded_regular_files_are_refused(tmp_path, kind) -> None:
    path = tmp_path / f"input_{kind}.csv"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "zero":
        path = Path("/dev/zero")
    else:
        with path.open("wb") as fh:                  # sparse: no disk used
            fh.truncate(GRID_MAX_BYTES + 1)
    for argv, option in ((["batch", str(path), "--out", str(tmp_path / "out")], "grid file"),
                         (["sim", "--positions", str(path)], "--positions")):
        if option == "--positions" and kind == "big":
            continue                                 # the positions bound is 512 MiB: the grid's shows the rule
        t0 = time.monotonic()
        res = _aam(*argv, timeout=60)                # a FIFO would block forever, /dev/zero read until MemoryError
        assert res.returncode == EXIT_USAGE, res.stderr
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and option in lines[0], res.stderr
        word = {"fifo": "FIFO", "zero": "a device", "big": "larger than"}[kind]
        assert word in lines[0], lines[0]
        assert time.monotonic() - t0 < 60
    assert not (tmp_path / "out").exists()


# -------------------------------------------------------------------------------------------- 16: the rest
def test_a_grid_naming_a_loop_of_links_is_one_line(tmp_path, capsys) -> None:
    (tmp_path / "loop.toml").symlink_to(tmp_path / "loop.toml")
    grid = tmp_path / "g.toml"
    grid.write_text('scenarios = ["loop.toml"]\nschemes = ["fixed"]\n')
    assert main(["batch", str(grid), "--out", str(tmp_path / "out"), "--quiet"]) == EXIT_USAGE
    err = _one_line(capsys)
    assert "loop.toml" in err and "cannot be opened" in err and "RuntimeError" not in err


def test_summarize_into_a_closed_pipe_keeps_quiet_and_writes_the_summary(tmp_path) -> None:
    out = tmp_path / "b"
    grid = tmp_path / "g.toml"
    grid.write_text('scenarios = ["toy"]\nschemes = ["fixed", "dqn"]\nseeds = 3\n[fixed]\n"toy.sleep_s" = 0.0\n')
    assert main(["batch", str(grid), "--out", str(out), "--workers", "1", "--quiet", "--space",
                 "tests.helpers.batch_toy", "--case-fn", "tests.helpers.batch_toy:sleep_case"]) == EXIT_OK
    proc = subprocess.Popen([sys.executable, "-c", AAM, "batch", "summarize", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV, cwd=ROOT)
    proc.stdout.close()                                               # `| head -0`: the reader is gone at once
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == EXIT_OK, err
    assert "Traceback" not in err and "BrokenPipe" not in err and not err.strip(), err
    assert (out / "summary.csv").is_file()


def test_a_fifo_as_policy_says_what_it_is(tmp_path) -> None:
    fifo = tmp_path / "p.pt"
    os.mkfifo(fifo)
    with pytest.raises(UsageError) as info:
        check_input("--policy", fifo)
    assert "FIFO" in str(info.value) and "does not exist" not in str(info.value)
    with pytest.raises(UsageError, match="no such file"):
        check_input("--policy", tmp_path / "missing.pt")


def test_an_odd_render_width_names_the_file_the_field_and_even(tmp_path, capsys) -> None:
    path = _short_scenario(tmp_path, width=641)
    with pytest.raises(UsageError) as info:
        load_scenario(str(path))
    text = str(info.value)
    assert str(path) in text and "render.width" in text and "even" in text
    assert main(["train", str(path), "--out", str(tmp_path / "t"), "--episodes", "1", "--quiet"]) == EXIT_USAGE
    assert "render.width: must be even" in _one_line(capsys)
    assert "even" in (ROOT / "docs" / "scenario-reference.md").read_text().split("`width`")[1].splitlines()[0]


def test_a_layout_mismatch_is_one_line(tmp_path) -> None:
    from aam_mujoco.learn.agent import DQNAgent
    from aam_mujoco.learn.checkpoint import CheckpointError, load_checkpoint, save_checkpoint

    path = save_checkpoint(tmp_path / "c.pt", DQNAgent(4, 3, seed=0), layout={"M": 3, "obs_dim": 4, "actions": 3})
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(path, expected_layout={"M": 5, "obs_dim": 6, "actions": 3})
    text = str(info.value)
    assert "\n" not in text and "differing fields" in text and "M" in text and "obs_dim" in text


# ----------------------------------------------------------------------------- 7: case ids keyed by content
def _batch(grid: Path, out: Path) -> int:
    return main(["batch", str(grid), "--out", str(out), "--workers", "1", "--quiet", "--case-fn", TOY_CASE])


def _slots(out: Path) -> list[float]:
    grid = json.loads((out / GRID_JSON).read_text())
    ids = {c["id"] for c in grid["cases"]}
    lines = [json.loads(x) for x in (out / RESULTS).read_text().splitlines() if x.strip()]
    return sorted(x["result"]["metrics"]["slots"] for x in lines if x["id"] in ids)


def test_an_edited_scenario_is_never_mixed_with_its_old_results(tmp_path, capsys) -> None:
    scen = _short_scenario(tmp_path, slots=6, name="my.toml")
    grid = tmp_path / "g.toml"
    grid.write_text('scenarios = ["my.toml"]\nschemes = ["fixed"]\nseeds = 3\n')
    out = tmp_path / "out"
    assert _batch(grid, out) == EXIT_OK
    assert _slots(out) == [6.0, 6.0, 6.0]
    scen.write_text("# a comment, and the keys' layout changed: the same scenario\n" + scen.read_text())
    capsys.readouterr()
    assert _batch(grid, out) == EXIT_OK
    assert "3 already done, 0 run now" in capsys.readouterr().out
    kept = (out / RESULTS).read_bytes()
    scen.write_text(scen.read_text().replace("slots = 6", "slots = 3"))
    assert _batch(grid, out) == EXIT_USAGE
    err = _one_line(capsys)
    assert "my.toml" in err and "edited" in err
    assert (out / RESULTS).read_bytes() == kept                          # the old results kept, nothing mixed
    assert _batch(grid, tmp_path / "other") == EXIT_OK
    assert _slots(tmp_path / "other") == [3.0, 3.0, 3.0]


def test_a_store_keyed_by_path_runs_its_cases_again_and_says_so(tmp_path, capsys) -> None:
    _short_scenario(tmp_path, slots=6, name="my.toml")
    grid = tmp_path / "g.toml"
    grid.write_text('scenarios = ["my.toml"]\nschemes = ["fixed"]\nseeds = 2\n')
    out = tmp_path / "out"
    assert _batch(grid, out) == EXIT_OK
    # rewrite the folder as the previous version left it: ids over the path, no "case_ids" / "scenario_keys"
    old_grid = json.loads((out / GRID_JSON).read_text())
    remap = {}
    for case in old_grid["cases"]:
        core = {k: case[k] for k in ("scenario", "scheme", "seed", "params")}
        remap[case["id"]] = hashlib.sha256(canonical_json(core).encode()).hexdigest()[:16]
        case["id"] = remap[case["id"]]
    del old_grid["case_ids"], old_grid["scenario_keys"]
    (out / GRID_JSON).write_text(json.dumps(old_grid))
    lines = [json.loads(x) for x in (out / RESULTS).read_text().splitlines() if x.strip()]
    (out / RESULTS).write_text("".join(json.dumps(dict(x, id=remap[x["id"]])) + "\n" for x in lines))
    old_results = (out / RESULTS).read_text()
    capsys.readouterr()
    assert _batch(grid, out) == EXIT_OK
    captured = capsys.readouterr()
    notes = [line for line in captured.err.splitlines() if line.strip()]
    assert len(notes) == 1 and "keyed by scenario path" in notes[0] and "all 2 cases run again" in notes[0]
    assert "0 already done, 2 run now" in captured.out
    assert (out / RESULTS).read_text().startswith(old_results)          # the old lines stay
    assert _slots(out) == [6.0, 6.0]
    assert main(["batch", "summarize", str(out)]) == EXIT_OK
