"""The simulator node: `ros2 run bee_sim world`.

It owns the core `World` and runs one episode in lockstep with one agent process per bee and
the retask node (the protocol: docs/ros.md). The node only wires the parts that do the work:

- `peers`: the start-up handshake, and which agents are lost;
- `validation`: every message heard, checked and recorded; rejections counted;
- `settlement`: the claims, settled by the retask node (or here while it is silent);
- `lockstep`: the steps (observations out, actions in, apply, after);
- `record_hook` and `markers`: the MCAP recording and the grid markers;
- `processes`: the agents and the retask node it spawns (unless `--no-spawn`) and reaps on
  success, on Ctrl-C and on error;
- `auth`: the run's identity and keys; every message out is signed, every one in checked.

Each agent gets only what it needs (its brief: the rules, its start, its task set), never the
scenario with its pre-sampled failure steps.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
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

from . import discovery, topics
from .auth import Credentials, RunKeys, Signer, remove_key_files, write_key_files
from .bag import check_bag_path
from .convert import action_reader, brief_msg, scenario_to_msg, summary_msg
from .discovery import DiscoveryServer
from .lockstep import Lockstep, when_late
from .markers import Markers
from .node_util import (
    TEARDOWN_S,
    exit_within,
    forwarded_ros_args,
    held_interrupts,
    init_ros,
    interrupt_on_sigint_and_sigterm,
    log,
    make_executor,
    parameter_overrides,
    split_ros_args,
)
from .peers import Peers
from .processes import Children
from .record_hook import RecordHook
from .settlement import ClaimSettlement
from .validation import Inbox, Rejections

MOST_PROCESSES = 10  # agent processes by default: DDS discovery grows with their square

# node parameters (`--ros-args -p seed:=3`), each the same as its command-line option
PARAMETERS = {"seed": int, "horizon": int, "policy": str, "rate": float, "config": str}


class WorldNode(Node):
    """The world's publishers and subscriptions, wired to the parts of the episode."""

    def __init__(self, world: World, cfg: Config, policy: str, record: Path | None,
                 step_timeout: float, lost_timeout: float, claim_timeout: float,
                 credentials: Credentials, exited=lambda bee: False):
        super().__init__("world")
        self.world, self.cfg, self.policy = world, cfg, policy
        self.sign = Signer(credentials)
        n = world.N
        self.record = RecordHook(record, n)
        self.pubs = {}
        for topic in (topics.SCENARIO, topics.FAILURES, topics.CLAIM_WINDOW, topics.STEPS,
                      topics.SUMMARY, topics.MARKERS, topics.ORPHANS,
                      *(topics.observation(i) for i in range(n)),
                      *(topics.brief(i) for i in range(n))):
            self.pubs[topic.name] = self.create_publisher(topic.msg_class(), topic.relative,
                                                          topic.qos)
        self.peers = Peers(n, lost_timeout, exited)
        self.rejections = Rejections(self.get_logger().warning)
        self.inbox = Inbox(world, self.peers, self.record, self.rejections, credentials)
        settlement = ClaimSettlement(world, self.inbox, self.publish, self.rejections,
                                     claim_timeout, cfg.retask.adopt_threshold, self.sign)
        self.lockstep = Lockstep(world, self.inbox, self.peers, settlement, self.publish,
                                 Markers(self.publish, self.get_clock()), step_timeout,
                                 self.sign, republish=self.republish)
        read = action_reader(credentials.run)  # the actions come as bytes (bee_sim.ros.wire)
        self.action_subs = []
        for i in range(n):
            t = topics.action(i)
            self.action_subs.append(self.create_subscription(
                t.msg_class(), t.relative, lambda buf, i=i: self.inbox.on_action(i, read(buf)),
                t.qos, raw=True, event_callbacks=SubscriptionEventCallbacks(
                    liveliness=self.peers.liveliness[i].on_change)))
        self.assignments = self.create_subscription(
            topics.ASSIGNMENTS.msg_class(), topics.ASSIGNMENTS.relative,
            self.inbox.on_assignment, topics.ASSIGNMENTS.qos)
        for topic, callback in ((topics.HELLO, self.inbox.on_hello),
                                (topics.CLAIMS, self.inbox.on_claim)):
            self.create_subscription(topic.msg_class(), topic.relative, callback, topic.qos)
        self.latched: list[tuple[topics.Topic, Any]] = []

    def publish(self, topic: topics.Topic, msg: Any) -> None:
        """Publish on one of the world's topics, and record it (both, or neither)."""
        with held_interrupts():
            self.pubs[topic.name].publish(msg)
            self.record(topic.name, msg)

    def republish(self, topic: topics.Topic, msg: Any) -> None:
        """Publish again a message already published and recorded: not recorded twice."""
        self.pubs[topic.name].publish(msg)

    def announce(self) -> None:
        """The latched scenario (for the retask node and recorders), each agent's brief, and the
        first orphan list (agents say hello once they have it)."""
        w = self.world
        self.latched = [(topics.SCENARIO, self.sign.run(
            scenario_to_msg(w.scenarios[0], self.cfg, self.policy)))]
        self.latched += [(topics.brief(i), self.sign.to_bee(
            brief_msg(w.scenarios[0], self.cfg, self.policy, i), i)) for i in range(w.N)]
        for topic, msg in self.latched:
            self.publish(topic, msg)
        self.latched.append((topics.ORPHANS, self.lockstep.publish_orphans()))

    def wait_for_peers(self, executor, hint: str, timeout: float,
                       every_second: Callable[[], None] = lambda: None) -> None:
        """Until every agent and the retask node said hello and each bee's observations and
        actions are matched; the scenario and the briefs go out again every second meanwhile
        (not recorded twice), for peers that joined before discovery, and `every_second()`
        runs."""
        def relatch() -> None:
            for topic, msg in self.latched:
                self.republish(topic, msg)
            every_second()
        self.peers.wait(executor, timeout, hint, relatch=relatch,
                        unmatched=lambda: self.unmatched()[0])

    def unmatched(self) -> tuple[list[int], bool]:
        """The bees whose agents, and whether the retask node, DDS has not matched to this
        world's topics: processes discovery has not found (or has lost), as against ones still
        busy starting."""
        pubs = self.pubs
        bees = [i for i in range(self.world.N) if min(
            self.action_subs[i].get_publisher_count(),
            pubs[topics.observation(i).name].get_subscription_count(),
            pubs[topics.brief(i).name].get_subscription_count()) == 0]
        retask = min(self.assignments.get_publisher_count(),
                     pubs[topics.CLAIM_WINDOW.name].get_subscription_count()) == 0
        return bees, retask

    @property
    def late(self) -> int:
        return self.lockstep.late

    @property
    def rejected(self) -> int:
        """Rejected here, and by the agents and the retask node as they last said."""
        return self.rejections.count + self.inbox.rejected_elsewhere

    def outcome(self, interrupted: bool) -> str:
        """"complete" only for an episode that ran to its end with no bee lost to a fault."""
        if interrupted:
            return f"interrupted at step {self.world.t} of {self.world.horizon}"
        lost = sorted(self.lockstep.lost)
        if lost:
            return f"bees {lost} lost: their agents stopped answering"
        return "complete"

    def finish(self, interrupted: bool) -> dict[str, Any]:
        """The summary out and into the recording, the recording closed; the summary JSON.
        Agents still playing are told the episode is over, so they exit at once."""
        score = self.world.score(0)
        outcome = self.outcome(interrupted)
        complete = outcome == "complete"
        msg = summary_msg(score, self.world.scenarios[0].seed, self.policy, complete,
                          self.late, self.rejected, outcome, self.rejections.foreign)
        msg.run = self.sign.c.run
        if self.context.ok():
            for i in map(int, (self.world.alive[0]).nonzero()[0]):
                self.lockstep.tell_ended(i, "over")
            self.publish(topics.SUMMARY, msg)
        else:  # shut down from outside: nothing goes out any more, the recording still has it
            self.record(topics.SUMMARY.name, msg)
        self.record.close()
        return {"score": score.to_dict(), "complete": complete, "outcome": outcome,
                "late_actions": self.late, "rejected_messages": self.rejected,
                "rejected_by": {"world": self.rejections.count,
                                "agents": list(self.inbox.rejected_by_agents),
                                "retask": self.inbox.rejected_by_retask},
                "foreign_messages": self.rejections.foreign, "run": self.sign.c.run,
                **self.lockstep.played()}


# ---------------------------------------------------------------------- the process

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="world", description="Run one bee_sim episode over ROS 2.")
    add_config_arguments(p, horizon=True, seed=7)
    p.add_argument("--policy", default="greedy", help="the agents' policy (default greedy)")
    p.add_argument("--checkpoint", default=None, metavar="PATH",
                   help="the learned policy's weights, for every agent this world starts "
                        "(default: the policy's own, checkpoints/<policy>.pt or .onnx)")
    p.add_argument("--record", default=None, metavar="DIR",
                   help="the rosbag2 bag (a folder: metadata.yaml and the MCAP file) to record "
                        "to (default runs/<seed>-<time>)")
    p.add_argument("--no-record", action="store_true", help="do not record")
    p.add_argument("--render", default=None, metavar="OUT.gif", help="also draw the episode")
    p.add_argument("--no-spawn", action="store_true",
                   help="do not start agents and retask here (they run elsewhere)")
    p.add_argument("--bees-per-process", type=_positive, default=None, metavar="K",
                   help="agent processes of K bees each (`agents --bees`), each bee its own "
                        f"node; default: one process per bee up to {MOST_PROCESSES} bees, "
                        f"else K so that {MOST_PROCESSES} processes hold them (docs/ros.md, "
                        "Discovery)")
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
    p.add_argument("--rejoin-after", type=float, default=15.0, metavar="S",
                   help="start again, once, a process this world started that DDS has not "
                        "matched to the world after S s (0: never; docs/ros.md, Start-up)")
    p.add_argument("--run", default=None, metavar="ID",
                   help="the run's id (default: a random one); messages of other runs are "
                        "ignored")
    p.add_argument("--key-dir", default=None, metavar="DIR",
                   help="with --no-spawn: where the agents' key files go (default "
                        "runs/keys/<run>)")
    p.add_argument("--discovery-server", nargs="?", type=_discovery_server, default=None,
                   const=DiscoveryServer(), metavar="[IPV4:]PORT",
                   help="host the run's Fast DDS discovery server (default 127.0.0.1:11811) "
                        "and start the agents and the retask node as its clients: for worlds "
                        "of many processes (docs/ros.md, Discovery)")
    p.add_argument("--summary-json", default=None, help="also write the final score as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _no_peers_hint(args: argparse.Namespace) -> str:
    """What to check when peers started by hand never came."""
    if not args.no_spawn:
        return ""
    server = args.discovery_server
    joins = f" and with ROS_DISCOVERY_SERVER={server.address}" if server is not None else ""
    return f" (started with --no-spawn: are they running in this ROS_DOMAIN_ID{joins}?)"


def bees_per_process(asked: int | None, n_bees: int) -> int:
    """K as asked, else 1 up to MOST_PROCESSES bees and the fewest K that keeps the agent
    processes to MOST_PROCESSES: with 40 one-bee processes discovery on one host stalls."""
    return asked or -(-n_bees // MOST_PROCESSES)


def _discovery_server(text: str) -> DiscoveryServer:
    try:
        return DiscoveryServer.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _play(node: WorldNode, args: argparse.Namespace, children: Children, record: Path | None,
          keys: RunKeys, ros_args: list[str]) -> dict[str, Any]:
    """Start-up, the episode, and what it prints: the process's way to an outcome."""
    world = node.world
    k = bees_per_process(args.bees_per_process, world.N)
    executor = make_executor(node)
    node.announce()
    retask = None
    if args.no_spawn:
        folder = write_key_files(key_folder(args, keys), keys)
        log("world", f"run {keys.run}: key files in {folder}/ (start each agent with "
                     f"--key-file {folder}/bee_<i>.key, the retask node with "
                     f"--key-file {folder}/retask.key)")
    else:
        forward = forwarded_ros_args(ros_args)
        weights = () if args.checkpoint is None else ("--checkpoint",
                                                      str(Path(args.checkpoint).resolve()))
        retask = children.spawn("retask", credentials=keys.for_retask(), ros_args=forward)
        for first in range(0, world.N, k):
            group = list(range(first, min(first + k, world.N)))
            if k == 1:
                children.spawn("agent", "--bee", str(first), *weights,
                               credentials=keys.for_bee(first), ros_args=forward, bees=group)
            else:  # several bees in one process, each still its own node
                children.spawn("agents", "--bees", f"{group[0]}-{group[-1]}", *weights,
                               credentials=[keys.for_bee(i) for i in group],
                               ros_args=forward, bees=group)
    if args.discovery_server is not None:
        at = args.discovery_server.address
        log("world", f"discovery: this world is the Fast DDS discovery server at {at}; a "
                     f"process started by hand joins with ROS_DISCOVERY_SERVER={at}")
    log("world", f"run {keys.run}, seed {args.seed}: {world.N} bees, {world.M} flowers, "
                 f"T={world.horizon}, policy {args.policy}; waiting for {world.N} agents and "
                 f"the retask node")
    node.lockstep.rehearse()
    rejoin = _Rejoin(node, children, retask, args.rejoin_after)
    node.wait_for_peers(executor, _no_peers_hint(args), args.startup_timeout,
                        every_second=rejoin)
    log("world", "every agent is ready; the episode starts")
    node.peers.start_clock()
    frames = GifRecorder(args.render) if args.render else None
    t0 = time.monotonic()
    node.lockstep.run(executor, args.rate, not args.quiet, frames)
    wall = time.monotonic() - t0
    result = node.finish(interrupted=False)
    s = world.score(0)
    agents = (f"{world.N} agent processes" if k == 1
              else f"{world.N} bees in {-(-world.N // k)} agent processes")
    print(f"bee_sim world: seed {args.seed}, policy {args.policy}, {agents}, "
          f"{s.steps} steps in {wall:.1f} s ({s.steps / max(wall, 1e-9):.0f} steps/s)")
    print(s.summary())
    print(f"service     {node.late} late actions{when_late(node.lockstep.late_at)}, "
          f"{node.rejected} rejected messages, "
          f"{node.rejections.foreign} of other runs ignored")
    print(f"outcome     {result['outcome']}")
    if record is not None:
        print(f"recorded    {record}")
    if frames is not None:
        print(f"rendered    {frames.save()}")
    if args.summary_json:
        result["wall_s"] = wall
        Path(args.summary_json).write_text(json.dumps(result))
    return result


class _Rejoin:
    """Start again, once each, the processes of the run that DDS discovery has missed.

    On a busy host discovery between two participants sometimes never completes: the agent
    runs, the retask node has matched it, but the world and it never match (docs/ros.md,
    "Transport"). A process still unmatched `after` seconds from the start is stopped and
    started again with the same bees and credentials: a new participant, found afresh. The
    episode has not started, so the run is the one it would have been. A process that is
    matched but slow (loading torch) is left alone."""

    def __init__(self, node: WorldNode, children: Children, retask, after: float):
        self.node, self.children, self.retask, self.after = node, children, retask, after
        self.started = time.monotonic()
        self.again: set = set()  # the processes started a second time

    def __call__(self) -> None:
        waited = time.monotonic() - self.started
        if self.after <= 0 or waited < self.after:
            return
        bees, retask = self.node.unmatched()
        peers = self.node.peers
        if len(bees) == peers.n_bees and retask:
            return  # nobody matched: discovery missed this world, which no restart mends
        missed: dict = {}
        for b in bees:
            if b in self.children.agents and b not in peers.hello_agents:
                missed.setdefault(self.children.agents[b], []).append(b)
        if retask and not peers.hello_retask and self.retask is not None:
            missed[self.retask] = []
        for proc, its_bees in missed.items():
            if proc in self.again:
                continue
            who = ("the retask node" if not its_bees else f"bee {its_bees[0]}'s agent"
                   if len(its_bees) == 1 else f"the agent process of bees {its_bees}")
            log("world", f"{who} (pid {proc.pid}) is still unmatched after {waited:.0f} s: "
                         f"starting it again")
            new = self.children.restart(proc)
            self.again.add(new)
            if proc is self.retask:
                self.retask = new


def key_folder(args: argparse.Namespace, keys: RunKeys) -> Path:
    return Path(args.key_dir or f"runs/keys/{keys.run}")


def _apply_parameters(args: argparse.Namespace) -> None:
    """`--ros-args -p name:=value` for the world node, over the command-line options."""
    for name, value in parameter_overrides("world", PARAMETERS).items():
        setattr(args, name, value)


def main(argv: list[str] | None = None) -> int:
    """Exit 0 after a complete episode; 3 when it ran but bees were lost to silent agents (the
    summary says which); 130 on Ctrl-C, SIGTERM or an external shutdown (`complete = false`);
    1 when peers never came; 2 on a bad config, parameter or policy."""
    own, ros_args = split_ros_args(list(sys.argv[1:] if argv is None else argv))
    args = build_parser().parse_args(own)
    interrupt_on_sigint_and_sigterm()
    warning = discovery.domain_warning()
    if warning:
        log("world", warning)
    server = args.discovery_server
    # first: a profile of our own below is not the user's
    discovery.fast_dds_defaults(announce=server is None)
    try:  # before init_ros: the participant reads its profile when it is made
        profile = server.host_here() if server is not None else None
    except ValueError as exc:
        print(f"world: error: {exc}", file=sys.stderr)
        return 2
    init_ros(["world", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    children = Children(env=server.client_env() if server is not None else None)
    node = None
    code = 1
    try:
        try:
            if ros_args:
                _apply_parameters(args)
            cfg = config_from_args(args)
            # an unknown policy, or weights of another world, fail here, before any process
            make_policy(args.policy, cfg, checkpoint=args.checkpoint)
            record = None if args.no_record else check_bag_path(
                args.record or f"runs/{args.seed}-{datetime.now():%Y%m%d-%H%M%S}")
        except (ConfigError, ValueError) as exc:  # a BagError is a ValueError
            print(f"world: error: {exc}", file=sys.stderr)
            return 2
        world = World(cfg, [generate(cfg, args.seed)])
        keys = RunKeys.draw(world.N, run=args.run)
        node = WorldNode(world, cfg, args.policy, record, args.step_timeout, args.lost_timeout,
                         args.claim_timeout, keys.for_world(), exited=children.exited)
        result = _play(node, args, children, record, keys, ros_args)
        code = 0 if result["complete"] else 3
        if code:
            log("world", f"the episode is not complete: {result['outcome']}")
    except (KeyboardInterrupt, ExternalShutdownException):
        log("world", "interrupted: closing the recording and stopping the agents")
        if node is not None:
            node.finish(interrupted=True)
        code = 130
    except (TimeoutError, FileNotFoundError) as exc:
        log("world", f"error: {exc}")
        if node is not None:
            node.record.close()
        code = 1
    finally:
        discovery.remove(profile)  # read when the participant was made
        exit_within(TEARDOWN_S + 5.0, code, "world")  # the agents get 5 s to leave first
        children.reap()
        if node is not None and args.no_spawn:
            remove_key_files(key_folder(args, keys), keys)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
