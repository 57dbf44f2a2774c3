"""What the world hears, checked before anything is applied.

A message of another run (another world in the same domain) is ignored and counted in the
summary's `foreign_messages`. Every other message is recorded as heard, then checked: one whose
MAC is not its sender's (bee_sim.ros.auth), or that breaks the protocol (a spoofed bee id, a
future step, a failed bee, an action out of range, a harvest of another slot's flower, a claim
longer than the orphan list or of a bee that may not claim) is rejected: counted in the
summary's `rejected_messages`, logged once per kind and bee, never applied. An answer to a past
step is only late.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

from bee_sim.core import HARVEST, World

from . import topics
from .auth import Credentials, verify

if TYPE_CHECKING:  # the world's Inbox only: an agent process need not import the recorder
    from .peers import Peers
    from .record_hook import RecordHook


class Rejection(NamedTuple):
    kind: str      # e.g. "a spoofed action": what the log line calls it
    detail: str


LATE = Rejection("a late answer", "that step already counted it as late")  # dropped, not counted


class Rejections:
    """`reject(bee, kind, detail)` counts a message that is never applied and logs each kind
    once per bee (with `warn`, e.g. the node logger's `warning`); `count` is the total, and
    `foreign` the messages of other runs, ignored."""

    def __init__(self, warn: Callable[[str], Any], where: str = "on bee {bee}'s topic",
                 other: str = "from the retask node"):
        self.warn, self.where, self.other = warn, where, other
        self.count = 0
        self.foreign = 0
        self._logged: set[tuple[int, str]] = set()

    def __call__(self, bee: int, kind: str, detail: str) -> None:
        self.count += 1
        if (bee, kind) not in self._logged:
            self._logged.add((bee, kind))
            where = self.where.format(bee=bee) if bee >= 0 else self.other
            self.warn(f"rejected {kind} {where}: {detail} "
                      f"(further ones are counted, not logged)")


class Gate:
    """The first check of every message a process of a run hears: is it of this run, and is
    its MAC its sender's? Messages of other runs are counted in `reject.foreign`; a bad MAC
    is a rejection."""

    def __init__(self, credentials: Credentials, reject: Rejections):
        self.credentials, self.reject = credentials, reject

    def ours(self, msg: Any) -> bool:
        if msg.run == self.credentials.run:
            return True
        self.reject.foreign += 1
        return False

    def signed(self, msg: Any, key: bytes, bee: int, what: str) -> bool:
        if verify(msg, key):
            return True
        self.reject(bee, f"an unauthenticated {what}", "its MAC is not the sender's key's"
                    if len(msg.mac) else "it carries no MAC")
        return False

    def bee_key(self, bee: int) -> bytes:
        keys = self.credentials.bee_keys
        return keys[bee] if 0 <= bee < len(keys) else b""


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


def check_claim(n_bees: int, max_orphans: int, msg: Any) -> Rejection | None:
    """None if the OrphanClaim is well formed: a bee of the run, a score per flower, no more
    flowers than the orphan list holds, none twice (whether the bee may claim at this step is
    the claim window's to say)."""
    if not 0 <= msg.bee < n_bees:
        return Rejection("a claim of no bee", f"bee {msg.bee}")
    if len(msg.flowers) != len(msg.scores):
        return Rejection("a malformed claim", f"{len(msg.flowers)} flowers, "
                                              f"{len(msg.scores)} scores")
    if len(msg.flowers) > max_orphans or len(set(msg.flowers)) != len(msg.flowers):
        return Rejection("an oversized claim", f"{len(msg.flowers)} flowers for an orphan "
                                               f"list of {max_orphans}")
    return None


class Inbox:
    """This step's checked messages: the first valid action of each bee, the claims (kept in
    case the retask node is silent), the retask node's assignment; and the hellos. It also
    keeps what the agents and the retask node say they rejected."""

    def __init__(self, world: World, peers: Peers, record: RecordHook, reject: Rejections,
                 credentials: Credentials):
        self.world, self.peers, self.record, self.reject = world, peers, record, reject
        self.gate = Gate(credentials, reject)
        self.step = -1
        self.actions: dict[int, tuple[int, bool]] = {}  # bee -> (action, claimed)
        self.claims: dict[int, Any] = {}                # bee -> its OrphanClaim
        self.assignment: Any | None = None
        self.rejected_by_agents = [0] * world.N         # as each agent last reported
        self.rejected_by_retask = 0

    def open_step(self, step: int) -> None:
        """Listen for `step`: forget what the previous step heard."""
        self.step = step
        self.actions, self.assignment, self.claims = {}, None, {}

    def on_action(self, bee: int, msg: Any | None) -> None:
        """`msg` as bee_sim.ros.wire.Reader read it: None for bytes that are no BeeAction."""
        gate = self.gate
        if msg is None:
            self.reject(bee, "a malformed action", "its bytes are not a BeeAction")
            return
        if not gate.ours(msg):
            return
        self.record(topics.action(bee).name, msg)
        if not gate.signed(msg, gate.bee_key(bee), bee, "action"):
            return
        problem = check_action(self.world, self.step, bee, msg)
        if problem is LATE:
            return
        if problem is not None:
            self.reject(bee, problem.kind, problem.detail)
            return
        self.rejected_by_agents[bee] = max(self.rejected_by_agents[bee], int(msg.rejected))
        if bee not in self.actions:
            self.actions[bee] = (int(msg.action), bool(msg.claimed))
            self.peers.answered(bee)

    def on_claim(self, msg: Any) -> None:
        """Claims are the retask node's to settle; the world keeps this step's in case it is
        silent, and then settles them itself with the same rule."""
        gate, w = self.gate, self.world
        if not gate.ours(msg):
            return
        bee = int(msg.bee)
        problem = check_claim(w.N, w.O, msg)
        if problem is not None:  # not recorded: an oversized claim would bloat the file
            self.reject(bee, problem.kind, problem.detail)
            return
        self.record(topics.CLAIMS.name, msg)
        signed = gate.signed(msg, gate.bee_key(bee), bee, "claim")
        if signed and msg.step == self.step and msg.flowers:  # not an empty start-up claim
            self.claims[bee] = msg

    def on_assignment(self, msg: Any) -> None:
        """The retask node's answer for this step; an assignment of a past step is its report
        of what it has rejected so far (it sends one when the count changes)."""
        gate = self.gate
        if not gate.ours(msg):
            return
        if len(msg.flowers) != len(msg.bees) or len(msg.flowers) > self.world.O:
            self.reject(-1, "a malformed assignment", f"{len(msg.flowers)} flowers, "
                                                      f"{len(msg.bees)} bees")
            return
        self.record(topics.ASSIGNMENTS.name, msg)
        if gate.signed(msg, gate.credentials.retask_key, -1, "assignment"):
            self.rejected_by_retask = max(self.rejected_by_retask, int(msg.rejected))
            if msg.step == self.step:
                self.assignment = msg

    def on_hello(self, msg: Any) -> None:
        gate = self.gate
        if not gate.ours(msg):
            return
        self.record(topics.HELLO.name, msg)
        bee = int(msg.bee)
        if msg.role == "retask" and gate.signed(msg, gate.credentials.retask_key, -1, "hello"):
            self.peers.greet_retask([int(b) for b in msg.hears if b < self.world.N])
        elif (msg.role == "agent" and bee < self.world.N
              and gate.signed(msg, gate.bee_key(bee), bee, "hello")):
            self.peers.greet_agent(bee)

    @property
    def rejected_elsewhere(self) -> int:
        """What the agents and the retask node rejected, as they last said."""
        return sum(self.rejected_by_agents) + self.rejected_by_retask
