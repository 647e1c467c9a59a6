"""The dm_control task suite (aam_mujoco.envs.suite), in the manner of dm_control/suite/suite_test.py: specs against the
observations and rewards returned, seeded determinism, random episodes to their end, cameras that render,
dm_env's EnvironmentTestMixin, bad input; plus behaviour against independent truth (the thrust mapping, a PD
policy that must hover, a commanded acceleration that must be flown, a free fall's closed-form duration, the
fields tasks against aam_mujoco.flight.step.Flight, reward colours by dm_control's rule) and the example script."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
from absl.testing import absltest
from dm_env import test_utils

from aam_mujoco.envs import suite
from aam_mujoco.envs.suite import corridor as corridor_domain
from aam_mujoco.envs.suite import evtol as evtol_domain
from aam_mujoco.envs.suite.common import REWARD_HIGHLIGHT
from aam_mujoco.physics.control import position_hold_acceleration

ROOT = Path(__file__).resolve().parents[2]
# short episodes for the parametrised checks: a few control steps of each kind of task
SHORT = {"evtol": 0.4, "corridor": 0.5}
SHORT_FIELDS = 4.0          # two slots of 2 s


def _short(domain: str, task: str) -> float:
    return SHORT_FIELDS if task.endswith("_fields") else SHORT[domain]


def _load(domain: str, task: str, seed: int = 0, time_limit: float | None = None, **kwargs):
    limit = _short(domain, task) if time_limit is None else time_limit
    return suite.load(domain, task, task_kwargs={"random": seed}, environment_kwargs={"time_limit": limit}, **kwargs)


def _random_policy(spec, seed: int):
    rng = np.random.RandomState(seed)
    return lambda: rng.uniform(spec.minimum, spec.maximum, spec.shape)


def _expected_shapes(domain: str, task: str) -> dict[str, tuple[int, ...]]:
    if domain == "evtol":
        return {"target_offset": (3,), "velocity": (3,), "orientation": (9,), "angular_velocity": (3,),
                "rotor_thrusts": (16,)}
    shapes = {"corridor_position": (3, 3), "centreline_offset": (3, 3), "velocity": (3, 3), "attitude": (3, 3),
              "angular_velocity": (3, 3), "target_offset": (3, 3), "neighbours": (3, 6), "obstacles": (3, 8)}
    if task.endswith("_fields"):
        shapes.update(sim_rate=(3,), gains=(3, 3))
    return shapes


def _check_step(env, ts) -> None:
    spec = env.observation_spec()
    assert list(ts.observation) == list(spec), "observation keys differ from the spec (or their order)"
    for name, s in spec.items():
        s.validate(ts.observation[name])
        assert np.all(np.isfinite(ts.observation[name])), name
    if ts.first():
        assert ts.reward is None and ts.discount is None
    else:
        assert isinstance(ts.reward, float) and 0.0 <= ts.reward <= 1.0
        env.reward_spec().validate(np.asarray(ts.reward))
        assert isinstance(ts.discount, float) and 0.0 <= ts.discount <= 1.0
        env.discount_spec().validate(np.asarray(ts.discount))


# ------------------------------------------------------------------------------------------------ registry
def test_constants() -> None:
    assert len(suite.ALL_TASKS) == sum(len(t) for t in suite.TASKS_BY_DOMAIN.values())
    assert suite.TASKS_BY_DOMAIN["evtol"] == ("hover", "waypoint", "hover_accel", "waypoint_accel")
    assert set(suite.TASKS_BY_DOMAIN["corridor"]) == {
        f"{s}{v}" for s in ("no_obstacles", "three_obstacles", "five_obstacles", "curved") for v in ("", "_fields")}
    assert set(suite.BENCHMARKING) <= set(suite.ALL_TASKS)
    assert set(suite.BENCHMARKING) | set(suite.EXTRA) == set(suite.ALL_TASKS)
    assert ("corridor", "three_obstacles_fields") in suite.FIELDS
    assert suite.DOMAINS == ("corridor", "evtol")


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="valid domains: corridor, evtol"):
        suite.load("cartpole", "balance")
    with pytest.raises(ValueError, match="valid tasks: hover, waypoint, hover_accel, waypoint_accel"):
        suite.load("evtol", "balance")
    with pytest.raises(ValueError, match="valid tasks: no_obstacles, three_obstacles"):
        suite.load("corridor", "hover")
    with pytest.raises(ValueError, match="unknown key.*'speed'.*allowed: time_limit, random"):
        suite.load("evtol", "hover", task_kwargs={"speed": 3})
    with pytest.raises(ValueError, match="entry_jitter_m"):
        suite.load("corridor", "no_obstacles", task_kwargs={"entry_jitter_m": 1000.0})
    with pytest.raises(ValueError, match="action"):
        evtol_domain.Hover("torque")
    with pytest.raises(ValueError, match="control"):
        corridor_domain.CorridorFlight(_load("corridor", "no_obstacles").task.scenario, control="gains")
    env = _load("evtol", "hover")
    env.reset()
    with pytest.raises(ValueError, match="16 values"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="keyframe_id"):
        env.physics.reset(keyframe_id=0)


# ------------------------------------------------------------------------------------------------ every task
@pytest.mark.parametrize("domain,task", suite.ALL_TASKS)
def test_task_conforms_to_spec(domain: str, task: str) -> None:
    env = _load(domain, task)
    shapes = {k: v.shape for k, v in env.observation_spec().items()}
    assert shapes == _expected_shapes(domain, task) and list(shapes) == list(_expected_shapes(domain, task))
    action_spec = env.action_spec()
    assert action_spec.shape == ((16,) if task in ("hover", "waypoint") else (3,) if domain == "evtol" else (9,))
    assert np.all(action_spec.minimum == -1.0) and np.all(action_spec.maximum == 1.0)
    policy = _random_policy(action_spec, 0)
    ts = env.reset()
    _check_step(env, ts)
    steps = 0
    while not ts.last():
        ts = env.step(policy())
        _check_step(env, ts)
        steps += 1
    limit_steps = round(_short(domain, task) / env.control_timestep())
    assert steps == max(1, limit_steps) or ts.discount == 0.0      # ran to the time limit, or terminated
    flat = suite.load(domain, task, environment_kwargs={"flat_observation": True, "time_limit": 0.1})
    size = sum(int(np.prod(v)) for v in shapes.values())
    assert flat.observation_spec()["observations"].shape == (size,)
    assert flat.reset().observation["observations"].shape == (size,)


@pytest.mark.parametrize("domain,task", suite.ALL_TASKS)
def test_environment_is_deterministic(domain: str, task: str) -> None:
    runs = []
    for _ in range(2):
        env = _load(domain, task, seed=7)
        policy = _random_policy(env.action_spec(), 7)
        ts = env.reset()
        trace = [ts]
        while not ts.last():
            ts = env.step(policy())
            trace.append(ts)
        runs.append(trace)
    assert len(runs[0]) == len(runs[1]) >= 2
    for a, b in zip(*runs, strict=True):
        assert a.step_type == b.step_type and a.reward == b.reward and a.discount == b.discount
        for key in a.observation:
            np.testing.assert_array_equal(a.observation[key], b.observation[key], err_msg=key)
    # a new seed gives a new initial state
    other = _load(domain, task, seed=8).reset().observation
    assert any(not np.array_equal(other[k], runs[0][0].observation[k]) for k in other)


@pytest.mark.parametrize("domain,task", suite.ALL_TASKS)
def test_cameras_render(domain: str, task: str) -> None:
    env = _load(domain, task)
    env.reset()
    model = env.physics.model
    assert model.ncam >= 2
    names = [model.id2name(i, "camera") for i in range(model.ncam)]
    assert {"side", "top", "evtol0/chase"} <= set(names)
    for cam in ("side", "top", "evtol0/chase"):
        frame = env.physics.render(48, 64, camera_id=cam)
        assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
        assert frame.std() > 0.0, cam


# ------------------------------------------------------------------------------------------------ full episodes
def test_full_episode_evtol() -> None:
    """hover_accel at its default 20 s time limit with a random policy: runs to the end, rewards in [0, 1]."""
    env = suite.load("evtol", "hover_accel", task_kwargs={"random": 3})
    policy = _random_policy(env.action_spec(), 3)
    ts = env.reset()
    rewards = []
    while not ts.last():
        ts = env.step(policy())
        rewards.append(ts.reward)
    assert ts.discount == 1.0 and len(rewards) == round(20.0 / 0.02)
    assert 0.0 <= min(rewards) and max(rewards) <= 1.0


def test_full_episode_corridor_fields() -> None:
    """no_obstacles_fields at its default time limit, SIM on: the field flies the platoon to the exit (discount 0:
    arrival is terminal, before the time limit), each step is one slot, the rates are positive."""
    env = suite.load("corridor", "no_obstacles_fields", task_kwargs={"random": 1})
    sc = env.task.scenario
    assert env.control_timestep() == pytest.approx(sc.time.slot_s)
    policy = _random_policy(env.action_spec(), 1)
    ts = env.reset()
    rewards = []
    while not ts.last():
        ts = env.step(policy())
        rewards.append(ts.reward)
        assert np.all(ts.observation["sim_rate"] >= 0.0) and ts.observation["sim_rate"].sum() > 0.0
    assert ts.discount == 0.0 and env.physics.all_arrived()
    assert len(rewards) < sc.time.slots and 0.0 <= min(rewards) and max(rewards) <= 1.0
    gains = env.task.gains
    assert np.all((gains >= 0.1) & (gains <= 3.0))


# ------------------------------------------------------------------------------------------------ behaviour
def test_thrust_action_mapping() -> None:
    """Rotor commands map linearly onto [thrust_min, thrust_max]; after 1 s (12 motor time constants) the motors
    deliver the commanded thrust, which the rotor_thrusts observation reads back."""
    env = _load("evtol", "hover", time_limit=2.0)
    physics = env.physics
    v = physics.world.vehicle
    np.testing.assert_allclose(physics.thrusts_from_action(-np.ones(16)), v.thrust_min)
    np.testing.assert_allclose(physics.thrusts_from_action(np.ones(16)), v.thrust_max)
    np.testing.assert_allclose(physics.thrusts_from_action(np.zeros(16)), 0.5 * (v.thrust_min + v.thrust_max))
    env.reset()
    action = np.linspace(-0.3, 0.3, 16)
    for _ in range(50):
        ts = env.step(action)
    np.testing.assert_allclose(ts.observation["rotor_thrusts"], action, atol=1e-4)


def test_pd_policy_hovers() -> None:
    """A PD position-hold law through the accel action brings the eVTOL to the target: reward near 1."""
    env = suite.load("evtol", "hover_accel", task_kwargs={"random": 5}, environment_kwargs={"time_limit": 15.0})
    physics = env.physics
    ts = env.reset()
    start = physics.distance_to_target()
    while not ts.last():
        a = position_hold_acceleration(physics.positions(), physics.velocities(), physics.target_position()[None],
                                       kp=0.6, kd=1.6, a_max=evtol_domain.A_MAX)
        ts = env.step(a[0] / evtol_domain.A_MAX)
    assert start > 2.0 and physics.distance_to_target() < 0.3
    assert ts.reward > 0.9 and ts.discount == 1.0


def test_accel_action_is_flown() -> None:
    """A constant action (0.25, 0, 0.1) must be flown as (1.0, 0, 0.4) m/s^2 (A_MAX = 4), drag fed forward."""
    env = suite.load("evtol", "waypoint_accel", task_kwargs={"random": 2}, environment_kwargs={"time_limit": 6.0})
    physics = env.physics
    env.reset()
    action = np.array([0.25, 0.0, 0.1])
    for _ in range(100):                      # 2 s for the attitude loop and the motors to settle
        env.step(action)
    t0, v0 = physics.time(), physics.velocities()[0]
    for _ in range(100):
        env.step(action)
    accel = (physics.velocities()[0] - v0) / (physics.time() - t0)
    np.testing.assert_allclose(accel, action * evtol_domain.A_MAX, atol=0.05)


def test_free_fall_terminates_on_ground_contact() -> None:
    """All rotors at thrust_min: the eVTOL falls; the episode ends with discount 0 on the ground contact, at the
    closed-form fall time (with the motors' 0.08 s lag and the drag as tolerance)."""
    env = suite.load("evtol", "hover", task_kwargs={"random": 4})
    physics = env.physics
    env.reset()
    z0, vz0 = physics.positions()[0, 2], physics.velocities()[0, 2]
    h = z0 - 1.5                               # the skids are 1.5 m below the CoM
    g = 9.81
    t_fall = (vz0 + math.sqrt(vz0 ** 2 + 2.0 * g * h)) / g
    ts = env.step(-np.ones(16))
    while not ts.last():
        ts = env.step(-np.ones(16))
    assert ts.discount == 0.0
    assert [e.other for e in physics.contact_events()][:1] == ["ground"]
    assert physics.time() == pytest.approx(t_fall + 0.08, abs=0.3)


def test_accel_task_with_comm_serves_once_per_slot() -> None:
    """comm=True on an acceleration task: the SIM rates are recomputed when a slot (2 s = 40 steps) ends only."""
    env = suite.load("corridor", "no_obstacles", task_kwargs={"random": 0, "comm": True},
                     environment_kwargs={"time_limit": 4.5})
    ts = env.reset()
    rates = [ts.observation["sim_rate"]]
    while not ts.last():
        ts = env.step(np.zeros(9))
        rates.append(ts.observation["sim_rate"])
    rates = np.array(rates)
    changed = np.flatnonzero(np.any(np.diff(rates, axis=0) != 0.0, axis=1)) + 1
    np.testing.assert_array_equal(changed, [40, 80])
    assert rates.sum(axis=1).min() > 0.0


def test_gain_adjustment_and_corridor_observations() -> None:
    """+1 raises every gain by GAIN_STEP per step; corridor coordinates agree with the Corridor's own queries."""
    env = _load("corridor", "curved_fields", seed=3)
    ts = env.reset()
    g0 = env.task.gains
    np.testing.assert_allclose(ts.observation["gains"], g0 - 1.0)
    ts = env.step(np.ones(9))
    np.testing.assert_allclose(env.task.gains, np.clip(g0 + 0.06, 0.1, 3.0))
    physics = env.physics
    cor = physics.corridor
    cp = cor.closest(physics.positions())
    obs = ts.observation
    np.testing.assert_allclose(obs["corridor_position"][:, 0], cp.s / cor.length)
    _, h, w = cor.frame_at(cp.s)
    recon = cp.point + (obs["corridor_position"][:, 1:2] * h + obs["corridor_position"][:, 2:3] * w) * cor.radius
    np.testing.assert_allclose(recon, physics.positions(), atol=1e-6)
    np.testing.assert_allclose(obs["velocity"] * env.task.scenario.fields.v_max, physics.velocities())


def test_reward_terms_in_unit_interval_and_colours() -> None:
    env = _load("corridor", "five_obstacles", visualize_reward=True)
    env.reset()
    physics = env.physics
    ts = env.step(np.zeros(9))
    terms = env.task.reward_terms(physics)
    for name, value in terms.items():
        assert np.all((np.asarray(value) >= 0.0) & (np.asarray(value) <= 1.0)), name
    expected = np.mean(terms["keep"] * terms["spacing"] * terms["clearance"] * terms["progress"])
    assert ts.reward == pytest.approx(expected)
    blend = ts.reward ** 4
    accent = physics.model.mat_rgba[physics._accent_ids]
    np.testing.assert_allclose(accent, blend * REWARD_HIGHLIGHT + (1 - blend) * physics._accent_default)
    assert physics._accent_ids.size == 3


def test_physics_copy_is_independent_and_identical() -> None:
    env = _load("evtol", "waypoint")
    env.reset()
    physics = env.physics
    for _ in range(5):
        env.step(np.full(16, 0.1))
    twin = physics.copy()
    np.testing.assert_array_equal(twin.get_state(), physics.get_state())
    np.testing.assert_array_equal(twin.target_position(), physics.target_position())
    thrusts = physics.thrusts_from_action(np.linspace(-0.2, 0.2, 16))[None]
    for p in (physics, twin):
        p.world.set_rotor_thrusts(thrusts)
        p.step(20)
    np.testing.assert_array_equal(twin.positions(), physics.positions())
    twin.step(1)
    assert twin.time() > physics.time()


# ------------------------------------------------------------------------------------------------ dm_env mixin
class EvtolEnvironmentTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    def make_object_under_test(self):
        return suite.load("evtol", "hover", task_kwargs={"random": 0}, environment_kwargs={"time_limit": 0.2})


class CorridorEnvironmentTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    def make_object_under_test(self):
        return suite.load("corridor", "no_obstacles_fields", task_kwargs={"random": 0},
                          environment_kwargs={"time_limit": 6.0})


# ------------------------------------------------------------------------------------------------ example
def test_example_suite_random_writes_mp4(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("suite_random", ROOT / "examples" / "suite_random.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path / "hover.mp4"
    summary = module.main(["--domain", "evtol", "--task", "hover_accel", "--seconds", "0.5", "--out", str(out),
                           "--width", "64", "--height", "48", "--camera", "evtol0/chase"])
    assert out.is_file() and out.stat().st_size > 0
    assert summary["steps"] == 25 and summary["frames"] >= 2 and summary["final_discount"] == 1.0
    import cv2

    cap = cv2.VideoCapture(str(out))
    ok, frame = cap.read()
    cap.release()
    assert ok and frame.shape == (48, 64, 3)
    with pytest.raises(ValueError, match="camera"):
        module.main(["--domain", "evtol", "--task", "hover", "--seconds", "0.1", "--out", str(out),
                     "--camera", "nope"])


# ------------------------------------------------------------------------------------------------ shimmy
def _near_the_exit(scenario, metres: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Positions on the lanes `metres` before the exit plane, at the entry speed along the corridor."""
    corridor = scenario.build_corridor()
    s = corridor.length - metres
    q = scenario.lane_positions(np.array([s]))[0]
    v = np.tile(corridor.tangent_at(np.array([s]))[0] * scenario.platoon.entry_speed, (q.shape[0], 1))
    return q, v


def test_arrival_is_terminal_in_the_suite_and_the_gym_env_alike() -> None:
    """Arrival: discount 0 in the ``_fields`` task, hence terminated (not truncated) through shimmy, as in the gym
    env; the time limit: discount 1, hence truncated."""
    shimmy = pytest.importorskip("shimmy")
    from aam_mujoco.envs.corridor_env import CorridorFieldsEnv

    dm_env = suite.load("corridor", "no_obstacles_fields", task_kwargs={"random": 0, "comm": False})
    genv = shimmy.DmControlCompatibilityV0(dm_env)
    genv.reset(seed=0)
    q, v = _near_the_exit(dm_env.task.scenario)
    dm_env.physics.flight.sync_to(q, v)
    _, _, terminated, truncated, _ = genv.step(np.zeros(9, dtype=np.float32))
    assert dm_env.physics.all_arrived() and terminated and not truncated

    env = CorridorFieldsEnv("no_obstacles", comm=False)
    env.reset(seed=0)
    env.flight.sync_to(q, v)
    _, _, terminated, truncated, info = env.step(np.full(3, 13))
    assert info["arrived"].all() and terminated and not truncated

    slot = dm_env.task.scenario.time.slot_s
    limited = suite.load("corridor", "no_obstacles_fields", task_kwargs={"random": 0, "comm": False},
                         environment_kwargs={"time_limit": slot})
    genv = shimmy.DmControlCompatibilityV0(limited)
    genv.reset(seed=0)
    _, _, terminated, truncated, _ = genv.step(np.zeros(9, dtype=np.float32))
    assert truncated and not terminated
