"""Off-screen rendering and the MP4 writer: a 2-second clip has the expected frame count and size, H.264 frames
that are not blank, and a failed run leaves no partial file; the chase camera frames the platoon's spread and stays
out of the obstacles (geometry), labels and the corridor wall are drawn, a video size is parsed."""

from __future__ import annotations

import subprocess

import imageio_ffmpeg
import numpy as np
import pytest

from aam_mujoco.flight.runner import run
from aam_mujoco.flight.step import Flight
from aam_mujoco.scenario import load
from aam_mujoco.viz.render import (
    Renderer,
    RenderOptions,
    VideoWriter,
    _layout,
    chase_distance,
    clear_distance,
    corridor_wall_lines,
    parse_size,
)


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


# ------------------------------------------------------------------------------------------------- chase camera
def test_chase_distance_grows_with_spread_and_frames_the_platoon() -> None:
    fovy, aspect, fill = 45.0, 16 / 9 * 2 / 3, 0.5
    distances = []
    for spread in (0.0, 10.0, 50.0, 200.0, 1000.0):
        pos = np.array([[0.0, -spread, 100.0], [0.0, 0.0, 100.0], [0.0, spread, 100.0]])
        d = chase_distance(pos, fovy, aspect, minimum=160.0, fill=fill)
        distances.append(d)
        half = min(np.radians(fovy) / 2, np.arctan(np.tan(np.radians(fovy) / 2) * aspect))
        assert d >= 160.0
        assert np.arcsin(min(1.0, spread / d)) <= fill * half + 1e-12  # the bounding sphere fits in the view
    assert distances[0] == distances[1] == 160.0  # a tight platoon: the minimum
    assert all(b > a for a, b in zip(distances[1:], distances[2:], strict=False))


def _segment_clearance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Distance from point c to the segment ab."""
    t = np.clip(np.dot(c - a, b - a) / max(np.dot(b - a, b - a), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(a + t * (b - a) - c))


def test_chase_camera_is_never_inside_an_obstacle_geometry() -> None:
    rng = np.random.default_rng(7)
    for _ in range(300):
        centres = rng.uniform(-200, 200, (4, 3))
        radii = rng.uniform(10, 80, 4)
        lookat = rng.uniform(-200, 200, 3)
        if np.any(np.linalg.norm(centres - lookat, axis=1) <= radii + 5.0):
            continue  # the target outside every inflated sphere (the platoon is not inside an obstacle)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        d = clear_distance(lookat, u, 300.0, centres, radii, margin=5.0)
        cam = lookat + d * u
        assert 0.0 <= d <= 300.0
        for c, r in zip(centres, radii, strict=True):
            assert np.linalg.norm(cam - c) >= r + 5.0 - 1e-6
            assert _segment_clearance(lookat, cam, c) >= r + 5.0 - 1e-6  # nothing hides the platoon
    # a sphere straight behind the target: the camera stops just in front of it
    d = clear_distance(np.zeros(3), np.array([1.0, 0.0, 0.0]), 300.0, np.array([[100.0, 0.0, 0.0]]),
                       np.array([50.0]), margin=5.0)
    assert d == pytest.approx(45.0, abs=1e-5)


def test_renderer_pulls_the_chase_camera_out_of_an_obstacle() -> None:
    flight = Flight(load("three_obstacles"))
    world = flight.world
    centre = np.array([-400.0, 0.0, 100.0])
    # the platoon 100 m past the obstacle, flying +x: the default chase camera (160 m back, 28 deg up) would sit
    # inside the 50 m sphere's neighbourhood or see the platoon through it
    q = centre + np.array([[100.0, -30.0, -20.0], [100.0, 0.0, -20.0], [100.0, 30.0, -20.0]])
    world.set_vehicle_states(q, np.tile([33.0, 0.0, 0.0], (3, 1)))
    opts = RenderOptions(width=160, height=90, cameras=("chase",))
    with Renderer(world.model, world.data, opts, world.vehicle_body_ids) as renderer:
        renderer.render()
        cam = renderer.main_view.pos
    lookat = q.mean(axis=0)
    for k in range(len(load("three_obstacles").obstacles)):
        c, r = world.obstacle_positions[k], world.obstacle_radii[k]
        assert np.linalg.norm(cam - c) >= r + opts.camera_margin_m - 1e-3
        assert _segment_clearance(lookat, cam, c) >= r + opts.camera_margin_m - 1e-3
    assert np.linalg.norm(cam - lookat) < 160.0  # it was pulled in


# ------------------------------------------------------------------------------------------------- labels, wall
def test_labels_are_drawn_where_the_evtols_are() -> None:
    flight = Flight(load("no_obstacles"))
    world = flight.world
    frames, views = {}, {}
    for labels in (False, True):
        opts = RenderOptions(width=320, height=180, labels=labels)
        with Renderer(world.model, world.data, opts, world.vehicle_body_ids) as renderer:
            frames[labels] = renderer.render(rates=np.array([1.0, 2.0, 0.5])).astype(int)
            views[labels] = renderer.main_view
    changed = np.abs(frames[True] - frames[False]).max(axis=2) > 40
    pixels, visible = views[True].project(world.positions)
    assert visible.all()
    for u, v in pixels:  # the label box: right of and above the eVTOL, the bar below the text
        box = changed[max(0, int(v) - 20): int(v) + 12, int(u): int(u) + 50]
        assert box.sum() >= 20
    main_w = _layout(320, 180, 3)[0][2]
    assert not changed[:, main_w:].any()  # only the main view carries labels
    assert changed.sum() < 0.1 * changed.size


def test_corridor_wall_is_drawn_above_ground_and_seen_from_the_chase_view() -> None:
    flight = Flight(load("no_obstacles"))
    world = flight.world
    starts, ends = corridor_wall_lines(world.model)
    assert len(starts) > 50 and (starts[:, 2] >= -1e-9).all() and (ends[:, 2] >= -1e-9).all()
    frames = {}
    for wall in (False, True):
        opts = RenderOptions(width=320, height=180, cameras=("chase",), wall_lines=wall, labels=False)
        with Renderer(world.model, world.data, opts, world.vehicle_body_ids) as renderer:
            frames[wall] = renderer.render().astype(int)
    assert (np.abs(frames[True] - frames[False]).max(axis=2) > 30).mean() > 0.005


def test_parse_size() -> None:
    assert parse_size("1280x720") == (1280, 720)
    for bad in ("1280", "12x720", "axb", "1281x720"):
        with pytest.raises(ValueError, match="video size"):
            parse_size(bad)
