"""flexdlcc: dynamic load carrying capacity of flexible-link robot arms.

Iterative Linear Programming over the linearised, discretised nonlinear dynamics of a
planar arm with flexible links (assumed modes), under motor and end-effector precision limits.
"""
from ._version import __version__, _package_version
from .model import Arm, Link, Motor, Simulation, StateJacobians
from . import cases, sub_steps

__all__ = ["Arm", "Link", "Motor", "Simulation", "StateJacobians", "cases", "sub_steps"]
from .kinematics import TipPoint, inverse_kinematics
from .problem import FinalTolerance, Problem, static_load_capacity
from .solver import Solver, SolverOptions, Status, solve
from .result import IterationRecord, RefinedVerification, Result, Verdict, Verification
from .minimum_time import MinimumTime, minimum_t_final
from .sweep import SweepResult, sweep
from .convergence import Convergence, Level, converge

__all__ += ["TipPoint", "inverse_kinematics", "FinalTolerance", "Problem", "static_load_capacity",
            "Solver", "SolverOptions", "Status", "solve", "IterationRecord", "Result", "Verification", "RefinedVerification", "MinimumTime",
            "minimum_t_final", "sweep", "SweepResult", "Verdict", "converge", "Convergence", "Level"]
