"""The application: problem files (TOML), the command line ``acrobat`` and the pictures (:mod:`acrobat.plots`).

It sits on top of ``controller`` (the paper's law) and ``cosim`` (the FMI master); neither of
those knows about problem files or the command line.
"""
from .problem import Problem, ProblemError, diver_problem, load_problem, solve_problem

__all__ = ["Problem", "ProblemError", "diver_problem", "load_problem", "solve_problem"]
