"""The `aam` command: run a scenario (fixed gains, a DQN policy or a digital-twin scheme), train the DQN, optimise a
SIM, run batches of cases and make the paper's figures."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import paths


def _add_run(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="fly a scenario headless; optionally render an MP4 and write metrics JSON")
    p.add_argument("scenario", help="scenario file, or the name of a shipped one (e.g. three_obstacles)")
    p.add_argument("--video", type=Path, default=None, help="write an MP4 here (H.264)")
    p.add_argument("--json", type=Path, default=None, help="write the result (series and metrics) as JSON here")
    p.add_argument("--seed", type=int, default=None, help="override the scenario seed")
    p.add_argument("--slots", type=int, default=None, help="fly only the first N slots")
    p.add_argument("--no-comm", action="store_true", help="skip the SIM optimisation (no rates)")
    p.add_argument("--policy", type=Path, default=None,
                   help="fly the gains of a trained DQN checkpoint (e.g. assets/policies/three_obstacles.pt)")
    p.add_argument("--scheme", default="fixed", choices=("fixed", "dqn", "dt", "predetermined", "no_comm"),
                   help="fixed gains (default), dqn (needs --policy or a committed policy), or a digital-twin "
                        "scheme of Alg. 5: dt, predetermined, no_comm")
    p.add_argument("--sync-every", type=int, default=None, help="digital-twin sync period f_re in slots (dt)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_run)


def _cmd_run(args: argparse.Namespace) -> int:
    from .runner import DivergenceError, run
    from .scenario import ScenarioError, load

    try:
        scenario = load(paths.scenario_path(args.scenario))
    except (ScenarioError, FileNotFoundError) as err:
        print(f"aam run: {err}", file=sys.stderr)
        return 2
    from .cases import policy_path

    scheme = "dqn" if args.policy is not None and args.scheme == "fixed" else args.scheme
    policy_file = args.policy
    if policy_file is None and scheme != "fixed":
        policy_file = policy_path(scenario.name)
        if policy_file is None and scheme == "dqn":
            print("aam run: --scheme dqn needs --policy (no committed policy in assets/policies/)", file=sys.stderr)
            return 2
    try:
        if scheme in ("dt", "predetermined", "no_comm"):
            from .twin import run_twin

            result = run_twin(scenario, scheme=scheme, seed=args.seed, sync_every=args.sync_every,
                              policy=policy_file, policy_no_comm=policy_path(scenario.name, no_comm=True),
                              slots=args.slots, video=args.video, progress=not args.quiet)
        else:
            policy = None
            if scheme == "dqn":
                from .envs.policy import checkpoint_policy

                policy = checkpoint_policy(policy_file, scenario)
            result = run(scenario, seed=args.seed, slots=args.slots, video=args.video, comm=not args.no_comm,
                         progress=not args.quiet, policy=policy, scheme=scheme)
    except (ValueError, FileNotFoundError) as err:  # CheckpointError and bad settings are ValueErrors
        print(f"aam run: {err}", file=sys.stderr)
        return 2
    except DivergenceError as err:
        if args.json is not None and err.result is not None:
            err.result.write_json(args.json)
            print(f"partial result written to {args.json}", file=sys.stderr)
        print(f"aam run: {err}", file=sys.stderr)
        return 3
    print(result.summary())
    if args.json is not None:
        result.write_json(args.json)
        print(f"metrics written to {args.json}")
    if args.video is not None:
        print(f"video written to {args.video}")
    return 0


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the DQN that retunes the field gains (Alg. 4) on a scenario")
    p.add_argument("scenario", help="scenario file, or the name of a shipped one")
    p.add_argument("--episodes", type=int, default=300, help="episodes in total (a resume runs the remaining ones)")
    p.add_argument("--out", type=Path, required=True, help="output folder: train_log.csv, checkpoint.pt, PNG")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-comm", action="store_true", help="drop the SIM-rate term of the reward (without Comm)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument("--eps-decay-steps", type=int, default=None, help="steps over which epsilon decays")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)


def _cmd_train(args: argparse.Namespace) -> int:
    from .envs.corridor_env import CorridorFieldsEnv
    from .learn import CheckpointError, DQNConfig, train
    from .scenario import ScenarioError, load

    try:
        scenario = load(paths.scenario_path(args.scenario))
    except (ScenarioError, FileNotFoundError) as err:
        print(f"aam train: {err}", file=sys.stderr)
        return 2
    if args.episodes < 1:
        print(f"aam train: --episodes must be >= 1, got {args.episodes}", file=sys.stderr)
        return 2
    config = None
    if not args.resume:
        steps = args.eps_decay_steps or max(200, args.episodes * scenario.time.slots // 2)
        config = DQNConfig(eps_decay_steps=steps)
    comm = not args.no_comm

    def make_env():
        return CorridorFieldsEnv(scenario, comm=comm)

    try:
        summary = train(make_env, args.episodes, args.out, config=config, seed=args.seed, resume=args.resume,
                        progress=not args.quiet, torch_threads=1)
    except CheckpointError as err:
        print(f"aam train: {err}", file=sys.stderr)
        return 2
    print(summary)
    return 0


def _add_sim(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="optimise the SIM for positions and compare joint, phase-only, power-only, MIMO")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--scenario", help="use this scenario's [sim] settings and its corridor centreline")
    src.add_argument("--positions", type=Path, help=".npy or .csv file of positions, shape (N, M, 3) or (N, 3M)")
    p.add_argument("--slots", type=int, default=None, help="number of slots along the centreline (default: scenario)")
    p.add_argument("--restarts", type=int, default=3, help="seeded random restarts of the joint optimisation")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=None, help="write the comparison as JSON here")
    p.set_defaults(func=_cmd_sim)


def _load_positions(path: Path):
    import numpy as np

    if path.suffix == ".npy":
        arr = np.load(path, allow_pickle=False)
    else:
        arr = np.loadtxt(path, delimiter=",", ndmin=2)
    if arr.ndim == 2:
        if arr.shape[1] % 3:
            raise ValueError(f"{path}: positions need 3 columns per eVTOL, got {arr.shape[1]} columns")
        arr = arr.reshape(arr.shape[0], -1, 3)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"{path}: positions must have shape (N, M, 3) or (N, 3M), got {arr.shape}")
    return arr


def centreline_positions(scenario, slots: int | None = None):
    """(N, M, 3) positions of the platoon flown along its lanes of the corridor, evenly over N slots."""
    import numpy as np

    corridor = scenario.build_corridor()
    n = scenario.time.slots if slots is None else int(slots)
    if n < 1:
        raise ValueError(f"--slots must be >= 1, got {n}")
    lanes = scenario.lanes()
    s = np.linspace(0.0, corridor.length, n)
    return np.stack([corridor.lane_points(np.full(len(lanes), si), lanes) for si in s])


def _cmd_sim(args: argparse.Namespace) -> int:
    from .comm import SimChannel, SimConfig
    from .comm.compare import compare_sim_schemes, format_table
    from .scenario import ScenarioError, load

    try:
        if args.scenario:
            scenario = load(paths.scenario_path(args.scenario))
            config = scenario.sim
            positions = centreline_positions(scenario, args.slots)
        else:
            config = SimConfig()
            positions = _load_positions(args.positions)
        comparison = compare_sim_schemes(SimChannel(config), positions, restarts=args.restarts, seed=args.seed)
    except (ScenarioError, FileNotFoundError, ValueError) as err:
        print(f"aam sim: {err}", file=sys.stderr)
        return 2
    print(format_table(comparison))
    if args.json is not None:
        from .io import write_json_atomic

        write_json_atomic(args.json, comparison.to_dict())
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the `aam` command."""
    parser = argparse.ArgumentParser(prog="aam", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    _add_run(sub)
    _add_train(sub)
    _add_sim(sub)
    from .batch import add_batch_parser
    from .figures import add_figures_parser

    add_batch_parser(sub)
    add_figures_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `aam` console script."""
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())

