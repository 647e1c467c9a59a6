"""The PettingZoo parallel env: PettingZoo's own API tests, agents removed on arrival (their eVTOLs fly on), the
per-agent rewards and observations equal to the gym env's rows, and the shared-parameter DQN example."""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from pettingzoo.test import api_test, parallel_api_test  # noqa: E402
from pettingzoo.utils import parallel_to_aec  # noqa: E402

from aam_mujoco.envs import parallel_env  # noqa: E402
from aam_mujoco.envs.corridor_env import CorridorFieldsEnv  # noqa: E402
from aam_mujoco.flight.retune import NO_CHANGE_ACTION  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def _small(**kwargs):
    return parallel_env(scenario="no_obstacles", slots=3, comm=False, **kwargs)


def test_parallel_api_test_passes_without_warnings() -> None:
    with warnings.catch_warnings():
        warnings.filterwarnings("error", module="pettingzoo")
        parallel_api_test(_small(), num_cycles=10)


def test_aec_api_test_of_the_converted_env_passes() -> None:
    api_test(parallel_to_aec(_small()), num_cycles=10)


def test_spaces_and_agents() -> None:
    env = parallel_env(scenario="no_obstacles", count=2, comm=False, slots=2)
    assert env.possible_agents == ["evtol_0", "evtol_1"]
    assert env.action_space("evtol_1").n == 27
    assert env.observation_space("evtol_0").shape == (env.env.obs_dim,)
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(infos) == {"evtol_0", "evtol_1"}
    with pytest.raises(ValueError, match=r"no action for live agents \['evtol_1'\]"):
        env.step({"evtol_0": 13})
    with pytest.raises(ValueError, match="actions must be integers"):
        env.step({"evtol_0": 13, "evtol_1": 2.5})


def test_rewards_and_observations_are_the_gym_envs_rows() -> None:
    env, gym_env = _small(), CorridorFieldsEnv("no_obstacles", slots=3, comm=False)
    obs, _ = env.reset(seed=4)
    g_obs, _ = gym_env.reset(seed=4)
    rng = np.random.default_rng(4)
    for _ in range(2):
        codes = rng.integers(0, 27, 3)
        obs, rew, *_ = env.step({f"evtol_{i}": int(c) for i, c in enumerate(codes)})
        g_obs, _, _, _, info = gym_env.step(codes)
        for i in range(3):
            np.testing.assert_array_equal(obs[f"evtol_{i}"], g_obs[i])
            assert rew[f"evtol_{i}"] == info["rewards"][i]


def test_an_arrived_agent_is_removed_and_its_evtol_flies_on() -> None:
    env = _small()
    env.reset(seed=0)
    flight = env.env.flight
    corridor = flight.corridor
    q, v = flight.positions, flight.velocities
    s = corridor.length - 10.0
    q[0] = flight.scenario.lane_positions(np.array([s]))[0][0]          # eVTOL 0 just before the exit plane
    v[0] = corridor.tangent_at(np.array([s]))[0] * flight.scenario.platoon.entry_speed
    flight.sync_to(q, v)
    _, rew, term, trunc, infos = env.step({a: 26 for a in env.agents})
    assert term == {"evtol_0": True, "evtol_1": False, "evtol_2": False} and not any(trunc.values())
    assert infos["evtol_0"]["arrived"] and env.agents == ["evtol_1", "evtol_2"]
    gains0, q0 = env.env.gains[0].copy(), flight.positions[0].copy()
    obs, rew, term, trunc, _ = env.step({"evtol_1": 0, "evtol_2": 0})
    assert set(obs) == set(rew) == {"evtol_1", "evtol_2"}
    np.testing.assert_array_equal(env.env.gains[0], gains0)                # its last gains
    assert np.linalg.norm(flight.positions[0] - q0) > 10.0 and flight.count == 3   # still flying, still there
    _, _, term, trunc, _ = env.step({a: NO_CHANGE_ACTION for a in env.agents})
    assert trunc == {"evtol_1": True, "evtol_2": True} and env.agents == []


def test_example_trains_a_shared_dqn(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("marl_shared_dqn", ROOT / "examples" / "marl_shared_dqn.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    summary = module.main(["--episodes", "2", "--slots", "3", "--seed", "1"])
    assert summary["episodes"] == 2 and summary["transitions"] == 2 * 3 * 3    # 3 agents x 3 slots, no one arrives
    assert summary["updates"] > 0 and all(np.isfinite(summary["returns"]))
