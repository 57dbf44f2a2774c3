"""`replay RUN`: play a recording back on ROS 2, or re-run it through the core to a GIF.

    replay RUN [--rate R] [--topics T ...] [--loop] [--wait-subscribers S]
    replay RUN --render OUT.gif [--render-every N]

RUN is a bag directory, or the bare .mcap file of an older recording. Playing is `ros2 bag
play`: one publisher per recorded topic, with the contract's reliability, durability and
liveliness, sending the recorded CDR bytes with the recorded spacing divided by R (R=0: as
fast as the subscribers acknowledge). No message is dropped silently at any rate: each topic is
paced on its subscribers' acknowledgements (`PacedPublisher`), so a reliable subscriber that
keeps up gets every message; messages that found no subscriber, and acknowledgements that did
not come, are reported. What replay cannot see is a subscriber's own queue: one that keeps
only its last N messages and falls behind by more than 3N/4 of them still loses some, and at
rate 0 replay says so (docs/recordings.md).

Rendering publishes nothing: the StepRecords are re-applied to a `World` built from the
recorded scenario, so the GIF shows what the core computes, and the final score is checked
against the recorded summary. Errors are one line on stderr and exit status 2; a score that
does not match the summary is exit status 1.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile

from bee_sim.core import World
from bee_sim.core.claims import winners_by_slot
from bee_sim.render import GifRecorder

from . import topics as contract
from .node_util import init_ros
from .recording import Recording, RecordingError, contract_topic, qos_from_yaml, read_recording


class ReplayError(Exception):
    """A recording that cannot be replayed as asked; the message is one line."""


def offset(stamp: int, first: int, rate: float) -> float:
    """Seconds after the start at which a message recorded at `stamp` goes out: the
    recorded spacing divided by `rate`, always 0 for rate 0 (as fast as possible)."""
    return 0.0 if rate == 0 else max(0, stamp - first) / 1e9 / rate


def schedule(stamps: Sequence[int], rate: float) -> list[float]:
    """`offset` of each stamp, from the first."""
    return [offset(s, stamps[0], rate) for s in stamps]


# ---------------------------------------------------------------- render

def _winners(world: World, msg: Any) -> np.ndarray | None:
    """The (1, O) winner per orphan slot that produced the recorded adoptions."""
    if len(msg.adopted_flowers) != len(msg.adopted_bees):
        raise ReplayError(f"step {msg.step}: adopted_flowers and adopted_bees differ in length")
    if not len(msg.adopted_flowers):
        return None
    winners, unlisted = winners_by_slot(
        world.obs.orphan_ids[0], zip(msg.adopted_flowers, msg.adopted_bees, strict=True))
    if unlisted:
        raise ReplayError(f"step {msg.step}: flower {unlisted[0][0]} is not on the orphan list")
    return winners[None]


def rebuild(rec: Recording, on_step: Callable[[World], Any] | None = None) -> World:
    """Re-run the recorded steps through the core; returns the final World.

    Agents the world declared lost (FailureEvent cause "lost", step = the step they are
    gone from) are failed again as soon as the world reaches that step, as the world node
    does right after the step before. Not `bee_sim.core.play`: no actor chooses here, the
    record's actions and winners are applied as they are (and checked against the core).
    """
    scenario, cfg = rec.scenario()
    try:
        world = World(cfg, [scenario])
    except ValueError as exc:
        raise ReplayError(f"{rec.path}: the recorded scenario does not build: {exc}") from exc
    lost: dict[int, list[int]] = {}
    steps = []
    for topic, msg, _ in rec.messages([contract.STEPS.name, contract.FAILURES.name]):
        if topic == contract.FAILURES.name:
            if msg.cause == "lost":
                lost.setdefault(int(msg.step), []).append(int(msg.bee))
        else:
            steps.append(msg)

    def apply_lost(t: int) -> None:
        bees = [b for b in lost.pop(t, []) if world.alive[0, b]]
        if bees:
            world.lose(0, bees)

    apply_lost(world.t)
    if on_step:
        on_step(world)
    for msg in steps:
        if msg.step != world.t:
            raise ReplayError(f"step record {msg.step} where step {world.t} was expected")
        if world.t >= world.horizon:
            raise ReplayError(f"step record {msg.step} past the horizon {world.horizon}")
        actions = np.asarray(msg.actions, dtype=np.int64)
        if actions.shape != (world.N,):
            raise ReplayError(f"step {msg.step}: {actions.size} actions for {world.N} bees")
        pending = world.begin_step(actions[None])
        try:
            world.end_step(pending, winners=_winners(world, msg))
        except ValueError as exc:
            raise ReplayError(f"step {msg.step}: {exc}") from exc
        apply_lost(world.t)
        if on_step:
            on_step(world)
    return world


def _score_check(rec: Recording, world: World) -> tuple[bool | None, str]:
    """(match or None without a summary, a line saying so)."""
    summary = rec.summary()
    if summary is None:
        return None, "no summary in the recording (it was cut): score not checked"
    rebuilt = json.loads(json.dumps(world.score(0).to_dict()))
    try:
        recorded = json.loads(summary.score_json)
    except ValueError:
        return False, "the summary's score_json is not JSON"
    if rebuilt == recorded:
        return True, (f"score matches the recorded summary (pollen {rebuilt['pollen']:.1f}, "
                      f"flowers {rebuilt['flowers']}, {rebuilt['steps']} steps)")
    diff = sorted(k for k in set(rebuilt) | set(recorded) if rebuilt.get(k) != recorded.get(k))
    shown = ", ".join(f"{k} {recorded.get(k)} recorded vs {rebuilt.get(k)} rebuilt"
                      for k in diff[:4])
    return False, f"score differs from the recorded summary: {shown}"


def render(rec: Recording, out: Path, every: int = 1) -> int:
    gif = GifRecorder(out, every=every)
    world = rebuild(rec, on_step=gif)
    path = gif.save()
    print(f"replay: {path}: {gif.n_frames} frames, t = 0..{world.t} of {world.horizon}")
    ok, line = _score_check(rec, world)
    print(f"replay: {line}")
    return 1 if ok is False else 0


# ---------------------------------------------------------------- play

def _qos(rec: Recording, topic: str) -> QoSProfile:
    known = contract_topic(topic)
    if known is not None:
        return known.qos
    return qos_from_yaml(rec.qos_profiles.get(topic, "")) or QoSProfile(depth=10)


def _sleep_until(when: float, tick: float = 0.05) -> bool:
    """Wait until `when` (monotonic); False as soon as Ctrl-C has shut ROS down. rclpy's
    signal handler shuts the context down rather than raising, so a plain sleep would
    only notice at the next publish."""
    while True:
        if not rclpy.ok():
            return False
        left = when - time.monotonic()
        if left <= 0:
            return True
        time.sleep(min(left, tick))


ACK_TIMEOUT = 5.0   # seconds a subscriber may take to acknowledge a window of messages


def ack_window(qos: QoSProfile) -> int:
    """How many messages of a topic may be out unacknowledged: a quarter of its keep-last
    depth (at least 1).

    A subscriber's queue depth does not travel in DDS discovery, so the topic's own (the
    contract's) stands for it. A quarter leaves a subscriber with that queue three quarters
    of it to fall behind by: an acknowledged message is in its queue, not yet taken by its
    callback. (Half was measured to lose a few messages to a starved subscriber; a quarter
    lost none and plays a 3,400-message run in about 3.5 s.)
    """
    if qos.history == HistoryPolicy.KEEP_ALL:
        return 100
    return max(1, int(qos.depth) // 4)


class PacedPublisher:
    """A publisher that paces itself on its subscribers' acknowledgements, so a burst
    (--rate 0) pushes no message out of a queue before it is delivered: a keep-last
    writer drops the oldest message it holds, a keep-last reader the oldest not taken.

    Once `window` messages are out unacknowledged, the next publish first waits for every
    matched reliable subscription to acknowledge them (`wait_for_all_acked`). It counts the
    messages that went to no subscriber and the waits that timed out, for `play` to report.
    """

    def __init__(self, node: Node, topic: str, msg_class: Any, qos: QoSProfile):
        self.topic = topic
        self.window = ack_window(qos)
        # a writer history of exactly one window: Fast DDS asks for acknowledgements as its
        # history fills, so the wait is a round trip, not its periodic heartbeat (3 s)
        self.pub = node.create_publisher(msg_class, topic, QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=self.window, reliability=qos.reliability,
            durability=qos.durability, deadline=qos.deadline, lifespan=qos.lifespan,
            liveliness=qos.liveliness,
            liveliness_lease_duration=qos.liveliness_lease_duration))
        self.unacked = self.to_nobody = self.timeouts = self.sent = 0

    def publish(self, data: bytes) -> None:
        if self.pub.get_subscription_count() == 0:
            self.to_nobody += 1
        elif self.unacked >= self.window:
            self.wait_acked(ACK_TIMEOUT)
        self.pub.publish(data)
        self.unacked += 1
        self.sent += 1

    def wait_acked(self, timeout: float) -> bool:
        """Wait until every matched subscription has acknowledged what was sent."""
        ok = self.pub.wait_for_all_acked(Duration(seconds=timeout))
        if not ok:
            self.timeouts += 1
        self.unacked = 0
        return ok


def _report(pubs: dict[str, PacedPublisher]) -> list[str]:
    """What may not have arrived, one line each; nothing when every message was
    acknowledged by every subscriber that was there."""
    lines = []
    nobody = {t: p.to_nobody for t, p in pubs.items() if p.to_nobody}
    if nobody:
        shown = ", ".join(f"{t} ({n})" for t, n in sorted(nobody.items())[:3])
        more = f" and {len(nobody) - 3} more" if len(nobody) > 3 else ""
        lines.append(f"replay: warning: {sum(nobody.values())} messages went out with no "
                     f"subscriber on their topic: {shown}{more}")
    late = sorted(t for t, p in pubs.items() if p.timeouts)
    if late:
        lines.append(f"replay: warning: not every message was acknowledged within "
                     f"{ACK_TIMEOUT:.0f} s on {', '.join(late[:3])}"
                     f"{f' and {len(late) - 3} more' if len(late) > 3 else ''}: a subscriber "
                     f"may have missed some")
    return lines


def play(rec: Recording, rate: float, topics: Sequence[str] | None, loop: bool,
         wait_subscribers: float) -> int:
    """Publish the recording; returns when done (or on Ctrl-C, quietly).

    At any rate no message is dropped silently: each topic is paced on its subscribers'
    acknowledgements (PacedPublisher), the end waits until all is acknowledged, and
    messages that found no subscriber, or were not acknowledged in time, are reported.
    """
    names = sorted(rec.topics) if topics is None else list(topics)
    unknown = [t for t in names if t not in rec.topics]
    if unknown:
        raise ReplayError(f"{rec.path}: no topic {unknown[0]} in the recording")
    names = [t for t in names if rec.topics[t].count]
    if not names:
        raise ReplayError(f"{rec.path}: no messages to play")
    init_ros()
    node = None
    try:
        node = rclpy.create_node("bee_sim_replay")
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        pubs = {t: PacedPublisher(node, t, rec.msg_class(t), _qos(rec, t)) for t in names}
        deadline = time.monotonic() + wait_subscribers
        while (wait_subscribers > 0 and time.monotonic() < deadline
               and not all(p.pub.get_subscription_count() for p in pubs.values())):
            executor.spin_once(timeout_sec=0.02)
        total = sum(rec.topics[t].count for t in names)
        print(f"replay: playing {total} messages on {len(pubs)} topics", file=sys.stderr,
              flush=True)
        if rate == 0:
            print("replay: note: at --rate 0 a subscriber that keeps only its last N messages "
                  "can still lose some if it falls 3N/4 behind; KEEP_ALL subscribers get "
                  "every one", file=sys.stderr, flush=True)
        while True:
            start, first = time.monotonic(), None
            for topic, data, stamp in rec.raw_messages(names):
                first = stamp if first is None else first
                if not _sleep_until(start + offset(stamp, first, rate)):
                    return 0
                pubs[topic].publish(data)
            if not loop:
                break
        for p in pubs.values():
            p.wait_acked(ACK_TIMEOUT)
        sent = sum(p.sent for p in pubs.values())
        print(f"replay: published {sent} messages on {len(pubs)} topics", file=sys.stderr)
        for line in _report(pubs):
            print(line, file=sys.stderr)
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except Exception:
        if not rclpy.ok():  # Ctrl-C shut the context down under a publish
            return 0
        raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


# ---------------------------------------------------------------- main

def _rate(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"rate must be >= 0, got {text}")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="replay", description=__doc__.splitlines()[0])
    parser.add_argument("recording", help="a bag directory (or an older .mcap file) written "
                                          "by the bee_sim recorder")
    parser.add_argument("--rate", type=_rate, default=1.0,
                        help="playback speed factor (2 = twice as fast, 0 = as fast as the "
                             "subscribers acknowledge)")
    parser.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                        help="play only these topics (default: all)")
    parser.add_argument("--loop", nargs="?", const="yes", default="no", choices=("yes", "no"),
                        help="play again and again until Ctrl-C")
    parser.add_argument("--wait-subscribers", type=float, default=0.0, metavar="SECONDS",
                        help="before playing, wait up to SECONDS for a subscriber on every "
                             "played topic")
    parser.add_argument("--render", default=None, metavar="OUT.gif",
                        help="publish nothing: re-run the steps through the core to a GIF")
    parser.add_argument("--render-every", type=int, default=1, metavar="N",
                        help="keep every N-th frame (and the last)")
    args = parser.parse_args(argv)
    try:
        rec = read_recording(args.recording)
        if args.render:
            out = Path(args.render)
            if out.suffix.lower() != ".gif":
                raise ReplayError(f"--render {args.render}: expected a .gif path")
            return render(rec, out, args.render_every)
        return play(rec, args.rate, args.topics, args.loop == "yes", args.wait_subscribers)
    except (RecordingError, ReplayError) as exc:
        print(f"replay: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0


if __name__ == "__main__":
    sys.exit(main())
