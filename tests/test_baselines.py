"""The on-policy baselines: CPO's trust-region step, RCPO's penalised return, IPO's barrier, tiny runs."""

import json
import math
import subprocess
import sys
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives.value import GAE

from hcrl_torchrl.cpo import conjugate_gradient, cpo_direction, line_search
from hcrl_torchrl.multipliers import IPOBarrier, log_barrier
from hcrl_torchrl.training.agents import penalized_reward

ROOT = Path(__file__).resolve().parents[1]


def spd(n, seed):
    gen = torch.Generator().manual_seed(seed)
    m = torch.randn(n, n, generator=gen, dtype=torch.float64)
    return m @ m.T + 0.5 * torch.eye(n, dtype=torch.float64)


def test_conjugate_gradient_solves_the_system():
    F = spd(6, 0)
    b = torch.arange(6.0, dtype=torch.float64)
    torch.testing.assert_close(conjugate_gradient(lambda v: F @ v, b, iterations=20), torch.linalg.solve(F, b))


def qcqp_value(g, b, F, c, delta):
    d = cp.Variable(g.shape[0])
    problem = cp.Problem(cp.Maximize(g @ d), [c + b @ d <= 0, 0.5 * cp.quad_form(d, cp.psd_wrap(F)) <= delta])
    problem.solve(solver=cp.CLARABEL)
    return problem.value, problem.status


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("c", [-0.5, -0.05, 0.02])
def test_cpo_step_solves_the_trust_region_problem(seed, c):
    """Within the trust region, and on the constrained cases optimal against an independent QCQP solve."""
    n, delta = 5, 0.01
    gen = torch.Generator().manual_seed(100 + seed)
    F = spd(n, seed)
    g, b = torch.randn(n, generator=gen, dtype=torch.float64), torch.randn(n, generator=gen, dtype=torch.float64)
    direction = cpo_direction(g, b, lambda v: F @ v, c, delta, cg_iterations=50)
    step = direction.step
    assert 0.5 * float(step @ F @ step) <= delta * (1 + 1e-4)  # the KL trust region (quadratic model)
    value, status = qcqp_value(g.numpy(), b.numpy(), F.numpy(), c, delta)
    if status == cp.OPTIMAL:
        assert direction.case != 0
        assert c + float(b @ step) <= 1e-4 * (1 + abs(c))  # the linearised cost constraint holds
        assert float(g @ step) == pytest.approx(value, rel=1e-3, abs=1e-6)
    else:  # the QCQP is infeasible: CPO must take the recovery step
        assert direction.case == 0


def test_cpo_recovers_when_infeasible():
    F = spd(4, 3)
    g = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64)
    b = torch.tensor([0.0, 1.0, 0.5, 0.0], dtype=torch.float64)
    delta, c = 0.01, 5.0  # far above the limit: no step in the trust region reaches c + b^T D <= 0
    direction = cpo_direction(g, b, lambda v: F @ v, c, delta, cg_iterations=50)
    assert direction.case == 0
    expected = -math.sqrt(2 * delta / float(b @ torch.linalg.solve(F, b))) * torch.linalg.solve(F, b)
    torch.testing.assert_close(direction.step, expected)
    assert 0.5 * float(direction.step @ F @ direction.step) == pytest.approx(delta, rel=1e-6)
    assert float(b @ direction.step) < 0  # the largest cost decrease allowed


def test_line_search_backtracks_into_the_trust_region_or_restores():
    F = spd(3, 1)
    theta0 = torch.zeros(3, dtype=torch.float64)
    state = {"theta": theta0.clone()}
    g = torch.tensor([1.0, 0.5, 0.0], dtype=torch.float64)
    b = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)

    def set_params(v):
        state["theta"] = v.clone()

    def evaluate():  # exact quadratic KL model, linear surrogates
        t = state["theta"]
        return float(g @ t), float(b @ t), 0.5 * float(t @ F @ t)

    direction = cpo_direction(g, b, lambda v: F @ v, -1.0, 0.01)
    direction.step = 3.0 * direction.step  # too long: KL 9 delta at k = 0
    k, stats = line_search(set_params, theta0, direction, evaluate, -1.0, 0.01)
    assert k > 0 and stats["kl"] <= 0.01
    bad = type(direction)(step=-direction.step, case=3, lam=0.0, nu=0.0)  # never improves the reward
    state["theta"] = theta0.clone()
    k, _ = line_search(set_params, theta0, bad, evaluate, -1.0, 0.01)
    assert k == -1 and torch.equal(state["theta"], theta0)


def test_rcpo_penalised_return():
    torch.manual_seed(0)
    T = 20
    reward, cost = torch.randn(T, 1), (torch.rand(T, 1) > 0.5).float()
    data = TensorDict({"observation": torch.randn(T, 3),
                       "next": {"observation": torch.randn(T, 3), "reward": reward, "cost": cost,
                                "done": torch.zeros(T, 1, dtype=torch.bool),
                                "terminated": torch.zeros(T, 1, dtype=torch.bool)}}, [T])
    lam = torch.tensor(0.7)
    torch.testing.assert_close(penalized_reward(data, lam), reward - 0.7 * cost)
    # with a zero critic, GAE on the penalised reward is the discounted penalised return (lambda = 1)
    from torchrl.modules import ValueOperator

    critic = ValueOperator(torch.nn.Linear(3, 1), in_keys=["observation"])
    torch.nn.init.zeros_(critic.module.weight)
    torch.nn.init.zeros_(critic.module.bias)
    data.set(("next", "penalized_reward"), penalized_reward(data, lam))
    gae = GAE(gamma=0.9, lmbda=1.0, value_network=critic)
    gae.set_keys(reward="penalized_reward")
    gae(data)
    r = (reward - 0.7 * cost).squeeze(-1)
    returns = torch.stack([sum(0.9**k * r[t + k] for k in range(T - t)) for t in range(T)])
    torch.testing.assert_close(data["value_target"].squeeze(-1), returns, rtol=1e-5, atol=1e-5)


def test_ipo_barrier_value_and_gradient_near_and_beyond_the_limit():
    kappa, max_weight, limit = 0.01, 1.0, 25.0
    knee = limit - kappa / max_weight
    costs = torch.tensor([0.0, 10.0, 24.9, knee - 1e-4, knee + 1e-4, 25.0, 30.0, 1e6], dtype=torch.float64,
                         requires_grad=True)
    value = log_barrier(costs, limit, kappa, max_weight)
    (grad,) = torch.autograd.grad(value.sum(), costs)
    assert torch.isfinite(value).all() and torch.isfinite(grad).all()
    inside = costs.detach() < knee
    torch.testing.assert_close(value[inside], -kappa * torch.log(limit - costs.detach()[inside]))
    torch.testing.assert_close(grad[inside], kappa / (limit - costs.detach()[inside]))
    assert torch.allclose(grad[~inside], torch.tensor(max_weight, dtype=torch.float64))
    # continuous at the knee
    assert abs(float(value[3].detach()) - float(value[4].detach())) < 1e-3
    barrier = IPOBarrier(kappa, max_weight)
    for cost, g in zip(costs.detach().tolist(), grad.tolist()):
        assert float(barrier.update(cost, limit)) == pytest.approx(min(g, max_weight), rel=1e-4, abs=1e-6)
    with pytest.raises(ValueError, match="cost_estimate must be finite"):
        barrier.update(float("nan"), limit)


TINY = ["env=hopper", "total_frames=400", "frames_per_batch=200", "eval_every=200", "eval_episodes=1",
        "checkpoint_every=200", "agent.num_cells=[16]", "agent.epochs=2", "agent.minibatch_size=100",
        "progress_bar=false", "device=cpu", "logger=none", "cost_limit=5", "agent.compile=false"]


@pytest.mark.parametrize("constraint", ["rcpo", "ipo", "cpo"])
def test_tiny_end_to_end_run(tmp_path, constraint):
    run_dir = tmp_path / "run"
    proc = subprocess.run([sys.executable, str(ROOT / "sota-implementations" / "ppo_hlag.py"), *TINY,
                           f"constraint={constraint}", f"hydra.run.dir={run_dir}"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((run_dir / "eval.json").read_text())
    assert result["constraint"] == constraint and np.isfinite(result["TAR"]) and result["frames"] == 400


def test_on_policy_baselines_are_refused_by_the_off_policy_script(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "sota-implementations" / "dsac_hlag.py"), "constraint=cpo",
                           f"hydra.run.dir={tmp_path / 'r'}"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode != 0 and "constraint=cpo does not apply to dsac (only to ppo)" in proc.stderr
