"""IPO's log barrier (Liu, Ding and Liu, AAAI 2020) behind the multiplier interface.

IPO maximises the clipped PPO objective minus the barrier ``kappa * -log(d - J_c)`` (``kappa = 1/t``). The
barrier's gradient with respect to the cost surrogate is the weight ``kappa / (d - J_c)``, so the update is
the Lagrangian one with lambda := that weight: :class:`IPOBarrier` exposes it through ``update`` / ``value``
and can be passed wherever a multiplier is expected.

Beyond the limit (J_c >= d) the barrier is infinite. Here it continues linearly from the point where its
slope reaches ``max_weight`` (``J_c = d - kappa / max_weight``), so value and gradient stay finite and the
weight saturates at ``max_weight`` (OmniSafe clips the same weight, to ``penalty_max``): a policy that is
already infeasible is pushed back with the largest weight instead of producing NaN.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from ..multipliers import _check_number, _violation

__all__ = ["IPOBarrier", "log_barrier"]


def log_barrier(cost: Tensor, limit: float, kappa: float, max_weight: float) -> Tensor:
    """``-kappa log(d - J_c)``, continued linearly with slope ``max_weight`` from ``J_c = d - kappa / max_weight``."""
    knee = limit - kappa / max_weight
    inside = -kappa * torch.log(torch.clamp(limit - cost, min=kappa / max_weight))
    outside = -kappa * math.log(kappa / max_weight) + max_weight * (cost - knee)
    return torch.where(cost < knee, inside, outside)


class IPOBarrier(nn.Module):
    """The IPO barrier weight ``kappa / (d - J_c)``, clipped to ``[0, max_weight]``, as a multiplier.

    Defaults follow OmniSafe's IPO config (kappa 0.01, penalty_max 1.0).
    """

    def __init__(self, kappa: float = 0.01, max_weight: float = 1.0) -> None:
        super().__init__()
        self.kappa = _check_number("kappa", kappa, low=0.0, strict=True)
        self.max_weight = _check_number("max_weight", max_weight, low=0.0, strict=True)
        self.register_buffer("lam", torch.zeros(()))

    @property
    def value(self) -> Tensor:
        return self.lam.clone()

    @torch.no_grad()
    def update(self, cost_estimate, cost_limit: float = 0.0) -> Tensor:
        """Set the weight from the current cost estimate J_c (the barrier's slope there)."""
        gap = -_violation(cost_estimate, cost_limit, self.lam)  # d - J_c, non-finite costs rejected
        weight = torch.where(gap > self.kappa / self.max_weight, self.kappa / gap.clamp(min=1e-12),
                             torch.full_like(gap, self.max_weight))
        self.lam.copy_(weight.clamp(0.0, self.max_weight))
        return self.value

    def forward(self) -> Tensor:
        return self.value
