"""`bee-sim evaluate`, registered into bee_sim.cli by `register(subparsers, load_run=None)`.

    bee-sim evaluate --config config/experiment.yaml [--set horizons=[100,200]] [--out DIR]
                     [--workers N] [--backend local|ray [--address HOST:PORT]] [--fresh]
                     [--quiet] [--publish [DIR]]

`evaluate` writes its results and its cell cache into the run folder (the experiment's
`out`, e.g. runs/study/paper, or --out); only `--publish` copies the results (not the cache)
into the committed results/<name>/ (or DIR). Reading a recording needs the ROS 2 layer,
which the study may not import: bee_sim.cli passes its reader in as `load_run`
(bee_sim.milp.command.LoadRun); without one, a listed recording is reported as not readable
here. A bad experiment file, an unknown model, a missing recording or a solver that is not
available is one line on stderr and exit status 2 (bee_sim.cli prints it).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from functools import partial
from pathlib import Path
from typing import Any, TextIO

from ..config import resolve_path
from ..milp import DEFAULT_VARIANTS, SolveOptions, solve_variants
from ..milp.command import LoadRun, percent_of, read_run
from .report import publish, write_results
from .runner import run_study
from .spec import Experiment, load_experiment

RESULTS = Path("results")      # where --publish copies a study's results: results/<name>/


def register(subparsers: Any, load_run: LoadRun | None = None) -> None:
    """Add `evaluate`; `load_run(path)` reads the recordings it compares (bee_sim.ros)."""
    ev = subparsers.add_parser("evaluate", help="run the evaluation study (Tables 6-8, "
                               "Figure 3) from an experiment file")
    ev.add_argument("--config", default="experiment",
                    help="experiment file or preset name (default: config/experiment.yaml)")
    ev.add_argument("--set", dest="overrides", action="append", default=[],
                    metavar="KEY=VALUE", help="override an experiment key, e.g. "
                    "horizons=[100,200] or scenarios=3")
    ev.add_argument("--out", default=None,
                    help="run folder: results and cell cache (default: the file's `out`)")
    ev.add_argument("--publish", nargs="?", const="", default=None, metavar="DIR",
                    help="also copy the results (tables, p-values, figures, report, "
                    "study.json, not the cell cache) to DIR (default: results/<name>)")
    ev.add_argument("--workers", type=int, default=None,
                    help="worker processes (default: the file's `workers`; 0 = every core)")
    ev.add_argument("--backend", choices=("local", "ray"), default="local",
                    help="where the cells run: local worker processes (default) or a Ray "
                    "cluster (docs/deploy.md)")
    ev.add_argument("--address", default=None, metavar="HOST:PORT",
                    help="with --backend ray: the cluster's head (default: RAY_ADDRESS, or "
                    "a new local cluster)")
    ev.add_argument("--fresh", action="store_true", help="ignore cached cells")
    ev.add_argument("--quiet", action="store_true", help="no progress lines")
    ev.set_defaults(func=partial(cmd_evaluate, load_run=load_run))


def cmd_evaluate(args: argparse.Namespace, load_run: LoadRun | None = None) -> int:
    exp = load_experiment(resolve_path(args.config), args.overrides)
    out = Path(args.out or exp.out)
    workers = args.workers if args.workers is not None else exp.workers
    log = None if args.quiet else sys.stderr
    try:
        run = run_study(exp, out, workers=workers or None, fresh=args.fresh, log=log,
                        backend=args.backend, address=args.address)
    except KeyboardInterrupt:
        print(f"evaluate: interrupted; finished cells are cached in {out / 'cells'}; run the "
              f"same command to resume", file=sys.stderr)
        raise
    recordings = compare_recordings(exp, load_run, log)
    command = "bee-sim evaluate " + " ".join(shlex.quote(a) for a in sys.argv[2:]) \
        if len(sys.argv) > 1 and sys.argv[1] == "evaluate" else "bee-sim evaluate"
    written = write_results(exp, run, out, command, recordings)
    print((out / "table6.md").read_text())
    print(f"evaluate: {exp.name}: {run.cells_run} cells run, {run.cells_cached} cached, "
          f"{run.wall_s:.1f} s; wrote {len(written)} files in {out} (report: "
          f"{out / 'report.md'})")
    if args.publish is not None:
        dest = Path(args.publish) if args.publish else RESULTS / exp.name
        copied = publish(written, dest)
        print(f"evaluate: published {len(copied)} files to {dest}")
    return 0


def compare_recordings(exp: Experiment, load_run: LoadRun | None,
                       log: TextIO | None) -> list[dict[str, Any]]:
    """Each listed recording that exists, as % of each MILP variant; the others noted."""
    if not exp.recordings:
        return []
    opts = SolveOptions(solver=exp.milp.solver, time_limit=exp.milp.time_limit,
                        gap=exp.milp.gap)
    out: list[dict[str, Any]] = []
    for path in exp.recordings:
        if not Path(path).exists():   # a bag (a folder) or an old bare .mcap file
            out.append({"path": path, "error": "not found (skipped)"})
            continue
        try:
            scenario, cfg, recorded = read_run(path, load_run)   # an error without a reader
        except ValueError as exc:
            out.append({"path": path, "error": str(exc).splitlines()[0]})
            continue
        if recorded is None:
            out.append({"path": path, "error": "no summary: the run was cut"})
            continue
        results = solve_variants(cfg, scenario, exp.milp_variants or DEFAULT_VARIANTS, opts)
        out.append({"path": path, "policy": recorded["policy"], "horizon": scenario.horizon,
                    "pollen": recorded["pollen"], "percent": percent_of(recorded, results)})
        if log:
            print(f"evaluate: recording {path}: pollen {recorded['pollen']:.1f}", file=log)
    return out
