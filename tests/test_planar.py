import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from hcrl_torchrl.planar import PROBLEMS, Protocol, certify, grid_lower_bound, run_method, score, starting_points

ROOT = Path(__file__).resolve().parents[1]


def analytic(name, x, y):
    """f, grad f, c, grad c written out by hand (independent of the torch definitions)."""
    if name == "convex":
        return ((x - 2) ** 2 + (y - 3) ** 2, (2 * (x - 2), 2 * (y - 3)), x * x + y - 4, (2 * x, 1.0))
    if name == "nonconvex1":
        u, v = x - 2, y - 1
        return (u**4 - 3 * u**2 + v**4 - v**2, (4 * u**3 - 6 * u, 4 * v**3 - 2 * v),
                x * x - math.cos(y) - 1, (2 * x, math.sin(y)))
    u, v = x - 2, y - 1
    f = u**4 - 3 * u**2 + v**4 - 2 * v**2 + 2 * math.sin(3 * x) * math.cos(3 * y)
    gf = (4 * u**3 - 6 * u + 6 * math.cos(3 * x) * math.cos(3 * y), 4 * v**3 - 4 * v - 6 * math.sin(3 * x) * math.sin(3 * y))
    c = x * x + 0.5 * math.sin(2 * y) - 1.2 * math.cos(1.5 * x) - 1
    gc = (2 * x + 1.8 * math.sin(1.5 * x), math.cos(2 * y))
    return f, gf, c, gc


@pytest.mark.parametrize("name", list(PROBLEMS))
@pytest.mark.parametrize("point", [(0.0, 0.0), (1.0, 2.0), (-0.7, 3.1), (2.5, -1.0)])
def test_values_and_gradients_at_known_points(name, point):
    f, gf, c, gc = analytic(name, *point)
    x = torch.tensor([point], dtype=torch.float64)
    f_t, gf_t, c_t, gc_t = PROBLEMS[name].value_and_grad(x)
    assert float(f_t) == pytest.approx(f, abs=1e-12)
    assert float(c_t) == pytest.approx(c, abs=1e-12)
    torch.testing.assert_close(gf_t[0], torch.tensor(gf, dtype=torch.float64))
    torch.testing.assert_close(gc_t[0], torch.tensor(gc, dtype=torch.float64))


@pytest.fixture(scope="module")
def certified():
    return {name: certify(p, starts_per_axis=13) for name, p in PROBLEMS.items()}


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_certified_optimum_is_feasible_kkt_and_beats_a_grid(name, certified):
    problem, cert = PROBLEMS[name], certified[name]
    for m in cert["minimizers"]:
        f, gf, c, gc = analytic(name, *m)
        assert f == pytest.approx(cert["f"], abs=1e-7)
        gf, gc = torch.tensor(gf), torch.tensor(gc)
        if problem.kind == "ineq":
            assert c <= 1e-8
        else:
            assert abs(c) <= 1e-8
        if problem.kind == "ineq" and c < -1e-6:  # inactive: a stationary point of f
            assert float(gf.norm()) < 1e-4
        else:  # active: grad f + mu grad c = 0 (mu >= 0 for an inequality)
            mu = -float(gf @ gc) / float(gc @ gc)
            assert float((gf + mu * gc).norm()) < 1e-4
            if problem.kind == "ineq":
                assert mu >= -1e-6
    # no feasible grid point is better than the certified value (the grid tolerates |c| <= 2e-3 on equalities)
    assert grid_lower_bound(problem, n=801) >= cert["f"] - 5e-3


def test_certified_optima_and_the_papers_stated_points(certified):
    """Facts the benchmark reports: the paper's convex optimum is right, the two non-convex ones are not."""
    def nearest(name):
        return min(math.dist(PROBLEMS[name].stated_optimum, m) for m in certified[name]["minimizers"])

    assert nearest("convex") < 2e-3
    assert len(certified["nonconvex1"]["minimizers"]) == 2  # two global minimisers, both interior
    f_stated, *_ = analytic("nonconvex1", *PROBLEMS["nonconvex1"].stated_optimum)
    assert f_stated > certified["nonconvex1"]["f"] + 0.2
    stated = torch.tensor(PROBLEMS["nonconvex2"].stated_optimum, dtype=torch.float64)
    assert float(PROBLEMS["nonconvex2"].violation(stated)) > 0.2  # the stated point is infeasible


def test_score_counts_first_iteration_that_stays_inside():
    problem = PROBLEMS["convex"]
    opt = [1.1653730430632174, 2.6419056705025588]
    far, near = [3.0, 3.0], opt
    # run 0: far, near, far, near, near -> stays inside from index 3; run 1 never arrives
    path = torch.tensor([[far, far], [near, far], [far, far], [near, far], [near, far]], dtype=torch.float64)
    s = score(problem, path, [opt], Protocol())
    assert s["success"].tolist() == [True, False]
    assert s["iterations"][0] == 3 and s["success_rate"] == 0.5 and s["mean_iterations"] == 3.0


def test_all_methods_solve_the_convex_problem_from_a_feasible_start():
    protocol = Protocol(iterations=4000)
    x0 = torch.tensor([[0.0, 0.0], [1.0, 1.0]], dtype=torch.float64)
    opt = [[1.1653730430632174, 2.6419056705025588]]
    for method in ("lag", "pid", "hlag"):
        out = run_method(PROBLEMS["convex"], method, x0, protocol)
        assert score(PROBLEMS["convex"], out["path"], opt, protocol)["success_rate"] == 1.0, method


def test_hlag_decreases_both_objectives_to_first_order():
    """Each H-Lag step has <grad f, h> >= min over the Lagrangian step's decreases (it maximises the worst)."""
    problem = PROBLEMS["nonconvex1"]
    x = starting_points(64, 1, Protocol().box)
    _, gf, _, gc = problem.value_and_grad(x)
    lam = torch.full((64,), 0.5, dtype=torch.float64)
    from hcrl_torchrl.harmonic import batched_gram, harmonic_weights

    st = harmonic_weights(batched_gram(gf, gc), lam, 0.9, adaptive=True)
    h = st.w_r[:, None] * gf + st.w_c[:, None] * gc
    g_hat = gf + lam[:, None] * gc
    worst_h = torch.minimum((gf * h).sum(-1), (gc * h).sum(-1))
    worst_hat = torch.minimum((gf * g_hat).sum(-1), (gc * g_hat).sum(-1))
    assert bool((worst_h >= worst_hat - 1e-9).all())


def test_protocol_rejects_bad_values():
    with pytest.raises(ValueError, match=r"rho0 must be a finite number in \[0, 1\), got 1.5"):
        Protocol(rho0=1.5)
    with pytest.raises(ValueError, match="lr_x must be a finite number > 0"):
        Protocol(lr_x=0.0)
    with pytest.raises(ValueError, match="unknown protocol keys"):
        Protocol.from_dict({"lr": 1.0})


def run_cli(*args):
    return subprocess.run([sys.executable, str(ROOT / "sota-implementations" / "planar.py"), *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)


def test_cli_small_run_writes_results(tmp_path):
    out = tmp_path / "planar"
    proc = run_cli("seeds=6", f"output_dir={out}", "certify_starts_per_axis=9", "protocol.iterations=400")
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads((out / "results.json").read_text())
    assert set(data["optima"]) == set(data["results"]) == {"convex", "nonconvex1", "nonconvex2"}
    for problem, opt in data["optima"].items():
        assert len(opt["x"]) == 2 and isinstance(opt["f"], float)
        assert set(data["results"][problem]) == {"lag", "pid", "hlag"}
        for r in data["results"][problem].values():
            assert 0.0 <= r["success_rate"] <= 1.0
            assert r["mean_iterations"] is None or 0 <= r["mean_iterations"] <= 400
    assert data["seeds"] == 6
    assert "| convex | hlag |" in (out / "results.md").read_text()
    for png in ("trajectories.png", "distance.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a second run into the same directory refuses to replace the results
    again = run_cli("seeds=6", f"output_dir={out}", "certify_starts_per_axis=9", "protocol.iterations=400")
    assert again.returncode != 0 and "exists; pass overwrite=true" in again.stderr
    assert json.loads((out / "results.json").read_text()) == data


def test_cli_bad_input_fails_before_work(tmp_path):
    proc = run_cli("seeds=0", f"output_dir={tmp_path / 'x'}")
    assert proc.returncode != 0 and "seeds (the number of starting points) must be an integer >= 1, got 0" in proc.stderr
    proc = run_cli("protocol.rho0=1.0", f"output_dir={tmp_path / 'y'}")
    assert proc.returncode != 0 and "rho0 must be a finite number in [0, 1), got 1.0" in proc.stderr
