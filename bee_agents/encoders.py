"""The spatiotemporal encoder stack of sec. 4.3-4.5, shared by the DDQN and PG agents.

Input is one bee's local observation (its own features, its own task set), flattened over
batch and bees: A = B * N agents. Nothing here looks at another bee's slice, so a bee in its
own ROS 2 process computes exactly what the batched trainer computes for it.

    SpatialEncoder   sinusoidal position encoding (eq. 13, omega_k = 2^k) + the five distance
                     statistics, fused by a learned sigmoid gate; the harvestability flag h_j
                     is the observation's `in_reach` feature and enters the flower MLP.
    TemporalEncoder  log-spaced sinusoidal time embedding -> MLP_time = t_embed; per-flower
                     urgency u_j and hard flag w_j come with the observation (the core computes
                     u_j = 1 - max(0, t_max - t)/T once, for every layer).
    TaskAwareEncoder h_bee = MLP_bee(x_bee) + s_spatial + t_embed;
                     h_tasks = Attention(q, {MLP_task([x_flower; u_j; w_j; h_j]) + s_spatial_j})
                     with a learnable query q (permutation invariant, any task-set size);
                     z = MLP_z([h_bee; h_tasks]).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields

import numpy as np
import torch
from torch import nn

from bee_retask.attention import MHA
from bee_sim.core import Observation
from bee_sim.core.features import BeeFeature as Bee
from bee_sim.core.features import FlowerFeature as Fl

from .config import AgentConfig

BEE_IN = (Bee.X, Bee.Y, Bee.LOAD, Bee.TERMINATED, Bee.ENERGY)   # x_bee in R^5 (Table 3)
BEE_IDX = list(BEE_IN)


def _columns(idx: list[int]) -> list[int] | slice:
    """Feature indices as a slice where they are consecutive: a view, not a gather."""
    run = list(range(idx[0], idx[0] + len(idx)))
    return slice(idx[0], idx[0] + len(idx)) if idx == run else idx


BEE_XY, FL_XY = _columns([Bee.X, Bee.Y]), _columns([Fl.X, Fl.Y])


@dataclass
class ObsTensors:
    """One observation as flat tensors: A = B * N agents."""
    bee: torch.Tensor          # (A, 7) float, BEE_FEATURES
    tasks: torch.Tensor        # (A, K, 9) float
    task_mask: torch.Tensor    # (A, K) bool
    action_mask: torch.Tensor  # (A, 3 + K) bool


OBS_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(ObsTensors))


def obs_tensors(obs: Observation) -> ObsTensors:
    """Flatten an Observation's (B, N, ...) arrays to (B * N, ...) tensors."""
    B, N = obs.bee.shape[:2]
    A = B * N
    return ObsTensors(
        bee=torch.from_numpy(np.ascontiguousarray(obs.bee.reshape(A, -1), dtype=np.float32)),
        tasks=torch.from_numpy(np.ascontiguousarray(obs.tasks.reshape(A, *obs.tasks.shape[2:]),
                                                    dtype=np.float32)),
        task_mask=torch.from_numpy(obs.task_mask.reshape(A, -1) > 0),
        action_mask=torch.from_numpy(obs.action_mask.reshape(A, -1) > 0))


def constant(build):
    """Memoise `build(*hashable args) -> tensor`: one tensor per argument tuple, built outside
    inference mode (so training may use it too). Callers must never write to it. Sizes may
    come as 0-dim tensors (torch.jit.trace records them so); they count as their int."""
    @functools.cache
    def cached(*args):
        with torch.inference_mode(False), torch.no_grad():
            return build(*args)

    def get(*args):
        return cached(*(int(a) if isinstance(a, torch.Tensor) else a for a in args))
    return get


@constant
def off_diagonal(n: int, device: torch.device) -> torch.Tensor:
    """(n, n) bool, False on the diagonal: each entity's "other entities"."""
    return ~torch.eye(n, dtype=torch.bool, device=device)


@constant
def share_frequencies(n: int, device: torch.device) -> torch.Tensor:
    """pi * 2^k, k < n: the frequencies of `bee_freqs` for a share in [0, 1]."""
    return math.pi * 2.0 ** torch.arange(n, dtype=torch.float32, device=device)


def mlp(n_in: int, n_hidden: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, n_hidden), nn.ReLU(), nn.Linear(n_hidden, n_out))


def wrapped_distance(ax, ay, bx, by, grid: int) -> torch.Tensor:
    """Manhattan distance in cells with wrapping columns (the reach metric of docs/rules.md)."""
    dx = (ax - bx).abs()
    dx = torch.minimum(dx, grid - dx)
    return dx + (ay - by).abs()


class SpatialEncoder(nn.Module):
    """s_spatial = alpha * h_pos + (1 - alpha) * h_dist, per entity (sec. 4.4)."""

    def __init__(self, d: int, grid: int, n_freqs: int, harvest_range: float):
        super().__init__()
        self.grid, self.harvest_range = grid, harvest_range
        self.register_buffer("omega", 2.0 ** torch.arange(n_freqs, dtype=torch.float32))
        self.pos = nn.Linear(4 * n_freqs, d)
        self.dist = nn.Sequential(nn.Linear(5, d), nn.ReLU())
        self.gate = nn.Linear(2 * d, d)

    def position_encoding(self, xy_cells: torch.Tensor) -> torch.Tensor:
        """Eq. 13: sin / cos of p * omega_k / g for p = x and p = y."""
        arg = xy_cells[..., :, None] * self.omega / self.grid          # (..., 2, F)
        return torch.cat([arg.sin(), arg.cos()], dim=-1).flatten(-2)   # (..., 4F)

    def pairwise_distance(self, xy: torch.Tensor) -> torch.Tensor:
        """(..., n, n) wrapped distances in cells between the n entities."""
        return wrapped_distance(xy[..., :, None, 0], xy[..., :, None, 1],
                                xy[..., None, :, 0], xy[..., None, :, 1], self.grid)

    def distance_stats(self, xy: torch.Tensor, valid: torch.Tensor,
                       d: torch.Tensor | None = None,
                       off: torch.Tensor | None = None) -> torch.Tensor:
        """Five statistics of each entity's distances to the other valid entities:
        min, mean, max, std (normalised by g) and the fraction within harvest range.
        `d` is pairwise_distance(xy) where the caller has it already; `off` the (n, n)
        off-diagonal mask (the ONNX export builds its own, of any n). The reductions keep
        their axis, so the five join as columns (in ONNX one Concat, not a stack)."""
        if d is None:
            d = self.pairwise_distance(xy)
        n = xy.shape[-2]
        other = valid[..., None, :] & (off_diagonal(n, xy.device) if off is None else off)
        weight = other.to(xy.dtype)
        n_other = weight.sum(-1, keepdim=True)
        cnt = n_other.clamp(min=1)
        dn = d / self.grid
        mean = (dn * weight).sum(-1, keepdim=True) / cnt
        dev = dn - mean
        var = (dev * dev * weight).sum(-1, keepdim=True) / cnt
        big = torch.finfo(xy.dtype).max
        dmin = torch.where(other, dn, big).amin(-1, keepdim=True)
        dmax = torch.where(other, dn, -big).amax(-1, keepdim=True)
        near = ((d <= self.harvest_range) & other).sum(-1, keepdim=True) / cnt
        stats = torch.cat([dmin, mean, dmax, var.sqrt(), near], dim=-1)
        return torch.where(n_other > 0, stats, torch.zeros_like(stats))

    def forward(self, xy_cells: torch.Tensor, valid: torch.Tensor,
                d: torch.Tensor | None = None) -> torch.Tensor:
        h_pos = self.pos(self.position_encoding(xy_cells))
        h_dist = self.dist(self.distance_stats(xy_cells, valid, d))
        alpha = torch.sigmoid(self.gate(torch.cat([h_pos, h_dist], dim=-1)))
        return alpha * h_pos + (1 - alpha) * h_dist


class TemporalEncoder(nn.Module):
    """t_embed = MLP_time(sinusoids of t at nu_k = exp(-k log(T_max) / (d/2))) (sec. 4.5).

    t is the observation's t/T times `time_scale` steps, so one network serves every horizon
    (all time features in the observation are fractions of T)."""

    def __init__(self, d: int, time_scale: float):
        super().__init__()
        self.time_scale = time_scale
        half = d // 2
        self.register_buffer("nu", torch.exp(-torch.arange(half, dtype=torch.float32)
                                             * math.log(time_scale) / half))
        self.mlp = mlp(2 * half, d, d)

    def forward(self, t_frac: torch.Tensor) -> torch.Tensor:
        arg = (t_frac * self.time_scale)[..., None] * self.nu
        return self.mlp(torch.cat([arg.sin(), arg.cos()], dim=-1))

    @staticmethod
    def flower_terms(tasks: torch.Tensor) -> torch.Tensor:
        """[u_j, w_j] per flower, as the observation carries them."""
        return tasks[..., [Fl.URGENCY, Fl.HARD]]


class AttentionPool(nn.Module):
    """Multi-head attention of a learnable query over a masked set, plus a learnable null
    entry that is always present (an empty task set pools to it, never to NaN)."""

    def __init__(self, d: int, heads: int, query_dim: int):
        super().__init__()
        self.query = nn.Parameter(torch.randn(query_dim) * 0.1)
        self.q_proj = nn.Linear(query_dim, d)
        self.null = nn.Parameter(torch.zeros(d))
        self.attn = MHA(d, heads)

    def forward(self, items: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        A = items.shape[0]
        q = self.q_proj(self.query).expand(A, 1, -1)
        return attend(self.attn, q, items, mask, self.null)[:, 0]


def null_keys(items: torch.Tensor, mask: torch.Tensor,
              null: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The keys of `attend`: (null entry + items (A, 1 + L, d), pad (A, 1 + L))."""
    A = items.shape[0]
    kv = torch.cat([null.expand(A, 1, -1), items], dim=1)
    pad = torch.cat([torch.zeros(A, 1, dtype=torch.bool, device=mask.device), ~mask], dim=1)
    return kv, pad


def attend(attn: MHA, q: torch.Tensor, items: torch.Tensor,
           mask: torch.Tensor, null: torch.Tensor) -> torch.Tensor:
    """attn(q, items) over the valid items and the null entry."""
    return attn(q, *null_keys(items, mask, null))


@dataclass
class Encoded:
    z: torch.Tensor         # (A, d) the state embedding
    h_bee: torch.Tensor     # (A, d)
    flowers: torch.Tensor   # (A, K, d) flower tokens
    dist: torch.Tensor      # (A, K) bee-to-flower distance in cells
    in_reach: torch.Tensor  # (A, K) the harvestability flag h_j


class TaskAwareEncoder(nn.Module):
    """z_i from x_bee and the task set (sec. 4.3), with the spatial and temporal encoders."""

    def __init__(self, d: int, heads: int, grid: int, enc: AgentConfig):
        super().__init__()
        self.grid = grid
        self.spatial = SpatialEncoder(d, grid, enc.pos_freqs, enc.harvest_range)
        self.temporal = TemporalEncoder(d, enc.time_scale)
        # `steps_left`: the steps remaining, embedded as t is (their share of
        # env.steps_left_scale steps, times time_scale)
        self.remaining = TemporalEncoder(d, enc.time_scale) if enc.steps_left else None
        # `bee_freqs`: x_bee with sinusoids of the load and energy shares, so that a sharp
        # rule on either (offload at 0.8) is one the MLP can fit (Fourier features)
        self.bee_freqs = enc.bee_freqs   # not a buffer: checkpoints from before it load as they are
        self.bee_mlp = mlp(len(BEE_IN) + 4 * enc.bee_freqs, d, d)
        self.task_mlp = mlp(len(Fl), d, d)  # [x_flower(6); u_j; w_j; h_j]
        self.pool = AttentionPool(d, heads, enc.query_dim)
        self.z_mlp = mlp(2 * d, d, d)

    def bee_input(self, bee: torch.Tensor) -> torch.Tensor:
        """MLP_bee's input: x_bee, and with `bee_freqs` its load and energy as sinusoids."""
        x = bee[:, BEE_IDX]
        if not self.bee_freqs:
            return x
        omega = share_frequencies(self.bee_freqs, bee.device)
        arg = (bee[:, [Bee.LOAD, Bee.ENERGY]][..., None] * omega).flatten(-2)
        return torch.cat([x, arg.sin(), arg.cos()], dim=-1)

    def time_embedding(self, bee: torch.Tensor) -> torch.Tensor:
        """t_embed of t / T, plus that of the steps remaining with `steps_left`."""
        t_embed = self.temporal(bee[:, Bee.TIME])
        if self.remaining is not None:
            t_embed = t_embed + self.remaining(bee[:, Bee.STEPS_LEFT])
        return t_embed

    def forward(self, o: ObsTensors) -> Encoded:
        g1 = self.grid - 1
        bee_xy = o.bee[:, BEE_XY] * g1                                  # (A, 2) cells
        fl_xy = o.tasks[..., FL_XY] * g1                                # (A, K, 2)
        live = o.task_mask & (o.tasks[..., Fl.HARVESTED] < 0.5)         # open tasks
        # spatial: the bee and its open flowers form one entity set
        xy = torch.cat([bee_xy[:, None], fl_xy], dim=1)
        valid = torch.cat([torch.ones_like(live[:, :1]), live], dim=1)
        d = self.spatial.pairwise_distance(xy)                          # (A, 1 + K, 1 + K)
        s = self.spatial(xy, valid, d)
        s_bee, s_fl = s[:, 0], s[:, 1:]
        h_bee = self.bee_mlp(self.bee_input(o.bee)) + s_bee + self.time_embedding(o.bee)
        flowers = self.task_mlp(o.tasks) + s_fl
        h_tasks = self.pool(flowers, o.task_mask)
        z = self.z_mlp(torch.cat([h_bee, h_tasks], dim=-1))
        dist = d[:, 0, 1:]                  # the bee's row: the same elementwise sums, once
        return Encoded(z=z, h_bee=h_bee, flowers=flowers, dist=dist,
                       in_reach=o.tasks[..., Fl.IN_REACH])
