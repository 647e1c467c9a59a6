"""Scheduling when the eVTOLs outnumber the streams: the proportional-fair choice against brute force over subsets,
round robin, unserved eVTOLs at rate 0 and out of the interference, the budget, reruns, bad keys."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from aam_mujoco.comm import SimChannel, SimConfig, Station
from aam_mujoco.comm.rates import rates_from_gains
from aam_mujoco.comm.schedule import Scheduler, achievable_rates, pf_order


def fleet(count: int, x0: float = 0.0) -> np.ndarray:
    q = np.zeros((count, 3))
    q[:, 0] = x0 + 30.0 * (np.arange(count) % 5) - 60.0
    q[:, 1] = 100.0 + 30.0 * (np.arange(count) // 5)
    q[:, 2] = 150.0
    return q


@pytest.mark.parametrize("seed", range(20))
def test_pf_choice_is_the_brute_force_best_subset(seed):
    rng = np.random.default_rng(seed)
    count, streams = int(rng.integers(3, 8)), 0
    streams = int(rng.integers(1, count))
    achievable = rng.uniform(0.1, 3.0, count)
    average = np.where(rng.uniform(size=count) < 0.3, 0.0, rng.uniform(0.05, 2.0, count))
    starved = average == 0.0
    metric = np.where(starved, achievable, achievable / np.where(starved, 1.0, average))

    def score(subset: tuple[int, ...]) -> tuple[int, float]:
        s = list(subset)
        return int(starved[s].sum()), float(metric[s].sum())        # the starved first, then Σ ratio

    best = max(itertools.combinations(range(count), streams), key=score)
    chosen = tuple(sorted(pf_order(achievable, average)[:streams].tolist()))
    assert chosen == best


def test_round_robin_cycles_and_windows_average():
    sch = Scheduler("round_robin", 7, 3, window=2)
    seen = [sch.choose(None) for _ in range(7) if sch.record(np.zeros(7)) is None]
    counts = np.bincount(np.concatenate(seen), minlength=7)
    assert counts.tolist() == [3] * 7                                   # 7 slots x 3 streams: three times each
    pf = Scheduler("proportional_fair", 4, 2, window=2)
    for r in ([1.0, 0, 2.0, 0], [0, 4.0, 0, 0], [0, 0, 6.0, 0]):
        pf.record(np.array(r))
    np.testing.assert_array_equal(pf.average(), [0.0, 2.0, 3.0, 0.0])   # the last two slots only


def test_achievable_rate_is_the_single_stream_rate():
    cfg = SimConfig(layers=2, atoms_per_layer=9, antennas=3)
    ch = SimChannel(cfg)
    q = fleet(5)
    theta = np.random.default_rng(1).uniform(0, 2 * np.pi, (2, 9))
    hh = np.conj(ch._links(q[None], ch.atom_positions[-1], 0, -1.0))[0]
    got = achievable_rates(ch, theta, hh)
    for i in range(5):                                                  # eVTOL i alone, on each antenna a
        q3 = np.repeat(q[i][None], 3, axis=0)[None]
        g = ch.gains(theta[None], q3)[0]                                # (3, 3): row = a copy of eVTOL i
        g2 = np.abs(g[0]) ** 2
        want = np.log2(1.0 + cfg.p_total / 3 * g2.mean() / cfg.noise)
        np.testing.assert_allclose(got[i], want, rtol=1e-12)


@pytest.mark.parametrize("rule", ["proportional_fair", "round_robin"])
def test_unserved_are_at_rate_zero_and_in_nobodys_interference(rule):
    cfg = SimConfig(layers=3, atoms_per_layer=9, antennas=3, scheduler=rule, objective="proportional_fair")
    st = Station(cfg, seed=4)
    ch = SimChannel(cfg)
    served_slots = []
    for n in range(6):
        q = fleet(8, x0=40.0 * n)
        rates, power, theta = st.serve(q)
        s = st.served
        served_slots.append(s)
        assert s.sum() == 3 and np.all(rates[~s] == 0.0) and np.all(power[~s] == 0.0)
        assert power[s].sum() <= cfg.p_total and np.all(rates[s] > 0.0)       # the streams, summed as the station does
        # the served rates from the gains with only the served streams in the interference sum
        g = ch.gains(theta[None], q[s][None])
        np.testing.assert_allclose(rates[s], rates_from_gains(np.abs(g) ** 2, power[s][None], cfg.noise)[0],
                                   rtol=1e-12)
    assert np.all(np.any(served_slots, axis=0))                         # everyone served within 6 slots
    if rule == "round_robin":                       # the schedule ignores positions: move whoever is not served
        a, b = Station(cfg, seed=4), Station(cfg, seed=4)
        for n in range(3):
            q = fleet(8, x0=40.0 * n)
            ra = a.serve(q)
            q2 = q.copy()
            q2[~a.served] += 500.0
            np.testing.assert_array_equal(ra[0], b.serve(q2)[0])


def test_scheduled_reruns_are_bit_identical_and_all_served_is_unscheduled():
    cfg = SimConfig(layers=3, atoms_per_layer=16, antennas=4, objective="proportional_fair")
    a, b = Station(cfg, seed=9), Station(cfg, seed=9)
    for n in range(4):
        ra, rb = a.serve(fleet(9, 30.0 * n)), b.serve(fleet(9, 30.0 * n))
        for x, y in zip(ra, rb, strict=True):
            np.testing.assert_array_equal(x, y)
    full = Station(SimConfig(layers=3, atoms_per_layer=16, antennas=5), seed=9)
    full.serve(fleet(5))
    assert full.scheduler is None and full.served.all()


def test_scheduler_keys_are_checked():
    with pytest.raises(ValueError, match="scheduler: must be one of 'proportional_fair', 'round_robin'"):
        SimConfig.from_scenario({"scheduler": "greedy"})
    with pytest.raises(ValueError, match="pf_window_slots: must be an integer >= 1 and <= 10000"):
        SimConfig.from_scenario({"pf_window_slots": 0})
    assert SimConfig.from_scenario({"pf_window_slots": 5, "scheduler": "round_robin"}).pf_window_slots == 5


def test_scheduling_on_the_rician_channel():
    """The scheduler's estimate sees every eVTOL (more of them than the antennas) on the Rician channel too."""
    cfg = SimConfig(layers=2, atoms_per_layer=9, antennas=3, channel="rician", seed=2)
    a, b = Station(cfg, seed=1), Station(cfg, seed=1)
    for n in range(3):
        ra, rb = a.serve(fleet(7, 30.0 * n)), b.serve(fleet(7, 30.0 * n))
        np.testing.assert_array_equal(ra[0], rb[0])
        assert a.served.sum() == 3 and np.all(ra[0][~a.served] == 0.0)


@pytest.mark.parametrize("max_wait", [0, 6, 7, 12])
def test_no_eVTOL_waits_longer_than_the_bound_and_without_overdue_the_choice_is_pf(max_wait):
    rng = np.random.default_rng(max_wait)
    count, streams, window = 100, 16, 20
    sch, plain = Scheduler("proportional_fair", count, streams, window, max_wait), Scheduler(
        "proportional_fair", count, streams, window)
    gap, longest = np.zeros(count, dtype=int), 0
    for _ in range(120):
        achievable = rng.lognormal(-3.0, 1.5, count)            # a few strong links, many weak ones
        plain.history = sch.history
        served = sch.choose(achievable)
        overdue = sch.waited() >= max_wait if max_wait else np.zeros(count, dtype=bool)
        if not overdue.any():
            np.testing.assert_array_equal(served, plain.choose(achievable))
        else:                                                    # the overdue first, longest wait first
            assert set(np.flatnonzero(overdue)[np.argsort(-sch.waited()[overdue], kind="stable")][:streams]) <= \
                set(served) or overdue.sum() > streams
        rates = np.zeros(count)
        rates[served] = achievable[served]
        sch.record(rates)
        gap = np.where(rates > 0, 0, gap + 1)
        longest = max(longest, int(gap.max()))
    if max_wait:
        assert longest <= max_wait                               # 100 <= 16 (max_wait + 1): room for all overdue
    else:
        assert longest > 7                                       # plain PF starves the strong-link eVTOLs


def test_the_wait_bound_is_a_bounded_key():
    with pytest.raises(ValueError, match="max_wait_slots: must be an integer >= 0 and <= 10000"):
        SimConfig.from_scenario({"max_wait_slots": -1})
    assert SimConfig.from_scenario({"max_wait_slots": 0}).max_wait_slots == 0
