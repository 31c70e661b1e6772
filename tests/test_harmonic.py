"""harmonic_gradient against an independent SOCP solve of paper Eq. (1), plus its documented edge cases."""

import math

import cvxpy as cp
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

import hcrl_torchrl.harmonic as harmonic_module
from hcrl_torchrl import adaptive_rho, harmonic_gradient
from hcrl_torchrl.harmonic import DEGENERATE_TOL, batched_gram, gram, harmonic_weights


@pytest.fixture(autouse=True, params=["host", "device"])
def ops_path(request, monkeypatch):
    """Run every test on both code paths of the solve: Python floats (CPU) and 0-d tensors (CUDA, compile)."""
    if request.param == "device":
        monkeypatch.setattr(harmonic_module, "_host_scalars", lambda *args: None)
    return request.param


def socp_value(g_r, g_c, lam, rho):
    """Optimal worst-case decrease of Eq. (1), solved by cvxpy as a second-order cone program."""
    g_hat = g_r + lam * g_c
    h, t = cp.Variable(g_r.shape[0]), cp.Variable()
    radius = rho * np.linalg.norm(g_hat)
    problem = cp.Problem(cp.Maximize(t), [g_r @ h >= t, g_c @ h >= t, cp.norm(h - g_hat) <= radius])
    problem.solve(solver=cp.CLARABEL)
    # the reference itself may not converge on extreme inputs (e.g. entries of 1e-116 beside 7): such an example
    # says nothing about the closed form, so hypothesis draws another (an explicit @example still must solve)
    assume(problem.status != cp.OPTIMAL_INACCURATE)
    assert problem.status == cp.OPTIMAL, problem.status
    return problem.value


def worst_case(g_r, g_c, h):
    return min(float(g_r @ h), float(g_c @ h))


vectors = st.integers(2, 6).flatmap(
    lambda n: st.tuples(
        st.lists(st.floats(-10, 10, allow_nan=False, width=64), min_size=n, max_size=n),
        st.lists(st.floats(-10, 10, allow_nan=False, width=64), min_size=n, max_size=n),
    )
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(vectors, st.floats(0, 5), st.floats(0, 0.99))
@example(([1e-07, 1e-07], [0.0, -1.0]), 0.0, 0.75)  # g_r below DEGENERATE_TOL of g_c: the degenerate branch
def test_matches_socp_optimum(pair, lam, rho):
    g_r, g_c = (np.asarray(v, dtype=np.float64) for v in pair)
    g_hat = g_r + lam * g_c
    h, stats = harmonic_gradient(torch.from_numpy(g_r), torch.from_numpy(g_c), lam, rho, return_stats=True)
    h = h.numpy()
    scale = (np.linalg.norm(g_r) + np.linalg.norm(g_c)) * (1 + rho) * np.linalg.norm(g_hat) + 1e-12
    # feasible: inside the trust region around g_hat
    assert np.linalg.norm(h - g_hat) <= rho * np.linalg.norm(g_hat) * (1 + 1e-9) + 1e-12
    alpha = float(stats.alpha)
    d_norm = np.linalg.norm(alpha * g_r + (1 - alpha) * g_c)
    if d_norm <= DEGENERATE_TOL * (np.linalg.norm(g_r) + np.linalg.norm(g_c)) and rho > 0:
        # the documented degenerate branch (docs/harmonic_gradient.md section 5): the Lagrangian step itself, which
        # can be short of the optimum when one gradient is below DEGENERATE_TOL of the other
        np.testing.assert_allclose(h, g_hat, rtol=1e-12, atol=0.0)
        return
    # optimal: its worst-case decrease equals the SOCP optimum
    assert worst_case(g_r, g_c, h) == pytest.approx(socp_value(g_r, g_c, lam, rho), abs=2e-6 * scale + 1e-7)
    # the diagnostics are the inner products of the returned h
    assert float(stats.dot_r) == pytest.approx(float(g_r @ h), abs=1e-9 * scale)
    assert float(stats.dot_c) == pytest.approx(float(g_c @ h), abs=1e-9 * scale)
    assert 0.0 <= float(stats.alpha) <= 1.0
    # the bound ||h|| <= (1 + rho) ||g_hat||
    assert np.linalg.norm(h) <= (1 + rho) * np.linalg.norm(g_hat) * (1 + 1e-9) + 1e-12


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(vectors, st.floats(0, 5), st.floats(0.05, 0.99))
def test_interior_alpha_equalises_decreases(pair, lam, rho):
    g_r, g_c = (torch.tensor(v, dtype=torch.float64) for v in pair)
    h, stats = harmonic_gradient(g_r, g_c, lam, rho, return_stats=True)
    alpha = float(stats.alpha)
    d = alpha * g_r + (1 - alpha) * g_c
    if 1e-6 < alpha < 1 - 1e-6 and float(d.norm()) > 1e-3 * float(g_r.norm() + g_c.norm()):
        scale = float((g_r.norm() + g_c.norm()) * h.norm())
        assert float(g_r @ h) == pytest.approx(float(g_c @ h), abs=1e-8 * scale)
    elif alpha == 0.0:  # cost binding: <g_c, h> is the worst case
        assert float(g_c @ h) <= float(g_r @ h) + 1e-9 * float((g_r.norm() + g_c.norm()) * h.norm() + 1)
    elif alpha == 1.0:  # reward binding
        assert float(g_r @ h) <= float(g_c @ h) + 1e-9 * float((g_r.norm() + g_c.norm()) * h.norm() + 1)


def test_argmin_beats_papers_argmax_on_conflicting_gradients():
    """The paper's Eq. (3) says argmax; the argmax endpoint is strictly worse on conflicting instances."""
    gen = torch.Generator().manual_seed(0)
    worse = 0
    for _ in range(50):
        g_r, g_c = torch.randn(10, generator=gen, dtype=torch.float64), torch.randn(10, generator=gen, dtype=torch.float64)
        if float(g_r @ g_c) >= 0:
            continue
        lam, rho = 1.0, 0.8
        g_hat = g_r + lam * g_c
        radius = rho * g_hat.norm()

        def value_at(alpha):
            d = alpha * g_r + (1 - alpha) * g_c
            return worst_case(g_r, g_c, g_hat + radius * d / d.norm())

        def dual(alpha):
            d = alpha * g_r + (1 - alpha) * g_c
            return float(d @ g_hat + radius * d.norm())

        argmax_alpha = 0.0 if dual(0.0) >= dual(1.0) else 1.0  # F convex: its argmax is an endpoint
        ours = worst_case(g_r, g_c, harmonic_gradient(g_r, g_c, lam, rho))
        assert ours >= value_at(argmax_alpha) - 1e-12
        worse += ours > value_at(argmax_alpha) + 1e-6
    assert worse >= 10


@pytest.mark.parametrize("lam", [0.0, 0.3, 2.0])
def test_rho_zero_is_lagrangian(lam):
    g_r, g_c = torch.randn(7, dtype=torch.float64), torch.randn(7, dtype=torch.float64)
    torch.testing.assert_close(harmonic_gradient(g_r, g_c, lam, 0.0), g_r + lam * g_c)


def test_multiplier_zero_matches_socp():
    g_r, g_c = torch.tensor([1.0, 2.0, -1.0], dtype=torch.float64), torch.tensor([-2.0, 0.5, 1.0], dtype=torch.float64)
    h = harmonic_gradient(g_r, g_c, 0.0, 0.6)
    assert worst_case(g_r, g_c, h) == pytest.approx(socp_value(g_r.numpy(), g_c.numpy(), 0.0, 0.6), abs=1e-6)
    assert float((h - g_r).norm()) <= 0.6 * float(g_r.norm()) + 1e-12


def test_zero_nominal_gradient_gives_zero():
    g_r = torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    h, stats = harmonic_gradient(g_r, -g_r / 2.0, 2.0, 0.9, return_stats=True)  # g_hat = 0
    assert torch.equal(h, torch.zeros(3, dtype=torch.float64))
    assert float(stats.norm_ratio) == 1.0


def test_both_zero_gives_zero():
    z = torch.zeros(4)
    h, stats = harmonic_gradient(z, z, 1.0, 0.9, return_stats=True)
    assert torch.equal(h, z) and bool(stats.finite)


@pytest.mark.parametrize("which", ["reward", "cost"])
def test_one_zero_gradient_gives_nominal(which):
    g = torch.tensor([0.3, -1.0, 2.0], dtype=torch.float64)
    z = torch.zeros(3, dtype=torch.float64)
    g_r, g_c = (z, g) if which == "reward" else (g, z)
    torch.testing.assert_close(harmonic_gradient(g_r, g_c, 1.5, 0.9), g_r + 1.5 * g_c)


@pytest.mark.parametrize("c", [0.2, 1.0, 3.0])
def test_parallel_gradients_stretch_nominal(c):
    g_r = torch.tensor([1.0, 2.0, -0.5], dtype=torch.float64)
    lam, rho = 0.7, 0.5
    h = harmonic_gradient(g_r, c * g_r, lam, rho)
    torch.testing.assert_close(h, (1 + rho) * (g_r + lam * c * g_r))


@pytest.mark.parametrize("c,lam", [(0.5, 1.0), (2.0, 1.0), (1.0, 3.0)])
def test_antiparallel_gradients_shrink_nominal(c, lam):
    g_r = torch.tensor([1.0, 2.0, -0.5], dtype=torch.float64)
    rho = 0.5
    h = harmonic_gradient(g_r, -c * g_r, lam, rho)
    g_hat = g_r - lam * c * g_r
    torch.testing.assert_close(h, (1 - rho) * g_hat)
    assert worst_case(g_r.numpy(), -c * g_r.numpy(), h.numpy()) == pytest.approx(
        socp_value(g_r.numpy(), -c * g_r.numpy(), lam, rho), abs=1e-6
    )


def test_degenerate_threshold_is_relative():
    """d(a*) below DEGENERATE_TOL (relative to ||g_r|| + ||g_c||) falls back to g_hat, at any scale."""
    for scale in (1e-20, 1.0, 1e20):
        g_c = torch.tensor([1.0, 0.0], dtype=torch.float64) * scale
        tiny = torch.tensor([0.0, 1.0], dtype=torch.float64) * scale * DEGENERATE_TOL * 0.1
        h = harmonic_gradient(tiny, g_c, 1.0, 0.9)  # a* = 1 (reward binding), ||d|| = ||g_r|| below tolerance
        torch.testing.assert_close(h, tiny + g_c)
        big = torch.tensor([0.0, 1.0], dtype=torch.float64) * scale * 1e-3
        h = harmonic_gradient(big, g_c, 1.0, 0.9)  # well above tolerance: the correction is applied
        assert float(h[1]) > 10 * float(big[1])


def test_equal_gradients():
    g = torch.tensor([1.0, -1.0, 3.0], dtype=torch.float64)
    h, stats = harmonic_gradient(g, g.clone(), 0.5, 0.4, return_stats=True)
    assert float(stats.alpha) == 0.5
    torch.testing.assert_close(h, 1.5 * (1 + 0.4) * g)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", ["g_r", "g_c", "multiplier"])
def test_nonfinite_input_gives_all_nan(bad, where):
    g_r, g_c, lam = torch.ones(5), torch.arange(5.0), 1.0
    if where == "g_r":
        g_r[2] = bad
    elif where == "g_c":
        g_c[0] = bad
    elif bad < 0:  # -inf is a negative multiplier: rejected up front
        with pytest.raises(ValueError, match="multiplier must be >= 0"):
            harmonic_gradient(g_r, g_c, torch.tensor(bad), 0.5)
        return
    else:
        lam = torch.tensor(bad)
    h, stats = harmonic_gradient(g_r, g_c, lam, 0.5, return_stats=True)
    assert torch.isnan(h).all()
    assert not bool(stats.finite)


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16, torch.float16])
def test_low_precision_inputs(dtype):
    gen = torch.Generator().manual_seed(1)
    g_r, g_c = torch.randn(1000, generator=gen), torch.randn(1000, generator=gen)
    g_r, g_c = g_r.to(dtype), g_c.to(dtype)
    h = harmonic_gradient(g_r, g_c, 0.8, 0.7)
    assert h.dtype == dtype
    ref = harmonic_gradient(g_r.double(), g_c.double(), 0.8, 0.7)
    tol = {torch.float32: 1e-5, torch.bfloat16: 2e-2, torch.float16: 2e-3}[dtype]
    torch.testing.assert_close(h.double(), ref, rtol=tol, atol=tol * float(ref.abs().max()))


def test_gram_accumulates_in_float64():
    g_r = torch.full((10**6,), 0.1, dtype=torch.float32)
    g = gram(g_r, g_r)
    assert g.dtype == torch.float64
    exact = 10**6 * float(np.float32(0.1)) ** 2
    assert float(g[0]) == pytest.approx(exact, rel=1e-9)  # float32 accumulation is ~1e-6 off


@pytest.mark.parametrize("sizes", [[1], [3, 70_000, 1, 65_536, 131_073, 5], [65_535, 2], [65_536, 65_536]])
def test_gram_sum_over_tensors_equals_the_float64_gram_of_their_concatenation(sizes):
    """The CPU path packs the tensors into chunks of its float64 buffer (pieces that span chunk boundaries,
    tensors smaller and larger than a chunk); the result is the Gram of the concatenated float64 vectors."""
    from hcrl_torchrl.harmonic import gram_sum

    gen = torch.Generator().manual_seed(len(sizes))
    grads_r = [torch.randn(n, generator=gen) * (i + 1) for i, n in enumerate(sizes)]
    grads_c = [torch.randn(n, generator=gen) - 0.3 for n in sizes]
    grads_r[0] = grads_r[0].reshape(-1, 1) if sizes[0] > 1 else grads_r[0]  # shapes are flattened
    grads_c[0] = grads_c[0].reshape(-1, 1) if sizes[0] > 1 else grads_c[0]
    a = torch.cat([g.reshape(-1) for g in grads_r]).double()
    b = torch.cat([g.reshape(-1) for g in grads_c]).double()
    expected = torch.stack((a @ a, a @ b, b @ b))
    for _ in range(2):  # the cached buffer holds the previous call's values: nothing of them may leak in
        got = gram_sum(grads_r, grads_c)
        assert got.dtype == torch.float64
        torch.testing.assert_close(got, expected, rtol=1e-12, atol=0)


def test_tensor_arguments_and_devices():
    g_r, g_c = torch.tensor([1.0, 0.0]), torch.tensor([-0.5, 1.0])
    h1 = harmonic_gradient(g_r, g_c, torch.tensor(1.0), torch.tensor(0.5))
    h2 = harmonic_gradient(g_r, g_c, 1.0, 0.5)
    torch.testing.assert_close(h1, h2)


def test_traces_without_graph_breaks():
    """fullgraph=True fails on any host sync (.item(), numpy) or data-dependent Python control flow."""
    fn = torch.compile(harmonic_gradient, fullgraph=True, backend="eager")
    g_r, g_c = torch.randn(50), torch.randn(50)
    lam, rho = torch.tensor(0.7), torch.tensor(0.4)
    torch.testing.assert_close(fn(g_r, g_c, lam, rho), harmonic_gradient(g_r, g_c, lam, rho))
    weights = torch.compile(harmonic_weights, fullgraph=True, backend="eager")
    stats = weights(gram(g_r, g_c), lam, rho)
    assert stats.alpha.shape == ()


def test_adaptive_rho_matches_angle():
    gen = torch.Generator().manual_seed(2)
    for _ in range(20):
        g_r, g_c = torch.randn(6, generator=gen, dtype=torch.float64), torch.randn(6, generator=gen, dtype=torch.float64)
        phi = math.acos(float(g_r @ g_c / (g_r.norm() * g_c.norm())))
        assert float(adaptive_rho(g_r, g_c, 0.9)) == pytest.approx(0.9 * math.sin(phi / 2), rel=1e-10)
    g = torch.tensor([1.0, 2.0], dtype=torch.float64)
    assert float(adaptive_rho(g, 3 * g, 0.9)) == pytest.approx(0.0, abs=1e-7)
    assert float(adaptive_rho(g, -g, 0.9)) == pytest.approx(0.9)
    assert float(adaptive_rho(g, torch.zeros(2, dtype=torch.float64), 0.9)) == pytest.approx(0.9 * math.sqrt(0.5))


def test_stats_cos_and_ratio():
    g_r, g_c = torch.tensor([1.0, 0.0], dtype=torch.float64), torch.tensor([1.0, 1.0], dtype=torch.float64)
    h, stats = harmonic_gradient(g_r, g_c, 1.0, 0.3, return_stats=True)
    assert float(stats.cos) == pytest.approx(1 / math.sqrt(2))
    assert float(stats.rho) == pytest.approx(0.3)
    assert float(stats.norm_ratio) == pytest.approx(float(h.norm() / (g_r + g_c).norm()))


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(rho=1.0), r"rho must be in \[0, 1\), got 1.0"),
        (dict(rho=-0.1), r"rho must be in \[0, 1\), got -0.1"),
        (dict(rho=math.nan), r"rho must be in \[0, 1\), got nan"),
        (dict(rho=torch.tensor(1.5)), r"rho must be in \[0, 1\), got 1.5"),
        (dict(multiplier=-1.0), r"multiplier must be >= 0.*got -1.0"),
        (dict(multiplier=torch.tensor(-0.5)), r"multiplier must be >= 0.*got -0.5"),
        (dict(g_c=torch.zeros(4)), r"same shape, got g_r \(3,\) and g_c \(4,\)"),
    ],
)
def test_bad_input(kwargs, match):
    args = dict(g_r=torch.zeros(3), g_c=torch.zeros(3), multiplier=1.0, rho=0.5)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        harmonic_gradient(**args)


def test_bad_types():
    with pytest.raises(TypeError, match="rho must be a number"):
        harmonic_gradient(torch.zeros(2), torch.zeros(2), 1.0, True)
    with pytest.raises(ValueError, match="rho0 must be in"):
        adaptive_rho(torch.ones(2), torch.ones(2), 1.0)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(vectors, st.floats(0, 5), st.floats(0, 0.99), st.booleans())
def test_host_and_device_paths_agree(pair, lam, rho, adaptive):
    g = gram(torch.tensor(pair[0], dtype=torch.float64), torch.tensor(pair[1], dtype=torch.float64))
    host = harmonic_weights(g, lam, rho, adaptive=adaptive)
    device = harmonic_module._solve(*g.unbind(), torch.tensor(lam, dtype=torch.float64),
                                    torch.tensor(rho, dtype=torch.float64),
                                    torch.tensor(rho, dtype=torch.float64) if adaptive else None,
                                    harmonic_module._TensorOps)
    for name, value in zip(("w_r", "w_c", "alpha", "cos", "norm_ratio", "rho", "dot_r", "dot_c"), device):
        torch.testing.assert_close(getattr(host, name), value, rtol=1e-12, atol=1e-12, msg=name)


def test_batched_solves_match_single_solves():
    gen = torch.Generator().manual_seed(3)
    g_r, g_c = torch.randn(32, 5, generator=gen, dtype=torch.float64), torch.randn(32, 5, generator=gen, dtype=torch.float64)
    g_c[0] = 0.0  # a degenerate entry among regular ones
    g_r[1, 0] = float("nan")  # a non-finite entry does not spill into the others
    lam = torch.rand(32, generator=gen, dtype=torch.float64) * 3
    stats = harmonic_weights(batched_gram(g_r, g_c), lam, 0.8, adaptive=True)
    assert stats.w_r.shape == (32,) and stats.finite.tolist() == [True] + [False] + [True] * 30
    for i in (0, *range(2, 32)):
        h_i = harmonic_gradient(g_r[i], g_c[i], float(lam[i]), 0.8, adaptive=True)
        torch.testing.assert_close(stats.w_r[i] * g_r[i] + stats.w_c[i] * g_c[i], h_i)


@pytest.mark.parametrize("device_ops", [False, True])
def test_tiny_radius_is_finite(device_ops):
    """rho = 5.8e-161 with p1 = 0 made delta / denom overflow (inf * 0 = NaN) while `finite` said True."""
    g_r = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    g_c = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    rho = torch.tensor(5.783397518340109e-161, dtype=torch.float64) if device_ops else 5.783397518340109e-161
    h, stats = harmonic_gradient(g_r, g_c, 1.0, rho, return_stats=True)
    assert bool(stats.finite) and torch.isfinite(h).all()
    torch.testing.assert_close(h, g_r + g_c)  # a vanishing trust region is the Lagrangian step


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64, torch.bfloat16])
def test_gram_sum_across_chunk_boundaries(monkeypatch, dtype):
    """With a small chunk, tensors that end on, straddle and span several chunk boundaries, over repeated calls
    (the cached buffers hold the previous values), and mixed dtypes: the Gram of the float64 concatenation."""
    from hcrl_torchrl import harmonic as harmonic_module
    from hcrl_torchrl.harmonic import gram_sum

    monkeypatch.setattr(harmonic_module, "_GRAM_CHUNK", 100)
    monkeypatch.setattr(harmonic_module._GRAM_BUFFERS, "buffers", {}, raising=False)
    gen = torch.Generator().manual_seed(7)
    for sizes in ([100], [99, 1, 100], [37, 250, 13], [1] * 130, [1000]):
        grads_r = [torch.randn(n, generator=gen).to(dtype) for n in sizes]
        grads_c = [(torch.randn(n, generator=gen) - 0.2).to(dtype) for n in sizes]
        a = torch.cat(grads_r).double()
        b = torch.cat(grads_c).double()
        expected = torch.stack((a @ a, a @ b, b @ b))
        torch.testing.assert_close(gram_sum(grads_r, grads_c), expected, rtol=1e-12, atol=0)
    mixed_r = [torch.randn(150, generator=gen), torch.randn(70, generator=gen, dtype=torch.float64)]
    mixed_c = [torch.randn(150, generator=gen), torch.randn(70, generator=gen, dtype=torch.float64)]
    a, b = torch.cat([g.double() for g in mixed_r]), torch.cat([g.double() for g in mixed_c])
    torch.testing.assert_close(gram_sum(mixed_r, mixed_c), torch.stack((a @ a, a @ b, b @ b)), rtol=1e-12, atol=0)


def test_the_maths_core_imports_without_torchrl():
    """harmonic, optim, multipliers and constraints import only torch: neither torchrl nor tensordict is loaded by
    them or by the package's top level (the losses load on first use)."""
    import subprocess
    import sys

    code = ("import sys, hcrl_torchrl.harmonic, hcrl_torchrl.backward, hcrl_torchrl.optim\n"
            "from hcrl_torchrl.backward import harmonic_backward\n"
            "from hcrl_torchrl import HarmonicGradientOptimizerWrapper, LagrangeMultiplier, constraint_method\n"
            "heavy = sorted({m.split('.')[0] for m in sys.modules} & {'torchrl', 'tensordict'})\n"
            "assert not heavy, heavy\n"
            "from hcrl_torchrl import LagrangianSACLoss\n"
            "assert 'torchrl' in sys.modules and LagrangianSACLoss.__name__ == 'LagrangianSACLoss'\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
