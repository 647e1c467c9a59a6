"""DQN agent: loss step, the paper's terminal-state target, Double DQN, target updates, epsilon, seeding."""

import math

import numpy as np
import pytest
import torch

from aam_mujoco.flight.retune import N_ACTIONS
from aam_mujoco.learn import Batch, DQNAgent, DQNConfig, epsilon_at

OBS_DIM = 30


@pytest.fixture(autouse=True)
def _one_thread(one_torch_thread):
    """Every test here on one torch thread (conftest.one_torch_thread)."""


def _batch(n=64, seed=0, obs_dim=OBS_DIM, terminated=None):
    rng = np.random.default_rng(seed)
    term = rng.random(n) < 0.3 if terminated is None else np.asarray(terminated)
    return Batch(
        obs=rng.standard_normal((n, obs_dim)).astype(np.float32),
        actions=rng.integers(0, 27, n),
        rewards=rng.standard_normal(n).astype(np.float32),
        next_obs=rng.standard_normal((n, obs_dim)).astype(np.float32),
        terminated=term.astype(np.float32),
    )


@pytest.mark.parametrize(
    "cfg",
    [
        DQNConfig(),
        DQNConfig(loss="mse", grad_clip_norm=None),
        DQNConfig(dueling=True, double_dqn=True),
        DQNConfig(target_update="polyak", activation="tanh", hidden_sizes=(32,)),
    ],
)
def test_one_update_lowers_the_loss_on_the_same_batch(cfg):
    agent = DQNAgent(OBS_DIM, N_ACTIONS, config=cfg, seed=1)
    batch = _batch()
    before = agent.loss_on(batch)
    assert agent.train_on_batch(batch) == pytest.approx(before, rel=1e-6, abs=1e-7)
    assert agent.updates == 1
    after = agent.loss_on(batch)
    assert after < before


def test_loss_matches_an_independent_computation():
    agent = DQNAgent(OBS_DIM, N_ACTIONS, config=DQNConfig(loss="mse", gamma=0.9), seed=2)
    batch = _batch(n=16)
    with torch.no_grad():
        q = agent.q_net(torch.from_numpy(batch.obs)).numpy()[np.arange(16), batch.actions]
        qn = agent.target_net(torch.from_numpy(batch.next_obs)).numpy().max(axis=1)
    y = batch.rewards + 0.9 * (1 - batch.terminated) * qn
    assert agent.loss_on(batch) == pytest.approx(float(np.mean((y - q) ** 2)), rel=1e-5)
    huber = DQNAgent(OBS_DIM, N_ACTIONS, config=DQNConfig(loss="huber", huber_delta=0.5, gamma=0.9), seed=2)
    e = np.abs(y - q)
    expected = np.where(e <= 0.5, 0.5 * e**2, 0.5 * (e - 0.25)).mean()
    assert huber.loss_on(batch) == pytest.approx(float(expected), rel=1e-5)


@pytest.mark.parametrize("double", [False, True])
def test_target_uses_the_terminal_rule_exactly(double):
    cfg = DQNConfig(gamma=0.5, double_dqn=double, reward_scale=2.0)
    agent = DQNAgent(OBS_DIM, N_ACTIONS, config=cfg, seed=3)
    head = agent.target_net.output_layer
    with torch.no_grad():
        head.weight.zero_()
        head.bias.fill_(2.0)  # Q_target(s', a') = 2 for every s', a'
    batch = _batch(n=4, terminated=[1, 0, 1, 0])
    batch = Batch(
        batch.obs, batch.actions, np.array([1.25, -0.5, 3.0, 0.0], np.float32), batch.next_obs, batch.terminated
    )
    y = agent.td_targets(batch).numpy()
    # terminal: y = scale * r; otherwise y = scale * r + gamma * 2
    np.testing.assert_array_equal(y, np.array([2.5, -1.0 + 1.0, 6.0, 1.0], np.float32))


def test_double_dqn_values_the_online_argmax_with_the_target_net():
    bias = np.linspace(-1.0, 1.6, 27).astype(np.float32)[::-1].copy()  # target: a fixed vector per action
    batch = _batch(n=32, terminated=np.zeros(32))
    for double in (False, True):
        agent = DQNAgent(OBS_DIM, N_ACTIONS, config=DQNConfig(gamma=0.5, double_dqn=double), seed=4)
        with torch.no_grad():
            agent.target_net.output_layer.weight.zero_()
            agent.target_net.output_layer.bias.copy_(torch.from_numpy(bias))
            online_best = agent.q_net(torch.from_numpy(batch.next_obs)).argmax(dim=1).numpy()
        y = agent.td_targets(batch).numpy()
        v = bias[online_best] if double else np.full(32, bias.max())
        np.testing.assert_array_equal(y, batch.rewards + np.float32(0.5) * v)
        if double:
            assert np.any(bias[online_best] < bias.max())  # the two rules differ here


def test_truncation_is_stored_as_non_terminal():
    agent = DQNAgent(4, N_ACTIONS, config=DQNConfig(), seed=0)
    obs = np.zeros((3, 4), np.float32)
    a = np.array([0, 13, 26])
    agent.observe(obs, a, [1.0, 2.0, 3.0], obs, terminated=False, truncated=True)
    agent.observe(obs, a, [1.0, 2.0, 3.0], obs, terminated=True, truncated=False)
    agent.observe(obs, a, [1.0, 2.0, 3.0], obs, terminated=np.array([True, False, True]), truncated=False)
    np.testing.assert_array_equal(agent.replay.get(np.arange(9)).terminated, [0, 0, 0, 1, 1, 1, 1, 0, 1])
    assert agent.steps == 3


def test_observe_refuses_bad_input():
    agent = DQNAgent(4, N_ACTIONS, seed=0)
    obs = np.zeros((3, 4), np.float32)
    with pytest.raises(ValueError, match="rewards"):
        agent.observe(obs, np.array([0, 1, 2]), [1.0, math.nan, 0.0], obs, False)
    with pytest.raises(ValueError, match="rewards"):
        agent.observe(obs, np.array([0, 1, 2]), [1.0, 0.0], obs, False)
    with pytest.raises(ValueError, match="actions"):
        agent.observe(obs, np.array([0, 1, 27]), [0.0, 0.0, 0.0], obs, False)
    with pytest.raises(ValueError, match="obs"):
        agent.act(np.zeros((3, 5)))


def test_epsilon_schedules():
    lin = DQNConfig(eps_start=1.0, eps_end=0.1, eps_decay_steps=100, eps_schedule="linear")
    assert [epsilon_at(lin, t) for t in (0, 50, 100, 1000)] == pytest.approx([1.0, 0.55, 0.1, 0.1])
    exp = DQNConfig(eps_start=1.0, eps_end=0.1, eps_decay_steps=100, eps_schedule="exponential")
    assert epsilon_at(exp, 0) == pytest.approx(1.0)
    assert epsilon_at(exp, 100) == pytest.approx(0.1 + 0.9 / math.e)
    assert epsilon_at(exp, 250) == pytest.approx(0.1 + 0.9 * math.exp(-2.5))
    agent = DQNAgent(2, N_ACTIONS, config=lin, seed=0)
    for _ in range(50):
        agent.observe(np.zeros((1, 2)), np.array([0]), [0.0], np.zeros((1, 2)), False)
    assert agent.epsilon == pytest.approx(0.55)


def test_act_greedy_random_and_seeded():
    obs = np.random.default_rng(0).standard_normal((200, OBS_DIM)).astype(np.float32)
    agent = DQNAgent(OBS_DIM, N_ACTIONS, config=DQNConfig(eps_start=1.0, eps_end=1.0), seed=5)
    np.testing.assert_array_equal(agent.act(obs, greedy=True), agent.q_values(obs).argmax(axis=1))
    random_actions = np.concatenate([agent.act(obs) for _ in range(20)])
    assert random_actions.dtype == np.int64
    counts = np.bincount(random_actions, minlength=27)
    assert counts.min() > 80 and counts.max() < 220  # uniform: 4000 / 27 = 148 each
    twin = DQNAgent(OBS_DIM, N_ACTIONS, config=DQNConfig(eps_start=1.0, eps_end=1.0), seed=5)
    np.testing.assert_array_equal(np.concatenate([twin.act(obs) for _ in range(20)]), random_actions)
    greedy_only = DQNAgent(OBS_DIM, N_ACTIONS, config=DQNConfig(eps_start=0.0, eps_end=0.0), seed=5)
    np.testing.assert_array_equal(greedy_only.act(obs), greedy_only.act(obs, greedy=True))
    other = DQNAgent(OBS_DIM, N_ACTIONS, seed=6)
    assert not torch.equal(other.q_net.head.weight, agent.q_net.head.weight)


def test_hard_target_sync_every_c_updates():
    agent = DQNAgent(OBS_DIM, N_ACTIONS, config=DQNConfig(target_update_interval=3), seed=0)
    batch = _batch()

    def same():
        return all(
            torch.equal(a, b) for a, b in zip(agent.q_net.parameters(), agent.target_net.parameters(), strict=True)
        )

    assert same()
    agent.train_on_batch(batch)
    agent.train_on_batch(batch)
    assert not same()
    agent.train_on_batch(batch)
    assert same()


def test_polyak_target_update():
    agent = DQNAgent(OBS_DIM, N_ACTIONS, config=DQNConfig(target_update="polyak", tau=0.25), seed=0)
    old_target = [p.detach().clone() for p in agent.target_net.parameters()]
    agent.train_on_batch(_batch())
    for t, o, p in zip(agent.target_net.parameters(), old_target, agent.q_net.parameters(), strict=True):
        torch.testing.assert_close(t, 0.75 * o + 0.25 * p, rtol=1e-6, atol=1e-7)


def test_gradient_clipping_bounds_the_gradient_norm():
    agent = DQNAgent(OBS_DIM, N_ACTIONS, config=DQNConfig(grad_clip_norm=1e-3, loss="mse"), seed=0)
    agent.train_on_batch(_batch())
    norm = torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in agent.q_net.parameters()]))
    assert float(norm) <= 1e-3 * (1 + 1e-4)


def test_update_waits_for_learning_starts_and_a_batch():
    agent = DQNAgent(2, N_ACTIONS, config=DQNConfig(learning_starts=5, batch_size=8), seed=0)
    obs = np.zeros((2, 2), np.float32)
    results = []
    for _ in range(6):
        agent.observe(obs, np.array([1, 2]), [0.0, 1.0], obs, False)
        results.append(agent.update())
    assert results[:4] == [None] * 4 and all(isinstance(r, float) for r in results[4:])
    assert agent.updates == 2


def test_no_global_random_state_is_touched():
    torch_state, np_state = torch.get_rng_state(), np.random.get_state()  # noqa: NPY002 (legacy global state)
    agent = DQNAgent(OBS_DIM, N_ACTIONS, seed=0)
    agent.act(np.zeros((3, OBS_DIM)))
    agent.train_on_batch(_batch())
    assert torch.equal(torch.get_rng_state(), torch_state)
    assert np.array_equal(np.random.get_state()[1], np_state[1])  # noqa: NPY002
    torch.manual_seed(123)  # changing the global seed changes nothing in the agent
    again = DQNAgent(OBS_DIM, N_ACTIONS, seed=0)
    assert torch.equal(again.q_net.head.bias, DQNAgent(OBS_DIM, N_ACTIONS, seed=0).q_net.head.bias)


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="gamma"):
        DQNConfig(gamma=1.5)
    with pytest.raises(ValueError, match="eps_schedule"):
        DQNConfig(eps_schedule="cosine")
    with pytest.raises(ValueError, match="bogus"):
        DQNConfig.from_dict({"bogus": 1})
    cfg = DQNConfig(hidden_sizes=[16, 8], double_dqn=True)
    assert cfg.hidden_sizes == (16, 8)
    assert DQNConfig.from_dict(cfg.to_dict()) == cfg
