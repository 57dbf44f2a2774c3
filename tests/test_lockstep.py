"""The real-time schedule of the world's lockstep (`--rate`): the bees always get a whole
period from the moment their observations go out, however long the world's own work took."""

from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor

from bee_sim.ros.lockstep import Lockstep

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
