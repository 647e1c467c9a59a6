"""Run a uniform random policy on an aam_mujoco dm_control task and write an MP4 of it.

    PYTHONPATH=. .venv/bin/python examples/suite_random.py --domain corridor --task three_obstacles \\
        --seconds 20 --out render/suite_three_obstacles.mp4

Frames come from ``physics.render(height, width, camera_id=...)`` (off-screen, EGL) and are written by
`aam_mujoco.viz.render.VideoWriter`. The video shows one frame every few control steps so that it plays at about
``--fps``; tasks with long control steps (the corridor ``_fields`` tasks: one slot, 2 s) give one frame per step.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from aam_mujoco.envs import suite
from aam_mujoco.viz.render import VideoWriter


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--domain", default="corridor", help=f"domain name ({', '.join(suite.DOMAINS)})")
    p.add_argument("--task", default="three_obstacles", help="task name (see aam_mujoco.envs.suite.TASKS_BY_DOMAIN)")
    p.add_argument("--seconds", type=float, default=10.0, help="simulated seconds (the episode's time limit)")
    p.add_argument("--out", type=Path, default=Path("render/suite_random.mp4"), help="MP4 file to write")
    p.add_argument("--camera", default="side", help="camera name (side, top, evtol<i>/chase)")
    p.add_argument("--width", type=int, default=640, help="frame width in pixels (even)")
    p.add_argument("--height", type=int, default=360, help="frame height in pixels (even)")
    p.add_argument("--fps", type=int, default=25, help="video frame rate")
    p.add_argument("--seed", type=int, default=0, help="seed of the task and of the policy")
    args = p.parse_args(argv)
    if not args.seconds > 0:
        p.error(f"--seconds must be > 0, got {args.seconds}")
    if args.width < 16 or args.height < 16 or args.width % 2 or args.height % 2:
        p.error(f"--width and --height must be even and >= 16, got {args.width}x{args.height}")
    if args.fps < 1:
        p.error(f"--fps must be >= 1, got {args.fps}")
    return args


def main(argv: Sequence[str] | None = None) -> dict:
    """Runs one episode with a random policy, writes the MP4; returns a summary (also printed)."""
    args = parse_args(argv)
    env = suite.load(args.domain, args.task, task_kwargs={"random": args.seed},
                     environment_kwargs={"time_limit": args.seconds})
    physics = env.physics
    names = [physics.model.id2name(i, "camera") for i in range(physics.model.ncam)]
    if args.camera not in names:
        raise ValueError(f"--camera {args.camera!r} does not exist in {args.domain}/{args.task}; "
                         f"allowed: {', '.join(names)}")
    spec = env.action_spec()
    rng = np.random.default_rng(args.seed)
    dt = env.control_timestep()
    every = max(1, round(1.0 / (args.fps * dt)))
    fps = max(1, round(1.0 / (every * dt)))
    rewards = []
    steps = 0
    with VideoWriter(args.out, args.width, args.height, fps) as video:
        time_step = env.reset()
        video.write(physics.render(args.height, args.width, camera_id=args.camera))
        while not time_step.last():
            time_step = env.step(rng.uniform(spec.minimum, spec.maximum, spec.shape))
            rewards.append(time_step.reward)
            steps += 1
            if steps % every == 0 or time_step.last():
                video.write(physics.render(args.height, args.width, camera_id=args.camera))
        frames = video.frames
    summary = {"domain": args.domain, "task": args.task, "steps": steps, "sim_seconds": physics.time(),
               "mean_reward": float(np.mean(rewards)) if rewards else 0.0, "final_discount": time_step.discount,
               "frames": frames, "fps": fps, "out": str(args.out)}
    print(" ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in summary.items()))
    return summary


if __name__ == "__main__":
    try:
        main()
    except ValueError as exc:
        sys.exit(f"error: {exc}")
