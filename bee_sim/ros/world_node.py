"""The simulator node: `ros2 run bee_sim world`.

It owns the core `World` and runs one episode in lockstep with one agent process per bee and
the retask node (the protocol: docs/ros.md). The node only wires the parts that do the work:

- `peers`: the start-up handshake, and which agents are lost;
- `validation`: every message heard, checked and recorded; rejections counted;
- `settlement`: the claims, settled by the retask node (or here while it is silent);
- `lockstep`: the steps (observations out, actions in, apply, after);
- `record_hook` and `markers`: the MCAP recording and the grid markers;
- `processes`: the agents and the retask node it spawns (unless `--no-spawn`) and reaps on
  success, on Ctrl-C and on error.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from bee_sim.cliargs import add_config_arguments, config_from_args
from bee_sim.config import Config, ConfigError
from bee_sim.core import World, generate
from bee_sim.policies import make_policy
from bee_sim.render import GifRecorder

from . import topics
from .convert import scenario_to_msg, summary_msg
from .lockstep import Lockstep
from .markers import Markers
from .node_util import log, make_executor, sigterm_as_interrupt
from .peers import Peers
from .processes import Children, ros2_run
from .record_hook import RecordHook
from .settlement import ClaimSettlement
from .validation import Inbox, Rejections


class WorldNode(Node):
    """The world's publishers and subscriptions, wired to the parts of the episode."""

    def __init__(self, world: World, cfg: Config, policy: str, record: Path | None,
                 step_timeout: float, lost_timeout: float, claim_timeout: float):
        super().__init__("world")
        self.world, self.policy = world, policy
        n = world.N
        self.record = RecordHook(record, n)
        self.pubs = {}
        for topic in (topics.SCENARIO, topics.FAILURES, topics.CLAIM_WINDOW, topics.STEPS,
                      topics.SUMMARY, topics.MARKERS, *(topics.observation(i) for i in range(n))):
            self.pubs[topic.name] = self.create_publisher(topic.msg_class(), topic.name, topic.qos)
        self.peers = Peers(n, lost_timeout)
        self.rejections = Rejections(self.get_logger().warning)
        self.inbox = Inbox(world, self.peers, self.record, self.rejections)
        settlement = ClaimSettlement(world, self.inbox, self.publish, self.rejections,
                                     claim_timeout, cfg.retask.adopt_threshold)
        self.lockstep = Lockstep(world, self.inbox, self.peers, settlement, self.publish,
                                 Markers(self.publish, self.get_clock()), step_timeout)
        for i in range(n):
            t = topics.action(i)
            self.create_subscription(
                t.msg_class(), t.name, lambda msg, i=i: self.inbox.on_action(i, msg), t.qos,
                event_callbacks=SubscriptionEventCallbacks(
                    liveliness=self.peers.liveliness[i].on_change))
        for topic, callback in ((topics.ASSIGNMENTS, self.inbox.on_assignment),
                                (topics.HELLO, self.inbox.on_hello),
                                (topics.CLAIMS, self.inbox.on_claim),
                                (topics.ORPHANS, self.inbox.on_orphans)):
            self.create_subscription(topic.msg_class(), topic.name, callback, topic.qos)
        self.scenario_msg: Any = None

    def publish(self, topic: topics.Topic, msg: Any) -> None:
        """Publish on one of the world's topics, and record it."""
        self.pubs[topic.name].publish(msg)
        self.record(topic.name, msg)

    def announce(self, scenario_msg: Any) -> None:
        """The latched scenario: what every agent and the retask node build their rules from."""
        self.scenario_msg = scenario_msg
        self.publish(topics.SCENARIO, scenario_msg)

    def wait_for_peers(self, executor, spawned: bool, timeout: float) -> None:
        """Until every agent and the retask node said hello; the scenario goes out again every
        second meanwhile (not recorded twice), for peers that joined before discovery."""
        self.peers.wait(executor, timeout, spawned, relatch=lambda: self.pubs[
            topics.SCENARIO.name].publish(self.scenario_msg))

    @property
    def late(self) -> int:
        return self.lockstep.late

    @property
    def rejected(self) -> int:
        return self.rejections.count

    def finish(self, complete: bool) -> dict[str, Any]:
        """The summary out and into the recording, the recording closed; the summary JSON."""
        score = self.world.score(0)
        msg = summary_msg(score, self.world.scenarios[0].seed, self.policy, complete,
                          self.late, self.rejected)
        if self.context.ok():
            self.publish(topics.SUMMARY, msg)
        else:  # shut down from outside: nothing goes out any more, the recording still has it
            self.record(topics.SUMMARY.name, msg)
        self.record.close()
        return {"score": score.to_dict(), "complete": complete, "late_actions": self.late,
                "rejected_messages": self.rejected, **self.lockstep.played()}


# ---------------------------------------------------------------------- the process

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="world", description="Run one bee_sim episode over ROS 2.")
    add_config_arguments(p, horizon=True, seed=7)
    p.add_argument("--policy", default="greedy", help="the agents' policy (default greedy)")
    p.add_argument("--record", default=None, metavar="RUN.mcap",
                   help="MCAP file to record to (default runs/<seed>-<time>.mcap)")
    p.add_argument("--no-record", action="store_true", help="do not record")
    p.add_argument("--render", default=None, metavar="OUT.gif", help="also draw the episode")
    p.add_argument("--no-spawn", action="store_true",
                   help="do not start agents and retask here (they run elsewhere)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="real time: one step every 1/HZ s; late actions are late")
    p.add_argument("--step-timeout", type=float, default=2.0,
                   help="lockstep: longest wait for a bee's action (s)")
    p.add_argument("--lost-timeout", type=float, default=3.0,
                   help="a bee whose agent has not answered for this long is lost (s)")
    p.add_argument("--claim-timeout", type=float, default=2.0,
                   help="longest wait for the retask node's answer (s)")
    p.add_argument("--startup-timeout", type=float, default=60.0,
                   help="longest wait for every agent and the retask node (s)")
    p.add_argument("--summary-json", default=None, help="also write the final score as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def _play(node: WorldNode, args: argparse.Namespace, cfg: Config, children: Children,
          record: Path | None) -> None:
    """Start-up, the episode, and what it prints: the process's way to success."""
    world = node.world
    executor = make_executor(node)
    node.announce(scenario_to_msg(world.scenarios[0], cfg, args.policy))
    if not args.no_spawn:
        children.spawn(ros2_run("retask"))
        for i in range(world.N):
            children.spawn(ros2_run("agent", "--bee", str(i)))
    log("world", f"seed {args.seed}: {world.N} bees, {world.M} flowers, T={world.horizon}, "
                 f"policy {args.policy}; waiting for {world.N} agents and the retask node")
    node.wait_for_peers(executor, not args.no_spawn, args.startup_timeout)
    log("world", "every agent is ready; the episode starts")
    node.peers.start_clock()
    frames = GifRecorder(args.render) if args.render else None
    t0 = time.monotonic()
    node.lockstep.run(executor, args.rate, not args.quiet, frames)
    wall = time.monotonic() - t0
    result = node.finish(complete=True)
    s = world.score(0)
    print(f"bee_sim world: seed {args.seed}, policy {args.policy}, {world.N} agent processes, "
          f"{s.steps} steps in {wall:.1f} s ({s.steps / max(wall, 1e-9):.0f} steps/s)")
    print(s.summary())
    print(f"service     {node.late} late actions, {node.rejected} rejected messages")
    if record is not None:
        print(f"recorded    {record}")
    if frames is not None:
        print(f"rendered    {frames.save()}")
    if args.summary_json:
        result["wall_s"] = wall
        Path(args.summary_json).write_text(json.dumps(result))


def main(argv: list[str] | None = None) -> int:
    """Exit 0 after a whole episode, 130 on Ctrl-C, SIGTERM or an external shutdown (the
    summary says `complete = false`), 1 when peers never came, 2 on a bad config or policy."""
    args = build_parser().parse_args(argv)
    try:
        cfg = config_from_args(args)
        make_policy(args.policy, cfg)  # an unknown policy fails here, before any process starts
    except (ConfigError, ValueError) as exc:
        print(f"world: error: {exc}", file=sys.stderr)
        return 2
    world = World(cfg, [generate(cfg, args.seed)])
    record = None if args.no_record else Path(
        args.record or f"runs/{args.seed}-{datetime.now():%Y%m%d-%H%M%S}.mcap")

    sigterm_as_interrupt()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # we clean up on Ctrl-C
    children = Children()
    node = None
    code = 1
    try:
        node = WorldNode(world, cfg, args.policy, record, args.step_timeout, args.lost_timeout,
                         args.claim_timeout)
        _play(node, args, cfg, children, record)
        code = 0
    except (KeyboardInterrupt, ExternalShutdownException):
        log("world", "interrupted: closing the recording and stopping the agents")
        if node is not None:
            node.finish(complete=False)
        code = 130
    except (TimeoutError, FileNotFoundError) as exc:
        log("world", f"error: {exc}")
        if node is not None:
            node.record.close()
        code = 1
    finally:
        children.reap()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
