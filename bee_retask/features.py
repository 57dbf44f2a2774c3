"""Features of one (candidate bee, orphaned flower) pair, from the bee's own observation (sec. 4.8).

    bee      x_bee: the bee's 6 observation features of Table 3 (not STEPS_LEFT)
    flower   x_o: the orphan's 9 observation features (position, window, priority, hard flag,
             urgency, in-reach for this bee)
    path     [d_norm; theta_dev; s_path]: wrapped Manhattan distance / g; the angle between the
             bee's heading (+x, it only moves forward) and the flower, / (pi/2); and
             s_path = exp(-Delta_d / path_scale), Delta_d the forward steps until the flower is
             in reach (`unreachable_detour` laps' worth of steps when its row never reaches it)
    context  [|T_i|; u_bar_i; w_i; c_i]: open tasks / K; their mean urgency;
             w_i = |T_i| + 0.5 n_urgent + 0.3 n_high (/ K); remaining pollen capacity 1 - load

`eligible` marks the pairs a bee may claim: a listed orphan, the bee active, a free task slot.
"""

from __future__ import annotations

import numpy as np

from bee_sim.config import Config
from bee_sim.core import Observation
from bee_sim.core.features import BeeFeature as Bee
from bee_sim.core.features import FlowerFeature as Fl
from bee_sim.core.reach import column_gap, steps_until_reach

from .config import RetaskNetConfig

BEE_COLUMNS = [Bee.X, Bee.Y, Bee.LOAD, Bee.TERMINATED, Bee.ENERGY, Bee.TIME]
BEE_DIM, FLOWER_DIM, PATH_DIM, CONTEXT_DIM = len(BEE_COLUMNS), len(Fl), 3, 4
DIM = BEE_DIM + FLOWER_DIM + PATH_DIM + CONTEXT_DIM
SLICES = {"bee": slice(0, BEE_DIM),
          "flower": slice(BEE_DIM, BEE_DIM + FLOWER_DIM),
          "path": slice(BEE_DIM + FLOWER_DIM, BEE_DIM + FLOWER_DIM + PATH_DIM),
          "context": slice(BEE_DIM + FLOWER_DIM + PATH_DIM, DIM)}


def pair_features(obs: Observation, world: Config,
                  rc: RetaskNetConfig) -> tuple[np.ndarray, np.ndarray]:
    """-> features (B, N, O, DIM) float32, eligible (B, N, O) bool.

    Written into one float32 array, column by column: an agent calls this for its one bee
    each step with orphans, where each numpy call's overhead, not its arithmetic, is the
    cost. Every value is computed in float64 and cast once, as by `astype(np.float32)`."""
    g = world.env.grid
    g1 = g - 1
    bee, orph, tasks = obs.bee, obs.orphans, obs.tasks
    B, N, O, _ = orph.shape
    K = tasks.shape[2]
    feats = np.empty((B, N, O, DIM), np.float32)
    feats[..., SLICES["bee"]] = bee[..., BEE_COLUMNS][:, :, None]
    feats[..., SLICES["flower"]] = orph

    cell = np.rint(bee[..., [Bee.Y, Bee.X]] * g1).astype(np.int64)[:, :, None]  # (B, N, 1, 2)
    row, col = cell[..., 0], cell[..., 1]
    f_cell = np.rint(orph[..., [Fl.Y, Fl.X]] * g1).astype(np.int64)
    f_row, f_col = f_cell[..., 0], f_cell[..., 1]
    d_norm, theta, s_path = range(SLICES["path"].start, SLICES["path"].stop)
    feats[..., d_norm] = (column_gap(col, f_col, g) + np.abs(row - f_row)) / g
    feats[..., theta] = np.arctan2(np.abs(f_row - row), (f_col - col) % g) / (np.pi / 2)
    steps = steps_until_reach(row, col, f_row, f_col, g)
    detour = np.where(steps >= 0, steps, rc.unreachable_detour * g)
    feats[..., s_path] = np.exp(-detour / rc.path_scale)

    open_ = (obs.task_mask > 0) & (tasks[..., Fl.HARVESTED] < 0.5)
    n_open = open_.sum(-1)
    urgency = tasks[..., Fl.URGENCY]
    u_bar = np.where(open_, urgency, 0.0).sum(-1) / np.maximum(n_open, 1)
    n_urgent = (open_ & (urgency >= rc.urgent_above)).sum(-1)
    n_high = (open_ & (tasks[..., Fl.PRIORITY] >= max(world.flowers.priorities))).sum(-1)
    w = n_open + 0.5 * n_urgent + 0.3 * n_high
    tasks_open, urgency_mean, workload, capacity = range(SLICES["context"].start, DIM)
    feats[..., tasks_open] = (n_open / K)[..., None]
    feats[..., urgency_mean] = u_bar[..., None]
    feats[..., workload] = (w / K)[..., None]
    feats[..., capacity] = (1.0 - bee[..., Bee.LOAD])[..., None]
    return feats, eligible_pairs(obs)


def eligible_pairs(obs: Observation) -> np.ndarray:
    """(B, N, O) bool: a listed orphan, the bee active, a free task slot."""
    alive = obs.bee[..., Bee.TERMINATED] < 0.5
    room = obs.task_mask.sum(-1) < obs.tasks.shape[2]
    return (obs.orphan_mask > 0) & (alive & room)[..., None]
