"""DQN learning core (Alg. 4): Q-network, replay buffer, agent, checkpoints, training loop.

Independent of the simulator: any gymnasium env with observation_space Box (M, obs_dim) and action_space
MultiDiscrete([27] * M) trains with `train`. See agent.py for the learning conventions, checkpoint.py for the file
format and train.py for the environment contract and the log columns.
"""

from .agent import DQNAgent, DQNConfig, epsilon_at
from .checkpoint import CheckpointError, LoadedCheckpoint, load_checkpoint, read_metadata, save_checkpoint
from .qnet import GAIN_STEP, N_ACTIONS, NO_CHANGE_ACTION, QNetwork, action_choices, decode_actions, encode_actions
from .replay import Batch, ReplayBuffer
from .train import GainPolicy, TrainSummary, env_layout, episode_seed, evaluate, plot_convergence, train

__all__ = [
    "GAIN_STEP",
    "N_ACTIONS",
    "NO_CHANGE_ACTION",
    "Batch",
    "CheckpointError",
    "DQNAgent",
    "DQNConfig",
    "GainPolicy",
    "LoadedCheckpoint",
    "QNetwork",
    "ReplayBuffer",
    "TrainSummary",
    "action_choices",
    "decode_actions",
    "encode_actions",
    "env_layout",
    "episode_seed",
    "epsilon_at",
    "evaluate",
    "load_checkpoint",
    "plot_convergence",
    "read_metadata",
    "save_checkpoint",
    "train",
]
