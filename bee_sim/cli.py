"""`bee-sim`: the command line, the top floor of the house.

    bee-sim episode --policy greedy --seed 7 [--render out.gif] [--set env.horizon=400]
    bee-sim scenario --seed 7 [--out scenario.json]
    bee-sim train --algo pg                 (bee_agents.cli)
    bee-sim milp                            (bee_sim.milp.command)
    bee-sim evaluate                        (bee_sim.study.cli)

Every command of every layer is registered here, in one place. A bad config, a bad value or
a missing file is one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bee_agents import cli as train_cli

from .cliargs import add_config_arguments, config_from_args
from .config import Config, ConfigError
from .core import Scenario, World, generate
from .episode import run_episode
from .milp import command as milp_command
from .policies import make_policy, policy_names
from .render import GifRecorder, save_png
from .study import cli as study_cli


def _load_run(path: str) -> tuple[Scenario, Config, dict[str, Any] | None]:
    """A recorded run, for `bee-sim milp RUN.mcap` and the study's `recordings:`. Reading an
    MCAP file needs rclpy, which `bee-sim episode` must not load: imported when asked for."""
    from .ros.recorded_run import load_run
    return load_run(path)


def cmd_episode(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    policy = make_policy(args.policy, cfg, seed=args.seed, checkpoint=args.checkpoint)
    scenario = generate(cfg, args.seed)
    hooks = []
    recorder = None
    if args.render:
        path = Path(args.render)
        if path.suffix.lower() not in (".gif", ".png"):
            raise ConfigError(f"--render {args.render}: expected a .gif or .png path")
        if path.suffix.lower() == ".gif":
            recorder = GifRecorder(path, every=args.render_every)
            hooks.append(recorder)
    progress = _Progress(cfg.env.horizon, enabled=not args.quiet and not args.json)
    hooks.append(progress)

    final: dict[str, World] = {}

    def on_step(world: World) -> None:
        final["world"] = world
        for hook in hooks:
            hook(world)

    result = run_episode(cfg, policy, scenario=scenario, on_step=on_step)
    progress.close()
    written = []
    if recorder is not None:
        written.append(str(recorder.save()))
    elif args.render:
        save_png(final["world"], args.render)
        written.append(args.render)
    if args.json:
        print(json.dumps({"policy": args.policy, "seed": args.seed, "horizon": cfg.env.horizon,
                          "score": result.score.to_dict(), "render": written or None}))
    else:
        print(f"bee-sim episode: policy {args.policy}, seed {args.seed}, "
              f"{cfg.env.bees} bees, {cfg.env.flowers} flowers, T={cfg.env.horizon}")
        print(result.score.summary())
        for path in written:
            print(f"wrote {path}")
    return 0


def cmd_scenario(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    scenario = generate(cfg, args.seed)
    if args.out:
        scenario.save(args.out)
        print(f"wrote {args.out}")
    elif args.json:
        print(json.dumps(scenario.to_dict()))
    else:
        failing = [(i, int(s)) for i, s in enumerate(scenario.fail_step) if s >= 0]
        print(f"scenario seed {scenario.seed}: {scenario.grid}x{scenario.grid} grid, "
              f"{scenario.n_bees} bees, {scenario.n_flowers} flowers, T={scenario.horizon}")
        print(f"pollen available {scenario.pollen.sum():.0f}; hard flowers "
              f"{int(scenario.hard.sum())}; unreachable {int(scenario.unreachable().sum())}")
        print("failures (bee, step): " + (", ".join(f"({i}, {s})" for i, s in failing) or "none"))
        for i in range(scenario.n_bees):
            tasks = [int(j) for j in (scenario.owner == i).nonzero()[0]]
            print(f"  bee {i}: row {scenario.bee_row[i]}, start col {scenario.bee_col[i]}, "
                  f"{len(tasks)} tasks {tasks}")
    return 0


class _Progress:
    """A one-line progress meter on stderr for long episodes (only on a terminal)."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total = total
        self.enabled = enabled and sys.stderr.isatty() and total >= 200
        self.last = -1

    def __call__(self, world: World) -> None:
        if not self.enabled:
            return
        pct = 100 * world.t // self.total
        if pct != self.last:
            self.last = pct
            score = world.score(0)
            sys.stderr.write(f"\r  step {world.t}/{self.total} ({pct}%)  pollen {score.pollen:.0f}"
                             f"  failures {score.failures}   ")
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bee-sim", description="The bee-foraging world.")
    sub = parser.add_subparsers(dest="command", required=True)
    train_cli.register(sub)
    milp_command.register(sub, load_run=_load_run)
    study_cli.register(sub, load_run=_load_run)

    ep = sub.add_parser("episode", help="run one in-process episode and print its score")
    add_config_arguments(ep)
    ep.add_argument("--policy", default="greedy",
                    help=f"{', '.join(policy_names())} (default greedy)")
    ep.add_argument("--checkpoint", default=None, metavar="PATH",
                    help="weights of a learned policy (default checkpoints/<policy>.pt, or "
                         ".onnx for hdrl and the -onnx policies)")
    ep.add_argument("--render", default=None, metavar="OUT",
                    help="write an animated .gif of the episode (or a .png of its last step)")
    ep.add_argument("--render-every", type=int, default=1, metavar="K",
                    help="keep every K-th frame in the GIF")
    ep.add_argument("--json", action="store_true", help="print the score as one JSON line")
    ep.add_argument("--quiet", action="store_true", help="no progress line")
    ep.set_defaults(func=cmd_episode)

    sc = sub.add_parser("scenario", help="print or save the scenario of a seed")
    add_config_arguments(sc)
    sc.add_argument("--out", default=None, help="write the scenario as JSON to this file")
    sc.add_argument("--json", action="store_true", help="print the scenario as JSON")
    sc.set_defaults(func=cmd_scenario)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, ValueError, OSError) as exc:
        print(f"bee-sim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bee-sim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
