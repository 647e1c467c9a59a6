"""The batched vector env: N platoons in one MuJoCo world (`flight.batch.BatchFlight`), one step = one slot of all.

``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point", **kwargs)`` builds it for every registered
id, with the single env's keywords. Sub-env k is the single env (`CorridorFieldsEnv`) seeded ``seed + k`` (or
``seed[k]``): its observations, rewards, terminations and episode summary are that env's (tests/envs/test_batched.py
checks them to 1e-9); the SIM of every continuing station is solved in one batched `optimize_joint` call per slot.
Autoreset is gymnasium's, per sub-env (``autoreset_mode``: next-step, the default, or same-step). A divergence
(a sub-env leaving the sane envelope) interrupts the slot of all: it terminates, the others truncate ("interrupted").
Static obstacles only (`flight.batch.check_batchable`). Guide: docs/rl.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from types import SimpleNamespace
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from aam_mujoco.comm import Station, make_station, optimize_joint
from aam_mujoco.envs.corridor_env import REWARD_TERMS, CorridorFieldsEnv, reward_terms, total_reward
from aam_mujoco.envs.options import check_reset_options, episode_options
from aam_mujoco.flight.batch import BatchFlight, check_batchable
from aam_mujoco.flight.retune import NO_CHANGE_ACTION, apply_actions, observe_batch, validate_actions
from aam_mujoco.flight.runner import FlightRecorder, SlotPlan
from aam_mujoco.flight.step import DivergenceError, SlotRecord
from aam_mujoco.physics.energy import MeterRows
from aam_mujoco.physics.world import ContactEvent

__all__ = ["CorridorFieldsVectorEnv"]

_RESERVE_SEED = 0          # a restarted sub-env flies its dead slot from entry with this jitter seed


class CorridorFieldsVectorEnv(VectorEnv):
    """N sub-envs of `CorridorFieldsEnv` flown in one world (see the module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, scenario: Any = "three_obstacles", *,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, **kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or not 1 <= num_envs <= 4096:
            raise ValueError(f"num_envs: must be an integer in 1..4096, got {num_envs!r}")
        modes = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
        mode = next((m for m in modes if autoreset_mode in (m, m.value, m.name.lower())), None)
        if mode is None:
            raise ValueError(f"autoreset_mode: must be one of {', '.join(repr(m.name.lower()) for m in modes)} (or "
                             f"gymnasium's AutoresetMode), got {autoreset_mode!r}")
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        kwargs.pop("max_episode_steps", None)
        if kwargs.get("render_mode") is not None:
            raise ValueError("render_mode: the batched env does not render; allowed: None")
        self.env = CorridorFieldsEnv(scenario, **kwargs)     # the configuration, spaces and reward of one sub-env
        e = self.env
        try:
            check_batchable(e.scenario, e.disturbances)
        except ValueError as err:
            raise ValueError(f"{err}; use vectorization_mode='sync' for it") from None
        self.num_envs, self.count, self.slots = num_envs, e.count, e.slots
        self.single_observation_space, self.single_action_space = e.observation_space, e.action_space
        self.observation_space = batch_space(e.observation_space, num_envs)
        self.action_space = batch_space(e.action_space, num_envs)
        self.render_mode = None
        self.flight: BatchFlight | None = None
        self._np_randoms: list[np.random.Generator | None] = [None] * num_envs

    # ---- gymnasium API -----------------------------------------------------------------------------------------
    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None):
        """Every sub-env anew; `seed` an int (sub-env k: seed + k), a list, or None; `options` as the single env's
        (obstacle_jitter_m refused: the sub-envs share the obstacles); they hold until the next `reset`, through the
        autoresets (a single env's autoreset drops them)."""
        e = self.env
        opts = check_reset_options(options, e.scenario)
        if opts.get("obstacle_jitter_m", 0.0):
            raise ValueError("options: obstacle_jitter_m: the batched env's sub-envs share the obstacles; allowed: 0 "
                             "(use vectorization_mode='sync' for it)")
        seeds = _seeds(seed, self.num_envs)
        self._np_randoms = [seeding.np_random(s)[0] if s is not None or r is None else r
                            for s, r in zip(seeds, self._np_randoms, strict=True)]
        flight_seeds = [int(r.integers(2**31)) for r in self._np_randoms]
        self._scenario, disturbances = episode_options(e.scenario, e.disturbances, opts, self._np_randoms[0])
        self.flight = BatchFlight(self._scenario, flight_seeds, disturbances=disturbances,
                                  entry_jitter_m=e.entry_jitter_m)
        self._stations = [make_station(self._scenario.sim, s) if e.comm else None for s in flight_seeds]
        n, m = self.num_envs, self.count
        self.gains = np.tile(self._scenario.gains(), (n, 1))
        self._slot = np.zeros(n, dtype=int)
        self._ended = np.zeros(n, dtype=bool)
        self._t0 = np.zeros(n)
        self._events: list[list[ContactEvent]] = [[] for _ in range(n)]
        self._seen = len(self.flight.world.events)
        self._recorders = [self._recorder(k) for k in range(n)]
        self._dev_sum, self._dev_n, self._return = np.zeros(n), np.zeros(n, dtype=int), np.zeros(n)
        self._new_collisions = np.zeros(n, dtype=int)
        f = self.flight
        self._slot_dev = f.corridor.deviation(f.positions).reshape(n, m).mean(axis=1)
        self.rates = self._serve(np.ones(n, dtype=bool)) if e.comm else np.zeros((n, m))
        none = np.zeros((n, m), dtype=bool)
        infos = self._infos({t: np.zeros(n * m) for t in REWARD_TERMS}, none, none, np.zeros(n, dtype=bool),
                            np.ones(n, dtype=bool))
        return self._observation(), infos

    def step(self, actions):
        """One slot of every sub-env; those that ended at the last step are reset instead (their actions ignored)."""
        if self.flight is None:
            raise RuntimeError("call reset() before step()")
        e, f, n, m = self.env, self.flight, self.num_envs, self.count
        a = np.asarray(actions)
        if a.shape != self.action_space.shape:
            raise ValueError(f"actions must have shape {self.action_space.shape} (sub-envs, eVTOLs), got {a.shape}")
        a = a.reshape(n, m)
        pending = self._ended.copy()
        live = ~pending
        codes = np.full((n, m), NO_CHANGE_ACTION, dtype=np.int64)
        for k in np.flatnonzero(live):
            codes[k] = validate_actions(a[k], m)
        rows = np.repeat(live, m)
        self.gains[rows] = apply_actions(self.gains[rows], codes[live].reshape(-1))
        for k in np.flatnonzero(pending):             # its dead slot flown from entry (the state is replaced after)
            f.restart(int(k), _RESERVE_SEED)
            self.gains[k * m:(k + 1) * m] = self._scenario.gains()
        diverged, interrupted = np.zeros(n, dtype=bool), False
        try:
            record = f.fly_slot(self.gains)
        except DivergenceError as err:
            record, interrupted = err.result, True
            diverged = self._diverged_copies() & live
        q, v = f.positions, f.velocities
        self._slot += live
        for k in np.flatnonzero(pending):
            self._reset_copy(int(k))
        serve = live & ~diverged
        rates = self._serve(serve | pending) if e.comm else np.zeros((n, m))
        rates[~serve & ~pending] = 0.0
        terms = reward_terms(e.weights, e.comm, q, v, f.exits, f.corridor, f.field_params, rates.sum(axis=1),
                             *self._obstacles(), m)
        collided = self._collect_events(live)
        terms["collision"] = -e.weights.collision * (collided.reshape(-1) + np.repeat(diverged, m).astype(float))
        rewards = total_reward(terms).reshape(n, m)
        arrived = (f.corridor.closest(q).s >= f.corridor.length).reshape(n, m)
        terminated = live & (diverged | (self._new_collisions > 0) | arrived.all(axis=1))
        truncated = live & ~terminated & ((self._slot >= self.slots) | interrupted)
        self._record(record, live, rates, interrupted)
        self.rates = rates
        reward = np.where(live, rewards.sum(axis=1), 0.0)
        self._return += reward
        infos = self._infos(terms, arrived & live[:, None], collided, diverged, pending)
        if interrupted:
            infos["interrupted"], infos["_interrupted"] = live & ~diverged, np.ones(n, dtype=bool)
        for k in np.flatnonzero(terminated | truncated):
            if e.episode_key is not None:
                self._add_info(infos, {e.episode_key: self._summary(int(k))}, int(k))
        self._ended = terminated | truncated
        obs = self._observation()
        if self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP and self._ended.any():
            obs, infos = self._same_step_reset(obs, infos, terms, arrived & live[:, None], collided, diverged)
        return obs, reward, terminated, truncated, infos

    def _same_step_reset(self, obs: np.ndarray, infos: dict[str, Any], terms: dict[str, np.ndarray],
                         arrived: np.ndarray, collided: np.ndarray, diverged: np.ndarray
                         ) -> tuple[np.ndarray, dict[str, Any]]:
        """Gymnasium's same-step autoreset: the ended sub-envs' reset observations and infos, their final ones in
        ``final_obs`` / ``final_info``."""
        ended = self._ended.copy()
        finals = {int(k): (obs[k], {key: _item(value, k) for key, value in infos.items() if not key.startswith("_")})
                  for k in np.flatnonzero(ended)}
        obs = self.reset_ended()
        out = self._infos(terms, arrived, collided, diverged & ~ended, ended)
        for k, (final_obs, final_info) in finals.items():
            self._add_info(out, {"final_obs": final_obs, "final_info": final_info}, k)
        return obs, out

    def reset_ended(self) -> np.ndarray:
        """Resets now the sub-envs that ended at the last step (instead of at the next one) and returns the
        observations (same-step autoreset, as SB3's vector envs do: `envs.sb3.BatchedVecEnv`)."""
        ended = self._ended.copy()
        for k in np.flatnonzero(ended):
            self._reset_copy(int(k))
        if self.env.comm and ended.any():
            rates = self._serve(ended)
            self.rates[ended] = rates[ended]
        self._ended[:] = False
        return self._observation()

    def episode_metrics(self, k: int) -> dict[str, Any]:
        """Sub-env k's `CorridorFieldsEnv.episode_metrics` (its episode so far)."""
        return self._recorders[k].metrics()

    def close_extras(self, **kwargs: Any) -> None:
        self.flight = None

    # ---- internals ---------------------------------------------------------------------------------------------
    def _reset_copy(self, k: int) -> None:
        """Sub-env k's autoreset: its next episode, drawn from its generator as the single env's reset draws."""
        flight_seed = int(self._np_randoms[k].integers(2**31))
        f, m = self.flight, self.count
        f.restart(k, flight_seed)
        if self.env.comm:
            self._stations[k] = make_station(self._scenario.sim, flight_seed)
        self.gains[k * m:(k + 1) * m] = self._scenario.gains()
        self._slot[k], self._t0[k] = 0, f.world.time
        self._events[k] = []
        self._recorders[k] = self._recorder(k)
        self._dev_sum[k], self._dev_n[k], self._return[k], self._new_collisions[k] = 0.0, 0, 0.0, 0
        self._slot_dev[k] = float(f.corridor.deviation(f.positions[k * m:(k + 1) * m]).mean())

    def _diverged_copies(self) -> np.ndarray:
        """(N,) whether each sub-env's state is not sane now (`Flight.problem`)."""
        f, n, m = self.flight, self.num_envs, self.count
        q, v = f.positions.reshape(n, m, 3), f.velocities.reshape(n, m, 3)
        return np.array([f.problem(q[k], v[k], f.corridor.deviation(q[k])) is not None for k in range(n)])

    def _obstacles(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        centres, active = self.flight._obstacles()
        return centres, self.flight.world.obstacle_radii[: len(centres)], active

    def _serve(self, which: np.ndarray) -> np.ndarray:
        """(N, M) SIM rates of the sub-envs `which` (the others 0): the continuing stations in one batched
        `optimize_joint` call (`Station.serve`'s warm start, every eVTOL served), the others (scheduled, several
        stations) by their own ``serve``."""
        n, m = self.num_envs, self.count
        q = self.flight.reported_state(which)[0].reshape(n, m, 3)
        rates = np.zeros((n, m))
        first = self._stations[int(np.flatnonzero(which)[0])] if which.any() else None
        batchable = isinstance(first, Station) and m <= first.channel.M   # one station serving every eVTOL
        warm = [k for k in np.flatnonzero(which) if batchable and self._stations[k].theta is not None]
        for k in np.flatnonzero(which):
            if k not in warm:            # the first slot (seeded restarts), or a scheduled station: Station.serve
                rates[k] = np.asarray(self._stations[k].serve(q[k])[0], dtype=float)
        if warm:
            st = [self._stations[k] for k in warm]
            cfg = st[0].config
            sol = optimize_joint(st[0].channel, q[warm], theta0=np.stack([s.theta for s in st]),
                                 p0=np.stack([s.power for s in st]), objective=cfg.objective,
                                 phase_method=getattr(cfg, "joint_method", "armijo"))
            for i, (k, s) in enumerate(zip(warm, st, strict=True)):
                s.theta, s.power = np.asarray(sol.theta)[i], np.asarray(sol.p)[i]
                rates[k] = np.asarray(sol.rates)[i]
        return rates

    def _collect_events(self, live: np.ndarray) -> np.ndarray:
        """(N, M) new contacts of each live sub-env in this slot, kept (in its own numbering) for its metrics."""
        f, n, m = self.flight, self.num_envs, self.count
        collided = np.zeros((n, m), dtype=bool)
        self._new_collisions[:] = 0
        events = f.world.events
        for ev in events[self._seen:]:
            k = ev.vehicle // m
            if not live[k]:
                continue
            other = ev.other
            if other.startswith("evtol") and other[5:].isdigit():
                other = f"evtol{int(other[5:]) - k * m}"
            other = f.obstacle_names_local.get(other, other)
            self._events[k].append(ContactEvent(ev.time - self._t0[k], ev.vehicle - k * m, other,
                                                ev.closing_speed))
            collided[k, ev.vehicle - k * m] = True
            self._new_collisions[k] += 1
        self._seen = len(events)
        return collided

    def _recorder(self, k: int) -> FlightRecorder:
        """Sub-env k's FlightRecorder over a view of its platoon (its numbering, its clock, its contact events)."""
        f, m = self.flight, self.count
        rows = slice(k * m, (k + 1) * m)
        meter = f.world.energy
        world = SimpleNamespace(obstacle_radii=self._obstacles()[1], events=self._events[k],
                                energy=None if meter is None else MeterRows(meter, rows, self._t0[k]))
        view = SimpleNamespace(steps_per_guidance=f.steps_per_guidance, positions=f.positions[rows],
                               corridor=f.corridor, exits=f.exits[rows], world=world, guidance_dt=f.guidance_dt,
                               scenario=self._scenario, safety_enabled=f.safety_enabled, count=m)
        return FlightRecorder(view)

    def _record(self, record: SlotRecord | None, live: np.ndarray, rates: np.ndarray, interrupted: bool) -> None:
        """Each live sub-env's share of the slot into its recorder, deviation sums and slot deviation."""
        f, m = self.flight, self.count
        o = len(self._obstacles()[0])
        for k in np.flatnonzero(live):
            rows = slice(k * m, (k + 1) * m)
            rec = self._recorders[k]
            if record is not None:
                sub = SlotRecord(**{name: _share(name, getattr(record, name), rows, o, self._t0[k], f.offsets[rows])
                                    for name in SlotRecord.__dataclass_fields__})
                rec.records.append(sub)
                dev = f.corridor.deviation(sub.positions.reshape(-1, 3))
                if dev.size:
                    self._dev_sum[k] += float(dev.sum())
                    self._dev_n[k] += int(dev.size)
                self._slot_dev[k] = float(dev.mean()) if dev.size else 0.0
            else:
                self._slot_dev[k] = 0.0
            if not interrupted:
                rec.slot_positions.append(f.positions[rows])
            rec.add_plan(SlotPlan(self.gains[rows], rates[k] if self.env.comm else None))

    def _summary(self, k: int) -> dict[str, Any]:
        return {"r": float(self._return[k]), "l": int(self._slot[k]), **self.episode_metrics(k)}

    def _observation(self) -> np.ndarray:
        f, n, m = self.flight, self.num_envs, self.count
        centres, radii, active = self._obstacles()
        obs = observe_batch(f.positions, f.velocities, self.gains, self._slot / self.slots, f.corridor,
                            f.field_params, f.lanes, centres, radii, active, m, self.env.neighbours)
        return obs.reshape((n, -1) if self.env.flatten_obs else (n, m, -1))

    def _infos(self, terms: dict[str, np.ndarray], arrived: np.ndarray, collided: np.ndarray, diverged: np.ndarray,
               pending: np.ndarray) -> dict[str, Any]:
        """The sub-envs' infos as gymnasium vector infos (arrays over N, each with its ``_key`` mask): those of the
        single env but its nested ``reward_terms``; the sub-envs reset in this step report their reset info."""
        n, m = self.num_envs, self.count
        reset = pending
        per = {t: np.where(reset[:, None], 0.0, terms[t].reshape(n, m)) for t in REWARD_TERMS if t in terms}
        rewards = np.where(reset[:, None], 0.0, total_reward(terms).reshape(n, m))
        info = {"rewards": rewards, "slot": self._slot.copy(), "gains": self.gains.reshape(n, m, 3).copy(),
                "mean_deviation_m": self._slot_dev.copy(),
                "episode_mean_deviation_m": np.where(self._dev_n > 0, self._dev_sum / np.maximum(self._dev_n, 1),
                                                     self._slot_dev),
                "collisions": np.where(reset, 0, self._new_collisions),
                "collisions_total": np.array([len(ev) for ev in self._events]),
                "arrived": np.where(reset[:, None], False, arrived), "collided": np.where(reset[:, None], False,
                                                                                         collided),
                "diverged": diverged & ~reset}
        info.update({f"reward_{t}": per[t].sum(axis=1) for t in per})
        if self.env.comm:
            info["sum_rate_bps_hz"] = np.where(reset, 0.0, self.rates.sum(axis=1))
            info["rates"] = self.rates.copy()
        out: dict[str, Any] = {}
        for key, value in info.items():
            out[key], out[f"_{key}"] = value, np.ones(n, dtype=bool)
        return out


def _share(name: str, series: np.ndarray, rows: slice, obstacles: int, t0: float, offsets: np.ndarray
           ) -> np.ndarray:
    """One sub-env's share of a SlotRecord series of the batched world: its clock, its eVTOLs (in its own frame),
    the scenario's obstacles."""
    if name == "times":
        return series - t0
    if name.startswith("obstacle_"):
        return series[:, :obstacles]
    return series[:, rows] - offsets if name == "positions" else series[:, rows]


def _item(value: Any, k: int) -> Any:
    """Sub-env k's entry of a vector info value (nested dicts recursively, their masks dropped)."""
    if isinstance(value, dict):
        return {key: _item(v, k) for key, v in value.items() if not key.startswith("_")}
    return value[k]


def _seeds(seed: int | Sequence[int | None] | None, n: int) -> list[int | None]:
    """Per sub-env seeds: seed + k for an int (as gymnasium's vector envs), the list itself, or None each."""
    if seed is None:
        return [None] * n
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return [int(seed) + k for k in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"seed: must be an int, None or {n} seeds (one per sub-env), got {len(seeds)}")
    return seeds
