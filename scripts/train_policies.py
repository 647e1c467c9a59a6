"""Train every committed DQN policy on several seeds, pick the best on held-out seeds, and commit it.

For each policy (``assets/policies/<name>.pt``) and each training seed k this runs the documented command

    aam train <scenario> --episodes 300 --seed k --out runs/train_policies/<name>.seed<k> [--no-comm]

(resumed when the folder holds an unfinished run, skipped when it holds a finished one), copies its per-episode log
to ``assets/policies/logs/<name>.seed<k>.csv`` (the header of ``train_log.csv``), and flies the greedy policy on
the selection seeds (20000.., held out from training and apart from ``benchmarks/policy_eval.py``'s 10000..).
Choice: among the seeds whose policy touched nothing on any selection seed, the lowest mean distance deviation
(mean over the selection seeds of each flight's mean deviation); if every seed's policy touched something, the
fewest contacts first. With ``--commit`` the chosen checkpoint becomes ``assets/policies/<name>.pt``, its log
``<name>.csv``, and ``<name>.pt.json`` (the checkpoint's metadata) gains a ``selection`` record naming the chosen
seed, the selection seeds and every seed's score.

    python scripts/train_policies.py [--policies no_obstacles,three_obstacles] [--seeds 3] [--episodes 300]
                                     [--select-seeds 5] [--commit] [--runs runs/train_policies]

Run it under ``nice -n 10``; one training at a time (each about 2.5-3 minutes on an idle core).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from policy_eval import POLICIES, fly  # noqa: E402  (benchmarks/policy_eval.py: the one held-out flight)

from aam_mujoco.cli.app import main as aam_main  # noqa: E402
from aam_mujoco.flight.retune import GainPolicy, layout  # noqa: E402
from aam_mujoco.learn import read_metadata, trained_run  # noqa: E402
from aam_mujoco.learn.logs import LOG_NAME  # noqa: E402
from aam_mujoco.learn.resume import CHECKPOINT_NAME  # noqa: E402
from aam_mujoco.util.io import write_bytes_atomic, write_json_atomic  # noqa: E402
from aam_mujoco.util.paths import assets_dir  # noqa: E402

SELECT_START = 20_000   # selection seeds; policy_eval's report seeds start at 10 000, training's are hashed from k


def trained_episodes(out: Path) -> int:
    """Episodes in out/checkpoint.pt (its metadata, extra.episodes; 0 when absent)."""
    ckpt = out / CHECKPOINT_NAME
    return int(read_metadata(ckpt).get("extra", {}).get("episodes", 0)) if ckpt.is_file() else 0


def train_seed(name: str, seed: int, episodes: int, runs: Path) -> Path:
    """The run folder of policy `name`, seed `seed`, trained to `episodes` (resumed or skipped as needed)."""
    scenario, comm = POLICIES[name]
    out = runs / f"{name}.seed{seed}"
    if trained_episodes(out) >= episodes:
        return out
    argv = ["train", scenario, "--episodes", str(episodes), "--out", str(out), "--seed", str(seed), "--quiet"]
    if not comm:
        argv.append("--no-comm")
    if trained_run(out):
        argv.append("--resume" if (out / CHECKPOINT_NAME).is_file() else "--overwrite")
    print(f"train_policies: aam {' '.join(argv)}", flush=True)
    rc = aam_main(argv)
    if rc != 0:
        raise SystemExit(f"train_policies: aam train exited {rc} for {name} seed {seed}")
    return out


def select_score(name: str, out: Path, seeds: list[int]) -> dict:
    """The seed's greedy policy flown on the selection seeds: per-seed metrics, mean deviation, contacts."""
    cache = out / "selection.json"
    if cache.is_file():
        cached = json.loads(cache.read_text())
        if cached.get("seeds") == seeds and cached.get("episodes") == trained_episodes(out):
            return cached
    scenario, comm = POLICIES[name]
    policy = GainPolicy.from_checkpoint(out / CHECKPOINT_NAME, layout(3))
    rows = [fly(scenario, policy, s, comm=comm) for s in seeds]
    score = {"seeds": seeds, "episodes": trained_episodes(out), "rows": rows,
             "mean_deviation_m": float(np.mean([r["mean_deviation_m"] for r in rows])),
             "contacts": int(sum(r["contacts"] for r in rows))}
    write_json_atomic(cache, score)
    return score


def choose(scores: dict[int, dict]) -> int:
    """The training seed with no contact and the lowest mean deviation (fewest contacts first if none is clean)."""
    return min(scores, key=lambda k: (scores[k]["contacts"], scores[k]["mean_deviation_m"], k))


def commit(name: str, seed: int, out: Path, scores: dict[int, dict], command: str) -> None:
    """Copies the chosen run into assets/policies/ (checkpoint, log, metadata with the selection record)."""
    folder = assets_dir() / "policies"
    write_bytes_atomic(folder / f"{name}.pt", (out / CHECKPOINT_NAME).read_bytes())
    write_bytes_atomic(folder / f"{name}.csv", (out / LOG_NAME).read_bytes())
    meta = json.loads((out / f"{CHECKPOINT_NAME}.json").read_text())
    meta["selection"] = {
        "rule": "no contact on any selection seed, then the lowest mean deviation (mean over the selection seeds)",
        "chosen_seed": seed, "episodes": trained_episodes(out), "selection_seeds": scores[seed]["seeds"],
        "command": command,
        "scores": {str(k): {"mean_deviation_m": v["mean_deviation_m"], "contacts": v["contacts"]}
                   for k, v in sorted(scores.items())}}
    write_json_atomic(folder / f"{name}.pt.json", meta)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policies", default=",".join(POLICIES), help=f"comma list from {', '.join(POLICIES)}")
    ap.add_argument("--seeds", type=int, default=3, help="training seeds 0..N-1 per policy")
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--select-seeds", type=int, default=5, help=f"selection seeds {SELECT_START}..")
    ap.add_argument("--runs", type=Path, default=Path("runs/train_policies"))
    ap.add_argument("--commit", action="store_true", help="copy each policy's best seed into assets/policies/")
    args = ap.parse_args(argv)
    names = [n for n in args.policies.split(",") if n]
    bad = [n for n in names if n not in POLICIES]
    if bad or args.seeds < 1 or args.episodes < 1 or args.select_seeds < 1:
        print(f"train_policies: --policies must name {', '.join(POLICIES)} (got {', '.join(bad) or 'ok'}); "
              f"--seeds, --episodes, --select-seeds must be >= 1", file=sys.stderr)
        return 2
    select = list(range(SELECT_START, SELECT_START + args.select_seeds))
    logs = assets_dir() / "policies" / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    for name in names:
        scores = {}
        for k in range(args.seeds):
            out = train_seed(name, k, args.episodes, args.runs)
            write_bytes_atomic(logs / f"{name}.seed{k}.csv", (out / LOG_NAME).read_bytes())
            scores[k] = select_score(name, out, select)
            print(f"train_policies: {name} seed {k}: selection mean deviation "
                  f"{scores[k]['mean_deviation_m']:.2f} m, contacts {scores[k]['contacts']}", flush=True)
        best = choose(scores)
        print(f"train_policies: {name}: chosen seed {best}", flush=True)
        if args.commit:
            command = " ".join(["python scripts/train_policies.py", *(argv if argv is not None else sys.argv[1:])])
            commit(name, best, args.runs / f"{name}.seed{best}", scores, command)
    return 0


if __name__ == "__main__":
    sys.exit(main())
