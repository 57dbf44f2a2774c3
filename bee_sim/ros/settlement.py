"""Who adopts this step's orphans, when bees claimed some.

The world asks the retask node with a ClaimWindow and checks its answer against the core's
context: an assignment of a flower that is not on the orphan list, or to a bee that may not
adopt, is rejected (counted, never applied). While the retask node is silent the world settles
the claims it heard itself, with the same rule (`bee_sim.core.claims.resolve_claims`). Flowers
and orphan slots are mapped by the core's one mapping (`bee_sim.core.claims`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from bee_interfaces.msg import ClaimWindow
from bee_sim.core import World
from bee_sim.core.claims import resolve_claims, scores_by_slot, winners_by_slot

from . import topics
from .auth import Signer
from .node_util import log, spin_until
from .validation import Inbox, Rejections


class ClaimSettlement:
    """`settle(executor, step, claimers)` -> the (1, O) winner per orphan slot of the world's
    observation, NO_WINNER where none."""

    def __init__(self, world: World, inbox: Inbox, publish: Callable[[topics.Topic, Any], None],
                 reject: Rejections, claim_timeout: float, threshold: float, signer: Signer):
        self.world, self.inbox, self.publish, self.reject = world, inbox, publish, reject
        self.signer = signer
        self.claim_timeout, self.threshold = claim_timeout, threshold
        self.retask_silent_logged = False
        self.claimers: set[int] = set()

    def settle(self, executor, step: int, claimers: list[int]) -> np.ndarray:
        """Ask the retask node; whatever it says is checked against the core's context."""
        w = self.world
        self.claimers = set(claimers)
        active, listed = w.claim_context()
        self.publish(topics.CLAIM_WINDOW, self.signer.to_retask(ClaimWindow(
            step=step, orphans=[int(f) for f in w.obs.orphan_ids[0]],
            active=[int(i) for i in np.flatnonzero(active[0])], claimers=claimers)))
        spin_until(executor, lambda: self.inbox.assignment is not None, self.claim_timeout,
                   tick=0.05)  # the answer wakes the executor
        if self.inbox.assignment is None:
            if not self.retask_silent_logged:
                log("world", f"step {step}: no answer from the retask node; the world "
                             f"settles claims itself while it is silent")
                self.retask_silent_logged = True
            return self.settle_here(active, listed)
        return self.checked(self.inbox.assignment, active)

    def checked(self, assignment: Any, active: np.ndarray) -> np.ndarray:
        """The retask node's (flower, bee) pairs as winners; an impossible pair is rejected."""
        n = self.world.N
        pairs = [(int(f), int(b)) for f, b in zip(assignment.flowers, assignment.bees,
                                                   strict=True)]

        def may_adopt(bee: int) -> bool:
            return 0 <= bee < n and bool(active[0, bee])

        winners, unlisted = winners_by_slot(self.world.obs.orphan_ids[0],
                                            [(f, b) for f, b in pairs if may_adopt(b)])
        not_listed = set(unlisted)
        for f, b in pairs:
            if not may_adopt(b) or (f, b) in not_listed:
                self.reject(b, "an impossible assignment", f"flower {f} to bee {b}")
        return winners[None]

    def settle_here(self, active: np.ndarray, listed: np.ndarray) -> np.ndarray:
        """The retask node's rule, applied to the claims the world heard this step."""
        w = self.world
        heard = ((bee, c.flowers, c.scores) for bee, c in self.inbox.claims.items()
                 if bee in self.claimers)
        scores = scores_by_slot(w.obs.orphan_ids[0], w.N, heard)
        return resolve_claims(scores[None], active, listed, self.threshold)
