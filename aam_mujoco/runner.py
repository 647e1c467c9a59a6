"""The scenario runner: `run(scenario, ...)` flies a scenario in MuJoCo and returns a `RunResult`.

Each slot δ: the gains for the slot come from a schedule (the scenario's fixed initial gains) or a policy; the ATCo
station optimises the SIM (power, Alg. 2, and phases, Alg. 3) for the positions the eVTOLs report at the start of
the slot and the slot's rates follow from it; then the platoon flies the slot (field -> controller -> MuJoCo).
"""

from __future__ import annotations

import sys
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import metrics
from .flight import DivergenceError, Flight, SlotRecord
from .io import to_jsonable, write_json_atomic
from .scenario import Scenario

Policy = Callable[[Flight, np.ndarray, int], np.ndarray]
"""A gain policy: (flight, current gains (M,3), slot index) -> gains for the slot (M,3)."""

__all__ = ["DivergenceError", "Policy", "RunResult", "SlotProgress", "Station", "VideoHook", "assemble_result", "run",
           "render_options"]


class Station:
    """The ATCo station's SIM: optimises power and phases for reported positions, one slot at a time.

    Each slot is warm-started from the previous slot's solution (beam tracking), as a real station would do."""

    def __init__(self, scenario: Scenario, seed: int) -> None:
        from .comm import SimChannel

        self.config = scenario.sim
        self.channel = SimChannel(self.config)
        self.rng = np.random.default_rng(seed)
        self.theta: np.ndarray | None = None  # (L, K)
        self.power: np.ndarray | None = None  # (M,)

    def serve(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Optimises P, Ψ for one slot at `positions` (M,3); returns (rates (M,), power (M,), theta (L, K))."""
        from .comm import optimize_joint

        q = np.asarray(positions, dtype=float)[None]
        if self.theta is not None:
            kwargs = {"theta0": self.theta[None], "p0": self.power[None]}
        else:
            kwargs = {"restarts": 3, "seed": int(self.rng.integers(2**31))}
        sol = optimize_joint(self.channel, q, **kwargs)
        self.theta = np.asarray(sol.theta)[0]
        self.power = np.asarray(sol.p)[0]
        return np.asarray(sol.rates)[0], self.power, self.theta


@dataclass
class RunResult:
    """Everything a run produced: per-step (guidance-rate) and per-slot series, events, metrics, status."""

    scenario: str
    scheme: str
    seed: int
    slot_s: float
    times: np.ndarray  # (T,)
    positions: np.ndarray  # (T, M, 3)
    velocities: np.ndarray  # (T, M, 3)
    accelerations: np.ndarray  # (T, M, 3) commanded
    thrusts: np.ndarray  # (T, M, R)
    obstacle_positions: np.ndarray  # (T, O, 3)
    obstacle_active: np.ndarray  # (T, O)
    obstacle_radii: np.ndarray  # (O,)
    slot_positions: np.ndarray  # (N+1, M, 3) at slot boundaries
    gains: np.ndarray  # (N, M, 3)
    rates: np.ndarray | None  # (N, M) bit/s/Hz, None when the SIM was not evaluated
    powers: np.ndarray | None  # (N, M) W
    events: list[dict]
    metrics: dict
    status: str = "ok"
    message: str = ""
    wall_s: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def slots(self) -> int:
        """Number of slots flown."""
        return int(self.gains.shape[0])

    def to_dict(self, series: bool = True) -> dict:
        """A JSON-ready dict: metrics at the top, then the series when `series`."""
        out = {"scenario": self.scenario, "scheme": self.scheme, "seed": self.seed, "status": self.status,
               "message": self.message, "slots": self.slots, "slot_s": self.slot_s, "wall_s": self.wall_s,
               "metrics": self.metrics, "events": self.events}
        if series:
            out["slot_series"] = {"positions": self.slot_positions, "gains": self.gains, "rates": self.rates,
                                  "powers": self.powers}
            out["step_series"] = {"times": self.times, "positions": self.positions, "velocities": self.velocities,
                                  "accelerations": self.accelerations, "rotor_thrusts": self.thrusts}
        out.update(self.extra)
        return to_jsonable(out)

    def write_json(self, path: str | Path, series: bool = True) -> Path:
        """Writes the result as JSON, atomically."""
        return write_json_atomic(path, self.to_dict(series))

    def summary(self) -> str:
        """A short table of the metrics."""
        m = self.metrics
        rows = [("scenario", self.scenario), ("scheme", self.scheme), ("seed", str(self.seed)),
                ("status", self.status + (f" ({self.message})" if self.message else "")),
                ("slots flown", f"{self.slots} x {self.slot_s:g} s"),
                ("mean deviation", f"{m['mean_deviation_m']:.1f} m"),
                ("max deviation", f"{m['max_deviation_m']:.1f} m"),
                ("time outside corridor", f"{m['time_outside_corridor_s']:.2f} s"),
                ("min separation", f"{m['min_separation_m']:.1f} m"),
                ("min obstacle clearance", _fmt_opt(m.get("min_obstacle_clearance_m"), "m")),
                ("collisions", str(m["collisions"])),
                ("arrived", " ".join("yes" if a else "no" for a in m["arrived"])),
                ("arrival time", " ".join(_fmt_opt(t, "s") for t in m["arrival_time_s"]))]
        if "sum_rate_bps_hz" in m:
            rows.append(("sum rate", f"{m['sum_rate_bps_hz']:.3f} bit/s/Hz (mean over slots of the sum over eVTOLs)"))
            rows.append(("rate per eVTOL", " ".join(f"{x:.3f}" for x in m["rate_per_evtol_bps_hz"])))
        rows.append(("wall time", f"{self.wall_s:.1f} s ({self.times[-1] / max(self.wall_s, 1e-9):.0f}x real time)"
                     if len(self.times) else f"{self.wall_s:.1f} s"))
        width = max(len(k) for k, _ in rows)
        return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def _fmt_opt(value: float | None, unit: str) -> str:
    return "-" if value is None else f"{value:.1f} {unit}"


class SlotProgress:
    """A one-line progress bar on stderr (only when stderr is a terminal)."""

    def __init__(self, total: int, label: str, enabled: bool) -> None:
        self.total, self.label = total, label
        self.enabled = enabled and sys.stderr.isatty()
        self.start = _time.perf_counter()

    def update(self, done: int, note: str = "") -> None:
        if not self.enabled:
            return
        frac = done / max(self.total, 1)
        bar = "#" * int(30 * frac)
        elapsed = _time.perf_counter() - self.start
        eta = elapsed / frac - elapsed if frac > 0 else 0.0
        sys.stderr.write(f"\r{self.label} [{bar:<30}] {done}/{self.total} slots  eta {eta:4.0f} s  {note}   ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def render_options(scenario: Scenario):
    """The scenario's [render] table as render.RenderOptions."""
    from .render import RenderOptions

    cfg = scenario.render
    return RenderOptions(width=cfg.width, height=cfg.height, fps=cfg.fps, cameras=tuple(cfg.cameras))


class VideoHook:
    """Draws a frame every few guidance periods into an MP4."""

    def __init__(self, flight: Flight, path: Path) -> None:
        from .render import Renderer, VideoWriter

        opts = render_options(flight.scenario)
        self.flight = flight
        self.every = max(1, round(flight.scenario.render.speed / opts.fps / flight.guidance_dt))
        self.renderer = Renderer(flight.world.model, flight.world.data, opts, flight.world.vehicle_body_ids)
        self.writer = VideoWriter(path, opts.width, opts.height, opts.fps)
        self.count = 0
        self.slot = 0
        self.rate: float | None = None

    def __call__(self, g: int) -> None:
        self.count += 1
        if (self.count - 1) % self.every:
            return
        f = self.flight
        dev = f.corridor.deviation(f.world.positions)
        overlay = [("time", f"{f.time:6.1f} s"), ("slot", f"{self.slot + 1}/{f.scenario.time.slots}"),
                   ("deviation", f"{dev.mean():5.1f} m (max {dev.max():.1f})")]
        if self.rate is not None:
            overlay.append(("sum rate", f"{self.rate:5.2f} bit/s/Hz"))
        self.writer.write(self.renderer.render(overlay))

    def close(self, ok: bool) -> None:
        self.renderer.close()
        if ok:
            self.writer.close()
        else:
            self.writer.abort()


def _fixed_gains(flight: Flight, gains: np.ndarray, slot: int) -> np.ndarray:
    return gains


def run(scenario: Scenario, *, scheme: str = "fixed", seed: int | None = None, slots: int | None = None,
        video: str | Path | None = None, comm: bool = True, policy: Policy | None = None,
        progress: bool = False) -> RunResult:
    """Flies `scenario` in MuJoCo and returns its RunResult; raises DivergenceError (with the partial result)."""
    wall0 = _time.perf_counter()
    seed = scenario.seed if seed is None else int(seed)
    n_slots = scenario.time.slots if slots is None else int(slots)
    if not 1 <= n_slots <= scenario.time.slots:
        raise ValueError(f"slots must be in 1..{scenario.time.slots}, got {n_slots}")
    flight = Flight(scenario, seed=seed)
    station = Station(scenario, seed) if comm else None
    policy = policy or _fixed_gains
    gains = scenario.gains()
    hook = VideoHook(flight, Path(video)) if video is not None else None
    bar = SlotProgress(n_slots, scenario.name, progress)
    records: list[SlotRecord] = []
    slot_q = [flight.positions]
    gain_hist, rate_hist, power_hist = [], [], []
    status, message = "ok", ""
    completed = False
    try:
        for n in range(n_slots):
            gains = np.asarray(policy(flight, gains, n), dtype=float)
            if station is not None:
                rates, power, _ = station.serve(flight.reported_state()[0])
                rate_hist.append(rates)
                power_hist.append(power)
                if hook is not None:
                    hook.rate = float(rates.sum())
            if hook is not None:
                hook.slot = n
            gain_hist.append(gains.copy())
            try:
                records.append(flight.fly_slot(gains, hook))
            except DivergenceError as err:
                records.append(err.result)
                status, message = "diverged", str(err)
                break
            slot_q.append(flight.positions)
            bar.update(n + 1)
        completed = True
    finally:
        bar.close()
        if hook is not None:
            hook.close(ok=completed and status == "ok")
    result = assemble_result(scenario, flight, scheme, seed, records, slot_q, gain_hist, rate_hist, power_hist,
                       status, message, _time.perf_counter() - wall0)
    if status != "ok":
        raise DivergenceError(f"{scenario.name}: run diverged: {message}", result)
    return result


def assemble_result(scenario: Scenario, flight: Flight, scheme: str, seed: int, records: list[SlotRecord],
                    slot_q: list[np.ndarray], gain_hist: list, rate_hist: list, power_hist: list, status: str,
                    message: str, wall_s: float) -> RunResult:
    """Stacks the slot records into series and computes the metrics."""
    cat = {name: np.concatenate([getattr(r, name) for r in records]) for name in SlotRecord.__dataclass_fields__}
    rates = np.asarray(rate_hist) if rate_hist else None
    events = [{"time": e.time, "vehicle": e.vehicle, "other": e.other} for e in flight.world.events]
    m = metrics.flight_metrics(
        cat["times"], cat["positions"], flight.corridor, flight.exits, cat["obstacle_positions"],
        flight.world.obstacle_radii, cat["obstacle_active"], flight.world.events, flight.guidance_dt,
        rates=rates, arrival_radius=scenario.platoon.arrival_radius)
    return RunResult(
        scenario=scenario.name, scheme=scheme, seed=seed, slot_s=scenario.time.slot_s, times=cat["times"],
        positions=cat["positions"], velocities=cat["velocities"], accelerations=cat["accelerations"],
        thrusts=cat["thrusts"], obstacle_positions=cat["obstacle_positions"],
        obstacle_active=cat["obstacle_active"], obstacle_radii=flight.world.obstacle_radii.copy(),
        slot_positions=np.asarray(slot_q), gains=np.asarray(gain_hist).reshape(-1, flight.count, 3),
        rates=rates, powers=np.asarray(power_hist) if power_hist else None, events=events, metrics=m,
        status=status, message=message, wall_s=wall_s)
