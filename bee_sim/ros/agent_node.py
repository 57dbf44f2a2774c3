"""One bee as one process: `ros2 run bee_sim agent --bee 3`; or several bees' nodes in one
process, each the same node with its own topics, key and policy state:
`ros2 run bee_sim agents --bees 0-3` (the world's `--bees-per-process`).

The agent knows only what its bee may know (docs/ros.md, "Need to know"): its brief (the rules,
its start, its own task set), its own observations, and the shared orphan list. It answers each
step with one action on its own topic and, when it wants orphans, one claim to the retask node.

Every message it hears is checked before it is used: of its run, signed with its bee's key (or
the run key, for the orphan list), of the right bee, sizes and steps in range. Anything else is
rejected and counted (the world's summary adds the count up); nothing crashes the agent. It
exits when the world says its bee is gone (with the cause; with several bees, when all are),
when the episode is over, or when the world goes silent.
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
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from bee_interfaces.msg import AgentHello, BeeObservation, OrphanClaim
from bee_sim.config import Config, ConfigError
from bee_sim.core import HARVEST
from bee_sim.core.views import flower_static, orphan_view
from bee_sim.policies import make_policy

from . import topics
from .auth import (
    Credentials,
    CredentialsError,
    Signer,
    add_credential_arguments,
    load_credentials,
    load_many,
)
from .convert import (
    action_layout,
    config_from_brief,
    observation_from_msg,
    observation_reader,
)
from .node_util import (
    PeerLiveliness,
    follow_world,
    init_ros,
    log,
    parameter_overrides,
    run_main,
    split_ros_args,
)
from .validation import Gate, Rejections
from .wire import Reader

PARAMETERS = {"bee": int, "policy": str, "checkpoint": str}


class OrphanBoard:
    """The shared orphan list as last heard, by its stamp, with the features that do not
    change; `view(bee_row, bee_col, t)` is this bee's view of it (bee_sim.core.views)."""

    def __init__(self, step: int, flowers: list[Any], cfg: Config, grid: int, horizon: int):
        self.step = step
        self.grid, self.horizon, self.max_orphans = grid, horizon, cfg.env.max_orphans
        self.ids = np.array([f.id for f in flowers], dtype=np.int64)
        self.row = np.array([f.row for f in flowers], dtype=np.int64)
        self.col = np.array([f.col for f in flowers], dtype=np.int64)
        self.static = flower_static(
            self.row, self.col, np.array([f.t_min for f in flowers], dtype=np.int64),
            np.array([f.t_max for f in flowers], dtype=np.int64),
            np.array([f.priority for f in flowers], dtype=np.float64),
            np.array([f.hard for f in flowers], dtype=bool), grid, horizon)
        self._empty: tuple[np.ndarray, ...] | None = None

    def view(self, bee_row: int, bee_col: int, t: int) -> tuple[np.ndarray, ...]:
        if not len(self.ids):  # most steps: no orphans, the same (read-only) empty view
            if self._empty is None:
                self._empty = orphan_view(self.ids, self.static, self.row, self.col, 0, 0, 0,
                                          self.horizon, self.grid, self.max_orphans)
                for a in self._empty:
                    a.flags.writeable = False
            return self._empty
        return orphan_view(self.ids, self.static, self.row, self.col, bee_row, bee_col, t,
                           self.horizon, self.grid, self.max_orphans)


def check_orphans(msg: Any, grid: int, horizon: int, max_orphans: int) -> str | None:
    """Why an orphan list cannot be the world's, or None."""
    if not 0 <= msg.step <= horizon:
        return f"step {msg.step} is outside the episode (T = {horizon})"
    if len(msg.orphans) > max_orphans:
        return f"{len(msg.orphans)} orphans, the list holds {max_orphans}"
    ids = [f.id for f in msg.orphans]
    if ids != sorted(set(ids)) or any(i < 0 for i in ids):
        return "flower ids are not distinct and ascending"
    if any(not (0 <= f.row < grid and 0 <= f.col < grid) for f in msg.orphans):
        return "a flower outside the grid"
    return None


class AgentNode(Node):
    def __init__(self, bee: int, credentials: Credentials, policy: str | None,
                 checkpoint: str | None = None):
        super().__init__(f"bee_{bee}")
        self.bee, self.checkpoint, self.policy_name = bee, checkpoint, policy
        self.sign = Signer(credentials)
        self.rejections = Rejections(self.get_logger().warning, where="from the world's topics",
                                     other="from the world's topics")
        self.gate = Gate(credentials, self.rejections)
        self.key, self.run_key = credentials.key, credentials.run_key
        self.policy = None
        self.cfg: Config | None = None
        self.grid = self.horizon = 0
        self.last_step = -1
        self.cached: tuple[bytes, OrphanClaim | None] | None = None  # for a resend
        self.boards: dict[int, OrphanBoard] = {}   # by stamp: the last few lists heard
        self.waiting: Any | None = None             # an observation whose list has not come
        self.ended: str | None = None               # why this process is done
        self.exit_code = 0
        self.world = PeerLiveliness()
        self.last_heard = time.monotonic()

        action = topics.action(bee)
        self.pub_action = self.create_publisher(action.msg_class(), action.relative, action.qos)
        self.pub_claim = self.create_publisher(OrphanClaim, topics.CLAIMS.relative,
                                               topics.CLAIMS.qos)
        self.pub_hello = self.create_publisher(AgentHello, topics.HELLO.relative,
                                               topics.HELLO.qos)
        brief = topics.brief(bee)
        self.create_subscription(brief.msg_class(), brief.relative, self.on_brief, brief.qos)
        self.create_subscription(topics.ORPHANS.msg_class(), topics.ORPHANS.relative,
                                 self.on_orphans, topics.ORPHANS.qos)
        # observations come, and actions go, as bytes (bee_sim.ros.wire)
        self.read_observation = Reader(BeeObservation)  # in place once the brief gives sizes
        self.actions = action_layout(credentials.run)
        self.action_record = self.actions.records(1)
        obs = topics.observation(bee)
        self.sub_observation = self.create_subscription(
            obs.msg_class(), obs.relative,
            lambda buf: self.on_observation(self.read_observation(buf)), obs.qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(liveliness=self.world.on_change))
        self.hello_timer = self.create_timer(0.5, self.say_hello)

    # ------------------------------------------------------------------ start-up

    def on_brief(self, msg) -> None:
        if self.policy is not None or not self.gate.ours(msg):
            return
        if not self.gate.signed(msg, self.key, self.bee, "brief"):
            return
        if msg.bee != self.bee:
            self.rejections(self.bee, "a brief of another bee", f"bee {msg.bee}")
            return
        try:
            cfg = config_from_brief(msg)
            name = self.policy_name or msg.policy
            self.policy = make_policy(name, cfg, seed=int(msg.seed), checkpoint=self.checkpoint)
        except (ConfigError, ValueError) as exc:
            self.finish(f"cannot play the brief: {exc}", code=2)
            return
        self.policy.reset(int(msg.seed))
        self.cfg, self.policy_name = cfg, name
        self.read_observation = observation_reader(self.sign.c.run, cfg.env.max_tasks)
        self.grid, self.horizon = int(msg.grid), int(msg.horizon)
        self.last_heard = time.monotonic()
        self.say_hello()

    def say_hello(self) -> None:
        """Until the first observation: a hello to the world, and an empty claim to the retask
        node (a claim of nothing, so it knows it hears this bee's claims). Only once the brief
        and the first orphan list are in: then the world's latched topics reach this agent."""
        if self.policy is not None and self.boards and self.last_step < 0:
            self.pub_claim.publish(self.sign.own(OrphanClaim(bee=self.bee)))
            self.pub_hello.publish(self.sign.own(AgentHello(
                role="agent", bee=self.bee, pid=os.getpid(), host=socket.gethostname(),
                policy=self.policy_name)))

    # ------------------------------------------------------------------ steps

    def on_orphans(self, msg) -> None:
        if self.cfg is None or not self.gate.ours(msg):
            return
        if not self.gate.signed(msg, self.run_key, self.bee, "orphan list"):
            return
        problem = check_orphans(msg, self.grid, self.horizon, self.cfg.env.max_orphans)
        if problem is not None:
            self.rejections(self.bee, "a malformed orphan list", problem)
            return
        first = not self.boards  # the first list: say hello now, not at the next tick
        self.boards[int(msg.step)] = OrphanBoard(int(msg.step), list(msg.orphans), self.cfg,
                                                 self.grid, self.horizon)
        for old in sorted(self.boards)[:-4]:
            del self.boards[old]
        if first and self.last_step < 0:
            self.say_hello()
        if self.waiting is not None and int(self.waiting.orphans_step) in self.boards:
            waiting, self.waiting = self.waiting, None
            self.act(waiting)

    def on_observation(self, msg) -> None:
        if self.ended is not None:  # leaving: its publishers may be gone
            return
        if msg is None:
            self.rejections(self.bee, "a malformed observation", "its bytes are not a "
                                                                 "BeeObservation")
            return
        if self.cfg is None or not self.gate.ours(msg):
            return
        if not self.gate.signed(msg, self.key, self.bee, "observation"):
            return
        if msg.bee != self.bee or not 0 <= msg.step <= self.horizon:
            self.rejections(self.bee, "a malformed observation",
                            f"bee {msg.bee}, step {msg.step} (T = {self.horizon})")
            return
        self.last_heard = time.monotonic()
        if msg.ended:
            self.finish(_why(self.bee, msg.ended), code=1 if msg.ended == "lost" else 0)
            return
        if msg.step < self.last_step:
            return
        if msg.step == self.last_step:  # a resend: our answer may have been lost
            if self.cached is not None:
                action, claim = self.cached
                if claim is not None:
                    self.pub_claim.publish(claim)
                self.pub_action.publish(action)
            return
        if int(msg.orphans_step) not in self.boards:
            self.waiting = msg  # its orphan list is on the way (another topic)
            return
        self.act(msg)

    def act(self, msg) -> None:
        board = self.boards[int(msg.orphans_step)]
        try:
            if not (0 <= msg.row < self.grid and 0 <= msg.col < self.grid):
                raise ValueError(f"cell ({msg.row}, {msg.col}) is outside the grid")
            obs = observation_from_msg(msg, self.cfg.env.max_tasks,
                                       board.view(int(msg.row), int(msg.col), int(msg.step)))
        except ValueError as exc:
            self.rejections(self.bee, "a malformed observation", str(exc))
            return
        act, scores = self.policy.act(obs)
        a = int(act[0, 0])
        flower = int(obs.task_ids[0, 0, a - HARVEST]) if a >= HARVEST else -1
        claim = None
        if scores is not None:
            # only the orphans it scores above the adopt threshold: a lower score never wins
            # (bee_sim.core.claims.resolve_claims), and claiming it would cost the step a
            # claim window for nothing
            wanted = np.flatnonzero(scores[0, 0] > self.cfg.retask.adopt_threshold)
            wanted = wanted[obs.orphan_ids[0, wanted] >= 0]
            if wanted.size:
                claim = self.sign.own(OrphanClaim(
                    step=msg.step, bee=self.bee,
                    flowers=[int(f) for f in obs.orphan_ids[0, wanted]],
                    scores=[float(s) for s in scores[0, 0, wanted]]))
        rec = self.action_record
        rec["step"], rec["bee"], rec["action"], rec["flower"] = msg.step, self.bee, a, flower
        rec["claimed"], rec["rejected"] = claim is not None, self.rejections.count
        action = self.actions.signed(rec[0], self.key)
        if claim is not None:
            self.pub_claim.publish(claim)  # before the action: the world then asks for claims
        self.pub_action.publish(action)
        self.last_step = int(msg.step)
        self.cached = (action, claim)

    def finish(self, why: str, code: int) -> None:
        self.ended, self.exit_code = why, code
        self.waiting = None  # no answer goes out after this, while the process leaves


def _why(bee: int, ended: str) -> str:
    return {"over": "the episode is over",
            "lost": f"the world declared bee {bee} lost (its agent did not answer in time)",
            }.get(ended, f"bee {bee} has failed ({ended})")


def _parser(many: bool) -> argparse.ArgumentParser:
    if many:
        parser = argparse.ArgumentParser(prog="agents", description=(
            "Several bees of the bee_sim service in one process, each its own node (its own "
            "topics, key and policy state), sharing one executor."))
        parser.add_argument("--bees", required=True, metavar="A-B",
                            help="the bees this process plays, e.g. 0-3 or 0,2,5")
    else:
        parser = argparse.ArgumentParser(prog="agent",
                                         description="One bee of the bee_sim service.")
        parser.add_argument("--bee", type=int, default=None, help="the bee this process plays")
    parser.add_argument("--policy", default=None,
                        help="random, greedy, hdrl, ddqn, pg, ... (default: the policy the "
                             "world names)")
    parser.add_argument("--checkpoint", default=None, metavar="PATH",
                        help="weights of a learned policy (default checkpoints/<policy>.pt, "
                             "or .onnx for hdrl and the -onnx policies)")
    add_credential_arguments(parser, "a bee's key file, from the world's --key-dir "
                                     "(--no-spawn)" + ("; once per bee" if many else ""),
                             many=many)
    parser.add_argument("--world-timeout", type=float, default=5.0,
                        help="exit when the world has been silent this long (s)")
    parser.add_argument("--startup-timeout", type=float, default=60.0,
                        help="exit when no world has appeared after this long (s)")
    return parser


def bee_list(spec: str) -> list[int]:
    """`0-3,7` -> [0, 1, 2, 3, 7]; raises ValueError in one line."""
    bees: list[int] = []
    try:
        for part in spec.split(","):
            lo, _, hi = part.partition("-")
            bees += range(int(lo), int(hi or lo) + 1)
    except ValueError:
        raise ValueError(f"--bees: expected bees like 0-3 or 0,2,5, got {spec!r}") from None
    if not bees or len(set(bees)) != len(bees) or min(bees) < 0:
        raise ValueError(f"--bees: expected distinct bees like 0-3 or 0,2,5, got {spec!r}")
    return bees


def _play(nodes: list[AgentNode], who: str, args: argparse.Namespace) -> int:
    """Follow the world until each bee's episode is over (or the world is gone); the exit
    status is the worst of the bees'."""
    def world_gone() -> bool:
        live = [n for n in nodes if n.ended is None]
        if not live:
            return False
        now = time.monotonic()
        silent = now - max(n.last_heard for n in live)
        return any(n.world.left(now - n.last_heard) for n in live) or (
            any(n.last_step >= 0 for n in live) and silent > args.world_timeout)

    def world_over() -> bool:  # for a process whose bees failed: its observations' liveliness
        now = time.monotonic()
        return any(n.world.left(now - n.last_heard) for n in nodes)

    def failed_mid_episode() -> bool:  # its bees failed (or were lost); the world plays on
        return all(n.ended != _why(n.bee, "over") and n.last_step >= 0 for n in nodes)

    def farewell() -> None:
        going, then = (("leaving", "; the process stays until the episode ends")
                       if failed_mid_episode() else ("exiting", ""))
        for node in nodes:
            counts = node.rejections
            if node.ended is None:
                continue
            if node.ended != _why(node.bee, "over") or counts.count or counts.foreign:
                log(f"bee {node.bee}", f"{node.ended}; {going} ({counts.count} messages "
                                       f"rejected, {counts.foreign} of other runs ignored)"
                                       f"{then}")

    observations = {id(n.sub_observation) for n in nodes}
    code = follow_world(nodes, who, world_gone,
                        joined=lambda: all(n.policy is not None for n in nodes),
                        startup_timeout=args.startup_timeout,
                        done=lambda: all(n.ended is not None for n in nodes),
                        quietly=failed_mid_episode,
                        on_done=farewell, keep=lambda entity: id(entity) in observations,
                        world_over=world_over)
    ended = [n.exit_code for n in nodes if n.ended is not None]
    if len(ended) < len(nodes):  # the world went first: farewell was not said
        farewell()
    return max(ended) if len(ended) == len(nodes) else code


def main(argv: list[str] | None = None) -> int:
    own, ros_args = split_ros_args(list(sys.argv[1:] if argv is None else argv))
    args = _parser(many=False).parse_args(own)

    def body() -> int:
        try:
            creds = load_credentials(args, "agent", ("the agents", "an agent"), "bee_<i>.key")
        except CredentialsError as exc:
            print(f"agent: error: {exc}", file=sys.stderr)
            return 2
        init_ros(["agent", *ros_args], signal_handler_options=SignalHandlerOptions.ALL)
        try:
            for name, value in parameter_overrides("agent", PARAMETERS).items():
                setattr(args, name, value)
        except ValueError as exc:
            print(f"agent: error: {exc}", file=sys.stderr)
            return 2
        bee = creds.bee if args.bee is None else args.bee
        if bee != creds.bee:
            print(f"agent: error: the credentials are for bee {creds.bee}, not bee {bee}",
                  file=sys.stderr)
            return 2
        return _play([AgentNode(bee, creds, args.policy, args.checkpoint)], f"bee {bee}", args)

    return run_main(body)


def main_many(argv: list[str] | None = None) -> int:
    """`ros2 run bee_sim agents --bees 0-3`: the nodes of several bees in one process (what a
    component container would hold), so a large world needs few processes. Each node is the
    one `agent` runs: decentralised, with its own topics, key and policy state."""
    own, ros_args = split_ros_args(list(sys.argv[1:] if argv is None else argv))
    args = _parser(many=True).parse_args(own)

    def body() -> int:
        try:
            bees = bee_list(args.bees)
            creds = {c.bee: c for c in load_many(args)}
        except (ValueError, CredentialsError) as exc:
            print(f"agents: error: {exc}", file=sys.stderr)
            return 2
        if sorted(creds) != sorted(bees):
            print(f"agents: error: the credentials are for bees {sorted(creds)}, not "
                  f"{sorted(bees)}", file=sys.stderr)
            return 2
        init_ros(["agents", *ros_args], signal_handler_options=SignalHandlerOptions.ALL)
        nodes = [AgentNode(b, creds[b], args.policy, args.checkpoint) for b in bees]
        return _play(nodes, f"bees {args.bees}", args)

    return run_main(body)


if __name__ == "__main__":
    sys.exit(main())
