"""The continuation plan of a solve (`plan_stages`): which ILP runs, on which grid, with which
tolerances and penalty, one after the other; and the refusal of grids too large to solve."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .. import _validate as V
from .engines import solved_by_piqp
from ..problem import FinalTolerance, Problem
from .options import SolverOptions
from .scales import light_hubs

__all__ = ["Stage", "plan_stages", "auto_mesh", "estimated_lp_seconds", "lp_columns", "ProblemTooLargeError",
           "refuse_hopeless_lps", "AUTO_MESH_ABOVE", "AUTO_MESH_COARSE", "AUTO_TIP_CONTINUATION", "tip_continuation"]

class ProblemTooLargeError(ValueError):
    """The problem's LPs are estimated to take longer than SolverOptions.max_lp_seconds."""


#: Cold HiGHS interior-point LP time [s] at LP_TIME_COLUMNS columns and its growth exponent,
#: measured on the paper case (2 cores, motor bounds at every sub-step): 2.0 s at 3006
#: columns (m = 300), 13.8 s at 10006 (m = 1000), 112 s at 30006 (m = 3000), > 120 s at
#: 100006. From m = 1000 to 3000 the time grew as columns^1.9.
LP_TIME_AT_COLUMNS, LP_TIME_COLUMNS, LP_TIME_EXPONENT = 13.8, 10006, 1.9


def estimated_lp_seconds(problem: Problem, set_points: int | None = None) -> float:
    """Estimated wall time [s] of one cold HiGHS LP (interior point) of `problem` on
    `set_points` intervals (default: its own), from the measured law
    LP_TIME_AT_COLUMNS x (columns / LP_TIME_COLUMNS)^LP_TIME_EXPONENT (sparse form: the
    torques, payload, slacks and every state are columns). An order of magnitude, not a
    promise: it was measured on one arm and one machine."""
    return LP_TIME_AT_COLUMNS * (lp_columns(problem, set_points) / LP_TIME_COLUMNS) ** LP_TIME_EXPONENT


def lp_columns(problem: Problem, set_points: int | None = None, form: str = "sparse") -> int:
    """Columns of the problem's LP on `set_points` intervals (default: its own): torques,
    payload and slacks, and in the sparse form every state."""
    m = problem.set_points if set_points is None else set_points
    n, ns = problem.arm.n_links, problem.arm.n_state
    K = m + 1 if problem.linear_torque else m
    return 2 + n * K + 4 + (ns * m if form == "sparse" else 0)


def refuse_hopeless_lps(problem: Problem, options: SolverOptions, grids: Sequence[int]) -> None:
    """Refuse, before any work, a grid whose single HiGHS LP would outlast max_lp_seconds (a
    user asking for 10^5 set points waited 11 minutes inside the first LP). PIQP's LPs
    (lp_method 'piqp', and 'auto' above AUTO_PIQP_COLUMNS) are not refused: 1.4 s at 10^4
    set points."""
    m = max(grids)  # the problem's own grid (the coarse grids of a mesh come before it)
    by_piqp = solved_by_piqp(options.lp_method, lp_columns(problem, m, options.form))
    if by_piqp or not math.isfinite(options.max_lp_seconds):
        return
    est = estimated_lp_seconds(problem, m)
    if est > options.max_lp_seconds:
        fit = [k for k in (10000, 3000, 1000, 300, 100, 30) if estimated_lp_seconds(problem, k) <= options.max_lp_seconds]
        raise ProblemTooLargeError(
            f"set_points = {m}: one LP is estimated to take {duration(est)} with HiGHS (cold interior point, "
            f"{LP_TIME_AT_COLUMNS:g} s x (columns / {LP_TIME_COLUMNS})^{LP_TIME_EXPONENT:g}, measured on the paper "
            f"case), above max_lp_seconds = {options.max_lp_seconds:g} s, and a solve takes tens to hundreds of "
            f"them; use set_points <= {fit[0] if fit else 30}, or lp_method='auto' (the default) or 'piqp' (PIQP's "
            "LPs measured 1.4 s at 10^4 set points), or max_lp_seconds=inf (CLI: --accept-long) to run it anyway")


def duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.0f} h"


AUTO_MESH_ABOVE = 100  # set points; on the paper arm a coarse start is measured 4x faster from 300 on


AUTO_MESH_COARSE = 30


def auto_mesh(problem: Problem) -> list[int]:
    """The coarse grids (set points, coarse to fine) that `solve` uses with mesh=None.

    A flexible arm's continuation stages take hundreds of iterations; on a coarse grid each
    costs a fraction of a fine one, and the fine grid then starts from the interpolated coarse
    torques (measured with the LP step and its continuation stages, paper arm at m = 300: 34
    iterations on the fine grid, 153 s in all, against no convergence in 200 fine
    iterations). With the proximal step the held-torque optimum moves with the grid and the
    coarse solution is a poor start: at m = 10000 the 300-point stage ran 282 iterations in
    9 min from the 30-point optimum, the payload climbing from 0.2533 to 0.571 kg; at m = 300,
    stopped after 600 s, the solve with this mesh had a verified 0.593131 kg (93 + 319
    iterations), the one without 0.623781 kg (403). Rigid arms and problems with a fixed n_sub
    (whose coarse step would be longer) get none."""
    m = problem.set_points
    if not problem.arm.flexible or problem.n_sub is not None or m <= AUTO_MESH_ABOVE:
        return []
    grids = [AUTO_MESH_COARSE]
    while 10 * grids[-1] < m / 2:
        grids.append(10 * grids[-1])
    return grids


@dataclass(frozen=True)
class Stage:
    """One ILP run of a solve: on set_points intervals, with (None: the problem's own) the
    penalty rho, the path tolerance eps_path [rad], the final-state tolerances, at most
    `modes` modes per flexible link or the tip bound d_max [m] (inf: none); final: the
    problem itself (the last stage, whose result is verified and returned); feasibility: the
    tip-bound check (`plan_stages`): the problem at 0 kg from zero torque, whose solution is not
    carried on, and whose local infeasibility ends the solve."""

    set_points: int
    rho: float | None = None
    eps_path: float | None = None
    final_tolerance: FinalTolerance | None = None
    modes: int | None = None
    d_max: float | None = None
    final: bool = False
    feasibility: bool = False

    @property
    def grid_only(self) -> bool:
        """A coarse-grid stage of the mesh: it changes nothing but the grid."""
        return (not self.final and self.rho is None and self.eps_path is None and self.final_tolerance is None
                and self.modes is None and self.d_max is None and not self.feasibility)

    def problem(self, problem: Problem, payload_max: float | None = None) -> Problem:
        """The stage's problem: the user's, on the stage's grid with its tolerances (and the
        payload bound payload_max [kg], a penalty stage's cap)."""
        if self.final:
            return problem
        changes: dict = {"set_points": self.set_points}
        if payload_max is not None:
            changes["payload_max"] = payload_max
        if self.feasibility:
            changes["payload_max"] = 0.0
        if self.eps_path is not None:
            changes["eps_path"] = self.eps_path
        if self.final_tolerance is not None:
            changes["final_tolerance"] = self.final_tolerance
        if self.modes is not None:
            changes["arm"] = problem.arm.with_modes(lambda n: min(n, self.modes))
        if self.d_max is not None:
            changes["d_max"] = self.d_max if math.isfinite(self.d_max) else None
        return problem.replace(**changes)

    def label(self, index: int, count: int, problem: Problem) -> str:
        """'main' for the final stage, else 'stage k/N (what it changes)' (index from 0)."""
        if self.final:
            return "main"
        if self.feasibility:
            return f"stage {index + 1}/{count} (d_max {problem.d_max:g} m at 0 kg, from rest)"
        notes = []
        if self.rho is not None:
            notes.append(f"rho {self.rho:g}")
        if self.eps_path is not None:
            notes.append(f"path tolerance {self.eps_path:g} rad")
        if self.final_tolerance is not None:
            f = [a / b for a, b in zip(self.final_tolerance.as_tuple(), problem.final_tolerance.as_tuple())
                 if math.isfinite(a) and math.isfinite(b) and b > 0]
            notes.append(f"final tolerances x{max(f):g}" if f else "loose final tolerances")
        if self.modes is not None:
            notes.append(f"{self.modes} mode{'s' if self.modes > 1 else ''} per link")
        if self.d_max is not None:
            notes.append(f"d_max {self.d_max:g} m" if math.isfinite(self.d_max) else "no tip bound")
        if self.set_points != problem.set_points:
            notes.append(f"{self.set_points} set points")
        return f"stage {index + 1}/{count}" + (f" ({', '.join(notes)})" if notes else "")


#: SolverOptions.tip_continuation None on a flexible arm with light hubs, a free path and a
#: tip bound: solved first without the tip bound, then with d_max x 1.4. Measured on the paper
#: case with d_max 0.05 m (smooth / zero start): 0.061874 / 0.061861 kg, verified, in 192 / 196
#: iterations, against 0.061354 / 0.061352 kg in 35 / 46 with the bound from the first
#: iteration (a lower optimum); the best verified payload known there is 0.061981 kg, IPOPT's
#: 0.0618361 (bench/results/peer_dmax.md). By hand from the unconstrained optimum: through
#: 0.1 m 0.061763, through 0.07 m 0.061806, through both 0.061781, straight to 0.05 m 0.061363.
#: d_max 0.02 / 0.01 m end locally infeasible either way (211 / 346 iterations against 41 / 10).
AUTO_TIP_CONTINUATION = (math.inf, 1.4)
#: A plan with tip-bound stages first checks that the bound can be met at all: the problem at
#: 0 kg with the bound from the first iteration, from zero torque (at rest inside the polygon).
#: The tip stages reach the same verdict on an infeasible bound, slowly; measured on the paper
#: case (one thread): d_max 0.02 m locally infeasible in 10 iterations, 6.4 s (least miss
#: 0.018823 rad, IPOPT's 0.0188196) against 333 iterations, 240 s through the stages; 0.01 m
#: in 8, 4.6 s; a feasible 0.05 m converges as before, 245 iterations in all, 84 s.
TIP_FEASIBILITY_CHECK = True


def tip_continuation(problem: Problem, options: SolverOptions) -> tuple:
    """The factors on d_max of the tip-bound stages, loosest first (SolverOptions.tip_continuation;
    None: AUTO_TIP_CONTINUATION on a flexible arm with light hubs and a free path, none on
    others); only factors above 1, and none without a d_max."""
    factors = options.tip_continuation
    if factors is None:
        factors = AUTO_TIP_CONTINUATION if problem.arm.flexible and problem.q_path is None and light_hubs(problem) else ()
    return tuple(f for f in factors if f > 1) if problem.d_max is not None else ()


def plan_stages(problem: Problem, options: SolverOptions) -> list[Stage]:
    """The continuation plan of a solve, in order (each stage starts from the previous one's
    torques and payload):

    1. coarser models (SolverOptions.mode_continuation: fewer modes per link first);
    2. penalty stages (SolverOptions.penalty_continuation: smaller penalties rho first; by
       default only with correction 'lp' or 'none' on a flexible arm with light hubs whose
       final deflections are imposed): the ILP may trade final-state error for payload and
       climb to a heavier payload than it reaches while the end condition binds every step;
    3. given path: the path tolerances of SolverOptions.path_continuation above the
       problem's, loosest first;
    4. flexible arm whose final deflections are imposed: the final-state tolerances x each
       factor of SolverOptions.tolerance_continuation above 1 (default (100, 10) with the 'lp'
       and 'none' corrections, none with the projection): the nonlinearity of the final
       vibration state limits the ILP's steps, and a loose end condition lets it find the
       payload first;
    4b. a tip bound d_max: d_max x each factor of SolverOptions.tip_continuation above 1
       (inf: no tip bound), loosest first (`tip_continuation`); a plan with such stages
       begins with the feasibility check (TIP_FEASIBILITY_CHECK), on the problem's own grid;
    (all on the first grid) then 5. each coarse grid of SolverOptions.mesh (None: `auto_mesh`,
    unless initial_torque is an array) and last the problem itself."""
    # An initial_torque array is a guess on the problem's own grid: no automatic coarse grid
    # before it (it would be refused there for its shape).
    guess_given = not isinstance(options.initial_torque, str)
    mesh = (([] if guess_given else auto_mesh(problem)) if options.mesh is None else options.mesh)
    grids = [V.integer(int(m), "mesh entry", 2) for m in mesh] + [problem.set_points]
    # The continuation stages serve the hypersensitive end state of a flexible arm; along a
    # given path with path_end 'report' the LP imposes none of it.
    end_vibration = problem.arm.flexible and math.isfinite(problem.imposed_final_tolerance[2])
    penalties = options.penalty_continuation
    if penalties is None:
        light = end_vibration and light_hubs(problem) and options.correction != "projection"
        penalties = (0.1, 1.0) if light else ()
    options.check_problem(problem)
    stages = [Stage(grids[0], modes=n) for n in options.mode_continuation]
    stages += [Stage(grids[0], rho=r) for r in penalties if r < options.rho]
    for eps in (options.path_continuation if problem.q_path is not None else ()):
        if eps > problem.eps_path:
            stages.append(Stage(grids[0], eps_path=eps))
    factors = options.tolerance_continuation
    if factors is None:
        factors = () if options.correction == "projection" else (100.0, 10.0)
    base = np.array(problem.final_tolerance.as_tuple())
    for f in (factors if end_vibration else ()):
        if f > 1:
            stages.append(Stage(grids[0], final_tolerance=FinalTolerance(*(f * base))))
    tip = tip_continuation(problem, options)
    if tip and TIP_FEASIBILITY_CHECK:
        stages.insert(0, Stage(problem.set_points, feasibility=True))
    stages += [Stage(grids[0], d_max=f * problem.d_max) for f in tip]
    stages += [Stage(m) for m in grids[:-1]] + [Stage(problem.set_points, final=True)]
    return stages
