"""The `--config / --set / --horizon / --seed` options, set up once for every command.

`bee-sim episode`, `bee-sim train`, `bee-sim milp`, `ros2 run bee_sim world` and the agent all
take a world config the same way; `overrides(args)` turns the options into the `--set` list
that `load_config` (or a learner's loader) reads.
"""

from __future__ import annotations

import argparse

from .config import Config, load_config


def add_config_arguments(parser: argparse.ArgumentParser, *, horizon: bool = True,
                         seed: int | None = 7, example: str = "env.grid=20") -> None:
    """--config and --set; --horizon (shorthand for --set env.horizon=T) and --seed unless
    turned off (`seed=None`)."""
    parser.add_argument("--config", default=None,
                        help="config file or preset name (default: config/default.yaml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help=f"override a config value, e.g. {example}")
    if horizon:
        parser.add_argument("--horizon", type=int, default=None,
                            help="timesteps T (shorthand for --set env.horizon=T)")
    if seed is not None:
        parser.add_argument("--seed", type=int, default=seed,
                            help=f"scenario seed (default {seed})")


def overrides(args: argparse.Namespace) -> list[str]:
    """The `--set` texts of `args`, with --horizon last (it wins over a --set env.horizon)."""
    out = list(getattr(args, "overrides", None) or [])
    if getattr(args, "horizon", None) is not None:
        out.append(f"env.horizon={args.horizon}")
    return out


def config_from_args(args: argparse.Namespace) -> Config:
    """The world config that --config, --set and --horizon name."""
    return load_config(getattr(args, "config", None), overrides(args))
