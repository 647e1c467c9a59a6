"""`aam twin compare`: the digital-twin schemes (dt, predetermined, no_comm) over seeds, and the deviation against
the number of syncs. See docs/cli.md."""

from __future__ import annotations

import argparse

from aam_mujoco.cli.common import POS, UsageError, load_scenario
from aam_mujoco.cli.signals import interruptible

__all__ = ["add_parser"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Adds `aam twin compare` to the `aam` subparsers."""
    from aam_mujoco.comm import OBJECTIVES

    p = sub.add_parser("twin", help="digital-twin tools: `aam twin compare` (dt / predetermined / no_comm)")
    twin_sub = p.add_subparsers(dest="twin_command", required=True)
    c = twin_sub.add_parser(
        "compare", help="compare dt, predetermined and no_comm over seeds, and the deviation against the syncs",
        description="aam twin compare: dt / predetermined / no_comm on each scenario over seeds 0..N-1 (sum rate, "
                    "mean deviation, link statistics, paired differences) and the mean deviation against the "
                    "number of syncs on three_obstacles.")
    c.add_argument("--scenarios", nargs="+", default=["three_obstacles", "five_obstacles"],
                   help="scenario files or shipped scenarios' names")
    c.add_argument("--seeds", type=POS, default=10, help="number of seeds (0..n-1)")
    c.add_argument("--policy", default="auto", help="auto | rule | fixed | PATH to a DQN checkpoint")
    c.add_argument("--policy-no-comm", default="auto", help="auto | fixed | PATH (used by no_comm)")
    c.add_argument("--objective", default=None, choices=OBJECTIVES,
                   help="the station's SIM objective (default: each scenario's [sim] objective)")
    c.add_argument("--sync-every", type=POS, default=10, help="sync period f_re of the dt scheme, in slots")
    c.add_argument("--slots", type=POS, default=None, help="fly only the first N slots (default: every slot)")
    c.add_argument("--no-disturbances", action="store_true", help="keep the scenarios' own disturbances")
    c.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    c.set_defaults(func=_cmd_twin_compare)


@interruptible("aam twin compare")
def _cmd_twin_compare(args: argparse.Namespace) -> int:
    import json

    from aam_mujoco.twin import COMPARE_DISTURBANCES, compare_schemes, format_comparison
    from aam_mujoco.util.io import to_jsonable

    pol: object = None if args.policy == "fixed" else args.policy
    pol_nc: object = None if args.policy_no_comm == "fixed" else args.policy_no_comm
    for name in args.scenarios:
        load_scenario(name)  # every scenario checked before the first flight
    try:
        res = compare_schemes(args.scenarios, tuple(range(args.seeds)),
                              disturbances=None if args.no_disturbances else COMPARE_DISTURBANCES, policy=pol,
                              policy_no_comm=pol_nc, objective=args.objective, sync_every=args.sync_every,
                              slots=args.slots, progress=not args.json)
    except (ValueError, FileNotFoundError) as err:
        raise UsageError(str(err)) from None
    if args.json:
        print(json.dumps(to_jsonable(res)))
    else:
        print(format_comparison(res))
    return 0
