"""`bee-sim evaluate` and `bee-sim milp`, registered into bee_sim.cli by `register(subparsers)`.

    bee-sim evaluate --config config/experiment.yaml [--set horizons=[100,200]] [--out DIR]
                     [--workers N] [--fresh] [--quiet]
    bee-sim milp [RUN.mcap] [--seed 7 --horizon 1000] [--variants paper,oracle,static]

A bad experiment file, an unknown model, a missing recording or a solver that is not
available is one line on stderr and exit status 2 (bee_sim.cli prints it).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path


def register(subparsers) -> None:
    from .milp_cmd import add_arguments, run as run_milp

    mp = subparsers.add_parser("milp", help="solve the MILP baselines of a scenario or of a "
                               "recorded run (docs/milp.md)")
    add_arguments(mp)
    mp.set_defaults(func=run_milp)

    ev = subparsers.add_parser("evaluate", help="run the evaluation study (Tables 6-8, "
                               "Figure 3) from an experiment file")
    ev.add_argument("--config", default="experiment",
                    help="experiment file or preset name (default: config/experiment.yaml)")
    ev.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="KEY=VALUE", help="override an experiment key, e.g. "
                    "horizons=[100,200] or scenarios=3")
    ev.add_argument("--out", default=None, help="results folder (default: the file's `out`)")
    ev.add_argument("--workers", type=int, default=None,
                    help="worker processes (default: the file's `workers`; 0 = every core)")
    ev.add_argument("--fresh", action="store_true", help="ignore cached cells")
    ev.add_argument("--quiet", action="store_true", help="no progress lines")
    ev.set_defaults(func=cmd_evaluate)


def cmd_evaluate(args: argparse.Namespace) -> int:
    from ..config import resolve_path
    from .report import write_results
    from .runner import run_study
    from .spec import load_experiment

    exp = load_experiment(resolve_path(args.config), args.overrides)
    out = Path(args.out or exp.out)
    workers = args.workers if args.workers is not None else exp.workers
    log = None if args.quiet else sys.stderr
    try:
        run = run_study(exp, out, workers=workers or None, fresh=args.fresh, log=log)
    except KeyboardInterrupt:
        print(f"evaluate: interrupted; finished cells are cached in {out / 'cells'}; run the "
              f"same command to resume", file=sys.stderr)
        raise
    recordings = compare_recordings(exp, log)
    command = "bee-sim evaluate " + " ".join(shlex.quote(a) for a in sys.argv[2:]) \
        if len(sys.argv) > 1 and sys.argv[1] == "evaluate" else "bee-sim evaluate"
    written = write_results(exp, run, out, command, recordings)
    print((out / "table6.md").read_text())
    print(f"evaluate: {exp.name}: {run.cells_run} cells run, {run.cells_cached} cached, "
          f"{run.wall_s:.1f} s; wrote {len(written)} files in {out} (report: "
          f"{out / 'report.md'})")
    return 0


def compare_recordings(exp, log) -> list[dict]:
    """Each listed recording that exists, as % of each MILP variant; missing ones noted."""
    if not exp.recordings:
        return []
    from ..milp import VARIANTS, SolveOptions, solve_variants
    from .milp_cmd import StudyError, load_recording, percent_of
    opts = SolveOptions(solver=exp.milp.solver, time_limit=exp.milp.time_limit,
                        gap=exp.milp.gap)
    out = []
    for path in exp.recordings:
        if not Path(path).is_file():
            out.append({"path": path, "error": "not found (skipped)"})
            continue
        try:
            scenario, cfg, recorded = load_recording(path)
        except (StudyError, ImportError) as exc:
            out.append({"path": path, "error": str(exc).splitlines()[0]})
            continue
        if recorded is None:
            out.append({"path": path, "error": "no summary: the run was cut"})
            continue
        results = solve_variants(cfg, scenario, exp.milp_variants or VARIANTS, opts)
        out.append({"path": path, "policy": recorded["policy"], "horizon": scenario.horizon,
                    "pollen": recorded["pollen"], "percent": percent_of(recorded, results)})
        if log:
            print(f"evaluate: recording {path}: pollen {recorded['pollen']:.1f}", file=log)
    return out
