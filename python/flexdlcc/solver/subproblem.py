"""The subproblem of an iteration (docs/method.md §5): the LP's settings, what its solution
predicts, its first-order optimality measure, and the proximal step's quadratic term."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import _core
from .engines import LpSolver
from ..problem import Problem
from .options import SolverOptions
from .scales import light_hubs, payload_cap, payload_scale

__all__ = ["lp_settings", "step_cost_paid", "full_radius_gain", "takes_proximal_step", "proximal_terms",
           "iterate_columns", "proximal_cost", "halving_weight", "proximal_smoothing", "CRITICALITY_FRACTION", "STATIONARY_RELATIVE",
           "PROXIMAL_TIME_FRACTION", "MAX_PROXIMAL_SMOOTHING"]

def lp_settings(problem: Problem, opt: SolverOptions) -> Any:
    s = _core.LpSettings()
    n = problem.arm.n_links
    s.form = _core.LpForm.sparse if opt.form == "sparse" else _core.LpForm.condensed
    s.torque_limits = bool(problem.torque_limits)
    s.K1 = problem.K1
    s.K2 = problem.K2
    s.q_lo = problem.q_lower
    s.q_hi = problem.q_upper
    s.qd_max = problem.qd_max
    s.delta_max = problem.delta_max
    s.d_max = math.inf if problem.d_max is None else problem.d_max
    s.polygon_sides = problem.polygon_sides
    s.X_final = problem.X_final
    # The LP aims inside the final-state tolerances (lp_tolerance_fraction of them) and leaves
    # the rest for the gap between the discrete map and the continuous model.
    s.final_tol = opt.lp_tolerance_fraction * problem.tolerance_vector()
    s.final_weight = problem.final_weights()
    s.slack_scale = np.asarray(opt.slack_scale, dtype=float)
    s.rho = opt.rho
    s.optimise_inertia = problem.inertia_weight is not None
    s.w_I = problem.inertia_weight or 0.0
    s.payload_max = payload_cap(problem)
    if problem.q_path is not None:
        s.q_path = np.ascontiguousarray(problem.q_path.T)
        s.eps_path = problem.eps_path
    s.Delta_T = np.ones(n)
    if opt.step_cost > 0:
        torque_scale = np.where(np.isfinite(problem.K1) & (problem.K1 > 0), problem.K1, 1.0)
        s.step_cost = opt.step_cost * payload_scale(problem) / (torque_scale * problem.torque_nodes)
    every = problem.n_sub_used  # more than the interior sub-steps: all of them
    s.substep_points = every if opt.substep_points is None else opt.substep_points
    s.tip_substep_points = opt.tip_substep_points
    s.torque_bound_substeps = s.substep_points > 0
    s.tip_bound_substeps = s.tip_substep_points > 0
    return s


def step_cost_paid(lp: _core.LpData, x: np.ndarray) -> float:
    """The part of the LP objective that is the cost of the torque step (SolverOptions.step_cost)."""
    c = lp.col_step
    if c < 0:
        return 0.0
    k = lp.n_col - c
    return float(lp.cost[c:c + k] @ x[c:c + k])


#: Fraction of payload_tol below which the LP's gain over the initial move limits counts as
#: first-order optimal. Measured on examples/paper_two_link.toml (projection, no tolerance
#: stages): at 1.0 the run stopped at 0.059477 kg, 2.3e-4 kg below where its steps were still
#: creeping (0.059705 kg): the linear model's gain underestimates the curved path's.
CRITICALITY_FRACTION = 0.1
#: At an iterate that breaks the constraints, the violation (in units of slack_scale) below
#: which the same test is judged against slack_tol, and above which against this fraction of
#: the violation itself: stationary when the LP over the initial move limits takes at most
#: CRITICALITY_FRACTION x STATIONARY_RELATIVE (0.1 %) of what is left off it. Against slack_tol
#: alone a large violation was never stationary: the stiff link's held optimum on linear
#: torques (m = 10) crept at a final joint slack of 0.0855 for 2000 iterations (250 s), its LP
#: offering 0.006 to 0.03 of merit (1e-5 of slack) where the test asked for 1e-4.
STATIONARY_RELATIVE = 1e-2


def full_radius_gain(lp_solver: LpSolver, core: Any, lin: Any, settings: Any, tr: Any, dT0: np.ndarray,
                      dm0: float, dI0: float, merit: float) -> float | None:
    """The merit the LP predicts to gain within the initial move limits (None: no optimal LP):
    the first-order optimality measure of trust-region SLP (zero exactly at a KKT point)."""
    saved = (np.array(settings.Delta_T), settings.Delta_m, settings.Delta_I)
    settings.Delta_T, settings.Delta_m, settings.Delta_I = dT0, dm0, dI0
    try:
        lp = _core.assemble_lp(core, lin, settings, tr)
        sol = lp_solver.solve(lp)
    except RuntimeError:
        return None
    finally:
        settings.Delta_T, settings.Delta_m, settings.Delta_I = saved
    if sol.status != "optimal":
        return None
    return -sol.objective + step_cost_paid(lp, sol.x) - merit


#: The proximal step's smoothing time tau (SolverOptions.proximal_time_scale) on an arm with
#: light hubs (`light_hubs`), as a fraction of the motion time. Measured on the paper case
#: (m = 30, the weights written there as alpha I + (1 - alpha) D' D, tau / Omega =
#: (1 / alpha)^(1/4)): iterations to the optimum 347 without smoothing; with first differences
#: D 165 (alpha 0.1), 157 (0.01), 135 (1e-4); with second differences 128 (alpha 0.01: tau =
#: 0.105 s), 97 (alpha 1e-3: tau = 0.187 s). On arms with heavier hubs it costs: the one-link
#: examples/vertical_gravity.toml took 378 iterations with it and 60 without (the LP step:
#: 59), examples/paper_two_link.toml (hub rotors) 302 with it, 390 without (LP step: 464), so
#: those arms get none.
PROXIMAL_TIME_FRACTION = 0.19


def takes_proximal_step(problem: Problem, opt: SolverOptions) -> bool:
    """SolverOptions.step: 'auto' takes the proximal step on a flexible arm with the projection
    (its optimum is no vertex of the LP) and the LP step otherwise (a rigid arm's bang-bang
    optimum is a vertex; the 'lp' and 'none' corrections are the baselines)."""
    if opt.step != "auto":
        return opt.step == "proximal"
    return opt.correction == "projection" and problem.arm.flexible


def proximal_terms(lp: _core.LpData, T: np.ndarray, mp: float, Ip: float, weights: tuple, smoothing: float) -> tuple:
    """P and q of the proximal step's term 1/2 u' W^1/2 (I + smoothing D2' D2) W^1/2 u + 1/2 w_m
    (m_p - m_p^k)^2 + 1/2 w_I (I_p - I_p^k)^2 over the LP's columns, u = T - T^k node by node;
    weights: (W per joint [kg per (N m)^2], w_m [1/kg], w_I [kg per (kg m^2)^2]); D2 the second
    difference between consecutive nodes of one joint (smoothing: (tau / Omega)^4): a torque
    step's component at frequency w costs about 1 + (tau w)^4 times its mean square."""
    import scipy.sparse as sp
    n_col, c_T, c_mp, c_Ip = lp.n_col, lp.col_T, lp.col_mp, lp.col_Ip
    K, n = T.shape
    root = sp.diags(np.sqrt(np.tile(weights[0], K)))
    P_T = root @ root
    if K >= 3 and smoothing > 0:
        rows = n * (K - 2)
        D2 = sp.diags([np.ones(rows), -2.0 * np.ones(rows), np.ones(rows)], [0, n, 2 * n], shape=(rows, n * K))
        P_T = P_T + smoothing * (root @ D2.T @ D2 @ root)
    P_T = P_T.tocoo()
    rows = np.r_[P_T.row + c_T, c_mp, c_Ip]
    cols = np.r_[P_T.col + c_T, c_mp, c_Ip]
    P = sp.csc_matrix((np.r_[P_T.data, weights[1], weights[2]], (rows, cols)), shape=(n_col, n_col))
    q = np.zeros(n_col)
    q[c_T:c_T + T.size] = -(P_T @ T.ravel())
    q[c_mp], q[c_Ip] = -weights[1] * mp, -weights[2] * Ip
    return P, q


def iterate_columns(lp: Any, T: np.ndarray, X: np.ndarray | None, mp: float, Ip: float) -> np.ndarray:
    """The iterate as the subproblem's columns x^k: torques T (K, n) [N m], payload mp [kg] and
    inertia Ip [kg m^2], the states X (m+1, 2 n1) where the form has them (sparse), every slack
    0 (there the rows hold their nonlinear values at the iterate)."""
    x = np.zeros(lp.n_col)
    x[lp.col_T:lp.col_T + T.size] = T.ravel()
    x[lp.col_mp], x[lp.col_Ip] = mp, Ip
    if lp.col_X >= 0 and X is not None:
        x[lp.col_X:lp.col_X + X[1:].size] = X[1:].ravel()
    return x


def proximal_cost(P: Any, x: np.ndarray, reference: np.ndarray) -> float:
    """The proximal term 1/2 d' P d of the step d = x - x^k (reference: x^k, `iterate_columns`)."""
    d = np.asarray(x, dtype=float) - reference
    return 0.5 * float(d @ (P @ d))


def halving_weight(gain_predicted: float, unit_cost: float) -> float:
    """The proximal weight mu at which the subproblem would take half of a step that predicted
    gain_predicted of merit and cost unit_cost (1/2 |d|^2 at mu = 1) along the same direction:
    on the line x^k + t d the subproblem maximises t G - mu t^2 C, whose maximum t = G / (2 mu C)
    is 1/2 at mu = G / C (0: no such weight, a step without gain or proximal cost). When the step
    was set by the weight, G = 2 mu C and this is 2 mu; when rows or move limits set it, the
    weight that shortens it can be orders of magnitude above mu."""
    return gain_predicted / unit_cost if gain_predicted > 0 and unit_cost > 0 else 0.0


#: Largest weight (tau / Omega)^4 of the second differences in the proximal term. The term
#: weighs a torque step's component at the grid's highest frequency 16 (tau / Omega)^4 times
#: its mean square, so that weight is the QP's condition number in the torques; it grows as
#: m^4. Measured on the paper case's first QP from the smooth start: at m = 3000 (tau / Omega
#: = 570) PIQP failed after 1200 iterations (25 s, every setting), where at 1e8 it solved in
#: 21 (0.76 s); m = 300 (1.06e7) solves in 17. Capped, the steps are smooth over
#: Omega MAX_PROXIMAL_SMOOTHING^(1/4) = 100 intervals instead of tau (still (0.01 s x
#: 298 rad/s)^4 = 79 times the weight on the paper arm's fast mode at m = 10000).
MAX_PROXIMAL_SMOOTHING = 1e8


def proximal_smoothing(problem: Problem, opt: SolverOptions) -> float:
    """(tau / Omega)^4, the weight of the second differences in the proximal term (tau:
    SolverOptions.proximal_time_scale; None: PROXIMAL_TIME_FRACTION x the motion time on an
    arm with light hubs, 0 on others), at most MAX_PROXIMAL_SMOOTHING."""
    tau = opt.proximal_time_scale
    if tau is None:
        tau = PROXIMAL_TIME_FRACTION * (problem.t_final - problem.t_start) if light_hubs(problem) else 0.0
    return min((tau / problem.interval) ** 4, MAX_PROXIMAL_SMOOTHING)
