"""Physics speed: simulated seconds per wall-clock second for M eVTOLs, controller in the loop vs bare mj_step.

For M = 1, 3, 10 hovering eVTOLs (2 m offset start, outer PD loop at 20 Hz), measured in the same run:

* ``loop``: ThrustController -> World.set_rotor_thrusts -> World.step() at every physics step (200 Hz at the
  default 0.005 s timestep), wind drag included: the path the runner uses;
* ``loop/2``: the same with the attitude controller at half the physics rate (World.step(2), controls held);
* ``bare``: ``mujoco.mj_step(model, data, nstep)`` on the same model with constant (hover) controls;
* ``loop+E``: ``loop`` with the energy accounting (rotor power, battery) and moderate Dryden turbulence on, every
  physics step, measured interleaved with ``loop`` (whose world has them off): ``energy_cost`` = loop / loop+E - 1;
  and, steadier on a shared machine, ``energy_cost_step``: the same two loops as calls, the best CPU time per step of
  21 (``--quick``; 41) interleaved blocks of 200 (400) steps;

and the ratio bare / loop, plus the per-call cost of the controller, of World.step and of one mj_step.
Single-threaded (BLAS threads pinned to 1).  ``--quick`` finishes in well under a minute; ``--json`` prints one
JSON object with the same figures.

    PYTHONPATH=. .venv/bin/python benchmarks/physics.py [--quick] [--json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from aam_mujoco.physics.atmosphere import KT, Dryden  # noqa: E402
from aam_mujoco.physics.control import ThrustController, position_hold_acceleration  # noqa: E402
from aam_mujoco.physics.world import WorldSpec, build  # noqa: E402
from aam_mujoco.scenario import EnergyConfig  # noqa: E402

mujoco = importlib.import_module("mujoco")   # after aam_mujoco, which chooses the GL backend first

GUIDANCE_HZ = 20.0


def _world(count: int, timestep: float, atmosphere: bool = False):
    """The hover world; `atmosphere`: with the energy accounting and moderate Dryden turbulence."""
    hold = np.column_stack([40.0 * np.arange(count), np.zeros(count), np.full(count, 80.0)])
    world = build(WorldSpec(positions=hold + np.array([1.2, -1.2, 1.0]), timestep=timestep,
                            energy=EnergyConfig() if atmosphere else None))
    if atmosphere:
        world.set_turbulence(Dryden(count, timestep, 30.0 * KT, np.random.default_rng(0)))
    return world, hold


def _clock() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def _rates(sim_s: float, start: tuple[float, float]) -> tuple[float, float]:
    """Simulated seconds per wall-clock second and per CPU second of this process since ``start``."""
    wall, cpu = time.perf_counter() - start[0], time.process_time() - start[1]
    return sim_s / wall, sim_s / max(cpu, 1e-9)


def _loop(count: int, sim_s: float, control_every: int, timestep: float,
          atmosphere: bool = False) -> tuple[tuple[float, float], float]:
    """Closed loop; returns ((x real time by wall clock, by CPU time), worst hold error at the end in m)."""
    world, hold = _world(count, timestep, atmosphere)
    ctrl = ThrustController(world.vehicle, count, dt=world.timestep * control_every)
    V = world.views
    yaw = np.zeros(count)
    steps = int(round(sim_s / world.timestep / control_every))
    per_guidance = max(1, int(round(1.0 / (GUIDANCE_HZ * world.timestep * control_every))))
    accel = np.zeros((count, 3))
    t0 = _clock()
    for k in range(steps):
        if k % per_guidance == 0:
            accel = position_hold_acceleration(V.positions, V.velocities, hold, kp=1.0, kd=2.0, a_max=3.0)
        world.set_rotor_thrusts(ctrl(accel, yaw, V.rotations, V.angular_velocities, velocities=V.velocities))
        world.step(control_every)
    rates = _rates(steps * control_every * world.timestep, t0)
    return rates, float(np.linalg.norm(world.positions - hold, axis=1).max())


def _loop_step(world, hold: np.ndarray):
    """One closed-loop physics step of `world` (the position hold at 20 Hz, controller, set_rotor_thrusts,
    World.step), as a call: the `_loop` of one step, so that the eVTOLs keep hovering however long it is timed."""
    ctrl = ThrustController(world.vehicle, world.count, dt=world.timestep)
    V = world.views
    yaw = np.zeros(world.count)
    per_guidance = max(1, int(round(1.0 / (GUIDANCE_HZ * world.timestep))))
    state = {"k": 0, "accel": np.zeros((world.count, 3))}

    def step() -> None:
        if state["k"] % per_guidance == 0:
            state["accel"] = position_hold_acceleration(V.positions, V.velocities, hold, kp=1.0, kd=2.0, a_max=3.0)
        state["k"] += 1
        world.set_rotor_thrusts(ctrl(state["accel"], yaw, V.rotations, V.angular_velocities, velocities=V.velocities))
        world.step()
    return step


def _energy_cost(count: int, timestep: float, blocks: int, steps: int) -> tuple[float, float]:
    """(loop µs, loop+E µs) per step: the best CPU time of `blocks` interleaved blocks of `steps` steps each."""
    off, hold = _world(count, timestep)
    on, _ = _world(count, timestep, True)
    calls = (_loop_step(off, hold), _loop_step(on, hold))
    best = [np.inf, np.inf]
    for _ in range(blocks):
        for k, fn in enumerate(calls):
            t0 = time.process_time()
            for _ in range(steps):
                fn()
            best[k] = min(best[k], (time.process_time() - t0) / steps)
    return best[0] * 1e6, best[1] * 1e6


def _bare(count: int, sim_s: float, timestep: float) -> tuple[float, float]:
    world, _ = _world(count, timestep)
    m, d = world.model, world.data
    steps = int(round(sim_s / world.timestep))
    t0 = _clock()
    mujoco.mj_step(m, d, steps)
    return _rates(steps * world.timestep, t0)


def _per_call(count: int, calls: int, timestep: float) -> dict[str, float]:
    """Microseconds per call of the pieces of one closed-loop step (best of 5 blocks).

    The controller is timed on the state reached after 2 s of closed-loop flight (plain allocation) and on a
    90 deg heading step (the yaw demand exceeds the rotors' authority: the priority mixing runs); World.step and
    mj_step are timed hovering in trim.
    """
    world, hold = _world(count, timestep)
    ctrl = ThrustController(world.vehicle, count, dt=world.timestep)
    V = world.views
    yaw = np.zeros(count)
    turn = np.full(count, 0.5 * np.pi)
    for _ in range(int(2.0 / world.timestep)):
        accel = position_hold_acceleration(V.positions, V.velocities, hold)
        world.set_rotor_thrusts(ctrl(accel, yaw, V.rotations, V.angular_velocities, velocities=V.velocities))
        world.step()
    flying = (accel, world.rotations, world.angular_velocities, world.velocities)
    trim, _ = _world(count, timestep)  # a fresh world starts level, at rest, motors at hover thrust
    trim_e, _ = _world(count, timestep, True)
    u = trim.rotor_thrusts
    pieces = {
        "controller_us": lambda: ctrl(flying[0], yaw, flying[1], flying[2], velocities=flying[3]),
        "controller_saturated_us": lambda: ctrl(flying[0], turn, flying[1], flying[2], velocities=flying[3]),
        "set_thrusts_us": lambda: trim.set_rotor_thrusts(u),
        "world_step_us": trim.step,
        "world_step_energy_us": trim_e.step,
        "mj_step_us": lambda: mujoco.mj_step(trim.model, trim.data),
    }
    best = dict.fromkeys(pieces, np.inf)
    for _ in range(7):                          # the pieces interleaved: each block under the same load
        for name, fn in pieces.items():
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / calls)
    return {name: b * 1e6 for name, b in best.items()}


def run(quick: bool, timestep: float = 0.005) -> dict:
    # short measurements, many repeats, best kept: on a shared machine the best window is the uncontended one
    sim_s = 1.5 if quick else 4.0
    repeats = 3 if quick else 7
    calls = 500 if quick else 1000
    rows = []
    for count in (1, 3, 10):
        pairs = [(_loop(count, sim_s, 1, timestep)[0], _loop(count, sim_s, 1, timestep, True)[0])
                 for _ in range(repeats)]                           # interleaved: the same load for both
        loop = np.max([a for a, _ in pairs], axis=0)
        loop_e = np.max([b for _, b in pairs], axis=0)
        loop2 = np.max([_loop(count, sim_s, 2, timestep)[0] for _ in range(repeats)], axis=0)
        bare = np.max([_bare(count, sim_s, timestep) for _ in range(repeats)], axis=0)
        hold_error = _loop(count, 6.0 if quick else 15.0, 1, timestep)[1]
        row = {"count": count, "loop_x_realtime": loop[0], "loop_half_rate_x_realtime": loop2[0],
               "bare_mj_step_x_realtime": bare[0], "bare_over_loop": bare[0] / loop[0],
               "loop_x_cpu": loop[1], "loop_half_rate_x_cpu": loop2[1], "bare_mj_step_x_cpu": bare[1],
               "bare_over_loop_cpu": bare[1] / loop[1], "hold_error_m": hold_error,
               "loop_energy_x_realtime": loop_e[0], "loop_energy_x_cpu": loop_e[1],
               "energy_cost": loop[0] / loop_e[0] - 1.0, "energy_cost_cpu": loop[1] / loop_e[1] - 1.0}
        row.update(_per_call(count, calls, timestep))
        off_us, on_us = _energy_cost(count, timestep, 21 if quick else 41, 200 if quick else 400)
        row.update(loop_step_us=off_us, loop_energy_step_us=on_us, energy_cost_step=on_us / off_us - 1.0)
        rows.append(row)
    return {
        "benchmark": "physics",
        "timestep_s": timestep,
        "integrator": "implicitfast",
        "guidance_hz": GUIDANCE_HZ,
        "simulated_s_per_measurement": sim_s,
        "repeats": repeats,
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "cpu": platform.processor() or platform.machine(),
        "load_average_1min": os.getloadavg()[0],
        "cpus": os.cpu_count(),
        "results": rows,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short measurements (well under a minute)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    parser.add_argument("--timestep", type=float, default=0.005,
                        help="physics timestep in s (the shipped scenarios use 0.01: 100 Hz physics and control)")
    args = parser.parse_args()
    res = run(args.quick, args.timestep)
    if args.json:
        print(json.dumps(res))
        return
    print(f"aam-mujoco physics: timestep {res['timestep_s']} s ({res['integrator']}), guidance {GUIDANCE_HZ:g} Hz, "
          f"{res['simulated_s_per_measurement']:g} s simulated per measurement, best of {res['repeats']}; "
          f"mujoco {res['mujoco']}, numpy {res['numpy']}, load average {res['load_average_1min']:.2f}")
    print("simulated seconds per wall-clock second (x real time), and per CPU second of this process [in brackets]:")
    print(f"{'M':>3} {'loop':>13} {'loop/2':>13} {'bare':>13} {'bare/loop':>10} | {'ctrl us':>7} {'step us':>7} "
          f"{'mj_step us':>10} {'set us':>6} {'ctrl sat us':>11} | {'hold err m':>10} | {'loop+E':>13} "
          f"{'cost':>6} {'step':>6}")
    for r in res["results"]:
        print(f"{r['count']:>3} {r['loop_x_realtime']:>6.0f} [{r['loop_x_cpu']:>4.0f}] "
              f"{r['loop_half_rate_x_realtime']:>6.0f} [{r['loop_half_rate_x_cpu']:>4.0f}] "
              f"{r['bare_mj_step_x_realtime']:>6.0f} [{r['bare_mj_step_x_cpu']:>4.0f}] {r['bare_over_loop']:>10.2f} | "
              f"{r['controller_us']:>7.1f} {r['world_step_us']:>7.1f} {r['mj_step_us']:>10.1f} "
              f"{r['set_thrusts_us']:>6.1f} {r['controller_saturated_us']:>11.1f} | {r['hold_error_m']:>10.3f} | "
              f"{r['loop_energy_x_realtime']:>6.0f} [{r['loop_energy_x_cpu']:>4.0f}] {100 * r['energy_cost']:>5.1f}% "
              f"{100 * r['energy_cost_step']:>5.1f}%")
    print("loop: controller + World.step every physics step; loop/2: controller every 2nd step (World.step(2)); "
          "bare: mj_step(nstep) with constant controls; us: wall-clock per call (ctrl sat: rotor limits binding); "
          "loop+E: loop with the energy accounting and Dryden turbulence on, cost: its extra time (step: from "
          "interleaved blocks of steps, CPU time)")


if __name__ == "__main__":
    main()
