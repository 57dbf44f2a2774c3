"""`ros2 run bee_sim milp RUN`: the MILP baselines of a recorded run's scenario.

Rebuilds the scenario and the config from the recording (bee_sim.ros.recorded_run), solves
the chosen variants (paper, oracle, static; docs/milp.md) with the MILP command
(bee_sim.milp.command) and prints the recorded run's pollen as a percentage of each. Needs no
running ROS graph. Errors (a missing file, a file that is not a bee_sim recording, an unknown
variant, a solver that is not available) are one line on stderr and exit 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..milp.command import add_arguments, main_with_errors
from .recorded_run import load_run


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="milp", description=__doc__.splitlines()[0])
    add_arguments(parser, recording_required=True)
    args = parser.parse_args(argv)
    return main_with_errors("milp", args, load_run)


if __name__ == "__main__":
    sys.exit(main())
