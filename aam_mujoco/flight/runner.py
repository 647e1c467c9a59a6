"""The scenario runner: `run(scenario, ...)` flies a scenario in MuJoCo and returns a `RunResult`.

The one slot loop (`fly_slots`) lives here; the digital twin flies its physical platoon through it too. Each slot
δ, a *planner* gives the slot's gains (a schedule, a policy or the twin's plan) and the SIM's rates and powers; the
platoon flies the slot (field -> controller -> MuJoCo) and a `FlightRecorder` keeps what it produced. In `run`, the
gains come from the scenario's fixed initial gains or a policy, and the ATCo station optimises the SIM (power,
Alg. 2, and phases, Alg. 3) for the positions the eVTOLs report at the start of the slot.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from aam_mujoco.analysis import metrics
from aam_mujoco.analysis.energy import energy_metrics
from aam_mujoco.comm import StationNetwork, make_station
from aam_mujoco.flight.step import DivergenceError, Flight, SlotRecord
from aam_mujoco.scenario import Scenario
from aam_mujoco.scenario.dump import dumps
from aam_mujoco.util.io import to_jsonable, write_json_atomic
from aam_mujoco.util.progress import Progress

Policy = Callable[[Flight, np.ndarray, int], np.ndarray]
"""A gain policy: (flight, current gains (M,3), slot index) -> gains for the slot (M,3)."""

__all__ = ["RECORD_RATES", "DivergenceError", "FlightRecorder", "Planner", "Policy", "RunResult", "SlotPlan",
           "VideoHook", "fly_slots", "run"]


@dataclass(frozen=True)
class SlotPlan:
    """What a slot is flown with: the gains (M,3), and the SIM's rates (M,) and powers (M,) when it is evaluated."""

    gains: np.ndarray
    rates: np.ndarray | None = None
    power: np.ndarray | None = None
    note: str = ""  # shown beside the progress bar
    phases: np.ndarray | None = None  # (L, K) the SIM's phase shifts, rad, when the station optimised them
    served: np.ndarray | None = None  # (M,) bool: the eVTOLs the station served (None: all, or no SIM)
    serving: np.ndarray | None = None  # (M,) int: each eVTOL's serving station (None: one station, or no SIM)


Planner = Callable[[int, np.ndarray], SlotPlan]
"""(slot index, the gains flown so far (M,3)) -> the slot's plan."""


@dataclass
class RunResult:
    """Everything a run produced: per-sample series (at the record rate: guidance by default, or every physics
    step), per-slot series, events, metrics, status. `write_record` writes the series (docs/record.md)."""

    scenario: str
    scheme: str
    seed: int
    slot_s: float
    times: np.ndarray  # (T,)
    positions: np.ndarray  # (T, M, 3)
    velocities: np.ndarray  # (T, M, 3)
    accelerations: np.ndarray  # (T, M, 3) commanded to the controller (after the safety filter)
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
    attitudes: np.ndarray | None = None  # (T, M, 4) unit quaternions (w, x, y, z), body -> world
    angular_rates: np.ndarray | None = None  # (T, M, 3) rad/s, body frame
    commanded: np.ndarray | None = None  # (T, M, 3) the field's acceleration before the safety filter, m/s²
    corrections: np.ndarray | None = None  # (T, M) the safety filter's correction, m/s²
    fallbacks: np.ndarray | None = None  # (T, M) bool: the filter's fallback flew
    phases: np.ndarray | None = None  # (N, L, K) SIM phase shifts, rad (None: not optimised by the run)
    obstacle_names: tuple[str, ...] = ()
    station_positions: np.ndarray | None = None  # (S, 3) the ATCo stations, m
    record_rate: str = "guidance"  # "guidance" or "physics": the rate of the per-sample series
    flown: Scenario | None = None  # the Scenario flown (the record stores its TOML)
    electric_power: np.ndarray | None = None  # (T, M) electrical power, W (None: energy accounting off)
    electric_energy: np.ndarray | None = None  # (T, M) energy drawn since the start, J
    state_of_charge: np.ndarray | None = None  # (T, M) 1 - energy / usable energy
    serving_station: np.ndarray | None = None  # (N, M) each eVTOL's serving station (None: one station, no SIM)

    @property
    def scenario_toml(self) -> str:
        """The TOML text that parses to the flown Scenario ("" when unknown); ValueError for a scenario whose
        `sim` was replaced without its [sim] table (scenario.dump.dumps)."""
        return "" if self.flown is None else dumps(self.flown)

    @property
    def slots(self) -> int:
        """Number of slots flown."""
        return int(self.gains.shape[0])

    def to_dict(self) -> dict:
        """A JSON-ready dict: metrics and events (the series go into the record, `write_record`)."""
        out = {"scenario": self.scenario, "scheme": self.scheme, "seed": self.seed, "status": self.status,
               "message": self.message, "slots": self.slots, "slot_s": self.slot_s, "wall_s": self.wall_s,
               "metrics": self.metrics, "events": self.events}
        out.update(self.extra)
        return to_jsonable(out)

    def write_json(self, path: str | Path) -> Path:
        """Writes the result (metrics, events) as JSON, atomically."""
        return write_json_atomic(path, self.to_dict())

    def write_record(self, path: str | Path, *, compress: bool = False) -> Path:
        """Writes the flight record (netCDF-4, every series; docs/record.md), atomically; `compress`: zlib on the
        float state series too (a third smaller, several times slower)."""
        from aam_mujoco.util.record import write_record

        return write_record(path, self, compress=compress)

    def summary(self) -> str:
        """A short table of the metrics."""
        m = self.metrics
        rows = [("scenario", self.scenario), ("scheme", self.scheme), ("seed", str(self.seed)),
                ("status", self.status + (f" ({self.message})" if self.message else "")),
                ("slots flown", f"{self.slots} x {self.slot_s:g} s"),
                ("mean deviation", f"{m['mean_deviation_m']:.1f} m"),
                ("max deviation", f"{m['max_deviation_m']:.1f} m"),
                ("time outside corridor", f"{m['time_outside_corridor_s']:.2f} s"),
                ("min separation", _fmt_opt(m.get("min_separation_m"), "m")),  # None: one eVTOL
                ("min obstacle clearance", _fmt_opt(m.get("min_obstacle_clearance_m"), "m")),
                ("collisions", str(m["collisions"])),
                ("contacts", "; ".join(f"{c['time_s']:.2f} s eVTOL {c['evtol']} hit {c['other']} at "
                                       f"{c['closing_speed_mps']:.1f} m/s" for c in m.get("contacts", [])) or "-"),
                ("losses of separation", f"{len(m.get('losses_of_separation', []))} "
                                         f"({m.get('loss_of_separation_s', 0.0):.2f} s)"),
                ("safety filter", "off" if m.get("filter_active_fraction") is None else
                 f"active {100 * m['filter_active_fraction']:.1f} %, mean correction "
                 f"{m['filter_mean_correction_mps2']:.3f} m/s², {m['filter_fallbacks']} fallbacks"),
                ("arrived", " ".join("yes" if a else "no" for a in m["arrived"])),
                ("arrival time", " ".join(_fmt_opt(t, "s") for t in m["arrival_time_s"]))]
        if "sum_rate_bps_hz" in m:
            rows.append(("sum rate", f"{m['sum_rate_bps_hz']:.3f} bit/s/Hz (mean over slots of the sum over eVTOLs)"))
            rows.append(("rate per eVTOL", " ".join(f"{x:.3f}" for x in m["rate_per_evtol_bps_hz"])))
            rows += _serving_rows(m)
        if "electric_energy_j" in m:
            rows += _energy_rows(m)
        rows.append(("wall time", f"{self.wall_s:.1f} s ({self.times[-1] / max(self.wall_s, 1e-9):.0f}x real time)"
                     if len(self.times) else f"{self.wall_s:.1f} s"))
        width = max(len(k) for k, _ in rows)
        return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def _fmt_opt(value: float | None, unit: str) -> str:
    return "-" if value is None else f"{value:.1f} {unit}"


def _serving_rows(m: dict) -> list[tuple[str, str]]:
    """The report's scheduling rows (when some eVTOL went unserved) and station rows (several stations)."""
    rows = []
    served = m.get("served_fraction_per_evtol")
    if served is not None and min(served) < 1.0:
        rows.append(("served fraction", " ".join(f"{x:.2f}" for x in served)
                     + f" (longest unserved gap {m['max_unserved_gap_slots']} slots)"))
    if "handovers" in m:
        rows.append(("handovers", " ".join(str(h) for h in m["handovers"])))
        rows.append(("station share", " ".join(f"S{k}: {100 * x:.0f} %" for k, x in enumerate(m["station_share"]))))
    return rows


def _energy_rows(m: dict) -> list[tuple[str, str]]:
    """The report's energy rows: kWh and kW (the metrics are in J and W)."""
    per_km = [x for x in m["energy_per_km_j"] if x is not None]
    breaches = m["reserve_breached"]
    return [("electric energy", " ".join(f"{e / 3.6e6:.3f}" for e in m["electric_energy_j"]) + " kWh"),
            ("electric power", "mean " + " ".join(f"{p / 1e3:.1f}" for p in m["electric_power_mean_w"]) + " kW, peak "
             + " ".join(f"{p / 1e3:.1f}" for p in m["electric_power_peak_w"]) + " kW"),
            ("energy per km", (" ".join(f"{x / 3.6e6:.3f}" for x in per_km) + " kWh/km") if per_km else "-"),
            ("min state of charge", f"{100 * m['min_soc']:.1f} %"),
            ("reserve breached", "; ".join(f"eVTOL {b['evtol']} at {b['time_s']:.1f} s" for b in breaches) or "no")]


class VideoHook:
    """Draws a frame every few guidance periods into an MP4. A video that cannot be written (a full disk: ffmpeg
    stops) is abandoned with a VideoAbandoned warning naming the file and ffmpeg's reason; the flight goes on."""

    def __init__(self, flight: Flight, path: Path) -> None:
        from aam_mujoco.viz.render import Renderer, VideoWriter, render_options

        opts = render_options(flight.scenario)
        self.flight = flight
        self.every = max(1, round(flight.scenario.render.speed / opts.fps / flight.guidance_dt))
        self.renderer = Renderer(flight.world.model, flight.world.data, opts, flight.world.vehicle_body_ids)
        self.writer = VideoWriter(path, opts.width, opts.height, opts.fps)
        self.count = 0
        self.slot = 0
        self.rates: np.ndarray | None = None     # (M,) the current slot's rates, bit/s/Hz (None: no SIM)
        self.serving: np.ndarray | None = None   # (M,) the current slot's serving stations (None: one station)
        self.rate_scale = 0.0                     # the largest rate so far: the bars' full length
        self.error: str | None = None             # why the video was abandoned (None: it is being written)

    def _abandon(self, err: Exception) -> None:
        import warnings

        from aam_mujoco.viz.render import VideoAbandoned

        self.error = str(err)
        self.writer.abort()
        warnings.warn(self.error, VideoAbandoned, stacklevel=3)

    def __call__(self, g: int) -> None:
        from aam_mujoco.viz.render import VideoWriteError

        self.count += 1
        if self.error is not None or (self.count - 1) % self.every:
            return
        f = self.flight
        dev = f.corridor.deviation(f.world.positions)
        overlay = [("time", f"{f.time:6.1f} s"), ("slot", f"{self.slot + 1}/{f.scenario.time.slots}"),
                   ("deviation", f"{dev.mean():5.1f} m (max {dev.max():.1f})")]
        if self.rates is not None:
            overlay.append(("sum rate", f"{float(np.sum(self.rates)):5.2f} bit/s/Hz"))
        if self.serving is not None:
            from aam_mujoco.viz.labels import stations_line

            overlay.append(("stations", stations_line(self.serving)))
            self.rate_scale = max(self.rate_scale, float(np.max(self.rates)))
        try:
            self.writer.write(self.renderer.render(overlay, rates=self.rates, rate_scale=self.rate_scale or None,
                                                   serving=self.serving))
        except VideoWriteError as err:
            self._abandon(err)

    def close(self, ok: bool) -> None:
        from aam_mujoco.viz.render import VideoWriteError

        self.renderer.close()
        if self.error is not None:
            return
        if ok and self.writer.frames:
            try:
                self.writer.close()
            except VideoWriteError as err:
                self._abandon(err)
        else:
            self.writer.abort()


RECORD_RATES = ("guidance", "physics")
"""The rates a flight is sampled at: after each guidance period (default), or after every physics step."""


class FlightRecorder:
    """What a flight produced, slot by slot: samples (at `record_rate`), slot-boundary positions, gains, rates,
    powers, SIM phases. The runner's result and the gymnasium env's episode metrics both read it; the metrics are
    always computed at the guidance rate."""

    def __init__(self, flight: Flight, record_rate: str = "guidance") -> None:
        if record_rate not in RECORD_RATES:
            raise ValueError(f"record_rate must be one of {', '.join(RECORD_RATES)}, got {record_rate!r}")
        self.flight = flight
        self.record_rate = record_rate
        self.per_guidance = flight.steps_per_guidance if record_rate == "physics" else 1  # samples per period
        self.records: list[SlotRecord] = []
        self.slot_positions = [flight.positions]
        self.gains: list[np.ndarray] = []
        self.rates: list[np.ndarray] = []
        self.powers: list[np.ndarray] = []
        self.served: list[np.ndarray | None] = []
        self.serving: list[np.ndarray] = []
        self.phases: list[np.ndarray] = []
        self.flight_s = 0.0  # wall time spent flying slots

    @property
    def last_record(self) -> SlotRecord | None:
        """The last slot's record (None before the first)."""
        return self.records[-1] if self.records else None

    def add_plan(self, plan: SlotPlan) -> None:
        """Keeps a slot's gains, rates and powers."""
        self.gains.append(np.array(plan.gains, dtype=float))
        if plan.rates is not None:
            self.rates.append(plan.rates)
            self.served.append(plan.served)
            if plan.serving is not None:
                self.serving.append(np.asarray(plan.serving, dtype=int))
        if plan.power is not None:
            self.powers.append(plan.power)
        if plan.phases is not None:
            self.phases.append(np.array(plan.phases, dtype=float))

    def fly(self, gains: np.ndarray, on_guidance: Callable[[int], None] | None = None) -> SlotRecord:
        """Flies one slot and keeps its record; a DivergenceError's partial record is kept before it propagates."""
        t0 = _time.perf_counter()
        try:
            record = self.flight.fly_slot(gains, on_guidance, every_step=self.per_guidance > 1)
        except DivergenceError as err:
            if err.result is not None:
                self.records.append(err.result)
            raise
        finally:
            self.flight_s += _time.perf_counter() - t0
        self.records.append(record)
        self.slot_positions.append(self.flight.positions)
        return record

    def series(self) -> dict[str, np.ndarray]:
        """The slot records stacked into series at the record rate, by SlotRecord field name."""
        return {name: np.concatenate([getattr(r, name) for r in self.records])
                for name in SlotRecord.__dataclass_fields__}

    def guidance_series(self, series: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """The series at the guidance rate: the samples taken at the end of each guidance period."""
        cat = self.series() if series is None else series
        k = self.per_guidance
        return cat if k == 1 else {name: a[k - 1::k] for name, a in cat.items()}

    def metrics(self, series: dict[str, np.ndarray] | None = None) -> dict:
        """metrics.flight_metrics of what was flown (deviation, separation, clearance, arrival, rates, ...)."""
        if not self.records:
            raise RuntimeError("no slot flown yet")
        f = self.flight
        cat = self.guidance_series(series)
        out = metrics.flight_metrics(
            cat["times"], cat["positions"], f.corridor, f.exits, cat["obstacle_positions"], f.world.obstacle_radii,
            cat["obstacle_active"], f.world.events, f.guidance_dt, rates=np.asarray(self.rates) if self.rates else None,
            arrival_radius=f.scenario.platoon.arrival_radius, safety_separation=f.scenario.platoon.safety_separation,
            corrections=cat["corrections"] if f.safety_enabled else None, fallbacks=cat["fallbacks"],
            served=self._served())
        if self.serving:
            out.update(metrics.handover_metrics(np.asarray(self.serving),
                                                len(f.scenario.sim.station_points)))
        meter = f.world.energy
        if meter is not None:
            out.update(energy_metrics(meter.energy, meter.peak, meter.elapsed, out["path_length_m"],
                                      meter.config.usable_j, meter.breaches))
        return out

    def _served(self) -> np.ndarray | None:
        """(N, M) the served masks of the rated slots (None when no slot was scheduled)."""
        if not self.rates or all(s is None for s in self.served):
            return None
        return np.stack([np.ones(r.shape, dtype=bool) if s is None else s
                         for r, s in zip(self.rates, self.served, strict=True)])

    def result(self, scheme: str, seed: int, status: str, message: str, wall_s: float) -> RunResult:
        """The RunResult: series, events and metrics; an "ok" run with contacts becomes "collided"."""
        f = self.flight
        cat = self.series()
        events = [{"time": e.time, "vehicle": e.vehicle, "other": e.other, "closing_speed_mps": e.closing_speed}
                  for e in f.world.events]
        if status == "ok" and events:
            status = "collided"
            message = "; ".join(f"eVTOL {e['vehicle']} hit {e['other']} at t = {e['time']:.2f} s "
                                f"({e['closing_speed_mps']:.1f} m/s)" for e in events[:5]) + (
                f"; {len(events) - 5} more" if len(events) > 5 else "")
        return RunResult(
            scenario=f.scenario.name, scheme=scheme, seed=seed, slot_s=f.scenario.time.slot_s, times=cat["times"],
            positions=cat["positions"], velocities=cat["velocities"], accelerations=cat["accelerations"],
            thrusts=cat["thrusts"], obstacle_positions=cat["obstacle_positions"],
            obstacle_active=cat["obstacle_active"], obstacle_radii=f.world.obstacle_radii,
            slot_positions=np.asarray(self.slot_positions), gains=np.asarray(self.gains).reshape(-1, f.count, 3),
            rates=np.asarray(self.rates) if self.rates else None,
            powers=np.asarray(self.powers) if self.powers else None, events=events, metrics=self.metrics(cat),
            status=status, message=message, wall_s=wall_s, **self._record_fields(cat))

    def _record_fields(self, cat: dict[str, np.ndarray]) -> dict:
        """The RunResult fields that only the flight record carries (attitudes, filter activity, phases, ...)."""
        sc = self.flight.scenario
        stations = np.zeros((0, 3)) if sc.sim is None else np.asarray(sc.sim.station_points, dtype=float)
        return {"attitudes": cat["attitudes"], "angular_rates": cat["angular_rates"], "commanded": cat["commanded"],
                "corrections": cat["corrections"], "fallbacks": cat["fallbacks"],
                "phases": np.asarray(self.phases) if self.phases and len(self.phases) == len(self.gains) else None,
                "obstacle_names": tuple(self.flight.world.obstacle_names), "station_positions": stations,
                "record_rate": self.record_rate, "flown": sc, **self._energy_fields(cat),
                "serving_station": np.asarray(self.serving) if self.serving else None}

    def _energy_fields(self, cat: dict[str, np.ndarray]) -> dict:
        """The energy series of the RunResult (None without the energy accounting)."""
        meter = self.flight.world.energy
        if meter is None:
            return {}
        return {"electric_power": cat["electric_power"], "electric_energy": cat["electric_energy"],
                "state_of_charge": 1.0 - cat["electric_energy"] / meter.config.usable_j}


def fly_slots(recorder: FlightRecorder, planner: Planner, n_slots: int, gains: np.ndarray, *,
              hook: VideoHook | None = None, bar: Progress | None = None) -> tuple[str, str]:
    """The slot loop: plan, fly and record `n_slots` slots; returns (status, message), "diverged" on a blow-up.

    Contacts do not stop it (the platoon flies on; the result's status says "collided"). The hook (video) and the
    bar are closed at the end; the video is kept in every case (a diverged flight keeps the frames rendered up to the
    blow-up), dropped only when an exception stopped the loop."""
    status, message = "ok", ""
    completed = False
    try:
        for n in range(n_slots):
            plan = planner(n, gains)
            gains = plan.gains
            recorder.add_plan(plan)
            if hook is not None:
                hook.slot = n
                if plan.rates is not None:
                    hook.rates = np.asarray(plan.rates, dtype=float)
                if plan.serving is not None:
                    hook.serving = np.asarray(plan.serving, dtype=int)
            try:
                recorder.fly(gains, hook)
            except DivergenceError as err:
                status, message = "diverged", str(err)
                break
            if bar is not None:
                bar.update(1, plan.note)
        completed = True
    finally:
        if bar is not None:
            bar.close()
        if hook is not None:
            hook.close(ok=completed)
    return status, message


def run(scenario: Scenario, *, scheme: str = "fixed", seed: int | None = None, slots: int | None = None,
        video: str | Path | None = None, comm: bool = True, policy: Policy | None = None,
        progress: bool = False, record_rate: str = "guidance") -> RunResult:
    """Flies `scenario` in MuJoCo and returns its RunResult (status "ok" or "collided"); raises DivergenceError
    (with the partial result, status "diverged") when the flight blew up. "diverged" wins over "collided".
    `record_rate` ("guidance" or "physics"): the rate of the result's per-sample series."""
    wall0 = _time.perf_counter()
    seed = scenario.seed if seed is None else int(seed)
    n_slots = scenario.time.slots if slots is None else int(slots)
    if not 1 <= n_slots <= scenario.time.slots:
        raise ValueError(f"slots must be in 1..{scenario.time.slots}, got {n_slots}")
    flight = Flight(scenario, seed=seed, visual=video is not None)
    station = make_station(scenario.sim, seed) if comm else None

    def plan(n: int, gains: np.ndarray) -> SlotPlan:
        if policy is not None:
            gains = np.asarray(policy(flight, gains, n), dtype=float)
        if station is None:
            return SlotPlan(gains)
        rates, power, phases = station.serve(flight.reported_state()[0])
        served = None if station.served.all() else station.served.copy()
        if isinstance(station, StationNetwork):   # phases per station (S, L, K): not in the record
            return SlotPlan(gains, rates, power, served=served, serving=station.serving.copy())
        return SlotPlan(gains, rates, power, phases=phases.copy(), served=served)

    recorder = FlightRecorder(flight, record_rate)
    hook = VideoHook(flight, Path(video)) if video is not None else None
    bar = Progress(n_slots, scenario.name, unit="slot", enabled=progress)
    status, message = fly_slots(recorder, plan, n_slots, scenario.gains(), hook=hook, bar=bar)
    result = recorder.result(scheme, seed, status, message, _time.perf_counter() - wall0)
    if status == "diverged":
        raise DivergenceError(f"{scenario.name}: run diverged: {message}", result)
    return result
