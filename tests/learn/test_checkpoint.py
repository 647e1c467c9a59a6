"""Checkpoints: exact round trip, layout refusal naming the field, weights-only loading, no unpickling."""

import ast
import json
import pathlib

import numpy as np
import pytest
import torch

import aam_mujoco.learn as learn
from aam_mujoco.flight.retune import N_ACTIONS
from aam_mujoco.learn import CheckpointError, DQNAgent, DQNConfig, load_checkpoint, save_checkpoint
from aam_mujoco.learn.checkpoint import FORMAT, FORMAT_VERSION

LAYOUT = {"name": "toy", "M": 3, "obs_dim": 6, "obs_fields": ["a", "b", "c", "d", "e", "f"], "n_actions": 27}


@pytest.fixture(autouse=True)
def _one_thread(one_torch_thread):
    """Every test here on one torch thread (conftest.one_torch_thread)."""


def _trained_agent(seed=0, steps=40):
    cfg = DQNConfig(batch_size=16, learning_starts=10, hidden_sizes=(32, 32), target_update_interval=7)
    agent = DQNAgent(6, N_ACTIONS, config=cfg, seed=seed)
    rng = np.random.default_rng(seed)
    obs = rng.standard_normal((3, 6)).astype(np.float32)
    for _ in range(steps):
        a = agent.act(obs)
        nxt = rng.standard_normal((3, 6)).astype(np.float32)
        agent.observe(obs, a, rng.standard_normal(3), nxt, bool(rng.random() < 0.1))
        agent.update()
        obs = nxt
    return agent


def _assert_same_tree(x, y, where="root"):
    if isinstance(x, torch.Tensor):
        assert isinstance(y, torch.Tensor) and x.dtype == y.dtype and torch.equal(x, y), where
    elif isinstance(x, dict):
        assert set(x) == set(y), where
        for k in x:
            _assert_same_tree(x[k], y[k], f"{where}.{k}")
    elif isinstance(x, (list, tuple)):
        assert len(x) == len(y), where
        for i, (a, b) in enumerate(zip(x, y, strict=True)):
            _assert_same_tree(a, b, f"{where}[{i}]")
    else:
        assert x == y, where


@pytest.mark.parametrize("include_replay", [False, True])
def test_round_trip_is_exact(tmp_path, include_replay):
    agent = _trained_agent()
    assert agent.updates > 0
    path = save_checkpoint(tmp_path / "ck.pt", agent, layout=LAYOUT, include_replay=include_replay, extra={"ep": 4})
    loaded = load_checkpoint(path, expected_layout=LAYOUT)
    back = loaded.agent
    assert back._optimizer is None                 # made on first use: an agent that only acts never needs one
    _assert_same_tree(agent.q_net.state_dict(), back.q_net.state_dict())
    _assert_same_tree(agent.target_net.state_dict(), back.target_net.state_dict())
    _assert_same_tree(agent.optimizer.state_dict(), back.optimizer.state_dict())
    assert (back.steps, back.updates, back.epsilon, back.config, back.seed) == (
        agent.steps,
        agent.updates,
        agent.epsilon,
        agent.config,
        agent.seed,
    )
    assert loaded.layout == LAYOUT and loaded.extra == {"ep": 4}
    assert loaded.metadata["versions"]["torch"] == torch.__version__
    assert len(back.replay) == (len(agent.replay) if include_replay else 0)
    # continuing both gives the same actions, and (with the buffer) the same updates
    obs = np.random.default_rng(9).standard_normal((3, 6)).astype(np.float32)
    np.testing.assert_array_equal(agent.act(obs), back.act(obs))
    if include_replay:
        losses = [(agent.update(), back.update()) for _ in range(5)]
        assert all(a == b for a, b in losses)
        _assert_same_tree(agent.q_net.state_dict(), back.q_net.state_dict())


def test_files_written_atomically_with_a_json_sidecar(tmp_path):
    agent = _trained_agent(steps=5)
    path = save_checkpoint(tmp_path / "ck.pt", agent, layout=LAYOUT)
    save_checkpoint(path, agent, layout=LAYOUT)  # overwrite in place
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck.pt", "ck.pt.json"]
    side = json.loads((tmp_path / "ck.pt.json").read_text())
    assert side["format"] == FORMAT and side["steps"] == 5 and side["layout"] == LAYOUT
    assert side["config"] == agent.config.to_dict()
    payload = torch.load(path, weights_only=True)
    assert payload["format_version"] == FORMAT_VERSION and json.loads(payload["meta_json"])["steps"] == 5


@pytest.mark.parametrize(
    "change, field",
    [
        ({"obs_dim": 7}, "obs_dim: checkpoint 6, environment 7"),
        ({"n_actions": 9}, "n_actions: checkpoint 27, environment 9"),
        ({"obs_fields": ["a", "b", "X", "d", "e", "f"]}, "obs_fields[2]: checkpoint 'c', environment 'X'"),
        ({"obs_fields": ["a", "b"]}, "obs_fields: checkpoint has 6 entries"),
        ({"M": 4, "extra_key": 1}, "extra_key: absent in the checkpoint"),
    ],
)
def test_another_layout_is_refused_naming_the_field(tmp_path, change, field):
    path = save_checkpoint(tmp_path / "ck.pt", _trained_agent(steps=3), layout=LAYOUT)
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(path, expected_layout={**LAYOUT, **change})
    assert field in str(err.value)
    if "M" in change:
        assert "M: checkpoint 3, environment 4" in str(err.value)
    missing = dict(LAYOUT)
    del missing["name"]
    with pytest.raises(CheckpointError, match="name: in the checkpoint"):
        load_checkpoint(path, expected_layout=missing)


def test_a_checkpoint_without_layout_is_refused_when_one_is_expected(tmp_path):
    path = save_checkpoint(tmp_path / "ck.pt", _trained_agent(steps=3))
    assert load_checkpoint(path).layout is None
    with pytest.raises(CheckpointError, match="stores no layout"):
        load_checkpoint(path, expected_layout=LAYOUT)


def test_only_weights_only_torch_load_in_the_package():
    pkg = pathlib.Path(learn.__file__).parent
    calls = 0
    for src in sorted(pkg.glob("*.py")):
        tree = ast.parse(src.read_text())
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] + [getattr(node, "module", None) or ""]
                assert not any(n.split(".")[0] in ("pickle", "dill", "cloudpickle") for n in names), src
            if isinstance(node, ast.Call) and ast.unparse(node.func).endswith(("torch.load", "serialization.load")):
                calls += 1
                kw = {k.arg: k.value for k in node.keywords}
                assert "weights_only" in kw and isinstance(kw["weights_only"], ast.Constant), f"{src}:{node.lineno}"
                assert kw["weights_only"].value is True, f"{src}:{node.lineno}"
    assert calls >= 1


class _Evil:
    marker = None

    def __reduce__(self):
        return (pathlib.Path.touch, (self.marker,))


def test_a_pickled_object_is_never_unpickled(tmp_path):
    marker = tmp_path / "pwned"
    evil = _Evil()
    evil.marker = marker
    path = tmp_path / "evil.pt"
    torch.save({"format": FORMAT, "format_version": FORMAT_VERSION, "meta_json": "{}", "x": evil}, path)
    with pytest.raises(CheckpointError, match="weights-only"):
        load_checkpoint(path)
    assert not marker.exists()


def test_garbage_and_foreign_files_are_refused(tmp_path):
    (tmp_path / "junk.pt").write_bytes(b"not a torch file at all")
    with pytest.raises(CheckpointError):
        load_checkpoint(tmp_path / "junk.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not an"):
        load_checkpoint(tmp_path / "other.pt")
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "missing.pt")
    with pytest.raises(ValueError, match="layout"):
        save_checkpoint(tmp_path / "x.pt", _trained_agent(steps=1), layout={"bad": object()})
