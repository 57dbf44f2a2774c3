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

import functools

import numpy as np

from bee_sim.config import Config
from bee_sim.core import Observation
from bee_sim.core.features import BeeFeature as Bee
from bee_sim.core.features import FlowerFeature as Fl
from bee_sim.core.reach import column_gap, column_gap_at, steps_until_reach, steps_until_reach_at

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

    Written into one float32 array, column by column: each numpy call's overhead, not its
    arithmetic, is the cost at the sizes here. Every value is computed in float64 and cast
    once, as by `astype(np.float32)`."""
    g = world.env.grid
    g1 = g - 1
    bee, orph = obs.bee, obs.orphans
    B, N, O, _ = orph.shape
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
    feats[..., SLICES["context"]] = _context(obs, world, rc)[:, :, None]
    return feats, eligible_pairs(obs)


def eligible_features(obs: Observation, world: Config,
                      rc: RetaskNetConfig) -> tuple[np.ndarray, np.ndarray]:
    """-> eligible (B, N, O) bool, and the features of the eligible pairs (P, DIM) float32:
    `pair_features(...)[0][eligible]`, what the retasking network scores.

    For one bee (an agent process, each step with orphans) only its eligible pairs are
    computed, the path features in Python: the same float32 values for about half the time
    (issue 12; tests/test_retask_net.py checks they agree)."""
    if obs.bee.shape[0] * obs.bee.shape[1] != 1:
        feats, eligible = pair_features(obs, world, rc)
        return eligible, feats[eligible]
    eligible = eligible_pairs(obs)
    at = np.flatnonzero(eligible[0, 0])
    feats = np.empty((at.size, DIM), np.float32)
    if not at.size:
        return eligible, feats
    g = world.env.grid
    g1 = g - 1
    orph = obs.orphans[0, 0, at]
    feats[:, SLICES["bee"]] = obs.bee[0, 0, BEE_COLUMNS]
    feats[:, SLICES["flower"]] = orph
    row, col = np.rint(obs.bee[0, 0, [Bee.Y, Bee.X]] * g1).astype(np.int64).tolist()
    f_cell = np.rint(orph[:, [Fl.Y, Fl.X]] * g1).astype(np.int64)
    theta, s_path, s_never = _path_tables(g, rc.path_scale, rc.unreachable_detour)
    path = []
    for f_row, f_col in f_cell.tolist():
        steps = steps_until_reach_at(row, col, f_row, f_col, g)
        path.append(((column_gap_at(col, f_col, g) + abs(row - f_row)) / g,
                     theta[abs(f_row - row)][(f_col - col) % g],
                     s_path[steps] if steps >= 0 else s_never))
    feats[:, SLICES["path"]] = path
    feats[:, SLICES["context"]] = _context_one(obs, world, rc)
    return eligible, feats


def warm_tables(world: Config, rc: RetaskNetConfig) -> None:
    """Make the world's path tables now (about 0.4 ms): at an agent's start, not at its
    first orphan, a step every agent meets at once."""
    _path_tables(world.env.grid, rc.path_scale, rc.unreachable_detour)


@functools.cache
def _path_tables(g: int, path_scale: float,
                 unreachable_detour: float) -> tuple[list[list[float]], list[float], float]:
    """theta by (row gap, forward column gap) and s_path by forward steps (and for a row that
    never reaches), for one grid: numpy's own arctan2 and exp on the same float64 inputs as
    pair_features, elementwise, so a look-up is the same bits as computing it there."""
    rows, cols = np.meshgrid(np.arange(g), np.arange(g), indexing="ij")
    theta = np.arctan2(rows, cols) / (np.pi / 2)
    detours = np.array([*range(g), unreachable_detour * g], np.float64)
    s_path = np.exp(-detours / path_scale).tolist()
    return theta.tolist(), s_path[:g], s_path[g]


def _context_one(obs: Observation, world: Config, rc: RetaskNetConfig) -> list[float]:
    """`_context` of one bee, counted in Python; the thresholds are compared in float32 and
    the urgencies summed by numpy, as the array form does."""
    tasks = obs.tasks[0, 0]
    K = tasks.shape[0]
    open_ = (obs.task_mask[0, 0] > 0) & (tasks[:, Fl.HARVESTED] < 0.5)
    at = np.flatnonzero(open_)
    n_open = at.size
    u_sum = float(np.where(open_, tasks[:, Fl.URGENCY], 0.0).sum())
    urgent = float(np.float32(rc.urgent_above))
    high = float(np.float32(max(world.flowers.priorities)))
    n_urgent = n_high = 0
    for u, pr in tasks[at][:, [Fl.URGENCY, Fl.PRIORITY]].tolist():
        n_urgent += u >= urgent
        n_high += pr >= high
    w = n_open + 0.5 * n_urgent + 0.3 * n_high
    return [n_open / K, u_sum / max(n_open, 1), w / K, 1.0 - float(obs.bee[0, 0, Bee.LOAD])]


def _context(obs: Observation, world: Config, rc: RetaskNetConfig) -> np.ndarray:
    """(B, N, 4) float32: each bee's context features [|T_i|; u_bar_i; w_i; c_i]."""
    tasks = obs.tasks
    K = tasks.shape[2]
    open_ = (obs.task_mask > 0) & (tasks[..., Fl.HARVESTED] < 0.5)
    n_open = open_.sum(-1)
    urgency = tasks[..., Fl.URGENCY]
    u_bar = np.where(open_, urgency, 0.0).sum(-1) / np.maximum(n_open, 1)
    n_urgent = (open_ & (urgency >= rc.urgent_above)).sum(-1)
    n_high = (open_ & (tasks[..., Fl.PRIORITY] >= max(world.flowers.priorities))).sum(-1)
    w = n_open + 0.5 * n_urgent + 0.3 * n_high
    ctx = np.empty((*n_open.shape, CONTEXT_DIM), np.float32)
    tasks_open, urgency_mean, workload, capacity = range(CONTEXT_DIM)
    ctx[..., tasks_open] = n_open / K
    ctx[..., urgency_mean] = u_bar
    ctx[..., workload] = w / K
    ctx[..., capacity] = 1.0 - obs.bee[..., Bee.LOAD]
    return ctx


def eligible_pairs(obs: Observation) -> np.ndarray:
    """(B, N, O) bool: a listed orphan, the bee active, a free task slot."""
    alive = obs.bee[..., Bee.TERMINATED] < 0.5
    room = obs.task_mask.sum(-1) < obs.tasks.shape[2]
    return (obs.orphan_mask > 0) & (alive & room)[..., None]
