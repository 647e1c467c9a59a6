"""Train one shared-parameter DQN for every eVTOL of the PettingZoo parallel env (a short run by default).

    PYTHONPATH=. .venv/bin/python examples/marl_shared_dqn.py --scenario no_obstacles --episodes 3 --slots 10

Each eVTOL is an agent of ``aam_mujoco.envs.parallel_env`` (its observation row, a Discrete(27) gain adjustment, its
own reward); the agents share the project's `aam_mujoco.learn.DQNAgent` (one Q-network): every step stores one
transition per agent that was live in it, its termination (arrival, contact) stopping the bootstrap and its
truncation (the slot limit) not. Agents that arrive leave the episode; their eVTOLs fly on. For the paper's full
training on the gym env (checkpoints, logs, resume), use ``aam train``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

from aam_mujoco.envs import parallel_env
from aam_mujoco.learn import DQNAgent, DQNConfig


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="no_obstacles", help="shipped scenario name or scenario file")
    p.add_argument("--episodes", type=int, default=3, help="episodes to train (>= 1)")
    p.add_argument("--slots", type=int, default=10, help="slots per episode (>= 1)")
    p.add_argument("--count", type=int, default=None, help="platoon size M (default: the scenario's)")
    p.add_argument("--comm", action="store_true", help="serve the SIM every slot (slower; adds the rate term)")
    p.add_argument("--seed", type=int, default=0, help="seed of the episodes and of the agent")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    args = p.parse_args(argv)
    if args.episodes < 1 or args.slots < 1:
        p.error(f"--episodes and --slots must be >= 1, got {args.episodes} and {args.slots}")
    return args


def run_episode(env, agent: DQNAgent, seed: int) -> tuple[float, int]:
    """One training episode: (the sum of every agent's rewards, transitions stored)."""
    obs, _ = env.reset(seed=seed)
    total, stored = 0.0, 0
    while env.agents:
        live = list(env.agents)
        rows = np.stack([obs[a] for a in live])
        actions = agent.act(rows)
        nxt, rewards, terms, truncs, _ = env.step(dict(zip(live, actions.tolist(), strict=True)))
        agent.observe(rows, actions, [rewards[a] for a in live], np.stack([nxt[a] for a in live]),
                      [terms[a] for a in live], [truncs[a] for a in live])
        agent.update()
        total += sum(rewards.values())
        stored += len(live)
        obs = nxt
    return total, stored


def main(argv: Sequence[str] | None = None) -> dict:
    """Trains and returns a summary: episodes, returns, transitions, gradient updates, final epsilon."""
    args = parse_args(argv)
    kwargs = {"slots": args.slots, "comm": args.comm} | ({} if args.count is None else {"count": args.count})
    try:
        env = parallel_env(scenario=args.scenario, **kwargs)
    except ValueError as err:
        print(f"marl_shared_dqn: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    first = env.possible_agents[0]
    config = DQNConfig(learning_starts=2, batch_size=16, buffer_capacity=20_000,
                       eps_decay_steps=max(1, args.episodes * args.slots // 2))
    agent = DQNAgent(env.observation_space(first).shape[0], env.action_space(first).n, config, seed=args.seed)
    returns, transitions = [], 0
    for episode in range(args.episodes):
        ret, stored = run_episode(env, agent, args.seed + episode)
        returns.append(ret)
        transitions += stored
        if not args.json:
            print(f"episode {episode + 1}/{args.episodes}: return {ret:9.2f} (sum over agents), "
                  f"epsilon {agent.epsilon:.2f}")
    env.close()
    summary = {"episodes": args.episodes, "returns": returns, "transitions": transitions, "updates": agent.updates,
               "epsilon": agent.epsilon}
    if args.json:
        print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
