"""`aam figures`: make the paper's Section V figures (image + CSV each, figures.json with the headline numbers).
See docs/cli.md."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from aam_mujoco.cli.common import EXIT_INTERRUPTED, POS, UsageError, check_out_folder
from aam_mujoco.cli.signals import interrupt_cause, interruptible

__all__ = ["add_parser"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Adds `aam figures` to the `aam` subparsers."""
    from aam_mujoco.figures import FIGURES

    p = sub.add_parser(
        "figures", help="make the paper's Section V figures (PNG + CSV each, figures.json with the headline numbers)",
        description="aam figures: run (or read from a batch folder) what each figure of the paper's Section V "
                    "needs and write <out>/<name>.png, <out>/<name>.csv and <out>/figures.json. Figures: "
                    + ", ".join(FIGURES) + ".")
    p.add_argument("--quick", action="store_true",
                   help="2 seeds, 1 SIM restart, fewer L/spacing values, 0/2/4 syncs (a few minutes on 2 cores)")
    p.add_argument("--out", type=Path, default=Path("render") / "figures",
                   help="output folder")
    p.add_argument("--from-batch", type=Path, default=None, metavar="DIR",
                   help="read the multi-seed figures' results from the batch folder(s) in DIR, run nothing for them")
    p.add_argument("--seeds", type=POS, default=None,
                   help="seeds of the multi-seed figures (default 10; --quick 2)")
    p.add_argument("--workers", type=POS, default=2, help="batch worker processes (1 runs in-process)")
    p.add_argument("--only", default=None, metavar="NAME[,NAME]", help="make only these figures")
    p.add_argument("--logs", type=Path, default=None, metavar="DIR",
                   help="training logs for dqn_convergence (default assets/policies)")
    p.add_argument("--policy", type=Path, default=None, metavar="PATH",
                   help="DQN checkpoint for trajectories_dqn (default assets/policies/three_obstacles.pt)")
    p.add_argument("--format", default="png", choices=("png", "pdf", "svg"), help="image format (default png)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_figures)


@interruptible("aam figures")
def _cmd_figures(args: argparse.Namespace) -> int:
    """`aam figures`: exit code 0 every figure made, 1 some figure not made (see figures.json), 2 bad input or
    matplotlib missing, 130 interrupted."""
    from aam_mujoco.figures import FiguresError, FigureSettings, run_figures

    check_out_folder("--out", args.out)
    try:
        changes: dict[str, Any] = {"workers": args.workers}
        if args.seeds is not None:
            changes["seeds"] = args.seeds
        if args.logs is not None:
            changes["logs_dir"] = args.logs
        if args.policy is not None:
            changes["policy"] = args.policy
        settings = FigureSettings.quick(**changes) if args.quick else FigureSettings(**changes)
        only = None if args.only is None else [s.strip() for s in args.only.split(",") if s.strip()]
        report = run_figures(args.out, args.quick, settings=settings, from_batch=args.from_batch, only=only,
                             progress=None if args.quiet else sys.stderr, fmt=args.format)
    except (FiguresError, ValueError) as err:
        raise UsageError(str(err)) from None
    except KeyboardInterrupt as err:
        text = str(err) if str(err) and str(err) != interrupt_cause(err) else ""
        print(f"aam figures: interrupted ({interrupt_cause(err)}){f': {text}' if text else ''}; rerun the same "
              "command to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    for name, (png, csv_path) in report.made.items():
        print(f"{name}: {png} {csv_path}")
    for name, message in report.errors.items():
        print(f"{name}: NOT MADE: {message}")
    print(f"{len(report.made)} figure(s) made, {len(report.errors)} not made, {report.wall_s:.1f} s; "
          f"headline numbers in {report.summary}")
    return 1 if report.errors else 0
