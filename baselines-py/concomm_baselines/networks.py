"""The paper's network shape for every algorithm (section 6.1): FC 64, ReLU,
GRU 64, output layer; or an MLP (FC 64, ReLU, FC 64, ReLU, output layer).

Recurrent networks take and return a hidden state; the MLP ignores it
(returns zeros), so the algorithms are written once for both.
"""

from __future__ import annotations

import torch
from torch import nn


class Trunk(nn.Module):
    """``forward(x, h) -> (y, h_next)``; ``kind`` is ``"gru"`` or ``"mlp"``."""

    def __init__(self, inputs: int, outputs: int, hidden: int = 64, kind: str = "gru") -> None:
        super().__init__()
        self.kind, self.hidden = kind, hidden
        self.fc = nn.Linear(inputs, hidden)
        self.mid = nn.GRUCell(hidden, hidden) if kind == "gru" else nn.Linear(hidden, hidden)
        self.head = nn.Linear(hidden, outputs)

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.relu(self.fc(x))
        if self.kind == "gru":
            h = self.mid(z, h)
            return self.head(h), h
        return self.head(torch.relu(self.mid(z))), torch.zeros_like(h)
