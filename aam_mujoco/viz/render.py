"""Off-screen rendering (EGL; OSMesa fallback) of a world to RGB frames and to MP4 (H.264 through imageio-ffmpeg).

One GL context renders every camera of a frame into its own viewport of one framebuffer, draws the overlay text
there too, and reads the pixels back once. Shadows and multisampling are off: on a CPU (Mesa llvmpipe) that is about
ten times faster and costs little for a scene seen from hundreds of metres.

The chase camera looks at the platoon's centroid from a distance that frames its whole spread
(`chase_distance`), pulled in when an obstacle lies between it and the platoon (`clear_distance`), so it
is never inside one. The corridor wall is drawn in the main view as lines along and around the tube (a camera
inside the translucent tube does not see its faces; the side views see them from outside). Each eVTOL is labelled
in the main view with its index and, when rates are given, its current rate as a small bar (OpenCV, on the
read-back frame); with several stations, the serving station's index beside it and a line to that station's mast in
the station's colour.

Cameras, overlays and the replay of a saved run: docs/videos.md.
"""

from __future__ import annotations

import math
import subprocess
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from aam_mujoco.scenario import Scenario
from aam_mujoco.util.io import place_file, temp_file_for
from aam_mujoco.viz import gl  # noqa: F401  (chooses MUJOCO_GL before mujoco is imported)
from aam_mujoco.viz.labels import STATION_COLOURS, draw_labels
from aam_mujoco.viz.labels import TRAIL_COLOURS as _TRAIL_COLOURS

import mujoco  # noqa: E402  isort: skip

PLATOON_CHASE = "chase"
"""Camera name of the free camera that follows the platoon's centroid from behind and above."""


@dataclass(frozen=True)
class RenderOptions:
    """What a video shows: frame size, rate, cameras (the first is the main view), trails and overlay."""

    width: int = 640
    height: int = 360
    fps: int = 30
    cameras: tuple[str, ...] = (PLATOON_CHASE, "side", "top")
    trail_points: int = 60
    trail_every: int = 5  # frames between two trail points
    trail_width_px: float = 3.0
    chase_distance: float = 160.0
    chase_elevation_deg: float = -28.0
    overlay: bool = True
    inset_every: int = 2  # the side views are redrawn every this many frames (they hold their pixels between)
    fast: bool = True  # coarser tessellation of spheres/capsules (12 slices, 8 stacks): ~3x faster on llvmpipe
    chase_fit: bool = True  # chase distance from the platoon's spread (chase_distance is then the minimum)
    chase_fill: float = 0.5  # fraction of the half view the platoon's bounding sphere may fill
    camera_margin_m: float = 5.0  # the chase camera keeps this far out of every obstacle
    wall_lines: bool = True  # the corridor wall as lines (visible from inside the tube)
    labels: bool = True  # eVTOL index (and rate bar, when rates are given) in the main view

    def __post_init__(self) -> None:
        if self.width < 16 or self.height < 16 or self.width % 2 or self.height % 2:
            raise ValueError(f"render size must be even and at least 16x16 pixels, got {self.width}x{self.height}")
        if self.fps <= 0:
            raise ValueError(f"render fps must be positive, got {self.fps}")
        if not self.cameras:
            raise ValueError("render cameras: at least one camera is needed")
        if not 0.0 < self.chase_fill <= 1.0:
            raise ValueError(f"render chase_fill must be in (0, 1], got {self.chase_fill}")


def render_options(scenario: Scenario) -> RenderOptions:
    """The scenario's [render] table as RenderOptions."""
    cfg = scenario.render
    return RenderOptions(width=cfg.width, height=cfg.height, fps=cfg.fps, cameras=tuple(cfg.cameras))


def parse_size(text: str) -> tuple[int, int]:
    """'WIDTHxHEIGHT' (e.g. '1280x720') as (width, height); ValueError naming the allowed form."""
    parts = str(text).lower().split("x")
    try:
        width, height = (int(p) for p in parts)
    except ValueError:
        raise ValueError(f"video size must be WIDTHxHEIGHT in pixels (e.g. 1280x720), got {text!r}") from None
    if width < 16 or height < 16 or width % 2 or height % 2:
        raise ValueError(f"video size must be even and at least 16x16 pixels, got {text!r}")
    return width, height


def chase_distance(positions: np.ndarray, fovy_deg: float, aspect: float, minimum: float, fill: float = 0.5
                   ) -> float:
    """Distance (m) from the centroid of positions (M,3) at which their bounding sphere fills at most `fill` of the
    smaller half view angle of a camera with vertical field of view fovy_deg and aspect w/h; at least `minimum`."""
    p = np.asarray(positions, dtype=float).reshape(-1, 3)
    spread = float(np.max(np.linalg.norm(p - p.mean(axis=0), axis=1))) if len(p) else 0.0
    half = math.radians(fovy_deg) / 2.0
    half = min(half, math.atan(math.tan(half) * aspect))
    return max(float(minimum), spread / math.sin(fill * half))


def clear_distance(lookat: np.ndarray, direction: np.ndarray, distance: float, centres: np.ndarray,
                   radii: np.ndarray, margin: float = 0.0) -> float:
    """The camera distance along the unit `direction` (from `lookat` towards the camera) shortened so that the
    camera and its line of sight to `lookat` stay out of every sphere (centres (O,3), radii (O,) + margin); a
    `lookat` inside an inflated sphere puts the camera just outside it."""
    u = np.asarray(direction, dtype=float)
    rel = np.asarray(lookat, dtype=float)[None, :] - np.asarray(centres, dtype=float).reshape(-1, 3)
    r = np.asarray(radii, dtype=float).reshape(-1) + margin
    b = rel @ u
    c = np.einsum("ij,ij->i", rel, rel) - r * r
    disc = b * b - c
    d = float(distance)
    for k in np.flatnonzero(disc > 0.0):
        root = math.sqrt(disc[k])
        enter, leave = -b[k] - root, -b[k] + root
        if c[k] <= 0.0:  # the target itself is inside: the camera goes out through the far side
            d = max(d, leave + 1e-6)
        elif 0.0 < enter < d:
            d = enter - 1e-6
    return max(d, 0.0)


@dataclass(frozen=True)
class ViewCamera:
    """The OpenGL camera of one view (from mjv_updateScene) and its viewport size: what projects points."""

    pos: np.ndarray
    forward: np.ndarray
    up: np.ndarray
    center: float
    half_width: float
    bottom: float
    top: float
    near: float
    width: int
    height: int

    @classmethod
    def of(cls, cam: mujoco.MjvGLCamera, width: int, height: int) -> ViewCamera:
        """From a scene's GL camera and the viewport it was drawn into."""
        half = cam.frustum_width or 0.5 * width / height * (cam.frustum_top - cam.frustum_bottom)
        return cls(np.array(cam.pos, dtype=float), np.array(cam.forward, dtype=float), np.array(cam.up, dtype=float),
                   float(cam.frustum_center), float(half), float(cam.frustum_bottom), float(cam.frustum_top),
                   float(cam.frustum_near), int(width), int(height))

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (M,2) (x right, y down, in the viewport) of world points (M,3), and whether each is in
        front of the camera."""
        rel = np.asarray(points, dtype=float).reshape(-1, 3) - self.pos
        right = np.cross(self.forward, self.up)
        depth = rel @ self.forward
        safe = np.where(depth > 1e-9, depth, 1e-9)
        x = (rel @ right) * self.near / safe
        y = (rel @ self.up) * self.near / safe
        u = (x - self.center + self.half_width) / (2.0 * self.half_width) * self.width
        v = (self.top - y) / (self.top - self.bottom) * self.height
        return np.stack([u, v], axis=1), depth > 1e-9


@dataclass
class _Trails:
    """Ring buffer of recent vehicle positions, drawn as fading line strips."""

    capacity: int
    count: int
    points: np.ndarray = field(init=False)
    filled: int = 0
    head: int = 0

    def __post_init__(self) -> None:
        self.points = np.zeros((self.capacity, self.count, 3))

    def push(self, positions: np.ndarray) -> None:
        self.points[self.head] = positions
        self.head = (self.head + 1) % self.capacity
        self.filled = min(self.filled + 1, self.capacity)

    def ordered(self) -> np.ndarray:
        """Stored positions, oldest first: (filled, M, 3)."""
        if self.filled < self.capacity:
            return self.points[: self.filled]
        return np.roll(self.points, -self.head, axis=0)


def corridor_wall_lines(model: mujoco.MjModel, generatrices: int = 8, ring_spacing: float = 150.0,
                        ring_chords: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """(starts, ends) (L,3) of the corridor wall's lines: `generatrices` lines along each tube capsule
    ("corridor/seg*" geoms) and rings every `ring_spacing` m, cut at the ground (z = 0)."""
    starts, ends = [], []
    theta = np.linspace(0.0, 2.0 * np.pi, ring_chords + 1)
    along = np.linspace(0.0, 2.0 * np.pi, generatrices, endpoint=False)
    for g in range(model.ngeom):
        if not (model.geom(g).name or "").startswith("corridor/seg"):
            continue
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, model.geom_quat[g])
        e1, e2, axis = mat.reshape(3, 3).T
        radius, half = model.geom_size[g, 0], model.geom_size[g, 1]
        a = model.geom_pos[g] - half * axis
        for t in along:
            off = radius * (np.cos(t) * e1 + np.sin(t) * e2)
            starts.append(a + off)
            ends.append(a + off + 2.0 * half * axis)
        for s in np.arange(0.0, 2.0 * half + 1e-9, ring_spacing):
            ring = a + s * axis + radius * (np.cos(theta)[:, None] * e1 + np.sin(theta)[:, None] * e2)
            starts += list(ring[:-1])
            ends += list(ring[1:])
    if not starts:
        return np.zeros((0, 3)), np.zeros((0, 3))
    p, q = np.array(starts), np.array(ends)
    keep = (p[:, 2] > 0.0) | (q[:, 2] > 0.0)
    p, q = p[keep], q[keep]
    for x, y in ((p, q), (q, p)):  # move an end below ground up to z = 0 along its line
        low = x[:, 2] < 0.0
        f = x[low, 2] / (x[low, 2] - y[low, 2])
        x[low] = x[low] + f[:, None] * (y[low] - x[low])
    return p, q


def _layout(width: int, height: int, n_views: int) -> list[tuple[int, int, int, int]]:
    """Viewports (left, bottom, w, h) in GL coordinates: the main view on the left, the others stacked right."""
    if n_views == 1:
        return [(0, 0, width, height)]
    side_w = (width // 3) & ~1
    main_w = width - side_w
    rows = n_views - 1
    row_h = height // rows
    views = [(0, 0, main_w, height)]
    for i in range(rows):
        top = height - (i + 1) * row_h
        h = row_h if i < rows - 1 else height - (rows - 1) * row_h
        views.append((main_w, top if i < rows - 1 else 0, side_w, h))
    return views


class Renderer:
    """Renders frames of one world (model, data) from several cameras into one off-screen RGB image."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, options: RenderOptions = RenderOptions(),
                 vehicle_body_ids: Sequence[int] = ()) -> None:
        self.model = model
        self.data = data
        self.options = options
        self._vehicle_bodies = np.asarray(vehicle_body_ids, dtype=int)
        if options.width > model.vis.global_.offwidth or options.height > model.vis.global_.offheight:
            model.vis.global_.offwidth = max(options.width, model.vis.global_.offwidth)
            model.vis.global_.offheight = max(options.height, model.vis.global_.offheight)
        model.vis.quality.offsamples = 0
        if options.fast:  # tessellation dominates the cost of the many small vehicle geoms on a CPU rasteriser
            model.vis.quality.numslices = min(model.vis.quality.numslices, 12)
            model.vis.quality.numstacks = min(model.vis.quality.numstacks, 8)
        self._gl = mujoco.GLContext(options.width, options.height)
        self._gl.make_current()
        self._scene = mujoco.MjvScene(model, maxgeom=max(2000, model.ngeom + 2000))
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 1
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._option = mujoco.MjvOption()
        self._perturb = mujoco.MjvPerturb()
        self._cameras = [self._make_camera(name) for name in options.cameras]
        self._views = [mujoco.MjrRect(*v) for v in _layout(options.width, options.height, len(self._cameras))]
        self._full = mujoco.MjrRect(0, 0, options.width, options.height)
        self._rgb = np.empty((options.height, options.width, 3), dtype=np.uint8)
        self._trails = _Trails(max(2, options.trail_points), len(self._vehicle_bodies)) \
            if len(self._vehicle_bodies) else None
        self._frame = 0
        self._chase_heading = None
        sphere = model.geom_type == mujoco.mjtGeom.mjGEOM_SPHERE
        self._obstacle_geoms = np.flatnonzero(sphere & (model.body_mocapid[model.geom_bodyid] >= 0))
        self._wall = corridor_wall_lines(model) if options.wall_lines else (np.zeros((0, 3)), np.zeros((0, 3)))
        self.main_view: ViewCamera | None = None  # the main view's camera of the last frame (projects labels)

    def _make_camera(self, name: str) -> mujoco.MjvCamera:
        camera = mujoco.MjvCamera()
        if name == PLATOON_CHASE:
            camera.type = mujoco.mjtCamera.mjCAMERA_FREE
            camera.distance = self.options.chase_distance
            camera.elevation = self.options.chase_elevation_deg
            return camera
        cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if cam_id < 0:
            known = [self.model.camera(i).name for i in range(self.model.ncam)]
            raise ValueError(f"render camera {name!r} does not exist; allowed: {[PLATOON_CHASE, *known]}")
        camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        camera.fixedcamid = cam_id
        return camera

    def _update_chase(self, camera: mujoco.MjvCamera) -> None:
        if not len(self._vehicle_bodies):
            return
        pos = self.data.xpos[self._vehicle_bodies]
        vel = self.data.cvel[self._vehicle_bodies, 3:6]
        centroid = pos.mean(axis=0)
        camera.lookat[:] = centroid
        v = vel.mean(axis=0)
        if np.hypot(v[0], v[1]) > 1.0:
            heading = np.degrees(np.arctan2(v[1], v[0]))
            if self._chase_heading is None:
                self._chase_heading = heading
            else:  # low-pass the heading so the view does not shake with the platoon's jitter
                delta = (heading - self._chase_heading + 180.0) % 360.0 - 180.0
                self._chase_heading += 0.1 * delta
        camera.azimuth = self._chase_heading if self._chase_heading is not None else 0.0
        opts = self.options
        distance = opts.chase_distance
        if opts.chase_fit:
            main = self._views[0]
            distance = chase_distance(pos, self.model.vis.global_.fovy, main.width / main.height,
                                      opts.chase_distance, opts.chase_fill)
        camera.distance = self.chase_clearance(centroid, camera.azimuth, camera.elevation, distance)

    def chase_clearance(self, lookat: np.ndarray, azimuth: float, elevation: float, distance: float) -> float:
        """`distance` shortened so that the chase camera (at azimuth, elevation in degrees) and its line of sight stay
        out of every present obstacle (sphere + camera_margin_m)."""
        g = self._obstacle_geoms
        if not g.size:
            return distance
        shown = self.model.geom_rgba[g, 3] > 0.0  # not yet appeared: transparent
        az, el = np.radians(azimuth), np.radians(elevation)
        forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        return clear_distance(lookat, -forward, distance, self.data.geom_xpos[g[shown]],
                              self.model.geom_size[g[shown], 0], self.options.camera_margin_m)

    def _add_wall(self) -> None:
        starts, ends = self._wall
        scene = self._scene
        rgba = np.array([0.30, 0.72, 1.0, 0.55], dtype=np.float32)
        identity = np.eye(3).ravel()
        zeros = np.zeros(3)
        for a, b in zip(starts, ends, strict=True):
            if scene.ngeom >= scene.maxgeom:
                return
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, zeros, zeros, identity, rgba)
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, 1.5, a, b)
            scene.ngeom += 1

    def _add_trails(self) -> None:
        if self._trails is None or self._trails.filled < 2:
            return
        pts = self._trails.ordered()
        n_seg = pts.shape[0] - 1
        scene = self._scene
        fade = np.linspace(0.05, 0.9, n_seg, dtype=np.float32)
        identity = np.eye(3).ravel()
        zeros = np.zeros(3)
        for m in range(pts.shape[1]):
            colour = _TRAIL_COLOURS[m % len(_TRAIL_COLOURS)]
            for i in range(n_seg):
                if scene.ngeom >= scene.maxgeom:
                    return
                geom = scene.geoms[scene.ngeom]
                rgba = np.array([colour[0], colour[1], colour[2], fade[i]], dtype=np.float32)
                mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, zeros, zeros, identity, rgba)
                mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, self.options.trail_width_px, pts[i, m],
                                     pts[i + 1, m])
                scene.ngeom += 1

    def _station_tops(self) -> np.ndarray:
        """(S, 3) the beacons of the stations in the scene ("station/beacon", "station1/beacon", ...)."""
        out = []
        for name in ("station", *(f"station{i}" for i in range(1, self.model.ngeom))):
            g = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"{name}/beacon")
            if g < 0:
                break
            out.append(self.model.geom_pos[g].copy())
        return np.asarray(out).reshape(-1, 3)

    def _add_serving_lines(self, serving: np.ndarray | None) -> None:
        """A line from each eVTOL to the mast of its serving station, in the station's colour."""
        tops = self._station_tops() if serving is not None else np.zeros((0, 3))
        scene, identity, zeros = self._scene, np.eye(3).ravel(), np.zeros(3)
        for m, k in enumerate([] if serving is None or not len(tops) else serving):
            if scene.ngeom >= scene.maxgeom or not 0 <= int(k) < len(tops):
                continue
            c = STATION_COLOURS[int(k) % len(STATION_COLOURS)]
            geom = scene.geoms[scene.ngeom]
            rgba = np.array([c[0], c[1], c[2], 0.6], dtype=np.float32)
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, zeros, zeros, identity, rgba)
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, 1.5, tops[int(k)],
                                 self.data.xpos[self._vehicle_bodies[m]])
            scene.ngeom += 1

    def render(self, overlay: Iterable[tuple[str, str]] = (), rates: np.ndarray | None = None,
               rate_scale: float | None = None, serving: np.ndarray | None = None) -> np.ndarray:
        """The current state as an (H, W, 3) uint8 image; `overlay` is (label, value) pairs for the top-left box,
        `rates` (M,) the eVTOLs' current rates (bit/s/Hz) drawn as bars of length rate / rate_scale by their labels,
        `serving` (M,) each eVTOL's serving station (several stations: a line to it and its index by the label)."""
        self._gl.make_current()
        if self._trails is not None and self._frame % max(1, self.options.trail_every) == 0:
            self._trails.push(self.data.xpos[self._vehicle_bodies])
        self._frame += 1
        lines = list(overlay)
        for i, (camera, rect) in enumerate(zip(self._cameras, self._views, strict=True)):
            if i > 0 and (self._frame - 1) % max(1, self.options.inset_every) and self._frame > 1:
                continue
            if camera.type == mujoco.mjtCamera.mjCAMERA_FREE:
                self._update_chase(camera)
            if i == 0:  # the geoms once per frame; the other views only move the camera
                mujoco.mjv_updateScene(self.model, self.data, self._option, self._perturb, camera,
                                       mujoco.mjtCatBit.mjCAT_ALL, self._scene)
                self._add_trails()
                self._add_serving_lines(serving)
                base = self._scene.ngeom
                self._add_wall()
            else:
                mujoco.mjv_updateCamera(self.model, self.data, camera, self._scene)
            mujoco.mjr_render(rect, self._scene, self._context)
            if i == 0:
                self.main_view = ViewCamera.of(self._scene.camera[0], rect.width, rect.height)
                self._scene.ngeom = base  # the wall lines in the main view only (the insets see the tube outside)
        if lines and self.options.overlay:
            left = "\n".join(k for k, _ in lines)
            right = "\n".join(v for _, v in lines)
            mujoco.mjr_overlay(mujoco.mjtFont.mjFONT_NORMAL, mujoco.mjtGridPos.mjGRID_TOPLEFT, self._views[0],
                               left, right, self._context)
        mujoco.mjr_readPixels(self._rgb, None, self._full, self._context)
        image = np.flipud(self._rgb).copy()
        if self.options.labels and len(self._vehicle_bodies) and self.main_view is not None:
            pixels, visible = self.main_view.project(self.data.xpos[self._vehicle_bodies])
            main = self._views[0]
            draw_labels(image, pixels, visible, rates, rate_scale, width=main.width, serving=serving)
        return image

    def close(self) -> None:
        """Frees the GL resources."""
        if self._context is not None:
            self._context.free()
            self._context = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _ffmpeg_exe() -> str | None:
    """The bundled ffmpeg binary when it runs here, else None."""
    try:
        import imageio_ffmpeg

        exe = imageio_ffmpeg.get_ffmpeg_exe()
        subprocess.run([exe, "-version"], check=True, capture_output=True, timeout=20)
        return exe
    except Exception:  # any failure to find or run the binary means: fall back
        return None


class VideoWriteError(OSError):
    """The MP4 could not be written (ffmpeg stopped: a full disk, an I/O error): names the file and ffmpeg's reason."""


class VideoAbandoned(UserWarning):
    """Warned by a flight whose video could not be written (VideoWriteError's text): the flight went on without it."""


class VideoWriter:
    """Writes RGB frames to an MP4 atomically: H.264/yuv420p through ffmpeg, else OpenCV's mp4v with a warning.
    A failed write raises VideoWriteError (one line: the file and ffmpeg's reason) and leaves no temporary; the
    temporaries a killed writer left beside the output are removed first (util.stale)."""

    def __init__(self, path: str | Path, width: int, height: int, fps: int) -> None:
        self.path = Path(path)
        self.width, self.height, self.fps = width, height, fps
        self._tmp = temp_file_for(self.path, suffix=".mp4")  # refuses a folder, a FIFO, a dangling link
        self.frames = 0
        self.codec = "h264"
        self._proc: subprocess.Popen | None = None
        self._cv = None
        try:
            self._start(width, height, fps)
        except BaseException:  # a signal (KeyboardInterrupt) or a failed start: no temporary left behind
            self.abort()
            raise

    def _start(self, width: int, height: int, fps: int) -> None:
        exe = _ffmpeg_exe()
        if exe is not None:
            cmd = [exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}",
                   "-r", str(fps), "-i", "-", "-an", "-c:v", "libx264", "-preset", "veryfast", "-crf", "23",
                   "-pix_fmt", "yuv420p", "-movflags", "+faststart", str(self._tmp)]
            self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
        else:
            import cv2

            warnings.warn("ffmpeg (imageio-ffmpeg) cannot run here: writing MP4 with OpenCV's mp4v codec, which web "
                          "browsers may not play", RuntimeWarning, stacklevel=3)
            self.codec = "mp4v"
            self._cv = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))

    def _failed(self, err: BaseException | None = None) -> VideoWriteError:
        """Stops ffmpeg, drops the temporary and returns the error naming the file and ffmpeg's last stderr line."""
        reason = ""
        if self._proc is not None:
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            text = self._proc.stderr.read().decode(errors="replace") if self._proc.stderr else ""
            lines = [line.strip() for line in text.splitlines() if line.strip()]
            reason = lines[-1] if lines else f"ffmpeg exited with code {self._proc.returncode}"
            self._proc = None
        if err is not None and not reason:
            reason = getattr(err, "strerror", None) or str(err)
        self.abort()
        return VideoWriteError(f"{self.path}: the video could not be written ({reason})")

    def write(self, frame: np.ndarray) -> None:
        """Appends one (H, W, 3) uint8 RGB frame; VideoWriteError when ffmpeg stopped (the file is abandoned)."""
        if frame.shape != (self.height, self.width, 3) or frame.dtype != np.uint8:
            raise ValueError(f"frame must be ({self.height}, {self.width}, 3) uint8, got {frame.shape} {frame.dtype}")
        if self._proc is not None:
            assert self._proc.stdin is not None
            try:
                self._proc.stdin.write(np.ascontiguousarray(frame).tobytes())
            except OSError as err:  # BrokenPipeError: ffmpeg died (its reason is on its stderr)
                raise self._failed(err) from None
        elif self._cv is not None:
            self._cv.write(np.ascontiguousarray(frame[:, :, ::-1]))
        else:
            raise VideoWriteError(f"{self.path}: the video writer is closed")
        self.frames += 1

    def close(self) -> Path:
        """Finishes the file and moves it into place; returns its path. VideoWriteError when it cannot be written."""
        if self._proc is not None:
            assert self._proc.stdin is not None
            try:
                self._proc.stdin.close()
            except OSError as err:
                raise self._failed(err) from None
            if self._proc.wait() != 0:
                raise self._failed()
            self._proc.stderr.close()
            self._proc = None
        elif self._cv is not None:
            self._cv.release()
            self._cv = None
        try:
            place_file(self._tmp, self.path)  # at a symlink's target; through a character device
        except OSError as err:
            raise VideoWriteError(f"{self.path}: the video could not be written ({err.strerror or err})") from None
        return self.path

    def abort(self) -> None:
        """Drops the partial file."""
        if self._proc is not None:
            self._proc.kill()
            self._proc.wait()
            self._proc = None
        if self._cv is not None:
            self._cv.release()
            self._cv = None
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
