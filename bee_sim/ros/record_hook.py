"""The world's recorder hook: every message the world publishes or hears goes to one bag.

The bag is what `ros2 bag record -s mcap` would write of the episode's topics: a directory
with metadata.yaml and one MCAP file (bee_sim.ros.recording, bee_sim.ros.bag; a path ending in
`.mcap` is refused with one line). Without a path (`--no-record`) the hook does nothing.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from . import topics
from .node_util import held_interrupts
from .recording import Recorder
from .wire import recorded


class RecordHook:
    """`hook(topic_name, msg)` records one message, stamped now; `close()` ends the bag.

    `path` is the bag directory; raises RecordingError (one line) if it cannot be one. A write
    and the close are held blocks (node_util.held_interrupts): a Ctrl-C that landed inside the
    MCAP writer (the world records what it hears in its callbacks, outside any other held
    block) could leave it half-updated, and the recording then closed without the summary
    written after it (a likely cause of the one CI failure of the Ctrl-C test: code 130, a
    whole bag, no summary).
    """

    def __init__(self, path: Path | None, n_bees: int):
        self.path = path
        self._recorder: Recorder | None = None
        if path is not None:
            self._recorder = Recorder(path, topics.all_topics(n_bees))

    def __call__(self, topic_name: str, msg: Any) -> None:
        if self._recorder is not None:
            with held_interrupts():
                self._recorder.write(topic_name, recorded(msg), time.time_ns())

    def close(self) -> None:
        """Write the footer and the final metadata.yaml; safe to call twice, and a no-op
        without a recording."""
        if self._recorder is not None:
            with held_interrupts():
                self._recorder.close()
