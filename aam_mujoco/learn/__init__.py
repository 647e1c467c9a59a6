"""DQN learning core (Alg. 4): Q-network, replay buffer, agent, checkpoints, training loop, logs, run folder.

Independent of the simulator: any gymnasium env with observation_space Box (M, obs_dim) and action_space
MultiDiscrete([n_actions] * M) trains with `train` (the simulator's action code, and `GainPolicy`, the greedy policy
of a checkpoint, are `aam_mujoco.flight.retune`'s; the convergence plot is `aam_mujoco.figures.dqn`'s). See
agent.py for the learning conventions, checkpoint.py for the file format, train.py for the environment contract,
logs.py for the log columns and resume.py for the run folder.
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
from aam_mujoco.learn.resume import trained_run
from aam_mujoco.learn.train import TrainingInterrupted, TrainSummary, env_layout, episode_seed, evaluate, train

__all__ = [
    "Batch",
    "CheckpointError",
    "DQNAgent",
    "DQNConfig",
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
    "read_metadata",
    "save_checkpoint",
    "train",
    "trained_run",
]
