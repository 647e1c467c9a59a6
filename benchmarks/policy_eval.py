"""The committed DQN policies against fixed gains (the paper's "CPF without DQN") on held-out seeds.

Each seed jitters the platoon's entry (±10 m across the corridor, as in training); both controllers fly the same
seeds through the gymnasium environment, with the safety filter of the scenario. Per case: mean ± sample std and
the 95 % Student-t interval over seeds of the mean distance deviation, the sum rate, the minimum separation and the
contacts, and the paired difference dqn − fixed of the deviation (mean and 95 % interval over the same seeds: the
DQN is better where the whole interval is below 0). Cases: every committed policy on its own scenario (the
``_no_comm`` ones without the SIM, as trained), plus ``five_obstacles_gusts`` and ``no_obstacles_trail_gusts``: the
same policies in the twin comparison's disturbances (``twin.COMPARE_DISTURBANCES``: 2 m/s crosswind, 3 m/s gusts,
1 m sensor noise), which they were not trained in. Seeds 10000.. (training's are hashed from its seed; the
selection seeds of scripts/train_policies.py are 20000..).

    python benchmarks/policy_eval.py [--quick] [--json] [--seeds 10] [--cases three_obstacles,five_obstacles]
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from aam_mujoco.analysis.stats import mean_ci, paired_differences
from aam_mujoco.envs.corridor_env import CorridorFieldsEnv
from aam_mujoco.flight.retune import NO_CHANGE_ACTION, GainPolicy, layout
from aam_mujoco.scenario import Scenario, load
from aam_mujoco.util.paths import assets_dir, scenario_path

HELD_OUT = 10_000  # training used episode seeds derived from its seed; these start far away

POLICIES: dict[str, tuple[str, bool]] = {
    "no_obstacles": ("no_obstacles", True),
    "no_obstacles_trail": ("no_obstacles_trail", True),
    "three_obstacles": ("three_obstacles", True),
    "three_obstacles_no_comm": ("three_obstacles", False),
    "five_obstacles": ("five_obstacles", True),
    "five_obstacles_no_comm": ("five_obstacles", False),
}
"""Committed policy name -> (scenario it is trained on, with the SIM-rate reward term)."""

CASES: dict[str, tuple[str, bool]] = {**{name: (name, False) for name in POLICIES},
                                      "five_obstacles_gusts": ("five_obstacles", True),
                                      "no_obstacles_trail_gusts": ("no_obstacles_trail", True)}
"""Case -> (policy, flown in twin.COMPARE_DISTURBANCES)."""

KEYS = ("mean_deviation_m", "sum_rate_bps_hz", "min_separation_m", "contacts", "min_obstacle_clearance_m")


def case_scenario(policy: str, disturbed: bool) -> Scenario:
    """The scenario a case flies: the policy's own, in the comparison disturbances when `disturbed`."""
    scenario = load(scenario_path(POLICIES[policy][0]))
    if disturbed:
        from aam_mujoco.twin import COMPARE_DISTURBANCES

        scenario = scenario.replace(disturbances=COMPARE_DISTURBANCES)
    return scenario


def fly(scenario: str | Scenario, policy: GainPolicy | None, seed: int, comm: bool = True) -> dict:
    """One held-out episode (fixed gains when `policy` is None): the flight's metrics of KEYS."""
    env = CorridorFieldsEnv(scenario, comm=comm)
    obs, _ = env.reset(seed=seed)
    done = False
    while not done:
        action = policy(obs) if policy is not None else np.full(env.count, NO_CHANGE_ACTION)
        obs, _, term, trunc, _ = env.step(action)
        done = term or trunc
    m = env.episode_metrics()
    env.close()
    out = {k: m.get(k) for k in KEYS}
    out["contacts"] = len(m.get("contacts") or [])
    return out


def summarise(rows: list[dict]) -> dict:
    """mean_ci (n, mean, std, 95 % interval) of every key over the seeds (None where nothing was measured)."""
    out = {}
    for key in rows[0]:
        vals = [float(r[key]) for r in rows if r[key] is not None]
        out[key] = mean_ci(vals) if vals else None
    return out


def evaluate_case(case: str, seeds: range) -> dict:
    """Fixed gains and the committed policy on the same seeds, with the paired deviation difference."""
    policy_name, disturbed = CASES[case]
    comm = POLICIES[policy_name][1]
    scenario = case_scenario(policy_name, disturbed)
    policy = GainPolicy.from_checkpoint(assets_dir() / "policies" / f"{policy_name}.pt", layout(3))
    fixed = [fly(scenario, None, s, comm) for s in seeds]
    dqn = [fly(scenario, policy, s, comm) for s in seeds]
    diff = paired_differences([r["mean_deviation_m"] for r in dqn], [r["mean_deviation_m"] for r in fixed])
    return {"policy": policy_name, "disturbed": disturbed, "comm": comm, "seeds": [seeds.start, seeds.stop - 1],
            "fixed": summarise(fixed), "dqn": summarise(dqn), "dqn_minus_fixed_deviation_m": mean_ci(diff),
            "per_seed": {"fixed": fixed, "dqn": dqn}}


def _cell(val: dict | None) -> str:
    if val is None:
        return "-"
    lo, hi = val.get("ci95_low"), val.get("ci95_high")
    ci = "" if lo is None else f" [{lo:.2f}, {hi:.2f}]"
    return f"{val['mean']:.2f} ± {val['std'] or 0.0:.2f}{ci}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="2 seeds, the trail case only (under a minute)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--cases", default=None, help=f"comma list from {', '.join(CASES)} (default all)")
    args = ap.parse_args()
    names = args.cases.split(",") if args.cases else (["no_obstacles_trail"] if args.quick else list(CASES))
    bad = [n for n in names if n not in CASES]
    if bad or args.seeds < 2:
        print(f"policy_eval: --cases must be from {', '.join(CASES)} (got {', '.join(bad) or 'ok'}); --seeds >= 2",
              file=sys.stderr)
        raise SystemExit(2)
    seeds = range(HELD_OUT, HELD_OUT + (2 if args.quick else args.seeds))
    out = {case: evaluate_case(case, seeds) for case in names}
    if args.json:
        print(json.dumps(out))
        return
    for case, res in out.items():
        print(f"{case} (policy {res['policy']}, {len(seeds)} held-out seeds {seeds.start}..{seeds.stop - 1}"
              f"{', in gusts' if res['disturbed'] else ''}): mean ± std [95 % interval]")
        for name in ("fixed", "dqn"):
            print(f"  {name:5s}  " + "  ".join(f"{k} {_cell(v)}" for k, v in res[name].items()))
        print(f"  dqn − fixed, mean deviation (paired): {_cell(res['dqn_minus_fixed_deviation_m'])} m")


if __name__ == "__main__":
    main()
