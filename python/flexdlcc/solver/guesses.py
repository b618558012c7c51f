"""Initial guesses of the torques (SolverOptions.initial_torque) and the moves between
grids: torques interpolated from a coarser grid, and the rigid counterpart of an arm."""
from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from .. import _validate as V
from ..problem import Problem
from ..result import Result
from ..path_capacity import PathMotion
from ..sub_steps import quintic_torques

__all__ = ["initial_torques", "track_path", "interpolate_torques", "torques_on_grid",
           "RANDOM_TORQUE_FRACTION"]

def initial_torques(problem: Problem, how: Any, payload_mass: float = 0.0) -> np.ndarray:
    """Initial torque guess (K, n) [N m] at payload_mass [kg]: 'zero'; 'path': the torques that
    move the arm along the prescribed joint path in continuous time (path_capacity.PathMotion:
    the modes follow the path's excitation), as their interval means (or node values), then
    corrected so that the discrete map's joint angles hit the path at every grid point
    (`track_path`); 'smooth': rigid-pose inverse dynamics (deflections zero) of a quintic
    rest-to-rest joint motion from start to goal, at the interval midpoints (held torque) or at
    the nodes (linear torque); or a given array."""
    n, K = problem.arm.n_links, problem.torque_nodes
    if isinstance(how, str):
        if how == "auto":
            how = "path" if problem.q_path is not None else "zero"
        if how == "zero":
            return np.zeros((K, n))
        if how == "random" or how.startswith("random:"):
            return _random_torques(problem, how)
        if how == "smooth":
            return quintic_torques(problem, payload_mass)
        if how != "path":
            raise ValueError(f"initial_torque must be 'auto', 'zero', 'smooth', 'path', 'rigid', 'best', "
                             f"'random' ('random:SEED'), or an array (K, n) [N m], got {how!r}")
        if problem.q_path is None:
            raise ValueError("initial_torque='path' needs a problem with a prescribed path")
        return track_path(problem, PathMotion(problem, payload_mass).grid_torques(), payload_mass)
    return V.array(how, "initial_torque", (K, n))


#: Spread of the 'random' initial torques: uniform within this fraction of each stall torque.
RANDOM_TORQUE_FRACTION = 0.5


def _random_torques(problem: Problem, how: str) -> np.ndarray:
    """'random' or 'random:SEED' (default seed 0): torques uniform in +-RANDOM_TORQUE_FRACTION
    x the stall torque (1 N m without torque limits), the same for the same seed."""
    text = how.partition(":")[2]
    try:
        seed = int(text) if text else 0
    except ValueError:
        raise ValueError(f"initial_torque {how!r}: the seed after 'random:' must be an integer") from None
    if seed < 0:
        raise ValueError(f"initial_torque {how!r}: the seed must be >= 0")
    K1 = np.where(np.isfinite(problem.K1) & (problem.K1 > 0), problem.K1, 1.0) if problem.torque_limits \
        else np.ones(problem.arm.n_links)
    rng = np.random.default_rng(seed)
    return RANDOM_TORQUE_FRACTION * K1 * rng.uniform(-1.0, 1.0, (problem.torque_nodes, problem.arm.n_links))


def track_path(problem: Problem, T_guess: np.ndarray, payload_mass: float = 0.0) -> np.ndarray:
    """Torques (K, n) [N m] under which the discrete map's joint angles follow the prescribed
    path at every grid point (Newton per interval from T_guess). The rigid-pose inverse
    dynamics alone is no start for a light flexible arm: on the paper arm its rollout leaves
    the path by 0.041 rad (400 x eps_path), while these torques stay on it (to 1e-12 rad)
    within the motor bounds. Where a Newton solve fails, the guess is kept from that interval
    on (a warning says where)."""
    try:
        T, _, _, failed = problem.track_joint_path(problem.q_path, T_guess, payload_mass, problem.payload_inertia)
    except (RuntimeError, ValueError) as exc:
        warnings.warn(f"initial_torque='path': the discrete inverse dynamics failed ({exc}); "
                      "starting from the rigid-pose inverse dynamics", RuntimeWarning, stacklevel=3)
        return T_guess
    if failed >= 0:
        warnings.warn(f"initial_torque='path': the path is tracked up to t = {problem.t[failed]:.4g} s only "
                      "(Newton failed there); the rigid-pose inverse dynamics from there on",
                      RuntimeWarning, stacklevel=3)
    return np.asarray(T)


def interpolate_torques(coarse: Result, fine: Problem) -> np.ndarray:
    """Coarse torques on a finer grid (mesh refinement): held values at interval midpoints,
    linear values at nodes, interpolated linearly in time."""
    return torques_on_grid(coarse.t, coarse.torques, fine)


def torques_on_grid(t: np.ndarray, torques: np.ndarray, fine: Problem) -> np.ndarray:
    """Torques (held on the intervals of grid t, or linear at its nodes) on fine's grid."""
    tc = t if torques.shape[0] == len(t) else 0.5 * (t[:-1] + t[1:])
    tf = fine.t if fine.linear_torque else 0.5 * (fine.t[:-1] + fine.t[1:])
    return np.column_stack([np.interp(tf, tc, torques[:, a]) for a in range(torques.shape[1])])
