"""The MP4 writer under failure (issue 30, items 4 and 5): ffmpeg dying under a write (a full tmpfs, or killed) is
one VideoWriteError naming the file and ffmpeg's reason, with no temporary left; a signal while the writer starts
leaves none either; the temporaries a killed writer left (its pid dead, or untouched for a day) are removed by the
next writer of the same output, and a live writer's are kept (util.stale)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from aam_mujoco.util import stale
from aam_mujoco.viz import render
from aam_mujoco.viz.render import VideoWriteError, VideoWriter


def _noise(rng, h: int = 360, w: int = 640) -> np.ndarray:
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)      # incompressible: fills a disk fast


def test_ffmpeg_killed_under_a_write_is_one_error_and_no_temporary(tmp_path) -> None:
    path = tmp_path / "v.mp4"
    writer = VideoWriter(path, 64, 48, 10)
    if writer.codec != "h264":
        pytest.skip("no ffmpeg here")
    writer.write(np.zeros((48, 64, 3), np.uint8))
    writer._proc.kill()
    writer._proc.wait()
    with pytest.raises(VideoWriteError) as info:
        for _ in range(200):                      # the pipe's buffer takes a few frames before it breaks
            writer.write(np.zeros((48, 64, 3), np.uint8))
    text = str(info.value)
    assert "\n" not in text and str(path) in text and "ffmpeg exited with code" in text
    assert not list(tmp_path.iterdir())


def test_a_full_disk_under_a_write_names_ffmpegs_reason(tmp_path) -> None:
    folder = tmp_path / "full"
    folder.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(folder)],
                                           capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        rng = np.random.default_rng(0)
        writer = VideoWriter(folder / "v.mp4", 640, 360, 30)
        with pytest.raises(VideoWriteError) as info:
            for _ in range(300):
                writer.write(_noise(rng))
            writer.close()
        left = list(folder.iterdir())
    finally:
        subprocess.run(["umount", str(folder)], check=False)
    text = str(info.value)
    assert "\n" not in text and str(folder / "v.mp4") in text and "No space left on device" in text, text
    assert left == []


def test_an_interrupt_while_the_writer_starts_leaves_no_temporary(tmp_path, monkeypatch) -> None:
    def interrupted() -> str:
        raise KeyboardInterrupt

    monkeypatch.setattr(render, "_ffmpeg_exe", interrupted)
    with pytest.raises(KeyboardInterrupt):
        VideoWriter(tmp_path / "v.mp4", 64, 48, 10)
    assert not list(tmp_path.iterdir())


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid                                # reaped: no process has it (until the pid wraps around)


def test_stale_temporaries_are_removed_by_the_next_writer(tmp_path) -> None:
    old = time.time() - 60.0
    dead = tmp_path / f".v.mp4.abcd1234.{_dead_pid()}.mp4"          # a kill -9'd writer's
    mine = tmp_path / f".v.mp4.live5678.{os.getpid()}.mp4"          # a live writer's (this process)
    unnamed = tmp_path / ".v.mp4.zzzz9999.mp4"                      # no pid: stale only after a day
    ancient = tmp_path / ".v.mp4.yyyy0000.mp4"
    other = tmp_path / f".w.mp4.abcd1234.{_dead_pid()}.mp4"         # another output's
    for p in (dead, mine, unnamed, ancient, other):
        p.write_bytes(b"partial")
        os.utime(p, (old, old))
    os.utime(ancient, (old - stale.STALE_AFTER_S, old - stale.STALE_AFTER_S))
    with VideoWriter(tmp_path / "v.mp4", 64, 48, 10) as writer:
        writer.write(np.zeros((48, 64, 3), np.uint8))
    names = {p.name for p in tmp_path.iterdir()}
    assert names == {"v.mp4", mine.name, unnamed.name, other.name}


def test_a_young_temporary_of_a_dead_pid_is_kept(tmp_path) -> None:
    young = tmp_path / f".r.nc.abcd1234.{_dead_pid()}.nc"
    young.write_bytes(b"x")                        # just made: a writer on another host may share the pid space
    assert stale.clean_stale(tmp_path / "r.nc", ".nc") == []
    os.utime(young, (time.time() - 60.0,) * 2)
    assert stale.clean_stale(tmp_path / "r.nc", ".nc") == [young] and not young.exists()


def test_a_long_names_cut_temporary_is_found_too(tmp_path) -> None:
    import hashlib

    name = "v" * 240 + ".mp4"
    digest = hashlib.sha256(name.encode()).hexdigest()[:8]
    cut = tmp_path / f".{'v' * 200}~{digest}.abcd1234.{_dead_pid()}.mp4"   # util.io's form for a long name
    cut.write_bytes(b"partial")
    os.utime(cut, (time.time() - 60.0,) * 2)
    assert stale.clean_stale(tmp_path / name, ".mp4") == [cut]
