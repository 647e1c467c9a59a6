"""`aam sim`: optimise the SIM for a scenario's centreline or a positions file and compare joint, phase-only,
power-only and MIMO under each objective. See docs/cli.md and docs/sim.md."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from aam_mujoco.cli.common import (
    NONNEG,
    POS,
    UsageError,
    check_distinct,
    check_outputs,
    load_scenario,
    scenario_input,
)

__all__ = ["add_parser", "load_positions"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Adds `aam sim` to the `aam` subparsers."""
    p = sub.add_parser("sim", help="optimise the SIM for positions and compare joint, phase-only, power-only, MIMO "
                                   "under each objective (sum rate, proportional fairness)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--scenario", help="use this scenario's [sim] settings and its corridor centreline")
    src.add_argument("--positions", type=Path, help=".npy or .csv file of positions, shape (N, M, 3) or (N, 3M)")
    p.add_argument("--slots", type=POS, default=None,
                   help="number of slots along the centreline (default: scenario)")
    p.add_argument("--restarts", type=NONNEG, default=3, help="seeded random restarts of the joint optimisation")
    p.add_argument("--seed", type=NONNEG, default=0, help="seed of the random restarts")
    p.add_argument("--json", type=Path, default=None, help="write the comparison as JSON here")
    p.set_defaults(func=_cmd_sim)


def _cmd_sim(args: argparse.Namespace) -> int:
    from aam_mujoco.comm import OBJECTIVES, SimChannel, SimConfig
    from aam_mujoco.comm.comparison import compare_sim_schemes, format_table
    check_outputs(json=args.json)
    check_distinct({"--scenario": scenario_input(args.scenario), "--positions": args.positions}, {"--json": args.json})
    if args.positions is not None and args.slots is not None:
        raise UsageError("--slots conflicts with --positions (the positions file gives the slots)")
    try:
        if args.scenario:
            scenario = load_scenario(args.scenario)
            config = scenario.sim
            n = scenario.time.slots if args.slots is None else int(args.slots)
            positions = scenario.lane_positions(np.linspace(0.0, scenario.build_corridor().length, n))
        else:
            config = SimConfig()
            positions = load_positions(args.positions)
        channel = SimChannel(config)
        comparisons = {objective: compare_sim_schemes(channel, positions, objective=objective,
                                                      restarts=args.restarts, seed=args.seed)
                       for objective in OBJECTIVES}
    except (OSError, ValueError) as err:
        raise UsageError(str(err)) from None
    for objective, comparison in comparisons.items():
        station = " (the station's)" if objective == config.objective else ""
        print(f"objective: {objective}{station}\n{format_table(comparison)}\n")
    if args.json is not None:
        from aam_mujoco.util.io import write_json_atomic

        write_json_atomic(args.json, {k: c.to_dict() for k, c in comparisons.items()})
    return 0


def load_positions(path: Path) -> np.ndarray:
    """eVTOL positions (N, M, 3) in metres from a .npy file (no pickles) or a CSV of N rows of 3M numbers (x, y, z per
    eVTOL); ValueError naming the file when the shape is not that, or when it is not a regular file of at most
    POSITIONS_MAX_BYTES."""
    import io

    from aam_mujoco.util.inputs import POSITIONS_MAX_BYTES, read_input_bytes

    path = Path(path)
    data = read_input_bytes(path, "--positions", POSITIONS_MAX_BYTES)
    if path.suffix == ".npy":
        arr = np.load(io.BytesIO(data), allow_pickle=False)
    else:
        arr = np.loadtxt(io.StringIO(data.decode("utf-8", errors="replace")), delimiter=",", ndmin=2)
    if arr.ndim == 2:
        if arr.shape[1] % 3:
            raise ValueError(f"{path}: positions need 3 columns per eVTOL, got {arr.shape[1]} columns")
        arr = arr.reshape(arr.shape[0], -1, 3)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"{path}: positions must have shape (N, M, 3) or (N, 3M), got {arr.shape}")
    return arr
