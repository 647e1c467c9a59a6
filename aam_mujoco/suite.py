"""dm_control task suite of aam_mujoco (re-exported from `aam_mujoco.envs.suite`): ``suite.load(domain, task)``."""

from aam_mujoco.envs.suite import (
    ALL_TASKS,
    BENCHMARKING,
    DOMAINS,
    EASY,
    EXTRA,
    FIELDS,
    HARD,
    NO_REWARD_VIZ,
    REWARD_VIZ,
    TASKS_BY_DOMAIN,
    build_environment,
    load,
)

__all__ = ["load", "build_environment", "ALL_TASKS", "BENCHMARKING", "EASY", "HARD", "EXTRA", "FIELDS",
           "NO_REWARD_VIZ", "REWARD_VIZ", "TASKS_BY_DOMAIN", "DOMAINS"]
