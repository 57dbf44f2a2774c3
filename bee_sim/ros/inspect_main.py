"""`inspect RUN`: what a recording holds, without ROS running (like `ros2 bag info`).

RUN is a bag directory, or the bare .mcap file of an older recording. Prints the topics with
their types and message counts, the duration, the scenario and the episode summary, and in
one line whether the recording is complete, truncated (a crash cut it: `recover` makes it
whole) or corrupt inside (which stretches were skipped, and the steps they held). A missing
path, a file that is not MCAP, or an MCAP that is not a bee_sim recording is one line on
stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from .recording import Recording, RecordingError, read_recording


def _scenario_lines(rec: Recording) -> list[str]:
    msg = rec.scenario_msg()
    if msg is None:
        return ["scenario:  none recorded"]
    n_bees = len(msg.bee_row)
    fails = [f"bee {i} at {s}" for i, s in enumerate(msg.fail_step) if s >= 0]
    pollen = sum(f.pollen for f in msg.flowers)
    return [
        "scenario:",
        (f"  seed {msg.seed}, grid {msg.grid}x{msg.grid}, {n_bees} bees, "
         f"{len(msg.flowers)} flowers, horizon {msg.horizon}, policy {msg.policy or '?'}"),
        f"  failure steps: {', '.join(fails) if fails else 'none'}",
        f"  pollen available: {pollen:.1f}",
    ]


def _summary_lines(rec: Recording) -> list[str]:
    s = rec.summary()
    if s is None:
        return ["summary:   no summary (the recording was cut)"]
    state = "complete" if s.complete else "interrupted"
    return [
        f"summary:   {state} after {s.steps} steps, policy {s.policy or '?'}",
        f"  pollen {s.pollen:.1f} of {s.pollen_available:.1f} ({s.efficiency:.1f}%)",
        f"  flowers {s.flowers} of {s.flowers_total}",
        f"  HD% {s.hd_percent:.1f}",
        (f"  failures {s.failures} (lost {s.failures_lost}); orphans {s.orphans}, "
         f"adopted {s.orphans_adopted}"),
        (f"  invalid {s.invalid_actions}, late {s.late_actions}, "
         f"rejected {s.rejected_messages}"),
    ]


def describe(rec: Recording) -> str:
    """The text `inspect` prints."""
    total = rec.message_count
    where = (f"bag:       {rec.path} ({', '.join(f.name for f in rec.files)})" if rec.is_bag
             else f"file:      {rec.path}")
    state = rec.state()
    if rec.truncated or rec.corrupt_chunks:
        state += f" (`ros2 run bee_sim recover {rec.path}` rewrites it whole)"
    lines = [where, f"state:     {state}",
             f"duration:  {rec.duration_ns / 1e9:.3f} s, {total} messages",
             "topics:"]
    width = max(len(name) for name in rec.topics)
    twidth = max(len(info.type) for info in rec.topics.values())
    for name in sorted(rec.topics):
        info = rec.topics[name]
        lines.append(f"  {name:<{width}}  {info.type:<{twidth}}  {info.count}")
    return "\n".join(lines + _scenario_lines(rec) + _summary_lines(rec))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="inspect", description=__doc__.splitlines()[0])
    parser.add_argument("recording", help="a bag directory (or an older .mcap file) written "
                                          "by the bee_sim recorder")
    args = parser.parse_args(argv)
    try:
        print(describe(read_recording(args.recording)))
    except RecordingError as exc:
        print(f"inspect: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - e.g. a message that does not deserialize
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"inspect: {args.recording}: cannot read: {first}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
