"""`bee-sim milp` and `ros2 run bee_sim milp RUN`: solve the MILP baselines of a scenario.

    bee-sim milp RUN [--variants paper,oracle,static] [--solver cbc|highs]
    bee-sim milp --seed 7 --horizon 1000 [--config all_hard] [--set KEY=VALUE]
    bee-sim milp --variants paper_literal [--literal-capacity overshoot] [--literal-tasks own]

Without a recording the scenario is generated from a world config. With one, the scenario
and the config are the recording's and the recorded run's pollen is printed as a percentage
of each variant. Reading a recording needs the ROS 2 layer (rclpy), which sits above this
package, so the caller passes the reader in: `load_run(path) -> (scenario, config, recorded
run or None)` (bee_sim.ros.recorded_run.load_run); without one a recording is an error.
Errors (a missing or unreadable recording, a bad config, an unknown variant or solver, a
solver that is not installed) are one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from ..cliargs import add_config_arguments, config_from_args
from ..config import Config, ConfigError
from ..core import Scenario, generate
from .literal import CAPACITIES, TASK_SETS, LiteralOptions
from .solve import SOLVERS, SolveOptions
from .variants import (
    DEFAULT_VARIANTS,
    PAPER_LITERAL,
    VARIANTS,
    VariantResult,
    parse_variants,
    solve_variants,
)

# What a recorded run scored: {"policy", "complete", "steps", "pollen", "failures_lost"}.
Recorded = dict[str, Any]
# path -> (scenario, config, recorded run or None if the recording was cut before its
# summary); raises ValueError (one line) for a missing or unreadable recording.
LoadRun = Callable[[str], tuple[Scenario, Config, Recorded | None]]


class UnreadableRecordingError(ValueError):
    """A recording this process cannot read; the message is one line."""


def add_arguments(parser: argparse.ArgumentParser, recording_required: bool = False) -> None:
    """The options of the milp command (shared by bee-sim and the ros2 executable)."""
    parser.add_argument("recording", nargs=None if recording_required else "?",
                        help="a bee_sim recording, a bag or an older .mcap file (its scenario and "
                             "config are used)")
    if not recording_required:
        add_config_arguments(parser, horizon=True, seed=7)
    parser.add_argument("--variants", default=",".join(DEFAULT_VARIANTS),
                        help=f"comma-separated subset of {','.join(VARIANTS)} (default "
                             f"{','.join(DEFAULT_VARIANTS)})")
    default = LiteralOptions()
    parser.add_argument("--literal-capacity", default=default.capacity,
                        help=f"paper_literal: the capacity reading, one of "
                             f"{', '.join(CAPACITIES)} (default {default.capacity})")
    parser.add_argument("--literal-tasks", default=default.tasks,
                        help=f"paper_literal: which flowers a bee may harvest, "
                             f"{' or '.join(TASK_SETS)} (default {default.tasks})")
    parser.add_argument("--solver", default="cbc",
                        help=f"MILP solver: {' or '.join(SOLVERS)} (default cbc)")
    parser.add_argument("--time-limit", type=float, default=60.0, metavar="S",
                        help="seconds per solve (default 60)")
    parser.add_argument("--gap", type=float, default=0.0,
                        help="relative gap at which to stop (default 0: optimal)")
    parser.add_argument("--threads", type=int, default=None, help="solver threads")
    parser.add_argument("--priority-weight", type=float, default=0.0, metavar="LAMBDA",
                        help="add LAMBDA*rho_j per high-priority flower to the objective "
                             "(eq. 2; default 0: pollen only)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def register(subparsers: Any, load_run: LoadRun | None = None) -> None:
    """Add `milp` to a command line's subcommands; `load_run` reads recordings."""
    mp = subparsers.add_parser("milp", help="solve the MILP baselines of a scenario or of a "
                               "recorded run (docs/milp.md)")
    add_arguments(mp)
    mp.set_defaults(func=partial(run, load_run=load_run))


def read_run(path: str, load_run: LoadRun | None) -> tuple[Scenario, Config, Recorded | None]:
    """`load_run(path)`, or a one-line error when the file is missing or no reader was given."""
    if load_run is None:
        if not Path(path).is_file():
            raise UnreadableRecordingError(f"{path}: no such file")
        raise UnreadableRecordingError(f"{path}: reading a recording needs the ROS 2 layer "
                                  f"(bee_sim.ros), which this command was started without")
    try:
        return load_run(path)
    except ImportError as exc:  # the reader's rclpy or mcap is not installed
        raise UnreadableRecordingError(f"{path}: cannot read recordings here: {exc}") from None


def scenario_of(args: argparse.Namespace, load_run: LoadRun | None = None
                ) -> tuple[Scenario, Config, Recorded | None, str]:
    """(scenario, config, recorded run or None, where it came from) that `args` name."""
    if args.recording:
        if getattr(args, "overrides", None) or getattr(args, "config", None) or \
                getattr(args, "horizon", None) is not None:
            raise ConfigError("--config, --set and --horizon apply only without a recording")
        return (*read_run(str(args.recording), load_run), str(args.recording))
    cfg = config_from_args(args)
    return generate(cfg, args.seed), cfg, None, f"generated from {Path(cfg.source).name}"


def percent_of(recorded: Recorded | None, results: dict[str, VariantResult]
               ) -> dict[str, float | None]:
    """The recorded run's pollen as % of each variant's (None where a variant gives 0)."""
    if recorded is None:
        return {}
    return {v: (100.0 * recorded["pollen"] / r.pollen if r.pollen else None)
            for v, r in results.items()}


def options_of(args: argparse.Namespace) -> SolveOptions:
    options = SolveOptions(solver=args.solver, time_limit=args.time_limit, gap=args.gap,
                           threads=args.threads, priority_weight=args.priority_weight)
    options.check()
    return options


def literal_of(args: argparse.Namespace) -> LiteralOptions:
    default = LiteralOptions()
    literal = LiteralOptions(capacity=getattr(args, "literal_capacity", default.capacity),
                             tasks=getattr(args, "literal_tasks", default.tasks))
    literal.check()
    return literal


def run(args: argparse.Namespace, load_run: LoadRun | None = None) -> int:
    """The milp command: solve the variants of the scenario `args` name and print them."""
    variants = parse_variants(args.variants)
    options = options_of(args)
    literal = literal_of(args)
    scenario, cfg, recorded, origin = scenario_of(args, load_run)
    report(scenario, cfg, recorded, origin, variants, options, as_json=args.json,
           from_recording=bool(args.recording), literal=literal)
    return 0


def report(scenario: Scenario, cfg: Config, recorded: Recorded | None, origin: str,
           variants: tuple[str, ...], options: SolveOptions, as_json: bool = False,
           from_recording: bool = False, literal: LiteralOptions | None = None
           ) -> dict[str, VariantResult]:
    """Solve `variants` of an already loaded scenario and print them (one JSON object, or a
    table and the recorded run as % of each variant); returns the results."""
    results = solve_variants(cfg, scenario, variants, options, literal)
    percent = percent_of(recorded, results)
    if as_json:
        print(json.dumps({"source": origin, "seed": scenario.seed, "horizon": scenario.horizon,
                          "pollen_available": float(scenario.pollen.sum()),
                          "variants": {v: r.to_dict() | {"score": r.score.to_dict()}
                                       for v, r in results.items()},
                          "recorded": recorded, "recorded_percent_of": percent or None}))
        return results
    print(f"milp: {origin}: seed {scenario.seed}, {scenario.grid}x{scenario.grid} grid, "
          f"{scenario.n_bees} bees, {scenario.n_flowers} flowers, T={scenario.horizon}, "
          f"pollen available {scenario.pollen.sum():.0f}; solver {options.solver}")
    w = max(8, *(len(v) for v in results))
    print(f"  {'variant':<{w}} {'pollen':>8} {'bound':>8} {'gap':>7} {'solve':>8}  status")
    for v, r in results.items():
        s = r.solution
        if v == "static":
            print(f"  {v:<{w}} {r.pollen:>8.1f} {'':>8} {'':>7} {'':>8}  paper plan with "
                  f"failures on, no retasking")
            continue
        if v == PAPER_LITERAL and r.literal is not None:
            replay = "not replayable" if r.replay is None else \
                f"world replay {r.replay.pollen:.1f} ({r.note})"
            check = (f"the MILP's own objective ({r.literal.label}, no energy, no "
                     f"offload); {replay}")
        else:
            check = "plan replayed exactly" if r.matches else \
                f"plan replayed gives {r.pollen:.1f}, MILP {s.pollen:.1f}"
        print(f"  {v:<{w}} {s.pollen:>8.1f} {s.bound:>8.1f} {100 * s.gap:>6.2f}% "
              f"{s.solve_s:>7.2f}s  {s.status}; {check}")
    if from_recording and recorded is None:
        print("recorded run: no summary (the recording was cut), nothing to compare")
    elif recorded is not None:
        parts = ", ".join(f"{p:.1f}% of {v}" if p is not None else f"n/a of {v}"
                          for v, p in percent.items())
        state = "" if recorded["complete"] else f" (interrupted after {recorded['steps']} steps)"
        lost = f"; {recorded['failures_lost']} agents lost" if recorded["failures_lost"] else ""
        print(f"recorded run: policy {recorded['policy'] or '?'}{state}{lost}, pollen "
              f"{recorded['pollen']:.1f} = {parts}")
    return results


def main_with_errors(prog: str, args: argparse.Namespace,
                     load_run: LoadRun | None = None) -> int:
    """Run, turning every expected error into one line on stderr and exit status 2."""
    try:
        return run(args, load_run)
    except (ValueError, OSError) as exc:   # ConfigError, MilpError, UnreadableRecordingError
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"{prog}: error: {text}", file=sys.stderr)
        return 2
