"""The bee-foraging world behind the PettingZoo Parallel API.

Each bee is an agent `bee_<i>`. Its observation is a dict of its local view (see
`bee_sim.core.Observation`) with an `action_mask`, and its action a `Discrete(3 + max_tasks)`.
Orphan claims, the one thing bees share, go in the optional `claims` argument of `step`:
`{agent: scores over its orphan slots}`; a score above `retask.adopt_threshold` asks to adopt.
A failed bee is terminated and leaves `agents`; at the horizon the rest are truncated.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .config import Config, load_config
from .core import BEE_FEATURES, CAUSES, DO_NOTHING, FLOWER_FEATURES, Scenario, World, generate
from .core.score import Score
from .render import draw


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

    def reset(self, seed: int | None = None, options: Mapping[str, Any] | None = None):
        """Start an episode on the scenario of `seed`, or on `options["scenario"]`."""
        scenario = (options or {}).get("scenario")
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
        if scenario is None:
            scenario_seed = seed if seed is not None else int(self._seeds.integers(2**31))
            scenario = generate(self.cfg, scenario_seed)
        elif not isinstance(scenario, Scenario):
            raise TypeError("options['scenario'] must be a bee_sim.core.Scenario")
        self.world = World(self.cfg, [scenario])
        self.agents = [a for a in self.possible_agents if self.world.alive[0, self._index[a]]]
        return self._observations(), {a: {} for a in self.agents}

    def step(self, actions: Mapping[str, Any], claims: Mapping[str, Any] | None = None):
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        w = self.world
        act = np.full((1, w.N), DO_NOTHING, dtype=np.int64)
        for agent, a in actions.items():
            i = self._index.get(agent)
            if i is not None:
                act[0, i] = _action_value(a)
        claim = None
        if claims:
            claim = np.zeros((1, w.N, w.O))
            for agent, scores in claims.items():
                i = self._index.get(agent)
                if i is not None:
                    claim[0, i] = np.broadcast_to(np.asarray(scores, dtype=np.float64), (w.O,))
        live = self.agents
        res = w.step(act, claim)
        rewards = {a: float(res.reward[0, self._index[a]]) for a in live}
        terminations = {a: bool(res.failed[0, self._index[a]]) for a in live}
        truncations = {a: bool(res.done and not terminations[a]) for a in live}
        infos = {a: {"invalid": bool(res.invalid[0, self._index[a]]),
                     "adopted": int(res.adopted[0, self._index[a]]),
                     **({"cause": CAUSES[w.cause[0, self._index[a]]]} if terminations[a] else {})}
                 for a in live}
        self.agents = [] if res.done else [a for a in live if not terminations[a]]
        return self._observations(live), rewards, terminations, truncations, infos

    def _observations(self, agents: list[str] | None = None) -> dict[str, dict[str, np.ndarray]]:
        o = self.world.obs
        out = {}
        for agent in self.agents if agents is None else agents:
            i = self._index[agent]
            out[agent] = {"bee": o.bee[0, i], "tasks": o.tasks[0, i],
                          "task_mask": o.task_mask[0, i],
                          "orphans": o.orphans[0, i], "orphan_mask": o.orphan_mask[0, i],
                          "action_mask": o.action_mask[0, i]}
        return out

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
    if isinstance(a, (bool, np.bool_)):
        return -1
    try:
        value = np.asarray(a)
        if value.shape == () and value.dtype.kind in "iuf" and float(value).is_integer() \
                and abs(float(value)) < 2**62:
            return int(value)
    except (TypeError, ValueError, OverflowError):
        pass
    return -1
