"""Real signals and real failures (issue 30, items 4 and 5): SIGTERM to `aam run`, `aam render` and `aam train` once
the work has started gives one line and exit 130, leaves no temporary, and train keeps its checkpoint at the episode
reached; a video on a full disk (an 8 KiB tmpfs) is abandoned with ffmpeg's reason while the flight's JSON and
record on another disk are written; the temporaries a kill -9 left are removed by the next write; SIGTERM to a
subcommand without a handler of its own (`aam sim`) is the same one line and exit 130."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aam_mujoco.cli.common import EXIT_INTERRUPTED
from aam_mujoco.cli.render import _io_failure_code
from aam_mujoco.util.paths import scenario_path

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
AAM = "import sys\nfrom aam_mujoco.cli.app import main\nsys.exit(main())\n"     # the `aam` console script


def _scenario(tmp_path: Path, slots: int) -> Path:
    text = scenario_path("no_obstacles").read_text().replace("slots = 30", f"slots = {slots}")
    path = tmp_path / "short.toml"
    path.write_text(text.replace("width = 640", "width = 160").replace("height = 360", "height = 96"))
    return path


def _start(*argv: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", AAM, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=ENV, cwd=ROOT, stdin=subprocess.DEVNULL)


def _wait_for(proc: subprocess.Popen, ready, timeout: float = 300.0) -> None:
    t0 = time.monotonic()
    while not ready():
        if proc.poll() is not None:
            pytest.fail(f"ended before the signal: {proc.returncode}\n{proc.stderr.read()}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            pytest.fail("the work never started")
        time.sleep(0.1)


def _terminate(proc: subprocess.Popen) -> tuple[int, str]:
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    return proc.returncode, err


def _one_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert "Traceback" not in err and len(lines) == 1, err
    return lines[0]


def _temporaries(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if p.name.startswith(".") and not p.name.startswith(".train")]


def test_sigterm_during_a_run_with_a_video_is_one_line_and_leaves_no_temporary(tmp_path) -> None:
    video, out = tmp_path / "v.mp4", tmp_path / "r.json"
    proc = _start("run", str(_scenario(tmp_path, 40)), "--video", str(video), "--json", str(out), "--quiet")
    _wait_for(proc, lambda: any(p.name.startswith(".v.mp4.") for p in tmp_path.iterdir()))
    time.sleep(1.0)                                                        # frames are being written
    code, err = _terminate(proc)
    assert code == EXIT_INTERRUPTED, err
    assert _one_line(err) == "aam run: interrupted (SIGTERM); finished work kept"
    assert not video.exists() and not out.exists() and not _temporaries(tmp_path)      # as Ctrl-C leaves it


def test_sigterm_during_a_render_leaves_no_temporary(tmp_path) -> None:
    record = tmp_path / "r.nc"
    done = subprocess.run([sys.executable, "-c", AAM, "run", str(_scenario(tmp_path, 12)), "--record", str(record),
                           "--quiet", "--no-comm"], capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=600)
    assert done.returncode == 0, done.stderr
    video = tmp_path / "v.mp4"
    proc = _start("render", str(record), "--video", str(video))
    _wait_for(proc, lambda: any(p.name.startswith(".v.mp4.") for p in tmp_path.iterdir()))
    code, err = _terminate(proc)
    assert code == EXIT_INTERRUPTED, err
    assert _one_line(err) == "aam render: interrupted (SIGTERM); finished work kept"
    assert not video.exists() and not _temporaries(tmp_path) and record.is_file()


def _log_rows(log: Path) -> int:
    return max(0, len(log.read_text().splitlines()) - 1) if log.is_file() else 0


def test_sigterm_during_training_saves_the_checkpoint_at_the_episode_reached(tmp_path) -> None:
    out = tmp_path / "t"
    proc = _start("train", str(_scenario(tmp_path, 2)), "--out", str(out), "--episodes", "200", "--quiet")
    _wait_for(proc, lambda: _log_rows(out / "train_log.csv") >= 2, timeout=600)  # the checkpoint is every 10
    code, err = _terminate(proc)
    assert code == EXIT_INTERRUPTED, err
    line = _one_line(err)
    rows = _log_rows(out / "train_log.csv")
    meta = json.loads((out / "checkpoint.pt.json").read_text())
    episode = int(line.split("after episode ")[1].split(";")[0])
    assert line.startswith("aam train: interrupted after episode") and "(SIGTERM)" in line and "--resume" in line
    assert 2 <= episode == rows and str(episode) in json.dumps(meta)
    assert not _temporaries(out)


@contextlib.contextmanager
def _tiny_tmpfs(folder: Path, size: str = "8k"):
    folder.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                                           capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=False)


def test_a_video_on_a_full_disk_is_abandoned_and_the_flight_kept(tmp_path) -> None:
    with _tiny_tmpfs(tmp_path / "full") as full:
        video, out, record = full / "v.mp4", tmp_path / "r.json", tmp_path / "r.nc"
        done = subprocess.run([sys.executable, "-c", AAM, "run", str(_scenario(tmp_path, 6)), "--video", str(video),
                               "--json", str(out), "--record", str(record), "--quiet"],
                              capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=600)
        left = list(full.iterdir())
    assert done.returncode == _io_failure_code(), done.stderr
    line = _one_line(done.stderr)
    assert line.startswith(f"aam run: video abandoned, the flight went on: {video}: the video could not be written")
    assert "No space left on device" in line, line
    assert json.loads(out.read_text())["status"] == "ok" and record.stat().st_size > 0
    assert left == []                                                     # no partial video, no temporary
    assert "video written" not in done.stdout and "metrics written" in done.stdout


def test_the_temporary_a_kill_9_left_is_removed_by_the_next_run(tmp_path) -> None:
    video = tmp_path / "v.mp4"
    scenario = _scenario(tmp_path, 40)
    proc = _start("run", str(scenario), "--video", str(video), "--quiet", "--no-comm")
    _wait_for(proc, lambda: any(p.name.startswith(".v.mp4.") for p in tmp_path.iterdir()))
    proc.kill()
    proc.communicate(timeout=60)
    time.sleep(1.0)                                                        # the orphaned ffmpeg finishes
    left = [p for p in tmp_path.iterdir() if p.name.startswith(".v.mp4.")]
    assert len(left) == 1 and f".{proc.pid}.mp4" in left[0].name
    old = time.time() - 60.0
    os.utime(left[0], (old, old))
    done = subprocess.run([sys.executable, "-c", AAM, "run", str(_scenario(tmp_path, 1)), "--video", str(video),
                           "--quiet", "--no-comm"], capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=600)
    assert done.returncode == 0, done.stderr
    assert video.is_file() and not [p for p in tmp_path.iterdir() if p.name.startswith(".v.mp4.")]


def test_the_handler_runs_the_clean_up_once_and_is_removed_after(capsys) -> None:
    from aam_mujoco.cli.signals import interruptible

    before = signal.getsignal(signal.SIGTERM)
    cleaned = []

    @interruptible("aam test")
    def command() -> int:
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5.0)                                  # the handler raises before this ends
            return 0
        finally:
            os.kill(os.getpid(), signal.SIGTERM)             # a second SIGTERM during the clean-up: ignored
            time.sleep(0.05)
            cleaned.append(True)

    assert command() == EXIT_INTERRUPTED and cleaned == [True]
    assert _one_line(capsys.readouterr().err) == "aam test: interrupted (SIGTERM); finished work kept"
    assert signal.getsignal(signal.SIGTERM) is before


def test_sigterm_to_a_subcommand_without_its_own_handler_is_exit_130_in_one_line(tmp_path, capsys, monkeypatch):
    import aam_mujoco.comm.comparison as comparison
    from aam_mujoco.cli.app import main

    def optimise(*a, **k):
        os.kill(os.getpid(), signal.SIGTERM)      # a scheduler's time-out during the optimisation
        time.sleep(5.0)
        pytest.fail("SIGTERM was not raised")

    monkeypatch.setattr(comparison, "compare_sim_schemes", optimise)
    before = signal.getsignal(signal.SIGTERM)
    out = tmp_path / "cmp.json"
    assert main(["sim", "--scenario", "no_obstacles", "--json", str(out)]) == EXIT_INTERRUPTED
    assert _one_line(capsys.readouterr().err) == "aam sim: interrupted (SIGTERM)"
    assert not out.exists() and signal.getsignal(signal.SIGTERM) is before
