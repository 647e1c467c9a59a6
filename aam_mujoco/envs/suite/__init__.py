"""The aam_mujoco task suite for dm_control: ``load(domain_name, task_name)`` as in ``dm_control.suite``.

```python
from aam_mujoco import suite

env = suite.load("corridor", "three_obstacles", task_kwargs={"random": 0})
time_step = env.reset()
```

Domains: ``evtol`` (one vehicle: hover / waypoint, from rotor thrusts or through the thrust controller) and
``corridor`` (a shipped scenario's platoon: per-eVTOL accelerations, or field-gain adjustments in the ``_fields``
tasks with SIM rates from the ATCo station). docs/rl.md documents their observations, actions, rewards and
terminations. Tags: ``benchmarking`` (actions in [-1, 1], rewards in [0, 1], cheap), ``easy``, ``hard``,
``fields`` and ``comm`` (the SIM is optimised every slot).
"""

from __future__ import annotations

import collections
import inspect
from collections.abc import Mapping
from typing import Any

from dm_control.rl import control

from aam_mujoco.envs.suite import corridor, evtol

__all__ = ["load", "build_environment", "ALL_TASKS", "BENCHMARKING", "EASY", "HARD", "EXTRA", "FIELDS",
           "NO_REWARD_VIZ", "REWARD_VIZ", "TASKS_BY_DOMAIN", "DOMAINS"]

_DOMAINS = {"corridor": corridor, "evtol": evtol}
DOMAINS = tuple(sorted(_DOMAINS))
"""Names of the domains."""


def _get_tasks(tag: str | None) -> tuple[tuple[str, str], ...]:
    """(domain, task) pairs, all of them or those with ``tag``, domains sorted, tasks in definition order."""
    result = []
    for domain_name in DOMAINS:
        suite = _DOMAINS[domain_name].SUITE
        names = suite.keys() if tag is None else suite.tagged(tag).keys()
        result.extend((domain_name, task) for task in suite if task in names)
    return tuple(result)


def _get_tasks_by_domain(tasks: tuple[tuple[str, str], ...]) -> dict[str, tuple[str, ...]]:
    result: dict[str, list[str]] = collections.defaultdict(list)
    for domain_name, task_name in tasks:
        result[domain_name].append(task_name)
    return {k: tuple(v) for k, v in result.items()}


ALL_TASKS = _get_tasks(None)
"""Every (domain name, task name) pair."""
BENCHMARKING = _get_tasks("benchmarking")
EASY = _get_tasks("easy")
HARD = _get_tasks("hard")
FIELDS = _get_tasks("fields")
EXTRA = tuple(sorted(set(ALL_TASKS) - set(BENCHMARKING)))
NO_REWARD_VIZ = _get_tasks("no_reward_visualization")
REWARD_VIZ = tuple(sorted(set(ALL_TASKS) - set(NO_REWARD_VIZ)))
TASKS_BY_DOMAIN = _get_tasks_by_domain(ALL_TASKS)
"""Domain name -> its task names."""


def load(domain_name: str, task_name: str, task_kwargs: Mapping[str, Any] | None = None,
         environment_kwargs: Mapping[str, Any] | None = None, visualize_reward: bool = False
         ) -> control.Environment:
    """The environment of ``task_name`` in ``domain_name``.

    ``task_kwargs`` go to the task factory (``random``: a seed or a RandomState, ``time_limit``, ``comm``, ...);
    ``environment_kwargs`` to ``control.Environment`` (``time_limit``, ``control_timestep``,
    ``flat_observation``, ...); ``visualize_reward`` colours the eVTOLs by the reward in rendered frames.
    """
    return build_environment(domain_name, task_name, task_kwargs, environment_kwargs, visualize_reward)


def build_environment(domain_name: str, task_name: str, task_kwargs: Mapping[str, Any] | None = None,
                      environment_kwargs: Mapping[str, Any] | None = None, visualize_reward: bool = False
                      ) -> control.Environment:
    """As `load`; raises ValueError naming the valid domains or tasks for an unknown one."""
    if domain_name not in _DOMAINS:
        raise ValueError(f"domain_name: domain {domain_name!r} does not exist; valid domains: {', '.join(DOMAINS)}")
    domain = _DOMAINS[domain_name]
    if task_name not in domain.SUITE:
        raise ValueError(f"task_name: task {task_name!r} does not exist in domain {domain_name!r}; valid tasks: "
                         f"{', '.join(TASKS_BY_DOMAIN[domain_name])}")
    if task_kwargs is not None and not isinstance(task_kwargs, Mapping):
        raise ValueError(f"task_kwargs must be a mapping or None, got {type(task_kwargs).__name__}")
    if environment_kwargs is not None and not isinstance(environment_kwargs, Mapping):
        raise ValueError(f"environment_kwargs must be a mapping or None, got {type(environment_kwargs).__name__}")
    kwargs = dict(task_kwargs or {})
    factory = domain.SUITE[task_name]
    allowed = [p for p in inspect.signature(factory).parameters if p != "environment_kwargs"]
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise ValueError(f"task_kwargs: unknown key(s) {', '.join(map(repr, unknown))} for {domain_name}/{task_name}; "
                         f"allowed: {', '.join(allowed)}")
    if environment_kwargs is not None:
        kwargs["environment_kwargs"] = dict(environment_kwargs)
    env = factory(**kwargs)
    env.task.visualize_reward = bool(visualize_reward)
    return env
