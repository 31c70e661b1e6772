"""Constrained Policy Optimization (Achiam, Held, Tamar and Abbeel, ICML 2017): the trust-region step.

With the reward-surrogate gradient g (to increase), the cost-surrogate gradient b, the current constraint
value c = J_c - d, the Fisher matrix F (Hessian of the mean KL) and the trust region delta, CPO solves

    max_D  g^T D   s.t.   c + b^T D <= 0,   1/2 D^T F D <= delta

through its dual, with x = F^-1 g and p = F^-1 b from conjugate gradient and the scalars q = g^T x,
r = g^T p, s = b^T p:

* case 3 (c < 0 and the whole trust region is feasible, c^2/s - 2 delta > 0) or b = 0: the TRPO step
  sqrt(2 delta / q) x;
* case 0 (infeasible: c > 0 and c^2/s - 2 delta > 0): the recovery step -sqrt(2 delta / s) p, the largest
  pure cost decrease the trust region allows;
* cases 1 and 2 (the constraint cuts the trust region): the dual solution (lambda*, nu*) from the two
  analytic candidates, D = (x - nu* p) / lambda*, with nu* = max(0, (lambda* c + r) / s) (derived from the
  Lagrangian g^T D - nu (c + b^T D) - lambda (D^T F D / 2 - delta); the signs of r in the printed CPO dual
  depend on its convention for b, the tests check the step against an independent QCQP solve).

The step is then backtracked (factor 0.8) until the KL stays within delta, the cost surrogate does not grow
beyond max(-c, 0), and (when feasible) the reward surrogate does not decrease.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch
from torch import Tensor

__all__ = ["CPODirection", "conjugate_gradient", "cpo_direction", "line_search"]


def conjugate_gradient(fvp: Callable[[Tensor], Tensor], b: Tensor, iterations: int = 15,
                       residual_tol: float = 1e-10) -> Tensor:
    """Solve F x = b for symmetric positive definite F given by its matrix-vector product ``fvp``."""
    x = torch.zeros_like(b)
    r = b.clone()
    p = b.clone()
    rr = r @ r
    for _ in range(iterations):
        if float(rr) < residual_tol:
            break
        fp = fvp(p)
        alpha = rr / (p @ fp)
        x = x + alpha * p
        r = r - alpha * fp
        rr_new = r @ r
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x


@dataclass
class CPODirection:
    step: Tensor  # the full step D (before the line search)
    case: int  # 0 infeasible recovery, 1/2 constrained dual, 3 or 4 unconstrained (TRPO)
    lam: float
    nu: float


def _project(value: float, low: float, high: float) -> float:
    return min(max(value, low), high) if low <= high else low


def cpo_direction(g: Tensor, b: Tensor, fvp: Callable[[Tensor], Tensor], c: float, target_kl: float,
                  cg_iterations: int = 15, eps: float = 1e-8) -> CPODirection:
    """The CPO full step for flat gradients ``g`` (reward, ascent) and ``b`` (cost), with c = J_c - d."""
    x = conjugate_gradient(fvp, g, cg_iterations)
    q = float(g @ x)
    if float(b @ b) <= eps and c < 0:  # no cost gradient and feasible: TRPO
        return CPODirection(math.sqrt(2 * target_kl / (q + eps)) * x, 4, 0.0, 0.0)
    p = conjugate_gradient(fvp, b, cg_iterations)
    r, s = float(g @ p), float(b @ p)
    B = 2 * target_kl - c * c / (s + eps)
    if c < 0 and B < 0:  # the whole trust region is feasible
        return CPODirection(math.sqrt(2 * target_kl / (q + eps)) * x, 3, 0.0, 0.0)
    if c >= 0 and B < 0:  # infeasible: recover
        return CPODirection(-math.sqrt(2 * target_kl / (s + eps)) * p, 0, 0.0, 0.0)
    # Dual of the constrained case: minimise D(lam, nu) = (q - 2 nu r + nu^2 s) / (2 lam) - nu c + lam delta;
    # nu*(lam) = max(0, (lam c + r) / s). Where nu* > 0, D = A / (2 lam) + B lam / 2 - r c / s with
    # A = q - r^2 / s and B = 2 delta - c^2 / s (minimiser sqrt(A / B)); where nu* = 0, D = q / (2 lam) +
    # lam delta (minimiser sqrt(q / (2 delta))). The boundary between the two regions is lam = -r / c.
    A = q - r * r / (s + eps)
    lam_a = math.sqrt(max(A, 0.0) / (B + eps))
    lam_b = math.sqrt(q / (2 * target_kl))
    bound = -r / c if abs(c) > eps else math.inf
    if c < 0:  # nu* > 0 for lam < -r / c
        lam_a, lam_b = _project(lam_a, 0.0, max(bound, 0.0)), _project(lam_b, max(bound, 0.0), math.inf)
    else:  # nu* > 0 for lam > -r / c
        lam_a, lam_b = _project(lam_a, max(bound, 0.0), math.inf), _project(lam_b, 0.0, max(bound, 0.0))

    def dual_a(lam):
        return 0.5 * (A / (lam + eps) + B * lam) - r * c / (s + eps)

    def dual_b(lam):
        return 0.5 * (q / (lam + eps) + 2 * target_kl * lam)

    lam = lam_a if dual_a(lam_a) <= dual_b(lam_b) else lam_b
    nu = max(0.0, lam * c + r) / (s + eps)
    return CPODirection((x - nu * p) / (lam + eps), 2 if c < 0 else 1, lam, nu)


@torch.no_grad()
def line_search(set_params: Callable[[Tensor], None], theta: Tensor, direction: CPODirection,
                evaluate: Callable[[], tuple[float, float, float]], c: float, target_kl: float,
                steps: int = 15, decay: float = 0.8) -> tuple[int, dict]:
    """Backtrack along ``direction.step`` from ``theta``; returns (accepted step index or -1, stats).

    ``evaluate()`` gives (reward surrogate, cost surrogate, mean KL) at the current parameters. On failure
    the parameters are restored to ``theta``.
    """
    reward0, cost0, _ = evaluate()
    for k in range(steps):
        set_params(theta + decay**k * direction.step)
        reward, cost, kl = evaluate()
        if not (math.isfinite(reward) and math.isfinite(cost) and math.isfinite(kl)):
            continue
        if kl > target_kl:
            continue
        if direction.case > 1 and reward < reward0:  # feasible cases must improve the reward surrogate
            continue
        if cost - cost0 > max(-c, 0.0):
            continue
        return k, {"kl": kl, "reward_gain": reward - reward0, "cost_change": cost - cost0}
    set_params(theta)
    return -1, {"kl": 0.0, "reward_gain": 0.0, "cost_change": 0.0}
