"""Cost of one composite-field guidance call, ``fields.acceleration`` (µs per call).

Baseline, measured in the same run: the same acceleration assembled from the public per-term functions
(target/separation/communication/obstacle/corridor/ground gradients, damping, bypass, limits), which is what
``acceleration`` fuses. States: the five_obstacles scenario's platoon at its entry (no obstacle near), 250 m in
(bypass active), and beside an obstacle; also without obstacles and for a 10-eVTOL platoon.

    python benchmarks/fields.py [--quick] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aam_mujoco import scenario as S  # noqa: E402
from aam_mujoco.guidance import fields as F  # noqa: E402
from aam_mujoco.guidance.corridor import Corridor  # noqa: E402


def per_term(q, v, gains, cor, p, centres, radii, lanes, active):
    """The acceleration assembled from the public per-term functions (the baseline)."""
    cp = cor.closest(q)
    tg = F.target_points(q, cor, p, lanes, cp)
    nav = -F.target_gradient(q, gains, tg, p) - F.communication_gradient(q, gains, p)
    nav += F.damping_acceleration(v, cp.tangent, F.reference_speed(cp.s, cor.length, p), p, cp.curvature)
    safe = -(F.separation_gradient(q, gains, p) + F.obstacle_gradient(q, centres, radii, p, active)
             + F.corridor_gradient(q, cor, p, cp) + F.ground_gradient(q, p))
    lift = F.bypass_acceleration(nav, q, v, cp, centres, radii, p, active)
    return F.limit_acceleration(nav + lift + safe, v, p)


def time_call(fn, number: int, repeat: int) -> float:
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions (well under a minute)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    number, repeat = (500, 3) if args.quick else (3000, 7)
    scn = S.load("five_obstacles", with_sim=False)
    cor, p = scn.build_corridor(), scn.fields
    entry, _ = scn.entry_exit()
    lanes, v, g = scn.lanes(), scn.initial_velocities(), scn.gains()
    centres, radii, active = scn.obstacle_positions(0.0), scn.obstacle_radii(), scn.obstacle_active(0.0)
    cases = {
        "M3_O5_entry": (entry, v, g, centres, radii, lanes, active),
        "M3_O5_bypass": (entry + [250.0, 0.0, 0.0], v, g, centres, radii, lanes, active),
        "M3_O5_beside": (entry + [800.0, 0.0, 60.0], v, g, centres, radii, lanes, active),
        "M3_O0": (entry, v, g, None, None, lanes, None),
    }
    lanes10 = Corridor.lane_offsets(10, 25.0, "triangle")
    entry10 = cor.lane_points(np.zeros(10), lanes10)
    cases["M10_O5_bypass"] = (entry10 + [250.0, 0.0, 0.0], np.tile(v[:1], (10, 1)), np.ones((10, 3)), centres,
                              radii, lanes10, active)
    out: dict[str, float] = {}
    for name, (q, vv, gg, c, r, ln, act) in cases.items():
        fused = F.acceleration(q, vv, gg, cor, p, c, r, lanes=ln, active=act)
        base = per_term(q, vv, gg, cor, p, c, r, ln, act)
        np.testing.assert_allclose(fused, base, rtol=1e-10, atol=1e-10)
        out[f"{name}_acceleration_us"] = time_call(
            lambda q=q, vv=vv, gg=gg, c=c, r=r, ln=ln, act=act: F.acceleration(q, vv, gg, cor, p, c, r, lanes=ln,
                                                                               active=act), number, repeat)
        out[f"{name}_per_term_us"] = time_call(
            lambda q=q, vv=vv, gg=gg, c=c, r=r, ln=ln, act=act: per_term(q, vv, gg, cor, p, c, r, ln, act),
            number, repeat)
        out[f"{name}_speedup"] = out[f"{name}_per_term_us"] / out[f"{name}_acceleration_us"]
    out["closest_M3_us"] = time_call(lambda: cor.closest(entry), number, repeat)
    if args.json:
        print(json.dumps(out))
        return
    print(f"{'state':16s} {'acceleration':>14s} {'per-term (baseline)':>20s} {'speed-up':>9s}")
    for name in cases:
        print(f"{name:16s} {out[f'{name}_acceleration_us']:11.1f} us {out[f'{name}_per_term_us']:17.1f} us "
              f"{out[f'{name}_speedup']:8.2f}x")
    print(f"Corridor.closest, M=3: {out['closest_M3_us']:.1f} us")


if __name__ == "__main__":
    main()
