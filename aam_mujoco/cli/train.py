"""`aam train SCENARIO --out DIR`: train the DQN that retunes the field gains (Alg. 4), resumable; ends with the
summary table and the convergence plot. See docs/cli.md."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from aam_mujoco.cli.common import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    NONNEG,
    POS,
    UsageError,
    check_distinct,
    check_out_folder,
    folder_outputs,
    load_scenario,
    scenario_input,
)
from aam_mujoco.cli.signals import interrupt_cause, interruptible

__all__ = ["CONVERGENCE_NAME", "add_parser"]

CONVERGENCE_NAME = "convergence.png"
"""The convergence plot `aam train` writes into --out (mean deviation and return per episode, moving average 10)."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Adds `aam train` to the `aam` subparsers."""
    p = sub.add_parser("train", help="train the DQN that retunes the field gains (Alg. 4) on a scenario",
                       description="aam train SCENARIO --out DIR: train the DQN (Alg. 4); Ctrl-C saves the "
                                   "checkpoint and --resume continues. A folder holding a trained run is refused "
                                   "unless --resume or --overwrite is given.")
    p.add_argument("scenario", help="scenario file, or the name of a shipped one")
    p.add_argument("--episodes", type=POS, default=300,
                   help="episodes in total (a resume runs the remaining ones)")
    p.add_argument("--out", type=Path, required=True, help="output folder: train_log.csv, checkpoint.pt, PNG")
    p.add_argument("--seed", type=NONNEG, default=0, help="training seed (agent, replay, episode seeds)")
    p.add_argument("--no-comm", action="store_true", help="drop the SIM-rate term of the reward (without Comm)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument("--overwrite", action="store_true", help="replace the trained run in OUT (its files are lost)")
    p.add_argument("--eps-decay-steps", type=POS, default=None,
                   help="steps over which epsilon decays (on --resume: applied from the next episode, recorded)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)


def _scenario_digest(scenario: Any) -> str:
    """A digest of the validated scenario (every field but the file it came from)."""
    import dataclasses
    import hashlib

    text = repr([getattr(scenario, f.name) for f in dataclasses.fields(scenario) if f.name != "source"])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _train_outputs() -> list[str]:
    """The names of the files `aam train` writes into --out."""
    from aam_mujoco.learn.logs import EVAL_NAME, LOG_NAME
    from aam_mujoco.learn.resume import CHECKPOINT_NAME

    return [CHECKPOINT_NAME, CHECKPOINT_NAME + ".json", LOG_NAME, EVAL_NAME, CONVERGENCE_NAME]


def _check_train_out(args: argparse.Namespace) -> None:
    """UsageError for an --out that is not a writable folder, or that holds a trained run without --resume or
    --overwrite (which would be deleted)."""
    from aam_mujoco.learn import trained_run

    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite conflict: continue the run in --out, or replace it")
    check_out_folder("--out", args.out)
    held = trained_run(args.out)
    if held and not (args.resume or args.overwrite):
        raise UsageError(f"--out {args.out} holds a trained run ({held}); give --resume to continue it or "
                         f"--overwrite to replace it")


@interruptible("aam train")
def _cmd_train(args: argparse.Namespace) -> int:
    """`aam train`, holding OUT/.train.lock: a second `aam train` into the same --out is refused (exit 2)."""
    from aam_mujoco.learn.resume import TRAIN_LOCK
    from aam_mujoco.util.io import FolderBusyError, folder_lock

    if args.resume and args.overwrite:
        raise UsageError("--resume and --overwrite conflict: continue the run in --out, or replace it")
    check_out_folder("--out", args.out)
    check_distinct({"SCENARIO": scenario_input(args.scenario)}, folder_outputs("--out", args.out, _train_outputs()))
    scenario = load_scenario(args.scenario)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        with folder_lock(args.out, TRAIN_LOCK, "another aam train"):
            return _train_locked(args, scenario)
    except FolderBusyError as err:
        raise UsageError(str(err)) from None


def _train_locked(args: argparse.Namespace, scenario: Any) -> int:
    from aam_mujoco.cli.reports import train_summary_table
    from aam_mujoco.envs.corridor_env import CorridorFieldsEnv
    from aam_mujoco.figures.dqn import plot_convergence
    from aam_mujoco.learn import DQNConfig, TrainingInterrupted, train
    from aam_mujoco.learn.resume import resume_note

    _check_train_out(args)
    note = resume_note(args.out) if args.resume else None
    if note:
        print(f"aam train: {note}", file=sys.stderr)
    config = None
    if not args.resume:
        steps = args.eps_decay_steps or max(200, args.episodes * scenario.time.slots // 2)
        config = DQNConfig(eps_decay_steps=steps)
    changes = {"eps_decay_steps": args.eps_decay_steps} if args.resume and args.eps_decay_steps else None
    comm = not args.no_comm
    info = {"scenario": scenario.name, "scenario_digest": _scenario_digest(scenario), "comm": comm}

    def make_env():
        return CorridorFieldsEnv(scenario, comm=comm)

    try:
        summary = train(make_env, args.episodes, args.out, config=config, seed=args.seed, resume=args.resume,
                        progress=not args.quiet, torch_threads=1, run_info=info, resume_changes=changes)
    except TrainingInterrupted as err:
        print(f"aam train: {err} ({interrupt_cause(err)}); rerun with --resume to continue", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ValueError as err:  # CheckpointError, another seed, scenario or reward than the checkpoint's
        raise UsageError(str(err)) from None
    for change in summary.config_changes:
        print(f"aam train: on resume, {change}; recorded in the checkpoint", file=sys.stderr)
    convergence = plot_convergence(summary.log_path, args.out / CONVERGENCE_NAME)
    print(train_summary_table(summary, convergence))
    return EXIT_OK
