"""The energy term of the gym env's reward: appended last, 0 by default, -w E_slot / 1 MJ otherwise."""

from __future__ import annotations

import numpy as np
import pytest

from aam_mujoco.envs.corridor_env import REWARD_TERMS, CorridorFieldsEnv, RewardWeights


def _one_step(weights: RewardWeights) -> tuple[dict, float, float]:
    env = CorridorFieldsEnv("no_obstacles", comm=False, weights=weights, slots=2)
    env.reset(seed=5)
    before = env.flight.world.energy.energy.copy()
    _, reward, _, _, info = env.step(np.full(env.count, 13))
    return info, reward, float((env.flight.world.energy.energy - before).sum())


def test_energy_term_is_last_and_zero_by_default() -> None:
    assert REWARD_TERMS[-1] == "energy" and RewardWeights().energy == 0.0
    info, reward, slot_energy = _one_step(RewardWeights())
    assert info["reward_energy"] == 0.0 and slot_energy > 1e5           # a 2 s slot draws some 0.2 MJ
    weighted, reward_w, energy_w = _one_step(RewardWeights(energy=2.0))
    assert energy_w == slot_energy                                       # the weight does not change the flight
    assert weighted["reward_energy"] == pytest.approx(-2.0 * slot_energy / 1e6, rel=1e-12)
    assert reward_w == pytest.approx(reward + weighted["reward_energy"], rel=1e-12)
    assert reward == pytest.approx(sum(info[f"reward_{t}"] for t in REWARD_TERMS), rel=1e-12)


def test_the_disturbances_kwarg_takes_the_turbulence_keys() -> None:
    env = CorridorFieldsEnv("no_obstacles", comm=False, slots=1,
                            disturbances={"turbulence": "dryden", "turbulence_level": "severe"})
    env.reset(seed=1)
    turb = env.flight.world.turbulence
    assert turb is not None and turb.w20 == pytest.approx(45.0 * 1852.0 / 3600.0)
    env.step(np.full(env.count, 13))
    assert not np.allclose(env.flight.world.air_velocity, env.flight.world.wind)
    with pytest.raises(ValueError, match="disturbances: .*turbulence"):
        CorridorFieldsEnv("no_obstacles", comm=False, disturbances={"turbulence": "storm"})
