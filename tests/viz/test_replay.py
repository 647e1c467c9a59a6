"""`aam render RECORD`: a flight record replayed (mj_forward only, recorded attitudes) gives the live video's frames
at the same times, its frame count and duration; --video-size is honoured; a run JSON, a bad record or a bad output
is refused with one line."""

from __future__ import annotations

import json
import subprocess

import imageio_ffmpeg
import numpy as np
import pytest

from aam_mujoco.cli.app import main as aam
from aam_mujoco.flight.runner import run
from aam_mujoco.scenario import load
from aam_mujoco.viz.render import render_options
from aam_mujoco.viz.replay import commanded_rotations, frame_steps, read_recording, replay_video


def _decode(path, width: int, height: int) -> np.ndarray:
    exe = imageio_ffmpeg.get_ffmpeg_exe()
    raw = subprocess.run([exe, "-loglevel", "error", "-i", str(path), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
                         capture_output=True, check=True).stdout
    return np.frombuffer(raw, dtype=np.uint8).reshape(-1, height, width, 3)


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """A one-slot run of no_obstacles with its live video, its record, a physics-rate record and its JSON."""
    folder = tmp_path_factory.mktemp("replay")
    result = run(load("no_obstacles"), slots=1, comm=False, video=folder / "live.mp4")
    result.write_record(folder / "run.nc")
    result.write_json(folder / "run.json")
    run(load("no_obstacles"), slots=1, comm=False, record_rate="physics").write_record(folder / "fine.nc")
    return folder, result


def test_replay_matches_the_live_frames_with_the_recorded_attitudes(flown, tmp_path) -> None:
    folder, result = flown
    scenario = load("no_obstacles")
    opts = render_options(scenario)
    rec = read_recording(folder / "run.nc")
    np.testing.assert_allclose(rec.quaternions, result.attitudes, rtol=2**-23)     # float32 in the record
    frames = replay_video(scenario, rec, tmp_path / "replay.mp4", opts)
    live = _decode(folder / "live.mp4", opts.width, opts.height).astype(int)
    again = _decode(tmp_path / "replay.mp4", opts.width, opts.height).astype(int)
    assert frames == again.shape[0] == live.shape[0]
    assert abs(frames / opts.fps - result.times[-1] / scenario.render.speed) <= 1.0 / opts.fps  # duration
    diff = np.abs(again - live)
    assert diff.mean() < 0.5  # the same scene, camera and attitudes: only the encoder's rounding differs
    assert (diff.max(axis=3) > 40).mean() < 0.001
    fine = read_recording(folder / "fine.nc")                  # a physics-rate record: read at the guidance rate
    np.testing.assert_array_equal(fine.positions, rec.positions)
    np.testing.assert_array_equal(fine.times, rec.times)


def test_commanded_rotations_are_proper_and_tilt_with_the_acceleration() -> None:
    acc = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, -2.0, 1.0]])
    tangent = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]]) / [[1], [1], [np.sqrt(2)]]
    rot = commanded_rotations(acc, tangent, 9.81)
    for r, a in zip(rot, acc, strict=True):
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        thrust = a + [0, 0, 9.81]
        np.testing.assert_allclose(r[:, 2], thrust / np.linalg.norm(thrust), atol=1e-12)
    np.testing.assert_allclose(rot[0], np.eye(3), atol=1e-12)  # hover heading +x: level, identity
    assert list(frame_steps(10, 3)) == [0, 3, 6, 9]


def test_aam_render_honours_the_size_and_refuses_bad_input(flown, tmp_path, capsys) -> None:
    folder, _ = flown
    out = tmp_path / "small.mp4"
    assert aam(["render", str(folder / "run.nc"), "--video", str(out), "--video-size", "320x180"]) == 0
    frames = _decode(out, 320, 180)
    assert frames.shape[0] == _decode(folder / "live.mp4", 640, 360).shape[0]
    assert all(f.std() > 5.0 for f in frames)
    capsys.readouterr()
    for json_file in (folder / "run.json", _schema_1(tmp_path / "old.json")):
        assert aam(["render", str(json_file), "--video", str(tmp_path / "x.mp4")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "re-run" in err[0] and "--record" in err[0] and json_file.name in err[0]
    assert aam(["render", str(folder / "run.nc"), "--video", str(tmp_path)]) == 2  # a folder: refused first
    assert aam(["render", str(folder / "run.nc"), "--video", str(out), "--video-size", "100"]) == 2
    assert "--video-size" in capsys.readouterr().err
    data = (folder / "run.nc").read_bytes()
    (tmp_path / "cut.nc").write_bytes(data[: len(data) // 3])
    assert aam(["render", str(tmp_path / "cut.nc"), "--video", str(tmp_path / "y.mp4")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "truncated" in err[0] and "cut.nc" in err[0]
    assert not (tmp_path / "x.mp4").exists() and not (tmp_path / "y.mp4").exists()


def _schema_1(path):
    """A schema-1 run JSON with its series (what `aam run --json` wrote before the record)."""
    path.write_text(json.dumps({"schema_version": 1, "scenario": "no_obstacles", "seed": 0,
                                "step_series": {"times": [0.05], "positions": [[[0.0, 0.0, 100.0]] * 3]}}))
    return path


def test_aam_run_video_size_and_rate_bars(tmp_path, capsys) -> None:
    """`aam run --video-size` sets the live video's frame size; a bad size is refused before anything flies."""
    out = tmp_path / "run.mp4"
    assert aam(["run", "no_obstacles", "--slots", "1", "--quiet", "--video", str(out), "--video-size",
                "320x180"]) == 0
    frames = _decode(out, 320, 180)
    assert frames.shape[0] > 0 and frames[0].std() > 5.0
    capsys.readouterr()
    assert aam(["run", "no_obstacles", "--slots", "1", "--video", str(tmp_path / "b.mp4"), "--video-size",
                "33x7"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--video-size" in err[0] and not (tmp_path / "b.mp4").exists()
