"""The batched vector env: sub-env for sub-env equal to N separate single envs with the same seeds (to 1e-9, through
autoresets, with and without the SIM, with copies beyond the 30 collision bits), the platoons never interact, the
final-step summary, copies, and bad keywords and options refused in one line."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest

import aam_mujoco.envs  # noqa: F401  (registers the ids)
from aam_mujoco.envs import ENV_IDS, VECTOR_ENTRY_POINT
from aam_mujoco.envs.batched import CorridorFieldsVectorEnv
from aam_mujoco.flight.batch import BatchFlight
from aam_mujoco.flight.step import Flight
from aam_mujoco.physics import platoons
from aam_mujoco.scenario import load
from aam_mujoco.util.paths import scenario_path


def _compare(env_id: str, n: int, steps: int, slots: int, seed: int = 5, **kwargs) -> int:
    """Steps the batched env and gymnasium's SyncVectorEnv of single envs side by side; returns the autoresets."""
    batched = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", slots=slots, **kwargs)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", slots=slots, **kwargs)
    ob, ib = batched.reset(seed=seed)
    os_, is_ = sync.reset(seed=seed)
    np.testing.assert_allclose(ob, os_, rtol=0, atol=1e-6)               # float32 rows
    rng = np.random.default_rng(seed)
    resets = 0
    for _ in range(steps):
        a = rng.integers(0, 27, (n, batched.single_action_space.shape[0]))
        rb, rs = batched.step(a), sync.step(a)
        np.testing.assert_allclose(rb[0], rs[0], rtol=0, atol=1e-6)
        np.testing.assert_allclose(rb[1], rs[1], rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(rb[2], rs[2])
        np.testing.assert_array_equal(rb[3], rs[3])
        ib, is_ = rb[4], rs[4]
        for key in ("episode_mean_deviation_m", "mean_deviation_m", "reward_target", "reward_separation",
                    "reward_clearance", "reward_rate"):
            np.testing.assert_allclose(ib[key], is_[key], rtol=1e-9, atol=1e-9, err_msg=key)
        np.testing.assert_array_equal(ib["slot"], is_["slot"])
        if "episode" in is_:
            np.testing.assert_array_equal(ib["_episode"], is_["_episode"])
            done = is_["_episode"]
            for key in ("r", "l", "mean_deviation_m", "max_deviation_m", "time_outside_corridor_s"):
                np.testing.assert_allclose(ib["episode"][key][done].astype(float),
                                           is_["episode"][key][done].astype(float), rtol=1e-9, atol=1e-9)
            resets += int(done.sum())
    batched.close()
    sync.close()
    return resets


def test_equal_to_separate_envs_through_autoresets_with_the_sim() -> None:
    assert _compare("aam_mujoco/CorridorFields-ThreeObstacles-v0", 3, 5, 2) == 6


def test_equal_to_separate_envs_with_wind_gusts_and_sensor_noise() -> None:
    """Each sub-env draws its gusts and its reported positions' noise (for the SIM) from its own generator."""
    _compare("aam_mujoco/CorridorFields-ThreeObstacles-v0", 3, 5, 2, seed=8,
             disturbances={"wind": (2.0, -1.0, 0.0), "gust_std": 1.5, "sensor_noise_m": 2.0})


def test_equal_to_separate_envs_with_the_space_options() -> None:
    _compare("aam_mujoco/CorridorFieldsNoComm-ThreeObstacles-v0", 2, 3, 2, seed=3, neighbours=2, flatten_obs=True)


def test_equal_to_separate_envs_beyond_the_collision_bits() -> None:
    """Copies 30 and 31 share bits with 0 and 1 and fly a spacing apart: still each its own env."""
    assert _compare("aam_mujoco/CorridorFieldsNoComm-FiveObstacles-v0", 32, 2, 2, seed=1) == 32


def test_equal_to_separate_envs_with_platoons_larger_than_the_communication_neighbours() -> None:
    """Platoons of 5: each eVTOL's communication term on its 2 nearest within its own platoon, as alone."""
    _compare("aam_mujoco/CorridorFieldsNoComm-NoObstacles-v0", 3, 3, 2, seed=4, count=5)


def test_equal_to_separate_envs_with_staggered_ends() -> None:
    _compare("aam_mujoco/CorridorFieldsNoComm-NoObstacles-v0", 3, 5, 2, seed=2)


def test_platoons_on_the_same_spot_never_touch() -> None:
    """Two copies with the same seed fly the very same trajectories through each other: no contact, each as alone."""
    sc = load(scenario_path("three_obstacles"))
    batch = BatchFlight(sc, [7, 7], entry_jitter_m=5.0)
    alone = Flight(sc, seed=7, entry_jitter_m=5.0, visual=False)
    gains = np.full((6, 3), 1.1)
    for _ in range(2):
        batch.fly_slot(gains)
        alone.fly_slot(gains[:3])
    q = batch.positions
    np.testing.assert_array_equal(q[:3], q[3:])
    np.testing.assert_allclose(q[:3], alone.positions, rtol=0, atol=1e-9)
    assert batch.world.events == alone.world.events == []


def test_every_id_has_the_vector_entry_point_as_a_string() -> None:
    for env_id in ENV_IDS:
        assert gym.spec(env_id).vector_entry_point == VECTOR_ENTRY_POINT


def test_spaces_and_the_final_summary() -> None:
    envs = gym.make_vec("aam_mujoco/CorridorFieldsNoComm-NoObstacles-v0", num_envs=2,
                        vectorization_mode="vector_entry_point", slots=1)
    assert envs.single_action_space == gym.spaces.MultiDiscrete([27] * 3)
    obs, _ = envs.reset(seed=0)
    assert envs.observation_space.contains(obs)
    obs, rew, term, trunc, info = envs.step(np.full((2, 3), 13))
    assert trunc.all() and info["_episode"].all() and info["episode"]["l"].tolist() == [1, 1]
    np.testing.assert_allclose(info["episode"]["r"], rew)
    obs, rew, term, trunc, info = envs.step(np.full((2, 3), 13))     # next-step autoreset: the reset observations
    assert not (term | trunc).any() and np.all(rew == 0.0) and info["slot"].tolist() == [0, 0]
    assert envs.observation_space.contains(obs)


def test_the_batched_env_copies_and_continues() -> None:
    envs = CorridorFieldsVectorEnv(3, "three_obstacles", slots=4)
    fresh = pickle.loads(pickle.dumps(envs))                          # before reset
    np.testing.assert_array_equal(fresh.reset(seed=3)[0], copy.deepcopy(envs).reset(seed=3)[0])
    envs.reset(seed=3)
    envs.step(np.full((3, 3), 20))
    for how in (lambda e: pickle.loads(pickle.dumps(e)), copy.deepcopy):
        twin = how(envs)
        a, b = envs.step(np.full((3, 3), 5)), twin.step(np.full((3, 3), 5))
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"num_envs": 0}, r"num_envs: must be an integer in 1\.\.4096"),
    ({"num_envs": 2, "scenario": "appearing_obstacle"}, "moves or appears in flight; the batched env flies static"),
    ({"num_envs": 2, "render_mode": "rgb_array"}, "render_mode: the batched env does not render"),
    ({"num_envs": 2, "slots": 0}, r"slots: must be an integer in 1\.\.10000"),
])
def test_bad_keywords_are_refused_in_one_line(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match) as err:
        CorridorFieldsVectorEnv(**kwargs)
    assert "\n" not in str(err.value)


def test_bad_options_and_seeds_are_refused_in_one_line() -> None:
    envs = CorridorFieldsVectorEnv(2, "three_obstacles", slots=2, comm=False)
    for kwargs, match in (({"options": {"obstacle_jitter_m": 5.0}}, "share the obstacles"),
                          ({"options": {"gusts": 1}}, r"unknown key\(s\) 'gusts'"),
                          ({"seed": [1, 2, 3]}, "seed: must be an int, None or 2 seeds")):
        with pytest.raises(ValueError, match=match):
            envs.reset(**kwargs)
    envs.reset(seed=0, options={"initial_gains": [1.2, 1.0, 0.9], "disturbances": False})
    np.testing.assert_array_equal(envs.gains, np.tile([1.2, 1.0, 0.9], (6, 1)))
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 3\)"):
        envs.step(np.zeros(3, dtype=int))


def test_reset_ended_is_the_next_steps_reset() -> None:
    a = CorridorFieldsVectorEnv(2, "three_obstacles", slots=1)
    b = CorridorFieldsVectorEnv(2, "three_obstacles", slots=1)
    a.reset(seed=4)
    b.reset(seed=4)
    a.step(np.full((2, 3), 13))
    b.step(np.full((2, 3), 13))
    next_obs = a.step(np.full((2, 3), 0))[0]                # next-step autoreset: the action is ignored
    np.testing.assert_array_equal(b.reset_ended(), next_obs)
    np.testing.assert_array_equal(a.step(np.full((2, 3), 7))[0], b.step(np.full((2, 3), 7))[0])


def test_sb3_ppo_on_the_batched_env() -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    from aam_mujoco.envs.sb3 import sb3_vec_env

    venv = sb3_vec_env(4, "no_obstacles", slots=3, comm=False, flatten_obs=True)
    model = sb3.PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=256)
    assert model.num_timesteps >= 256 and len(model.ep_info_buffer) >= 16
    ep = model.ep_info_buffer[0]
    assert ep["l"] == 3 and {"r", "mean_deviation_m"} <= set(ep)


def test_a_divergence_ends_its_sub_env_and_interrupts_the_others() -> None:
    envs = CorridorFieldsVectorEnv(3, "no_obstacles", slots=5, comm=False)
    envs.reset(seed=0)
    f = envs.flight
    rows = np.arange(3, 6)                                     # sub-env 1: 3 km off the centreline
    far = f.positions[rows] + np.array([0.0, 3000.0, 0.0])
    platoons.restart_vehicles(f.world, rows, far + f.offsets[rows], f.velocities[rows], np.zeros(3))
    _, rewards, term, trunc, info = envs.step(np.full((3, 3), 13))
    assert term.tolist() == [False, True, False] and trunc.tolist() == [True, False, True]
    assert info["diverged"].tolist() == [False, True, False] and info["interrupted"].tolist() == [True, False, True]
    assert info["_episode"].all()                               # every sub-env ended: each has its summary
    obs, rewards, term, trunc, info = envs.step(np.full((3, 3), 13))   # all reset (next-step autoreset)
    assert not (term | trunc).any() and info["slot"].tolist() == [0, 0, 0]


def test_same_step_autoreset_is_gymnasiums() -> None:
    from gymnasium.vector import AutoresetMode

    env_id, n = "aam_mujoco/CorridorFieldsNoComm-NoObstacles-v0", 2
    batched = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", slots=2,
                           autoreset_mode="same_step")
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", slots=2,
                        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP})
    assert batched.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    np.testing.assert_allclose(batched.reset(seed=1)[0], sync.reset(seed=1)[0], atol=1e-6)
    for step in range(5):
        a = np.full((n, 3), 13 + step)
        (ob, rb, tb, ub, ib), (os_, rs, ts, us, is_) = batched.step(a), sync.step(a)
        np.testing.assert_allclose(ob, os_, atol=1e-6)
        np.testing.assert_allclose(rb, rs, rtol=1e-9)
        np.testing.assert_array_equal(tb | ub, ts | us)
        np.testing.assert_array_equal(ib["slot"], is_["slot"])
        if "final_obs" in is_:
            done = is_["_final_obs"]
            np.testing.assert_array_equal(ib["_final_obs"], done)
            for k in np.flatnonzero(done):
                np.testing.assert_allclose(ib["final_obs"][k], is_["final_obs"][k], atol=1e-6)
                np.testing.assert_allclose(float(ib["final_info"]["episode"]["r"][k]),
                                           float(is_["final_info"]["episode"]["r"][k]), rtol=1e-9)
    with pytest.raises(ValueError, match="autoreset_mode: must be one of 'next_step', 'same_step'"):
        CorridorFieldsVectorEnv(2, "no_obstacles", autoreset_mode="later")


def test_equal_to_separate_envs_through_several_stations() -> None:
    """long_corridor's three stations: each sub-env's station network serves (associates, schedules) as alone."""
    _compare("aam_mujoco/CorridorFields-LongCorridor-v0", 2, 3, 2, seed=2)
