"""Lagrange multipliers for constrained RL and optimisation: one interface, :class:`Multiplier`.

Every multiplier is an ``nn.Module`` whose state lives in buffers (saved by ``state_dict``, moved by ``.to``,
and not returned by ``parameters()``, since no optimizer trains them: ``update`` applies the rule itself).
Each may carry a batch ``shape`` so that many independent problems (the planar benchmark's starting
points, several constraints) are updated at once.

* :class:`LagrangeMultiplier`: projected dual ascent, lambda <- clip(lambda + lr (J_c - d), 0, max_value)
  (paper Sec. 3), with the paper's SoftPlus parametrisation as the default (Table 8).
* :class:`PIDLagrangeMultiplier`: the PID Lagrangian of Stooke et al. (2020) with an anti-windup integral.
* :class:`IPOBarrier`: IPO's log-barrier weight kappa / (d - J_c) (Liu, Ding and Liu, 2020).
* :class:`ConstantMultiplier`: a lambda no update moves (unconstrained training, CPO).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from .validation import check_choice, check_number

__all__ = ["ConstantMultiplier", "IPOBarrier", "LagrangeMultiplier", "Multiplier", "PIDLagrangeMultiplier",
           "log_barrier"]

_ACTIVATIONS = ("softplus", "projection")
_OPTIMIZERS = ("sgd", "adam")


def _violation(cost_estimate, cost_limit, like: Tensor, validate: bool = True) -> Tensor:
    """J_c - d as a float tensor of the multiplier's shape; rejects non-finite costs and negative limits.
    ``validate=False`` skips the finiteness check (a host read): for a J_c already checked where it was made,
    as :class:`~hcrl_torchrl.cadence.EpisodeCostWindow` checks each episode cost it takes in."""
    if isinstance(cost_limit, (int, float)):
        cost_limit = check_number("cost_limit", cost_limit, low=0.0)
    else:  # one limit per constraint (a multiplier of shape (K,))
        cost_limit = torch.as_tensor([check_number(f"cost_limit[{k}]", d, low=0.0) for k, d in enumerate(cost_limit)],
                                     dtype=like.dtype, device=like.device)
    cost = torch.as_tensor(cost_estimate, dtype=like.dtype, device=like.device)
    if validate and not bool(torch.isfinite(cost).all()):  # one read per update: a NaN here would poison lambda for good
        raise ValueError(
            f"cost_estimate must be finite, got {cost.tolist() if cost.numel() <= 8 else 'non-finite values'}; "
            "lambda was not changed (no episode finished? check the cost pipeline)"
        )
    try:
        return torch.broadcast_to(cost, like.shape) - cost_limit
    except RuntimeError:
        raise ValueError(
            f"cost_estimate has shape {tuple(cost.shape)}, which does not broadcast to the multiplier's "
            f"shape {tuple(like.shape)}"
        ) from None


class Multiplier(nn.Module):
    """The multiplier interface the losses, agents and solvers use.

    ``update(J_c, cost_limit, validate=True)`` takes one step on the constraint J_c <= d and returns the new
    lambda (``validate=False``: J_c is known finite, no host read);
    ``value`` is the current lambda (detached, the multiplier's batch shape); ``forward()`` returns it too;
    the state (buffers) goes through ``state_dict``. Subclasses implement ``update`` and ``value``.
    """

    @property
    def value(self) -> Tensor:
        raise NotImplementedError

    def update(self, cost_estimate, cost_limit: float = 0.0, *, validate: bool = True) -> Tensor:
        raise NotImplementedError

    def forward(self) -> Tensor:
        return self.value


class LagrangeMultiplier(Multiplier):
    """lambda >= 0 updated by dual ascent on J_c - d (the naive Lagrangian).

    Args:
        initial_value: lambda_0 (paper Table 8: 0.1; OmniSafe 0.5: 0.001).
        max_value: upper clip of lambda (paper: 20; ``math.inf`` for none).
        lr: dual step size beta_1 (paper: 1e-5, scheduled to 1e-6; assign ``.lr`` to schedule it).
        activation: ``"softplus"`` (paper): lambda = softplus(raw) and the ascent step is taken on the
            pre-activation, raw += lr (J_c - d). For large lambda this is the projected step; near 0, lambda
            decays geometrically instead of like 1/t (which the exact chain-rule step, scaled by
            sigmoid(raw), would give), so a satisfied constraint releases its multiplier quickly; ``"projection"``:
            lambda += lr (J_c - d), then clipped to [0, max_value] (exactly the paper's update formula,
            reaches 0).
        optimizer: ``"sgd"`` (the step above, the paper's) or ``"adam"``: the step is Adam's (betas 0.9 / 0.999,
            eps 1e-8, as ``torch.optim.Adam``'s defaults) on the loss -lambda (J_c - d), then the same clip:
            OmniSafe 0.5's ``Lagrange`` with ``lambda_optimizer: Adam``. Adam moves lambda by about ``lr`` per
            step whatever the size of the violation (its sign decides the direction).
        shape: batch shape of independent multipliers.

    Example:
        >>> lam = LagrangeMultiplier(initial_value=0.1, lr=0.5, activation="projection")
        >>> round(float(lam.update(cost_estimate=3.0, cost_limit=1.0)), 6)
        1.1
    """

    _BETAS, _EPS = (0.9, 0.999), 1e-8

    def __init__(
        self,
        initial_value: float = 0.1,
        *,
        max_value: float = 20.0,
        lr: float = 1e-5,
        activation: str = "softplus",
        optimizer: str = "sgd",
        shape: tuple[int, ...] | torch.Size = (),
    ) -> None:
        super().__init__()
        self.max_value = check_number("max_value", max_value, low=0.0, low_open=True, allow_inf=True)
        initial_value = check_number("initial_value", initial_value, low=0.0, high=self.max_value)
        self.lr = check_number("lr", lr, low=0.0, low_open=True)
        check_choice("activation", activation, _ACTIVATIONS)
        self.optimizer = check_choice("optimizer", optimizer, _OPTIMIZERS)
        if activation == "softplus" and initial_value <= 0.0:
            raise ValueError("initial_value must be > 0 with activation='softplus' (softplus never reaches 0)")
        self.activation = activation
        init = torch.full(tuple(shape), initial_value, dtype=torch.float32)
        # raw = softplus^{-1}(lambda_0) = log(expm1(lambda_0)), computed stably in float64
        raw = init.double().expm1().log().float() if activation == "softplus" else init
        self.register_buffer("raw", raw)
        if optimizer == "adam":  # Adam's moments and step count, per multiplier
            self.register_buffer("exp_avg", torch.zeros_like(raw))
            self.register_buffer("exp_avg_sq", torch.zeros_like(raw))
            self.register_buffer("steps", torch.zeros((), dtype=torch.float32))

    @property
    def value(self) -> Tensor:
        """The current lambda (detached)."""
        if self.activation == "softplus":
            return torch.clamp(nn.functional.softplus(self.raw), max=self.max_value)
        return self.raw.clone()

    def _ascent(self, violation: Tensor) -> Tensor:
        """The increment of ``raw``: lr (J_c - d), or Adam's step on the gradient -(J_c - d) of the dual loss."""
        if self.optimizer == "sgd":
            return self.lr * violation
        (beta1, beta2), grad = self._BETAS, -violation
        self.steps.add_(1.0)
        self.exp_avg.lerp_(grad, 1.0 - beta1)
        self.exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1.0 - beta2)
        # torch.optim.Adam's (non-fused) arithmetic: lr / bias1 * m / (sqrt(v) / sqrt(bias2) + eps)
        bias1, bias2 = 1.0 - beta1 ** self.steps, 1.0 - beta2 ** self.steps
        denom = self.exp_avg_sq.sqrt() / bias2.sqrt() + self._EPS
        return -(self.lr / bias1) * self.exp_avg / denom

    @torch.no_grad()
    def update(self, cost_estimate, cost_limit: float = 0.0, *, validate: bool = True) -> Tensor:
        """One dual-ascent step on J_c - d; returns the new lambda."""
        violation = _violation(cost_estimate, cost_limit, self.raw, validate)
        if self.activation == "softplus":
            self.raw.add_(self._ascent(violation))
            raw_max = math.log(math.expm1(self.max_value)) if self.max_value < 50 else self.max_value
            self.raw.clamp_(max=raw_max)
        else:
            self.raw.add_(self._ascent(violation)).clamp_(0.0, self.max_value)
        return self.value

    def extra_repr(self) -> str:
        return (f"activation={self.activation!r}, optimizer={self.optimizer!r}, lr={self.lr}, "
                f"max_value={self.max_value}, shape={tuple(self.raw.shape)}")


class ConstantMultiplier(Multiplier):
    """A fixed lambda: ``update`` checks its inputs like the others and changes nothing.

    For the agents whose actor update ignores the multiplier (unconstrained DSAC / PPO, CPO's own step), so
    that nothing calling ``update_multiplier`` can move a lambda they do not have.

    Example:
        >>> lam = ConstantMultiplier(0.0)
        >>> float(lam.update(cost_estimate=30.0, cost_limit=1.0))
        0.0
    """

    def __init__(self, value: float = 0.0) -> None:
        super().__init__()
        self.register_buffer("lam", torch.tensor(check_number("value", value, low=0.0)))

    @property
    def value(self) -> Tensor:
        return self.lam.clone()

    @torch.no_grad()
    def update(self, cost_estimate, cost_limit: float = 0.0, *, validate: bool = True) -> Tensor:
        _violation(cost_estimate, cost_limit, self.lam, validate)  # the same input checks as a moving multiplier
        return self.value


class PIDLagrangeMultiplier(Multiplier):
    """PID Lagrangian multiplier (Stooke, Achiam and Abbeel, 2020).

    With the error e = J_c - d at each update:

        I      <- clip(I + k_i e, 0, max_value)          (anti-windup: the integral never exceeds the cap
                                                          and never goes negative)
        P      <- (1 - ema_p) e + ema_p P                (ema_p = 0: no smoothing)
        C      <- (1 - ema_d) J_c + ema_d C              (the smoothed cost, from C = 0)
        D       = max(0, C - C[d_delay updates ago])     (the oldest stored C before ``d_delay`` updates; 0 at
                                                          the first update)
        lambda  = clip(k_p P + I + k_d D, 0, max_value)

    Defaults are the paper's RL gains (Table 8: k_p 0.1, k_i 0.005, k_d 0.001, no smoothing, delay 1); its planar
    experiment uses k_p 1.0. OmniSafe 0.5's CPPOPID is k_p 0.1, k_i 0.01, k_d 0.01, ema_p = ema_d = 0.95,
    d_delay 10, max_value inf (its ``sum_norm``), lambda_0 0.001; its ``PIDLagrangian`` starts the cost history
    at 0, so its D is C itself for the first ``d_delay`` updates, where here it compares with the first C.
    ``initial_value`` seeds the integral, so lambda starts at lambda_0 when the cost is on the limit.
    """

    def __init__(
        self,
        initial_value: float = 0.1,
        *,
        kp: float = 0.1,
        ki: float = 0.005,
        kd: float = 0.001,
        max_value: float = 20.0,
        ema_p: float = 0.0,
        ema_d: float = 0.0,
        d_delay: int = 1,
        shape: tuple[int, ...] | torch.Size = (),
    ) -> None:
        super().__init__()
        self.max_value = check_number("max_value", max_value, low=0.0, low_open=True, allow_inf=True)
        initial_value = check_number("initial_value", initial_value, low=0.0, high=self.max_value)
        self.kp = check_number("kp", kp, low=0.0)
        self.ki = check_number("ki", ki, low=0.0)
        self.kd = check_number("kd", kd, low=0.0)
        self.ema_p = check_number("ema_p", ema_p, low=0.0, high=1.0)
        self.ema_d = check_number("ema_d", ema_d, low=0.0, high=1.0)
        self.d_delay = check_number("d_delay", d_delay, low=1, integer=True)
        shape = tuple(shape)
        self.register_buffer("integral", torch.full(shape, initial_value, dtype=torch.float32))
        self.register_buffer("proportional", torch.zeros(shape))
        self.register_buffer("smoothed_cost", torch.zeros(shape))
        self.register_buffer("cost_history", torch.zeros((self.d_delay, *shape)))  # ring of the last C values
        self.register_buffer("lam", torch.full(shape, initial_value, dtype=torch.float32))
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))

    @property
    def value(self) -> Tensor:
        """The current lambda (detached)."""
        return self.lam.clone()

    @torch.no_grad()
    def update(self, cost_estimate, cost_limit: float = 0.0, *, validate: bool = True) -> Tensor:
        """One PID step on J_c - d; returns the new lambda."""
        error = _violation(cost_estimate, cost_limit, self.lam, validate)
        cost = error + (float(cost_limit) if isinstance(cost_limit, (int, float)) else
                        torch.as_tensor(cost_limit, dtype=error.dtype, device=error.device))
        self.integral.add_(self.ki * error).clamp_(0.0, self.max_value)
        self.proportional.mul_(self.ema_p).add_((1.0 - self.ema_p) * error)
        first = self.updates == 0
        self.smoothed_cost.mul_(self.ema_d).add_((1.0 - self.ema_d) * cost)  # from 0, as OmniSafe's
        # the oldest stored C: slot 0 until the ring is full, then the slot this update overwrites (no host read)
        slot = torch.where(self.updates < self.d_delay, 0, self.updates % self.d_delay)
        oldest = torch.where(first, self.smoothed_cost, self.cost_history.index_select(0, slot.reshape(1))[0])
        derivative = torch.clamp(self.smoothed_cost - oldest, min=0.0)
        self.cost_history.index_copy_(0, (self.updates % self.d_delay).reshape(1), self.smoothed_cost.unsqueeze(0))
        self.updates.add_(1)
        self.lam.copy_(torch.clamp(self.kp * self.proportional + self.integral + self.kd * derivative,
                                   0.0, self.max_value))
        return self.value

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # checkpoints of earlier versions: D from the previous J_c (d_delay 1, no smoothing of the cost)
        if prefix + "previous_cost" in state_dict and prefix + "cost_history" not in state_dict:
            previous = state_dict.pop(prefix + "previous_cost")
            state_dict.pop(prefix + "derivative", None)
            state_dict[prefix + "smoothed_cost"] = previous.clone()
            state_dict[prefix + "cost_history"] = previous.unsqueeze(0).expand(self.d_delay, *previous.shape).clone()
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def extra_repr(self) -> str:
        return (f"kp={self.kp}, ki={self.ki}, kd={self.kd}, ema_p={self.ema_p}, ema_d={self.ema_d}, "
                f"d_delay={self.d_delay}, max_value={self.max_value}, shape={tuple(self.lam.shape)}")


def log_barrier(cost: Tensor, limit: float, kappa: float, max_weight: float) -> Tensor:
    """``-kappa log(d - J_c)``, continued linearly with slope ``max_weight`` from ``J_c = d - kappa / max_weight``."""
    knee = limit - kappa / max_weight
    inside = -kappa * torch.log(torch.clamp(limit - cost, min=kappa / max_weight))
    outside = -kappa * math.log(kappa / max_weight) + max_weight * (cost - knee)
    return torch.where(cost < knee, inside, outside)


class IPOBarrier(Multiplier):
    """The IPO barrier weight ``kappa / (d - J_c)``, clipped to ``[0, max_weight]``, as a multiplier.

    IPO maximises the clipped PPO objective minus the barrier ``kappa * -log(d - J_c)`` (``kappa = 1/t``). The
    barrier's gradient with respect to the cost surrogate is the weight ``kappa / (d - J_c)``, so the update is
    the Lagrangian one with lambda := that weight: :class:`IPOBarrier` exposes it through ``update`` / ``value``
    and can be passed wherever a multiplier is expected.

    Beyond the limit (J_c >= d) the barrier is infinite. Here it continues linearly from the point where its
    slope reaches ``max_weight`` (``J_c = d - kappa / max_weight``), so value and gradient stay finite and the
    weight saturates at ``max_weight`` (OmniSafe clips the same weight, to ``penalty_max``): a policy that is
    already infeasible is pushed back with the largest weight instead of producing NaN.

    Defaults follow OmniSafe's IPO config (kappa 0.01, penalty_max 1.0).
    """

    def __init__(self, kappa: float = 0.01, max_weight: float = 1.0) -> None:
        super().__init__()
        self.kappa = check_number("kappa", kappa, low=0.0, low_open=True)
        self.max_weight = check_number("max_weight", max_weight, low=0.0, low_open=True)
        self.register_buffer("lam", torch.zeros(()))

    @property
    def value(self) -> Tensor:
        return self.lam.clone()

    @torch.no_grad()
    def update(self, cost_estimate, cost_limit: float = 0.0, *, validate: bool = True) -> Tensor:
        """Set the weight from the current cost estimate J_c (the barrier's slope there)."""
        gap = -_violation(cost_estimate, cost_limit, self.lam, validate)  # d - J_c, non-finite costs rejected
        weight = torch.where(gap > self.kappa / self.max_weight, self.kappa / gap.clamp(min=1e-12),
                             torch.full_like(gap, self.max_weight))
        self.lam.copy_(weight.clamp(0.0, self.max_weight))
        return self.value
