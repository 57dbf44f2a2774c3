"""The simulator node: `ros2 run bee_sim world`.

It owns the core `World` and runs one episode in lockstep:
  1. publish each active bee's observation on that bee's topic;
  2. wait until every active bee has answered or the step timeout passes (a bee that misses
     it does nothing that step; one that misses `--lost-after` steps running, or whose
     publisher loses liveliness, is failed with cause "lost");
  3. apply the actions through the core; if bees claimed orphans, ask the retask node to
     settle the claims and apply its answer;
  4. publish the step record, failure events and the grid markers.
Every message it publishes or hears is written to an MCAP file. It spawns the agents
(`ros2 run bee_sim agent --bee i`) and the retask node unless `--no-spawn`, and reaps them on
success, on Ctrl-C and on error.
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np
import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from bee_interfaces.msg import ClaimWindow, FailureEvent, StepRecord

from ..config import ConfigError, load_config
from ..core import CAUSES, DO_NOTHING, HARVEST, World, generate
from ..core.claims import NO_WINNER, resolve_claims
from . import topics
from .convert import observation_to_msg, scenario_to_msg, summary_msg
from .markers import grid_markers
from .node_util import PeerLiveliness, log, make_executor, sigterm_as_interrupt, spin_until


class WorldNode(Node):
    def __init__(self, world: World, cfg, policy: str, record: Path | None,
                 step_timeout: float, lost_timeout: float, claim_timeout: float):
        super().__init__("world")
        self.world, self.cfg, self.policy = world, cfg, policy
        self.step_timeout, self.lost_timeout, self.claim_timeout = (step_timeout, lost_timeout,
                                                                    claim_timeout)
        n = world.N
        self.agents = [PeerLiveliness(grace=0.0) for _ in range(n)]  # is_lost waits instead
        self.recorder = None
        if record is not None:
            from .recording import Recorder
            record.parent.mkdir(parents=True, exist_ok=True)
            self.recorder = Recorder(record, topics.all_topics(n))
        self.pubs = {}
        for topic in (topics.SCENARIO, topics.FAILURES, topics.CLAIM_WINDOW, topics.STEPS,
                      topics.SUMMARY, topics.MARKERS, *(topics.observation(i) for i in range(n))):
            self.pubs[topic.name] = self.create_publisher(topic.msg_class(), topic.name, topic.qos)
        for i in range(n):
            t = topics.action(i)
            self.create_subscription(
                t.msg_class(), t.name, lambda msg, i=i: self.on_action(i, msg), t.qos,
                event_callbacks=SubscriptionEventCallbacks(liveliness=self.agents[i].on_change))
        self.create_subscription(topics.ASSIGNMENTS.msg_class(), topics.ASSIGNMENTS.name,
                                 self.on_assignment, topics.ASSIGNMENTS.qos)
        self.create_subscription(topics.HELLO.msg_class(), topics.HELLO.name, self.on_hello,
                                 topics.HELLO.qos)
        self.create_subscription(topics.CLAIMS.msg_class(), topics.CLAIMS.name, self.on_claim,
                                 topics.CLAIMS.qos)
        self.create_subscription(topics.ORPHANS.msg_class(), topics.ORPHANS.name,
                                 lambda msg: self.record(topics.ORPHANS.name, msg),
                                 topics.ORPHANS.qos)
        # episode state
        self.step = -1
        self.actions: dict[int, tuple[int, bool]] = {}
        self.assignment = None
        self.claims: dict[int, object] = {}  # this step's claims, by bee
        self.retask_silent_logged = False
        self.hello_agents: set[int] = set()
        self.hello_retask = False
        self.last_answer = np.full(n, np.inf)  # monotonic time of each bee's last answer
        self.late = 0
        self.rejected = 0
        self.applied: list[list[int]] = []  # the action of every bee at every step
        self.adoptions: list[tuple[int, int, int]] = []  # (step, bee, flower)
        self.step_seconds: list[float] = []  # observations out to step applied, per step
        self.marker_period, self.markers_sent = 0.1, -np.inf  # viewers need 10 Hz at most
        self.rejection_logged: set[tuple[int, str]] = set()

    # ------------------------------------------------------------------ plumbing

    def publish(self, topic: topics.Topic, msg) -> None:
        self.pubs[topic.name].publish(msg)
        self.record(topic.name, msg)

    def record(self, name: str, msg) -> None:
        if self.recorder is not None:
            self.recorder.write(name, msg, time.time_ns())

    def on_hello(self, msg) -> None:
        self.record(topics.HELLO.name, msg)
        if msg.role == "retask":
            self.hello_retask = True
        elif msg.role == "agent" and msg.bee < self.world.N:
            self.hello_agents.add(int(msg.bee))

    def reject(self, bee: int, kind: str, detail: str) -> None:
        """Count a message that is never applied; log each kind once per bee."""
        self.rejected += 1
        if (bee, kind) not in self.rejection_logged:
            self.rejection_logged.add((bee, kind))
            self.get_logger().warning(f"rejected {kind} on bee {bee}'s topic: {detail} "
                                      f"(further ones are counted, not logged)")

    # ------------------------------------------------------------------ messages in

    def on_action(self, bee: int, msg) -> None:
        self.record(topics.action(bee).name, msg)
        w = self.world
        if msg.bee != bee:
            return self.reject(bee, "a spoofed action", f"it says it is bee {msg.bee}")
        if msg.step < self.step:
            return None  # a late answer: that step already counted it as late
        if msg.step > self.step:
            return self.reject(bee, "a stale action", f"step {msg.step}, now {self.step}")
        if not w.alive[0, bee]:
            return self.reject(bee, "an action of a failed bee", "the bee has failed")
        a = int(msg.action)
        if not 0 <= a < w.n_actions:
            return self.reject(bee, "a malformed action",
                               f"action {a} is not one of 0..{w.n_actions - 1}")
        if a >= HARVEST and int(w.obs.task_ids[0, bee, a - HARVEST]) != msg.flower:
            return self.reject(bee, "a harvest of a flower not its own",
                               f"flower {msg.flower} is not in task slot {a - HARVEST}")
        if bee not in self.actions:
            self.actions[bee] = (a, bool(msg.claimed))
            self.last_answer[bee] = time.monotonic()

    def on_claim(self, msg) -> None:
        """Claims are the retask node's to settle; the world keeps this step's in case it is
        silent, and then settles them itself with the same rule."""
        self.record(topics.CLAIMS.name, msg)
        if msg.step == self.step and 0 <= msg.bee < self.world.N \
                and len(msg.flowers) == len(msg.scores):
            self.claims[int(msg.bee)] = msg

    def on_assignment(self, msg) -> None:
        self.record(topics.ASSIGNMENTS.name, msg)
        if msg.step == self.step and len(msg.flowers) == len(msg.bees):
            self.assignment = msg

    # ------------------------------------------------------------------ the episode

    def wait_for_peers(self, executor, spawned: bool, timeout: float) -> None:
        n = self.world.N
        last = time.monotonic()
        def ready() -> bool:
            return len(self.hello_agents) == n and self.hello_retask
        def keep_latching() -> None:
            nonlocal last
            if time.monotonic() - last > 1.0:  # for peers that joined before discovery
                self.pubs[topics.SCENARIO.name].publish(self.scenario_msg)
                last = time.monotonic()
        if not spin_until(executor, ready, timeout, on_tick=keep_latching):
            missing = sorted(set(range(n)) - self.hello_agents)
            parts = ([f"agents {missing}"] if missing else []) + \
                ([] if self.hello_retask else ["the retask node"])
            raise TimeoutError(f"no hello from {' and '.join(parts)} after {timeout:.0f} s"
                               + ("" if spawned else " (started with --no-spawn: are they running "
                                                     "in this ROS_DOMAIN_ID?)"))

    def run(self, executor, rate: float | None, progress: bool, frame_hook=None) -> None:
        """Play the episode to the horizon, or until every bee has failed."""
        w = self.world
        tick = time.monotonic()
        if frame_hook:
            frame_hook(w)
        while w.t < w.horizon and w.alive[0].any():
            step_start = time.perf_counter()
            if rate:  # one step per tick; after a stall, restart the schedule from now
                tick = max(tick + 1.0 / rate, time.monotonic())
            acts, claimers = self.collect_actions(executor, deadline=(
                tick if rate else time.monotonic() + self.step_timeout), hold=bool(rate))
            res = self.apply_step(executor, acts, claimers)
            self.step_seconds.append(time.perf_counter() - step_start)
            self.after_step(res, progress)
            if frame_hook:
                frame_hook(w)

    def collect_actions(self, executor, deadline: float, hold: bool) -> tuple[np.ndarray, list]:
        """Send this step's observations; wait for every active bee (re-sending to the
        silent ones) until the deadline. In real time (`hold`), the step lasts to its tick."""
        w = self.world
        t = self.step = w.t
        self.actions, self.assignment, self.claims = {}, None, {}
        active = [int(i) for i in np.flatnonzero(w.alive[0])]
        for i in active:
            self.publish(topics.observation(i), observation_to_msg(w.obs, i, t))
        resend_every = min(0.25, self.step_timeout / 4)
        last_send = time.monotonic()

        def resend() -> None:
            nonlocal last_send
            if time.monotonic() - last_send > resend_every:
                for i in active:
                    if i not in self.actions:
                        self.publish(topics.observation(i),
                                     observation_to_msg(w.obs, i, t, resend=True))
                last_send = time.monotonic()

        def all_in() -> bool:  # every active bee answered, or is gone
            if len(self.actions) == len(active):
                return True
            return all(i in self.actions or self.is_lost(i) for i in active)

        spin_until(executor, all_in, max(0.0, deadline - time.monotonic()),
                   tick=0.001 if hold else 0.002, on_tick=resend)
        if hold:
            spin_until(executor, lambda: False, max(0.0, deadline - time.monotonic()))
        acts = np.full((1, w.N), DO_NOTHING, dtype=np.int64)
        claimers = []
        for i in active:
            if i in self.actions:
                acts[0, i], claimed = self.actions[i]
                if claimed:
                    claimers.append(i)
            else:
                self.late += 1  # missed the deadline: does nothing this step
        return acts, claimers

    def apply_step(self, executor, acts: np.ndarray, claimers: list[int]):
        """Apply the actions through the core, with the retask node's answer if bees claimed."""
        w, t = self.world, self.step
        self.applied.append(acts[0].tolist())
        pending = w.begin_step(acts)
        winners = None
        if claimers and w.obs.orphan_mask.any():
            winners = self.settle_claims(executor, claimers)
        assigned = ([] if winners is None else
                    [(int(w.obs.orphan_ids[0, k]), int(bee))
                     for k, bee in enumerate(winners[0]) if bee != NO_WINNER])
        owner_before = w.owner[0].copy()
        res = w.end_step(pending, winners=winners)
        self.adoptions += [(t, int(w.owner[0, j]), int(j))
                           for j in np.flatnonzero(w.owner[0] != owner_before)]
        self.publish(topics.STEPS, StepRecord(
            step=t, actions=[int(a) for a in acts[0]], acted=[bool(x) for x in res.acted[0]],
            adopted_flowers=[f for f, _ in assigned], adopted_bees=[b for _, b in assigned],
            rewards=[float(r) for r in res.reward[0]]))
        for i in np.flatnonzero(res.failed[0]):
            self.announce_failure(int(i))
        return res

    def after_step(self, res, progress: bool) -> None:
        """Fail the bees whose agents went silent; markers; progress."""
        w = self.world
        lost = [int(i) for i in np.flatnonzero(w.alive[0]) if self.is_lost(int(i))]
        if lost and not res.done:
            w.lose(0, lost)
            for i in lost:
                log("world", f"bee {i} is lost (its agent stopped answering): its tasks "
                             f"are orphans now")
                self.announce_failure(i)
        now = time.monotonic()
        if now - self.markers_sent >= self.marker_period or w.t == w.horizon:
            self.publish(topics.MARKERS, grid_markers(w, self.get_clock().now().to_msg()))
            self.markers_sent = now
        if progress and (w.t % max(1, w.horizon // 10) == 0 or w.t == w.horizon):
            s = w.score(0)
            log("world", f"step {w.t}/{w.horizon}  pollen {s.pollen:.0f}  flowers {s.flowers}  "
                         f"failures {s.failures}  adopted {s.orphans_adopted}  late {self.late}")

    def is_lost(self, bee: int) -> bool:
        """Silent for lost_timeout, or silent for longer than the liveliness lease with its
        liveliness gone (a busy machine can let a lease lapse for a live agent)."""
        silent = time.monotonic() - self.last_answer[bee]
        lease = topics.LEASE.nanoseconds / 1e9
        return silent > self.lost_timeout or (self.agents[bee].gone and silent > 1.5 * lease)

    def settle_claims(self, executor, claimers: list[int]) -> np.ndarray:
        """Ask the retask node; whatever it says is checked against the core's context."""
        w = self.world
        active, listed = w.claim_context()
        self.publish(topics.CLAIM_WINDOW, ClaimWindow(
            step=self.step, orphans=[int(f) for f in w.obs.orphan_ids[0]],
            active=[int(i) for i in np.flatnonzero(active[0])], claimers=claimers))
        spin_until(executor, lambda: self.assignment is not None, self.claim_timeout, tick=0.001)
        if self.assignment is None:
            if not self.retask_silent_logged:
                log("world", f"step {self.step}: no answer from the retask node; the world "
                             f"settles claims itself while it is silent")
                self.retask_silent_logged = True
            return self.settle_here(active, listed)
        winners = np.full((1, w.O), NO_WINNER, dtype=np.int64)
        slot = {int(f): k for k, f in enumerate(w.obs.orphan_ids[0]) if f >= 0}
        for f, bee in zip(self.assignment.flowers, self.assignment.bees):
            k = slot.get(int(f))
            if k is not None and 0 <= bee < w.N and active[0, bee]:
                winners[0, k] = bee
            else:
                self.reject(int(bee), "an impossible assignment",
                            f"flower {f} to bee {bee}")
        return winners

    def settle_here(self, active: np.ndarray, listed: np.ndarray) -> np.ndarray:
        """The retask node's rule, applied to the claims the world heard this step."""
        w = self.world
        slot = {int(f): k for k, f in enumerate(w.obs.orphan_ids[0]) if f >= 0}
        scores = np.zeros((1, w.N, w.O))
        for bee, claim in self.claims.items():
            for f, v in zip(claim.flowers, claim.scores):
                if int(f) in slot:
                    scores[0, bee, slot[int(f)]] = v
        return resolve_claims(scores, active, listed, self.cfg.retask.adopt_threshold)

    def announce_failure(self, bee: int) -> None:
        w = self.world
        orphaned = np.flatnonzero((w.owner[0] == bee) & ~w.harvested[0])
        self.publish(topics.FAILURES, FailureEvent(step=w.t, bee=bee,
                                                   cause=CAUSES[int(w.cause[0, bee])],
                                                   orphaned=[int(j) for j in orphaned]))

    def finish(self, complete: bool) -> dict:
        score = self.world.score(0)
        msg = summary_msg(score, self.world.scenarios[0].seed, self.policy, complete,
                          self.late, self.rejected)
        self.publish(topics.SUMMARY, msg)
        if self.recorder is not None:
            self.recorder.close()
        return {"score": score.to_dict(), "complete": complete, "late_actions": self.late,
                "rejected_messages": self.rejected, "actions": self.applied,
                "adoptions": self.adoptions, "step_seconds": self.step_seconds}


# ---------------------------------------------------------------------- processes

class Children:
    """The agent and retask processes this world started; reaped on every way out."""

    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def spawn(self, argv: list[str]) -> None:
        self.procs.append(subprocess.Popen(argv, stdin=subprocess.DEVNULL))

    def reap(self, grace: float = 5.0) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace
        for p in self.procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def ros2_run(executable: str, *args: str) -> list[str]:
    ros2 = shutil.which("ros2")
    if ros2 is None:
        raise FileNotFoundError("ros2 is not on PATH: source install/setup.bash first")
    return [ros2, "run", "bee_sim", executable, *args]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="world", description="Run one bee_sim episode over ROS 2.")
    p.add_argument("--config", default=None, help="config file or preset (default: default)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--seed", type=int, default=7, help="scenario seed (default 7)")
    p.add_argument("--horizon", type=int, default=None, help="timesteps T")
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


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        overrides = list(args.overrides) + ([f"env.horizon={args.horizon}"] if args.horizon else [])
        cfg = load_config(args.config, overrides)
        from ..policies import make_policy
        make_policy(args.policy, cfg)  # an unknown policy fails here, before any process starts
    except (ConfigError, ValueError) as exc:
        print(f"world: error: {exc}", file=sys.stderr)
        return 2
    scenario = generate(cfg, args.seed)
    world = World(cfg, [scenario])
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
        executor = make_executor(node)
        node.scenario_msg = scenario_to_msg(scenario, cfg, args.policy)
        node.publish(topics.SCENARIO, node.scenario_msg)
        if not args.no_spawn:
            children.spawn(ros2_run("retask"))
            for i in range(world.N):
                children.spawn(ros2_run("agent", "--bee", str(i)))
        log("world", f"seed {args.seed}: {world.N} bees, {world.M} flowers, T={world.horizon}, "
                     f"policy {args.policy}; waiting for {world.N} agents and the retask node")
        node.wait_for_peers(executor, not args.no_spawn, args.startup_timeout)
        log("world", "every agent is ready; the episode starts")
        node.last_answer[:] = time.monotonic()
        frames = None
        if args.render:
            from ..render import GifRecorder
            frames = GifRecorder(args.render)
        t0 = time.monotonic()
        node.run(executor, args.rate, not args.quiet, frames)
        wall = time.monotonic() - t0
        result = node.finish(complete=True)
        code = 0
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
    except KeyboardInterrupt:
        log("world", "interrupted: closing the recording and stopping the agents")
        if node is not None:
            node.finish(complete=False)
        code = 130
    except (TimeoutError, FileNotFoundError) as exc:
        log("world", f"error: {exc}")
        if node is not None and node.recorder is not None:
            node.recorder.close()
        code = 1
    finally:
        children.reap()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
