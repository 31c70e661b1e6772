"""The three planar constrained problems of the HCRL paper (Sec. 5.1, App. F.1).

Each problem is min_x f(x) subject to c(x) <= 0 (``kind="ineq"``) or c(x) = 0 (``kind="eq"``) over
x = (x, y) in R^2. ``f`` and ``c`` take tensors of shape [..., 2] and return [...]; ``value_and_grad``
gives their values and gradients for a batch of points with autograd.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch
from torch import Tensor

__all__ = ["PROBLEMS", "PlanarProblem", "get_problem"]


@dataclass(frozen=True)
class PlanarProblem:
    name: str
    f: Callable[[Tensor], Tensor]
    c: Callable[[Tensor], Tensor]
    kind: str  # "ineq": c(x) <= 0, "eq": c(x) = 0
    stated_optimum: tuple[float, float]  # the paper's stated optimal point (App. F.1)
    formula: str

    def violation(self, x: Tensor) -> Tensor:
        """max(c, 0) for an inequality, |c| for an equality."""
        c = self.c(x)
        return c.clamp(min=0.0) if self.kind == "ineq" else c.abs()

    def value_and_grad(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """(f, grad f, c, grad c) at a batch of points x [..., 2]."""
        with torch.enable_grad():
            x = x.detach().requires_grad_(True)
            f, c = self.f(x), self.c(x)
            grad_f = torch.autograd.grad(f.sum(), x, retain_graph=True)[0]  # points are independent:
            grad_c = torch.autograd.grad(c.sum(), x)[0]  # the gradient of the sum is each point's gradient
        return f.detach(), grad_f, c.detach(), grad_c


def _convex_f(x):
    return (x[..., 0] - 2) ** 2 + (x[..., 1] - 3) ** 2


def _convex_c(x):
    return x[..., 0] ** 2 + x[..., 1] - 4


def _nc1_f(x):
    u, v = x[..., 0] - 2, x[..., 1] - 1
    return u**4 - 3 * u**2 + v**4 - v**2


def _nc1_c(x):
    return x[..., 0] ** 2 - torch.cos(x[..., 1]) - 1


def _nc2_f(x):
    u, v = x[..., 0] - 2, x[..., 1] - 1
    return u**4 - 3 * u**2 + v**4 - 2 * v**2 + 2 * torch.sin(3 * x[..., 0]) * torch.cos(3 * x[..., 1])


def _nc2_c(x):
    return x[..., 0] ** 2 + 0.5 * torch.sin(2 * x[..., 1]) - 1.2 * torch.cos(1.5 * x[..., 0]) - 1


PROBLEMS: dict[str, PlanarProblem] = {
    "convex": PlanarProblem(
        "convex", _convex_f, _convex_c, "ineq", (1.165, 2.642),
        "min (x-2)^2 + (y-3)^2  s.t.  x^2 + y - 4 <= 0",
    ),
    "nonconvex1": PlanarProblem(
        "nonconvex1", _nc1_f, _nc1_c, "ineq", (0.764, 2.0),
        "min (x-2)^4 - 3(x-2)^2 + (y-1)^4 - (y-1)^2  s.t.  x^2 - cos y - 1 <= 0",
    ),
    "nonconvex2": PlanarProblem(
        "nonconvex2", _nc2_f, _nc2_c, "eq", (1.128, 1.755),
        "min (x-2)^4 - 3(x-2)^2 + (y-1)^4 - 2(y-1)^2 + 2 sin 3x cos 3y  s.t.  x^2 + 0.5 sin 2y - 1.2 cos 1.5x - 1 = 0",
    ),
}


def get_problem(name: str) -> PlanarProblem:
    try:
        return PROBLEMS[name]
    except KeyError:
        raise ValueError(f"unknown planar problem {name!r}; available: {sorted(PROBLEMS)}") from None
