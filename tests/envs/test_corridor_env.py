"""The gymnasium environment: registration, spaces, reset/step contracts, check_env, seeding, the reward's terms
against hand-computed values, termination, and the checkpoint layout guard."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import aam_mujoco.envs  # noqa: F401  (registers the ids)
from aam_mujoco.envs.corridor_env import REWARD_TERMS, CorridorFieldsEnv, RewardWeights
from aam_mujoco.flight.retune import ACTION_DELTAS, GAIN_MAX, GAIN_MIN, NO_CHANGE_ACTION


def test_ids_are_registered() -> None:
    for env_id in ("aam_mujoco/CorridorFields-v0", "aam_mujoco/CorridorFields-NoObstacles-v0",
                   "aam_mujoco/CorridorFields-ThreeObstacles-v0", "aam_mujoco/CorridorFieldsNoComm-FiveObstacles-v0"):
        assert env_id in gym.registry


def test_spaces_and_check_env() -> None:
    env = CorridorFieldsEnv("no_obstacles")
    assert env.action_space == gym.spaces.MultiDiscrete([27, 27, 27])
    assert env.observation_space.shape == (3, env.obs_dim)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert {"rewards", "mean_deviation_m", "sum_rate_bps_hz", "collisions"} <= set(info)


def test_same_seed_same_episode() -> None:
    def episode(seed: int) -> list:
        env = gym.make("aam_mujoco/CorridorFieldsNoComm-ThreeObstacles-v0")
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        out = [obs]
        for _ in range(4):
            obs, r, term, trunc, _ = env.step(env.action_space.sample())
            out += [obs, r]
        env.close()
        return out

    a, b, c = episode(5), episode(5), episode(6)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])  # another seed jitters the entry


def test_gains_follow_actions_and_stay_in_range() -> None:
    env = CorridorFieldsEnv("no_obstacles", comm=False)
    env.reset(seed=0)
    g0 = env.gains.copy()
    action = np.array([0, NO_CHANGE_ACTION, 26])  # all -0.06, no change, all +0.06
    env.step(action)
    np.testing.assert_allclose(env.gains, g0 + ACTION_DELTAS[action])
    for _ in range(60):
        _, _, term, trunc, _ = env.step(np.array([26, 26, 26]))
        if term or trunc:
            break
    assert env.gains.max() <= GAIN_MAX and env.gains.min() >= GAIN_MIN
    env.reset(seed=1)                                   # a step after the episode ended is refused (test_api.py)
    with pytest.raises(ValueError, match="actions"):
        env.step(np.array([27, 0, 0]))


def test_reward_terms_against_hand_computation() -> None:
    w = RewardWeights(alpha1=1.0, alpha2=0.5, beta=0.5, rate=0.1, deviation=10.0, outside=5.0)
    env = CorridorFieldsEnv("no_obstacles", weights=w)
    env.reset(seed=0)
    f = env.flight
    corridor = f.corridor
    q = np.array([[0.0, -20.0, 100.0], [0.0, 20.0, 100.0], [0.0, 0.0, 300.0]])  # third eVTOL outside (200 m up)
    v = np.array([[30.0, 0.0, 0.0], [30.0, 3.0, 0.0], [0.0, 0.0, 0.0]])
    rates = np.array([1.0, 2.0, 0.5])
    r = env._rewards(q, q, v, rates)
    vmax, dsep, L, R = f.field_params.v_max, f.field_params.d_sep, corridor.length, corridor.radius
    expect = np.zeros(3)
    for i in range(3):
        to = f.exits[i] - q[i]
        d = np.linalg.norm(to)
        expect[i] = (v[i] @ to / d / vmax) * (1 + 0.5 * d / L)
        for j in range(3):
            dij = np.linalg.norm(q[i] - q[j])
            if j != i and dij < dsep:
                vsep = (v[i] - v[j]) @ (q[i] - q[j]) / dij / vmax
                expect[i] += 0.5 * vsep / (dij / dsep)
        expect[i] += 0.1 * rates.sum()
        dev = np.linalg.norm(q[i, 1:] - np.array([0.0, 100.0]))
        expect[i] -= 10.0 * (dev / R) ** 2
        expect[i] -= 5.0 * (dev > R)
    np.testing.assert_allclose(r, expect, rtol=1e-12)


def test_clearance_term_against_hand_computation() -> None:
    w = RewardWeights()
    env = CorridorFieldsEnv("three_obstacles", comm=False, weights=w)
    env.reset(seed=0)
    ob = env.scenario.obstacles[0]
    centre = np.asarray(ob.position)
    q = np.array([centre + [-(ob.radius + 12.0), 0.0, 0.0], [0.0, -30.0, 100.0], [0.0, 30.0, 100.0]])
    v = np.zeros((3, 3))
    far = q.copy()
    far[0] = centre + [-(ob.radius + 300.0), 0.0, 0.0]
    q[1:] = far[1:] = [[-700.0, -30.0, 100.0], [-700.0, 30.0, 100.0]]
    r_near = env._rewards(q, q, v, np.zeros(3))
    r_far = env._rewards(far, far, v, np.zeros(3))
    # only eVTOL 0 moved; its clearance term is w (1 - 12/30)^2, the rest of its reward changes by the target and
    # deviation terms, which are zero for v = 0 and equal deviations (both on the centreline)
    np.testing.assert_allclose(r_far[0] - r_near[0], w.clearance * (1 - 12.0 / w.clearance_margin_m) ** 2,
                               rtol=1e-9)


def test_no_comm_variant_drops_the_rate_term() -> None:
    env = CorridorFieldsEnv("no_obstacles", comm=False)
    env.reset(seed=0)
    q, v = env.flight.positions, env.flight.velocities
    r0 = env._rewards(q, q, v, np.zeros(3))
    r1 = env._rewards(q, q, v, np.full(3, 5.0))
    np.testing.assert_array_equal(r0, r1)
    _, _, _, _, info = env.step(np.full(3, NO_CHANGE_ACTION))
    assert "sum_rate_bps_hz" not in info


def test_episode_ends_on_arrival_or_at_the_last_slot() -> None:
    env = CorridorFieldsEnv("no_obstacles", comm=False)
    env.reset(seed=1)
    steps, term, trunc = 0, False, False
    while not (term or trunc):
        _, _, term, trunc, info = env.step(np.full(3, NO_CHANGE_ACTION))
        steps += 1
    assert steps <= env.scenario.time.slots
    assert term or steps == env.scenario.time.slots


def test_rgb_array_render() -> None:
    env = CorridorFieldsEnv("no_obstacles", comm=False, render_mode="rgb_array", render_size=(160, 90))
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (90, 160, 3) and frame.dtype == np.uint8 and frame.std() > 1.0
    env.close()


# ------------------------------------------------------------------------------------------------ configuration
def test_make_configures_the_episode() -> None:
    """slots, count, disturbances and the SIM objective through gym.make; [sim] antennas follows count."""
    env = gym.make("aam_mujoco/CorridorFieldsNoComm-NoObstacles-v0", slots=3, count=2,
                   disturbances={"wind": (0.0, 4.0, 0.0)})
    base = env.unwrapped
    assert env.spec.max_episode_steps == 3 and base.slots == 3
    assert env.action_space == gym.spaces.MultiDiscrete([27, 27])
    assert env.observation_space.shape == (2, base.obs_dim) and base.obs_dim == CorridorFieldsEnv.layout_for(2)[
        "obs_dim"]
    env.reset(seed=0)
    assert base.flight.spec.wind == (0.0, 4.0, 0.0) and base.flight.count == 2
    steps, done = 0, False
    while not done:
        _, _, term, trunc, _ = env.step(np.full(2, NO_CHANGE_ACTION))
        steps, done = steps + 1, term or trunc
    assert steps == 3 and trunc and not term
    comm = gym.make("aam_mujoco/CorridorFields-v0", scenario="no_obstacles", count=4, objective="proportional_fair")
    sim = comm.unwrapped.scenario.sim
    assert sim.antennas == 4 and sim.objective == "proportional_fair"
    assert comm.spec.max_episode_steps == comm.unwrapped.scenario.time.slots
    calm = CorridorFieldsEnv("no_obstacles", comm=False, disturbances=False)
    calm.reset(seed=0)
    assert calm.flight.disturbances is False


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"slots": 0}, r"slots: must be an integer in 1\.\.10000"),
    ({"count": True}, r"count: must be an integer in 1\.\.1000"),
    ({"count": 2, "sim": {"antennas": 3}}, r"antennas"),
    ({"disturbances": "calm"}, r"disturbances: must be True, False or a mapping of wind"),
    ({"disturbances": {"gusts": 1.0}}, r"disturbances: unknown key\(s\) 'gusts'; allowed"),
    ({"disturbances": {"gust_std": -1.0}}, r"disturbances: .*gust_std"),
    ({"objective": "max_min"}, r"objective: must be one of 'sum_rate', 'proportional_fair'"),
    ({"sim": {"lenses": 2}}, r"sim: .*unknown key\(s\) 'lenses'; allowed"),
    ({"scenario": "nowhere"}, r"scenario: .*shipped: .*three_obstacles"),
    ({"comm": "yes"}, r"comm: must be True or False"),
    ({"video_speedup": 0}, r"video_speedup: must be a number in \(0, 1000\]"),
])
def test_bad_kwargs_name_the_kwarg_and_the_allowed_values(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        gym.make("aam_mujoco/CorridorFields-v0", **{"scenario": "no_obstacles", **kwargs})


def test_reward_terms_in_info_sum_to_the_reward() -> None:
    env = gym.make("aam_mujoco/CorridorFields-ThreeObstacles-v0", slots=3)
    _, info = env.reset(seed=2)
    assert all(info[f"reward_{t}"] == 0.0 for t in REWARD_TERMS)
    rng = np.random.default_rng(2)
    for _ in range(3):
        _, reward, term, trunc, info = env.step(rng.integers(0, 27, 3))
        total = sum(info[f"reward_{t}"] for t in REWARD_TERMS)
        np.testing.assert_allclose(total, reward, rtol=1e-12, atol=1e-12)
        per = sum(info["reward_terms"][t] for t in REWARD_TERMS)
        np.testing.assert_allclose(per, info["rewards"], rtol=1e-12, atol=1e-12)
        assert info["reward_target"] != 0.0 and info["reward_rate"] > 0.0   # the platoon moves; the SIM serves
        assert info["reward_rate"] == pytest.approx(3 * 0.1 * info["sum_rate_bps_hz"])
        assert all(info[f"reward_{t}"] <= 0.0 for t in ("deviation", "outside", "clearance", "collision"))


def test_record_video_runs_at_the_stated_speed_up(tmp_path) -> None:
    """gymnasium's RecordVideo writes one frame per step (slot): the file's frame rate is speed-up / slot_s, so each
    frame interval of the video is slot_s / speed-up seconds of flight."""
    pytest.importorskip("moviepy")
    import cv2
    from gymnasium.wrappers import RecordVideo

    speedup, slots = 4.0, 3
    env = gym.make("aam_mujoco/CorridorFieldsNoComm-NoObstacles-v0", render_mode="rgb_array", render_size=(64, 48),
                   slots=slots, video_speedup=speedup)
    slot_s = env.unwrapped.scenario.time.slot_s
    assert env.metadata["render_fps"] == speedup / slot_s
    env = RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda _: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(np.full(3, NO_CHANGE_ACTION))
        done = term or trunc
    env.close()
    (video,) = (tmp_path / "videos").glob("*.mp4")
    cap = cv2.VideoCapture(str(video))
    fps, frames = cap.get(cv2.CAP_PROP_FPS), int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    assert fps == pytest.approx(speedup / slot_s)
    assert frames == slots + 1                                     # the reset frame and one per slot
    assert (frames - 1) / fps * speedup == pytest.approx(slots * slot_s)   # video time x speed-up = flight time
