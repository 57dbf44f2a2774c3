"""`replay RUN.mcap`: play a recording back on ROS 2, or re-run it through the core to a GIF.

    replay RUN.mcap [--rate R] [--topics T ...] [--loop] [--wait-subscribers S]
    replay RUN.mcap --render OUT.gif [--render-every N]

Playing is `ros2 bag play`: one publisher per recorded topic, with the contract's QoS, sending
the recorded CDR bytes with the recorded spacing divided by R (R=0: as fast as possible).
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
from rclpy.qos import QoSProfile

from bee_sim.core import World
from bee_sim.core.claims import winners_by_slot
from bee_sim.render import GifRecorder

from . import topics as contract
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


def play(rec: Recording, rate: float, topics: Sequence[str] | None, loop: bool,
         wait_subscribers: float) -> int:
    """Publish the recording; returns when done (or on Ctrl-C, quietly)."""
    names = sorted(rec.topics) if topics is None else list(topics)
    unknown = [t for t in names if t not in rec.topics]
    if unknown:
        raise ReplayError(f"{rec.path}: no topic {unknown[0]} in the recording")
    names = [t for t in names if rec.topics[t].count]
    if not names:
        raise ReplayError(f"{rec.path}: no messages to play")
    rclpy.init()
    node = None
    try:
        node = rclpy.create_node("bee_sim_replay")
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        pubs = {t: node.create_publisher(rec.msg_class(t), t, _qos(rec, t)) for t in names}
        deadline = time.monotonic() + wait_subscribers
        while (wait_subscribers > 0 and time.monotonic() < deadline
               and not all(p.get_subscription_count() for p in pubs.values())):
            executor.spin_once(timeout_sec=0.02)
        total = sum(rec.topics[t].count for t in names)
        print(f"replay: playing {total} messages on {len(pubs)} topics", file=sys.stderr,
              flush=True)
        sent = 0
        while True:
            start, first = time.monotonic(), None
            for topic, data, stamp in rec.raw_messages(names):
                first = stamp if first is None else first
                if not _sleep_until(start + offset(stamp, first, rate)):
                    return 0
                pubs[topic].publish(data)
                sent += 1
            if not loop:
                break
        done_by = time.monotonic() + 2.0   # reliable topics: let slow readers get the tail
        for p in pubs.values():
            p.wait_for_all_acked(Duration(seconds=max(0.0, done_by - time.monotonic())))
        print(f"replay: published {sent} messages on {len(pubs)} topics", file=sys.stderr)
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
    parser.add_argument("recording", help="an .mcap file written by the bee_sim recorder")
    parser.add_argument("--rate", type=_rate, default=1.0,
                        help="playback speed factor (2 = twice as fast, 0 = no waiting)")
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
