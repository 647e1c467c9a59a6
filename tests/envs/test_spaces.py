"""Spaces RL libraries take: flatten_obs, neighbours=K (rows of any platoon size, against the default rows), the
one-eVTOL Discrete(27) id, per_evtol_vec_env with SB3's DQN, formation/spacing/count, and the default layout unmoved."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import aam_mujoco.envs  # noqa: F401  (registers the ids)
from aam_mujoco.envs import SINGLE_ID
from aam_mujoco.envs.corridor_env import CorridorFieldsEnv
from aam_mujoco.flight.retune import NEAREST_OBSTACLES, layout, observation_size


def test_the_default_layout_is_the_shipped_one() -> None:
    assert CorridorFieldsEnv("three_obstacles").metadata_layout() == layout(3)
    assert set(layout(3)) == {"env", "M", "obs_dim", "obs_fields", "n_actions", "gain_step", "gain_range",
                              "nearest_obstacles"}
    assert layout(3, flatten_obs=True, neighbours=4)["obs_dim"] == observation_size(7, 4) == 14 + 9 * 4


@pytest.mark.parametrize("kwargs", [{"flatten_obs": True}, {"neighbours": 2}, {"neighbours": 3, "flatten_obs": True},
                                    {"single_evtol": True}, {"formation": "triangle", "spacing": 40.0}])
def test_check_env_on_every_option(kwargs: dict) -> None:
    check_env(CorridorFieldsEnv("three_obstacles", slots=2, comm=False, **kwargs), skip_render_check=True)


def test_flatten_obs_is_the_rows_in_order() -> None:
    rows, flat = (CorridorFieldsEnv("three_obstacles", slots=2, flatten_obs=f) for f in (False, True))
    a, b = rows.reset(seed=2)[0], flat.reset(seed=2)[0]
    assert flat.observation_space.shape == (a.size,)
    np.testing.assert_array_equal(b, a.reshape(-1))
    np.testing.assert_array_equal(flat.step(np.arange(3))[0], rows.step(np.arange(3))[0].reshape(-1))


def test_neighbour_rows_hold_the_default_rows_nearest_first_and_the_masks() -> None:
    env = CorridorFieldsEnv("three_obstacles", slots=2, comm=False)
    near = CorridorFieldsEnv("three_obstacles", slots=2, comm=False, neighbours=3)
    a, b = env.reset(seed=4)[0], near.reset(seed=4)[0]
    q = env.flight.positions
    for i in range(3):
        others = a[i, 3:9].reshape(2, 3)                          # index order in the default row
        mine = b[i, 3:12].reshape(3, 3)
        order = np.argsort([np.linalg.norm(q[j] - q[i]) for j in range(3) if j != i], kind="stable")
        np.testing.assert_array_equal(mine[:2], others[order])      # the nearest first
        np.testing.assert_array_equal(mine[2], 0.0)                 # padded
        np.testing.assert_array_equal(b[i, 12:15], [1.0, 1.0, 0.0])  # the mask
        np.testing.assert_array_equal(b[i, 15:21], a[i, 9:15])      # centreline offset, velocity
        k = 4 * NEAREST_OBSTACLES
        np.testing.assert_array_equal(b[i, 21:21 + k], a[i, 15:15 + k])  # the two nearest obstacles
        present = int(env.flight.world.obstacle_active.sum())
        np.testing.assert_array_equal(b[i, 33:36], [1.0] * min(present, 3) + [0.0] * (3 - min(present, 3)))
        np.testing.assert_array_equal(b[i, 36:], a[i, 15 + k:])     # gains, progress, slot fraction


def test_one_policy_size_for_any_platoon() -> None:
    dims = {CorridorFieldsEnv("no_obstacles", count=c, neighbours=2, slots=1, comm=False).observation_space.shape[1]
            for c in (1, 2, 5)}
    assert dims == {observation_size(1, 2)}


def test_the_single_evtol_id() -> None:
    env = gym.make(SINGLE_ID, scenario="no_obstacles", slots=2, comm=False)
    assert env.action_space == gym.spaces.Discrete(27) and env.observation_space.shape == (observation_size(1),)
    env.reset(seed=0)
    *_, info = env.step(26)
    np.testing.assert_allclose(info["gains"], [[1.06, 1.06, 1.06]])
    with pytest.raises(ValueError, match="count: single_evtol flies a platoon of one"):
        CorridorFieldsEnv("no_obstacles", single_evtol=True, count=3)


def test_batched_env_takes_the_options() -> None:
    envs = gym.make_vec(SINGLE_ID, num_envs=3, vectorization_mode="vector_entry_point", scenario="no_obstacles",
                        slots=2, comm=False)
    sync = gym.make_vec(SINGLE_ID, num_envs=3, vectorization_mode="sync", scenario="no_obstacles", slots=2,
                        comm=False)
    a, b = envs.reset(seed=1)[0], sync.reset(seed=1)[0]
    assert a.shape == (3, observation_size(1)) and envs.action_space.shape == (3,)
    np.testing.assert_allclose(a, b, atol=1e-6)
    ra, rb = envs.step(np.array([0, 13, 26])), sync.step(np.array([0, 13, 26]))
    np.testing.assert_allclose(ra[0], rb[0], atol=1e-6)
    np.testing.assert_allclose(ra[1], rb[1], rtol=1e-9)


def test_per_evtol_vec_env_trains_sb3_dqn() -> None:
    pytest.importorskip("supersuit")
    sb3 = pytest.importorskip("stable_baselines3")
    from aam_mujoco.envs import per_evtol_vec_env

    venv = per_evtol_vec_env("no_obstacles_trail", copies=2, slots=3, comm=False, neighbours=2)
    assert venv.num_envs == 6 and venv.action_space == gym.spaces.Discrete(27)
    model = sb3.DQN("MlpPolicy", venv, learning_starts=12, buffer_size=500, train_freq=2, batch_size=8,
                    device="cpu")
    model.learn(total_timesteps=240)
    assert model.num_timesteps >= 240 and model.replay_buffer.size() > 0
    venv.close()
    with pytest.raises(ValueError, match=r"copies: must be an integer in 1\.\.256"):
        per_evtol_vec_env("no_obstacles", copies=0)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"formation": "ring"}, "formation: must be one of 'line', 'triangle', 'grid', 'trail'"),
    ({"spacing": 5.0}, "spacing: must be >= safety_separation"),
    ({"spacing": "wide"}, "spacing: must be a number of metres"),
    ({"count": 50}, "count=50: .* outside the corridor radius"),
    ({"neighbours": 0}, r"neighbours: must be None or an integer in 1\.\.16"),
    ({"flatten_obs": 1}, "flatten_obs: must be True or False"),
])
def test_bad_space_and_platoon_keywords_are_refused_in_one_line(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match) as err:
        CorridorFieldsEnv("three_obstacles", **kwargs)
    assert "\n" not in str(err.value)


def test_formation_and_spacing_fit_a_count_the_line_cannot() -> None:
    env = CorridorFieldsEnv("three_obstacles", count=50, formation="grid", spacing=30.0, slots=1, comm=False)
    assert env.scenario.platoon.formation == "grid" and env.count == 50
    env.reset(seed=0)
    q = env.flight.positions
    assert env.flight.corridor.inside(q).all()                     # every member starts inside the corridor
    d = np.linalg.norm(q[:, None] - q[None], axis=2) + np.eye(50) * 1e9
    assert d.min() > 2.0 * env.flight.world.vehicle.bounding_radius   # no two start overlapping


def test_pettingzoo_api_tests_with_neighbours_and_the_refused_options() -> None:
    pytest.importorskip("pettingzoo")
    from pettingzoo.test import api_test, parallel_api_test
    from pettingzoo.utils import parallel_to_aec

    from aam_mujoco.envs import parallel_env

    parallel_api_test(parallel_env(scenario="three_obstacles", slots=3, comm=False, neighbours=2), num_cycles=5)
    api_test(parallel_to_aec(parallel_env(scenario="no_obstacles", slots=3, comm=False, neighbours=1)), num_cycles=5)
    for name in ("flatten_obs", "single_evtol"):
        with pytest.raises(ValueError, match=f"{name}: the PettingZoo env's observations and actions are per agent"):
            parallel_env(scenario="no_obstacles", **{name: True})


def test_sb3_dqn_on_the_single_evtol_id() -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    env = gym.make(SINGLE_ID, scenario="no_obstacles", slots=4, comm=False)
    model = sb3.DQN("MlpPolicy", env, learning_starts=20, buffer_size=500, train_freq=4, batch_size=16, seed=0,
                    device="cpu")
    model.learn(total_timesteps=200)
    assert model.num_timesteps >= 200 and len(model.ep_info_buffer) > 0   # the envs' episode summaries reach SB3
