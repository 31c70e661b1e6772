"""The three planar constrained problems of the HCRL paper (Sec. 5.1, App. F.1), and problems with several
constraints (issue 40).

Each problem is min_x f(x) subject to c(x) <= 0 (``kind="ineq"``) or c(x) = 0 (``kind="eq"``) over
x = (x, y) in R^2. ``f`` and ``c`` take tensors of shape [..., 2]; ``f`` returns [...] and ``c`` returns [...]
(one constraint: the paper's problems, :data:`PROBLEMS`) or [..., K] (K inequality constraints c_k(x) <= 0:
:data:`PROBLEMS_K`). ``value_and_grad`` gives their values and gradients for a batch of points with autograd.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch
from torch import Tensor

__all__ = ["ALL_PROBLEMS", "PROBLEMS", "PROBLEMS_K", "PlanarProblem", "get_problem"]


@dataclass(frozen=True)
class PlanarProblem:
    name: str
    f: Callable[[Tensor], Tensor]
    c: Callable[[Tensor], Tensor]
    kind: str  # "ineq": c(x) <= 0, "eq": c(x) = 0
    stated_optimum: tuple[float, float] | None  # the paper's stated optimal point (App. F.1); None: not in the paper
    formula: str

    def __post_init__(self) -> None:
        if self.kind not in ("ineq", "eq"):
            raise ValueError(f"kind must be 'ineq' or 'eq', got {self.kind!r}")
        if self.kind == "eq" and self.vector:
            raise ValueError(f"{self.name}: an equality problem has one constraint (c returns [...], not [..., K])")

    @property
    def vector(self) -> bool:
        """True when ``c`` returns [..., K] (K inequality constraints), False when it returns [...] (one)."""
        probe = torch.zeros(2, dtype=torch.float64)
        return self.c(probe).dim() == 1

    @property
    def num_constraints(self) -> int:
        """K: the number of constraints (1 for the paper's problems)."""
        return int(self.c(torch.zeros(2, dtype=torch.float64)).shape[-1]) if self.vector else 1

    def violation(self, x: Tensor) -> Tensor:
        """max(c, 0) for an inequality, |c| for an equality; with K constraints the largest max(c_k, 0). [...]"""
        c = self.c(x)
        if c.dim() == x.dim():  # K constraints [..., K]
            return c.clamp(min=0.0).amax(-1)
        return c.clamp(min=0.0) if self.kind == "ineq" else c.abs()

    def value_and_grad(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """(f, grad f, c, grad c) at a batch of points x [..., 2]: f [...], grad f [..., 2], and c [...],
        grad c [..., 2] for one constraint or c [..., K], grad c [..., K, 2] for K."""
        with torch.enable_grad():
            x = x.detach().requires_grad_(True)
            f, c = self.f(x), self.c(x)
            grad_f = torch.autograd.grad(f.sum(), x, retain_graph=True)[0]  # points are independent:
            if c.dim() == x.dim():  # K constraints: one backward per constraint, stacked on dim -2
                k = c.shape[-1]
                grad_c = torch.stack([torch.autograd.grad(c[..., i].sum(), x, retain_graph=i < k - 1)[0]
                                      for i in range(k)], -2)
            else:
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


def _convex2_c(x):
    return torch.stack((x[..., 0] ** 2 + x[..., 1] - 4, x[..., 0] ** 2 + x[..., 1] ** 2 - 7), -1)


# Problems with several constraints (issue 40; not in the paper, no stated optimum). Kept apart from the paper's
# PROBLEMS, whose loops (tests, the ablation, the CLI's default) assume one constraint.
PROBLEMS_K: dict[str, PlanarProblem] = {
    "convex2": PlanarProblem(
        "convex2", _convex_f, _convex2_c, "ineq", None,
        "min (x-2)^2 + (y-3)^2  s.t.  x^2 + y - 4 <= 0,  x^2 + y^2 - 7 <= 0",
    ),
}

ALL_PROBLEMS: dict[str, PlanarProblem] = {**PROBLEMS, **PROBLEMS_K}


def get_problem(name: str) -> PlanarProblem:
    try:
        return ALL_PROBLEMS[name]
    except KeyError:
        raise ValueError(f"unknown planar problem {name!r}; available: {sorted(ALL_PROBLEMS)}") from None
