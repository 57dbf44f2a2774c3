"""A recorded run as the MILP command and the study take it: its scenario, its config and
what it scored.

`load_run(path) -> (scenario, config, recorded run or None)` reads a bee_sim recording, a bag
directory or an older bare .mcap file (bee_sim.ros.recording); the recorded run is None when
the recording was cut before its summary. It is the `load_run` that `ros2 run bee_sim milp`
and bee_sim.cli hand to the MILP command and the study (bee_sim.milp.command.LoadRun), which
sit below this layer and cannot read a recording themselves. A missing or unreadable file
raises `RecordedRunError`, one line that names it.
"""

from __future__ import annotations

import json
from typing import Any

from ..config import Config
from ..core import Scenario
from .recording import RecordingError, read_recording

__all__ = ["RecordedRunError", "load_run"]


class RecordedRunError(ValueError):
    """A recording that cannot be used as a recorded run; the message is one line."""


def load_run(path: str) -> tuple[Scenario, Config, dict[str, Any] | None]:
    """(scenario, config, recorded run or None) of the recording at `path`; the recorded run
    is {"policy", "complete", "steps", "pollen", "failures_lost"}."""
    try:
        rec = read_recording(path)
        scenario, cfg = rec.scenario()   # an older config reads as a record (from_record)
        summary = rec.summary()
    except RecordingError as exc:
        raise RecordedRunError(str(exc)) from None
    if summary is None:
        return scenario, cfg, None
    try:
        score = json.loads(summary.score_json)
    except ValueError:
        raise RecordedRunError(f"{path}: the summary's score_json is not JSON") from None
    return scenario, cfg, {"policy": summary.policy, "complete": bool(summary.complete),
                           "steps": int(summary.steps), "pollen": float(score["pollen"]),
                           "failures_lost": int(score.get("failures_lost", 0))}
