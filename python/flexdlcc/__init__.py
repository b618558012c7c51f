"""flexdlcc: dynamic load carrying capacity of flexible-link robot arms.

Iterative Linear Programming over the linearised, discretised nonlinear dynamics of a
planar arm with flexible links (assumed modes), under motor and end-effector precision limits.
"""
from .model import Arm, Link, Motor, Simulation, StateJacobians
from . import cases

__version__ = "0.1.0"
__all__ = ["Arm", "Link", "Motor", "Simulation", "StateJacobians", "cases"]
