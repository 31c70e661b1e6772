"""The planar benchmark with several constraints (issue 40, item 5): convex2, K = 2 through every planar path."""

import math

import numpy as np
import pytest
import torch
from scipy.optimize import root

from hcrl_torchrl.constraints import constraint_method
from hcrl_torchrl.planar import (PROBLEMS, PROBLEMS_K, Protocol, certify, face_shares, get_problem, grid_lower_bound,
                                 markdown_table, run_benchmark, run_method, score, starting_points)
from hcrl_torchrl.planar.solvers import _multiplier

CONVEX2 = PROBLEMS_K["convex2"]
SQ13 = math.sqrt(13.0)
X_STAR = ((SQ13 - 1) / 2, (SQ13 + 1) / 2)  # the intersection of x^2 + y = 4 and x^2 + y^2 = 7 with x > 0
MU_STAR = (2 * (5 - SQ13) / (13 - SQ13), (7 * SQ13 - 23) / (13 - SQ13))  # KKT multipliers (docs/planar.md)
F_STAR = 19 - 5 * SQ13


def analytic(x, y):
    """convex2's f, grad f, c [2], grad c [2, 2] by hand."""
    return ((x - 2) ** 2 + (y - 3) ** 2, np.array([2 * (x - 2), 2 * (y - 3)]),
            np.array([x * x + y - 4, x * x + y * y - 7]), np.array([[2 * x, 1.0], [2 * x, 2 * y]]))


def test_values_gradients_and_violation():
    pts = [(0.0, 0.0), (1.0, 2.0), (-0.7, 3.1), (2.5, -1.0)]
    f, gf, c, gc = CONVEX2.value_and_grad(torch.tensor(pts, dtype=torch.float64))
    assert c.shape == (4, 2) and gc.shape == (4, 2, 2) and CONVEX2.num_constraints == 2 and CONVEX2.vector
    for i, p in enumerate(pts):
        fa, gfa, ca, gca = analytic(*p)
        assert float(f[i]) == pytest.approx(fa, abs=1e-12)
        np.testing.assert_allclose(gf[i].numpy(), gfa, atol=1e-12)
        np.testing.assert_allclose(c[i].numpy(), ca, atol=1e-12)
        np.testing.assert_allclose(gc[i].numpy(), gca, atol=1e-12)
        assert float(CONVEX2.violation(torch.tensor(p, dtype=torch.float64))) == pytest.approx(max(ca.max(), 0.0))
    assert get_problem("convex2") is CONVEX2 and not PROBLEMS["convex"].vector
    assert PROBLEMS["convex"].num_constraints == 1 and "convex2" not in PROBLEMS  # the paper's set is unchanged


def test_kkt_both_constraints_active_independently_of_slsqp():
    """A root of the KKT system (scipy.optimize.root, not SLSQP) = the closed form; both multipliers > 0."""
    def kkt(z):
        x, y, m1, m2 = z
        _, gf, c, gc = analytic(x, y)
        return np.concatenate([gf + m1 * gc[0] + m2 * gc[1], c])

    sol = root(kkt, [1.0, 2.0, 0.5, 0.5], tol=1e-14)
    assert sol.success
    np.testing.assert_allclose(sol.x[:2], X_STAR, atol=1e-10)
    np.testing.assert_allclose(sol.x[2:], MU_STAR, atol=1e-10)
    assert min(MU_STAR) > 0.2  # strictly complementary: both constraints active with positive multipliers
    f, _, c, _ = analytic(*X_STAR)
    assert f == pytest.approx(F_STAR, abs=1e-12) and np.abs(c).max() < 1e-12
    # the convex problem's one-constraint optimum violates c2, and the c2-only optimum violates c1: both bind
    assert analytic(1.1653730430632174, 2.6419056705025588)[2][1] > 0.3
    r = math.sqrt(7.0) / math.hypot(2.0, 3.0)  # projection of (2, 3) on the disc of radius sqrt 7
    assert analytic(2 * r, 3 * r)[2][0] > 0.3


def test_certified_optimum_and_grid_bound_agree_with_the_kkt_point():
    cert = certify(CONVEX2, starts_per_axis=9)
    assert len(cert["minimizers"]) == 1
    np.testing.assert_allclose(cert["x"], X_STAR, atol=1e-6)
    assert cert["f"] == pytest.approx(F_STAR, abs=1e-9)
    bound = grid_lower_bound(CONVEX2, n=801)  # every constraint on the grid; step 1/80
    assert F_STAR - 1e-12 <= bound <= F_STAR + 0.05


def test_run_method_steps_each_multiplier_on_its_own_constraint():
    """lag and pid with K = 2 against a hand loop: one scalar-per-start multiplier per constraint."""
    protocol = Protocol(iterations=6)
    x0 = torch.tensor([[0.0, 0.0], [2.0, 3.0], [-1.0, 3.5]], dtype=torch.float64)
    for method in ("lag", "pid"):
        out = run_method(CONVEX2, method, x0, protocol)
        mults = [_multiplier(method, protocol, (3,)) for _ in range(2)]  # independent, one per constraint
        x = x0.clone()
        for t in range(protocol.iterations):
            _, gf, c, gc = CONVEX2.value_and_grad(x)
            lam = torch.stack([m.value.to(x.dtype) for m in mults], -1)
            torch.testing.assert_close(out["lambda"][t], lam, rtol=0, atol=0)
            x = x - protocol.lr_x * (gf + lam[:, 0:1] * gc[:, 0] + lam[:, 1:2] * gc[:, 1])
            for k, m in enumerate(mults):
                m.update(c[:, k], 0.0)
            torch.testing.assert_close(out["path"][t + 1], x, rtol=0, atol=1e-15)
        assert out["lambda"].shape == (6, 3, 2) and out["cos"].shape == (6, 3, 2)
        if method == "lag":  # projected dual ascent by hand: lambda_k <- max(0, lambda_k + lr c_k(x_t))
            c_path = CONVEX2.c(out["path"][:-1])
            lam = torch.full((3, 2), protocol.lambda0, dtype=torch.float64)
            for t in range(protocol.iterations - 1):
                lam = (lam + protocol.lr_lambda * c_path[t]).clamp(min=0.0)
                torch.testing.assert_close(out["lambda"][t + 1], lam, rtol=0, atol=1e-7)  # float32 multiplier


def test_hlag_k2_direction_alpha_and_dual_ascent():
    """hlag's step is the K = 2 harmonic direction; the recorded alpha is that solve's; lambda follows c."""
    protocol = Protocol(iterations=5)
    x0 = starting_points(8, 3, protocol.box)
    out = run_method(CONVEX2, "hlag", x0, protocol, record_alpha=True)
    rule = constraint_method("hlag")
    for t in range(protocol.iterations):
        x = out["path"][t]
        _, gf, _, gc = CONVEX2.value_and_grad(x)
        d, ratio = rule.direction(gf, gc, out["lambda"][t], rho0=protocol.rho0, adaptive=protocol.adaptive_rho)
        torch.testing.assert_close(out["path"][t + 1], x - protocol.lr_x * d, rtol=0, atol=1e-15)
        torch.testing.assert_close(out["norm_ratio"][t], ratio)
    alpha = out["alpha"]
    assert alpha.shape == (5, 8, 3)
    torch.testing.assert_close(alpha.sum(-1), torch.ones(5, 8, dtype=torch.float64))
    assert bool((alpha >= 0).all())


def test_hlag_k2_converges_for_a_clear_majority():
    """50 of the benchmark's starts, its protocol: measured 38/50 (76%); the multipliers reach the KKT values."""
    protocol = Protocol()
    x0 = starting_points(50, 0, protocol.box)
    out = run_method(CONVEX2, "hlag", x0, protocol)
    s = score(CONVEX2, out["path"], [list(X_STAR)], protocol)
    assert s["success_rate"] >= 0.6
    lam_final = out["lambda"][-1][s["success"]]
    torch.testing.assert_close(lam_final.median(0).values, torch.tensor(MU_STAR, dtype=torch.float64), atol=1e-2,
                               rtol=0)


# --- the one-constraint problems: the old PlanarProblem / run_method semantics, copied, must give the same bits ---

def _old_value_and_grad(problem, x):
    with torch.enable_grad():
        x = x.detach().requires_grad_(True)
        f, c = problem.f(x), problem.c(x)
        grad_f = torch.autograd.grad(f.sum(), x, retain_graph=True)[0]
        grad_c = torch.autograd.grad(c.sum(), x)[0]
    return f.detach(), grad_f, c.detach(), grad_c


def _old_run_method(problem, method, x0, protocol):
    rule = constraint_method(method)
    n = x0.shape[0]
    equality = problem.kind == "eq"
    multiplier = _multiplier(method, protocol, (n, 2) if equality else (n,))
    x = x0.clone()
    path, lambdas = [x.clone()], []
    for _ in range(protocol.iterations):
        _, grad_f, c, grad_c = _old_value_and_grad(problem, x)
        lam = multiplier.value.to(x.dtype)
        if equality:
            signed = lam[:, 0] - lam[:, 1]
            lam, grad_c = signed.abs(), grad_c * torch.sign(signed).unsqueeze(-1)
        step_dir, _ = rule.direction(grad_f, grad_c, lam, rho0=protocol.rho0, adaptive=protocol.adaptive_rho)
        x = x - protocol.lr_x * step_dir
        multiplier.update(torch.stack((c, -c), -1) if equality else c, 0.0)
        path.append(x.clone())
        lambdas.append(lam)
    return torch.stack(path), torch.stack(lambdas)


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_one_constraint_paths_are_bit_identical_to_the_old_semantics(name):
    protocol = Protocol(iterations=150)
    x0 = starting_points(6, 2, protocol.box)
    for method in ("lag", "pid", "hlag"):
        path, lam = _old_run_method(PROBLEMS[name], method, x0, protocol)
        out = run_method(PROBLEMS[name], method, x0, protocol, record_alpha=True)
        assert torch.equal(out["path"], path) and torch.equal(out["lambda"], lam), (name, method)
        assert "alpha" not in out and out["lambda"].shape == (150, 6)


def test_face_shares_counts_supports():
    # T = 2, N = 2, K = 2: faces {f}, {c1,c2} at t = 0; {f,c2}, {c1,c2} at t = 1
    alpha = torch.tensor([[[1.0, 0, 0], [0, 0.5, 0.5]], [[0.3, 0, 0.7], [0, 0.2, 0.8]]], dtype=torch.float64)
    s = face_shares(alpha, tail_fraction=0.5)
    assert s["all"] == {"{f}": 0.25, "{c1,c2}": 0.5, "{f,c2}": 0.25}
    assert s["tail"] == {"{c1,c2}": 0.5, "{f,c2}": 0.5}
    assert s["all_constraints"] == 0.5 and s["all_constraints_tail"] == 0.5


def test_benchmark_runs_the_two_constraint_problem_and_plots_it(tmp_path):
    from hcrl_torchrl.planar.plots import plot_distance, plot_trajectories

    protocol = Protocol(iterations=40)
    bench = run_benchmark(protocol, n_starts=3, problems=("convex", "convex2"), certify_starts_per_axis=5)
    assert bench["optima"]["convex2"]["stated"] is None
    np.testing.assert_allclose(bench["optima"]["convex2"]["x"], X_STAR, atol=1e-6)
    assert "active_faces" in bench["results"]["convex2"]["hlag"]
    assert "active_faces" not in bench["results"]["convex"]["hlag"]
    table = markdown_table(bench["results"], bench["optima"], 3)
    assert "| convex | lag |" in table and "| 100% | 228.4 |" in table  # the paper's columns for its problems
    assert all(line.endswith("| – | – |") for line in table.splitlines() if line.startswith("| convex2 | "))
    plot_trajectories(bench, tmp_path / "t.png", box=protocol.box)
    plot_distance(bench, tmp_path / "d.png")
    assert (tmp_path / "t.png").read_bytes()[:4] == b"\x89PNG"
