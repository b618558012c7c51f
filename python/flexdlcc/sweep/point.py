"""One point of a sweep: its problem solved and saved (the task a pool process or a Dask
worker runs), and the constraint families that bind at its result."""
from __future__ import annotations

import math
import os
import time
import warnings
from typing import Any, Mapping

import numpy as np

from .. import solver as solver_package
from ..problem_file import ProblemFileError, parse_problem
from ..solver import SolverOptions
from .grid import point_data
from .storage import make_row, read_row, save_point

__all__ = ["BIND_RTOL", "binding_constraints", "solve_point"]


#: Relative margin within which a constraint counts as binding at the returned optimum.
BIND_RTOL = 0.01


def binding_constraints(problem: Any, result: Any) -> str:
    """The constraint families that bind at a result, '+'-joined in a fixed order (names
    of flexdlcc.solver.engines.ROW_GROUPS, and payload_max / slcc for the payload bounds): for
    an infeasible LP, those blamed for it; otherwise those within BIND_RTOL (1 %) of their bound along the
    returned trajectory: torque_speed (worst motor-bound margin of the verification within 1 %
    of the smallest stall torque), tip_deflection (peak tip deflection >= 99 % of d_max),
    joint_speed, joint_position (within 1 % of the bound, joint range or 1 rad), deflection
    (modal coordinates), payload_max and slcc (the payload at the bound). '' when none."""
    if result.status == "lp_infeasible":
        return "+".join(result.infeasible_groups) or "combination"
    v = result.verification
    fam = []
    n, n1 = problem.arm.n_links, problem.arm.n_coordinates
    X = np.asarray(result.states, dtype=float)
    if problem.torque_limits and v is not None and math.isfinite(v.worst_torque_violation) and \
            v.worst_torque_violation >= -BIND_RTOL * float(problem.K1.min()):
        fam.append("torque_speed")
    if X.ndim == 2 and X.shape[1] == 2 * n1:
        q, qd, d = X[:, :n], X[:, n1:n1 + n], X[:, n:n1]
        lo, hi = problem.q_lower, problem.q_upper
        span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
        if np.any(np.isfinite(hi) & (q.max(axis=0) >= hi - BIND_RTOL * span)) or \
                np.any(np.isfinite(lo) & (q.min(axis=0) <= lo + BIND_RTOL * span)):
            fam.append("joint_position")
        if np.any(np.isfinite(problem.qd_max) & (np.abs(qd).max(axis=0) >= (1 - BIND_RTOL) * problem.qd_max)):
            fam.append("joint_speed")
        if d.size and np.any(np.isfinite(problem.delta_max) &
                             (np.abs(d).max(axis=0) >= (1 - BIND_RTOL) * problem.delta_max)):
            fam.append("deflection")
    if problem.d_max is not None and v is not None and math.isfinite(v.peak_tip_deflection) and \
            v.peak_tip_deflection >= (1 - BIND_RTOL) * problem.d_max:
        fam.append("tip_deflection")
    mp = result.payload_mass
    if problem.payload_max is not None and math.isfinite(mp) and mp >= problem.payload_max * (1 - 1e-6):
        fam.append("payload_max")
    if math.isfinite(problem.slcc) and math.isfinite(mp) and mp >= problem.slcc * (1 - 1e-3):
        fam.append("slcc")
    return "+".join(fam)


def solve_point(data: dict, point: Mapping[str, Any], key: str, out: str, solver: Mapping[str, Any] | None = None,
                source: str = "<sweep>") -> dict:
    """Solve one grid point and save it as out/points/<key> (the task of a sweep, run by a
    pool process or a Dask worker). data: the problem file's data (parsed TOML); point:
    {axis key: value}; solver: SolverOptions fields over the file's [solver] (progress off;
    threads 1 unless given). Returns the point's summary row.

    Idempotent: a point already saved is read back, not solved again; the point is written
    into a temporary folder and renamed into place (when another attempt got there first,
    its result stays and this one is dropped). A point interrupted by Ctrl-C (status
    'interrupted') is returned unsaved (the row has saved = False), to be solved by a rerun."""
    folder = os.path.join(out, "points", key)
    done = read_row(folder)
    if done is not None:
        return done
    t0 = time.perf_counter()
    result = problem = None
    try:
        d = point_data(data, point)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                pf = parse_problem(d, source)
            except ProblemFileError as exc:
                msg = str(exc)
                status = "unreachable" if "out of reach" in msg else "invalid"
                row = make_row(key, point, status, msg, time.perf_counter() - t0)
                pf = None
            if pf is not None:
                problem = pf.problem
                opts = {"threads": 1, **pf.solver, **dict(solver or {})}
                opts["progress"] = False
                result = solver_package.solve(problem, SolverOptions(**opts))  # looked up when called
    except Exception as exc:  # noqa: BLE001 - any failure of one point is a row, not a hole
        row = make_row(key, point, "error", f"{type(exc).__name__}: {exc}", time.perf_counter() - t0)
        result = None
    if result is not None:
        if result.status == "interrupted":
            r = make_row(key, point, "interrupted", result.message, time.perf_counter() - t0)
            r["saved"] = False
            return r
        try:
            binding = binding_constraints(problem, result)
        except Exception as exc:  # noqa: BLE001 - a row without the binding family rather than none
            binding = f"? ({type(exc).__name__})"
        row = make_row(key, point, result.status, result.message, result.solve_seconds, verified=result.verified,
                   payload_mass=result.payload_mass, payload_inertia=result.payload_inertia, binding=binding,
                   iterations=result.iterations)
    return save_point(out, key, row, result)
