"""Multi-head attention, the one block shared by the retasking net and the learners' encoders.

It lives at the bottom of the learners (bee_retask), so that bee_agents builds on it and
nothing here imports bee_agents. A module's parameter names come from its attributes
(`q`, `kv`, `o`), not from this file's place, so checkpoints are unaffected by where it is.
"""

from __future__ import annotations

import torch
from torch import nn


class MHA(nn.Module):
    """Multi-head attention (scaled dot product), lean enough for a per-agent forward pass
    well under a millisecond. `pad` (A, L) is True for keys to ignore."""

    def __init__(self, d: int, heads: int):
        super().__init__()
        self.h = heads
        self.q = nn.Linear(d, d)
        self.kv = nn.Linear(d, 2 * d)
        self.o = nn.Linear(d, d)

    def forward(self, q: torch.Tensor, kv: torch.Tensor,
                pad: torch.Tensor | None = None) -> torch.Tensor:
        A, Lq, d = q.shape
        L, h = kv.shape[1], self.h
        Q = self.q(q).view(A, Lq, h, d // h).transpose(1, 2)
        K, V = self.kv(kv).view(A, L, 2, h, d // h).permute(2, 0, 3, 1, 4)
        mask = None if pad is None else ~pad[:, None, None, :]
        out = nn.functional.scaled_dot_product_attention(Q, K, V, attn_mask=mask)
        return self.o(out.transpose(1, 2).reshape(A, Lq, d))
