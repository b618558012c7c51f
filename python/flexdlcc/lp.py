"""HiGHS for the LP of one ILP iteration: deterministic options, warm starts, and a
diagnosis of which constraint family makes an infeasible LP infeasible."""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import highspy
import numpy as np

from . import _core

__all__ = ["LpSolution", "LpSolver", "ROW_GROUPS"]

ROW_GROUPS: list[str] = list(_core.ROW_GROUPS)


@dataclass
class LpSolution:
    status: str            # 'optimal', 'infeasible', 'unbounded', or HiGHS's status text
    x: np.ndarray | None   # column values
    objective: float       # minimised objective (the negative of m_p + w_I I_p - rho sum zeta)
    seconds: float
    simplex_iterations: int


def _quiet_highs() -> "highspy.Highs":
    """A Highs instance without its start-up banner on stdout (stdout may carry JSON)."""
    import os
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            return highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)


#: HiGHS's default simplex_iteration_limit (no limit in practice).
ITERATION_UNLIMITED = 2147483647


class LpSolver:
    """One HiGHS instance reused across iterations (warm-started from the last basis when
    the LP keeps its shape). method: 'simplex' (dual simplex), 'ipm', 'choose', 'pdlp', or
    'auto': the interior point method (with crossover to a basis) when there is no basis to
    start from, the dual simplex with Devex pricing from the last basis otherwise (cold LPs of
    large grids solve several times faster by ipm, warm ones faster by simplex, and Devex
    skips the initial steepest-edge weights that dominate a warm start on a large LP)."""

    def __init__(self, method: str = "simplex", time_limit: float | None = None) -> None:
        if method not in ("simplex", "ipm", "choose", "pdlp", "auto"):
            raise ValueError(f"lp_method must be 'simplex', 'ipm', 'choose', 'pdlp' or 'auto', got {method!r}")
        self._h = _quiet_highs()
        h = self._h
        h.setOptionValue("output_flag", False)
        h.setOptionValue("threads", 1)          # bit-for-bit reproducible
        h.setOptionValue("random_seed", 0)
        h.setOptionValue("solver", "simplex" if method == "auto" else method)
        if method == "auto":
            # Devex pricing: from a given basis the default dual steepest edge first computes
            # exact edge weights, one solve per row (2.9 s of a 3 s warm solve at m = 1000).
            h.setOptionValue("simplex_dual_edge_weight_strategy", 1)
        # Rows carry quantities down to 1e-5 m: the default 1e-7 feasibility tolerance would
        # be noise at the scale of the merit function.
        h.setOptionValue("primal_feasibility_tolerance", 1e-9)
        h.setOptionValue("dual_feasibility_tolerance", 1e-9)
        if time_limit is not None:
            h.setOptionValue("time_limit", float(time_limit))
        self._method = method
        self._solver = "simplex" if method == "auto" else method  # HiGHS 'solver' option set
        self._basis = None
        self._shape: tuple[int, int] | None = None
        self._continuous = np.zeros(0, dtype=np.int32)  # integrality of every column: continuous

    def _pass(self, lp: dict, row_lower: np.ndarray | None = None, row_upper: np.ndarray | None = None,
              col_lower: np.ndarray | None = None, col_upper: np.ndarray | None = None) -> None:
        # The pointer overload of passModel reads the numpy buffers directly; filling a HighsLp
        # first converts every array into a std::vector attribute element by element (0.10 s
        # against 0.015 s at m = 10000). All columns continuous: the same LP HiGHS gets.
        n_col = int(lp["n_col"])
        f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731 (no copy if already so)
        i32 = lambda a: np.ascontiguousarray(a, dtype=np.int32)  # noqa: E731
        value = f64(lp["a_value"])
        integrality = self._continuous if self._continuous.shape[0] == n_col else np.zeros(n_col, dtype=np.int32)
        self._continuous = integrality
        status = self._h.passModel(
            n_col, int(lp["n_row"]), int(value.shape[0]), int(highspy.MatrixFormat.kColwise),
            int(highspy.ObjSense.kMinimize), 0.0, f64(lp["cost"]),
            f64(lp["col_lower"] if col_lower is None else col_lower), f64(lp["col_upper"] if col_upper is None else col_upper),
            f64(lp["row_lower"] if row_lower is None else row_lower), f64(lp["row_upper"] if row_upper is None else row_upper),
            i32(lp["a_start"]), i32(lp["a_index"]), value, integrality)
        if status == highspy.HighsStatus.kError:
            raise RuntimeError("HiGHS rejected the assembled LP (passModel returned an error)")

    def _set_solver(self, solver: str) -> None:
        if solver != self._solver:
            self._h.setOptionValue("solver", solver)
            self._solver = solver

    def _run(self) -> LpSolution:
        h = self._h
        t0 = time.perf_counter()
        h.run()
        dt = time.perf_counter() - t0
        st = h.getModelStatus()
        info = h.getInfo()
        if st == highspy.HighsModelStatus.kOptimal:
            x = np.asarray(h.getSolution().col_value, dtype=float)
            return LpSolution("optimal", x, float(info.objective_function_value), dt, int(info.simplex_iteration_count))
        text = {highspy.HighsModelStatus.kInfeasible: "infeasible",
                highspy.HighsModelStatus.kUnbounded: "unbounded",
                highspy.HighsModelStatus.kUnboundedOrInfeasible: "infeasible"}.get(st, h.modelStatusToString(st))
        return LpSolution(text, None, float("nan"), dt, int(info.simplex_iteration_count))

    def solve(self, lp: dict) -> LpSolution:
        """Solve the assembled LP (dict from flexdlcc._core.assemble_lp)."""
        self._pass(lp)
        shape = (int(lp["n_col"]), int(lp["n_row"]))
        warm = self._basis is not None and self._shape == shape
        if warm:
            self._h.setBasis(self._basis)
        if self._method == "auto":
            self._set_solver("simplex" if warm else "ipm")
        # A warm dual simplex can cycle: on a 30-point given-path LP (8524 rows) it ran 61,000
        # iterations in 10 s with the infeasibilities growing, where a cold solve takes 680.
        # A warm solve that needs more than rows + columns iterations gives way to the cold one.
        self._h.setOptionValue("simplex_iteration_limit",
                               max(1000, sum(shape)) if warm else ITERATION_UNLIMITED)
        sol = self._run()
        if sol.status not in ("optimal", "infeasible", "unbounded"):
            # Simplex trouble (a warm start it could not use, or numerical difficulty on a badly
            # scaled LP): solve again from scratch with the interior point method.
            self._pass(lp)
            before = self._solver
            self._set_solver("ipm")
            self._h.setOptionValue("simplex_iteration_limit", ITERATION_UNLIMITED)
            try:
                sol = self._run()
            finally:
                self._set_solver(before)
        if sol.status == "optimal":
            self._basis = self._h.getBasis()
            self._shape = shape
        return sol

    def diagnose_infeasible(self, lp: dict) -> list[str]:
        """Constraint families whose removal alone makes the LP feasible (the move limits
        count as the family 'move_limits'). Empty if no single family explains it."""
        groups = np.asarray(lp["row_group"])
        culprits = []
        present = [g for g in np.unique(groups) if ROW_GROUPS[g] not in ("dynamics", "move_limits")]
        for g in present:
            lo = lp["row_lower"].copy()
            hi = lp["row_upper"].copy()
            sel = groups == g
            lo[sel] = -np.inf
            hi[sel] = np.inf
            self._pass(lp, lo, hi)
            if self._run().status == "optimal":
                culprits.append(ROW_GROUPS[g])
        lo = lp["row_lower"].copy()
        hi = lp["row_upper"].copy()
        sel = groups == ROW_GROUPS.index("move_limits")
        lo[sel] = -np.inf
        hi[sel] = np.inf
        cl = lp["col_lower"].copy()
        cu = lp["col_upper"].copy()
        tcols = slice(int(lp["col_T"]), int(lp["col_zeta"]))
        cl[tcols] = -np.inf
        cu[tcols] = np.inf
        cl[int(lp["col_mp"])] = 0.0
        self._pass(lp, lo, hi, col_lower=cl, col_upper=cu)
        if self._run().status == "optimal":
            culprits.append("move_limits")
        self._basis = None
        return culprits
