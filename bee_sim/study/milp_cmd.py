"""`bee-sim milp` and `ros2 run bee_sim milp RUN.mcap`: solve the MILP baselines of a scenario.

    bee-sim milp RUN.mcap [--variants paper,oracle,static] [--solver cbc|highs]
    bee-sim milp --seed 7 --horizon 1000 [--config all_hard] [--set KEY=VALUE]

With a recording, the scenario and the config are rebuilt from it and the recorded run's
pollen is printed as a percentage of each variant. Errors (a missing or unreadable
recording, a bad config, an unknown variant or solver, a solver that is not installed) are
one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..config import Config, ConfigError, load_config


class StudyError(ValueError):
    """A study or MILP command that cannot run as asked; the message is one line."""


def add_arguments(parser: argparse.ArgumentParser, recording_required: bool = False) -> None:
    """The options of the milp command (shared by bee-sim and the ros2 executable)."""
    from ..milp import SOLVERS, VARIANTS
    parser.add_argument("recording", nargs=None if recording_required else "?",
                        help="a bee_sim MCAP recording (its scenario and config are used)")
    if not recording_required:
        parser.add_argument("--config", default=None,
                            help="config file or preset, without a recording (default: default)")
        parser.add_argument("--set", dest="overrides", action="append", default=[],
                            metavar="KEY=VALUE", help="override a config value")
        parser.add_argument("--horizon", type=int, default=None, help="timesteps T")
        parser.add_argument("--seed", type=int, default=7, help="scenario seed (default 7)")
    parser.add_argument("--variants", default=",".join(VARIANTS),
                        help=f"comma-separated subset of {','.join(VARIANTS)} (default all)")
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


def load_recording(path: str) -> tuple[Any, Config, dict | None]:
    """(scenario, config, recorded run or None) of a bee_sim MCAP recording; StudyError if
    it is missing or unreadable. The recorded run is None when the recording was cut before
    its summary."""
    from ..ros.recording import RecordingError, read_recording
    try:
        rec = read_recording(path)
        scenario, cfg = _recorded_scenario(rec)
        summary = rec.summary()
    except RecordingError as exc:
        raise StudyError(str(exc)) from None
    if summary is None:
        return scenario, cfg, None
    try:
        score = json.loads(summary.score_json)
    except ValueError:
        raise StudyError(f"{path}: the summary's score_json is not JSON") from None
    return scenario, cfg, {"policy": summary.policy, "complete": bool(summary.complete),
                           "steps": int(summary.steps), "pollen": float(score["pollen"]),
                           "failures_lost": int(score.get("failures_lost", 0))}


def _recorded_scenario(rec: Any) -> tuple[Any, Config]:
    """The recording's (scenario, config). A recording made before the config schema grew
    lacks the new keys; those take today's defaults (they cannot change the recorded world,
    which the scenario record fixes), and any other problem is the recording's error."""
    from ..ros.recording import RecordingError
    try:
        return rec.scenario()
    except RecordingError:
        msg = rec.scenario_msg()
        if msg is None:
            raise
        import yaml
        from ..config import _merge, _read_tree, resolve_path
        try:
            recorded = yaml.safe_load(msg.config_yaml) or {}
        except yaml.YAMLError:
            raise RecordingError(f"{rec.path}: the scenario's config is not YAML") from None
        if not isinstance(recorded, dict):
            raise
        msg.config_yaml = yaml.safe_dump(_merge(_read_tree(resolve_path(None)), recorded))
        from ..ros.convert import scenario_from_msg
        try:
            return scenario_from_msg(msg)
        except Exception as exc:  # noqa: BLE001 - still bad: the recording's fault
            raise RecordingError(f"{rec.path}: bad scenario message: "
                                 f"{str(exc).splitlines()[0]}") from None


def _scenario(args: argparse.Namespace) -> tuple[Any, Config, dict | None, str]:
    """(scenario, config, recorded run or None, where it came from)."""
    if args.recording:
        if getattr(args, "overrides", None) or getattr(args, "config", None) or \
                getattr(args, "horizon", None) is not None:
            raise StudyError("--config, --set and --horizon apply only without a recording")
        return (*load_recording(args.recording), str(args.recording))
    from ..core import generate
    overrides = list(args.overrides)
    if args.horizon is not None:
        overrides.append(f"env.horizon={args.horizon}")
    cfg = load_config(args.config, overrides)
    return generate(cfg, args.seed), cfg, None, f"generated from {Path(cfg.source).name}"


def percent_of(recorded: dict | None, results: dict) -> dict[str, float | None]:
    """The recorded run's pollen as % of each variant's."""
    if recorded is None:
        return {}
    return {v: (100.0 * recorded["pollen"] / r.pollen if r.pollen else None)
            for v, r in results.items()}


def run(args: argparse.Namespace) -> int:
    from ..milp import SolveOptions, parse_variants, solve_variants
    variants = parse_variants(args.variants)
    options = SolveOptions(solver=args.solver, time_limit=args.time_limit, gap=args.gap,
                           threads=args.threads, priority_weight=args.priority_weight)
    options.check()
    scenario, cfg, recorded, origin = _scenario(args)
    results = solve_variants(cfg, scenario, variants, options)
    percent = percent_of(recorded, results)
    if args.json:
        print(json.dumps({"source": origin, "seed": scenario.seed, "horizon": scenario.horizon,
                          "pollen_available": float(scenario.pollen.sum()),
                          "variants": {v: r.to_dict() | {"score": r.score.to_dict()}
                                       for v, r in results.items()},
                          "recorded": recorded, "recorded_percent_of": percent or None}))
        return 0
    print(f"milp: {origin}: seed {scenario.seed}, {scenario.grid}x{scenario.grid} grid, "
          f"{scenario.n_bees} bees, {scenario.n_flowers} flowers, T={scenario.horizon}, "
          f"pollen available {scenario.pollen.sum():.0f}; solver {options.solver}")
    print(f"  {'variant':<8} {'pollen':>8} {'bound':>8} {'gap':>7} {'solve':>8}  status")
    for v, r in results.items():
        s = r.solution
        if v == "static":
            print(f"  {v:<8} {r.pollen:>8.1f} {'':>8} {'':>7} {'':>8}  paper plan with "
                  f"failures on, no retasking")
            continue
        check = "plan replayed exactly" if r.matches else \
            f"plan replayed gives {r.pollen:.1f}, MILP {s.pollen:.1f}"
        print(f"  {v:<8} {s.pollen:>8.1f} {s.bound:>8.1f} {100 * s.gap:>6.2f}% "
              f"{s.solve_s:>7.2f}s  {s.status}; {check}")
    if args.recording and recorded is None:
        print("recorded run: no summary (the recording was cut), nothing to compare")
    elif recorded is not None:
        parts = ", ".join(f"{p:.1f}% of {v}" if p is not None else f"n/a of {v}"
                          for v, p in percent.items())
        state = "" if recorded["complete"] else f" (interrupted after {recorded['steps']} steps)"
        lost = f"; {recorded['failures_lost']} agents lost" if recorded["failures_lost"] else ""
        print(f"recorded run: policy {recorded['policy'] or '?'}{state}{lost}, pollen "
              f"{recorded['pollen']:.1f} = {parts}")
    return 0


def main_with_errors(prog: str, args: argparse.Namespace) -> int:
    """Run, turning every expected error into one line on stderr and exit status 2."""
    try:
        return run(args)
    except (ConfigError, ValueError, OSError) as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"{prog}: error: {text}", file=sys.stderr)
        return 2
