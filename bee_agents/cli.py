"""`bee-sim train`: registered into bee_sim.cli by `register(subparsers)`.

This module loads no torch (`bee-sim episode --policy greedy` imports it with the rest of the
command line); the trainers are imported when `bee-sim train` runs.
"""

from __future__ import annotations

import argparse

from bee_sim.cliargs import add_config_arguments, overrides

from .config import ALGOS, load_learner_config


def cmd_train(args: argparse.Namespace) -> int:
    # torch is an optional extra of the world library: the trainers (and torch) load only
    # when a training runs, not for every `bee-sim` command
    from .train import run_training

    sets = overrides(args) + ([f"training.device={args.device}"] if args.device else [])
    cfg = load_learner_config(args.config, sets, args.learners)
    path = run_training(args.algo, cfg, out=args.out, resume=not args.no_resume,
                        quiet=args.quiet, save=args.save)
    print(f"bee-sim train: {args.algo} done; wrote {path}"
          + (f" and {args.save}" if args.save else ""))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("train", help="train a learned policy (ddqn, pg, hdrl) or the "
                                            "retasking net on the batched env")
    p.add_argument("--algo", required=True, choices=(*ALGOS, "retask"))
    add_config_arguments(p, horizon=False, seed=None, example="training.episodes=20")
    p.add_argument("--learners", default=None, metavar="FILE",
                   help="the learners' config file or preset (default: config/learners.yaml); "
                        "--set ddqn.*, pg.*, training.*, retask_net.* override its keys, "
                        "--set env.* and the other world sections the world's")
    p.add_argument("--out", default=None, help="run directory (default runs/<algo>); "
                                               "an existing run there is resumed")
    p.add_argument("--save", default=None, metavar="PATH",
                   help="also write the final checkpoint here (e.g. checkpoints/pg.pt)")
    p.add_argument("--device", default=None, choices=("cpu", "cuda"),
                   help="where hdrl's updates run (training.device; default cpu); its "
                        "rollouts and the other learners stay on the CPU")
    p.add_argument("--no-resume", action="store_true", help="start over in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)
