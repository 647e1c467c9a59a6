"""The committed DQN policies against fixed gains (the paper's "CPF without DQN") on held-out seeds.

Each seed jitters the platoon's entry (±10 m across the corridor, as in training); both controllers fly the same
seeds through the gymnasium environment. Prints mean ± std over seeds of the mean distance deviation, the sum
rate, the minimum separation and the collisions.

    python benchmarks/policy_eval.py [--quick] [--json] [--seeds 10]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from aam_mujoco.envs.corridor_env import CorridorFieldsEnv
from aam_mujoco.learn import GainPolicy
from aam_mujoco.paths import assets_dir
from aam_mujoco.retune import NO_CHANGE_ACTION

HELD_OUT = 10_000  # training used episode seeds derived from seed 0; these start far away


def fly(scenario: str, policy: GainPolicy | None, seed: int, comm: bool = True) -> dict:
    env = CorridorFieldsEnv(scenario, comm=comm)
    obs, _ = env.reset(seed=seed)
    done = False
    while not done:
        action = policy(obs) if policy is not None else np.full(env.count, NO_CHANGE_ACTION)
        obs, _, term, trunc, _ = env.step(action)
        done = term or trunc
    m = env.episode_metrics()
    env.close()
    return {k: m.get(k) for k in ("mean_deviation_m", "sum_rate_bps_hz", "min_separation_m", "collisions",
                                  "min_obstacle_clearance_m")}


def summarise(rows: list[dict]) -> dict:
    out = {}
    for key in rows[0]:
        vals = np.array([r[key] for r in rows if r[key] is not None], dtype=float)
        out[key] = {"mean": float(vals.mean()), "std": float(vals.std(ddof=1)) if len(vals) > 1 else 0.0} \
            if len(vals) else None
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--seeds", type=int, default=10)
    args = ap.parse_args()
    seeds = range(HELD_OUT, HELD_OUT + (2 if args.quick else args.seeds))
    out = {}
    for scenario in ("no_obstacles", "three_obstacles", "five_obstacles"):
        policy = GainPolicy.from_checkpoint(assets_dir() / "policies" / f"{scenario}.pt",
                                            CorridorFieldsEnv.layout_for(3))
        out[scenario] = {"fixed": summarise([fly(scenario, None, s) for s in seeds]),
                         "dqn": summarise([fly(scenario, policy, s) for s in seeds]), "seeds": len(seeds)}
    if args.json:
        print(json.dumps(out))
        return
    for scenario, res in out.items():
        print(f"{scenario} ({res['seeds']} held-out seeds)")
        for name in ("fixed", "dqn"):
            cells = []
            for key, val in res[name].items():
                cells.append(f"{key} " + ("-" if val is None else f"{val['mean']:.2f} ± {val['std']:.2f}"))
            print(f"  {name:5s}  " + "  ".join(cells))


if __name__ == "__main__":
    main()
