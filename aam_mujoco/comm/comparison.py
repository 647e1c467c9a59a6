"""Run every SIM scheme (joint, phase-only, power-only, MIMO without SIM) on one trajectory and tabulate the rates.

The joint scheme is started from both baselines' solutions (plus ``restarts`` seeded random phase draws), so on
every slot its objective is at least that of power-only and of phase-only: block-coordinate ascent can only improve
a starting point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aam_mujoco.comm.channel import TWO_PI, SimChannel
from aam_mujoco.comm.config import check_objective
from aam_mujoco.comm.optimize import SCHEMES, JointResult, mimo_baseline, optimize_joint, phase_only, power_only
from aam_mujoco.util.checks import check_int


@dataclass(frozen=True, eq=False)
class Comparison:
    """The results of each scheme, keyed by name in ``SCHEMES`` order ("joint", "phase_only", "power_only",
    "mimo"); rates are (N, M) in bit/s/Hz."""

    results: dict[str, JointResult]

    @property
    def schemes(self) -> tuple[str, ...]:
        return tuple(self.results)

    @property
    def rates(self) -> dict[str, np.ndarray]:
        """Per-slot per-eVTOL rates (N, M) of each scheme."""
        return {k: r.rates for k, r in self.results.items()}

    @property
    def slot_sums(self) -> dict[str, np.ndarray]:
        """Per-slot sum rates (N,) of each scheme."""
        return {k: r.slot_sum_rates for k, r in self.results.items()}

    @property
    def totals(self) -> dict[str, float]:
        """Σ over slots and eVTOLs of each scheme (the paper's g)."""
        return {k: r.sum_rate for k, r in self.results.items()}

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary: per scheme the total, the per-slot sums and the per-slot per-eVTOL rates."""
        return {k: {"total": r.sum_rate, "slot_sums": r.slot_sum_rates.tolist(), "rates": r.rates.tolist(),
                    "powers": r.p.tolist()} for k, r in self.results.items()}


def compare_sim_schemes(channel: SimChannel, positions: np.ndarray, *, weights: np.ndarray | None = None,
                        objective: str = "sum_rate", seed: int = 0, restarts: int = 2,
                        random_phase_start: bool = True, warm_start: bool = False, paper_literal: bool = False,
                        phase_method: str = "armijo") -> Comparison:
    """Run joint / phase-only / power-only / MIMO for eVTOL positions (N, M, 3).

    Phase-only starts from phases drawn uniformly from ``default_rng(seed)`` (the paper's initialisation; all zero
    with ``random_phase_start=False``); the joint scheme starts from both baselines' solutions and from
    ``restarts`` more draws (``default_rng(seed + 1)``). ``paper_literal`` uses the paper's literal SINR and
    gradient for the SIM schemes (MIMO is unaffected: its formula already indexes interference correctly).
    ``phase_method`` ("armijo" | "lbfgs") is the phase block of phase-only and joint.
    """
    q = channel.check_positions(positions)
    n = q.shape[0]
    obj = check_objective(objective)
    check_int("seed", seed, ge=0)
    theta_start = (np.random.default_rng(seed).uniform(0.0, TWO_PI, (n, channel.L, channel.K)) if random_phase_start
                   else np.zeros((n, channel.L, channel.K)))
    common = {"weights": weights, "objective": obj, "paper_literal": paper_literal}
    pw = power_only(channel, q, **common)
    ph = phase_only(channel, q, theta0=theta_start, phase_method=phase_method, **common)
    joint = optimize_joint(channel, q, theta0=np.stack([pw.theta, ph.theta]), p0=np.stack([pw.p, ph.p]),
                           restarts=restarts, seed=int(seed) + 1, warm_start=warm_start, phase_method=phase_method,
                           **common)
    mimo = mimo_baseline(channel, q, weights=weights, objective=obj)
    results = {"joint": joint, "phase_only": ph, "power_only": pw, "mimo": mimo}
    return Comparison(results={k: results[k] for k in SCHEMES})


def format_table(comparison: Comparison, per_slot: bool = False, digits: int = 3) -> str:
    """Plain-text table: per scheme the total, mean/min/max slot sum and each eVTOL's mean rate (bit/s/Hz);
    with ``per_slot`` also one row per slot with each scheme's slot sum."""
    res = comparison.results
    m = next(iter(res.values())).rates.shape[1]
    head = ["scheme", "total", "mean/slot", "min/slot", "max/slot"] + [f"eVTOL{i}" for i in range(m)]
    rows = []
    for name, r in res.items():
        s = r.slot_sum_rates
        rows.append([name] + [f"{v:.{digits}f}" for v in (r.sum_rate, s.mean(), s.min(), s.max())]
                    + [f"{v:.{digits}f}" for v in r.rates.mean(axis=0)])
    lines = _render(head, rows)
    if per_slot:
        head2 = ["slot"] + list(res)
        n = next(iter(res.values())).rates.shape[0]
        rows2 = [[str(i)] + [f"{r.slot_sum_rates[i]:.{digits}f}" for r in res.values()] for i in range(n)]
        lines += [""] + _render(head2, rows2)
    return "\n".join(lines)


def _render(head: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    fmt = [f"{{:<{widths[0]}}}"] + [f"{{:>{w}}}" for w in widths[1:]]
    out = ["  ".join(f.format(h) for f, h in zip(fmt, head, strict=True))]
    out.append("  ".join("-" * w for w in widths))
    out += ["  ".join(f.format(c) for f, c in zip(fmt, r, strict=True)) for r in rows]
    return out
