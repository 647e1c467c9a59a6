"""Replaying a flight record into an MP4 without flying it again (`aam render RECORD --video OUT.mp4`).

The record that `aam run --record` writes (docs/record.md) holds the states, the recorded attitudes and the per-slot
rates. Each frame sets the recorded state into the scenario's MuJoCo model (the obstacles posed for the frame's
time, then the vehicles with their recorded attitudes; ``mj_forward`` only, no stepping) and renders it with
`render.Renderer`, at the same guidance steps as the live video (one frame every ``round(speed / fps /
guidance_dt)`` steps; a physics-rate record is read at its guidance samples) and with the same overlay, plus each
eVTOL's rate bar. A run JSON (schema 1 with series, or schema 2) is refused with one line: re-run with ``--record``.
`commanded_rotations` rebuilds the attitude the thrust controller commands (body z along a + g). Guide:
docs/videos.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aam_mujoco.physics.scenario_world import entry_states, world_spec
from aam_mujoco.physics.world import build
from aam_mujoco.scenario import Scenario
from aam_mujoco.util.record import RecordError, open_record
from aam_mujoco.viz.labels import stations_line
from aam_mujoco.viz.render import Renderer, RenderOptions, VideoWriter, render_options

__all__ = ["Recording", "ReplayError", "commanded_rotations", "frame_steps", "read_recording", "replay_video"]


class ReplayError(ValueError):
    """A file that cannot be replayed: one line naming the file and what is wrong."""


@dataclass(frozen=True)
class Recording:
    """The series of a flight record that a replay needs, at the guidance rate."""

    scenario: str
    seed: int
    times: np.ndarray  # (T,)
    positions: np.ndarray  # (T, M, 3)
    velocities: np.ndarray  # (T, M, 3)
    accelerations: np.ndarray  # (T, M, 3) commanded to the controller
    quaternions: np.ndarray | None  # (T, M, 4) recorded attitudes (w, x, y, z)
    rates: np.ndarray | None  # (N, M) bit/s/Hz
    scenario_toml: str = ""  # the flown scenario's TOML text
    serving: np.ndarray | None = None  # (N, M) each eVTOL's serving station (several stations)

    @property
    def count(self) -> int:
        """Number of eVTOLs."""
        return int(self.positions.shape[1])


def read_recording(path: str | Path) -> Recording:
    """The guidance-rate series of a flight record (`aam run --record`); ReplayError for a run JSON or a file that
    is not a complete record."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(64).lstrip()
    except FileNotFoundError:
        raise ReplayError(f"{path}: no such file") from None
    except OSError as err:
        raise ReplayError(f"{path}: cannot be read ({err.strerror or err})") from None
    if head.startswith(b"{"):
        raise ReplayError(f"{path}: a run JSON, not a flight record (its series moved out of the JSON); re-run "
                          f"`aam run ... --record OUT.nc` and render OUT.nc")
    try:
        with open_record(path) as ds:
            k = int(ds.attrs.get("samples_per_guidance", 1))
            at = slice(k - 1, None, k)                        # the end of each guidance period
            arr = {name: np.asarray(ds[name].values[at], dtype=float) for name in
                   ("time", "position", "velocity", "filtered_acceleration", "attitude")}
            rates = np.asarray(ds["rate"].values, dtype=float) if "rate" in ds else None
            serving = np.asarray(ds["serving_station"].values, dtype=int) if "serving_station" in ds else None
            return Recording(str(ds.attrs["scenario_name"]), int(ds.attrs["seed"]), arr["time"], arr["position"],
                             arr["velocity"], arr["filtered_acceleration"], arr["attitude"], rates,
                             str(ds.attrs["scenario_toml"]), serving)
    except RecordError as err:
        raise ReplayError(str(err)) from None
    except (OSError, KeyError) as err:                        # a variable whose data cannot be read back
        raise ReplayError(f"{path}: the record cannot be read ({str(err).splitlines()[0][:120]})") from None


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
            serving = None
            if rec.serving is not None and slot < len(rec.serving):
                serving = rec.serving[slot]
                overlay.append(("stations", stations_line(serving)))
            writer.write(renderer.render(overlay, rates=rates, rate_scale=scale, serving=serving))
        return writer.frames
