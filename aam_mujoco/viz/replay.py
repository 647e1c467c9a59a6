"""Replaying a saved run into an MP4 without flying it again (`aam render RESULT.json --video OUT.mp4`).

The JSON that `aam run --json` writes holds the guidance-rate series (``step_series``: times, positions,
velocities, commanded accelerations) and the per-slot rates. Each frame sets the recorded state into the scenario's
MuJoCo model (the obstacles posed for the frame's time, then the vehicles; ``mj_forward`` only, no stepping) and
renders it with `render.Renderer`, at the same guidance steps as the live video (one frame every
``round(speed / fps / guidance_dt)`` steps) and with the same overlay, plus each eVTOL's rate bar.

The attitudes are the recorded quaternions when the JSON has them (``step_series.quaternions``, (T, M, 4)); otherwise
they are rebuilt as the thrust controller commands them: body z along the commanded acceleration plus gravity,
heading along the corridor tangent at the closest centreline point. The vehicles are then tilted as commanded
rather than as flown (a lag of a few degrees at most), which a chase view from hundreds of metres barely shows.

Guide: docs/videos.md.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aam_mujoco.physics.scenario_world import entry_states, world_spec
from aam_mujoco.physics.world import build
from aam_mujoco.scenario import Scenario
from aam_mujoco.viz.render import Renderer, RenderOptions, VideoWriter, render_options

__all__ = ["Recording", "ReplayError", "commanded_rotations", "frame_steps", "read_recording", "replay_video"]


class ReplayError(ValueError):
    """A result file that cannot be replayed: one line naming the file and what is missing."""


@dataclass(frozen=True)
class Recording:
    """The series of a saved run that a replay needs."""

    scenario: str
    seed: int
    times: np.ndarray  # (T,)
    positions: np.ndarray  # (T, M, 3)
    velocities: np.ndarray  # (T, M, 3)
    accelerations: np.ndarray  # (T, M, 3) commanded
    quaternions: np.ndarray | None  # (T, M, 4) when recorded
    rates: np.ndarray | None  # (N, M) bit/s/Hz

    @property
    def count(self) -> int:
        """Number of eVTOLs."""
        return int(self.positions.shape[1])


def _array(path: Path, series: dict, key: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """series[key] as a float array of `shape` (None: any length), or ReplayError naming the field."""
    try:
        a = np.asarray(series[key], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise ReplayError(f"{path}: step_series.{key} is missing or not numeric") from None
    if a.ndim != len(shape) or any(n is not None and a.shape[i] != n for i, n in enumerate(shape)) \
            or not np.all(np.isfinite(a)):
        raise ReplayError(f"{path}: step_series.{key} must be a finite array of shape "
                          f"{tuple('T' if n is None else n for n in shape)}, got {a.shape}")
    return a


def read_recording(path: str | Path) -> Recording:
    """The series of a result JSON written by `aam run --json`; ReplayError when it has none (``--no-series``)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise ReplayError(f"{path}: not a readable result JSON ({type(err).__name__})") from None
    series = data.get("step_series") if isinstance(data, dict) else None
    if not isinstance(series, dict) or not series.get("times"):
        raise ReplayError(f"{path}: the result has no series (written with --no-series?); rerun `aam run ... --json` "
                          f"without --no-series to render it")
    times = _array(path, series, "times", (None,))
    t = len(times)
    pos = _array(path, series, "positions", (t, None, 3))
    m = pos.shape[1]
    vel = _array(path, series, "velocities", (t, m, 3))
    acc = _array(path, series, "accelerations", (t, m, 3))
    quat = _array(path, series, "quaternions", (t, m, 4)) if "quaternions" in series else None
    rates = (data.get("slot_series") or {}).get("rates")
    rates = None if rates is None else np.asarray(rates, dtype=float).reshape(-1, m)
    return Recording(str(data.get("scenario", "")), int(data.get("seed", 0)), times, pos, vel, acc, quat, rates)


def commanded_rotations(accelerations: np.ndarray, tangents: np.ndarray, gravity: float) -> np.ndarray:
    """Rotation matrices (M,3,3) of the thrust controller's desired attitude: body z along a + g e_z, body x the
    horizontal heading of `tangents` (M,3) projected onto the plane normal to body z."""
    thrust = np.asarray(accelerations, dtype=float) + np.array([0.0, 0.0, gravity])
    b3 = thrust / np.linalg.norm(thrust, axis=1, keepdims=True)
    yaw = np.arctan2(tangents[:, 1], tangents[:, 0])
    heading = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
    b2 = np.cross(b3, heading)
    b2 /= np.linalg.norm(b2, axis=1, keepdims=True)
    b1 = np.cross(b2, b3)
    return np.stack([b1, b2, b3], axis=2)


def _quat_to_rot(q: np.ndarray) -> np.ndarray:
    """(M,4) unit quaternions (w, x, y, z) to (M,3,3) rotation matrices."""
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1)], axis=1)


def frame_steps(steps: int, every: int) -> np.ndarray:
    """The guidance-step indices the live video draws: 0, every, 2 every, ... < steps."""
    return np.arange(0, int(steps), max(1, int(every)))


def replay_video(scenario: Scenario, rec: Recording, path: str | Path, options: RenderOptions | None = None) -> int:
    """Renders the recording into an MP4 at `path` (written atomically); returns the number of frames."""
    if rec.count != scenario.platoon.count:
        raise ReplayError(f"the result has {rec.count} eVTOLs but scenario {scenario.name!r} has "
                          f"{scenario.platoon.count} (platoon.count); give the scenario it was flown with")
    opts = options or render_options(scenario)
    corridor = scenario.build_corridor()
    entries, velocities, yaws = entry_states(scenario, np.random.default_rng(rec.seed))
    world = build(world_spec(scenario, entries, velocities, yaws, corridor=corridor))
    guidance_dt, per_slot = scenario.time.guidance_step_s, scenario.time.guidance_per_slot
    every = max(1, round(scenario.render.speed / opts.fps / guidance_dt))
    gravity = float(-world.model.opt.gravity[2])
    scale = float(np.max(rec.rates)) if rec.rates is not None and rec.rates.size else None
    slots = scenario.time.slots
    with Renderer(world.model, world.data, opts, world.vehicle_body_ids) as renderer, \
            VideoWriter(path, opts.width, opts.height, opts.fps) as writer:
        for i in frame_steps(len(rec.times), every):
            q = rec.positions[i]
            cp = corridor.closest(q)
            rot = _quat_to_rot(rec.quaternions[i]) if rec.quaternions is not None else \
                commanded_rotations(rec.accelerations[i], cp.tangent, gravity)
            world.set_time(float(rec.times[i]))
            world.set_vehicle_states(q, rec.velocities[i], rot)
            slot = int(i) // per_slot
            overlay = [("time", f"{rec.times[i]:6.1f} s"), ("slot", f"{slot + 1}/{slots}"),
                       ("deviation", f"{cp.deviation.mean():5.1f} m (max {cp.deviation.max():.1f})")]
            rates = None
            if rec.rates is not None and slot < len(rec.rates):
                rates = rec.rates[slot]
                overlay.append(("sum rate", f"{float(np.sum(rates)):5.2f} bit/s/Hz"))
            writer.write(renderer.render(overlay, rates=rates, rate_scale=scale))
        return writer.frames
