"""Off-screen rendering and the MP4 writer: a 2-second clip has the expected frame count and size, H.264 frames
that are not blank, and a failed run leaves no partial file."""

from __future__ import annotations

import subprocess

import imageio_ffmpeg
import numpy as np
import pytest

from aam_mujoco.flight import Flight
from aam_mujoco.render import Renderer, RenderOptions, VideoWriter, _layout
from aam_mujoco.runner import run
from aam_mujoco.scenario import load


def _probe(path) -> str:
    exe = imageio_ffmpeg.get_ffmpeg_exe()
    return subprocess.run([exe, "-hide_banner", "-i", str(path)], capture_output=True, text=True).stderr


def _decode(path, width: int, height: int) -> np.ndarray:
    exe = imageio_ffmpeg.get_ffmpeg_exe()
    raw = subprocess.run([exe, "-loglevel", "error", "-i", str(path), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
                         capture_output=True, check=True).stdout
    return np.frombuffer(raw, dtype=np.uint8).reshape(-1, height, width, 3)


def test_two_second_clip_has_expected_frames_and_size(tmp_path) -> None:
    scenario = load("three_obstacles")
    opts = RenderOptions(width=320, height=180, fps=30)
    flight = Flight(scenario)
    path = tmp_path / "clip.mp4"
    with Renderer(flight.world.model, flight.world.data, opts, flight.world.vehicle_body_ids) as renderer, \
            VideoWriter(path, opts.width, opts.height, opts.fps) as writer:
        for _ in range(2 * opts.fps):  # a real-time clip: one frame every 1/fps of simulated time
            flight.world.step(round(1.0 / opts.fps / flight.world.timestep))
            writer.write(renderer.render([("t", f"{flight.time:.2f}")]))
    info = _probe(path)
    assert "h264" in info and "yuv420p" in info and "320x180" in info
    frames = _decode(path, 320, 180)
    assert frames.shape[0] == 2 * opts.fps
    assert all(f.std() > 5.0 for f in frames)  # not blank
    # the three views differ: main (chase), side and top
    views = _layout(320, 180, 3)
    crops = [frames[-1][180 - (b + h): 180 - b, x: x + w] for x, b, w, h in views]
    assert len({round(float(c.mean()), 1) for c in crops}) == 3


def test_runner_writes_video_and_frames_follow_render_speed(tmp_path) -> None:
    scenario = load("no_obstacles")
    path = tmp_path / "run.mp4"
    result = run(scenario, slots=1, comm=False, video=path)
    opts = scenario.render
    frames = _decode(path, opts.width, opts.height)
    expected = round(result.times[-1] / opts.speed * opts.fps)
    assert abs(frames.shape[0] - expected) <= 1
    assert oct(path.stat().st_mode & 0o777) == "0o644"


def test_failed_write_leaves_no_file(tmp_path) -> None:
    path = tmp_path / "broken.mp4"
    with pytest.raises(ValueError, match="frame must be"):
        with VideoWriter(path, 64, 48, 10) as writer:
            writer.write(np.zeros((48, 64, 3), np.uint8))
            writer.write(np.zeros((10, 10, 3), np.uint8))
    assert not path.exists()
    assert not list(tmp_path.iterdir())


def test_unknown_camera_lists_the_allowed_ones() -> None:
    flight = Flight(load("no_obstacles"))
    with pytest.raises(ValueError, match="allowed"):
        Renderer(flight.world.model, flight.world.data, RenderOptions(cameras=("nope",)))


def test_bad_render_options() -> None:
    with pytest.raises(ValueError, match="even"):
        RenderOptions(width=641)
    with pytest.raises(ValueError, match="fps"):
        RenderOptions(fps=0)
