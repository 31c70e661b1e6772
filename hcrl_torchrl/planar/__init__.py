"""The paper's planar constrained problems (Sec. 5.1) and the Lag / PID-Lag / H-Lag comparison; problems with
several constraints (issue 40) in ``PROBLEMS_K``."""

from .benchmark import PAPER_TABLE1, face_shares, markdown_table, run_benchmark
from .certify import certify, grid_lower_bound
from .problems import ALL_PROBLEMS, PROBLEMS, PROBLEMS_K, PlanarProblem, get_problem
from .solvers import METHODS, Protocol, run_method, score, starting_points

__all__ = [
    "ALL_PROBLEMS",
    "METHODS",
    "PAPER_TABLE1",
    "PROBLEMS",
    "PROBLEMS_K",
    "PlanarProblem",
    "Protocol",
    "certify",
    "face_shares",
    "get_problem",
    "grid_lower_bound",
    "markdown_table",
    "run_benchmark",
    "run_method",
    "score",
    "starting_points",
]
