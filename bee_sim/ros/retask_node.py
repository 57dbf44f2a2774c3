"""The retask node: keeps the shared orphan list and settles who adopts each orphan.

Failure events add orphans; each step that has claims, the world sends a claim window (the
orphan list of the step, the bees that may adopt, the bees that claimed). The node waits for
those bees' claims (or a short timeout), settles them with the core's `resolve_claims` (best
score wins, ties to the lower id), and answers with the assignment, so no orphan is adopted
twice. `ros2 run bee_sim retask`.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import time

import numpy as np
import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from bee_interfaces.msg import AgentHello, OrphanAssignment, OrphanList
from bee_sim.core.claims import adoptions, resolve_claims, scores_by_slot

from . import topics
from .convert import flower_msg, scenario_from_msg
from .node_util import PeerLiveliness, follow_world, run_main


class RetaskNode(Node):
    def __init__(self, claim_timeout: float):
        super().__init__("retask")
        self.claim_timeout = claim_timeout
        self.scenario = None
        self.cfg = None
        self.orphans: dict[int, int] = {}          # flower -> the failed bee it came from
        self.claims: dict[int, dict[int, tuple[list[int], list[float]]]] = {}
        self.window = None                         # the open claim window, if any
        self.window_deadline = 0.0
        self.started = False
        self.world_last_seen = time.monotonic()
        self.pub_orphans = self.create_publisher(OrphanList, topics.ORPHANS.name,
                                                 topics.ORPHANS.qos)
        self.pub_assign = self.create_publisher(OrphanAssignment, topics.ASSIGNMENTS.name,
                                                topics.ASSIGNMENTS.qos)
        self.pub_hello = self.create_publisher(AgentHello, topics.HELLO.name, topics.HELLO.qos)
        for topic, callback in ((topics.SCENARIO, self.on_scenario),
                                (topics.FAILURES, self.on_failure),
                                (topics.CLAIMS, self.on_claim),
                                (topics.CLAIM_WINDOW, self.on_window)):
            self.create_subscription(topic.msg_class(), topic.name, callback, topic.qos)
        self.world = PeerLiveliness()  # on the world's step publisher
        self.create_subscription(topics.STEPS.msg_class(), topics.STEPS.name, self.on_step,
                                 topics.STEPS.qos, event_callbacks=SubscriptionEventCallbacks(
                                     liveliness=self.world.on_change))
        self.create_timer(0.5, self.say_hello)

    def on_scenario(self, msg) -> None:
        if self.scenario is None:
            self.scenario, self.cfg = scenario_from_msg(msg)
            self.say_hello()

    def say_hello(self) -> None:
        if self.scenario is not None and not self.started:
            self.pub_hello.publish(AgentHello(role="retask", bee=0, pid=os.getpid(),
                                              host=socket.gethostname(), policy=""))

    def on_step(self, msg) -> None:
        self.started = True
        self.world_last_seen = time.monotonic()

    # ------------------------------------------------------------------ orphan list

    def on_failure(self, msg) -> None:
        for flower in msg.orphaned:
            self.orphans[int(flower)] = int(msg.bee)
        self.publish_orphans(msg.step)

    def publish_orphans(self, step: int) -> None:
        if self.scenario is None:
            return
        flowers = [flower_msg(self.scenario, j, owner) for j, owner in sorted(self.orphans.items())]
        self.pub_orphans.publish(OrphanList(step=int(step), orphans=flowers))

    # ------------------------------------------------------------------ claims

    def on_claim(self, msg) -> None:
        if len(msg.flowers) != len(msg.scores):
            return  # malformed: never counted as a claim
        self.claims.setdefault(int(msg.step), {})[int(msg.bee)] = (list(msg.flowers),
                                                                   list(msg.scores))
        self.try_settle()

    def on_window(self, msg) -> None:
        self.world_last_seen = time.monotonic()
        self.window = msg
        self.window_deadline = time.monotonic() + self.claim_timeout
        # the world's list is the authoritative one for this step
        listed = {int(f) for f in msg.orphans if f >= 0}
        self.orphans = {f: self.orphans.get(f, -1) for f in listed}
        self.try_settle()

    def try_settle(self, force: bool = False) -> None:
        w = self.window
        if w is None or self.cfg is None:
            return
        got = self.claims.get(int(w.step), {})
        missing = [int(b) for b in w.claimers if int(b) not in got]
        if missing and not force:
            return
        if missing:
            self.get_logger().warning(f"step {w.step}: no claim from bees {missing} within "
                                      f"{self.claim_timeout} s; settling without them")
        n_bees = self.scenario.n_bees
        orphan_ids = np.asarray(w.orphans, dtype=np.int64)  # by slot, -1 where empty
        scores = scores_by_slot(orphan_ids, n_bees,
                                ((bee, flowers, values) for bee, (flowers, values) in got.items()))
        active = np.zeros(n_bees, dtype=bool)
        active[[int(b) for b in w.active if int(b) < n_bees]] = True
        winners = resolve_claims(scores, active, orphan_ids >= 0, self.cfg.retask.adopt_threshold)
        won = adoptions(orphan_ids, winners)
        self.pub_assign.publish(OrphanAssignment(step=w.step, flowers=[f for f, _ in won],
                                                 bees=[b for _, b in won]))
        for flower, _ in won:
            self.orphans.pop(flower, None)
        if won:
            self.publish_orphans(w.step + 1)
        self.claims = {s: c for s, c in self.claims.items() if s > w.step}
        self.window = None

    def tick(self) -> None:
        if self.window is not None and time.monotonic() > self.window_deadline:
            self.try_settle(force=True)  # a claimer went silent: settle what we have


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="retask", description="The bee_sim retask node.")
    parser.add_argument("--claim-timeout", type=float, default=0.5,
                        help="how long to wait for a claimer's claim (s)")
    parser.add_argument("--world-timeout", type=float, default=5.0,
                        help="exit when the world has been silent this long (s)")
    parser.add_argument("--startup-timeout", type=float, default=60.0)
    args = parser.parse_args(argv)

    def body() -> int:
        rclpy.init()
        node = RetaskNode(args.claim_timeout)
        def world_gone() -> bool:
            silent = time.monotonic() - node.world_last_seen
            return node.world.gone or (node.started and silent > args.world_timeout)
        return follow_world(node, "retask", world_gone, joined=lambda: node.scenario is not None,
                            startup_timeout=args.startup_timeout, on_tick=node.tick)

    return run_main(body)


if __name__ == "__main__":
    sys.exit(main())
