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

from collections.abc import Callable, Sequence

import numpy as np
import torch
from torch import nn

from bee_sim.config import Config
from bee_sim.core import Observation, Scenario, World, generate, play
from bee_sim.core.claims import NO_WINNER
from bee_sim.core.reach import row_reaches
from bee_sim.policies import Policy, make_policy

from .config import RetaskNetConfig
from .features import DIM, pair_features
from .net import RetaskNet, build

# ---------------------------------------------------------------------------- labels


class NoAdoption:
    """`policy`'s actions with its claims withheld: nobody adopts anything."""

    def __init__(self, policy: Policy):
        self.policy = policy

    def act(self, obs: Observation) -> tuple[np.ndarray, None]:
        actions, _ = self.policy.act(obs)
        return actions, None


class Witness(NoAdoption):
    """NoAdoption that keeps its actions and the steps at which new orphans were listed
    (of a single scenario, played from its first step)."""

    def __init__(self, policy: Policy):
        super().__init__(policy)
        self.actions: list[np.ndarray] = []
        self.events: list[int] = []
        self.seen = 0

    def act(self, obs: Observation) -> tuple[np.ndarray, None]:
        listed = int(obs.orphan_mask[0, 0].sum())
        if listed > self.seen:
            self.events.append(len(self.actions))   # the step about to be played
        self.seen = listed
        actions, _ = super().act(obs)
        self.actions.append(actions)
        return actions, None


def counterfactual_labels(world: Config, rc: RetaskNetConfig,
                          seeds: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """-> features (P, DIM), labels (P,) from counterfactual greedy rollouts."""
    greedy = make_policy("greedy", world)
    X, Y = [], []
    for seed in seeds:
        sc = generate(world, int(seed))
        witness = Witness(greedy)
        play(World(world, [sc]), witness)
        for t_ev in witness.events:
            X_ev, Y_ev = _event_labels(world, rc, sc, witness.actions, t_ev, greedy)
            X.append(X_ev)
            Y.append(Y_ev)
    if not X:
        return np.zeros((0, DIM), np.float32), np.zeros(0, np.float32)
    return np.concatenate(X), np.concatenate(Y)


def _event_labels(world: Config, rc: RetaskNetConfig, sc: Scenario,
                  actions: list[np.ndarray], t_ev: int,
                  greedy: Policy) -> tuple[np.ndarray, np.ndarray]:
    """The labels of the pairs eligible at step `t_ev` of `sc` (greedy's `actions` before)."""
    probe = World(world, [sc])
    for t in range(t_ev):
        probe.step(actions[t], None)
    feats, elig = pair_features(probe.obs, world, rc)
    bees, slots = np.nonzero(elig[0])
    # a bee whose row never reaches the orphan cannot harvest it: adopting it changes no
    # harvest, so its label is the no-adoption copy's, known without playing it (at 40 bees
    # this leaves about one pair in fifteen to play)
    orphan = probe.obs.orphan_ids[0, slots]
    reaches = row_reaches(probe.bee_row[0, bees], probe.flower_row[0, orphan])
    y_never = np.float32(rc.label_margin < 0.0)   # gain 0 beats the margin only below 0
    labels = np.full(bees.size, y_never, np.float32)
    played = np.flatnonzero(reaches)
    if played.size:
        labels[played] = _play_adoptions(world, rc, sc, actions, t_ev, greedy,
                                         bees[played], slots[played])
    return feats[0, bees, slots], labels


def _play_adoptions(world: Config, rc: RetaskNetConfig, sc: Scenario,
                    actions: list[np.ndarray], t_ev: int, greedy: Policy,
                    bees: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """The labels of the given pairs, each played in a copy of its own."""
    P = bees.size
    copies = World(world, [sc] * (P + 1))   # copy P: the baseline, no adoption
    for t in range(t_ev):
        copies.step(np.repeat(actions[t], P + 1, axis=0), None)
    a, _ = greedy.act(copies.obs)
    pending = copies.begin_step(a)
    winners = np.full((P + 1, copies.O), NO_WINNER)
    winners[np.arange(P), slots] = bees
    copies.end_step(pending, winners=winners)
    play(copies, NoAdoption(greedy))
    pollen = copies.stats["pollen"]
    return (pollen[:P] > pollen[P] + rc.label_margin).astype(np.float32)


# ---------------------------------------------------------------------------- fit

def fit(net: RetaskNet, X: np.ndarray, Y: np.ndarray, rc: RetaskNetConfig,
        epochs: int | None = None) -> list[float]:
    """Minimise eq. 17 on (X, Y). -> mean loss per epoch."""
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
            ce = nn.functional.cross_entropy(net(x[idx]), y[idx])
            l2 = sum((p ** 2).sum() for p in net.parameters())
            loss = ce + rc.l2 * l2
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += float(ce.detach()) * len(idx)
        hist.append(tot / max(len(x), 1))
    net.eval()
    return hist


def label_seeds(rc: RetaskNetConfig, training_seed: int) -> list[int]:
    """The seeds of the label scenarios: 900,000 + i, shifted by the net's and the
    learners' seeds."""
    return [rc.seed * 7919 + training_seed * 1_000_003 + 900_000 + i
            for i in range(rc.label_scenarios)]


def train_retask(world: Config, rc: RetaskNetConfig, training_seed: int,
                 log: Callable[[str], None] = print) -> tuple[RetaskNet, dict]:
    """Label `label_scenarios` scenarios and fit a fresh net. -> (net, report).
    `training_seed` is the learners' `training.seed`: their run's labels are its own."""
    torch.manual_seed(rc.seed)
    seeds = label_seeds(rc, training_seed)
    X, Y = counterfactual_labels(world, rc, seeds)
    log(f"retask: {len(Y)} counterfactual labels from {len(seeds)} scenarios, "
        f"{Y.mean() if len(Y) else 0:.2f} positive")
    n_val = len(Y) // 5
    net = build(rc)
    hist = fit(net, X[n_val:], Y[n_val:], rc)
    with torch.no_grad():
        pred = (net.p_adopt(torch.from_numpy(X[:n_val])) > world.retask.adopt_threshold).numpy()
    acc = float((pred == (Y[:n_val] > 0.5)).mean()) if n_val else float("nan")
    report = {"labels": len(Y), "positive": float(Y.mean()) if len(Y) else 0.0,
              "val_accuracy": acc, "final_ce": hist[-1] if hist else float("nan"),
              "label_seeds": [seeds[0], seeds[-1]]}
    log(f"retask: validation accuracy {acc:.3f} on {n_val} held-out pairs")
    return net, report
