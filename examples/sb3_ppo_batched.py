"""SB3 PPO on the batched vector env, against fixed gains and the shipped DQN policy on held-out seeds.

Trains PPO (``MlpPolicy``, seed 0) on ``three_obstacles`` without the SIM (``comm=False``, the "without Comm"
scheme, 1-D observations: ``flatten_obs=True``) in ``--envs`` platoons of one batched world (sub-envs seeded 0..N-1)
for ``--steps`` env steps, then flies the same held-out seeds 30000.. with three schemes: fixed gains (action 13,
"CPF without DQN"), the shipped DQN policy ``assets/policies/three_obstacles_no_comm.pt`` and the trained PPO
policy (greedy). It prints each scheme's mean distance deviation (m) with its 95 % interval and the paired
differences PPO − fixed and PPO − DQN (same seeds, 95 % interval). docs/rl.md gives the reference figures.

    python examples/sb3_ppo_batched.py                 # 30 000 steps, 16 envs, 20 held-out episodes
    python examples/sb3_ppo_batched.py --quick         # 2 000 steps, 4 held-out episodes (a smoke run)
    python examples/sb3_ppo_batched.py --json          # one JSON object
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aam_mujoco.analysis.stats import mean_ci, paired_differences  # noqa: E402
from aam_mujoco.envs.batched import CorridorFieldsVectorEnv  # noqa: E402
from aam_mujoco.envs.sb3 import sb3_vec_env  # noqa: E402
from aam_mujoco.flight.retune import NO_CHANGE_ACTION, GainPolicy, layout  # noqa: E402
from aam_mujoco.util.paths import asset  # noqa: E402

SCENARIO = "three_obstacles"
KWARGS = {"comm": False, "flatten_obs": True}
HELD_OUT = 30_000


def train(steps: int, envs: int):
    """The PPO model after `steps` env steps on `envs` batched platoons (sub-envs seeded 0..envs-1)."""
    from stable_baselines3 import PPO

    venv = sb3_vec_env(envs, SCENARIO, **KWARGS)
    venv.seed(0)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=256, n_epochs=5, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=steps)
    venv.close()
    return model


def fly(policy, episodes: int) -> list[dict]:
    """Each held-out seed's episode summary (seeds HELD_OUT..) under `policy(obs (N, M*D)) -> actions (N, M)`."""
    env = CorridorFieldsVectorEnv(episodes, SCENARIO, **KWARGS)
    obs, _ = env.reset(seed=[HELD_OUT + k for k in range(episodes)])
    done, out = np.zeros(episodes, dtype=bool), [None] * episodes
    while not done.all():
        obs, _, term, trunc, info = env.step(policy(obs))
        for k in np.flatnonzero((term | trunc) & ~done):
            out[k] = {key: info["episode"][key][k] for key in ("r", "l", "mean_deviation_m", "collisions")}
        done |= term | trunc
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=30_000)
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    steps, episodes = (2_000, 4) if args.quick else (args.steps, args.episodes)
    t0 = time.perf_counter()
    model = train(steps, args.envs)
    train_s = time.perf_counter() - t0
    dqn = GainPolicy.from_checkpoint(asset("policies/three_obstacles_no_comm.pt"), expected_layout=layout(3))
    schemes = {
        "fixed": lambda obs: np.full((obs.shape[0], 3), NO_CHANGE_ACTION),
        "dqn": lambda obs: np.stack([dqn(row.reshape(3, -1)) for row in obs]),
        "ppo": lambda obs: model.predict(obs, deterministic=True)[0],
    }
    runs = {name: fly(policy, episodes) for name, policy in schemes.items()}
    dev = {name: [float(r["mean_deviation_m"]) for r in rows] for name, rows in runs.items()}
    out = {"scenario": SCENARIO, "steps": steps, "envs": args.envs, "ppo_seed": 0, "held_out_seeds":
           [HELD_OUT, HELD_OUT + episodes - 1], "train_s": train_s, "wall_s": time.perf_counter() - t0,
           "mean_deviation_m": {name: mean_ci(v) for name, v in dev.items()},
           "collisions": {name: int(sum(int(r["collisions"]) for r in rows)) for name, rows in runs.items()},
           "ppo_minus_fixed": mean_ci(paired_differences(dev["ppo"], dev["fixed"])),
           "ppo_minus_dqn": mean_ci(paired_differences(dev["ppo"], dev["dqn"]))}
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"PPO: {steps} env steps on {args.envs} batched platoons in {train_s:.0f} s; held-out seeds "
          f"{HELD_OUT}..{HELD_OUT + episodes - 1}")
    for name in schemes:
        c = out["mean_deviation_m"][name]
        print(f"  {name:5s}: mean deviation {c['mean']:.2f} m, 95 % [{c['ci95_low']:.2f}, {c['ci95_high']:.2f}], "
              f"collisions {out['collisions'][name]}")
    for key in ("ppo_minus_fixed", "ppo_minus_dqn"):
        c = out[key]
        print(f"  {key}: {c['mean']:+.2f} m, 95 % [{c['ci95_low']:+.2f}, {c['ci95_high']:+.2f}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
