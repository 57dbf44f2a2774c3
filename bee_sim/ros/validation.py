"""What the world hears, checked before anything is applied.

Every message is recorded as heard. An action that breaks the protocol (a spoofed bee id, a
future step, a failed bee, an action out of range, a harvest of another slot's flower) is
rejected: counted in the summary's `rejected_messages`, logged once per kind and bee, never
applied. An answer to a past step is only late. Claims, assignments and hellos that do not fit
the step are dropped without counting: the retask node and the handshake never rely on them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

from bee_sim.core import HARVEST, World

from . import topics
from .peers import Peers
from .record_hook import RecordHook


class Rejection(NamedTuple):
    kind: str      # e.g. "a spoofed action": what the log line calls it
    detail: str


LATE = Rejection("a late answer", "that step already counted it as late")  # dropped, not counted


class Rejections:
    """`reject(bee, kind, detail)` counts a message that is never applied and logs each kind
    once per bee (with `warn`, e.g. the node logger's `warning`); `count` is the total."""

    def __init__(self, warn: Callable[[str], Any]):
        self.warn = warn
        self.count = 0
        self._logged: set[tuple[int, str]] = set()

    def __call__(self, bee: int, kind: str, detail: str) -> None:
        self.count += 1
        if (bee, kind) not in self._logged:
            self._logged.add((bee, kind))
            self.warn(f"rejected {kind} on bee {bee}'s topic: {detail} "
                      f"(further ones are counted, not logged)")


def check_action(world: World, step: int, bee: int, msg: Any) -> Rejection | None:
    """None if the BeeAction heard on bee's topic may be applied at `step`; LATE for an answer
    to a past step; otherwise why it is rejected."""
    if msg.bee != bee:
        return Rejection("a spoofed action", f"it says it is bee {msg.bee}")
    if msg.step < step:
        return LATE
    if msg.step > step:
        return Rejection("a stale action", f"step {msg.step}, now {step}")
    if not world.alive[0, bee]:
        return Rejection("an action of a failed bee", "the bee has failed")
    a = int(msg.action)
    if not 0 <= a < world.n_actions:
        return Rejection("a malformed action", f"action {a} is not one of 0..{world.n_actions - 1}")
    if a >= HARVEST and int(world.obs.task_ids[0, bee, a - HARVEST]) != msg.flower:
        return Rejection("a harvest of a flower not its own",
                         f"flower {msg.flower} is not in task slot {a - HARVEST}")
    return None


def claim_fits(world: World, step: int, msg: Any) -> bool:
    """An OrphanClaim of this step, from a bee of the world, with a score per flower."""
    return msg.step == step and 0 <= msg.bee < world.N and len(msg.flowers) == len(msg.scores)


def assignment_fits(step: int, msg: Any) -> bool:
    """An OrphanAssignment of this step with a bee per flower (what it assigns is checked
    when it is settled: bee_sim.ros.settlement)."""
    return msg.step == step and len(msg.flowers) == len(msg.bees)


class Inbox:
    """This step's checked messages: the first valid action of each bee, the claims (kept in
    case the retask node is silent), the retask node's assignment; and the hellos."""

    def __init__(self, world: World, peers: Peers, record: RecordHook, reject: Rejections):
        self.world, self.peers, self.record, self.reject = world, peers, record, reject
        self.step = -1
        self.actions: dict[int, tuple[int, bool]] = {}  # bee -> (action, claimed)
        self.claims: dict[int, Any] = {}                # bee -> its OrphanClaim
        self.assignment: Any | None = None

    def open_step(self, step: int) -> None:
        """Listen for `step`: forget what the previous step heard."""
        self.step = step
        self.actions, self.assignment, self.claims = {}, None, {}

    def on_action(self, bee: int, msg: Any) -> None:
        self.record(topics.action(bee).name, msg)
        problem = check_action(self.world, self.step, bee, msg)
        if problem is LATE:
            return
        if problem is not None:
            self.reject(bee, problem.kind, problem.detail)
            return
        if bee not in self.actions:
            self.actions[bee] = (int(msg.action), bool(msg.claimed))
            self.peers.answered(bee)

    def on_claim(self, msg: Any) -> None:
        """Claims are the retask node's to settle; the world keeps this step's in case it is
        silent, and then settles them itself with the same rule."""
        self.record(topics.CLAIMS.name, msg)
        if claim_fits(self.world, self.step, msg):
            self.claims[int(msg.bee)] = msg

    def on_assignment(self, msg: Any) -> None:
        self.record(topics.ASSIGNMENTS.name, msg)
        if assignment_fits(self.step, msg):
            self.assignment = msg

    def on_hello(self, msg: Any) -> None:
        self.record(topics.HELLO.name, msg)
        if msg.role == "retask":
            self.peers.greet_retask()
        elif msg.role == "agent" and msg.bee < self.world.N:
            self.peers.greet_agent(int(msg.bee))

    def on_orphans(self, msg: Any) -> None:
        """The retask node's orphan list: recorded, nothing else (the world keeps its own)."""
        self.record(topics.ORPHANS.name, msg)
