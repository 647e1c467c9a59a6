"""DQN learning core (Alg. 4): Q-network, replay buffer, agent, checkpoints, training loop.

Independent of the simulator: any gymnasium env with observation_space Box (M, obs_dim) and action_space
MultiDiscrete([n_actions] * M) trains with `train` (the simulator's action code is `aam_mujoco.flight.retune`'s). See
agent.py for the learning conventions, checkpoint.py for the file format and train.py for the environment contract
and the log columns.
"""

from aam_mujoco.learn.agent import DQNAgent, DQNConfig, epsilon_at
from aam_mujoco.learn.buffer import Batch, ReplayBuffer
from aam_mujoco.learn.checkpoint import (
    CheckpointError,
    LoadedCheckpoint,
    load_checkpoint,
    read_metadata,
    save_checkpoint,
)
from aam_mujoco.learn.qnet import QNetwork
from aam_mujoco.learn.train import (
    GainPolicy,
    TrainingInterrupted,
    TrainSummary,
    env_layout,
    episode_seed,
    evaluate,
    plot_convergence,
    train,
    trained_run,
)

__all__ = [
    "Batch",
    "CheckpointError",
    "DQNAgent",
    "DQNConfig",
    "GainPolicy",
    "LoadedCheckpoint",
    "QNetwork",
    "ReplayBuffer",
    "TrainSummary",
    "TrainingInterrupted",
    "env_layout",
    "episode_seed",
    "epsilon_at",
    "evaluate",
    "load_checkpoint",
    "plot_convergence",
    "read_metadata",
    "save_checkpoint",
    "train",
    "trained_run",
]
