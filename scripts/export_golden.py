"""Exports PyTorch reference values for the Rust layers (learners/tests/golden.rs).

The same small networks as learners::nn, built from torch.nn modules
(Linear, GRUCell, Sigmoid/Tanh, Adam), with random weights: forward
outputs, gradients of every parameter and of the inputs for the loss
sum(y * w), and one Adam step. Rust loads the weights and must reproduce
everything within the tolerances stated in the test.

Usage: python scripts/export_golden.py  (writes learners/tests/golden/*.json)
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

OUT = Path(__file__).resolve().parent.parent / "learners" / "tests" / "golden"


class Recurrent(torch.nn.Module):
    """FC -> ReLU -> GRUCell -> FC -> activation, over a sequence; output of the last step."""

    def __init__(self, i: int, h: int, o: int, act: str) -> None:
        super().__init__()
        self.fc = torch.nn.Linear(i, h)
        self.gru = torch.nn.GRUCell(h, h)
        self.head = torch.nn.Linear(h, o)
        self.act = act

    def forward(self, xs: list[torch.Tensor], h: torch.Tensor) -> torch.Tensor:
        for x in xs:
            h = self.gru(torch.relu(self.fc(x)), h)
        y = self.head(h)
        return {"identity": y, "sigmoid": torch.sigmoid(y), "tanh": torch.tanh(y)}[self.act]


def tensors(module: torch.nn.Module) -> dict:
    return {k: v.detach().reshape(-1).tolist() for k, v in module.state_dict().items()}


def grads(module: torch.nn.Module) -> dict:
    return {k: p.grad.reshape(-1).tolist() for k, p in module.named_parameters()}


def recurrent_case(dtype: torch.dtype, act: str, seq: int) -> dict:
    torch.manual_seed(7)
    b, i, h, o = 3, 5, 4, 2
    net = Recurrent(i, h, o, act).to(dtype)
    xs = [torch.randn(b, i, dtype=dtype, requires_grad=True) for _ in range(seq)]
    h0 = torch.randn(b, h, dtype=dtype)
    w = torch.randn(b, o, dtype=dtype)
    y = net(xs, h0)
    (y * w).sum().backward()
    return {
        "dtype": str(dtype).removeprefix("torch."),
        "activation": act,
        "dims": [b, i, h, o, seq],
        "weights": tensors(net),
        "inputs": [x.detach().reshape(-1).tolist() for x in xs],
        "h0": h0.reshape(-1).tolist(),
        "w": w.reshape(-1).tolist(),
        "output": y.detach().reshape(-1).tolist(),
        "grads": grads(net),
        "dx_last": xs[-1].grad.reshape(-1).tolist(),
    }


def mlp_case() -> dict:
    torch.manual_seed(8)
    widths = [5, 6, 6, 6, 3]
    layers = []
    for a, c in zip(widths[:-1], widths[1:], strict=True):
        layers += [torch.nn.Linear(a, c), torch.nn.ReLU()]
    net = torch.nn.Sequential(*layers[:-1]).double()
    x = torch.randn(4, 5, dtype=torch.float64)
    w = torch.randn(4, 3, dtype=torch.float64)
    y = net(x)
    (y * w).sum().backward()
    # nn.Sequential names layers 0, 2, 4, 6 (ReLUs in between); Rust names them 0..3.
    rename = {f"{2 * k}.{p}": f"layers.{k}.{p}" for k in range(4) for p in ("weight", "bias")}
    return {
        "widths": widths,
        "weights": {rename[k]: v for k, v in tensors(net).items()},
        "x": x.reshape(-1).tolist(),
        "w": w.reshape(-1).tolist(),
        "output": y.detach().reshape(-1).tolist(),
        "grads": {rename[k]: v for k, v in grads(net).items()},
    }


def adam_case() -> dict:
    torch.manual_seed(9)
    p = torch.nn.Parameter(torch.randn(6, dtype=torch.float64))
    start = p.detach().clone()
    opt = torch.optim.Adam([p], lr=1e-2)
    gs = [torch.randn(6, dtype=torch.float64) for _ in range(3)]
    for g in gs:
        p.grad = g.clone()
        opt.step()
    return {"lr": 1e-2, "start": start.tolist(), "grads": [g.tolist() for g in gs], "after": p.detach().tolist()}


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    cases = [recurrent_case(torch.float64, a, 3) for a in ("identity", "sigmoid", "tanh")]
    cases.append(recurrent_case(torch.float32, "sigmoid", 2))
    (OUT / "recurrent.json").write_text(json.dumps(cases))
    (OUT / "mlp.json").write_text(json.dumps(mlp_case()))
    (OUT / "adam.json").write_text(json.dumps(adam_case()))
    print(f"wrote golden values of torch {torch.__version__} to {OUT}")


if __name__ == "__main__":
    main()
