"""`bee-sim train`: registered into bee_sim.cli by `register(subparsers)`."""

from __future__ import annotations

import argparse


def cmd_train(args: argparse.Namespace) -> int:
    from bee_sim.config import load_config

    from .train import run_training
    cfg = load_config(args.config, list(args.overrides))
    path = run_training(args.algo, cfg, out=args.out, resume=not args.no_resume,
                        quiet=args.quiet, save=args.save)
    print(f"bee-sim train: {args.algo} done; wrote {path}"
          + (f" and {args.save}" if args.save else ""))
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("train", help="train a learned policy (ddqn, pg) or the "
                                            "retasking net on the batched env")
    p.add_argument("--algo", required=True, choices=("ddqn", "pg", "retask"))
    p.add_argument("--config", default=None,
                   help="config file or preset name (default: config/default.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="KEY=VALUE", help="override a config value, e.g. training.episodes=20")
    p.add_argument("--out", default=None, help="run directory (default runs/<algo>); "
                                               "an existing run there is resumed")
    p.add_argument("--save", default=None, metavar="PATH",
                   help="also write the final checkpoint here (e.g. checkpoints/pg.pt)")
    p.add_argument("--no-resume", action="store_true", help="start over in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)
