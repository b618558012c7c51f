"""The solver: Iterative Linear Programming with a proximal (QP) step (docs/method.md §5).

Modules, in the order of the algorithm:

- options: SolverOptions, every setting and the measurement behind its default, in groups
  by concern (StoppingOptions, SubproblemOptions, ..., OPTION_GROUPS);
- stages: the continuation plan of a solve (`plan_stages`) and the grids too large to solve;
- guesses: the initial torques, and the moves between grids;
- iteration: one ILP run on one grid (`GridSolver`: linearise, compute_direction, try_step,
  stopping_criteria), and its Result;
- subproblem: the LP's settings and the proximal step's quadratic term;
- engines: the LP/QP engines (HiGHS, PIQP, Clarabel) and the diagnosis of an infeasible LP;
- trust_region, recovery: the step's globalisation and what is done when a subproblem fails;
- merit, corrections, projection: the l1 merit, the corrections of a step, and its
  projection back onto the rows it relies on;
- driver: solve(), the stages one after another, several starts, the retry, Ctrl-C.

How a run ended, the Status enum and the events a Result carries, lives beside the Result
(flexdlcc.status): a saved result reads it back without the solver.
"""
from __future__ import annotations

from typing import Any

from ..problem import Problem
from ..result import Result
from .driver import solve
from .guesses import initial_torques, track_path
from ..problem import rigid_counterpart
from .iteration import GridSolver, RolloutError
from .options import (OPTION_GROUPS, EngineOptions, OutputOptions, SolverOptions, StageOptions, StartOptions,
                      StoppingOptions, SubproblemOptions, TrustRegionOptions, VerificationOptions, solve_arguments)
from .stages import ProblemTooLargeError, Stage, auto_mesh, estimated_lp_seconds, plan_stages
from ..status import EVENT_KINDS, Event, Status
from .trust_region import TrustRegion

__all__ = ["Solver", "SolverOptions", "StoppingOptions", "SubproblemOptions", "EngineOptions", "TrustRegionOptions",
           "StartOptions", "StageOptions", "VerificationOptions", "OutputOptions", "OPTION_GROUPS", "solve",
           "GridSolver", "TrustRegion", "Stage", "plan_stages", "Status", "Event", "EVENT_KINDS", "initial_torques",
           "rigid_counterpart", "track_path", "auto_mesh", "estimated_lp_seconds", "RolloutError",
           "ProblemTooLargeError"]


class Solver:
    """A solve of `problem` with `options` (SolverOptions, or its fields as keyword
    arguments): `stages` is its continuation plan, `solve()` runs it, `grid_solver(stage)`
    gives the ILP run of one stage to step through or inspect."""

    def __init__(self, problem: Problem, options: SolverOptions | None = None, **kwargs: Any) -> None:
        options = solve_arguments(problem, options, kwargs)
        self.problem, self.options = problem, options

    @property
    def stages(self) -> list[Stage]:
        """The ILP runs of `solve()`, in order (`plan_stages`)."""
        return plan_stages(self.problem, self.options)

    def grid_solver(self, stage: Stage | None = None, **kwargs: Any) -> GridSolver:
        """The ILP run of `stage` (default: the final one, the problem itself); kwargs go to
        GridSolver (iterates, first_iteration, final_level, elastic_rho, callbacks)."""
        stage = self.stages[-1] if stage is None else stage
        return GridSolver(stage.problem(self.problem), self.options, **kwargs)

    def solve(self) -> Result:
        """Maximum payload of the problem: every stage, from the initial guess; the Result of
        the last (payload [kg], trajectory, history, events, verification)."""
        return solve(self.problem, self.options)
