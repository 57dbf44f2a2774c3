"""`bee-sim train --algo ddqn|pg|hdrl|retask`: one entry point for the four trainers.

A run directory (default runs/<algo>) holds log.csv / log.json (the learning curve), curve.png,
resume.pt (everything needed to continue: weights, optimiser, replay buffer, RNG states,
position), retask.pt (the retasking net the run uses), last.pt (the policy at the latest
evaluation) and <algo>.pt, the checkpoint kept by `training.keep` (the best validation pollen,
or the latest). Running the same command again resumes.
"""

from __future__ import annotations

import json
import shlex
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import torch

from bee_retask.net import RetaskNet
from bee_retask.net import build as build_retask
from bee_retask.train import train_retask

from .algos import REGISTRY
from .config import ALGOS, ConfigError, LearnerConfig
from .loop import Run, device_of


def retask_for(cfg: LearnerConfig, run_dir: Path, log: Callable[[str], None]) -> RetaskNet:
    """The run's retasking net: run_dir/retask.pt, trained (counterfactual labels) if absent."""
    path = run_dir / "retask.pt"
    net = build_retask(cfg.retask_net)
    if path.is_file():
        net.load_state_dict(torch.load(path, map_location="cpu", weights_only=True)["model"])
        net.eval()
        return net
    t0 = time.monotonic()
    net, report = train_retask(cfg.world, cfg.retask_net, cfg.training.seed, log=log)
    report["wall_s"] = round(time.monotonic() - t0, 1)
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.save({"model": net.state_dict(), "report": report}, path)
    (run_dir / "retask.json").write_text(json.dumps(report, indent=1))
    return net


def run_training(algo: str, cfg: LearnerConfig, out: str | Path | None = None,
                 resume: bool = True, quiet: bool = False, save: str | None = None,
                 argv: Sequence[str] | None = None) -> Path:
    """Train `algo` (ddqn, pg, or only the retasking net: retask) in `out`. -> the kept
    checkpoint (for retask, the net's file)."""
    if algo != "retask" and algo not in REGISTRY:
        raise ValueError(f"--algo {algo}: expected {', '.join(ALGOS)} or retask")
    if cfg.training.device != "cpu":   # refused before the retasking net's labels, not after
        if algo != "hdrl":
            raise ConfigError(f"training.device: {cfg.training.device} runs "
                              f"hdrl's updates only; {algo} trains on the CPU")
        device_of(cfg)
    torch.set_num_threads(cfg.training.threads)
    run_dir = Path(out or f"runs/{algo}")
    command = "bee-sim " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:]))
    log = (lambda msg: None) if quiet else (lambda msg: print(msg, file=sys.stderr))
    retask = retask_for(cfg, run_dir, log)
    if algo == "retask":
        return run_dir / "retask.pt"
    run = Run(cfg, algo, run_dir, quiet=quiet, command=command)
    if not resume:
        (run_dir / "resume.pt").unlink(missing_ok=True)
    t0 = time.monotonic()
    REGISTRY[algo].train(cfg, run, retask, resume)  # the last rollout evaluates and checkpoints
    final = run.dir / f"{algo}.pt"
    kept = [r["episodes"] for r in run.rows if r.get("kept")]
    log(f"{algo}: {time.monotonic() - t0:.0f} s in this call; kept the evaluation after "
        f"{kept[-1] if kept else '?'} episodes (training.keep: {cfg.training.keep})")
    if save:
        Path(save).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(final, save)
    return final
