"""The RL environments accept a multi-station scenario unchanged: the gym env (long_corridor's registered id), the
PettingZoo env and the dm_control fields task step with the stations' rates, equal to the runner's station network."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from aam_mujoco.comm import StationNetwork
from aam_mujoco.envs import ENV_IDS


def test_gym_env_of_long_corridor_serves_through_its_stations():
    assert "aam_mujoco/CorridorFields-LongCorridor-v0" in ENV_IDS
    env = gym.make("aam_mujoco/CorridorFields-LongCorridor-v0")
    obs, _ = env.reset(seed=0)
    inner = env.unwrapped
    assert isinstance(inner.station, StationNetwork) and obs.shape[0] == 6
    for _ in range(2):
        obs, reward, terminated, truncated, info = env.step(np.full(6, 13))
        assert np.isfinite(reward) and not terminated
    assert np.all(inner.rates >= 0.0) and inner.rates.sum() > 0.0
    assert inner.station.serving.shape == (6,) and inner.station.served.sum() == 2   # one station, 2 antennas
    env.close()


def test_pettingzoo_env_of_long_corridor_steps():
    pytest.importorskip("pettingzoo")
    from aam_mujoco.envs import parallel_env

    env = parallel_env("long_corridor")
    obs, _ = env.reset(seed=0)
    assert len(obs) == 6
    obs, rewards, *_ = env.step({a: 13 for a in env.agents})
    assert len(rewards) == 6 and all(np.isfinite(list(rewards.values())))


def test_dm_control_fields_task_with_stations_steps():
    from aam_mujoco.envs.suite import corridor as corridor_domain
    from aam_mujoco.envs.suite.common import make_environment
    from aam_mujoco.scenario import load

    sc = load("long_corridor")
    task = corridor_domain.CorridorFlight(sc, control="fields", comm=True, random=0)
    env = make_environment(corridor_domain.make_physics(sc), task, 4.0, task.control_timestep, None)
    ts = env.reset()
    ts = env.step(np.ones(env.action_spec().shape))
    assert np.isfinite(ts.reward).all() and isinstance(task._station, StationNetwork)
