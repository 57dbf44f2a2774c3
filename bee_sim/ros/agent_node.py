"""One bee as one process: `ros2 run bee_sim agent --bee 3`.

The agent hears only its own observation topic and the latched scenario (for the rules and
the policy settings of the run). It answers each step with one action on its own topic and,
when it wants orphans, one claim to the retask node. It exits by itself when the world goes
silent (the observation publisher's liveliness is lost) or never shows up.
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
from rclpy.signals import SignalHandlerOptions

from bee_interfaces.msg import AgentHello, BeeAction, OrphanClaim
from bee_sim.core import HARVEST
from bee_sim.policies import make_policy

from . import topics
from .convert import observation_from_msg, scenario_from_msg
from .node_util import PeerLiveliness, follow_world, run_main


class AgentNode(Node):
    def __init__(self, bee: int, policy: str | None, world_timeout: float,
                 checkpoint: str | None = None):
        super().__init__(f"bee_{bee}")
        self.bee = bee
        self.checkpoint = checkpoint
        self.policy_name = policy
        self.policy = None
        self.cfg = None
        self.world_timeout = world_timeout
        self.last_step = -1
        self.cached: tuple[BeeAction, OrphanClaim | None] | None = None
        self.world = PeerLiveliness()
        self.last_heard = time.monotonic()

        self.pub_action = self.create_publisher(BeeAction, topics.action(bee).name,
                                                topics.action(bee).qos)
        self.pub_claim = self.create_publisher(OrphanClaim, topics.CLAIMS.name, topics.CLAIMS.qos)
        self.pub_hello = self.create_publisher(AgentHello, topics.HELLO.name, topics.HELLO.qos)
        self.create_subscription(topics.SCENARIO.msg_class(), topics.SCENARIO.name,
                                 self.on_scenario, topics.SCENARIO.qos)
        obs = topics.observation(bee)
        self.create_subscription(obs.msg_class(), obs.name, self.on_observation, obs.qos,
                                 event_callbacks=SubscriptionEventCallbacks(
                                     liveliness=self.world.on_change))
        self.hello_timer = self.create_timer(0.5, self.say_hello)

    # ------------------------------------------------------------------ start-up

    def on_scenario(self, msg) -> None:
        if self.policy is not None:
            return
        _, self.cfg = scenario_from_msg(msg)
        name = self.policy_name or msg.policy
        self.policy = make_policy(name, self.cfg, seed=int(msg.seed), checkpoint=self.checkpoint)
        self.policy.reset(int(msg.seed))
        self.policy_name = name
        self.last_heard = time.monotonic()
        self.say_hello()

    def say_hello(self) -> None:
        if self.policy is not None and self.last_step < 0:
            self.pub_hello.publish(AgentHello(role="agent", bee=self.bee, pid=os.getpid(),
                                              host=socket.gethostname(),
                                              policy=self.policy_name))

    # ------------------------------------------------------------------ steps

    def on_observation(self, msg) -> None:
        self.last_heard = time.monotonic()
        if self.policy is None or msg.bee != self.bee or msg.step < self.last_step:
            return
        if msg.step == self.last_step:  # a resend: our answer may have been lost
            if self.cached is not None:
                action, claim = self.cached
                if claim is not None:
                    self.pub_claim.publish(claim)
                self.pub_action.publish(action)
            return
        obs = observation_from_msg(msg, self.cfg.env.max_tasks, self.cfg.env.max_orphans)
        act, scores = self.policy.act(obs)
        a = int(act[0, 0])
        flower = int(obs.task_ids[0, 0, a - HARVEST]) if a >= HARVEST else -1
        claim = None
        if scores is not None:
            wanted = np.flatnonzero(scores[0, 0] > 0)
            wanted = wanted[obs.orphan_ids[0, wanted] >= 0]
            if wanted.size:
                claim = OrphanClaim(step=msg.step, bee=self.bee,
                                    flowers=[int(f) for f in obs.orphan_ids[0, wanted]],
                                    scores=[float(s) for s in scores[0, 0, wanted]])
        action = BeeAction(step=msg.step, bee=self.bee, action=a, flower=flower,
                           claimed=claim is not None)
        if claim is not None:
            self.pub_claim.publish(claim)  # before the action: the world then asks for claims
        self.pub_action.publish(action)
        self.last_step = msg.step
        self.cached = (action, claim)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="agent", description="One bee of the bee_sim service.")
    parser.add_argument("--bee", type=int, required=True, help="the bee this process plays")
    parser.add_argument("--policy", default=None,
                        help="random, greedy, hdrl, ddqn, pg, ... (default: the policy the "
                             "world names)")
    parser.add_argument("--checkpoint", default=None, metavar="PATH",
                        help="weights of a learned policy (default checkpoints/<policy>.pt, "
                             "or .onnx for hdrl and the -onnx policies)")
    parser.add_argument("--world-timeout", type=float, default=5.0,
                        help="exit when the world has been silent this long (s)")
    parser.add_argument("--startup-timeout", type=float, default=60.0,
                        help="exit when no world has appeared after this long (s)")
    args = parser.parse_args(argv)

    def body() -> int:
        rclpy.init(signal_handler_options=SignalHandlerOptions.ALL)
        node = AgentNode(args.bee, args.policy, args.world_timeout, args.checkpoint)
        def world_gone() -> bool:
            silent = time.monotonic() - node.last_heard
            return node.world.gone or (node.last_step >= 0 and silent > args.world_timeout)
        return follow_world(node, f"bee {args.bee}", world_gone,
                            joined=lambda: node.policy is not None,
                            startup_timeout=args.startup_timeout)

    return run_main(body)


if __name__ == "__main__":
    sys.exit(main())
