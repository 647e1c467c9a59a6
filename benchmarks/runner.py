"""Scenario runner speed: the whole three_obstacles scenario headless (real-time factor), against the bare physics of
the same world measured in the same run, and end-to-end rendering throughput (render + overlay + H.264 encode).

    python benchmarks/runner.py [--quick] [--json] [--scenario three_obstacles]
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from aam_mujoco.flight.runner import run
from aam_mujoco.scenario import load
from aam_mujoco.util.paths import scenario_path


def headless(scenario, slots: int, comm: bool) -> dict:
    t0 = time.perf_counter()
    result = run(scenario, slots=slots, comm=comm)
    wall = time.perf_counter() - t0
    sim = float(result.times[-1])
    return {"sim_s": sim, "wall_s": wall, "realtime_x": sim / wall}


def bare_physics(scenario, sim_seconds: float) -> dict:
    """mj_step of the same world with constant hover thrusts: no guidance, no controller, no SIM."""
    import mujoco

    from aam_mujoco.flight.step import Flight

    flight = Flight(scenario)
    world = flight.world
    hover = np.full((world.count, world.vehicle.rotor_positions.shape[0]),
                    world.vehicle.mass * 9.81 / world.vehicle.rotor_positions.shape[0])
    world.set_rotor_thrusts(hover)
    steps = int(sim_seconds / world.model.opt.timestep)
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(world.model, world.data)
    wall = time.perf_counter() - t0
    return {"sim_s": steps * world.model.opt.timestep, "wall_s": wall,
            "realtime_x": steps * world.model.opt.timestep / wall}


def rendering(scenario, frames: int) -> dict:
    from aam_mujoco.flight.step import Flight
    from aam_mujoco.viz.render import Renderer, RenderOptions, VideoWriter

    flight = Flight(scenario)
    opts = RenderOptions(width=640, height=360)
    renderer = Renderer(flight.world.model, flight.world.data, opts, flight.world.vehicle_body_ids)
    with tempfile.TemporaryDirectory() as tmp:
        writer = VideoWriter(Path(tmp) / "bench.mp4", opts.width, opts.height, opts.fps)
        gains = np.ones((flight.count, 3))
        flight.fly_slot(gains)  # some motion first, so trails exist
        t0 = time.perf_counter()
        for i in range(frames):
            writer.write(renderer.render([("frame", str(i))]))
        writer.close()
        wall = time.perf_counter() - t0
    renderer.close()
    return {"frames": frames, "wall_s": wall, "fps": frames / wall, "codec": writer.codec,
            "size": f"{opts.width}x{opts.height}"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer slots and frames (under a minute)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--scenario", default="three_obstacles")
    args = ap.parse_args()
    scenario = load(scenario_path(args.scenario))
    slots = 8 if args.quick else scenario.time.slots
    frames = 120 if args.quick else 600
    out = {"machine": f"{platform.machine()} {platform.processor() or ''}".strip(), "scenario": scenario.name,
           "slots": slots}
    out["headless_no_comm"] = headless(scenario, slots, comm=False)
    out["headless"] = headless(scenario, slots, comm=True)
    out["bare_physics"] = bare_physics(scenario, out["headless"]["sim_s"])
    out["ratio_bare_over_headless"] = out["bare_physics"]["realtime_x"] / out["headless"]["realtime_x"]
    out["render"] = rendering(scenario, frames)
    if args.json:
        print(json.dumps(out))
        return
    h, hn, b, r = out["headless"], out["headless_no_comm"], out["bare_physics"], out["render"]
    print(f"scenario {scenario.name}, {slots} slots ({h['sim_s']:.0f} s simulated)")
    print(f"  headless run (fields + controller + MuJoCo + SIM):  {h['realtime_x']:8.1f}x real time")
    print(f"  headless run without SIM optimisation:              {hn['realtime_x']:8.1f}x real time")
    print(f"  baseline: bare mj_step, same world:                 {b['realtime_x']:8.1f}x real time")
    print(f"  ratio bare / headless:                              {out['ratio_bare_over_headless']:8.2f}")
    print(f"  rendering {r['size']} ({r['codec']}), render+overlay+encode: {r['fps']:.1f} fps "
          f"over {r['frames']} frames")


if __name__ == "__main__":
    main()
