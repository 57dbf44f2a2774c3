"""The coordinator-worker hierarchy of sec. 4.2: goals, the goal masks, and the worker network.

Masking is exact. The coordinator chooses among the goals whose valid set (eq. 14) is not
empty under the observation's action mask (plus, where configured, the resource-aware mask of
sec. 4.7); the worker chooses among `action_mask` intersected with A_valid(g). Masked entries
are -inf before any argmax or softmax, so no masked action can be chosen whatever the values.
"""

from __future__ import annotations

import torch
from torch import nn

from bee_retask.attention import MHA
from bee_sim.core import DO_NOTHING, GROOM_OFFLOAD, GROOM_RECHARGE, HARVEST
from bee_sim.core.features import BeeFeature as Bee

from .encoders import Encoded, ObsTensors, constant, mlp, null_keys

HARVEST_ASSIGNED, GOAL_OFFLOAD, GOAL_RECHARGE, GOAL_NOTHING = 0, 1, 2, 3   # eq. 12
GOALS = ("HARVEST_ASSIGNED", "GROOM_OFFLOAD", "GROOM_RECHARGE", "DO_NOTHING")
N_GOALS = len(GOALS)
NEG = float("-inf")


def valid_sets(n_actions: int, split: bool = False) -> torch.Tensor:
    """(4, 3 + K) bool: A_valid(g) of eq. 14 for each goal. Read literally, both groom goals
    share {offload, recharge}; with `split` (`groom_sets: split`), GROOM_OFFLOAD is
    {offload} and GROOM_RECHARGE {recharge}, so a goal means the one action it names."""
    v = torch.zeros(N_GOALS, n_actions, dtype=torch.bool)
    v[HARVEST_ASSIGNED, HARVEST:] = True
    if split:
        v[GOAL_OFFLOAD, GROOM_OFFLOAD] = v[GOAL_RECHARGE, GROOM_RECHARGE] = True
    else:
        v[GOAL_OFFLOAD, [GROOM_OFFLOAD, GROOM_RECHARGE]] = True
        v[GOAL_RECHARGE, [GROOM_OFFLOAD, GROOM_RECHARGE]] = True
    v[GOAL_NOTHING, DO_NOTHING] = True
    return v


@constant
def _valid_sets(n_actions: int, split: bool, device: torch.device) -> torch.Tensor:
    return valid_sets(n_actions, split).to(device)


# per goal: whether A_valid(g) holds a harvest action / one of the three fixed actions
USES_HARVEST = tuple(valid_sets(HARVEST + 1)[:, HARVEST:].any(1).tolist())
USES_FIXED = tuple(valid_sets(HARVEST + 1)[:, :HARVEST].any(1).tolist())


def worker_blocks(goal: torch.Tensor) -> tuple[bool, bool]:
    """(harvest, fixed): whether some row's A_valid(goal) holds a harvest action / a fixed
    one, i.e. which blocks of the worker's scores an argmax inside worker_mask can pick."""
    present = set(goal.tolist())
    return any(USES_HARVEST[g] for g in present), any(USES_FIXED[g] for g in present)


def goal_mask(o: ObsTensors, resource_aware: bool, split: bool = False) -> torch.Tensor:
    """(A, 4) bool: goals with a non-empty valid set (valid_sets(split)) under the action
    mask; with `resource_aware`, also no GROOM_OFFLOAD with an empty load and no
    GROOM_RECHARGE at full energy (sec. 4.7's m_t). DO_NOTHING is always allowed, so a row
    is never empty."""
    am = o.action_mask
    m = (am[:, None, :] & _valid_sets(am.shape[1], split, am.device)).any(-1)
    if resource_aware:
        alive = o.bee[:, Bee.TERMINATED] < 0.5
        m[:, GOAL_OFFLOAD] &= (o.bee[:, Bee.LOAD] > 0) & alive
        m[:, GOAL_RECHARGE] &= (o.bee[:, Bee.ENERGY] < 1) & alive
    m[:, GOAL_NOTHING] = True
    return m


def worker_mask(o: ObsTensors, goal: torch.Tensor, split: bool = False) -> torch.Tensor:
    """(A, 3 + K) bool: action_mask intersected with A_valid(goal)."""
    v = _valid_sets(o.action_mask.shape[1], split, goal.device)[goal]
    return o.action_mask & v


def masked(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return values.masked_fill(~mask, NEG)


def greedy_actions(worker: Worker, e: Encoded, o: ObsTensors, goal: torch.Tensor,
                   blocks: tuple[bool, bool] | None = None, split: bool = False
                   ) -> torch.Tensor:
    """(A,) the worker's argmax inside worker_mask(o, goal, split), computing only the score
    blocks it can pick (`blocks`, worker_blocks(goal) unless given)."""
    q = worker(e, o, goal, worker_blocks(goal) if blocks is None else blocks)
    return masked(q, worker_mask(o, goal, split)).argmax(-1)


def context(o: ObsTensors) -> torch.Tensor:
    """c_t = [E_t / E_max, L_t / L_max, t / T] (sec. 4.6)."""
    return o.bee[:, [Bee.ENERGY, Bee.LOAD, Bee.TIME]]


class Worker(nn.Module):
    """Per-action scores for (s_t, g_t): the three-stage attention cascade of sec. 4.6.

    Bee tokens {h_bee, z, W g_emb} -> bee-self attention -> pooled v~; bee-flower cross
    attention (query v~) -> C_t; flower-self attention -> F~_j. Harvest scores are
    MLP_Q([v~; C_t; F~_j; g_emb]); the three fixed actions are MLP_fixed([v~; C_t; g_emb]).
    With `shaping`, harvest scores get the distance-aware term of sec. 4.6:
    Delta Q_j = 1[d_j <= d_harvest] + tanh(MLP_dist(d_j)) * lambda_dist, lambda_dist learnable.
    """

    def __init__(self, d: int, heads: int, shaping: bool, grid: int):
        super().__init__()
        self.grid = grid
        self.goal_emb = nn.Embedding(N_GOALS, d // 2)
        self.goal_tok = nn.Linear(d // 2, d)
        self.bee_self = MHA(d, heads)
        self.cross = MHA(d, heads)
        self.flower_self = MHA(d, heads)
        self.null = nn.Parameter(torch.zeros(d))
        self.q_harvest = mlp(3 * d + d // 2, d, 1)
        self.q_fixed = mlp(2 * d + d // 2, d, HARVEST)
        self.shaping = shaping
        if shaping:
            self.dist_mlp = mlp(1, 16, 1)
            self.lambda_dist = nn.Parameter(torch.tensor(1.0))

    def forward(self, e: Encoded, o: ObsTensors, goal: torch.Tensor,
                blocks: tuple[bool, bool] | None = None) -> torch.Tensor:
        """-> (A, 3 + K) scores. `blocks` (harvest, fixed), for acting only (an argmax inside
        worker_mask, no backward): a block not asked for is left -inf instead of computed
        (worker_blocks says which an argmax can pick). Every score that is computed is the
        same number either way."""
        A, K = e.flowers.shape[:2]
        g = self.goal_emb(goal)                                          # (A, d/2)
        bees = torch.stack([e.h_bee, e.z, self.goal_tok(g)], dim=1)      # (A, 3, d)
        b_att = self.bee_self(bees, bees)
        v = b_att.mean(1)                                                # v~_t
        acting = blocks is not None
        harvest, fixed = blocks if acting else (True, True)
        keys = null_keys(e.flowers, o.task_mask, self.null)
        c = self.cross(v[:, None], *keys)[:, 0]                          # C_t
        if not harvest:
            q_h = v.new_full((A, K), NEG)
        else:
            if not acting:   # its own key set: the backward graph (its float sums) as before
                keys = null_keys(e.flowers, o.task_mask, self.null)
            f = self.flower_self(e.flowers, *keys)                       # F~
            per = torch.cat([v[:, None].expand(-1, K, -1), c[:, None].expand(-1, K, -1), f,
                             g[:, None].expand(-1, K, -1)], dim=-1)
            q_h = self.q_harvest(per)[..., 0]                            # (A, K)
            if self.shaping:
                dn = (e.dist / self.grid)[..., None]
                q_h = q_h + e.in_reach + torch.tanh(self.dist_mlp(dn))[..., 0] * self.lambda_dist
        q_f = (self.q_fixed(torch.cat([v, c, g], dim=-1)) if fixed      # (A, 3)
               else v.new_full((A, HARVEST), NEG))
        return torch.cat([q_f, q_h], dim=-1)                             # (A, 3 + K)
