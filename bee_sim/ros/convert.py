"""Between the core's arrays and the service's messages; no rule of the world lives here."""

from __future__ import annotations

import array
import json
import math
from typing import Any

import numpy as np
import yaml

from bee_interfaces.msg import (
    BeeAction,
    BeeBrief,
    BeeObservation,
    EpisodeSummary,
    Flower,
    OrphanList,
)
from bee_interfaces.msg import Scenario as ScenarioMsg
from bee_sim.config import Config, from_record
from bee_sim.core import BeeFeature, FlowerFeature, Observation, Scenario, Score, n_actions

from .auth import MAC_BYTES
from .wire import Layout, Reader


def _f32(values: np.ndarray) -> array.array:
    return array.array("f", np.ascontiguousarray(values, dtype=np.float32).tobytes())


def _i32(values: np.ndarray) -> array.array:
    return array.array("i", np.ascontiguousarray(values, dtype=np.int32).tobytes())


def _u8(values: np.ndarray) -> array.array:
    return array.array("B", np.ascontiguousarray(values, dtype=np.uint8).tobytes())


# ---------------------------------------------------------------- scenario

def flower_msg(s: Scenario, j: int, owner: int | None = None) -> Flower:
    """Flower j of the scenario; `owner` defaults to its initial owner."""
    return Flower(id=int(j), row=int(s.flower_row[j]), col=int(s.flower_col[j]),
                  pollen=float(s.pollen[j]), priority=float(s.priority[j]),
                  t_min=int(s.t_min[j]), t_max=int(s.t_max[j]), hard=bool(s.hard[j]),
                  owner=int(s.owner[j] if owner is None else owner))


def scenario_to_msg(scenario: Scenario, cfg: Config, policy: str) -> ScenarioMsg:
    s = scenario
    flowers = [flower_msg(s, j) for j in range(s.n_flowers)]
    return ScenarioMsg(seed=int(s.seed), grid=s.grid, horizon=s.horizon, flowers=flowers,
                       bee_row=_i32(s.bee_row), bee_col=_i32(s.bee_col),
                       fail_step=_i32(s.fail_step), config_yaml=yaml.safe_dump(cfg.to_dict()),
                       policy=policy)


def scenario_from_msg(msg: ScenarioMsg) -> tuple[Scenario, Config]:
    """The scenario and config a recording or a late joiner needs to rebuild the run. The
    config is read as a record (`bee_sim.config.from_record`): a message of an older version,
    with the learners' sections still in it, reads too."""
    fl = msg.flowers
    scenario = Scenario.from_dict({
        "version": 1, "seed": msg.seed, "grid": msg.grid, "horizon": msg.horizon,
        "flower_row": [f.row for f in fl], "flower_col": [f.col for f in fl],
        "pollen": [f.pollen for f in fl], "priority": [f.priority for f in fl],
        "t_min": [f.t_min for f in fl], "t_max": [f.t_max for f in fl],
        "hard": [f.hard for f in fl], "owner": [f.owner for f in fl],
        "bee_row": list(msg.bee_row), "bee_col": list(msg.bee_col),
        "fail_step": list(msg.fail_step)})
    cfg = from_record(yaml.safe_load(msg.config_yaml), "<scenario message>")
    return scenario, cfg


# ---------------------------------------------------------------- observation

def observation_to_msg(obs: Observation, bee: int, step: int, cell: tuple[int, int],
                       orphans_step: int = 0, resend: bool = False,
                       index: int = 0) -> BeeObservation:
    """Bee `bee`'s own part of the observation, and its (row, col): the orphan list goes on
    its own topic, and the agent sees it from its cell."""
    b, i = index, bee
    return BeeObservation(
        step=step, bee=bee, row=int(cell[0]), col=int(cell[1]), bee_state=_f32(obs.bee[b, i]),
        task_ids=_i32(obs.task_ids[b, i]),
        tasks=_f32(obs.tasks[b, i]), task_mask=_u8(obs.task_mask[b, i]),
        action_mask=_u8(obs.action_mask[b, i]), resend=resend, orphans_step=orphans_step)


def observation_layout(run: str, max_tasks: int) -> Layout:
    """The bytes of a run's BeeObservation: the config's sizes, `ended` empty."""
    K = max_tasks
    template = BeeObservation(
        bee_state=_f32(np.zeros(len(BeeFeature))), task_ids=_i32(np.zeros(K)),
        tasks=_f32(np.zeros(K * len(FlowerFeature))), task_mask=_u8(np.zeros(K)),
        action_mask=_u8(np.zeros(n_actions(K))), run=run,
        mac=array.array("B", bytes(MAC_BYTES)))
    return Layout(BeeObservation, template)


class ObservationsOut:
    """Every bee's observation of a step as signed bytes (bee_sim.ros.wire), filled from the
    core's arrays for all bees at once: for each bee, the bytes of what observation_to_msg
    gives, signed with its key, without building a message."""

    def __init__(self, obs: Observation, run: str, index: int = 0):
        self.index = index
        self.layout = observation_layout(run, obs.tasks.shape[2])
        n_bees = obs.bee.shape[1]
        self.records = self.layout.records(n_bees)
        self.records["bee"] = np.arange(n_bees)

    def fill(self, obs: Observation, step: int, rows: np.ndarray, cols: np.ndarray,
             orphans_step: int) -> None:
        """This step's observations, every bee's: `rows`, `cols` are the bees' cells."""
        r, b = self.records, self.index
        r["step"], r["orphans_step"], r["resend"] = step, orphans_step, False
        r["row"], r["col"] = rows, cols
        r["bee_state"] = obs.bee[b]
        r["task_ids"] = obs.task_ids[b]
        r["tasks"] = obs.tasks[b].reshape(len(r), -1)
        r["task_mask"] = obs.task_mask[b]
        r["action_mask"] = obs.action_mask[b]

    def signed(self, bee: int, key: bytes, resend: bool = False) -> bytes:
        """Bee `bee`'s observation of the last fill, signed with `key`."""
        self.records["resend"][bee] = resend
        return self.layout.signed(self.records[bee], key)


def action_layout(run: str) -> Layout:
    """The bytes of a run's BeeAction (every bee's has the same layout)."""
    template = BeeAction(run=run, mac=array.array("B", bytes(MAC_BYTES)))
    return Layout(BeeAction, template)


def action_reader(run: str) -> Reader:
    """Reads the actions of run `run` in place, and any other bytes the slow way."""
    return Reader(BeeAction, action_layout(run))


def observation_reader(run: str, max_tasks: int) -> Reader:
    """Reads the observations of run `run` in place (the config's sizes, `ended` empty), and
    any other bytes the slow way."""
    return Reader(BeeObservation, observation_layout(run, max_tasks))


def observation_from_msg(msg: Any, max_tasks: int,
                         orphans: tuple[np.ndarray, np.ndarray, np.ndarray]) -> Observation:
    """One bee's observation as a (1, 1, ...) batch, the shape every policy takes, with the
    orphan list as this bee sees it (`bee_sim.core.views.orphan_view`: ids, features, mask).
    `msg` is a BeeObservation or the same read in place from its bytes (bee_sim.ros.wire).

    Raises ValueError if the arrays do not have the sizes the config promises. This runs in
    every agent at every step, so each array is converted exactly once.
    """
    K = max_tasks
    n_bee, n_flower = len(BeeFeature), len(FlowerFeature)

    def arr(field: str, src, dst, shape: tuple[int, ...]) -> np.ndarray:
        data = getattr(msg, field)
        if not isinstance(data, np.ndarray):  # a message's array.array, not a Wire's array
            data = np.frombuffer(data, dtype=src)
        if data.size != math.prod(shape):
            raise ValueError(f"observation.{field} has {data.size} values, expected "
                             f"{math.prod(shape)}")
        return data.astype(dst).reshape(shape)  # astype copies: the message may be reused

    orphan_ids, orphan_feats, orphan_mask = orphans
    return Observation(
        bee=arr("bee_state", np.float32, np.float32, (1, 1, n_bee)),
        tasks=arr("tasks", np.float32, np.float32, (1, 1, K, n_flower)),
        task_mask=arr("task_mask", np.uint8, np.int8, (1, 1, K)),
        orphans=orphan_feats[None, None], orphan_mask=orphan_mask[None, None],
        action_mask=arr("action_mask", np.uint8, np.int8, (1, 1, n_actions(K))),
        task_ids=arr("task_ids", np.int32, np.int64, (1, 1, K)),
        orphan_ids=orphan_ids[None])


# ---------------------------------------------------------------- need to know

def brief_msg(scenario: Scenario, cfg: Config, policy: str, bee: int) -> BeeBrief:
    """What bee `bee`'s agent needs: the rules, its start and its own task set; no failure
    step, nobody else's data."""
    s = scenario
    return BeeBrief(seed=int(s.seed), bee=bee, grid=s.grid, horizon=s.horizon,
                    row=int(s.bee_row[bee]), col=int(s.bee_col[bee]),
                    tasks=[flower_msg(s, int(j)) for j in np.flatnonzero(s.owner == bee)],
                    config_yaml=yaml.safe_dump(cfg.to_dict()), policy=policy)


def config_from_brief(msg: BeeBrief) -> Config:
    return from_record(yaml.safe_load(msg.config_yaml), "<brief message>")


def orphan_list_msg(scenario: Scenario, orphan_ids: np.ndarray, owner: np.ndarray,
                    step: int) -> OrphanList:
    """The listed orphans (ids >= 0, by slot) with their data and the failed bee each came
    from, stamped with the step from which the list holds."""
    return OrphanList(step=int(step), orphans=[flower_msg(scenario, int(j), int(owner[j]))
                                               for j in orphan_ids if j >= 0])


# ---------------------------------------------------------------- summary

def summary_msg(score: Score, seed: int, policy: str, complete: bool, late: int,
                rejected: int, outcome: str = "complete", foreign: int = 0) -> EpisodeSummary:
    return EpisodeSummary(
        seed=int(seed), steps=score.steps, complete=complete, policy=policy,
        pollen=score.pollen, pollen_available=score.pollen_available,
        efficiency=score.efficiency, flowers=score.flowers, flowers_total=score.flowers_total,
        hd_percent=score.hd_percent, failures=score.failures, failures_lost=score.failures_lost,
        orphans=score.orphans, orphans_adopted=score.orphans_adopted,
        invalid_actions=score.invalid_actions, late_actions=late, rejected_messages=rejected,
        score_json=json.dumps(score.to_dict()), outcome=outcome, foreign_messages=foreign)
