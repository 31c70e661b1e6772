"""harmonic_backward and the optimizer wrapper with K cost losses (issue 40, item 2): the step equals the flat
K-constraint solve of harmonic_gradient on the concatenated gradients, the rule for parameters reached by a subset
of the losses, K = 1 unchanged bit for bit, the fast CPU solve against the tensor solve, the errors."""

import copy
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torch import nn

from hcrl_torchrl import HarmonicGradientOptimizerWrapper, harmonic_gradient
from hcrl_torchrl.backward import harmonic_backward
from hcrl_torchrl.harmonic import _weights_k_tensor, gram_matrix, gram_matrix_lists, harmonic_weights_k

ROOT = Path(__file__).resolve().parents[1]


class Model(nn.Module):
    """A trunk every loss reaches; ``both`` reached by the reward and cost 0 only (in the solve, the other costs'
    gradients zero there); ``reward_only``; ``cost_only`` reached by costs 0 and 1 but not the reward; ``unused``."""

    def __init__(self, k: int, dtype=torch.float32):
        super().__init__()
        self.k = k
        self.trunk = nn.Sequential(nn.Linear(4, 8), nn.Tanh(), nn.Linear(8, 8))
        self.both = nn.Linear(8, 1)
        self.reward_only = nn.Linear(8, 1)
        self.cost_heads = nn.Linear(8, k)
        self.cost_only = nn.Linear(4, 2)
        self.unused = nn.Linear(3, 3)
        self.to(dtype)

    def losses(self, x):
        z = self.trunk(x)
        b = self.both(z).squeeze(-1)
        reward = (self.reward_only(z).squeeze(-1) ** 2).mean() + z.mean() + b.mean()
        heads = self.cost_heads(z)
        extra = self.cost_only(x)
        costs = [(heads[:, i] - 1).abs().mean() - (i + 1) * z[:, i].mean() for i in range(self.k)]
        costs[0] = costs[0] + (b ** 2).mean() + extra[:, 0].mean()
        costs[1] = costs[1] + (extra[:, 1] ** 2).mean()
        return reward, torch.stack(costs)


def make(k, seed=0, dtype=torch.float32):
    torch.manual_seed(seed)
    return Model(k, dtype), torch.randn(16, 4, dtype=dtype)


def expected(model, x, lam, rho0=0.9, adaptive=True):
    """The documented rule by hand: the flat K-constraint solve over the trunk and ``both`` (zeros where a cost does
    not reach), g_r on ``reward_only``, sum_k lambda_k g_k on ``cost_only``, nothing on ``unused``."""
    reward, costs = model.losses(x)
    solve = [*model.trunk.parameters(), *model.both.parameters()]  # reached by the reward and some cost
    everything = solve + [*model.cost_heads.parameters(), *model.reward_only.parameters(),
                          *model.cost_only.parameters()]

    def grads(loss):
        return [g if g is not None else torch.zeros_like(p)
                for p, g in zip(everything, torch.autograd.grad(loss, everything, retain_graph=True, allow_unused=True))]

    g_r = grads(reward)
    g_c = [grads(c) for c in costs]
    flat = lambda gs: torch.cat([g.reshape(-1) for g in gs[:len(solve)]])  # noqa: E731
    h, stats = harmonic_gradient(flat(g_r), torch.stack([flat(g) for g in g_c]), lam, rho0, adaptive=adaptive,
                                 return_stats=True)
    out = {p: v.view_as(p) for p, v in zip(solve, h.split([p.numel() for p in solve]))}
    for j, p in enumerate(everything):
        if p in out:
            continue
        if any(p is q for q in model.reward_only.parameters()):
            out[p] = g_r[j]
        else:  # cost_heads, cost_only (reached by costs only): the nominal cost part
            out[p] = sum(lam[i].to(p.dtype) * g_c[i][j] for i in range(len(costs)))
    return out, stats


@pytest.mark.parametrize("k", [2, 3])
@pytest.mark.parametrize("mode", ["sequential", "batched"])
@pytest.mark.parametrize("adaptive", [True, False])
def test_k_costs_equal_the_flat_solve_with_the_subset_rule(k, mode, adaptive):
    model, x = make(k)
    lam = torch.tensor([0.5, 1.5, 0.2][:k])
    want, stats = expected(model, x, lam, adaptive=adaptive)
    reward, costs = model.losses(x)
    params = list(model.parameters())
    step = harmonic_backward(reward, costs, lam, params, adaptive=adaptive, gradients=mode)
    assert step.written
    for name, p in model.named_parameters():
        if name.startswith("unused"):
            assert p.grad is None
            continue
        torch.testing.assert_close(p.grad, want[p], rtol=1e-5, atol=1e-6, msg=name)
    for name in ("weights", "dots", "lambda_eff", "cos", "rho", "value"):
        mine = step.stats["dot_r" if name == "dots" else name]
        ref = stats.dots[0] if name == "dots" else getattr(stats, name)
        torch.testing.assert_close(mine, ref, rtol=1e-4, atol=1e-6)
    assert step.stats["dot_c"].shape == (k,) and step.stats["weights"].shape == (k + 1,)


def test_float64_network_matches_to_rounding_and_a_sequence_of_costs_is_the_vector():
    model, x = make(3, seed=1, dtype=torch.float64)
    lam = torch.tensor([0.3, 0.0, 2.0], dtype=torch.float64)
    want, _ = expected(model, x, lam)
    reward, costs = model.losses(x)
    harmonic_backward(reward, list(costs.unbind(0)), lam, list(model.parameters()))
    for name, p in model.named_parameters():
        if not name.startswith("unused"):
            torch.testing.assert_close(p.grad, want[p], rtol=1e-11, atol=1e-13, msg=name)


def test_accumulates_into_existing_grad():
    model, x = make(2, seed=2)
    lam = torch.tensor([0.4, 0.9])
    want, _ = expected(model, x, lam)
    for p in model.parameters():
        p.grad = torch.ones_like(p)
    harmonic_backward(*model.losses(x), lam, list(model.parameters()))
    for name, p in model.named_parameters():
        torch.testing.assert_close(p.grad, torch.ones_like(p) + want.get(p, torch.zeros_like(p)), rtol=1e-5,
                                   atol=1e-6, msg=name)


def test_wrapper_reads_a_vector_cost_and_vector_multiplier():
    model, x = make(2, seed=3)
    ref = copy.deepcopy(model)
    lam = torch.tensor([0.5, 1.5])
    want, stats = expected(ref, x, lam)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(model.parameters(), lr=0.1), cost_key="objective_cost")
    reward, costs = model.losses(x)
    opt.step(TensorDict(loss_actor=reward, objective_cost=costs, lagrange=lam))
    for (name, p), p_ref in zip(model.named_parameters(), ref.parameters()):
        if name.startswith("unused"):
            assert p.grad is None and torch.equal(p, p_ref)
            continue
        torch.testing.assert_close(p, p_ref - 0.1 * want[p_ref], rtol=1e-5, atol=1e-6)
    assert opt.last_stats["lambda_eff"].shape == (2,) and bool(opt.last_stats["finite"])
    torch.testing.assert_close(opt.last_stats["weights"], stats.weights, rtol=1e-4, atol=1e-6)


def test_nonfinite_policies_and_grad_scaler_with_k_costs():
    model, x = make(2, seed=4)
    params = list(model.parameters())
    lam = torch.tensor([0.5, 1.5])
    reward, costs = model.losses(x)
    with pytest.raises(FloatingPointError, match=r"non-finite value of the cost loss .*entry 1"):
        harmonic_backward(reward, costs * torch.tensor([1.0, float("inf")]), lam, params)
    assert all(p.grad is None for p in params)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(params, lr=0.1), cost_key="c", nonfinite="skip")
    reward, costs = model.losses(x)
    assert not opt.backward({"loss_actor": reward, "c": costs, "lagrange": torch.tensor([0.5, float("nan")])})
    assert opt.skipped_steps == 1 and all(p.grad is None for p in params)
    # a GradScaler: the losses scaled, scaler.step unscales (the harmonic step is homogeneous): the same step
    ref = copy.deepcopy(model)
    want, _ = expected(ref, x, lam)
    scaler = torch.amp.GradScaler("cpu", init_scale=2.0 ** 10)
    reward, costs = model.losses(x)
    opt.zero_grad()
    opt.step({"loss_actor": reward, "c": costs, "lagrange": lam}, grad_scaler=scaler)
    scaler.update()
    for (name, p), p_ref in zip(model.named_parameters(), ref.parameters()):
        if not name.startswith("unused"):
            torch.testing.assert_close(p, p_ref - 0.1 * want[p_ref], rtol=1e-5, atol=1e-6, msg=name)


def test_bad_shapes_name_both():
    model, x = make(3, seed=5)
    reward, costs = model.losses(x)
    params = list(model.parameters())
    with pytest.raises(ValueError, match=r"cost loss has shape \(3,\).*multiplier has shape \(2,\)"):
        harmonic_backward(reward, costs, torch.tensor([0.5, 0.5]), params)
    opt = HarmonicGradientOptimizerWrapper(torch.optim.SGD(params, lr=0.1), cost_key="objective_cost")
    with pytest.raises(ValueError, match=r"cost loss 'objective_cost' has shape \(3,\).*multiplier 'lagrange' has "
                                         r"shape \(2,\)"):
        opt.backward({"loss_actor": reward, "objective_cost": costs, "lagrange": torch.tensor([0.5, 0.5])})
    with pytest.raises(ValueError, match=r"cost loss has shape \(\) .*multiplier has shape \(3,\)"):
        harmonic_backward(reward, costs.sum(), torch.ones(3), params)
    with pytest.raises(ValueError, match=r"must be a scalar tensor or a vector of K cost losses .* got \(3, 1\)"):
        harmonic_backward(reward, costs[:, None], torch.ones(3), params)
    with pytest.raises(ValueError, match=r"multiplier must be >= 0, got \[0.5, -1.0, 0.5\]"):
        harmonic_backward(reward, costs, torch.tensor([0.5, -1.0, 0.5]), params)
    assert all(p.grad is None for p in params)


def _old_backward():
    """backward.py at 4b99039, the revision before the K-cost backward (None without git)."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        return None
    try:
        from bench.common.revision import module_of
    except ImportError:
        return None
    try:
        return module_of("4b99039", "hcrl_torchrl/backward.py", Path(tempfile.mkdtemp()))
    except subprocess.CalledProcessError:
        return None


@pytest.mark.parametrize("mode", ["sequential", "batched"])
def test_k1_is_todays_step_bit_for_bit(mode):
    """A scalar cost with a scalar multiplier (also given as shape (1,)) is the one-cost step of the revision
    before the K path, bit for bit."""
    from tests.test_optim import make as make_k1

    old = _old_backward()
    results = []
    for variant in ("scalar", "shape (1,)", "old"):
        if variant == "old" and old is None:
            continue
        model, x = make_k1(7)
        td = model.losses(x)
        cost, lam = td["loss_actor_cost"], td["lagrange"]
        if variant == "shape (1,)":
            cost, lam = cost.reshape(1), lam.reshape(1)
        fn = old.harmonic_backward if variant == "old" else harmonic_backward
        step = fn(td["loss_actor"], cost, lam, list(model.parameters()), gradients=mode)
        results.append(([p.grad for p in model.parameters()], step.stats))
    for grads, stats in results[1:]:
        assert all((a is None and b is None) or torch.equal(a, b) for a, b in zip(results[0][0], grads))
        assert stats.keys() == results[0][1].keys()
        assert all(torch.equal(stats[k], results[0][1][k]) for k in stats)


def test_fast_cpu_solve_equals_the_tensor_solve():
    """The host (Python float) solve of a single CPU Gram against the tensor solve, K = 1..4, generic and degenerate
    problems: h and every stat to 1e-12 (the weights themselves only where they are unique: generic problems); at
    the ends of float64's range (intermediates that overflow or underflow) the same finite flags and weights, and
    never an exception."""
    gen = torch.Generator().manual_seed(0)
    for k in (1, 2, 3, 4):
        for trial in range(40):
            n = (k + 4, 2, 60)[trial % 3]
            g_r = torch.randn(n, dtype=torch.float64, generator=gen)
            g_c = torch.randn(k, n, dtype=torch.float64, generator=gen)
            generic = n > k + 1
            if trial % 5 == 1:
                g_c[0] = -0.7 * g_r  # 0 in the hull: degenerate
            if trial % 7 == 2:
                g_c[-1] = g_c[0]
                generic = False
            lam = torch.rand(k, dtype=torch.float64, generator=gen) * 2
            gram = gram_matrix(g_r, g_c)
            for adaptive in (False, True):
                fast = harmonic_weights_k(gram, lam, 0.8, adaptive=adaptive)
                slow = _weights_k_tensor(gram, lam, 0.8, adaptive)
                g = torch.cat((g_r[None], g_c))
                h_fast, h_slow = fast.weights @ g, slow.weights @ g
                assert float((h_fast - h_slow).norm()) <= 1e-12 * float(h_slow.norm()) + 1e-300
                for name in ("dots", "value", "cos", "rho", "norm_ratio"):
                    torch.testing.assert_close(getattr(fast, name), getattr(slow, name), rtol=1e-12, atol=1e-12)
                assert bool(fast.degenerate) == bool(slow.degenerate) and bool(fast.finite)
                if generic and not bool(slow.degenerate):
                    for name in ("weights", "alpha", "lambda_eff"):
                        torch.testing.assert_close(getattr(fast, name), getattr(slow, name), rtol=1e-10, atol=1e-12)
    for scale, multiplier in ((1e150, 1e300), (1e150, 0.5), (1e-160, 1e300), (1e-300, 0.5)):
        for k in (1, 2, 3):
            g = torch.randn(k + 1, 6, dtype=torch.float64, generator=gen) * scale
            gram, lam = gram_matrix(g[0], g[1:]), torch.full((k,), multiplier, dtype=torch.float64)
            fast, slow = harmonic_weights_k(gram, lam, 0.9, adaptive=True), _weights_k_tensor(gram, lam, 0.9, True)
            assert bool(fast.finite) == bool(slow.finite), (scale, multiplier, k)
            torch.testing.assert_close(fast.weights, slow.weights, rtol=1e-10, atol=0.0, equal_nan=True)
    bad = gram_matrix(torch.ones(3, dtype=torch.float64), torch.ones(2, 3, dtype=torch.float64))
    bad[0, 1] = float("nan")
    fast, slow = harmonic_weights_k(bad, [1.0, 1.0], 0.5), _weights_k_tensor(bad, [1.0, 1.0], 0.5, False)
    for name in fast._fields:
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.shape == b.shape and a.dtype == b.dtype and torch.equal(a.isnan(), b.isnan())


def test_the_list_gram_equals_the_flat_gram():
    gen = torch.Generator().manual_seed(3)
    shapes = [(5, 3), (7,), (0,), (4, 2, 2)]
    rows = [[torch.randn(s, generator=gen) for s in shapes] for _ in range(4)]
    flat = torch.stack([torch.cat([g.reshape(-1) for g in row]) for row in rows]).double()
    torch.testing.assert_close(gram_matrix_lists(rows), flat @ flat.T, rtol=1e-14, atol=1e-14)
    mixed = [[g.double() if j == 1 else g for j, g in enumerate(row)] for row in rows]
    torch.testing.assert_close(gram_matrix_lists(mixed), flat @ flat.T, rtol=1e-14, atol=1e-14)
    assert np.isfinite(gram_matrix_lists(rows).numpy()).all()


@pytest.mark.parametrize("block", [7, 16, 1 << 15])
def test_the_list_gram_over_blocks(monkeypatch, block):
    """Pieces split across the float64 blocks and packed together into them (the last block partial) give the
    flat float64 Gram, exactly symmetric; mixed dtypes are cast into the block exactly."""
    import hcrl_torchrl.harmonic as harmonic_module

    monkeypatch.setattr(harmonic_module, "_GRAM_BLOCK", block)
    gen = torch.Generator().manual_seed(4)
    shapes = [(9, 5), (3,), (33,), (2, 7)]
    for m in (2, 3, 5):
        rows = [[torch.randn(s, generator=gen) for s in shapes] for _ in range(m)]
        rows[-1][1] = rows[-1][1].double()
        rows[0][0] = rows[0][0].t().contiguous().t()  # a strided gradient is copied as it is laid out
        flat = torch.stack([torch.cat([g.double().reshape(-1) for g in row]) for row in rows])
        for _ in range(2):  # the layout's plan built, then reused
            got = gram_matrix_lists(rows)
            torch.testing.assert_close(got, flat @ flat.T, rtol=1e-14, atol=1e-13)
            assert torch.equal(got, got.T)
