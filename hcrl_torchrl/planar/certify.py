"""Certify each planar problem's global constrained optimum independently of the solvers under test.

Dense multi-start of a standard NLP solver (scipy's SLSQP, with exact gradients from autograd) from a grid
of starting points; the best feasible local solutions within ``f_tol`` of the best value are the certified
global minimisers (a problem may have several, e.g. nonconvex1 has two). ``grid_lower_bound`` is an
independent brute-force check on a fine grid of the box.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import minimize

from .problems import PlanarProblem

__all__ = ["certify", "grid_lower_bound"]


def _np(fn):
    def value(v):
        return float(fn(torch.as_tensor(v, dtype=torch.float64)))

    def grad(v):
        x = torch.as_tensor(v, dtype=torch.float64).requires_grad_(True)
        return torch.autograd.grad(fn(x), x)[0].numpy()

    return value, grad


def _np_vector(fn):
    """Values [K] and Jacobian [K, 2] of a vector constraint function, for scipy."""
    def value(v):
        return fn(torch.as_tensor(v, dtype=torch.float64)).numpy()

    def jac(v):
        return torch.autograd.functional.jacobian(fn, torch.as_tensor(v, dtype=torch.float64)).numpy()

    return value, jac


def certify(problem: PlanarProblem, *, box=((-4.0, 6.0), (-4.0, 6.0)), starts_per_axis: int = 25,
            feas_tol: float = 1e-8, f_tol: float = 1e-7, merge_tol: float = 1e-4) -> dict:
    """Global minimisers of ``problem`` by SLSQP from a ``starts_per_axis``^2 grid of starts in ``box``.

    Returns ``{"x": best minimiser, "f": f*, "minimizers": [...], "local_values": [...], "starts": n}``.
    With K constraints (``c`` returns [..., K]) SLSQP gets the K inequalities c_k(x) <= 0 as one vector
    constraint (its Jacobian [K, 2] from autograd), and feasibility is max_k c_k <= ``feas_tol``.
    """
    f, f_grad = _np(problem.f)
    if problem.vector:  # scipy's convention: fun(x) >= 0
        c_vec, c_jac = _np_vector(problem.c)
        constraint = {"type": "ineq", "fun": lambda v: -c_vec(v), "jac": lambda v: -c_jac(v)}

        def c(v):  # the largest constraint value: feasibility below
            return float(np.max(c_vec(v)))
    elif problem.kind == "ineq":
        c, c_grad = _np(problem.c)
        constraint = {"type": "ineq", "fun": lambda v: -c(v), "jac": lambda v: -c_grad(v)}
    else:
        c, c_grad = _np(problem.c)
        constraint = {"type": "eq", "fun": c, "jac": c_grad}
    axes = [np.linspace(lo, hi, starts_per_axis) for lo, hi in box]
    starts = np.stack(np.meshgrid(*axes), -1).reshape(-1, 2)
    found = []
    for x0 in starts:
        res = minimize(f, x0, jac=f_grad, method="SLSQP", constraints=[constraint],
                       options={"ftol": 1e-13, "maxiter": 500})
        viol = max(c(res.x), 0.0) if problem.kind == "ineq" else abs(c(res.x))
        if res.success and viol <= feas_tol:
            found.append((float(res.fun), float(res.x[0]), float(res.x[1])))
    if not found:
        raise RuntimeError(f"no feasible local solution found for {problem.name}")
    found.sort()
    best = found[0][0]
    minimizers: list[list[float]] = []
    for value, *x in found:
        if value <= best + f_tol and all(np.hypot(x[0] - m[0], x[1] - m[1]) > merge_tol for m in minimizers):
            minimizers.append(x)
    local_values = sorted({round(v, 6) for v, *_ in found})
    return {"x": minimizers[0], "f": best, "minimizers": minimizers, "local_values": local_values[:6],
            "starts": len(starts)}


def grid_lower_bound(problem: PlanarProblem, *, box=((-4.0, 6.0), (-4.0, 6.0)), n: int = 2001,
                     eq_tol: float = 2e-3) -> float:
    """min f over the feasible points of an n x n grid (|c| <= eq_tol stands for c = 0; with K constraints a point
    is feasible when every c_k <= 0)."""
    xs = torch.linspace(*box[0], n, dtype=torch.float64)
    ys = torch.linspace(*box[1], n, dtype=torch.float64)
    grid = torch.stack(torch.meshgrid(xs, ys, indexing="ij"), -1)
    c = problem.c(grid)
    if c.dim() == grid.dim():  # K constraints [n, n, K]
        feasible = (c <= 0).all(-1)
    else:
        feasible = c <= 0 if problem.kind == "ineq" else c.abs() <= eq_tol
    return float(problem.f(grid)[feasible].min())
