"""The K-cost harmonic step (harmonic_weights_k, harmonic_gradient with stacked g_c) against an independent SOCP
solve of max_h min_i <g_i, h> s.t. ||h - g_hat|| <= rho ||g_hat||, its optimality certificate, K = 1 against
today's closed form, batching, the degenerate cases of docs/harmonic_gradient.md section 7, and no host sync."""

import math

import cvxpy as cp
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from hcrl_torchrl import adaptive_rho, harmonic_gradient
from hcrl_torchrl.harmonic import (DEGENERATE_TOL, HarmonicStatsK, adaptive_rho_k, batched_gram_matrix, combine_k,
                                   gram_matrix, gram_matrix_sum, harmonic_weights_k)


def socp_value(G: np.ndarray, lam: np.ndarray, rho: float) -> float:
    """Optimal worst-case decrease, by cvxpy (Clarabel) on the primal; the problem is scaled to unit entries first
    (the value scales with the square) so that the solver's absolute tolerances are relative ones."""
    g_hat = G[0] + lam @ G[1:]
    s = float(np.abs(G).max())
    if s == 0.0 or rho * np.linalg.norm(g_hat) == 0.0:
        return float((G @ g_hat).min())  # the trust region is the point g_hat
    G = G / s
    g_hat = g_hat / s
    h, t = cp.Variable(G.shape[1]), cp.Variable()
    problem = cp.Problem(cp.Maximize(t), [G @ h >= t, cp.norm(h - g_hat) <= rho * np.linalg.norm(g_hat)])
    problem.solve(solver=cp.CLARABEL)
    assert problem.status == cp.OPTIMAL, problem.status
    return s * s * problem.value


KINDS = ["generic", "thin", "zero", "copy", "opposite", "near_copy", "zero_hat", "hull_zero"]


def random_problem(rng: np.random.Generator, k: int, kind: str):
    """Gradients ``G [K+1, n]`` (row 0 the reward), multipliers ``[K]`` and rho for one case of ``kind``."""
    n = int(rng.integers(1, k + 1)) if kind == "thin" else int(rng.integers(k + 1, 9))
    G = rng.standard_normal((k + 1, n)) * 10 ** rng.uniform(-3, 3)
    lam = rng.uniform(0, 3, k) * (rng.random(k) > 0.2)
    i, j = rng.choice(k + 1, 2, replace=False) if k else (0, 0)
    if kind == "zero":
        G[rng.integers(0, k + 1)] = 0.0
    elif kind == "copy":
        G[j] = G[i] * rng.choice([0.5, 1.0, 3.0])
    elif kind == "opposite":
        G[j] = -G[i] * rng.choice([0.5, 1.0, 2.0])
    elif kind == "near_copy":
        G[j] = G[i] * (1 + 1e-8 * rng.standard_normal()) + 1e-9 * np.abs(G).max() * rng.standard_normal(n)
    elif kind == "zero_hat":  # g_hat = 0: g_1 = -g_r / lambda_1, the other multipliers 0
        lam[:] = 0.0
        lam[0] = rng.uniform(0.5, 2)
        G[1] = -G[0] / lam[0]
    elif kind == "hull_zero":  # 0 is a convex combination of g_r and g_1
        G[1] = -G[0] * rng.uniform(0.5, 2)
    return G, lam, float(rng.uniform(0, 0.99))


def tolerances(G: np.ndarray, lam: np.ndarray, rho: float, weights: np.ndarray, dtype: torch.dtype):
    """(value tolerance, trust-region tolerance): the two-objective tests' 2e-6 relative to
    (sum ||g_i||)(1 + rho)||g_hat||, plus the rounding of assembling h in ``dtype`` (cancellation included)."""
    norms = np.linalg.norm(G, axis=1)
    g_hat = G[0] + lam @ G[1:]
    eps = torch.finfo(dtype).eps
    assembly = 8 * eps * float(np.abs(weights) @ norms)
    value = 2e-6 * norms.sum() * (1 + rho) * np.linalg.norm(g_hat) + 1e-9 * norms.sum() ** 2 + assembly * norms.sum()
    region = 1e-9 * rho * np.linalg.norm(g_hat) + assembly
    return value, region


def solve(G: np.ndarray, lam: np.ndarray, rho: float, dtype=torch.float64, adaptive=False):
    g = torch.tensor(G, dtype=dtype)
    h, stats = harmonic_gradient(g[0], g[1:], torch.tensor(lam), rho, adaptive=adaptive, return_stats=True)
    assert isinstance(stats, HarmonicStatsK) and h.dtype == dtype
    return h, stats


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["float32", "float64"])
@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_matches_socp_on_random_and_degenerate_problems(k, dtype):
    rng = np.random.default_rng(100 * k + (dtype == torch.float32))
    worst = 0.0
    for kind in KINDS:
        for _ in range(4):
            G, lam, rho = random_problem(rng, k, kind)
            G = torch.tensor(G, dtype=dtype).double().numpy()  # the problem the solve sees
            h, stats = solve(G, lam, rho, dtype)
            assert bool(stats.finite) and torch.isfinite(h).all(), (kind, G, lam, rho)
            h = h.double().numpy()
            g_hat = G[0] + lam @ G[1:]
            tol_value, tol_region = tolerances(G, lam, rho, stats.weights.numpy(), dtype)
            assert np.linalg.norm(h - g_hat) <= rho * np.linalg.norm(g_hat) + tol_region, (kind, G, lam, rho)
            error = abs(float((G @ h).min()) - socp_value(G, lam, rho))
            assert error <= tol_value, (kind, error, tol_value, G, lam, rho)
            worst = max(worst, error / tol_value)
            # the diagnostics are those of h = sum_i w_i g_i
            w = stats.weights.numpy()
            norms = np.linalg.norm(G, axis=1)
            np.testing.assert_allclose(stats.dots.numpy(), G @ (w @ G), rtol=1e-9,
                                       atol=1e-13 * norms.sum() * float(np.abs(w) @ norms))
            assert float(stats.value) == pytest.approx(float(stats.dots.min()))
            np.testing.assert_allclose(stats.lambda_eff.numpy(), w[1:] / w[0], rtol=1e-12)
            assert w[0] >= 1.0 and (stats.alpha >= 0).all() and float(stats.alpha.sum()) == pytest.approx(1.0)
    assert worst <= 1.0


def dual(G: np.ndarray, lam: np.ndarray, radius: float, alpha: np.ndarray) -> np.ndarray:
    g_hat = G[0] + lam @ G[1:]
    d = alpha @ G
    return d @ g_hat + radius * np.linalg.norm(d, axis=-1)


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_certificate(k):
    """At a*: the objectives of the active face decrease equally, the others at least as much, h is on the
    trust region's boundary, the dual value equals the worst-case decrease, and no simplex point has a lower F."""
    rng = np.random.default_rng(k)
    for _ in range(40):
        G, lam, _ = random_problem(rng, k, "generic")
        rho = float(rng.uniform(0.05, 0.99))
        h, stats = solve(G, lam, rho)
        h, alpha, dots = h.numpy(), stats.alpha.numpy(), stats.dots.numpy()
        g_hat = G[0] + lam @ G[1:]
        radius = rho * np.linalg.norm(g_hat)
        scale = np.linalg.norm(G, axis=1).sum() * np.linalg.norm(h)
        value = float(stats.value)
        active = alpha > 1e-9
        assert not bool(stats.degenerate)
        np.testing.assert_allclose(dots[active], value, atol=1e-9 * scale, rtol=0)
        assert (dots[~active] >= value - 1e-9 * scale).all()
        assert np.linalg.norm(h - g_hat) == pytest.approx(radius, rel=1e-9)
        assert float(dual(G, lam, radius, alpha)) == pytest.approx(value, abs=1e-9 * scale)
        samples = rng.dirichlet(np.full(k + 1, 0.5), size=300)
        assert (dual(G, lam, radius, samples) >= value - 1e-9 * scale).all()


vectors = st.integers(1, 6).flatmap(
    lambda n: st.tuples(
        st.lists(st.floats(-10, 10, allow_nan=False, width=64), min_size=n, max_size=n),
        st.lists(st.floats(-10, 10, allow_nan=False, width=64), min_size=n, max_size=n),
    )
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(vectors, st.floats(0, 5), st.floats(0, 0.99), st.booleans())
@example(([1e-07, 1e-07], [0.0, -1.0]), 0.0, 0.75, False)  # the two-objective degenerate branch (g_r tiny)
@example(([0.0, 0.0], [1.0, 2.0]), 1.0, 0.5, True)  # g_r = 0
@example(([1.0, -1.0], [1.0, -1.0]), 0.5, 0.4, False)  # g_r = g_c
@example(([1.0, 2.0], [-2.0, -4.0]), 0.5, 0.5, False)  # g_hat = 0
@example(([1.0, 2.0], [-1.0, -2.0]), 2.0, 0.5, True)  # anti-parallel
def test_k1_equals_the_two_objective_closed_form(pair, lam, rho, adaptive):
    g_r, g_c = (torch.tensor(v, dtype=torch.float64) for v in pair)
    h, stats = harmonic_gradient(g_r, g_c, lam, rho, adaptive=adaptive, return_stats=True)
    h_k, stats_k = harmonic_gradient(g_r, g_c[None], [lam], rho, adaptive=adaptive, return_stats=True)
    scale = float(g_r.norm() + g_c.norm()) * float((g_r + lam * g_c).norm()) * (1 + rho)
    a = float((g_r - g_c).pow(2).sum())
    if 0 < a <= 1e-12 * float(g_r.pow(2).sum() + g_c.pow(2).sum()):
        # the closed form's tie rule (A <= 1e-12 (g_rr + g_cc): g_r = g_c, a* = 1/2) is exact only to O(sqrt A);
        # the K-cost solve resolves the tie: its worst-case improvement is at least the closed form's
        worst = lambda v: min(float(g_r @ v), float(g_c @ v))  # noqa: E731
        assert worst(h_k) >= worst(h) - 1e-10 * scale
        return
    torch.testing.assert_close(h_k, h, rtol=1e-10, atol=1e-10 * (float(g_r.norm() + lam * g_c.norm()) + 1e-300))
    for name, today, ours in (("w_r", stats.w_r, stats_k.w_r), ("w_c", stats.w_c, stats_k.w_c[0]),
                              ("dot_r", stats.dot_r, stats_k.dot_r), ("dot_c", stats.dot_c, stats_k.dot_c[0])):
        if name.startswith("w") and float(torch.dist(g_r, g_c)) <= 1e-6 * float(g_r.norm() + g_c.norm()):
            continue  # g_r = g_c: every split of the weights gives the same h (today's a* = 1/2 is a tie)
        atol = 1e-10 * (scale if name.startswith("dot") else 1 + lam + rho)
        torch.testing.assert_close(ours, today, rtol=1e-10, atol=atol, msg=name)
    for name in ("rho", "cos", "norm_ratio"):
        torch.testing.assert_close(getattr(stats_k, name).reshape(()), getattr(stats, name), rtol=1e-12,
                                   atol=1e-12, msg=name)
    assert bool(stats_k.finite) == bool(stats.finite)


def test_k1_equals_two_objective_in_float32():
    gen = torch.Generator().manual_seed(4)
    for _ in range(20):
        g_r, g_c = torch.randn(300, generator=gen), torch.randn(300, generator=gen)
        lam, rho = float(torch.rand((), generator=gen)) * 3, float(torch.rand((), generator=gen)) * 0.99
        torch.testing.assert_close(harmonic_gradient(g_r, g_c[None], lam, rho), harmonic_gradient(g_r, g_c, lam, rho),
                                   rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("adaptive", [False, True])
def test_batched_solves_equal_single_solves(adaptive):
    gen = torch.Generator().manual_seed(5)
    b, k, n = 24, 3, 5
    G = torch.randn(b, k + 1, n, generator=gen, dtype=torch.float64)
    G[0, 2] = 0.0  # degenerate entries among regular ones
    G[1, 3] = -G[1, 0]
    G[2, 1] = G[2, 0]
    G[3, 0, 1] = math.nan  # a non-finite entry does not spill into the others
    lam = torch.rand(b, k, generator=gen, dtype=torch.float64) * 3
    rho0 = torch.rand(b, generator=gen, dtype=torch.float64) * 0.99
    stats = harmonic_weights_k(batched_gram_matrix(G), lam, rho0, adaptive=adaptive)
    assert stats.weights.shape == (b, k + 1) and stats.lambda_eff.shape == (b, k) and stats.rho.shape == (b,)
    assert stats.finite.tolist() == [True] * 3 + [False] + [True] * (b - 4)
    assert torch.isnan(stats.weights[3]).all()
    for i in (0, 1, 2, *range(4, b)):
        single = harmonic_weights_k(gram_matrix(G[i, 0], G[i, 1:]), lam[i], rho0[i], adaptive=adaptive)
        for name in HarmonicStatsK._fields:
            torch.testing.assert_close(getattr(stats, name)[i], getattr(single, name), rtol=1e-12, atol=1e-12,
                                       msg=name)
        h = harmonic_gradient(G[i, 0], G[i, 1:], lam[i], float(rho0[i]), adaptive=adaptive)
        torch.testing.assert_close(combine_k(stats.weights[i], G[i, 0], G[i, 1:]), h)


def test_traces_without_graph_breaks():
    """fullgraph=True fails on any host sync (.item(), .tolist(), bool(tensor)) or data-dependent Python branch."""
    weights = torch.compile(harmonic_weights_k, fullgraph=True, backend="eager")
    gen = torch.Generator().manual_seed(6)
    G = torch.randn(4, 3, 7, generator=gen, dtype=torch.float64)
    G[0, 1] = 0.0
    lam, rho = torch.rand(4, 2, generator=gen, dtype=torch.float64), torch.tensor(0.6, dtype=torch.float64)
    for adaptive in (False, True):
        got = weights(batched_gram_matrix(G), lam, rho, adaptive=adaptive)
        want = harmonic_weights_k(batched_gram_matrix(G), lam, rho, adaptive=adaptive)
        torch.testing.assert_close(got.weights, want.weights)
    fn = torch.compile(harmonic_gradient, fullgraph=True, backend="eager")
    g = torch.randn(3, 20, generator=gen)
    lam32, rho32 = torch.tensor([0.5, 2.0]), torch.tensor(0.4)
    torch.testing.assert_close(fn(g[0], g[1:], lam32, rho32), harmonic_gradient(g[0], g[1:], lam32, rho32))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="the sync detector needs CUDA")
def test_no_host_sync_on_cuda():
    G = torch.randn(3, 4, 50, device="cuda", dtype=torch.float64)
    lam = torch.rand(3, 3, device="cuda", dtype=torch.float64)
    rho = torch.tensor(0.5, device="cuda", dtype=torch.float64)
    gram = batched_gram_matrix(G)
    harmonic_weights_k(gram, lam, rho)  # warm-up outside the detector (first-call allocations)
    torch.cuda.set_sync_debug_mode("error")
    try:
        stats = harmonic_weights_k(gram, lam, rho, adaptive=True)
        h = combine_k(stats.weights[0], G[0, 0], G[0, 1:])
    finally:
        torch.cuda.set_sync_debug_mode("default")
    assert bool(stats.finite.all()) and h.device.type == "cuda"


entries = st.one_of(st.just(0.0), st.floats(-1e6, 1e6, allow_nan=False, allow_subnormal=True),
                    st.floats(-1e-30, 1e-30, allow_nan=False))


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 4).flatmap(lambda k: st.tuples(
    st.integers(1, 5).flatmap(lambda n: st.lists(st.lists(entries, min_size=n, max_size=n), min_size=k + 1,
                                                 max_size=k + 1)),
    st.lists(st.one_of(st.just(0.0), st.floats(0, 1e3)), min_size=k, max_size=k))),
    st.floats(0, 0.99), st.booleans(), st.data())
def test_finite_input_never_raises_and_gives_a_finite_feasible_step(problem, rho, adaptive, data):
    rows, lam = problem
    rows = [list(r) for r in rows]
    if len(rows) > 1 and data.draw(st.booleans()):  # copies and opposites of another row
        i, j = data.draw(st.permutations(range(len(rows))))[:2]
        rows[j] = [data.draw(st.sampled_from([1.0, -1.0, 2.0, -0.5])) * x for x in rows[i]]
    G = np.asarray(rows, dtype=np.float64)
    lam = np.asarray(lam)
    h, stats = solve(G, lam, rho, adaptive=adaptive)
    assert bool(stats.finite) and torch.isfinite(h).all()
    for name in HarmonicStatsK._fields:
        value = getattr(stats, name)
        assert not value.is_floating_point() or torch.isfinite(value).all(), name
    g_hat = G[0] + lam @ G[1:]
    radius = float(stats.rho) * np.linalg.norm(g_hat)
    tol = 1e-9 * radius + 8 * np.finfo(float).eps * float(np.abs(stats.weights.numpy()) @ np.linalg.norm(G, axis=1))
    assert np.linalg.norm(h.numpy() - g_hat) <= radius + tol


@pytest.mark.parametrize("scale", [1e-150, 1e-20, 1.0, 1e20, 1e150])
def test_scale_invariance_at_extreme_scales(scale):
    """a* and the weights do not depend on a joint rescaling of the gradients (GradScaler), at any scale the
    float64 Gram holds."""
    gen = torch.Generator().manual_seed(7)
    G = torch.randn(4, 6, generator=gen, dtype=torch.float64)
    lam = torch.tensor([0.3, 1.0, 2.0], dtype=torch.float64)
    ref = harmonic_weights_k(gram_matrix(G[0], G[1:]), lam, 0.7)
    got = harmonic_weights_k(gram_matrix(G[0] * scale, G[1:] * scale), lam, 0.7)
    torch.testing.assert_close(got.weights, ref.weights, rtol=1e-9, atol=0)
    torch.testing.assert_close(got.alpha, ref.alpha, rtol=1e-9, atol=1e-12)


# --- the degenerate cases of docs/harmonic_gradient.md, section 7 ------------------------------------------
def test_identical_and_parallel_gradients_stretch_the_nominal_step():
    g = torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    lam, rho = torch.tensor([0.5, 1.0, 2.0]), 0.4
    for factors in ([1.0, 1.0, 1.0], [0.5, 2.0, 3.0]):
        g_c = torch.stack([f * g for f in factors])
        h = harmonic_gradient(g, g_c, lam, rho)
        torch.testing.assert_close(h, (1 + rho) * (g + lam.double() @ g_c))


def test_zero_nominal_gradient_gives_zero():
    g = torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    g_c = torch.stack([-g / 2.0, torch.tensor([3.0, 1.0, 1.0], dtype=torch.float64)])
    h, stats = harmonic_gradient(g, g_c, [2.0, 0.0], 0.9, return_stats=True)
    assert torch.equal(h, torch.zeros(3, dtype=torch.float64)) and float(stats.norm_ratio) == 1.0


def test_all_zero_gradients_give_zero():
    z = torch.zeros(4)
    h, stats = harmonic_gradient(z, torch.zeros(3, 4), [1.0, 2.0, 3.0], 0.9, return_stats=True)
    assert torch.equal(h, z) and bool(stats.finite) and bool(stats.degenerate)


def test_degenerate_step_is_the_optimal_point_nearest_the_nominal_step():
    """g_r = 0 makes 0 a convex combination of the gradients (best worst-case decrease 0), and here
    g_hat = (-0.9, 1) has <g_1, g_hat> < 0: the Lagrangian step is not optimal. The step is the projection of
    g_hat on the cone {<g_i, h> >= 0}, inside the trust region: (0, 1)."""
    G = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 1.0]])
    lam = np.array([0.1, 1.0])
    h, stats = solve(G, lam, 0.9)
    assert bool(stats.degenerate)
    np.testing.assert_allclose(h.numpy(), [0.0, 1.0], atol=1e-12)
    assert float(stats.value) == pytest.approx(socp_value(G, lam, 0.9), abs=1e-7) == pytest.approx(0.0, abs=1e-7)
    # with the nominal step already improving every objective, the step is the nominal step
    h, stats = solve(G, np.array([1.0, 0.5]), 0.9)
    assert bool(stats.degenerate)
    np.testing.assert_allclose(h.numpy(), G[0] + np.array([1.0, 0.5]) @ G[1:], rtol=1e-12)


def test_zero_in_the_hull_of_nonzero_gradients():
    """g_1 = -g_r with g_2 orthogonal: no direction helps g_r and g_1 both; the step keeps <g_r, h> = <g_1, h> = 0
    and moves g_hat = (-1, 10) to (0, 10)."""
    G = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    lam = np.array([2.0, 10.0])
    h, stats = solve(G, lam, 0.5)
    np.testing.assert_allclose(h.numpy(), [0.0, 10.0], atol=1e-12)
    assert float(stats.value) == pytest.approx(socp_value(G, lam, 0.5), abs=1e-6)


def test_rho_zero_is_lagrangian():
    gen = torch.Generator().manual_seed(8)
    g_r, g_c = torch.randn(5, generator=gen, dtype=torch.float64), torch.randn(3, 5, generator=gen, dtype=torch.float64)
    lam = torch.tensor([0.0, 0.5, 2.0])
    torch.testing.assert_close(harmonic_gradient(g_r, g_c, lam, 0.0), g_r + lam.double() @ g_c)


@pytest.mark.parametrize("where", ["g_r", "g_c", "multiplier", "rho"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_nonfinite_input_gives_all_nan(where, bad):
    g_r, g_c, lam, rho = torch.ones(5), torch.arange(10.0).reshape(2, 5), torch.tensor([1.0, 0.5]), 0.5
    gram = None
    if where == "g_r":
        g_r[1] = bad
    elif where == "g_c":
        g_c[1, 3] = bad
    elif where == "multiplier":
        lam[1] = bad
    if where == "rho":
        gram = gram_matrix(g_r, g_c)
        stats = harmonic_weights_k(gram, lam, torch.tensor(bad, dtype=torch.float64), adaptive=True)
        assert not bool(stats.finite) and torch.isnan(stats.weights).all() and torch.isnan(stats.rho)
        return
    h, stats = harmonic_gradient(g_r, g_c, lam, rho, return_stats=True)
    assert torch.isnan(h).all() and not bool(stats.finite) and not bool(stats.degenerate)


# --- adaptive rho ------------------------------------------------------------------------------------------
def test_adaptive_rho_uses_the_largest_angle_and_reduces_to_the_two_objective_rule():
    gen = torch.Generator().manual_seed(9)
    for k in (1, 2, 4):
        for _ in range(10):
            g_r, g_c = torch.randn(6, generator=gen, dtype=torch.float64), torch.randn(k, 6, generator=gen,
                                                                                       dtype=torch.float64)
            cos = (g_c @ g_r) / (g_c.norm(dim=1) * g_r.norm())
            phi = math.acos(float(cos.min()))
            assert float(adaptive_rho_k(g_r, g_c, 0.9)) == pytest.approx(0.9 * math.sin(phi / 2), rel=1e-10)
            if k == 1:
                assert float(adaptive_rho_k(g_r, g_c, 0.9)) == pytest.approx(float(adaptive_rho(g_r, g_c[0], 0.9)),
                                                                             rel=1e-12)
    g = torch.tensor([1.0, 2.0], dtype=torch.float64)
    assert float(adaptive_rho_k(g, torch.stack([g, 3 * g]), 0.9)) == pytest.approx(0.0, abs=1e-7)
    assert float(adaptive_rho_k(g, torch.stack([g, -g]), 0.9)) == pytest.approx(0.9)
    assert float(adaptive_rho_k(g, torch.zeros(2, 2, dtype=torch.float64), 0.9)) == pytest.approx(0.9 * math.sqrt(0.5))


# --- the API the harmonic backward and the optimizer wrapper build on -------------------------------------
def test_per_parameter_gram_and_combination_equal_the_flat_solve():
    """Items 2-6 of issue 40: the Gram summed over parameter tensors (each with its K+1 gradients stacked) and the
    weights applied per tensor give the flat solve's h, without flattening the parameters."""
    gen = torch.Generator().manual_seed(10)
    k, shapes = 2, [(3, 4), (5,), (2, 2, 2)]
    stacks = [torch.randn(k + 1, *s, generator=gen) for s in shapes]
    flat = torch.cat([s.reshape(k + 1, -1) for s in stacks], 1)
    torch.testing.assert_close(gram_matrix_sum(stacks), batched_gram_matrix(flat), rtol=1e-12, atol=1e-12)
    lam = torch.tensor([0.7, 1.3])
    stats = harmonic_weights_k(gram_matrix_sum(stacks), lam, 0.6)
    h = torch.cat([combine_k(stats.weights, s[0], s[1:]).reshape(-1) for s in stacks])
    torch.testing.assert_close(h, harmonic_gradient(flat[0], flat[1:], lam, 0.6))
    torch.testing.assert_close(gram_matrix(flat[0], flat[1:]), batched_gram_matrix(flat), rtol=1e-12, atol=1e-12)


def test_multiplier_forms():
    g_r, g_c = torch.tensor([1.0, 0.0]), torch.tensor([[-0.5, 1.0], [0.2, -1.0]])
    ref = harmonic_gradient(g_r, g_c, torch.tensor([0.8, 0.8]), 0.5)
    for lam in (0.8, [0.8, 0.8], (0.8, 0.8), torch.tensor(0.8), torch.tensor([0.8])):
        torch.testing.assert_close(harmonic_gradient(g_r, g_c, lam, 0.5), ref)


@pytest.mark.parametrize(
    "kwargs,error,match",
    [
        (dict(multiplier=[1.0, -0.5]), ValueError, r"multiplier must be >= 0.*got -0.5"),
        (dict(multiplier=torch.ones(3)), ValueError, r"shape \(2,\).*got a tensor of shape \(3,\)"),
        (dict(multiplier="1"), TypeError, r"multiplier must be"),
        (dict(rho=1.0), ValueError, r"rho must be in \[0, 1\)"),
        (dict(g_c=torch.zeros(2, 4)), ValueError, r"g_c must have g_r's shape or be K >= 1 of them stacked"),
        (dict(g_c=torch.zeros(0, 3)), ValueError, r"g_c must have g_r's shape or be K >= 1 of them stacked"),
        (dict(g_c=torch.zeros(2, 3, dtype=torch.float64)), ValueError, r"share dtype and device"),
    ],
)
def test_bad_input(kwargs, error, match):
    args = dict(g_r=torch.zeros(3), g_c=torch.zeros(2, 3), multiplier=[1.0, 1.0], rho=0.5)
    args.update(kwargs)
    with pytest.raises(error, match=match):
        harmonic_gradient(**args)


def test_the_step_is_differentiable_with_constant_weights():
    """The solve runs on the detached Gram: h = sum_i w_i g_i carries gradients to the g_i with w held constant."""
    g = torch.randn(3, 6, dtype=torch.float64, requires_grad=True)
    h, stats = harmonic_gradient(g[0], g[1:], [0.5, 1.0], 0.6, return_stats=True)
    h.sum().backward()
    torch.testing.assert_close(g.grad, stats.weights[:, None].expand(3, 6))
