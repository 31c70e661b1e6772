"""Figures of the planar benchmark: contours with trajectories (paper Fig. 3) and distance curves."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402

from ..constraints import constraint_method  # noqa: E402
from .problems import get_problem  # noqa: E402
from .solvers import METHODS  # noqa: E402

COLORS = dict(zip(METHODS, ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")))
LABELS = {m: constraint_method(m).label.lstrip("-") for m in METHODS}  # Lag, PIDLag, HLag


def plot_trajectories(bench: dict, path: Path, *, n_show: int = 4, box=((-1.0, 4.0), (-1.0, 4.0))) -> None:
    """Contours of f, the feasible set and each method's trajectory from the first ``n_show`` shared starts."""
    names = list(bench["paths"])
    fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 4.6), squeeze=False)
    xs = torch.linspace(box[0][0] - 0.5, box[0][1] + 0.5, 300, dtype=torch.float64)
    ys = torch.linspace(box[1][0] - 0.5, box[1][1] + 0.5, 300, dtype=torch.float64)
    gx, gy = torch.meshgrid(xs, ys, indexing="xy")
    grid = torch.stack((gx, gy), -1)
    for ax, name in zip(axes[0], names):
        problem = get_problem(name)
        f, c = problem.f(grid), problem.c(grid)
        levels = torch.linspace(float(f.min()), float(f.quantile(0.5)), 20).tolist()
        ax.contour(gx, gy, f, levels=levels, cmap="Greys_r", linewidths=0.6)
        boundaries = c.unbind(-1) if problem.vector else (c,)  # K constraints: each boundary, the joint feasible set
        if problem.kind == "ineq":
            joint = c.amax(-1) if problem.vector else c
            ax.contourf(gx, gy, joint, levels=[joint.min().item(), 0.0], colors=["tab:cyan"], alpha=0.18)
        for c_k, style in zip(boundaries, ("solid", "dashed", "dotted", "dashdot")):
            ax.contour(gx, gy, c_k, levels=[0.0], colors="tab:cyan", linewidths=1.6, linestyles=style)
        for method, run in bench["paths"][name].items():
            traj = run["path"][:, :n_show]
            for i in range(traj.shape[1]):
                ax.plot(traj[:, i, 0], traj[:, i, 1], color=COLORS[method], lw=1.1, alpha=0.85,
                        label=LABELS[method] if i == 0 else None)
        ax.scatter(bench["x0"][:n_show, 0], bench["x0"][:n_show, 1], c="k", s=14, zorder=5, label="start")
        for m in bench["optima"][name]["minimizers"]:
            ax.scatter([m[0]], [m[1]], marker="*", s=160, c="red", zorder=6)
        stated = bench["optima"][name]["stated"]
        if stated is not None:  # None: a problem not in the paper
            ax.scatter([stated["x"][0]], [stated["x"][1]], marker="x", s=60, c="purple", zorder=6,
                       label="paper's stated optimum")
        ax.set_xlim(xs[0], xs[-1])
        ax.set_ylim(ys[0], ys[-1])
        kind = ("c = 0" if problem.kind == "eq" else
                f"c_1..c_{problem.num_constraints} <= 0" if problem.vector else "c <= 0")
        ax.set_title(f"{name} ({kind}; red star: certified optimum)", fontsize=9)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
    axes[0][0].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_distance(bench: dict, path: Path) -> None:
    """Median (and 25-75% band) over starts of the distance to the nearest certified optimum, per iteration."""
    names = list(bench["paths"])
    fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 3.8), squeeze=False)
    for ax, name in zip(axes[0], names):
        for method, run in bench["paths"][name].items():
            d = torch.nan_to_num(run["distance"], nan=1e3, posinf=1e3)
            q = torch.quantile(d, torch.tensor([0.25, 0.5, 0.75], dtype=d.dtype), dim=1)
            it = torch.arange(d.shape[0])
            ax.plot(it, q[1], color=COLORS[method], label=LABELS[method])
            ax.fill_between(it, q[0], q[2], color=COLORS[method], alpha=0.15)
        ax.set_yscale("log")
        ax.set_title(name)
        ax.set_xlabel("iteration")
        ax.set_ylabel("distance to certified optimum")
    axes[0][0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
