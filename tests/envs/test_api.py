"""What gymnasium, PettingZoo, SuperSuit and SB3 users expect: reset options (domain randomisation, unknown keys
refused), no step after the end, the final step's episode summary, the PettingZoo global state, PettingZoo's SB3
tutorial path (with black_death_v3 for staggered arrivals) and SB3 PPO on it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import aam_mujoco.envs  # noqa: F401  (registers the ids)
from aam_mujoco.envs.corridor_env import CorridorFieldsEnv


def test_reset_options_randomise_the_episode() -> None:
    env = CorridorFieldsEnv("three_obstacles", slots=2, comm=False)
    env.reset(seed=0)
    base = env.flight.world.obstacle_positions
    env.reset(seed=0, options={"obstacle_jitter_m": 20.0, "initial_gains": [1.5, 0.8, 1.2]})
    moved = env.flight.world.obstacle_positions - base
    assert np.all(np.abs(moved) <= 20.0) and np.abs(moved).max() > 1.0       # within the bound, and moved
    np.testing.assert_array_equal(env.gains, np.tile([1.5, 0.8, 1.2], (3, 1)))
    env.reset(seed=0, options={"obstacle_jitter_m": 20.0})
    np.testing.assert_array_equal(env.flight.world.obstacle_positions - base, moved)   # seeded: the same draw
    env.reset(seed=0)
    np.testing.assert_array_equal(env.flight.world.obstacle_positions, base)           # an option lasts one episode
    np.testing.assert_array_equal(env.gains, env.scenario.gains())


def test_reset_options_switch_the_disturbances() -> None:
    env = CorridorFieldsEnv("three_obstacles", slots=2, comm=False)
    env.reset(seed=0, options={"disturbances": {"wind": (3.0, -1.0, 0.0), "gust_std": 0.0}})
    np.testing.assert_array_equal(env.flight.world.wind, np.tile([3.0, -1.0, 0.0], (3, 1)))
    env.reset(seed=0, options={"disturbances": False})
    assert not env.flight.disturbances and np.all(env.flight.world.wind == 0.0)
    env.reset(seed=0)
    assert env.flight.disturbances


@pytest.mark.parametrize(("options", "match"), [
    ({"wind": 3}, r"options: unknown key\(s\) 'wind'; allowed: disturbances, obstacle_jitter_m, initial_gains"),
    ({"obstacle_jitter_m": -1}, "options: obstacle_jitter_m must be a number of metres in"),
    ({"initial_gains": [3.0, 1.0, 1.0]}, r"options: initial_gains must be .* each in \[0.5, 2\]"),
    ({"initial_gains": "fast"}, "options: initial_gains must be"),
    ({"disturbances": {"gust": 1}}, r"options: disturbances: unknown key\(s\) 'gust'"),
    ({"disturbances": 2}, "options: disturbances must be True, False or a mapping"),
    ([1, 2], "options: must be a mapping"),
])
def test_bad_reset_options_are_refused_in_one_line(options, match: str) -> None:
    env = CorridorFieldsEnv("three_obstacles", slots=2, comm=False)
    with pytest.raises(ValueError, match=match) as err:
        env.reset(seed=0, options=options)
    assert "\n" not in str(err.value)
    assert env.flight is None                                  # nothing was built


def test_a_step_after_the_end_is_refused_and_reset_starts_again() -> None:
    env = gym.make("aam_mujoco/CorridorFieldsNoComm-NoObstacles-v0", slots=2)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    *_, truncated, info = env.step(env.action_space.sample())
    assert truncated
    with pytest.raises(RuntimeError, match=r"step\(\) after the episode ended \(slot 2 of 2.*call reset\(\)"):
        env.step(env.action_space.sample())
    env.reset(seed=1)
    env.step(env.action_space.sample())


def test_the_final_step_carries_the_episode_summary() -> None:
    env = CorridorFieldsEnv("three_obstacles", slots=3)
    env.reset(seed=0)
    total, infos = 0.0, []
    for _ in range(3):
        _, r, term, trunc, info = env.step(np.full(3, 13))
        total += r
        infos.append(info)
    assert "episode" not in infos[0] and "episode" not in infos[1]
    summary = infos[-1]["episode"]
    assert summary["l"] == 3 and summary["r"] == pytest.approx(total, rel=1e-12)
    metrics = env.episode_metrics()
    assert {k: summary[k] for k in metrics} == metrics
    assert summary["mean_deviation_m"] == pytest.approx(infos[-1]["episode_mean_deviation_m"], rel=1e-9)


def test_vector_envs_carry_the_summary_and_record_episode_statistics_needs_another_key() -> None:
    envs = gym.make_vec("aam_mujoco/CorridorFieldsNoComm-NoObstacles-v0", num_envs=2, vectorization_mode="sync",
                        slots=2)
    envs.reset(seed=0)
    envs.step(envs.action_space.sample())
    *_, trunc, infos = envs.step(envs.action_space.sample())
    assert trunc.all() and infos["_episode"].all() and infos["episode"]["l"].tolist() == [2, 2]
    envs.close()
    wrapped = gym.wrappers.RecordEpisodeStatistics(CorridorFieldsEnv("no_obstacles", slots=1, comm=False,
                                                                     episode_key="summary"))
    wrapped.reset(seed=0)
    *_, info = wrapped.step(np.full(3, 13))
    assert info["episode"]["l"] == 1 and info["summary"]["l"] == 1


def test_bad_episode_key_is_refused() -> None:
    with pytest.raises(ValueError, match="episode_key: must be a non-empty string or None"):
        CorridorFieldsEnv("no_obstacles", episode_key="")


def test_check_env_with_the_summary_off() -> None:
    check_env(CorridorFieldsEnv("no_obstacles", slots=2, comm=False, episode_key=None), skip_render_check=True)


# ---- PettingZoo -------------------------------------------------------------------------------------------------
pettingzoo = pytest.importorskip("pettingzoo")
from aam_mujoco.envs import parallel_env  # noqa: E402


def test_the_parallel_env_state_is_every_row() -> None:
    env = parallel_env(scenario="three_obstacles", slots=2, comm=False)
    with pytest.raises(RuntimeError, match=r"reset\(\) before state\(\)"):
        env.state()
    obs, _ = env.reset(seed=0)
    state = env.state()
    assert env.state_space.contains(state)
    np.testing.assert_array_equal(state, np.concatenate([obs[a] for a in env.possible_agents]))
    obs, *_ = env.step({a: 0 for a in env.agents})
    np.testing.assert_array_equal(env.state(), np.concatenate([obs[a] for a in env.possible_agents]))


def test_the_parallel_env_ends_with_the_summary_and_flies_no_more() -> None:
    env = parallel_env(scenario="no_obstacles", slots=2, comm=False)
    env.reset(seed=0)
    env.step({a: 13 for a in env.agents})
    *_, infos = env.step({a: 13 for a in env.agents})
    assert not env.agents and all(infos[a]["episode"]["l"] == 2 for a in infos)
    t = env.env.flight.time
    assert env.step({}) == ({}, {}, {}, {}, {}) and env.env.flight.time == t   # what black_death_v3 asks for


def test_unknown_options_of_the_parallel_env_warn_in_one_line() -> None:
    env = parallel_env(scenario="no_obstacles", slots=2, comm=False)
    with pytest.warns(UserWarning, match=r"options: unknown key\(s\) 'options' ignored; allowed: disturbances"):
        env.reset(seed=0, options={"options": 1, "initial_gains": [1.2, 1.0, 1.0]})
    np.testing.assert_array_equal(env.env.gains, np.tile([1.2, 1.0, 1.0], (3, 1)))


ss = pytest.importorskip("supersuit")


def _tutorial_vec_env(scenario: str, copies: int, num_cpus: int = 0, black_death: bool = False, **kwargs):
    """PettingZoo's SB3 tutorial, as it writes it (reset first, then the two SuperSuit conversions)."""
    env = parallel_env(scenario=scenario, **kwargs)
    env.reset(seed=0)
    if black_death:
        env = ss.black_death_v3(env)
    env = ss.pettingzoo_env_to_vec_env_v1(env)
    return ss.concat_vec_envs_v1(env, copies, num_cpus=num_cpus, base_class="stable_baselines3")


def test_pettingzoo_sb3_tutorial_path_runs_with_a_process() -> None:
    venv = _tutorial_vec_env("no_obstacles", 2, num_cpus=1, slots=3, comm=False)
    try:
        obs = venv.reset()
        assert obs.shape == (2 * 3, venv.observation_space.shape[0])
        for _ in range(4):                                       # past the end: SuperSuit resets every copy
            obs, rewards, dones, infos = venv.step(np.full(6, 13))
        assert rewards.shape == (6,) and len(infos) == 6
    finally:
        venv.close()


def _arrives_in_turn(env) -> bool:
    """Whether some agent left while others flew on (a staggered arrival) in one episode of `env`."""
    env.reset(seed=0)
    staggered = False
    while env.agents:
        before = len(env.agents)
        env.step({a: 13 for a in env.agents})
        staggered |= 0 < len(env.agents) < before
    return staggered


def test_staggered_arrivals_need_black_death_and_it_keeps_every_agent() -> None:
    kwargs = {"slots": 60, "comm": False}
    assert _arrives_in_turn(parallel_env(scenario="no_obstacles_trail", **kwargs))
    wrapped = ss.black_death_v3(parallel_env(scenario="no_obstacles_trail", **kwargs))
    obs, _ = wrapped.reset(seed=0)
    seen_dead = False
    while wrapped.agents:
        obs, rew, term, trunc, _ = wrapped.step({a: 13 for a in wrapped.agents})
        assert set(obs) == set(wrapped.possible_agents) or not wrapped.agents
        dead = [a for a in obs if not np.any(obs[a])]
        seen_dead |= bool(dead) and bool(wrapped.agents)
        assert all(rew[a] == 0.0 for a in dead)                  # the dead: zero observation, zero reward
    assert seen_dead
    venv = _tutorial_vec_env("no_obstacles_trail", 1, black_death=True, **kwargs)
    venv.reset()
    for _ in range(40):
        venv.step(np.full(3, 13))
    venv.close()


def test_sb3_ppo_learns_on_the_tutorial_path_for_a_few_hundred_steps() -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    venv = _tutorial_vec_env("no_obstacles", 2, slots=4, comm=False)
    model = sb3.PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, device="cpu")  # no seed=: SuperSuit's
    # ConcatVecEnv has no seed() (the tutorial passes none)
    model.learn(total_timesteps=192)
    assert model.num_timesteps >= 192 and len(model.ep_info_buffer) > 0
    venv.close()
