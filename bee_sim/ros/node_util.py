"""Shared mechanics of the service's processes: spinning with deadlines, clean exits."""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
import time
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor

from .discovery import fast_dds_defaults

TEARDOWN_S = 10.0  # the longest a finished process waits for its DDS teardown
LEAVE_GAP_S = 0.05  # leaving mid-episode: the pause after each DDS entity's goodbye
LEAVE_S = 2.0       # and the longest all of a process's pauses take


def init_ros(args: list[str] | None = None, **kwargs) -> None:
    """rclpy.init over the service's Fast DDS settings, where the user chose none
    (fast_dds_defaults)."""
    fast_dds_defaults()
    rclpy.init(args=args, **kwargs)


def make_executor(*nodes):
    """The EventsExecutor, driven by spin_once: about 3x the steps/s of the default. Several
    nodes of one process (several bees) share it."""
    executor = EventsExecutor()
    for node in nodes:
        executor.add_node(node)
    return executor


def spin_until(executor, done: Callable[[], bool], timeout: float, tick: float = 0.01,
               on_tick: Callable[[], None] | None = None) -> bool:
    """Run callbacks until `done()` or `timeout` seconds pass; True if done."""
    deadline = time.monotonic() + timeout
    while not done():
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        executor.spin_once(timeout_sec=min(tick, left))
        if on_tick is not None:
            on_tick()
    return True


def exit_within(seconds: float, code: int, who: str) -> Callable[[], None]:
    """Exit with `code` after `seconds` even if the DDS teardown that follows hangs.

    Fast DDS can deadlock while a participant goes away: a receive thread removing a departed
    peer holds the discovery lock and waits for the event thread, which waits for that lock to
    assert liveliness (seen here at the end of an episode; eProsima/Fast-DDS#6502). By then a
    process's work is done (the summary written, the recording closed): only the teardown is
    left, so it must not keep the process alive.

    The hang can hold the GIL (rclpy's `destroy_node` blocks inside C++), and then no Python
    thread runs: 2 s later faulthandler's own C thread dumps the stacks and exits with status 1
    instead. Returns what disarms both, for a teardown the process outlives (the goodbyes of
    `leave_quietly`, then `linger`)."""
    def leave() -> None:
        log(who, f"the DDS teardown has hung for {seconds:.0f} s (a Fast DDS deadlock); "
                 f"exiting anyway")
        sys.stdout.flush()
        os._exit(code)
    timer = threading.Timer(seconds, leave)
    timer.daemon = True
    timer.start()
    faulthandler.dump_traceback_later(seconds + 2.0, exit=True)

    def disarm() -> None:
        timer.cancel()
        faulthandler.cancel_dump_traceback_later()
    return disarm


def leave_quietly(executor, nodes: list,
                  keep: Callable[[object], bool] = lambda entity: False) -> bool:
    """Leave a world that plays on without a burst of goodbyes; False if stopped meanwhile.

    An agent whose bee failed leaves mid-episode. All at once, its endpoints' goodbyes (every
    peer's DDS handling each one) made the next step's actions late at `--rate 50` on 2
    cores: 10-34 late actions in 2,000 steps with 3 failures (docs/ros.md). So its
    publishers, subscriptions and services go one at a time, LEAVE_GAP_S apart, in LEAVE_S at
    most for the whole process, the first after a gap too: the step the bee failed in is the
    one where every other agent meets its orphans and claims. Each goes when it is said
    goodbye to only because the executor spins once after it: the EventsExecutor holds a
    destroyed entity until it spins, and without that spin every goodbye went out at once
    with the participant. The entities `keep` picks stay, for `linger`."""
    goodbyes = []
    for node in nodes:
        own = getattr(node, "_parameter_event_publisher", None)  # destroy_node drops it
        goodbyes += ([(node.destroy_publisher, p) for p in node.publishers if p is not own]
                     + [(node.destroy_subscription, s) for s in node.subscriptions]
                     + [(node.destroy_service, s) for s in node.services])
    goodbyes = [(destroy, entity) for destroy, entity in goodbyes if not keep(entity)]
    gap = min(LEAVE_GAP_S, LEAVE_S / max(1, len(goodbyes)))
    try:
        for destroy, entity in goodbyes:
            time.sleep(gap)
            if not rclpy.ok():  # stopped meanwhile (the world reaps at its end): no pauses
                return False
            destroy(entity)
            executor.spin_once(timeout_sec=0)  # it leaves DDS once the executor lets it go
    except (KeyboardInterrupt, ExternalShutdownException):
        return False
    return True


def linger(executor, world_gone: Callable[[], bool], tick: float = 0.25) -> None:
    """Keep a process that has left the graph until the world is gone (or a signal ends it:
    the world reaps what it started at its end).

    What is left of it is its DDS participant, with what `leave_quietly` kept to hear the
    world's end. A participant leaving mid-episode costs every peer's DDS its removal at
    once: at `--rate 50` the step then was among a run's slowest, and late in some runs;
    lingering, it is not (docs/ros.md, the lockstep protocol). Reaped, it keeps the status
    its bees' ends gave it (1 for a bee the world declared lost)."""
    try:
        while rclpy.ok() and not world_gone():
            executor.spin_once(timeout_sec=tick)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


class held_interrupts:  # noqa: N801 - used as a function: `with held_interrupts():`
    """A block that Ctrl-C or SIGTERM does not cut in two: one that arrives inside it is
    raised when the block is done. So a step is applied and its record kept whole, and a
    message that went out is in the recording (a KeyboardInterrupt may otherwise land
    between any two bytecodes). Only where `interrupt_on_sigint_and_sigterm` took the
    signals (the world); blocks nest. A class, not a generator: the world enters one for
    every message it sends (0.4 us, not 1.2)."""
    depth = 0
    pending = False

    def __enter__(self) -> None:
        held_interrupts.depth += 1

    def __exit__(self, *exc: object) -> None:
        held_interrupts.depth -= 1
        if not held_interrupts.depth and held_interrupts.pending:
            held_interrupts.pending = False
            raise KeyboardInterrupt

    @staticmethod
    def handler(signum, frame) -> None:
        """Ctrl-C and SIGTERM: KeyboardInterrupt now, or at the end of the held block."""
        if held_interrupts.depth:
            held_interrupts.pending = True
            return
        raise KeyboardInterrupt


def interrupt_on_sigint_and_sigterm() -> None:
    """Let SIGTERM end a process the way Ctrl-C does (KeyboardInterrupt, then cleanup), and
    Ctrl-C (SIGINT) end it even when it was started with SIGINT ignored: Python leaves an
    inherited SIG_IGN alone, and a script's background job (`world &`, `nohup`) inherits one,
    so such a world would ignore SIGINT and play on. rclpy's own handlers take SIGINT
    whatever was inherited; the world sets rclpy's aside and takes it the same way.
    Inside `held_interrupts()` either signal waits for the block's end."""
    signal.signal(signal.SIGTERM, held_interrupts.handler)
    signal.signal(signal.SIGINT, held_interrupts.handler)


def run_main(body: Callable[[], int]) -> int:
    """`main()` as in ros2/examples: Ctrl-C and an external shutdown end quietly."""
    try:
        return body()
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if rclpy.ok():
            rclpy.try_shutdown()


def log(prefix: str, text: str) -> None:
    print(f"[{prefix}] {text}", file=sys.stderr, flush=True)


class PeerLiveliness:
    """Whether a peer's publisher is alive, from a subscription's liveliness events.

    Seen from the moment the publisher matches; gone only after liveliness has been lost for
    `grace` seconds, because a busy machine can let a lease lapse and recover.
    """

    def __init__(self, grace: float = 1.0):
        self.grace = grace
        self.seen = False
        self.lost_since: float | None = None

    def on_change(self, info) -> None:
        if info.alive_count > 0:
            self.seen, self.lost_since = True, None
        elif self.seen and self.lost_since is None:
            self.lost_since = time.monotonic()

    @property
    def gone(self) -> bool:
        return self.lost_since is not None and time.monotonic() - self.lost_since > self.grace

    def left(self, silent: float) -> bool:
        """Gone, and nothing heard from the peer for `silent` > 1.5 graces. Liveliness alone
        is not enough: on a busy machine a lease can lapse while the peer still sends (three
        worlds on two cores: an agent left a world that was still stepping)."""
        return self.gone and silent > 1.5 * self.grace


def follow_world(node, who: str, world_gone: Callable[[], bool], joined: Callable[[], bool],
                 startup_timeout: float, tick: float = 0.05,
                 on_tick: Callable[[], None] | None = None,
                 done: Callable[[], bool] = lambda: False,
                 quietly: Callable[[], bool] = lambda: False,
                 on_done: Callable[[], None] = lambda: None,
                 keep: Callable[[object], bool] = lambda entity: False,
                 world_over: Callable[[], bool] = lambda: True) -> int:
    """Spin a process that follows the world: exit 0 once the world is gone (or `done()`, the
    caller says why, and `on_done()` says it), 1 if it never came. Agents and the retask node
    leave by themselves; nothing has to reap them. `node` may be a list: the nodes of several
    bees. A process done while `quietly()` (its bees failed; the world plays on) leaves the
    graph with leave_quietly, all but what `keep` picks, and lingers until `world_over()`."""
    nodes = node if isinstance(node, list) else [node]
    executor = make_executor(*nodes)
    started = time.monotonic()
    code = 0

    def status() -> int:
        return max(code, *(getattr(n, "exit_code", 0) for n in nodes))
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=tick)
            if on_tick is not None:
                on_tick()
            if done():
                on_done()
                if quietly():
                    disarm = exit_within(LEAVE_S + TEARDOWN_S, status(), who)
                    left = leave_quietly(executor, nodes, keep)
                    disarm()
                    if left:
                        linger(executor, world_over)
                break
            if world_gone():
                log(who, "the world is gone; exiting")
                break
            if not joined() and time.monotonic() - started > startup_timeout:
                log(who, f"no world after {startup_timeout:.0f} s; exiting")
                code = 1
                break
    finally:
        exit_within(TEARDOWN_S, status(), who)
        for n in nodes:
            n.destroy_node()
    return code


# ---------------------------------------------------------------- ROS conventions

def split_ros_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """(the program's own arguments, the ROS arguments as `rclpy.init(args=...)` takes them).

    As rcl reads a command line: each `--ros-args` opens a ROS section that runs to a `--` or
    to the end; everything else is the program's."""
    own, ros = [], []
    inside = False
    for token in argv:
        if token == "--ros-args":
            inside = True
            ros.append(token)
        elif token == "--" and inside:
            inside = False
        elif inside:
            ros.append(token)
        else:
            own.append(token)
    return own, ros


def forwarded_ros_args(ros_args: list[str]) -> list[str]:
    """The remaps a process passes on to the processes it starts: its namespace and topic
    remaps, so the whole run moves together; not node names, parameters or log settings."""
    out, tokens = [], iter(ros_args)
    for token in tokens:
        if token in ("-r", "--remap"):
            rule = next(tokens, "")
            target = rule.split(":=", 1)[0]
            if ":=" in rule and target.split(":")[-1] not in ("__node", "__name"):
                out += ["-r", rule]
    return out


# what every rclpy node declares for itself; not ours to check
_NODE_OWN_PARAMETERS = {"use_sim_time", "start_type_description_service"}


def parameter_overrides(node_name: str, known: dict[str, type]) -> dict[str, object]:
    """The `-p name:=value` (and params-file) values given for `node_name`, checked against
    `known` (name -> type). Raises ValueError naming an unknown parameter or a bad type."""
    from rclpy.node import Node
    probe = Node(node_name, automatically_declare_parameters_from_overrides=True,
                 start_parameter_services=False)
    try:
        given = {name: p.value for name, p in probe.get_parameters_by_prefix("").items()
                 if name not in _NODE_OWN_PARAMETERS}
    finally:
        probe.destroy_node()
    out: dict[str, object] = {}
    for name, value in given.items():
        if name not in known:
            raise ValueError(f"unknown parameter '{name}' (known: {', '.join(known)})")
        want = known[name]
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, want) or isinstance(value, bool) != (want is bool):
            kind = {int: "an integer", float: "a number", str: "a string"}.get(want, "a bool")
            raise ValueError(f"parameter '{name}' must be {kind}, not {value!r}")
        out[name] = value
    return out
