"""What both trainers share: episode seeds, evaluation against greedy, the learning-curve log
(CSV + JSON + PNG), the progress bar, checkpoints and resume state. A trainer (ddqn.py, pg.py)
builds on this module; nothing here knows either algorithm.

An *episode* is one scenario played to its horizon by all `env.bees` bees (Table 5's
"300 episodes" = 300 distinct training scenarios). The trainer plays `training.envs` of them
at once in the batched env, so 300 episodes are 30 batched rollouts; rollout r has the
horizon `training.horizons[r % len]`.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw
from torch import nn

from bee_retask.net import RetaskNet
from bee_sim.config import Config
from bee_sim.core import World, generate, play
from bee_sim.core.score import Score
from bee_sim.policies import Policy, make_policy
from bee_sim.schema import ConfigError

from .acting import LearnedPolicy
from .checkpoint import save_checkpoint
from .config import LearnerConfig, from_record


def device_of(cfg: LearnerConfig) -> torch.device:
    """`training.device`, refused in one line when this torch cannot use it."""
    if cfg.training.device == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"training.device: cuda, but this torch "
                          f"({torch.__version__}) sees no CUDA device; use cpu")
    return torch.device(cfg.training.device)


@contextlib.contextmanager
def on_device(agent: nn.Module, device: torch.device) -> Iterator[None]:
    """The agent on `device` for an update (or for loading its optimiser's state, which
    follows its parameters), then back on the CPU, where the rollouts run."""
    agent.to(device)
    try:
        yield
    finally:
        agent.to("cpu")


def episode_seeds(cfg: LearnerConfig, rollout: int) -> list[int]:
    """Scenario seeds of batched rollout `rollout`: distinct per episode, per training seed."""
    t = cfg.training
    first = rollout * t.envs
    return t.episode_seeds(first, min(t.envs, t.episodes - first))


def n_rollouts(cfg: LearnerConfig) -> int:
    return math.ceil(cfg.training.episodes / cfg.training.envs)


def rollout_config(cfg: LearnerConfig, rollout: int) -> Config:
    """The world of batched rollout `rollout`: its horizon is the next of
    `training.horizons`, so one network learns to act at short and long T."""
    hs = cfg.training.horizons
    return cfg.world.replace(**{"env.horizon": int(hs[rollout % len(hs)])})


def total_steps(cfg: LearnerConfig) -> int:
    """Batched env steps over the whole training (the length of the epsilon schedule)."""
    return sum(rollout_config(cfg, r).env.horizon for r in range(n_rollouts(cfg)))


def evaluate(world: Config, policy: Policy, seeds) -> dict:
    """Mean pollen, HD% and team reward of `policy` on `seeds`, played together."""
    batch = World(world, [generate(world, int(s)) for s in seeds])
    policy.reset(0)
    play(batch, policy)
    return score_stats([batch.score(i) for i in range(batch.B)])


def score_stats(sc: list[Score]) -> dict:
    """Mean pollen, HD% (over all hard flowers) and mean team reward of some episodes."""
    hard = sum(s.hard_total for s in sc)
    return {"pollen": float(np.mean([s.pollen for s in sc])),
            "hd": 100.0 * sum(s.hard_in_window for s in sc) / max(hard, 1),
            "reward": float(np.mean([s.reward for s in sc]))}


class Progress:
    """A one-line progress bar on stderr."""

    def __init__(self, total: int, label: str, enabled: bool = True):
        self.total, self.label, self.enabled = total, label, enabled
        self.t0 = time.monotonic()

    def update(self, done: int, note: str = "") -> None:
        if not self.enabled:
            return
        frac = done / max(self.total, 1)
        bar = "#" * int(30 * frac)
        el = time.monotonic() - self.t0
        sys.stderr.write(f"\r{self.label} [{bar:<30}] {done}/{self.total} {el:6.0f}s {note}   ")
        if not sys.stderr.isatty():
            sys.stderr.write("\n")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and sys.stderr.isatty():
            sys.stderr.write("\n")


class Run:
    """A training run's directory: log.csv, log.json, curve.png, resume.pt, last.pt, <algo>.pt."""

    def __init__(self, cfg: LearnerConfig, algo: str, run_dir: str | Path, quiet: bool = False,
                 command: str = ""):
        self.cfg, self.algo, self.dir = cfg, algo, Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.rows: list[dict] = []
        self.quiet, self.command = quiet, command
        self._greedy = None
        self.eval_seeds = cfg.training.validation_seeds()

    # ------------------------------------------------------------------ log
    def log(self, row: dict) -> None:
        self.rows.append(row)
        keys: list[str] = []
        for r in self.rows:
            keys += [k for k in r if k not in keys]
        with open(self.dir / "log.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keys)
            w.writeheader()
            w.writerows(self.rows)
        (self.dir / "log.json").write_text(json.dumps(
            {"algo": self.algo, "command": self.command, "rows": self.rows}, indent=1))
        plot_curve(self.rows, self.dir / "curve.png", self.algo)

    def evaluate(self, agent: nn.Module, retask: RetaskNet) -> dict:
        world = self.cfg.world
        if self._greedy is None:
            self._greedy = evaluate(world, make_policy("greedy", world), self.eval_seeds)
        was = agent.training
        agent.eval()
        learned = evaluate(world, LearnedPolicy(self.cfg, self.algo, agent, retask),
                           self.eval_seeds)
        agent.train(was)
        return {"eval_pollen": learned["pollen"], "eval_hd": learned["hd"],
                "greedy_pollen": self._greedy["pollen"], "greedy_hd": self._greedy["hd"]}

    def checkpoint(self, agent: nn.Module, retask: RetaskNet, row: dict, meta: dict) -> None:
        """Evaluate against greedy into `row`, write last.pt, and write <algo>.pt when this
        is the policy to keep: the best validation pollen so far (`training.keep: best`; Q
        and policy-gradient learners swing between evaluations) or simply the latest."""
        row.update(self.evaluate(agent, retask))
        meta = dict(meta, eval_pollen=row["eval_pollen"], train_wall_s=row.get("wall_s"))
        self.save_policy(agent, retask, meta, self.dir / "last.pt")
        best = max((r["eval_pollen"] for r in self.rows if r.get("kept")), default=-math.inf)
        row["kept"] = self.cfg.training.keep == "last" or row["eval_pollen"] > best
        if row["kept"]:
            self.save_policy(agent, retask, meta)

    # ------------------------------------------------------------------ files
    def save_policy(self, agent: nn.Module, retask: RetaskNet, meta: dict,
                    path: Path | None = None) -> Path:
        meta = dict(meta, command=self.command, seed=self.cfg.training.seed)
        return save_checkpoint(path or self.dir / f"{self.algo}.pt", self.algo, self.cfg,
                               agent, retask, meta)

    def save_resume(self, state: dict) -> None:
        state = dict(state, rows=self.rows, config=self.cfg.to_dict(), algo=self.algo)
        tmp = self.dir / "resume.pt.tmp"
        torch.save(state, tmp)
        tmp.replace(self.dir / "resume.pt")

    def load_resume(self) -> dict | None:
        path = self.dir / "resume.pt"
        if not path.is_file():
            return None
        state = torch.load(path, map_location="cpu", weights_only=False)
        if state.get("algo") != self.algo or not self._same_config(state.get("config"), path):
            raise ValueError(f"{path}: was written by another algorithm or config; "
                             f"use a new --out directory")
        self.rows = list(state["rows"])
        return state

    def _same_config(self, record, path: Path) -> bool:
        """Whether a resume state's config record (of this version or an older) is this run's."""
        try:
            return from_record(record, str(path)) == self.cfg
        except ConfigError:
            return False


def plot_curve(rows: list[dict], path: Path, algo: str) -> None:
    """A small PNG learning curve (pillow only): training pollen per rollout, evaluation
    pollen, and the greedy reference line."""
    W, H, m = 640, 360, 48
    img = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(img)
    xs = [r["episodes"] for r in rows]
    series = {"train pollen": ([r["episodes"] for r in rows], [r["pollen"] for r in rows],
                               (70, 130, 180)),
              "eval pollen": ([r["episodes"] for r in rows if "eval_pollen" in r],
                              [r["eval_pollen"] for r in rows if "eval_pollen" in r],
                              (200, 60, 40)),
              "greedy (eval)": ([r["episodes"] for r in rows if "greedy_pollen" in r],
                                [r["greedy_pollen"] for r in rows if "greedy_pollen" in r],
                                (90, 90, 90))}
    ys = [y for _, v, _ in series.values() for y in v]
    if not xs or not ys:
        img.save(path)
        return
    x0, x1 = 0, max(*xs, 1)
    y0, y1 = min(0.0, *ys), max(ys) * 1.05 + 1e-9
    sx = lambda x: m + (W - 2 * m) * (x - x0) / (x1 - x0)
    sy = lambda y: H - m - (H - 2 * m) * (y - y0) / (y1 - y0)
    d.rectangle([m, m, W - m, H - m], outline="black")
    for frac in (0, 0.5, 1):
        y = y0 + frac * (y1 - y0)
        d.text((4, sy(y) - 6), f"{y:.0f}", fill="black")
    d.text((W - m - 40, H - m + 8), f"{x1} ep", fill="black")
    d.text((m, 12), f"{algo}: pollen per scenario vs training episodes", fill="black")
    for i, (name, (sxs, sys_, col)) in enumerate(series.items()):
        pts = [(sx(x), sy(y)) for x, y in zip(sxs, sys_, strict=True)]
        if len(pts) > 1:
            d.line(pts, fill=col, width=2)
        for p in pts:
            d.ellipse([p[0] - 2, p[1] - 2, p[0] + 2, p[1] + 2], fill=col)
        d.text((m + 10 + 150 * i, H - m + 24), name, fill=col)
    img.save(path)
