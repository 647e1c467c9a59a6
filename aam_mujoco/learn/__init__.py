"""DQN learning core (Alg. 4): Q-network, replay buffer, agent, checkpoints, training loop.

Independent of the simulator: any gymnasium env with observation_space Box (M, obs_dim) and action_space
MultiDiscrete([n_actions] * M) trains with `train` (the simulator's action code is `aam_mujoco.retune`'s). See
agent.py for the learning conventions, checkpoint.py for the file format and train.py for the environment contract
and the log columns.
"""

from .agent import DQNAgent, DQNConfig, epsilon_at
from .checkpoint import CheckpointError, LoadedCheckpoint, load_checkpoint, read_metadata, save_checkpoint
from .qnet import QNetwork
from .replay import Batch, ReplayBuffer
from .train import (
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
