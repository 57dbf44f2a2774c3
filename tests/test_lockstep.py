"""The world's lockstep: its real-time schedule (`--rate`), where the bees always get a whole
period from the moment their observations go out, however long the world's own work took; and
its start, which waits for every hello and for each bee's topics to be matched."""

from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor

from bee_sim.ros.lockstep import Lockstep, when_late
from bee_sim.ros.peers import Peers

PERIOD = 0.02   # --rate 50


@pytest.fixture
def executor():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=117)
    ex = EventsExecutor(context=ctx)
    yield ex
    ex.shutdown()
    rclpy.shutdown(context=ctx)


def wait(executor, tick: float) -> tuple[float, float, float, float]:
    """-> (before the call, deadline, next tick, after the call)."""
    before = time.monotonic()
    deadline, nxt = Lockstep.wait_for_tick(executor, tick, PERIOD)
    return before, deadline, nxt, time.monotonic()


def test_a_step_ahead_of_its_tick_waits_for_it_and_keeps_the_phase(executor):
    tick = time.monotonic() + 0.01
    _, deadline, nxt, after = wait(executor, tick)
    assert after >= tick, "the observations must not go out before the tick"
    assert tick + PERIOD <= deadline <= after + PERIOD
    assert nxt == tick + PERIOD


def test_a_step_the_world_starts_late_still_gives_the_bees_a_whole_period(executor):
    """Settling claims can take most of a period; the next step's bees must not pay for it
    (they did: its deadline was the tick, already gone, and every bee was late)."""
    tick = time.monotonic() - 0.015       # the world is 15 ms into the next period
    before, deadline, nxt, after = wait(executor, tick)
    assert before + PERIOD <= deadline <= after + PERIOD, "a whole period from sending"
    assert nxt == tick + PERIOD, "the ticks keep their phase, to catch up"


def test_a_world_a_whole_period_behind_restarts_the_ticks_from_now(executor):
    tick = time.monotonic() - 3 * PERIOD
    before, deadline, nxt, after = wait(executor, tick)
    assert before + PERIOD <= deadline <= after + PERIOD
    assert nxt == deadline


def test_every_hello_does_not_start_the_episode_while_a_bees_topics_are_unmatched(executor):
    """DDS matches each pair of endpoints on its own: an agent heard on the hello topic may
    not be matched on its observations yet, and an observation sent then is lost."""
    peers = Peers(2, lost_timeout=3.0)
    peers.greet_agent(0)
    peers.greet_agent(1)
    peers.greet_retask([0, 1])
    assert peers.ready
    unmatched = [1]
    with pytest.raises(TimeoutError, match=r"^bees \[1\]: their agents said hello, but the "
                                           r"world's observation and action topics are not "
                                           r"matched to them after 0 s$"):
        peers.wait(executor, 0.3, "", relatch=lambda: None, unmatched=lambda: unmatched)
    unmatched.clear()   # matched now: the episode starts at once
    start = time.monotonic()
    peers.wait(executor, 5.0, "", relatch=lambda: None, unmatched=lambda: unmatched)
    assert time.monotonic() - start < 1.0


def test_the_summary_line_says_at_which_steps_actions_were_late():
    assert when_late([]) == ""
    assert when_late([(361, 2)]) == " (at step 361)"
    assert when_late([(362, 4), (361, 2), (361, 5)]) == " (at steps 361, 362)"
    many = [(t, 0) for t in range(10, 20)]
    assert when_late(many, most=3) == " (at steps 10, 11, 12 and 7 more)"
