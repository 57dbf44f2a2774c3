"""Who the world is playing with: the start-up handshake, and whether each agent is still there.

The world starts the episode once every agent and the retask node have said hello (a matched
subscription is not yet a ready one). During the episode an agent counts as lost when it has
not answered for `lost_timeout`, or sooner when its process is known to have exited (the world
started it) and it has been silent for longer than the liveliness lease. A paused agent (its
liveliness lapses too) is not lost before `lost_timeout`: if it comes back by then it carries on.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from . import topics
from .node_util import PeerLiveliness, spin_until


class Peers:
    """The hellos heard so far, and each agent's liveliness and time of its last answer."""

    def __init__(self, n_bees: int, lost_timeout: float,
                 exited: Callable[[int], bool] = lambda bee: False):
        self.n_bees = n_bees
        self.lost_timeout = lost_timeout
        self.exited = exited
        # grace 0: `is_lost` does the waiting, against the time of the last answer
        self.liveliness = [PeerLiveliness(grace=0.0) for _ in range(n_bees)]
        self.hello_agents: set[int] = set()
        self.hello_retask = False
        self.retask_hears: set[int] = set()  # the bees whose claims the retask node hears
        self.last_answer = np.full(n_bees, np.inf)  # monotonic time of each bee's last answer

    # ------------------------------------------------------------------ start-up

    def greet_agent(self, bee: int) -> None:
        self.hello_agents.add(bee)

    def greet_retask(self, hears: list[int]) -> None:
        self.hello_retask = True
        self.retask_hears = set(hears)

    @property
    def ready(self) -> bool:
        return (len(self.hello_agents) == self.n_bees and self.hello_retask
                and len(self.retask_hears) == self.n_bees)

    def wait(self, executor, timeout: float, hint: str, relatch: Callable[[], None],
             unmatched: Callable[[], list[int]] = list) -> None:
        """Spin until every peer has said hello and no bee is `unmatched()` (DDS matches each
        pair of endpoints on its own: an agent heard on one topic may not be on its
        observations yet); `relatch()` every second for peers that joined before discovery.
        Raises TimeoutError naming who is missing, and `hint`."""
        last = time.monotonic()

        def keep_latching() -> None:
            nonlocal last
            if time.monotonic() - last > 1.0:
                relatch()
                last = time.monotonic()

        if not spin_until(executor, lambda: self.ready and not unmatched(), timeout,
                          on_tick=keep_latching):
            missing = sorted(set(range(self.n_bees)) - self.hello_agents)
            deaf = sorted(set(range(self.n_bees)) - self.retask_hears)
            who = ([f"agents {missing}"] if missing else []) + \
                ([] if self.hello_retask else ["the retask node"])
            parts = ([f"no hello from {' and '.join(who)}"] if who else []) + \
                ([f"the retask node hears no claims from bees {deaf}"]
                 if self.hello_retask and deaf else [])
            if not parts:
                unheard = (f"bees {unmatched()}: their agents said hello, but the world's "
                           "observation and action topics are not matched to them")
                parts = [unheard]
            raise TimeoutError(f"{'; '.join(parts)} after {timeout:.0f} s{hint}")

    # ------------------------------------------------------------------ the episode

    def start_clock(self) -> None:
        """The episode starts: every agent counts as having just answered."""
        self.last_answer[:] = time.monotonic()

    def answered(self, bee: int) -> None:
        self.last_answer[bee] = time.monotonic()

    def is_lost(self, bee: int) -> bool:
        """Silent for lost_timeout, or silent for longer than the liveliness lease with its
        process gone (a lapsed lease alone may be a busy machine or a paused process)."""
        silent = time.monotonic() - self.last_answer[bee]
        if silent > self.lost_timeout:
            return True
        lease = topics.LEASE.nanoseconds / 1e9
        return silent > 1.5 * lease and self.liveliness[bee].gone and self.exited(bee)
