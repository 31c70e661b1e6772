"""The paper's planar constrained problems (Sec. 5.1) and the Lag / PID-Lag / H-Lag comparison."""

from .benchmark import PAPER_TABLE1, markdown_table, run_benchmark
from .certify import certify, grid_lower_bound
from .problems import PROBLEMS, PlanarProblem, get_problem
from .solvers import METHODS, Protocol, run_method, score, starting_points

__all__ = [
    "METHODS",
    "PAPER_TABLE1",
    "PROBLEMS",
    "PlanarProblem",
    "Protocol",
    "certify",
    "get_problem",
    "grid_lower_bound",
    "markdown_table",
    "run_benchmark",
    "run_method",
    "score",
    "starting_points",
]
