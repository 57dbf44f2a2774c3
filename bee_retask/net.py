"""The retasking network of sec. 4.8: four encoders, 4-head attention, a two-way decision head.

    h_bee = MLP_bee(x_bee), h_flower = MLP_flower(x_o), h_path = MLP_path([d_norm; theta; s_path]),
    h_ctx = MLP_context([|T_i|; u_bar; w_i; c_i]);
    p_adopt = Softmax(MLP_decision(pool(MHA([h_bee; h_flower; h_path; h_ctx])))) in R^2,
    adopt = 1[p_adopt[1] > adopt_threshold] (retask.adopt_threshold, 0.5).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from bee_sim.config import Config
from bee_sim.core import Observation

from .attention import MHA
from .config import RetaskNetConfig
from .features import DIM, SLICES, eligible_features


def _mlp(n_in: int, d: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, d), nn.ReLU(), nn.Linear(d, d))


class RetaskNet(nn.Module):
    def __init__(self, d: int, heads: int):
        super().__init__()
        self.enc = nn.ModuleDict({k: _mlp(s.stop - s.start, d) for k, s in SLICES.items()})
        self.attn = MHA(d, heads)
        self.decision = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, 2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (..., DIM) -> logits (..., 2)."""
        lead = x.shape[:-1]
        x = x.reshape(-1, DIM)
        tok = torch.stack([self.enc[k](x[:, s]) for k, s in SLICES.items()], dim=1)   # (P, 4, d)
        att = self.attn(tok, tok)
        return self.decision((att + tok).mean(1)).reshape(*lead, 2)

    def p_adopt(self, x: torch.Tensor) -> torch.Tensor:
        return torch.softmax(self(x), dim=-1)[..., 1]


def build(rc: RetaskNetConfig) -> RetaskNet:
    return RetaskNet(rc.embed_dim, rc.heads)


@torch.no_grad()
def claim_scores(net: RetaskNet, obs: Observation, world: Config,
                 rc: RetaskNetConfig) -> np.ndarray | None:
    """Claim scores (B, N, O): p_adopt for eligible pairs, 0 elsewhere; None without orphans.
    The world adopts where the score exceeds retask.adopt_threshold (p_adopt > 0.5).
    `net` may be anything with the RetaskNet's p_adopt (the policy's traced one)."""
    if not obs.orphan_mask.any():
        return None
    eligible, feats = eligible_features(obs, world, rc)
    out = np.zeros(eligible.shape, dtype=np.float64)
    if feats.shape[0]:   # the network only where some pair may be claimed
        out[eligible] = net.p_adopt(torch.from_numpy(feats)).double().numpy()
    return out
