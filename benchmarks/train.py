"""DQN training speed: environment steps per second (one step = one 2-s slot of MuJoCo flight, with and without the
SIM), DQN updates per second (batch 64, one torch thread and torch's default), and the wall time of the training
runs behind the committed policies (read from their train_log.csv in assets/policies/).

    python benchmarks/train.py [--quick] [--json]
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import time

import numpy as np
import torch

from aam_mujoco.envs.corridor_env import CorridorFieldsEnv
from aam_mujoco.flight.retune import N_ACTIONS
from aam_mujoco.learn import DQNAgent, DQNConfig
from aam_mujoco.util.paths import assets_dir


def env_steps_per_s(scenario: str, comm: bool, episodes: int) -> dict:
    env = CorridorFieldsEnv(scenario, comm=comm)
    steps = 0
    t0 = time.perf_counter()
    for ep in range(episodes):
        env.reset(seed=ep)
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            steps += 1
            done = term or trunc
    wall = time.perf_counter() - t0
    env.close()
    return {"steps": steps, "wall_s": wall, "steps_per_s": steps / wall,
            "realtime_x": steps * env.scenario.time.slot_s / wall}


def updates_per_s(threads: int, n: int) -> float:
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        agent = DQNAgent(28, N_ACTIONS, config=DQNConfig(batch_size=64, learning_starts=0), seed=0)
        rng = np.random.default_rng(0)
        for _ in range(300):
            o = rng.standard_normal((3, 28)).astype(np.float32)
            agent.observe(o, rng.integers(0, 27, 3), rng.standard_normal(3), o, False)
        for _ in range(20):
            agent.update()
        t0 = time.perf_counter()
        for _ in range(n):
            agent.update()
        return n / (time.perf_counter() - t0)
    finally:
        torch.set_num_threads(before)


def committed_training() -> dict:
    out = {}
    for log in sorted((assets_dir() / "policies").glob("*.csv")):
        with open(log) as fh:
            rows = list(csv.DictReader(fh))
        if rows:
            out[log.stem] = {"episodes": len(rows), "wall_s": sum(float(r["wall_s"]) for r in rows)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    eps = 1 if args.quick else 4
    n_upd = 300 if args.quick else 2000
    out = {"machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
           "env_three_obstacles": env_steps_per_s("three_obstacles", True, eps),
           "env_three_obstacles_no_comm": env_steps_per_s("three_obstacles", False, eps),
           "updates_per_s_1_thread": updates_per_s(1, n_upd),
           f"updates_per_s_{torch.get_num_threads()}_threads": updates_per_s(torch.get_num_threads(), n_upd),
           "committed_training": committed_training()}
    if args.json:
        print(json.dumps(out))
        return
    for key in ("env_three_obstacles", "env_three_obstacles_no_comm"):
        e = out[key]
        print(f"{key}: {e['steps_per_s']:.1f} env steps/s ({e['realtime_x']:.0f}x real time) over {e['steps']} steps")
    for key, value in out.items():
        if key.startswith("updates_per_s"):
            print(f"{key}: {value:.0f} DQN updates/s (batch 64)")
    for name, t in out["committed_training"].items():
        print(f"training behind assets/policies/{name}: {t['episodes']} episodes, {t['wall_s'] / 60:.1f} min")


if __name__ == "__main__":
    main()
