"""One gradient descent-ascent loop for the planar problems, with three ways to take the primal step.

Per iteration, for all starting points at once (tensors of shape [N, 2]):

    primal:  x <- x - lr_x * d,  d = grad f + lambda grad c          (lag, pid)
                                 d = harmonic_gradient(grad f, grad c, lambda, rho0, adaptive)   (hlag)
    dual:    lambda <- multiplier.update(c(x_old), 0)               (simultaneous GDA)

The methods are the registered constraint specs that apply to ``"planar"`` (their names, multipliers and
actor rules, :mod:`hcrl_torchrl.constraints`): ``lag`` and ``hlag`` share the naive multiplier (projected dual
ascent, step ``lr_lambda``), ``pid`` uses the PID multiplier (paper planar gains). An equality c(x) = 0 is treated as the two inequalities
c <= 0 and -c <= 0, each with its own non-negative multiplier (a multiplier of shape [N, 2]); the
Lagrangian term is (lambda_1 - lambda_2) c, so for the harmonic step the cost objective is s c with
s = sign(lambda_1 - lambda_2) and multiplier |lambda_1 - lambda_2|. All three methods see exactly this.

K inequality constraints (a problem whose ``c`` returns [..., K], :data:`~.problems.PROBLEMS_K`): one multiplier
per start and constraint (shape [N, K]), each stepped on its own constraint value; lag and pid take
d = grad f + sum_k lambda_k grad c_k, hlag the exact K-cost harmonic step (``harmonic_weights_k``, docs section 7).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ..constraints import CONSTRAINTS, HarmonicLagrangian, constraint_method
from ..harmonic import batched_gram_matrix, harmonic_weights_k
from ..validation import check_bool, check_number
from .problems import PlanarProblem

__all__ = ["METHODS", "Protocol", "run_method", "score"]

METHODS = tuple(name for name, spec in CONSTRAINTS.items() if "planar" in spec.algorithms)  # lag, pid, hlag


@dataclass(frozen=True)
class Protocol:
    """Everything a run depends on; the same for every method (documented in docs/planar.md)."""

    iterations: int = 3000
    lr_x: float = 0.01
    lr_lambda: float = 0.005  # the naive multiplier's step = the PID integral gain k_i
    lambda0: float = 0.1
    kp: float = 1.0
    ki: float = 0.005
    kd: float = 0.001
    rho0: float = 0.9
    adaptive_rho: bool = True
    tol_x: float = 0.02  # success: within tol_x of a certified global minimiser ...
    tol_c: float = 1e-2  # ... with constraint violation at most tol_c
    box: tuple[tuple[float, float], tuple[float, float]] = ((-1.0, 4.0), (-1.0, 4.0))

    def __post_init__(self) -> None:
        check_number("iterations", self.iterations, low=1, integer=True, type_error=ValueError)
        for name in ("lr_x", "lr_lambda", "tol_x", "tol_c"):
            check_number(name, getattr(self, name), low=0.0, low_open=True, type_error=ValueError)
        for name in ("lambda0", "kp", "ki", "kd"):
            check_number(name, getattr(self, name), low=0.0, type_error=ValueError)
        check_number("rho0", self.rho0, low=0.0, high=1.0, high_open=True, type_error=ValueError)
        check_bool("adaptive_rho", self.adaptive_rho)
        box = tuple(tuple(float(v) for v in axis) for axis in self.box)
        if len(box) != 2 or any(len(a) != 2 or not a[0] < a[1] for a in box):
            raise ValueError(f"box must be [[x_lo, x_hi], [y_lo, y_hi]] with lo < hi, got {self.box!r}")
        object.__setattr__(self, "box", box)

    @classmethod
    def from_dict(cls, values: dict) -> "Protocol":
        unknown = set(values) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown protocol keys {sorted(unknown)}; accepted: {sorted(cls.__dataclass_fields__)}")
        return cls(**values)

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


def starting_points(n: int, seed: int, box) -> Tensor:
    gen = torch.Generator().manual_seed(seed)
    lo = torch.tensor([box[0][0], box[1][0]], dtype=torch.float64)
    hi = torch.tensor([box[0][1], box[1][1]], dtype=torch.float64)
    return lo + (hi - lo) * torch.rand(n, 2, generator=gen, dtype=torch.float64)


def _multiplier(method: str, protocol: Protocol, shape):
    """The method's multiplier, unbounded, with the protocol's values (projected dual ascent for Lag)."""
    params = {"lambda0": protocol.lambda0, "lr": protocol.lr_lambda, "activation": "projection",
              "max_value": float("inf"), "kp": protocol.kp, "ki": protocol.ki, "kd": protocol.kd}
    return constraint_method(method).make_multiplier(params, shape)


def run_method(problem: PlanarProblem, method: str, x0: Tensor, protocol: Protocol, *,
               direction=None, record_alpha: bool = False) -> dict[str, Tensor]:
    """Run one method from every start in ``x0`` [N, 2].

    Returns the trajectory ``path`` [T+1, N, 2], the multiplier used ``lambda`` [T, N], cos(grad f, grad c)
    ``cos`` [T, N] and, for hlag, ``norm_ratio`` = ||h|| / ||g_hat|| [T, N]. ``direction``, a callable
    ``(grad_f, grad_c, c, lam) -> d``, replaces the method's primal direction (for ablations; the
    multiplier is still the method's).

    With K constraints (``c`` returns [..., K]) ``lambda`` is [T, N, K] (multiplier k steps on c_k), ``cos`` is
    [T, N, K] (cos(grad f, grad c_k)), ``direction`` receives grad_c [N, K, 2], c [N, K] and lam [N, K], and with
    ``record_alpha=True`` hlag also returns ``alpha`` [T, N, K+1], the dual weights of each step's harmonic solve
    (index 0 the objective; the support is the active face), from a second solve on the same Gram.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; available: {METHODS}")
    rule = constraint_method(method)
    n = x0.shape[0]
    equality = problem.kind == "eq"
    vector = problem.vector  # K constraints: c [N, K], grad_c [N, K, 2], multiplier [N, K]
    k = problem.num_constraints
    record_alpha = record_alpha and vector and isinstance(rule, HarmonicLagrangian) and direction is None
    multiplier = _multiplier(method, protocol, (n, 2) if equality else (n, k) if vector else (n,))
    x = x0.clone()
    path, lambdas, cosines, ratios, alphas = [x.clone()], [], [], [], []
    for _ in range(protocol.iterations):
        _, grad_f, c, grad_c = problem.value_and_grad(x)
        lam = multiplier.value.to(x.dtype)
        if equality:
            signed = lam[:, 0] - lam[:, 1]
            lam, grad_c = signed.abs(), grad_c * torch.sign(signed).unsqueeze(-1)
        if direction is not None:
            step_dir = direction(grad_f, grad_c, c, lam)
        else:  # the method's direction (a weighted sum: the same weights as on the objectives; hlag: h)
            step_dir, ratio = rule.direction(grad_f, grad_c, lam, rho0=protocol.rho0, adaptive=protocol.adaptive_rho)
            if ratio is not None:
                ratios.append(ratio)
        if record_alpha:
            grads = torch.cat([grad_f.unsqueeze(-2), grad_c], -2)
            alphas.append(harmonic_weights_k(batched_gram_matrix(grads), lam, protocol.rho0,
                                             adaptive=protocol.adaptive_rho).alpha)
        cosines.append(torch.nn.functional.cosine_similarity(grad_f.unsqueeze(-2) if vector else grad_f, grad_c,
                                                             dim=-1))
        x = x - protocol.lr_x * step_dir
        multiplier.update(torch.stack((c, -c), -1) if equality else c, 0.0)
        path.append(x.clone())
        lambdas.append(lam)
    out = {"path": torch.stack(path), "lambda": torch.stack(lambdas), "cos": torch.stack(cosines)}
    if ratios:
        out["norm_ratio"] = torch.stack(ratios)  # ||h|| / ||g_hat|| per iteration and start
    if alphas:
        out["alpha"] = torch.stack(alphas)  # [T, N, K+1]
    return out


def score(problem: PlanarProblem, path: Tensor, minimizers: list[list[float]], protocol: Protocol) -> dict:
    """Success rate, mean iterations to stay within tolerance, and distance-to-optimum curves.

    A run succeeds when, at the end of the budget, it is feasible within ``tol_c`` and within ``tol_x`` of a
    certified global minimiser; its iteration count is the first iteration after which it stays so.
    Non-finite iterates count as outside.
    """
    opt = torch.tensor(minimizers, dtype=path.dtype)  # [M, 2]
    dist = (path.unsqueeze(-2) - opt).norm(dim=-1).min(-1).values  # [T+1, N]
    viol = problem.violation(path)
    inside = (dist <= protocol.tol_x) & (viol <= protocol.tol_c)
    success = inside[-1]
    outside_steps = (~inside).flip(0).cumsum(0).flip(0) > 0  # True wherever an exit still lies ahead
    first_stay = (outside_steps.sum(0)).to(torch.float64)  # index of the first step that stays inside
    iters = first_stay[success]
    return {
        "success_rate": float(success.double().mean()),
        "mean_iterations": float(iters.mean()) if iters.numel() else float("nan"),
        "distance": dist,
        "success": success,
        "iterations": first_stay,
    }
