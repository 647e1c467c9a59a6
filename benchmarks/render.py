"""Video throughput: frames per second of render + labels + H.264 encode at 1280x720 against the default 640x360,
measured in the same run on the same flown state (the cases interleaved in rounds, the best round of each kept), and
the cost of the wall lines and labels (the default size with both off is the baseline of the renderer before them).

    python benchmarks/render.py [--quick] [--json] [--scenario three_obstacles]
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from aam_mujoco.flight.step import Flight
from aam_mujoco.scenario import load
from aam_mujoco.util.paths import scenario_path
from aam_mujoco.viz.render import Renderer, RenderOptions, VideoWriter

CASES = (("640x360, wall lines and labels off (baseline)", 640, 360, False),
         ("640x360 (default)", 640, 360, True),
         ("1280x720", 1280, 720, True))
ROUNDS = 3


def throughput(flight: Flight, width: int, height: int, extras: bool, frames: int) -> dict:
    """fps of `frames` frames of the flown state: render (three views, trails), labels with rate bars, encode."""
    world = flight.world
    opts = RenderOptions(width=width, height=height, wall_lines=extras, labels=extras)
    rates = np.linspace(0.5, 2.0, world.count)
    with tempfile.TemporaryDirectory() as tmp, \
            Renderer(world.model, world.data, opts, world.vehicle_body_ids) as renderer:
        writer = VideoWriter(Path(tmp) / "bench.mp4", opts.width, opts.height, opts.fps)
        renderer.render()  # GL warm-up, not timed
        t0 = time.perf_counter()
        for i in range(frames):
            writer.write(renderer.render([("frame", str(i))], rates=rates))
        writer.close()
        wall = time.perf_counter() - t0
    return {"frames": frames, "wall_s": wall, "fps": frames / wall, "size": f"{width}x{height}",
            "wall_lines_and_labels": extras, "codec": writer.codec}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="60 frames per size (under a minute)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--scenario", default="three_obstacles")
    args = ap.parse_args()
    scenario = load(scenario_path(args.scenario))
    frames = 60 if args.quick else 300
    flight = Flight(scenario)
    flight.fly_slot(scenario.gains())  # the platoon in flight, not at its entry
    rounds: dict[str, list[dict]] = {name: [] for name, *_ in CASES}
    for _ in range(ROUNDS):  # the cases interleaved, best round kept: a shared machine's load hits them alike
        for name, w, h, extras in CASES:
            rounds[name].append(throughput(flight, w, h, extras, frames // ROUNDS))
    out = {"machine": f"{platform.machine()} {platform.processor() or ''}".strip(), "scenario": scenario.name,
           "rounds": ROUNDS, "cases": {name: max(r, key=lambda x: x["fps"]) for name, r in rounds.items()}}
    base = out["cases"][CASES[1][0]]["fps"]
    out["hd_over_default_time"] = base / out["cases"][CASES[2][0]]["fps"]
    out["extras_cost_pct"] = 100.0 * (out["cases"][CASES[0][0]]["fps"] / base - 1.0)
    if args.json:
        print(json.dumps(out))
        return
    print(f"scenario {scenario.name}, {frames} frames per case in {ROUNDS} interleaved rounds, best round (render "
          f"three views + trails, labels, H.264 encode)")
    for name, r in out["cases"].items():
        print(f"  {name:<48} {r['fps']:7.1f} fps ({r['codec']})")
    print(f"  1280x720 costs {out['hd_over_default_time']:.2f}x the time per frame of 640x360; wall lines and labels "
          f"cost {out['extras_cost_pct']:.0f} % at 640x360")


if __name__ == "__main__":
    main()
