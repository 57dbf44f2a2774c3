"""Recordings built in process, as a run of the service writes them, for the recording tests.

`record_episode` steps the core the way the world node does (begin_step, claims settled with
resolve_claims, end_step with the winners) and records what the node would publish: the
scenario, per-step observations and StepRecords, failures, the summary. The tests therefore
need no world node; they code against the recorder's API and the contract's topic list, and
set only the message fields the recording layer reads.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from bee_interfaces.msg import FailureEvent, StepRecord
from bee_sim.core import CAUSES, World, generate
from bee_sim.core.claims import resolve_claims
from bee_sim.policies import make_policy
from bee_sim.ros import topics
from bee_sim.ros.bag import mcap_name
from bee_sim.ros.convert import scenario_to_msg, summary_msg
from bee_sim.ros.recording import Recorder

SEED = 2          # tiny + greedy: two failures, seven adoptions
T0 = 1_700_000_000_000_000_000
DT = 1_000_000    # 1 ms per step
CHUNK = 2 * 1024   # small chunks: a tiny episode spans several
ROOT = Path(__file__).resolve().parents[1]


def _observation(bee: int, step: int):
    """A bee's observation message with its step and bee set: what the recording tests need
    of it (its other fields are the world node's business, not the recorder's)."""
    msg = topics.observation(bee).msg_class()()
    msg.step, msg.bee = step, bee
    return msg


def record_episode(path: Path, cfg, seed: int = SEED, lose: dict[int, int] | None = None,
                   chunk_size: int = CHUNK,
                   on_step: Callable[[int], None] | None = None) -> tuple[Counter, object]:
    """Write a greedy episode as the world node would; returns (messages per topic, Score).

    `lose` {step: bee} fails that bee's agent as "lost" before the step, as the world does
    with an agent that went silent. `on_step(t)` runs after step t's StepRecord is written
    (a child process reports its progress with it, to be killed mid-run).
    """
    lose = lose or {}
    scenario = generate(cfg, seed)
    policy = make_policy("greedy", cfg, seed)
    policy.reset(seed)
    world = World(cfg, [scenario])
    counts: Counter = Counter()
    with Recorder(path, topics.all_topics(world.N), chunk_size=chunk_size) as rec:
        def write(topic: str, msg, stamp: int) -> None:
            rec.write(topic, msg, stamp)
            counts[topic] += 1

        def failures(alive_before: np.ndarray, stamp: int) -> None:
            for i in np.flatnonzero(alive_before & ~world.alive[0]):
                orphaned = [int(j) for j in np.flatnonzero((world.owner[0] == i)
                                                           & ~world.harvested[0])]
                write(topics.FAILURES.name, FailureEvent(step=world.t, bee=int(i),
                                                         cause=CAUSES[world.cause[0, i]],
                                                         orphaned=orphaned), stamp)

        write(topics.SCENARIO.name, scenario_to_msg(scenario, cfg, "greedy"), T0)
        failures(np.ones(world.N, bool), T0)
        while world.t < world.horizon:
            t = world.t
            stamp = T0 + (t + 1) * DT
            if t in lose:
                before = world.alive[0].copy()
                world.lose(0, [lose[t]])
                failures(before, stamp)
            for i in np.flatnonzero(world.alive[0]):
                write(topics.observation(int(i)).name, _observation(int(i), t), stamp)
            act, claims = policy.act(world.obs)
            before = world.alive[0].copy()
            pending = world.begin_step(act)
            winners = None
            if claims is not None and world.obs.orphan_mask.any():
                winners = resolve_claims(np.asarray(claims, np.float64), *world.claim_context(),
                                         cfg.retask.adopt_threshold)
            slots = world.obs.orphan_ids[0].copy()
            res = world.end_step(pending, winners=winners)
            won = [] if winners is None else np.flatnonzero(winners[0] >= 0)
            write(topics.STEPS.name, StepRecord(
                step=t, actions=np.where(pending.acted[0], act[0], 0).astype(int).tolist(),
                acted=pending.acted[0].tolist(),
                adopted_flowers=[int(slots[o]) for o in won],
                adopted_bees=[int(winners[0, o]) for o in won],
                rewards=res.reward[0].astype(float).tolist()), stamp)
            failures(before, stamp)
            if on_step is not None:
                on_step(t)
        score = world.score(0)
        write(topics.SUMMARY.name, summary_msg(score, seed, "greedy", True, 0, 0),
              T0 + (world.horizon + 1) * DT)
    return counts, score



def mcap_file(bag: Path) -> Path:
    """The MCAP file of a bag the recorder wrote."""
    return bag / mcap_name(bag)


def chunk_indexes(path: Path) -> list:
    """The chunk index of a whole MCAP file, from its summary."""
    with open(path, "rb") as f:
        return list(make_reader(f).get_summary().chunk_indexes)


def mid_chunk(index) -> int:
    return index.chunk_start_offset + index.chunk_length // 2


def sequence(rec) -> list[tuple[str, int]]:
    return [(topic, stamp) for topic, _, stamp in rec.raw_messages()]


def step_numbers(rec) -> list[int]:
    return [int(m.step) for _, m, _ in rec.messages([topics.STEPS.name])]
