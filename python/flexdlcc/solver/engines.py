"""Engines for the LP of one ILP iteration: HiGHS (deterministic options, warm starts, and a
diagnosis of which constraint family makes an infeasible LP infeasible) and PIQP (a sparse
proximal interior-point QP solver: the same LPs in a fraction of the time at large m, and the
QPs of a step with second-order information)."""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, replace
from types import SimpleNamespace
from typing import Any

import highspy
import numpy as np

from .. import _core

__all__ = ["LpSolution", "LpSolver", "PiqpEngine", "QpSolution", "ROW_GROUPS", "AUTO_PIQP_COLUMNS",
           "solved_by_piqp"]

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


#: PiqpEngine's relative tolerance when its tight one (eps_rel 1e-10) is out of reach: see the
#: class docstring for the measurement (paper case, m = 10000).
REDUCED_EPS_REL = 1e-8


@dataclass
class QpSolution:
    """One PIQP solve: status ('optimal', 'infeasible' or 'failed'), columns x, row multipliers y
    (one per LP row, signed so that the Lagrangian is f + y . (A x): at the solution
    cost + P x + A' y vanishes on the columns off their bounds), the minimised objective,
    wall time [s] and interior-point iterations (over every setting tried)."""
    status: str
    x: np.ndarray | None
    y: np.ndarray | None
    objective: float
    seconds: float
    iterations: int


class PiqpEngine:
    """PIQP for an assembled LP, or the QP min cost . x + q . x + 1/2 x' P x over its rows
    and column bounds (P symmetric positive semidefinite, only its upper triangle is read).

    The settings are those that solved every one of the project's own LPs (cold, refined,
    mid-solve and nearly converged LPs of the paper case, m = 30 to 10000, dumped from
    assemble_lp; cold: 0.08 s at m = 30 and 1.4 s at m = 10000, against 1.2 s and > 120 s by
    HiGHS's interior point): cost preconditioning with the LDL^T on the condensed inequalities at
    eps 1e-9 / 1e-10 (at 1e-8 the row residuals, chained over 1000 intervals, cost 1e-6 of
    the objective); when that does not solve it, from scratch without cost scaling; then
    Clarabel at the same tolerances (`CLARABEL`); then the two PIQP settings at
    REDUCED_EPS_REL; then PIQP's defaults with more iterations; last without its
    equilibration (a QP of the paper case that the three before left at their iteration
    limits solved so in 137 iterations, 0.24 s). No single setting solved all hard LPs. Fixed
    columns are left out (`_without_fixed_columns`).

    Clarabel: on the paper case at m = 300 (n_sub 14), from the 30-point solution, 34 of
    the first 100 proximal QPs failed every PIQP setting (each 1400 iterations, 2 to 4 s,
    then the LP), 100 s of the 133 s of QP; Clarabel solved those that were dumped in 13 to 37
    iterations (0.06 to 0.76 s). At m = 10000 it stops short on the screened QPs (21 to 23
    iterations, 3 s) where the second reduced PIQP setting solves them (19 to 34
    iterations, 1.1 to 1.7 s), so it comes before the reduced settings, not instead of them.

    Reduced accuracy: the proximal QPs of the paper case at m = 10000 stall with a dual
    residual of 1e-6 to 1e-4 (absolute; 1e-9 relative to the slack costs rho = 1e3), so the
    two tight settings ran their 100 iterations each (5 s) and most QPs ended on the
    500-iteration ones or failed to the LP (first 5 iterations: 135 s of QP). At eps_rel
    REDUCED_EPS_REL the same QPs solve in 14 to 91 iterations with objectives within 1e-7 of
    the tight ones and rows met to 1e-9 (28 s). It stays a fallback: every paper-case QP at
    m = 30 solves tight, and solved at REDUCED_EPS_REL that case took 658 iterations instead
    of 114 (a dual residual of 1e-5 on the payload column is a step error there). Once a QP
    has needed Clarabel or a reduced setting, the next QP starts at that one, the chain before
    it tried last (the same problem's QPs are alike; `first_setting`): this saves the tight
    attempts, at m = 10000 also the first reduced setting's 100 iterations (QP 2 of the
    smooth start took 247 interior-point iterations, 11.6 s, without), and at m = 300 the
    200 tight iterations that fail before Clarabel (the 100 iterations above: 21.8 s of QP
    with, 35.6 s without). Not so after a robust setting: without the condensed-inequality
    KKT solver every later QP took several times as long (the same 100 iterations: 151 s of
    QP against 76 s). Nor after the second tight setting: its solutions are less exact than
    the first's (on a short paper move its objective was 8e-10 above those of the first
    setting and of Clarabel, which agreed to 2e-12), and started there, the m = 300 run above
    reached 0.5705 kg instead of 0.6113 kg. Within one QP, though, a screening round (the same
    QP with more rows) starts at the setting that solved the round before: at m = 10000 the
    first tight setting failed every round that the second solved in 22 to 26 iterations (the
    first three iterations from the smooth start: QP 21.3, 18.8, 42.9 s instead of 40.9,
    28.5, 40.1 s, the same steps)."""

    TIGHT = (
        {"preconditioner_scale_cost": True, "kkt_solver": "sparse_ldlt_ineq_cond", "max_iter": 100},
        {"preconditioner_scale_cost": False, "kkt_solver": "sparse_ldlt_ineq_cond", "max_iter": 100},
    )
    # residuals and duality gap alike
    REDUCED = tuple({**s, "eps_rel": REDUCED_EPS_REL, "eps_duality_gap_rel": REDUCED_EPS_REL} for s in TIGHT)
    # Clarabel (another interior-point method: homogeneous embedding, its own equilibration)
    # at the tight tolerances; only its 'Solved' counts (its infeasibility verdicts on these
    # QPs were unreliable, notes on the LP engines), else the chain goes on.
    CLARABEL = ({"engine": "clarabel", "max_iter": 200},)
    ROBUST = (
        {"max_iter": 500},
        {"max_iter": 500, "preconditioner_iter": 0},
    )
    CHAIN = TIGHT + CLARABEL + REDUCED + ROBUST

    def __init__(self, eps_abs: float = 1e-9, eps_rel: float = 1e-10, screen_rows: bool = False) -> None:
        try:
            import piqp
        except ImportError as exc:  # pragma: no cover (a dependency)
            raise RuntimeError("lp_method='piqp' needs the piqp package: pip install piqp") from exc
        self._piqp = piqp
        self.eps_abs, self.eps_rel = eps_abs, eps_rel
        self.screen_rows = screen_rows
        self._working: np.ndarray | None = None  # the rows carried into the next solve (screen_rows)
        self.rows_solved = 0                     # rows of the last solve's final round (screen_rows)
        self.solved_by = 0                       # CHAIN's setting that solved the last QP
        self.settings_tried: list[dict] = []     # the settings of each attempt of the last PIQP run

    @property
    def first_setting(self) -> int:
        """CHAIN's setting the next QP starts at: the last QP's, when that was Clarabel or a
        reduced setting; else the beginning (after a tight or robust solve)."""
        last = self.CHAIN[self.solved_by]
        return self.solved_by if last in self.CLARABEL or last in self.REDUCED else 0

    @property
    def reduced_accuracy(self) -> bool:
        """The QPs start at a reduced setting (a QP has needed it)."""
        return self.CHAIN[self.first_setting] in self.REDUCED

    def _solve_rows(self, P_upper: Any, c: np.ndarray, A: Any, lo: np.ndarray, hi: np.ndarray, eq: np.ndarray,
                    rows: np.ndarray, col_lower: np.ndarray, col_upper: np.ndarray,
                    chain: tuple | None = None, start: int | None = None) -> tuple[str, Any, int]:
        """PIQP over the rows `rows` (a mask): (status, the solver, interior-point iterations);
        chain: the settings to try in turn (None: CHAIN from `start`, default first_setting, on,
        then those before); `solved_by` is then the CHAIN index of the setting that solved it."""
        piqp = self._piqp
        A_eq, G = A[eq & rows].tocsc(), A[~eq & rows].tocsc()
        ineq = ~eq & rows
        iterations, status, solver = 0, "failed", None
        own_chain = chain is None
        if own_chain:
            start = self.first_setting if start is None else start
            chain = self.CHAIN[start:] + self.CHAIN[:start]
        self.settings_tried = []
        for settings in chain:
            self.settings_tried.append(settings)
            if settings.get("engine") == "clarabel":
                solver, its = _clarabel(P_upper, c, A_eq, lo[eq & rows], G, lo[ineq], hi[ineq], col_lower, col_upper,
                                        self.eps_abs, self.eps_rel, settings["max_iter"])
                iterations += its
                if solver is not None:
                    status = "optimal"
                    break
                continue
            solver = piqp.SparseSolver()
            self._tolerances(solver.settings)
            for k, v in settings.items():
                setattr(solver.settings, k, getattr(piqp, v) if k == "kkt_solver" else v)
            solver.setup(P_upper, c, A_eq, lo[eq & rows], G, lo[ineq], hi[ineq], col_lower, col_upper)
            st = solver.solve()
            iterations += int(solver.result.info.iter)
            if st == piqp.PIQP_SOLVED:
                status = "optimal"
                break
            if st == piqp.PIQP_PRIMAL_INFEASIBLE:
                status = "infeasible"
                break
        if status == "optimal" and own_chain:
            self.solved_by = self.CHAIN.index(settings)
        return status, solver, iterations

    def solve(self, lp: _core.LpData, P: Any = None, q: np.ndarray | None = None,
              reference: np.ndarray | None = None) -> QpSolution:
        """The LP (or with P, q the QP). With screen_rows, the inequality rows are screened
        lazily: the solve carries the equality rows and the rows near-active (within
        SCREEN_MARGIN (1 + |row value|)) at the last solution, or for the first solve at
        `reference` (columns: the iterate the step starts from); rows the solution then breaks
        are added and it is solved again, up to MAX_SCREEN_ROUNDS times, then over every row. A
        solution that meets every row is that of the whole problem (the rows left out are
        inactive at it: their multipliers are zero), and a screened problem that is
        infeasible proves the whole one infeasible (it is a relaxation)."""
        n_row = lp.n_row
        c = lp.cost + (0.0 if q is None else q)
        t0 = time.perf_counter()
        P_upper, c_free, A, lo, hi, free = _without_fixed_columns(lp, c, P)
        eq = lo == hi  # the dynamics rows (and any other equality)
        every = np.ones(n_row, dtype=bool)
        rows = every
        if self.screen_rows and self._working is not None and self._working.shape[0] == n_row:
            rows = self._working | eq
        elif self.screen_rows and reference is not None:
            rows = self._near_active(A @ reference[free], lo, hi, eq) | eq
        iterations, start = 0, None
        for round_ in range(MAX_SCREEN_ROUNDS + 1):
            status, solver, its = self._solve_rows(P_upper, c_free, A, lo, hi, eq, rows, lp.col_lower[free],
                                                   lp.col_upper[free], start=start)
            iterations += its
            # a round is the same QP with more rows: the next starts at the setting that solved it
            # (not at a robust one, for the reason first_setting does not)
            start = (self.solved_by if status == "optimal" and self.CHAIN[self.solved_by] not in self.ROBUST
                     else None)
            if status == "failed" and not rows.all():
                rows = every  # a screened QP PIQP cannot solve: the whole one
                continue
            if status != "optimal" or rows.all():
                break
            value = A @ np.asarray(solver.result.x)  # the free columns' rows (bounds shifted by the fixed ones)
            tol = 10 * self.eps_abs * (1.0 + np.abs(value))
            # rows the round left out that its solution breaks (the rows it carried are met to
            # the setting's tolerance, which at REDUCED_EPS_REL can exceed tol: counted, they
            # repeated the same round up to MAX_SCREEN_ROUNDS times, then the whole QP)
            broken = ~rows & ((value < lo - tol) | (value > hi + tol))
            if not broken.any():
                break
            rows = (rows | broken) if round_ < MAX_SCREEN_ROUNDS - 1 else every
        seconds = time.perf_counter() - t0
        self.rows_solved = int(rows.sum())
        if status != "optimal":
            self._working = None
            return QpSolution(status, None, None, math.nan, seconds, iterations)
        r = solver.result
        x = np.array(lp.col_lower)  # the fixed columns at their value
        x[free] = r.x
        y = np.zeros(n_row)
        y[eq & rows] = r.y
        y[~eq & rows] = np.asarray(r.z_u) - np.asarray(r.z_l)
        if self.screen_rows:
            self._working = self._near_active(A @ x[free], lo, hi, eq)
        objective = float(c @ x) + (0.0 if P is None else 0.5 * float(x @ (_symmetric(P) @ x)))
        return QpSolution(status, x, y, objective, seconds, iterations)

    @staticmethod
    def _near_active(value: np.ndarray, lo: np.ndarray, hi: np.ndarray, eq: np.ndarray) -> np.ndarray:
        """The inequality rows whose value is within SCREEN_MARGIN (1 + |value|) of a bound, or
        past it."""
        near = SCREEN_MARGIN * (1.0 + np.abs(value))
        return ~eq & ((value - lo <= near) | (hi - value <= near))

    def solve_sparse(self, P_upper: Any, c: np.ndarray, A: Any, lo: np.ndarray, hi: np.ndarray,
                     max_iter: int) -> QpSolution:
        """min c . x + 1/2 x' P x over lo <= A x <= hi (rows with lo == hi are equalities,
        an infinite bound is none), x free: a QP given by its matrices (P_upper: the upper
        triangle of P, CSC; A: CSR), unscreened, by the first tight setting with at most
        max_iter interior-point iterations (a QP that does not solve so is reported failed)."""
        t0 = time.perf_counter()
        n = A.shape[1]
        eq = lo == hi
        status, solver, iterations = self._solve_rows(P_upper, c, A, lo, hi, eq, np.ones(A.shape[0], dtype=bool),
                                                      np.full(n, -np.inf), np.full(n, np.inf),
                                                      chain=({**self.TIGHT[0], "max_iter": max_iter},))
        seconds = time.perf_counter() - t0
        if status != "optimal":
            return QpSolution(status, None, None, math.nan, seconds, iterations)
        r = solver.result
        return QpSolution(status, np.array(r.x), None, float(r.info.primal_obj), seconds, iterations)

    def _tolerances(self, settings: Any) -> None:
        """PIQP's settings at this engine's tolerances, residuals and duality gap alike."""
        for k, v in (("eps_abs", self.eps_abs), ("eps_rel", self.eps_rel),
                     ("eps_duality_gap_abs", self.eps_abs), ("eps_duality_gap_rel", self.eps_rel)):
            setattr(settings, k, v)

    def solve_dense(self, P: np.ndarray, A_eq: np.ndarray, b: np.ndarray, G: np.ndarray, lo: np.ndarray,
                    hi: np.ndarray, max_iter: int) -> QpSolution:
        """min 1/2 x' P x over A_eq x = b, lo <= G x <= hi (dense matrices, x free) by PIQP's
        dense solver at the tight tolerances, in at most max_iter interior-point iterations (a
        QP that does not solve so is reported failed)."""
        t0 = time.perf_counter()
        n = P.shape[0]
        solver = self._piqp.DenseSolver()
        self._tolerances(solver.settings)
        solver.settings.max_iter = max_iter
        solver.setup(P, np.zeros(n), A_eq, b, G, lo, hi, np.full(n, -np.inf), np.full(n, np.inf))
        st = solver.solve()
        seconds, iterations = time.perf_counter() - t0, int(solver.result.info.iter)
        if st != self._piqp.PIQP_SOLVED:
            status = "infeasible" if st == self._piqp.PIQP_PRIMAL_INFEASIBLE else "failed"
            return QpSolution(status, None, None, math.nan, seconds, iterations)
        r = solver.result
        return QpSolution("optimal", np.array(r.x), None, float(r.info.primal_obj), seconds, iterations)

    def feasibility(self, lp: _core.LpData, dropped: np.ndarray, col_lower: np.ndarray | None = None,
                    col_upper: np.ndarray | None = None, A: Any = None) -> str:
        """'optimal' (feasible), 'infeasible' or 'failed': the LP without the rows `dropped`
        (a mask), with other column bounds if given. The dropped rows are left out of the
        solve, not given infinite bounds. A: lp.A as CSR when the caller has it."""
        col_lower = lp.col_lower if col_lower is None else col_lower
        col_upper = lp.col_upper if col_upper is None else col_upper
        # no objective: only feasibility is asked (and without the move limits the LP's own
        # could be unbounded)
        P, _, A, lo, hi, free = _without_fixed_columns(lp, np.zeros(lp.n_col), None, A, col_lower, col_upper)
        status, _, _ = self._solve_rows(P, np.zeros(int(free.sum())), A, lo, hi, lp.row_lower == lp.row_upper,
                                        ~dropped, col_lower[free], col_upper[free])
        return status


def _clarabel(P_upper: Any, c: np.ndarray, A_eq: Any, b: np.ndarray, G: Any, g_lo: np.ndarray, g_hi: np.ndarray,
              x_lo: np.ndarray, x_hi: np.ndarray, eps_abs: float, eps_rel: float,
              max_iter: int) -> tuple[Any, int]:
    """min c . x + 1/2 x' P x s.t. A_eq x = b, g_lo <= G x <= g_hi, x_lo <= x <= x_hi by
    Clarabel: (the solution in PIQP's result layout (result.x, .y, .z_l, .z_u: the rows'
    multipliers, signed as PIQP's), or None when Clarabel did not report it solved;
    interior-point iterations)."""
    import clarabel
    import scipy.sparse as sp
    n = P_upper.shape[0]
    hi_rows, lo_rows = np.isfinite(g_hi), np.isfinite(g_lo)
    I = sp.identity(n, format="csr")
    ub, lb = np.isfinite(x_hi), np.isfinite(x_lo)
    G = sp.csr_matrix(G)
    # A x + s = rhs, s in {0} x R+: the equalities, then G x <= g_hi, -G x <= -g_lo, the bounds
    A = sp.vstack([sp.csr_matrix(A_eq), G[hi_rows], -G[lo_rows], I[ub], -I[lb]], format="csc")
    rhs = np.r_[b, g_hi[hi_rows], -g_lo[lo_rows], x_hi[ub], -x_lo[lb]]
    n_eq, n_hi, n_lo = len(b), int(hi_rows.sum()), int(lo_rows.sum())
    cones = [clarabel.ZeroConeT(n_eq), clarabel.NonnegativeConeT(len(rhs) - n_eq)]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = max_iter
    settings.tol_feas = settings.tol_gap_abs = eps_abs
    settings.tol_gap_rel = eps_rel
    sol = clarabel.DefaultSolver(sp.csc_matrix(P_upper), np.asarray(c, dtype=float), A, rhs, cones,
                                 settings).solve()
    if sol.status != clarabel.SolverStatus.Solved:
        return None, int(sol.iterations)
    z = np.asarray(sol.z)
    z_u, z_l = np.zeros(len(g_hi)), np.zeros(len(g_lo))
    z_u[hi_rows] = z[n_eq:n_eq + n_hi]
    z_l[lo_rows] = z[n_eq + n_hi:n_eq + n_hi + n_lo]
    result = SimpleNamespace(x=np.asarray(sol.x), y=z[:n_eq], z_u=z_u, z_l=z_l,
                             info=SimpleNamespace(iter=int(sol.iterations), primal_obj=float(sol.obj_val)))
    return SimpleNamespace(result=result), int(sol.iterations)


def _symmetric(P: Any) -> Any:
    """The symmetric matrix whose upper triangle P holds (P may be symmetric already)."""
    import scipy.sparse as sp
    U = sp.triu(P, format="csc")
    return U + sp.triu(U, 1, format="csc").T


def _without_fixed_columns(lp: _core.LpData, c: np.ndarray, P: Any, A: Any = None, col_lower: np.ndarray | None = None,
                           col_upper: np.ndarray | None = None) -> tuple[Any, np.ndarray, Any, np.ndarray, np.ndarray,
                                                                         np.ndarray]:
    """The QP in its free columns (lower < upper): the fixed ones (the payload inertia I_p unless
    it is optimised) moved into the row bounds and the cost. Returns (upper triangle of P,
    cost, A as CSR, row lower, row upper, mask of the free columns). Why: on the paper arm
    with 2 modes the fixed I_p column is dense (a coefficient in every dynamics and motor row,
    up to 4.6e6) and PIQP's equilibration over it called feasible elastic QPs (feasible by
    construction; HiGHS solves them) primal infeasible in 8 to 14 iterations; without the
    column the same QPs solve in 31 to 84 iterations."""
    import scipy.sparse as sp
    A = lp.A.tocsr() if A is None else A
    lower = lp.col_lower if col_lower is None else col_lower
    upper = lp.col_upper if col_upper is None else col_upper
    lo, hi = lp.row_lower, lp.row_upper
    n = lp.n_col
    fixed = lower == upper
    free = ~fixed
    P_sym = sp.csc_matrix((n, n)) if P is None else _symmetric(P)
    if not fixed.any():
        return sp.triu(P_sym, format="csc"), c, A, lo, hi, free
    x_fixed = lower[fixed]
    shift = A[:, fixed] @ x_fixed
    P_free = P_sym[free][:, free]
    return (sp.triu(P_free, format="csc"), c[free] + P_sym[free][:, fixed] @ x_fixed, A[:, free].tocsr(),
            lo - shift, hi - shift, free)


#: PiqpEngine(screen_rows=True): an inequality row is carried into the next solve when the last
#: solution is within SCREEN_MARGIN (1 + |row value|) of its bound; a solve is repeated with
#: the rows its solution breaks at most MAX_SCREEN_ROUNDS times before it takes every row.
SCREEN_MARGIN, MAX_SCREEN_ROUNDS = 0.01, 4


#: lp_method 'auto' solves an LP of more columns than this by PIQP (HiGHS below). Measured on
#: the paper arm's rigid counterpart, whole solves (2 cores, one thread): m = 30 (186 columns)
#: 0.13 s by HiGHS, 0.10 s by PIQP; m = 300 (1806) 1.16 / 0.74 s; m = 1000 (6006) 8.2 / 6.4 s;
#: m = 3000 (18006) 96 / 10.0 s, the same payload to 1e-5. Below it HiGHS keeps the simplex
#: vertex solutions that the paper's pure ILP (method 'none') and its baselines are measured with.
AUTO_PIQP_COLUMNS = 5000


def solved_by_piqp(lp_method: str, n_col: int) -> bool:
    """Whether an LP of n_col columns is solved by PIQP under lp_method (else by HiGHS)."""
    return lp_method == "piqp" or (lp_method == "auto" and n_col > AUTO_PIQP_COLUMNS)


#: HiGHS's default simplex_iteration_limit (no limit in practice).
ITERATION_UNLIMITED = 2147483647


class LpSolver:
    """One HiGHS instance reused across iterations (warm-started from the last basis when
    the LP keeps its shape). method: 'simplex' (dual simplex), 'ipm', 'choose', 'pdlp',
    'piqp' (every LP by PiqpEngine, cold), or
    'auto': the interior point method (with crossover to a basis) when there is no basis to
    start from, the dual simplex with Devex pricing from the last basis otherwise (cold LPs of
    large grids solve several times faster by ipm, warm ones faster by simplex, and Devex
    skips the initial steepest-edge weights that dominate a warm start on a large LP)."""

    def __init__(self, method: str = "simplex", time_limit: float | None = None, screen_rows: bool = False) -> None:
        if method not in ("simplex", "ipm", "choose", "pdlp", "auto", "piqp"):
            raise ValueError(f"lp_method must be 'simplex', 'ipm', 'choose', 'pdlp', 'piqp' or 'auto', got {method!r}")
        # PIQP without row screening (it keeps no state between solves): the LPs it solves
        # (lp_method 'piqp', or 'auto' above AUTO_PIQP_COLUMNS) and diagnose_infeasible's tests.
        self._lp_engine: PiqpEngine | None = None
        self._qp: PiqpEngine | None = None  # the engine of QP subproblems, made when first asked
        self._screen_rows = screen_rows     # ... with its inequality rows screened lazily
        self._h = _quiet_highs()
        h = self._h
        h.setOptionValue("output_flag", False)
        h.setOptionValue("threads", 1)          # bit-for-bit reproducible
        h.setOptionValue("random_seed", 0)
        h.setOptionValue("solver", method if method in ("simplex", "ipm", "choose", "pdlp") else "simplex")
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
        self._solver = method if method in ("simplex", "ipm", "choose", "pdlp") else "simplex"  # HiGHS 'solver' option set
        self._basis = None
        self._shape: tuple[int, int] | None = None
        self._continuous = np.zeros(0, dtype=np.int32)  # integrality of every column: continuous

    def _piqp_lp(self) -> PiqpEngine:
        if self._lp_engine is None:
            self._lp_engine = PiqpEngine()
        return self._lp_engine

    def _pass(self, lp: _core.LpData, row_lower: np.ndarray | None = None, row_upper: np.ndarray | None = None,
              col_lower: np.ndarray | None = None, col_upper: np.ndarray | None = None) -> None:
        # The pointer overload of passModel reads the numpy buffers directly; filling a HighsLp
        # first converts every array into a std::vector attribute element by element (0.10 s
        # against 0.015 s at m = 10000). All columns continuous: the same LP HiGHS gets.
        n_col = lp.n_col
        f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731 (no copy if already so)
        i32 = lambda a: np.ascontiguousarray(a, dtype=np.int32)  # noqa: E731
        value = f64(lp.a_value)
        integrality = self._continuous if self._continuous.shape[0] == n_col else np.zeros(n_col, dtype=np.int32)
        self._continuous = integrality
        status = self._h.passModel(
            n_col, lp.n_row, int(value.shape[0]), int(highspy.MatrixFormat.kColwise),
            int(highspy.ObjSense.kMinimize), 0.0, f64(lp.cost),
            f64(lp.col_lower if col_lower is None else col_lower), f64(lp.col_upper if col_upper is None else col_upper),
            f64(lp.row_lower if row_lower is None else row_lower), f64(lp.row_upper if row_upper is None else row_upper),
            i32(lp.a_start), i32(lp.a_index), value, integrality)
        if status == highspy.HighsStatus.kError:
            raise RuntimeError("HiGHS rejected the assembled LP (passModel returned an error)")

    def _interruptible_run(self) -> None:
        """h.run() in HiGHS's solver thread, this thread waiting on it: Ctrl-C asks HiGHS to stop
        at its next simplex or interior-point iteration (its interrupt callbacks), and once it
        has, KeyboardInterrupt is raised here, so that a long LP (minutes at 10^5 set points)
        ends the solve with its best iterate instead of running on with Ctrl-C ignored. A
        blocking h.run() holds the interpreter in C++, where no Python signal handler runs."""
        h = self._h
        h.HandleUserInterrupt = True  # the callbacks that make cancelSolve() stop the solver
        h.startSolve()
        interrupted = False
        while True:
            try:
                done, _ = h.wait(0.1)
            except KeyboardInterrupt:  # a second Ctrl-C while it winds down: keep waiting
                interrupted = True
                h.cancelSolve()
                continue
            if done:
                break
        if interrupted:
            raise KeyboardInterrupt

    def _set_solver(self, solver: str) -> None:
        if solver != self._solver:
            self._h.setOptionValue("solver", solver)
            self._solver = solver

    def _run(self) -> LpSolution:
        h = self._h
        t0 = time.perf_counter()
        self._interruptible_run()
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

    def solve(self, lp: _core.LpData, P: Any = None, q: np.ndarray | None = None,
              reference: np.ndarray | None = None) -> LpSolution:
        """Solve the assembled LP (`flexdlcc._core.LpData`, from assemble_lp); with P (and q), the QP
        min cost . x + q . x + 1/2 x' P x over the same rows by PIQP, whose objective is reported
        as the LP's cost . x (the linear model the ILP's merit ratio compares against). A QP that
        PIQP fails on (neither solved nor infeasible) is solved as the LP. reference: the columns
        of the iterate the step starts from, whose near-active rows a screened first QP carries
        (`PiqpEngine.solve`)."""
        if P is not None:
            if self._qp is None:
                self._qp = self._piqp_lp() if self._method == "piqp" else PiqpEngine(screen_rows=self._screen_rows)
            r = self._qp.solve(lp, P, q, reference)
            if r.status != "failed":
                objective = float(lp.cost @ r.x) if r.x is not None else math.nan
                return LpSolution(r.status, r.x, objective, r.seconds, r.iterations)
            # the LP below is the step; its time includes the QP's that failed
            sol = self.solve(lp)
            return replace(sol, seconds=sol.seconds + r.seconds)
        if solved_by_piqp(self._method, lp.n_col):
            q = self._piqp_lp().solve(lp)
            if q.status != "failed" or self._method == "piqp":  # ('auto': HiGHS takes over from PIQP)
                return LpSolution(q.status, q.x, q.objective, q.seconds, q.iterations)
        self._pass(lp)
        shape = (lp.n_col, lp.n_row)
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

    def diagnose_infeasible(self, lp: _core.LpData, move_limits_first: bool = False) -> list[str]:
        """Constraint families whose removal alone makes the LP feasible (the move limits
        count as the family 'move_limits'). Empty if no single family explains it.
        move_limits_first: when the move limits alone explain it, return ['move_limits']
        without testing the other families (all the recovery needs to widen them).

        Each test is a solve by PIQP (0.2-0.3 s on the 50064-row first LP of the paper case with
        two modes per link, where one HiGHS solve of the same LP ran for more than 10 minutes);
        HiGHS decides a test PIQP fails on."""
        groups = lp.row_group
        moves = groups == ROW_GROUPS.index("move_limits")
        cl, cu = lp.col_lower.copy(), lp.col_upper.copy()
        cl[lp.col_T:lp.col_zeta], cu[lp.col_T:lp.col_zeta] = -np.inf, np.inf
        cl[lp.col_mp] = 0.0
        tests = [(ROW_GROUPS[g], groups == g, None, None) for g in np.unique(groups)
                 if ROW_GROUPS[g] not in ("dynamics", "move_limits")]
        tests.append(("move_limits", moves, cl, cu))
        if move_limits_first:
            tests.insert(0, tests.pop())
        culprits = []
        A = lp.A.tocsr()  # once for all the tests
        for name, dropped, lower, upper in tests:
            if self._feasible_without(lp, A, dropped, lower, upper):
                culprits.append(name)
                if move_limits_first and name == "move_limits":
                    break
        self._basis = None
        return culprits

    def _feasible_without(self, lp: _core.LpData, A: Any, dropped: np.ndarray, col_lower: np.ndarray | None,
                          col_upper: np.ndarray | None) -> bool:
        status = self._piqp_lp().feasibility(lp, dropped, col_lower, col_upper, A)
        if status in ("optimal", "infeasible"):
            return status == "optimal"
        lo, hi = np.where(dropped, -np.inf, lp.row_lower), np.where(dropped, np.inf, lp.row_upper)
        self._pass(lp, lo, hi, col_lower=col_lower, col_upper=col_upper)
        return self._run().status == "optimal"
