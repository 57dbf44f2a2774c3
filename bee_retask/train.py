"""Training the retasking network: counterfactual labels, then eq. 17.

Labels. Each label scenario is played by the greedy policy with no adoptions. At the first step
after each failure (when new orphans are listed), every eligible (bee, orphan) pair is a
candidate. For all candidates at once, a batched world replays the scenario to that step, the
candidate bee adopts the orphan (and nobody else adopts anything), and greedy plays on to the
horizon; one more copy adopts nothing. y = 1 when the team's pollen beats the no-adoption copy
by more than `retask_net.label_margin` ("did adopting improve the outcome?").

Fit. Cross-entropy on p_adopt with an L2 penalty lambda ||theta||^2 (eq. 17), Adam.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from bee_sim.config import Config
from bee_sim.core import World, generate
from bee_sim.core.claims import NO_WINNER
from bee_sim.policies import make_policy

from .features import pair_features
from .net import RetaskNet, build


def counterfactual_labels(cfg: Config, seeds) -> tuple[np.ndarray, np.ndarray]:
    """-> features (P, DIM), labels (P,) from counterfactual greedy rollouts."""
    greedy = make_policy("greedy", cfg)
    X, Y = [], []
    for seed in seeds:
        sc = generate(cfg, int(seed))
        world = World(cfg, [sc])
        actions, events, seen = [], [], 0
        while world.t < world.horizon:
            n_orph = int(world.obs.orphan_mask[0, 0].sum())
            if n_orph > seen:
                events.append(world.t)
            seen = n_orph
            a, _ = greedy.act(world.obs)
            actions.append(a)
            world.step(a, None)
        for t_ev in events:
            X_ev, Y_ev = _event_labels(cfg, sc, actions, t_ev, greedy)
            X.append(X_ev)
            Y.append(Y_ev)
    if not X:
        return np.zeros((0, 22), np.float32), np.zeros(0, np.float32)
    return np.concatenate(X), np.concatenate(Y)


def _event_labels(cfg, sc, actions, t_ev, greedy):
    probe = World(cfg, [sc])
    for t in range(t_ev):
        probe.step(actions[t], None)
    feats, elig = pair_features(probe.obs, cfg)
    bees, slots = np.nonzero(elig[0])
    if bees.size == 0:
        return np.zeros((0, feats.shape[-1]), np.float32), np.zeros(0, np.float32)
    P = bees.size
    world = World(cfg, [sc] * (P + 1))   # copy P: the baseline, no adoption
    for t in range(t_ev):
        world.step(np.repeat(actions[t], P + 1, axis=0), None)
    a, _ = greedy.act(world.obs)
    pending = world.begin_step(a)
    winners = np.full((P + 1, world.O), NO_WINNER)
    winners[np.arange(P), slots] = bees
    world.end_step(pending, winners=winners)
    while world.t < world.horizon:
        a, _ = greedy.act(world.obs)
        world.step(a, None)
    pollen = world.stats["pollen"]
    y = (pollen[:P] > pollen[P] + cfg.retask_net.label_margin).astype(np.float32)
    return feats[0, bees, slots], y


def fit(net: RetaskNet, X: np.ndarray, Y: np.ndarray, cfg: Config, epochs: int | None = None
        ) -> list[float]:
    """Minimise eq. 17 on (X, Y). -> mean loss per epoch."""
    rc = cfg.retask_net
    gen = torch.Generator().manual_seed(rc.seed)
    opt = torch.optim.Adam(net.parameters(), lr=rc.lr)
    x, y = torch.from_numpy(X), torch.from_numpy(Y).long()
    hist = []
    net.train()
    for _ in range(epochs or rc.epochs):
        perm = torch.randperm(len(x), generator=gen)
        tot = 0.0
        for i in range(0, len(x), rc.batch):
            idx = perm[i:i + rc.batch]
            ce = F.cross_entropy(net(x[idx]), y[idx])
            l2 = sum((p ** 2).sum() for p in net.parameters())
            loss = ce + rc.l2 * l2
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += float(ce.detach()) * len(idx)
        hist.append(tot / max(len(x), 1))
    net.eval()
    return hist


def train_retask(cfg: Config, log=print) -> tuple[RetaskNet, dict]:
    """Label `label_scenarios` training scenarios and fit a fresh net. -> (net, report)."""
    rc, t = cfg.retask_net, cfg.training
    torch.manual_seed(rc.seed)
    seeds = [rc.seed * 7919 + t.seed * 1_000_003 + 900_000 + i for i in range(rc.label_scenarios)]
    X, Y = counterfactual_labels(cfg, seeds)
    log(f"retask: {len(Y)} counterfactual labels from {len(seeds)} scenarios, "
        f"{Y.mean() if len(Y) else 0:.2f} positive")
    n_val = len(Y) // 5
    net = build(cfg)
    hist = fit(net, X[n_val:], Y[n_val:], cfg)
    with torch.no_grad():
        pred = (net.p_adopt(torch.from_numpy(X[:n_val])) > cfg.retask.adopt_threshold).numpy()
    acc = float((pred == (Y[:n_val] > 0.5)).mean()) if n_val else float("nan")
    report = {"labels": int(len(Y)), "positive": float(Y.mean()) if len(Y) else 0.0,
              "val_accuracy": acc, "final_ce": hist[-1] if hist else float("nan"),
              "label_seeds": [seeds[0], seeds[-1]]}
    log(f"retask: validation accuracy {acc:.3f} on {n_val} held-out pairs")
    return net, report
