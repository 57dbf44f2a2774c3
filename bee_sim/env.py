"""The bee-foraging world behind the PettingZoo Parallel API.

Each bee is an agent `bee_<i>`. Its observation is a dict of its local view (see
`bee_sim.core.Observation`) with an `action_mask`, and its action a `Discrete(3 + max_tasks)`.
Orphan claims, the one thing bees share, go in the optional `claims` argument of `step`:
`{agent: scores over its orphan slots}`; a score above `retask.adopt_threshold` asks to adopt.
A failed bee is terminated and leaves `agents`; at the horizon the rest are truncated.
`state()` is the whole world for a centralised critic (`state_space`).

`step` takes an action for exactly the agents in `agents`. Misuse of the API (a missing,
unknown or failed agent, a bool action, claims of the wrong shape) raises, naming what to fix,
before the world moves; a policy's bad action (out of range, not a whole number) is done as
DO_NOTHING and counted in `infos[agent]["invalid"]` and the score.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from operator import attrgetter, itemgetter
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .config import Config, load_config
from .core import (
    BEE_FEATURES,
    CAUSES,
    DO_NOTHING,
    FLOWER_FEATURES,
    Scenario,
    World,
    generate,
    n_actions,
)
from .core.score import Score
from .core.world import state_size
from .render import draw

# step's fast paths: the action types that convert to int64 as one array, claims' dtypes
_INT_TYPES = frozenset({int, np.int64, np.int32, np.int16, np.int8, np.uint32, np.uint16,
                        np.uint8})
_KIND = attrgetter("dtype.kind")
_REAL = frozenset("fiu")


def agent_name(bee: int) -> str:
    return f"bee_{bee}"


class BeeForagingEnv(ParallelEnv):
    metadata: ClassVar[dict[str, Any]] = {"name": "bee_foraging_v0",
                                          "render_modes": ["rgb_array"],
                                          "is_parallelizable": True}

    def __init__(self, config: Config | str | None = None, overrides: Any = (),
                 render_mode: str | None = None):
        self.cfg = config if isinstance(config, Config) else load_config(config, overrides)
        if isinstance(config, Config) and overrides:
            self.cfg = config.replace(**dict(overrides))
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode {render_mode!r}: expected one of "
                             f"{self.metadata['render_modes']}")
        self.render_mode = render_mode
        e = self.cfg.env
        self.possible_agents = [agent_name(i) for i in range(e.bees)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._seeds = np.random.default_rng()
        self.world: World | None = None
        # one space object per agent, kept: seeding a space must stick (parallel_seed_test)
        self._observation_spaces: dict[str, spaces.Dict] = {}
        self._action_spaces: dict[str, spaces.Discrete] = {}
        self._state_space: spaces.Box | None = None
        # step's fast path: live agent -> bee index, a DO_NOTHING row, the claims' shapes
        self._live: dict[str, int] = {}
        self._names: tuple[str, ...] = ()
        self._n_actions = n_actions(e.max_tasks)
        self._n_bees, self._n_orphans = e.bees, e.max_orphans
        self._noop = [DO_NOTHING] * e.bees
        no_claim = np.zeros(e.max_orphans)
        no_claim.flags.writeable = False
        self._no_claims = [no_claim] * e.bees
        self._pick: Callable[[Sequence[Any]], Sequence[Any]] | None = None

    # ------------------------------------------------------------------ spaces

    def observation_space(self, agent: str) -> spaces.Dict:
        if agent not in self._observation_spaces:
            self._observation_spaces[agent] = self._make_observation_space()
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        if agent not in self._action_spaces:
            self._action_spaces[agent] = spaces.Discrete(3 + self.cfg.env.max_tasks)
        return self._action_spaces[agent]

    def _make_observation_space(self) -> spaces.Dict:
        e = self.cfg.env
        K, O, F = e.max_tasks, e.max_orphans, len(FLOWER_FEATURES)
        unit = lambda *shape: spaces.Box(0.0, 1.0, shape, np.float32)
        flag = lambda n: spaces.Box(0, 1, (n,), np.int8)
        return spaces.Dict({
            "bee": unit(len(BEE_FEATURES)),
            "tasks": unit(K, F),
            "task_mask": flag(K),
            "orphans": unit(O, F),
            "orphan_mask": flag(O),
            "action_mask": flag(3 + K),
        })

    # ------------------------------------------------------------------ episode

    def reset(self, seed: int | None = None, options: Mapping[str, Any] | None = None
              ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict]]:
        """Start an episode on the scenario of `seed`, or on `options["scenario"]`."""
        scenario = (options or {}).get("scenario")
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
        if scenario is None:
            scenario_seed = seed if seed is not None else int(self._seeds.integers(2**31))
            scenario = generate(self.cfg, scenario_seed)
        elif not isinstance(scenario, Scenario):
            raise TypeError("options['scenario'] must be a bee_sim.core.Scenario")
        if scenario.n_bees != self._n_bees:
            raise ValueError(f"options['scenario'] has {scenario.n_bees} bees, this env "
                             f"{self._n_bees} (env.bees): generate it with this env's config")
        self.world = w = World(self.cfg, [scenario])
        alive = w.alive[0].tolist()
        self._set_live({a: i for a, i in self._index.items() if alive[i]})
        return self._observations(), {a: {} for a in self.agents}

    def _set_live(self, live: dict[str, int]) -> None:
        """`agents`, and what step's fast path needs of them: agent -> bee index, and a
        picker of the live entries of a per-bee list (None: every bee is live)."""
        self._live, self._names = live, tuple(live)
        self.agents = list(live)
        idx = list(live.values())
        if len(idx) == self._n_bees:
            self._pick = None
        elif not idx:
            self._pick = lambda seq: ()
        elif len(idx) == 1:
            self._pick = lambda seq, i=idx[0]: (seq[i],)
        else:
            self._pick = itemgetter(*idx)

    def step(self, actions: Mapping[str, Any], claims: Mapping[str, Any] | None = None
             ) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, float], dict[str, bool],
                        dict[str, bool], dict[str, dict]]:
        """One step of every live agent. API misuse (a missing, unknown or failed agent, a
        bool action, claims of the wrong shape) raises before the world moves; a policy's
        bad action (out of range, not a whole number) is done as DO_NOTHING and counted."""
        w = self.world
        if w is None:
            raise RuntimeError("call reset() before step()")
        if type(actions) is not dict and not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict {{agent: action}} with an int action for "
                            f"every agent in env.agents, got {type(actions).__name__}")
        live, names = self._live, self._names
        if not live:
            raise RuntimeError("the episode is over: call reset()")
        if actions.keys() != live.keys():
            self._check_agents("actions", actions, every=True)
        # ---- everything is checked and converted before the world is touched
        act = self._actions_array(actions)
        claim = None if claims is None else self._claims_array(claims)
        res = w.step(act, claim)
        # ---- the world has stepped: the per-agent dicts, from lists (one tolist per field)
        reward, failed = res.reward[0].tolist(), res.failed[0].tolist()
        invalid, adopted = res.invalid[0].tolist(), res.adopted[0].tolist()
        any_failed, done = True in failed, bool(res.done)
        pick = self._pick
        if pick is not None:
            reward, failed, invalid, adopted = pick(reward), pick(failed), pick(invalid), \
                pick(adopted)
        obs = self._observations()
        # (the lists have one entry per live agent by construction: strict zips cost 0.4 us)
        rewards = dict(zip(names, reward, strict=False))
        terminations = dict(zip(names, failed, strict=False))
        infos = {a: {"invalid": v, "adopted": d}
                 for a, v, d in zip(names, invalid, adopted, strict=False)}
        if not any_failed:
            truncations = dict.fromkeys(names, done)
        else:
            truncations = {a: done and not f for a, f in zip(names, failed, strict=True)}
            for a, f in zip(names, failed, strict=True):
                if f:
                    infos[a]["cause"] = CAUSES[w.cause[0, live[a]]]
        if done:
            self._set_live({})
        elif any_failed:
            self._set_live({a: live[a] for a, f in zip(names, failed, strict=True) if not f})
        return obs, rewards, terminations, truncations, infos

    def _actions_array(self, actions: Mapping[str, Any]) -> np.ndarray:
        """(1, N) actions (bees not live do DO_NOTHING). Plain ints go through as one array
        (the world counts those out of range as invalid); anything else is converted one by
        one (`_action_value`). The keys are checked already."""
        values = list(map(actions.get, self.possible_agents, self._noop))
        try:
            if set(map(type, values)) <= _INT_TYPES:
                return np.array([values], dtype=np.int64)
        except OverflowError:   # an int beyond int64: invalid, on the slow path
            pass
        return np.array([[self._action_value(a, v) for a, v in zip(self.possible_agents, values,
                                                                   strict=True)]],
                        dtype=np.int64)

    def _action_value(self, agent: str, a: Any) -> int:
        """The slow path of one action: numpy ints, whole floats; a bool is a bug (a mask
        passed as an action?) and raises; anything else becomes -1 (counted invalid)."""
        if isinstance(a, (bool, np.bool_)) or (isinstance(a, np.ndarray) and a.ndim == 0
                                               and a.dtype.kind == "b"):
            raise TypeError(f"{agent}: action {bool(a)} is a bool; actions are ints "
                            f"0..{self._n_actions - 1}")
        return _action_value(a)

    def _claims_array(self, claims: Any) -> np.ndarray | None:
        """(1, N, O) float64 scores from `{agent: scores}`; bees not named claim nothing (0,
        as the threshold is >= 0). Checked whole: the shape and dtype of every agent's row,
        and finite-or-NaN values."""
        if type(claims) is not dict and not isinstance(claims, Mapping):
            raise TypeError(f"claims must be None or a dict {{agent: scores of shape "
                            f"({self._n_orphans},)}}, got {type(claims).__name__}")
        if not claims:
            return None
        live, N, O = self._live, self._n_bees, self._n_orphans
        if not claims.keys() <= live.keys():
            self._check_agents("claims", claims, every=False)
        # one array of every bee's row (zeros for those not named) when all are arrays of a
        # real dtype and shape (O,); else the slow path, row by row, says whose is wrong
        rows = list(map(claims.get, self.possible_agents, self._no_claims))
        out = None
        try:
            if set(map(_KIND, rows)) <= _REAL:
                out = np.array(rows, dtype=np.float64)[None]
        except (AttributeError, TypeError, ValueError):
            pass
        if out is not None and out.shape != (1, N, O):
            out = None
        if out is None:
            out = np.zeros((1, N, O))
            each = out[0]
            for agent, s in claims.items():
                each[live[agent]] = self._claim_row(agent, s)
        if not math.isfinite(np.add.reduce(out, None)) and np.isinf(out).any():
            agent = next(a for a, i in live.items() if np.isinf(out[0, i]).any())
            raise ValueError(f"claims[{agent!r}]: scores must be finite or NaN (NaN claims "
                             f"nothing), got {claims[agent]!r}")
        return out

    def _claim_row(self, agent: str, scores: Any) -> np.ndarray:
        """One agent's claims, checked: anything array-like of shape (O,) of real numbers."""
        expected = (f"claims[{agent!r}]: expected an array-like of shape ({self._n_orphans},) "
                    f"(a score per orphan slot, env.max_orphans) of real numbers")
        try:
            row = np.asarray(scores)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{expected}; got {scores!r} ({e})") from None
        if row.shape != (self._n_orphans,) or row.dtype.kind not in _REAL:
            raise ValueError(f"{expected}; got shape {row.shape}, dtype {row.dtype}")
        return row

    def _check_agents(self, what: str, given: Mapping[str, Any], every: bool) -> None:
        """Raise the error that says which keys of `given` are wrong (called only when some
        are): unknown names, agents that are not live, and (`every`) live agents missing."""
        live = self._live
        unknown = [k for k in given if k not in self._index]
        if unknown:
            p = self.possible_agents
            raise ValueError(f"{what}: unknown agent(s) {', '.join(map(repr, unknown))}; the "
                             f"possible agents are {p[0]} .. {p[-1]}")
        gone = [k for k in given if k not in live]
        if gone:
            raise ValueError(f"{what}: " + "; ".join(self._why_not_live(k) for k in gone)
                             + f"; step only the agents in env.agents ({len(live)} live)")
        missing = [a for a in live if a not in given]
        if every and missing:
            raise ValueError(f"{what}: no action for live agent(s) {', '.join(missing)}; every "
                             f"agent in env.agents needs one (DO_NOTHING is {DO_NOTHING})")
        raise AssertionError(f"{what}: keys differ from env.agents")  # pragma: no cover

    def _why_not_live(self, agent: str) -> str:
        w, i = self.world, self._index[agent]
        at = int(w.failed_at[0, i])
        if at < 0:
            return f"{agent} is not live (it is not in env.agents)"
        return f"{agent} is not live (it failed at step {at}, {CAUSES[w.cause[0, i]]})"

    def _observations(self) -> dict[str, dict[str, np.ndarray]]:
        """The live agents' observations: rows of the world's observation arrays, which it
        builds anew each step and never writes again (only `World.reset_rows` writes into
        them, and this env does not call it), so what a user holds stays as it was."""
        o = self.world.obs
        b, t, tm = o.bee[0], o.tasks[0], o.task_mask[0]
        oo, om, am = o.orphans[0], o.orphan_mask[0], o.action_mask[0]
        return {a: {"bee": b[i], "tasks": t[i], "task_mask": tm[i], "orphans": oo[i],
                    "orphan_mask": om[i], "action_mask": am[i]} for a, i in self._live.items()}

    # ------------------------------------------------------------------ centralised state

    @property
    def state_space(self) -> spaces.Box:
        """The space of `state()`, from the config alone (no world needed): every bee's
        6 features, then 10 per flower (World.state's layout)."""
        if self._state_space is None:
            e = self.cfg.env
            size = state_size(e.bees, e.flowers)
            self._state_space = spaces.Box(0.0, 1.0, (size,), np.float32)
        return self._state_space

    def state(self) -> np.ndarray:
        """The whole world for a centralised critic, (state_size,) float32 in [0, 1]; a copy,
        so a later step does not change it."""
        if self.world is None:
            raise RuntimeError("call reset() before state()")
        return self.world.state()[0].copy()

    # ------------------------------------------------------------------ extras

    def score(self) -> Score:
        return self.world.score(0)

    def task_ids(self, agent: str) -> np.ndarray:
        """The flower id in each task slot of `agent` (-1 where empty)."""
        return self.world.obs.task_ids[0, self._index[agent]].copy()

    def render(self):
        if self.render_mode is None or self.world is None:
            return None
        return np.asarray(draw(self.world))

    def close(self) -> None:
        self.world = None


def _action_value(a: Any) -> int:
    """An agent's action as an int; anything that is not one becomes -1 (counted invalid)."""
    try:
        value = np.asarray(a)
        if value.shape == () and value.dtype.kind in "iuf" and float(value).is_integer() \
                and abs(float(value)) < 2**62:
            return int(value)
    except (TypeError, ValueError, OverflowError):
        pass
    return -1
