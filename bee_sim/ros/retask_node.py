"""The retask node: settles who adopts each orphan. `ros2 run bee_sim retask`.

Each step that has claims, the world sends a claim window (the orphan list of the step, the
bees that may adopt, the bees that claimed). The node waits for those bees' claims (or a short
timeout), settles them with the core's `resolve_claims` (best score wins, ties to the lower id),
and answers with the assignment, so no orphan is adopted twice.

It trusts nothing it hears: a window must carry the retask node's MAC, a claim its bee's; a
claim must fit the orphan list and come from a bee the window names. Anything else is rejected
and counted, and the count goes back to the world in each assignment.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import time
from typing import Any

import numpy as np
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from bee_interfaces.msg import AgentHello, OrphanAssignment
from bee_sim.core.claims import adoptions, resolve_claims, scores_by_slot

from . import topics
from .auth import (
    Credentials,
    CredentialsError,
    Signer,
    add_credential_arguments,
    load_credentials,
)
from .convert import scenario_from_msg
from .node_util import PeerLiveliness, follow_world, init_ros, run_main, split_ros_args
from .validation import Gate, Rejections, check_claim

CLAIM_STEPS_AHEAD = 2  # claims are kept for the open step and the next ones, no further
STEPS_READ_S = 0.1    # how often the world's step records are read


class RetaskNode(Node):
    def __init__(self, credentials: Credentials, claim_timeout: float):
        super().__init__("retask")
        self.claim_timeout = claim_timeout
        self.sign = Signer(credentials)
        self.rejections = Rejections(self.get_logger().warning, where="from bee {bee}",
                                     other="from the world")
        self.gate = Gate(credentials, self.rejections)
        self.n_bees = 0
        self.max_orphans = 0
        self.threshold = 0.0
        self.claims: dict[int, dict[int, tuple[list[int], list[float]]]] = {}
        self.window: Any | None = None             # the open claim window, if any
        self.window_deadline = 0.0
        self.last_step = -1                        # the last step settled here
        self.world_step = -1                       # the last step the world applied
        self.started = False
        self.world_last_seen = time.monotonic()
        self.reported, self.reported_at = 0, 0.0   # the rejection count the world has
        self.hears: set[int] = set()               # bees whose claims reach this node
        self.pub_assign = self.create_publisher(OrphanAssignment, topics.ASSIGNMENTS.relative,
                                                topics.ASSIGNMENTS.qos)
        self.pub_hello = self.create_publisher(AgentHello, topics.HELLO.relative,
                                               topics.HELLO.qos)
        for topic, callback in ((topics.SCENARIO, self.on_scenario),
                                (topics.CLAIMS, self.on_claim),
                                (topics.CLAIM_WINDOW, self.on_window)):
            self.create_subscription(topic.msg_class(), topic.relative, callback, topic.qos)
        self.world = PeerLiveliness()  # on the world's step publisher
        # The world's step records come to a node of their own, read every STEPS_READ_S and
        # when a claim seems ahead of the world, not as each record comes: waking for every
        # step cost this node about an agent's CPU per step (docs/ros.md, "Where a step's time
        # goes"). That node's executor is spun without waiting, for its liveliness events; the
        # records are taken from the reader's history as rclpy's executors take them.
        self.steps_node = Node("retask_steps", context=self.context)
        self.steps_sub = self.steps_node.create_subscription(
            topics.STEPS.msg_class(), topics.STEPS.relative, self.on_step, topics.STEPS.qos,
            event_callbacks=SubscriptionEventCallbacks(liveliness=self.world.on_change))
        self.steps = SingleThreadedExecutor(context=self.context)
        self.steps.add_node(self.steps_node)
        self.steps_read_at = 0.0
        self.create_timer(0.5, self.say_hello)

    def read_steps(self, now: bool = False) -> None:
        """The step records that came since the last read, and any liveliness change, if
        STEPS_READ_S has passed (or `now`); never waits."""
        at = time.monotonic()
        if not now and at - self.steps_read_at < STEPS_READ_S:
            return
        self.steps_read_at = at
        self.steps.spin_once(timeout_sec=0.0)  # a liveliness change (or a record) if one came
        sub = self.steps_sub
        with sub.handle:
            while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                self.on_step(taken[0])

    def destroy_node(self) -> None:
        self.steps.shutdown(timeout_sec=0.0)
        self.steps_node.destroy_node()
        super().destroy_node()

    @property
    def joined(self) -> bool:
        return self.n_bees > 0

    def on_scenario(self, msg) -> None:
        if self.joined or not self.gate.ours(msg):
            return
        if not self.gate.signed(msg, self.gate.credentials.run_key, -1, "scenario"):
            return
        scenario, cfg = scenario_from_msg(msg)
        self.n_bees, self.max_orphans = scenario.n_bees, cfg.env.max_orphans
        self.threshold = cfg.retask.adopt_threshold
        self.say_hello()

    def say_hello(self) -> None:
        if self.joined and not self.started:
            self.pub_hello.publish(self.sign.own(AgentHello(
                role="retask", bee=0, pid=os.getpid(), host=socket.gethostname(), policy="",
                hears=sorted(self.hears))))

    def on_step(self, msg) -> None:
        if self.gate.ours(msg) and self.gate.signed(msg, self.gate.credentials.run_key, -1,
                                                    "step record"):
            self.started = True
            self.world_step = max(self.world_step, int(msg.step))
            self.world_last_seen = time.monotonic()

    # ------------------------------------------------------------------ claims

    def on_claim(self, msg) -> None:
        if not self.joined or not self.gate.ours(msg):
            return
        problem = check_claim(self.n_bees, self.max_orphans, msg)
        bee = int(msg.bee)
        if problem is not None:
            self.rejections(bee, problem.kind, problem.detail)
            return
        if not self.gate.signed(msg, self.gate.bee_key(bee), bee, "claim"):
            return
        if not msg.flowers:  # a claim of nothing: the agent's start-up handshake
            self.hears.add(bee)
            return
        if msg.step > max(self.world_step, self.last_step) + CLAIM_STEPS_AHEAD:
            self.read_steps(now=True)  # the world may be further on than was read
        now = max(self.world_step, self.last_step)
        if msg.step <= now:  # a settled step's claim again (an answer to a resend): only late
            return
        if msg.step > now + CLAIM_STEPS_AHEAD:
            self.rejections(bee, "a claim out of step", f"step {msg.step}, the world is at "
                                                        f"{now + 1}")
            return
        self.claims.setdefault(int(msg.step), {})[bee] = (list(msg.flowers), list(msg.scores))
        self.try_settle()

    def on_window(self, msg) -> None:
        if not self.joined or not self.gate.ours(msg):
            return
        if not self.gate.signed(msg, self.gate.credentials.key, -1, "claim window"):
            return
        if len(msg.orphans) > self.max_orphans or msg.step <= self.last_step:
            self.rejections(-1, "a malformed claim window", f"step {msg.step}, "
                                                            f"{len(msg.orphans)} orphans")
            return
        self.world_last_seen = time.monotonic()
        self.window = msg
        self.window_deadline = time.monotonic() + self.claim_timeout
        self.try_settle()

    def try_settle(self, force: bool = False) -> None:
        w = self.window
        if w is None:
            return
        step = int(w.step)
        claimers = {int(b) for b in w.claimers}
        got = self.claims.get(step, {})
        missing = sorted(claimers - set(got))
        if missing and not force:
            return
        if missing:
            self.get_logger().warning(f"step {step}: no claim from bees {missing} within "
                                      f"{self.claim_timeout} s; settling without them")
        for bee in sorted(set(got) - claimers):  # the window is what may claim
            self.rejections(bee, "a claim the window does not name", f"step {step}")
        orphan_ids = np.asarray(w.orphans, dtype=np.int64)  # by slot, -1 where empty
        heard = ((bee, flowers, values) for bee, (flowers, values) in got.items()
                 if bee in claimers)
        scores = scores_by_slot(orphan_ids, self.n_bees, heard)
        active = np.zeros(self.n_bees, dtype=bool)
        active[[int(b) for b in w.active if int(b) < self.n_bees]] = True
        winners = resolve_claims(scores, active, orphan_ids >= 0, self.threshold)
        won = adoptions(orphan_ids, winners)
        self.pub_assign.publish(self.sign.own(OrphanAssignment(
            step=step, flowers=[f for f, _ in won], bees=[b for _, b in won],
            rejected=self.rejections.count)))
        self.last_step = step
        self.claims = {s: c for s, c in self.claims.items() if s > step}
        self.window = None

    def tick(self) -> None:
        self.read_steps()
        if self.window is not None and time.monotonic() > self.window_deadline:
            self.try_settle(force=True)  # a claimer went silent: settle what we have
        self.report_rejections()

    def report_rejections(self) -> None:
        """A new rejection count goes to the world (for its summary) at most twice a second,
        as an empty assignment of a step it has already applied."""
        now = time.monotonic()
        if (self.rejections.count == self.reported or self.world_step < 0
                or now - self.reported_at < 0.5):
            return
        self.reported, self.reported_at = self.rejections.count, now
        self.pub_assign.publish(self.sign.own(OrphanAssignment(
            step=self.world_step, rejected=self.rejections.count)))


def main(argv: list[str] | None = None) -> int:
    own, ros_args = split_ros_args(list(sys.argv[1:] if argv is None else argv))
    parser = argparse.ArgumentParser(prog="retask", description="The bee_sim retask node.")
    parser.add_argument("--claim-timeout", type=float, default=0.5,
                        help="how long to wait for a claimer's claim (s)")
    parser.add_argument("--world-timeout", type=float, default=5.0,
                        help="exit when the world has been silent this long (s)")
    parser.add_argument("--startup-timeout", type=float, default=60.0)
    add_credential_arguments(parser, "the retask key file, from the world's --key-dir "
                                     "(--no-spawn)")
    args = parser.parse_args(own)

    def body() -> int:
        try:
            creds = load_credentials(args, "retask", ("the retask node", "a retask node"),
                                     "retask.key")
        except CredentialsError as exc:
            print(f"retask: error: {exc}", file=sys.stderr)
            return 2
        init_ros(["retask", *ros_args])
        node = RetaskNode(creds, args.claim_timeout)

        def world_gone() -> bool:
            silent = time.monotonic() - node.world_last_seen
            return node.world.left(silent) or (node.started and silent > args.world_timeout)
        return follow_world(node, "retask", world_gone, joined=lambda: node.joined,
                            startup_timeout=args.startup_timeout, on_tick=node.tick)

    return run_main(body)


if __name__ == "__main__":
    sys.exit(main())
