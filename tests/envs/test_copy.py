"""Copyable envs: pickle, cloudpickle and deepcopy before and after reset, and the copy continues the episode bit for
bit (the gym env with and without the SIM, the PettingZoo env, the dm_control tasks, the World itself)."""

from __future__ import annotations

import copy
import pickle

import cloudpickle
import numpy as np
import pytest

from aam_mujoco.envs.corridor_env import CorridorFieldsEnv

COPIES = {"pickle": lambda e: pickle.loads(pickle.dumps(e)),
          "cloudpickle": lambda e: cloudpickle.loads(cloudpickle.dumps(e)),
          "deepcopy": copy.deepcopy}


def _same_step(a: tuple, b: tuple) -> None:
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1:4] == b[1:4]
    for key in ("rewards", "gains", "arrived", "collided"):
        np.testing.assert_array_equal(a[4][key], b[4][key])
    assert a[4]["episode_mean_deviation_m"] == b[4]["episode_mean_deviation_m"]


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("kwargs", [{"scenario": "three_obstacles", "slots": 4},
                                    {"scenario": "no_obstacles_trail", "slots": 4, "comm": False}])
def test_the_copy_after_reset_continues_the_episode(how: str, kwargs: dict) -> None:
    env = CorridorFieldsEnv(**kwargs)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    env.step(rng.integers(0, 27, env.count))
    twin = COPIES[how](env)
    for _ in range(2):
        action = rng.integers(0, 27, env.count)
        _same_step(env.step(action), twin.step(action))
    a, b = env.step(np.full(env.count, 13)), twin.step(np.full(env.count, 13))
    _same_step(a, b)
    assert a[3] and a[4]["episode"] == b[4]["episode"]       # the final step's summaries agree too


@pytest.mark.parametrize("how", sorted(COPIES))
def test_a_copy_before_reset_flies_the_same_episode(how: str) -> None:
    env = CorridorFieldsEnv("three_obstacles", slots=2)
    twin = COPIES[how](env)
    np.testing.assert_array_equal(env.reset(seed=9)[0], twin.reset(seed=9)[0])
    _same_step(env.step(np.arange(3)), twin.step(np.arange(3)))


def test_the_copy_is_independent() -> None:
    env = CorridorFieldsEnv("no_obstacles", slots=3, comm=False)
    env.reset(seed=1)
    twin = copy.deepcopy(env)
    before = twin.flight.positions
    env.step(np.full(3, 26))
    np.testing.assert_array_equal(twin.flight.positions, before)   # stepping the original leaves the copy alone
    assert twin.flight.world.data is not env.flight.world.data


def test_the_parallel_env_copies_and_continues() -> None:
    pytest.importorskip("pettingzoo")
    from aam_mujoco.envs import parallel_env

    env = parallel_env(scenario="no_obstacles", slots=3)
    env.reset(seed=2)
    for how in sorted(COPIES):
        twin = COPIES[how](env)
        actions = {a: 20 for a in env.agents}
        a, b = twin.step(actions), COPIES[how](env).step(actions)
        for x, y in zip(a, b, strict=True):
            assert x.keys() == y.keys()
        for agent in a[0]:
            np.testing.assert_array_equal(a[0][agent], b[0][agent])
            assert a[1][agent] == b[1][agent]


@pytest.mark.parametrize("task", [("corridor", "three_obstacles_fields"), ("corridor", "curved"),
                                  ("evtol", "waypoint")])
def test_the_dm_control_tasks_copy_and_continue(task: tuple[str, str]) -> None:
    from aam_mujoco.envs import suite

    env = suite.load(*task, task_kwargs={"random": 0})
    for how in sorted(COPIES):
        COPIES[how](env)                                     # before reset
    env.reset()
    spec = env.action_spec()
    action = np.clip(np.full(spec.shape, 0.3), spec.minimum, spec.maximum)
    env.step(action)
    for how in sorted(COPIES):
        twin = COPIES[how](env)
        for _ in range(3):
            a, b = env.step(action), twin.step(action)
            assert a.reward == b.reward
            for key in a.observation:
                np.testing.assert_array_equal(a.observation[key], b.observation[key])


def test_a_world_copy_steps_bit_for_bit() -> None:
    env = CorridorFieldsEnv("appearing_obstacle", slots=2, comm=False)   # an obstacle appears in flight
    env.reset(seed=0)
    env.step(np.full(3, 13))
    world = env.flight.world
    twin = pickle.loads(pickle.dumps(world))
    np.testing.assert_array_equal(world.get_state(), twin.get_state())
    thrusts = np.full((3, world.rotor_count), 0.3 * world.vehicle.thrust_max.max())
    for _ in range(50):
        world.set_rotor_thrusts(thrusts)
        twin.set_rotor_thrusts(thrusts)
        world.step()
        twin.step()
    np.testing.assert_array_equal(world.get_state(), twin.get_state())
    assert world.events == twin.events and world.touching == twin.touching


@pytest.mark.parametrize("how", sorted(COPIES))
def test_a_copy_in_dryden_turbulence_and_wind_continues_with_its_energy(how: str) -> None:
    env = CorridorFieldsEnv("three_obstacles", slots=3, comm=False,
                            disturbances={"turbulence": "dryden", "turbulence_level": "moderate",
                                          "wind": [0.0, 3.0, 0.0]})
    env.reset(seed=5)
    env.step(np.full(env.count, 13))
    twin = COPIES[how](env)
    for world in (env.flight.world, twin.flight.world):
        assert world.turbulence is not None and world.energy is not None
    for _ in range(2):
        _same_step(env.step(np.full(env.count, 4)), twin.step(np.full(env.count, 4)))
    a, b = env.flight.world, twin.flight.world
    np.testing.assert_array_equal(a.get_state(), b.get_state())
    np.testing.assert_array_equal(a.air_velocity, b.air_velocity)
    np.testing.assert_array_equal(a.energy.energy, b.energy.energy)
    np.testing.assert_array_equal(a.energy.peak, b.energy.peak)
    assert a.energy.energy.min() > 0.0 and np.any(a.air_velocity[:, 1] != 3.0)      # metered, turbulent
