"""What is done with a step whose rollout misses the linear model (SolverOptions.correction):
the projection back onto the rows the subproblem relied on, or the LP aimed again; and the
rollout of a step (back onto a given path)."""
from __future__ import annotations

from typing import Any

import numpy as np

from .. import _core
from ..problem import Problem
from . import projection
from .merit import Merit
from .options import SolverOptions

__all__ = ["project", "second_order_correction", "step_rollout"]

def second_order_correction(problem: Problem, lin: Any, tr: Any, settings: Any, lp: _core.LpData, x: np.ndarray,
                            X_new: np.ndarray, lp_solver: Any, evaluator: Merit) -> tuple | None:
    """SolverOptions.correction 'lp': the same linear model aimed at X_f minus the final-state
    defect of the rejected step x (rolled out to X_new), so that the nonlinear rollout lands
    nearer X_f. Returns (T, m_p, I_p, merit, max slack, X, zeta) of the new step, or None."""
    core = problem.arm.core
    defect = X_new[-1] - lp.predicted_final_state(x)
    settings.X_final = problem.X_final - defect
    try:
        lp2 = _core.assemble_lp(core, lin, settings, tr)
        sol = lp_solver.solve(lp2)
    finally:
        settings.X_final = problem.X_final
    if sol.status != "optimal":
        return None
    x2 = sol.x
    T2 = lp2.torques(x2)
    mp2, Ip2 = (max(0.0, v) for v in lp2.payload(x2))
    try:
        T2, X2, _ = step_rollout(problem, T2, mp2, Ip2)
    except (RuntimeError, ValueError):
        return None
    merit2, slack2 = evaluator.merit(X2, T2, mp2, Ip2)
    return T2, mp2, Ip2, merit2, slack2, X2, x2[lp2.col_zeta:lp2.col_zeta + 4]


def project(problem: Problem, opt: SolverOptions, tr: Any, settings: Any, lp: _core.LpData, x: np.ndarray,
            iterate: tuple, units: tuple, evaluator: Merit, rolled: tuple | None = None):
    """The LP solution x projected back onto the rows it relies on (`flexdlcc.solver.projection`):
    iterate is (T, X, m_p, I_p); units the initial move limits (N m per joint, kg), which scale
    the corrections and the step they are measured against; rolled: (X, values) of x's own
    rollout when it was made already (`step_rollout`), for the first pass. The Projection's
    `values` are those of its rollout (None along a given path, whose rollout is re-made)."""
    core, n, m, ns = problem.arm.core, problem.arm.n_links, problem.set_points, problem.arm.n_state
    K = problem.torque_nodes
    c_T, c_mp, c_Ip, c_X, n_col = lp.col_T, lp.col_mp, lp.col_Ip, lp.col_X, lp.n_col
    inertia = problem.inertia_weight is not None
    # Only the torques are corrected: the payload is the LP's decision (a correction that moved
    # it would undo what the step gained, or take back the payload a step gives up).
    scale = np.zeros(n_col)
    scale[c_T:c_T + n * K] = np.tile(units[0], K)
    step_scale = scale.copy()
    step_scale[c_mp] = units[1]

    def columns(T: np.ndarray, X: np.ndarray, mp: float, Ip: float) -> np.ndarray:
        v = x.copy()  # slacks as the LP set them
        v[c_T:c_T + n * K] = T.ravel()
        v[c_mp], v[c_Ip] = mp, Ip
        if c_X >= 0:
            v[c_X:c_X + ns * m] = X[1:].ravel()
        return v

    def unpack(v: np.ndarray) -> tuple:
        mp, Ip = lp.payload(v)
        return lp.torques(v), max(0.0, mp), (max(0.0, Ip) if inertia else iterate[3])

    last: dict = {}

    def evaluate(v: np.ndarray) -> tuple:
        # the rollout and the rows assembled about its values (no derivatives: a fifth of a
        # linearisation's cost; the condensed form expands them by their own recursion)
        T, mp, Ip = unpack(v)
        if rolled is not None and not last and np.array_equal(v, x):
            X, values = rolled  # the step's own rollout, made already
        else:
            X, values = problem.rollout_values(T, mp, Ip)
        last["values"], last["trajectory"] = values, (T, X, mp, Ip)
        return (T, X, mp, Ip), assemble(values)

    def assemble(lin: Any) -> Any:
        return _core.assemble_lp(core, lin, settings, lin.transition() if tr is not None else None)

    def linearise() -> Any:
        T, X, mp, Ip = last["trajectory"]
        return assemble(problem.linearise(X, T, mp, Ip, opt.threads))

    proj = projection.project_step(lp, x, columns(*iterate), variable_scale=scale, step_scale=step_scale,
                        state_scale=evaluator.scale, evaluate=evaluate, linearise=linearise,
                        max_passes=opt.projection_passes,
                        n_states=ns * m if c_X >= 0 else 0)
    if proj is not None:
        proj.values = last["values"]
        if problem.q_path is not None:
            # the path rows are met to first order: grid points just outside the band go back in
            proj.T, proj.X, proj.values = step_rollout(problem, proj.T, proj.mp, proj.Ip)
    return proj


def step_rollout(problem: Problem, T: np.ndarray, mp: float, Ip: float) -> tuple[np.ndarray, np.ndarray, Any]:
    """The nonlinear rollout of an LP step: (torques, states, its `rollout_values`
    Linearisation, None when the torques were changed). Along a given path, grid points
    that the rollout takes out of the band q_path +- eps_path are pulled back to its edge by
    re-solving the torques (`track_joint_path` from the step's torques): the LP meets the path
    rows to first order only, and its vertex steps chatter the torques, so the second-order
    path error would outweigh the payload gained unless the move limit were tiny (paper arm:
    115 rad per (N m)^2; 0.0065 kg after 370 iterations at 4e-5 N m). Points inside the band
    keep their angles, so the step keeps the room the LP found in it."""
    X, values = problem.rollout_values(T, mp, Ip)
    if problem.q_path is not None:
        band = problem.eps_path * (1 - 1e-6)  # inside, not on, the edge
        q = X[:, :problem.arm.n_links]
        target = np.clip(q, problem.q_path - band, problem.q_path + band)
        if np.any(target != q):
            T_p, X_p, _, failed = problem.track_joint_path(target, T, mp, Ip)
            if failed < 0:
                return np.asarray(T_p), np.asarray(X_p), None
    return T, X, values
