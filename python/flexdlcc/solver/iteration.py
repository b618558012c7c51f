"""One ILP run on one grid (docs/method.md §5), as a solver object.

`GridSolver.solve` is the iteration of paper Figure 1 over named steps, as Crocoddyl's
SolverAbstract has them:

- `linearise`: the discrete dynamics about the iterate (C++), unless a rejected step left it;
- `compute_direction`: assemble the subproblem (C++) and solve it: the LP, or the LP plus the
  proximal term (a QP); an LP without solution goes to the recovery policy (`Recovery`);
- `try_step`: roll the step out (the nonlinear discrete map), judge it by the l1 merit
  (`Merit`), correct it when it misses the model (`SolverOptions.correction`);
- `update`: the trust region (`TrustRegion`) from the step's ratio;
- `stopping_criteria`: the stopping tests of an accepted step and, once the payload has
  settled, the first-order optimality test.

Each iteration is recorded (IterationRecord) and passed to the callbacks; the run's outcome
is a Status and the events that explain it (`flexdlcc.status`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from .. import _core
from .engines import LpSolver
from ..problem import Problem
from ..result import IterationRecord, Result
from ..verify import verify
from .corrections import project, second_order_correction, step_rollout
from .merit import Merit
from .options import SolverOptions
from .progress import Progress
from .recovery import Recovery
from .scales import PAYLOAD_CAP_FACTOR, payload_cap, payload_scale
from ..status import Event, Status, render_message
from ..sub_steps import CHECK_EVERY, MEASURED_RULES, OUTGROWN, iterate_error
from .subproblem import (CRITICALITY_FRACTION, STATIONARY_RELATIVE, full_radius_gain, halving_weight, iterate_columns, lp_settings,
                         proximal_cost, proximal_smoothing, proximal_terms, step_cost_paid, takes_proximal_step)
from .trust_region import ACCEPT_RATIO, AT_LIMIT, POOR_RATIO, TrustRegion

__all__ = ["GridSolver", "Iterate", "Direction", "Trial", "RolloutError", "RunEnd", "finish_run",
           "MAX_FALLBACK_VERIFICATIONS"]


class RolloutError(RuntimeError):
    """The nonlinear discrete rollout left the model's domain (diverged)."""


#: The four final-state slacks as events name them (Merit.final_slacks' order).
FINAL_SLACK_NAMES = ("joint position", "joint velocity", "deflection", "deflection rate")
#: Re-simulations spent looking for a verified earlier iterate when the last one fails.
MAX_FALLBACK_VERIFICATIONS = 4
#: A step that moves less than this of its move limits was not cut short by them (the
#: stopping tests: a small step forced by a small trust region is no sign of convergence).
INSIDE_LIMITS = 0.99


class Iterates:
    """What a stop may return: the last accepted iterate of every ILP run (rigid start,
    probes, stages) for an interrupted solve, and the accepted iterates of the final stage that
    meet the discrete final-state tolerances, for the best verified iterate."""

    def __init__(self) -> None:
        self.runs: list[tuple] = []      # (problem, T, mp, Ip, iteration) per run
        self.feasible: list[tuple] = []  # (mp, Ip, T, X, iteration) of the final stage
        self.rigid: dict = {}            # set_points -> (T, mp, Result) of the rigid counterpart

    def start_run(self, problem: Problem, T: np.ndarray, mp: float, Ip: float, iteration: int) -> None:
        self.runs.append((problem, T, mp, Ip, iteration))

    def accept(self, problem: Problem, T: np.ndarray, mp: float, Ip: float, iteration: int) -> None:
        self.runs[-1] = (problem, T, mp, Ip, iteration)


@dataclass
class Iterate:
    """The current trajectory: torques (K, n) [N m], states (m+1, 2 n1), payload [kg] and
    inertia [kg m^2], its merit."""

    T: np.ndarray
    X: np.ndarray
    mp: float
    Ip: float
    merit: float


@dataclass
class Direction:
    """The subproblem's solution: the assembled LP (its column layout), its solution x, the
    engine's answer, the transition recursion (condensed form) and the merit it predicts."""

    lp: _core.LpData
    x: np.ndarray
    solution: Any
    transition: Any
    predicted: float
    proximal_cost: float = 0.0  # 1/2 |step|^2 in the proximal metric at unit weight (mu = 1)

    @property
    def elastic_violation(self) -> float:
        """The largest elastic slack (0 outside elastic mode)."""
        c = self.lp.col_elastic
        return float(self.x[c:c + _core.ELASTIC_COLUMNS].max()) if c >= 0 else 0.0


@dataclass
class Trial:
    """A tried step: the trajectory it leads to (X None: its rollout diverged), its merit and
    max final slack, the predicted and actual gain, the ratio, and whether it is accepted;
    linear_enough: the step's own rollout matched the model (no correction was needed);
    fraction: the share of the subproblem's step it takes (below 1: the line search's)."""

    T: np.ndarray
    X: np.ndarray | None
    mp: float
    Ip: float
    merit: float
    slack: float
    zeta: np.ndarray
    gain_predicted: float
    ratio: float
    accepted: bool
    linear_enough: bool
    rollout_seconds: float = 0.0
    correction_seconds: float = 0.0
    fraction: float = 1.0


class GridSolver:
    """The ILP on one problem (one grid, one stage of a solve).

    problem, options; iterates: the solve's record of iterates (for an interruption and the
    fallback to a verified earlier iterate); first_iteration: the number of iterations before
    this run (its records are numbered on); final_level: this run solves the user's problem
    (its result is verified); elastic_rho: the penalty of the elastic slacks (None: options.rho;
    a penalty-continuation stage keeps the user's). callbacks: called with each IterationRecord
    (after options.callback)."""

    def __init__(self, problem: Problem, options: SolverOptions, *, iterates: Iterates | None = None,
                 first_iteration: int = 0, final_level: bool = False, elastic_rho: float | None = None,
                 callbacks: Sequence[Callable[[IterationRecord], None]] = ()) -> None:
        self.problem, self.opt = problem, options
        self.iterates = Iterates() if iterates is None else iterates
        self.first_iteration, self.final_level = first_iteration, final_level
        self.callbacks = ([options.callback] if options.callback is not None else []) + list(callbacks)
        self.merit = Merit(problem, options)
        self.settings = lp_settings(problem, options)
        # The elastic slacks keep the user's penalty in a penalty-continuation stage: at a small
        # rho the elastic LP would buy payload with motor-bound violations (measured: 6e9 kg).
        # (The merit keeps the stage's rho for both parts: that the nonlinear rollout may break
        # the motor bounds a little at rho 0.1 is what lets those stages climb: 0.166 kg on the
        # paper case, 0.055 kg with the path part at the full penalty.)
        self.settings.rho_elastic = options.rho if elastic_rho is None else elastic_rho
        self.lp_solver = LpSolver(options.lp_method, screen_rows=options.screen_rows)
        # The proximal step: the subproblem pays 1/2 mu dm0 (|(T - T^k) / dT0|^2 (smoothed, see
        # proximal_terms) + ((m_p - m_p^k) / dm0)^2), mu the trust region (Levenberg-Marquardt).
        self.proximal = takes_proximal_step(problem, options)
        self.smoothing = proximal_smoothing(problem, options)
        self.recovery = Recovery(self.settings, options.elastic)
        self.history: list[IterationRecord] = []
        self.trust_region: TrustRegion | None = None
        self.iterate: Iterate | None = None
        self.lin = None                   # the linearisation about the iterate
        self.iterate_breaks_rows = False  # the iterate breaks rows the LP holds (see TrustRegion.update)
        self.check_critical = False       # the last step settled the payload: test first-order optimality
        self.status: Status = Status.MAX_ITERATIONS
        self.outcome: Event | None = None
        self.assembled_at = 0.0                    # when the last subproblem was assembled [s]
        self._progress: Callable[[IterationRecord], None] = lambda record: None
        self._checked = (0.0, 0)  # payload [kg] and iteration of the last discretisation_outgrown check

    # -- set-up --------------------------------------------------------------------------
    def start(self, T: np.ndarray, mp: float, dT: float | None = None, dm: float | None = None,
              Ip: float | None = None) -> Iterate:
        """The iterate from torques T (K, n) [N m] and payload mp [kg] (Ip [kg m^2]: the
        problem's unless it is optimised), and the trust region from the initial move limits
        dT [N m] (None: each motor's stall torque) and dm [kg] (None: the rough capacity)."""
        p, arm = self.problem, self.problem.arm
        if Ip is None or p.inertia_weight is None:  # I_p is a variable only with an inertia weight
            Ip = p.payload_inertia
        dT0 = (p.K1.copy() if dT is None else np.full(arm.n_links, dT)).astype(float)
        dm0 = payload_scale(p) if dm is None else dm
        # inertia move limit: the payload one times the squared reach (same effect on the arm)
        dI0 = dm0 * float(sum(l.length for l in arm.links)) ** 2
        self.trust_region = TrustRegion(dT0, dm0, dI0, proximal=self.proximal, weight=self.opt.proximal_weight,
                                        expand_ratio=self.opt.expand_ratio, min_move_limit=self.opt.min_move_limit)
        try:
            X, values = p.rollout_values(T, mp, Ip)
        except (RuntimeError, ValueError) as exc:
            raise RolloutError(f"the nonlinear rollout of the initial guess failed ({exc}); with scheme "
                               f"{p.scheme_used}, n_sub = {p.n_sub_used} at w_max = {p.w_max:.4g} rad/s the discrete "
                               f"map is likely unstable" + (f": {p.step_warning}" if p.step_warning else "")) from None
        self.iterate = Iterate(T, X, mp, Ip, self.merit.merit(X, T, mp, Ip, values)[0])
        self.iterates.start_run(p, T, mp, Ip, self.first_iteration)
        return self.iterate

    # -- the iteration -------------------------------------------------------------------
    def solve(self, T: np.ndarray, mp: float, dT: float | None = None, dm: float | None = None,
              Ip: float | None = None) -> Result:
        """Run the ILP from torques T [N m] and payload mp [kg] (see `start`) until a stopping
        test, max_iterations, a collapsed trust region or a failed subproblem; the Result of
        the last accepted iterate (verified on the final level)."""
        self.start(T, mp, dT, dm, Ip)
        progress = self._progress = Progress(self.opt.progress, self.problem, self.opt.max_iterations,
                                             self.final_level)
        self.outcome = Event("max_iterations", data={"max_iterations": self.opt.max_iterations})
        t_start = time.perf_counter()
        k = 0
        try:
            for k in range(1, self.opt.max_iterations + 1):
                t_it = time.perf_counter()
                self.linearise()
                t_lin = time.perf_counter()
                tr = self.lin.transition() if self.opt.form == "condensed" else None
                if self.check_critical and self.first_order_optimal(k, tr):
                    break
                direction = self.compute_direction(k, tr)
                t_asm = self.assembled_at
                if direction is None:
                    if self.status is not Status.MAX_ITERATIONS:
                        break
                    continue  # the recovery changed the subproblem: try again
                trial = self.try_step(direction)
                relative = self.trust_region.relative_step(trial.T - self.iterate.T, trial.mp - self.iterate.mp,
                                                           trial.Ip - self.iterate.Ip)
                self.record(k, direction, trial, t_start, (t_lin - t_it, t_asm - t_lin))
                if trial.fraction == 1.0:  # a shorter step of the line search keeps the region
                    self.trust_region.update(trial.ratio, trial.accepted, at_limit=relative > AT_LIMIT,
                                             linear_enough=trial.linear_enough,
                                             iterate_breaks_rows=self.iterate_breaks_rows,
                                             halving_weight=halving_weight(trial.gain_predicted,
                                                                           direction.proximal_cost)
                                             if self.iterate_feasible() else 0.0)
                if not trial.accepted:
                    self.recovery.rejected()
                elif self.accept(k, direction, trial, relative) or self.discretisation_outgrown(k):
                    break
                collapse = self.trust_region.collapsed()
                if collapse is not None:
                    self.status = Status.TRUST_REGION_COLLAPSED
                    self.outcome = Event("trust_region_collapsed", k, collapse)
                    break
        except KeyboardInterrupt:
            self.status = Status.INTERRUPTED
            self.outcome = Event("interrupted_run", k)
        result = self.finish(t_start)
        progress.close(result)
        return result

    def linearise(self) -> None:
        """The linearisation about the iterate (kept after a rejected step: the iterate did not
        change)."""
        if self.lin is not None:
            return
        p, it = self.problem, self.iterate
        self.lin = p.linearise(it.X, it.T, it.mp, it.Ip, self.opt.threads)
        if self.proximal:
            self.iterate_breaks_rows = self.merit.breaks_rows(it.X, it.mp, it.Ip, it.merit)

    def first_order_optimal(self, k: int, tr: Any) -> bool:
        """The payload has settled but the trajectory still moves (the LP's vertex walks along
        a nearly flat optimal face, or the steps creep towards an optimum that is no vertex).
        At a KKT point the LP gains nothing at any move limit, so its gain over the initial
        move limits measures first-order optimality: stop when it is below
        CRITICALITY_FRACTION payload_tol.

        At an iterate that breaks the constraints the merit is rho times the violation, and the
        same gain bounds what any step can still take off it: below CRITICALITY_FRACTION rho
        max(slack_tol, STATIONARY_RELATIVE violation) (a tenth of the tolerance, or 0.1 % of a
        large violation, to first order) the iterate is a stationary point of the violation,
        and the run ends lp_infeasible (event 'locally_infeasible'). Measured
        on the paper case with d_max = 0.02 m: the final joint-position slack creeps to IPOPT's
        smallest 0.0188196 rad (bench/results/peer_dmax.md) while the gain falls from 790 to
        0.002 over 300 iterations; without this test the run went on to max_iterations (2000,
        383 s)."""
        self.check_critical = False
        region = self.trust_region
        gain = full_radius_gain(self.lp_solver, self.problem.arm.core, self.lin, self.settings, tr, region.dT0,
                                region.dm0, region.dI0, self.iterate.merit)
        feasible = self.iterate_feasible()
        it = self.iterate
        if feasible:
            scale = self.opt.payload_tol
        else:  # the violation in units of slack_scale, read off the merit
            violation = (it.mp + self.merit.w_I * it.Ip - it.merit) / self.opt.rho
            scale = self.opt.rho * max(self.opt.slack_tol, STATIONARY_RELATIVE * violation)
        if gain is None or gain > CRITICALITY_FRACTION * scale:
            return False
        data = {"gain": float(gain), "fraction": CRITICALITY_FRACTION}
        if feasible:
            self.status = Status.CONVERGED
            self.outcome = Event("first_order_optimal", k - 1, data)
            return True
        data["threshold"] = float(CRITICALITY_FRACTION * scale / self.opt.rho)
        slack = self.merit.final_slacks(it.X)
        data["slack"] = {nm: float(v) for nm, v in zip(FINAL_SLACK_NAMES, slack) if v > self.opt.slack_tol}
        path = float(self.merit.path_violation(it.X, it.T, it.mp, it.Ip))
        data["path_violation"] = path if path > self.opt.slack_tol else 0.0
        data["payload_mass"] = float(it.mp)
        data["rho"] = float(self.opt.rho)
        self.status = Status.LP_INFEASIBLE
        self.outcome = Event("locally_infeasible", k - 1, data)
        return True

    def compute_direction(self, k: int, tr: Any) -> Direction | None:
        """Assemble the subproblem within the trust region and solve it. None when it has no
        solution: the recovery policy either changed it (try again: status still
        max_iterations) or ended the run (status and outcome set)."""
        region, settings, it = self.trust_region, self.settings, self.iterate
        settings.Delta_T = region.dT
        if self.opt.step_smoothing is not None:
            settings.Delta_jump = self.opt.step_smoothing * region.dT
        settings.Delta_m = region.dm
        settings.Delta_I = region.dI
        lp = _core.assemble_lp(self.problem.arm.core, self.lin, settings, tr)
        self.assembled_at = time.perf_counter()
        try:
            P = None
            if self.proximal:
                P, q = proximal_terms(lp, it.T, it.mp, it.Ip, region.proximal_weights(), self.smoothing)
                sol = self.lp_solver.solve(lp, P, q, reference=iterate_columns(lp, it.T, it.X, it.mp, it.Ip))
            else:
                sol = self.lp_solver.solve(lp)
        except RuntimeError as exc:  # HiGHS refused the LP (e.g. coefficients of 1e75)
            self.status, self.outcome = Status.LP_FAILED, Event("lp_failed", k, {"error": str(exc)})
            return None
        if sol.status == "optimal":
            self.recovery.solved()
            unit_cost = (0.0 if P is None else
                         proximal_cost(P, sol.x, iterate_columns(lp, it.T, it.X, it.mp, it.Ip)) / region.mu)
            # the merit has no step cost
            return Direction(lp, sol.x, sol, tr, -sol.objective + step_cost_paid(lp, sol.x), unit_cost)
        if sol.status == "infeasible":
            groups = [] if self.recovery.settings.elastic else self.lp_solver.diagnose_infeasible(
                lp, move_limits_first=self.recovery.may_widen)
            stop = self.recovery.after_infeasible(k, groups, region)
            if stop is not None:
                self.status, self.outcome = Status.LP_INFEASIBLE, stop
        else:
            stop = self.recovery.after_failure(k, sol.status, region)
            if stop is not None:
                self.status, self.outcome = Status.LP_FAILED, stop
        return None

    def try_step(self, d: Direction) -> Trial:
        """The subproblem's step, judged (`judge`). A proximal step the merit rejects is
        tried again at 1/2, 1/4, ... of its length on its own line x^k + t (x - x^k), up to
        SolverOptions.line_search_halvings times (a backtracking line search): the first
        shorter step the merit accepts is the trial (Trial.fraction), else the rejected step."""
        trial = self.judge(d, d.x, 1.0)
        if trial.accepted or not self.proximal:
            return trial
        it = self.iterate
        x_k = iterate_columns(d.lp, it.T, it.X, it.mp, it.Ip)
        seconds = [trial.rollout_seconds, trial.correction_seconds]
        for halvings in range(1, self.opt.line_search_halvings + 1):
            fraction = 0.5 ** halvings
            shorter = self.judge(d, x_k + fraction * (d.x - x_k), fraction)
            seconds = [seconds[0] + shorter.rollout_seconds, seconds[1] + shorter.correction_seconds]
            if shorter.accepted:
                trial = shorter
                break
        trial.rollout_seconds, trial.correction_seconds = seconds
        return trial

    def judge(self, d: Direction, x: np.ndarray, fraction: float) -> Trial:
        """Roll out the subproblem's columns x (its solution, or the point at `fraction` of
        the way to it) and judge them by the merit against fraction times the predicted gain
        (the model is concave along the line, so its gain there is at least that); a step
        whose rollout gains less than expand_ratio of it is corrected
        (SolverOptions.correction) and the correction kept if it gains more."""
        p, opt, it = self.problem, self.opt, self.iterate
        T_new = d.lp.torques(x)
        mp_new, Ip_new = (max(0.0, v) for v in d.lp.payload(x))
        zeta = x[d.lp.col_zeta:d.lp.col_zeta + 4]
        t_roll = time.perf_counter()
        try:
            T_new, X_new, values = step_rollout(p, T_new, mp_new, Ip_new)
            merit_new, slack_new = self.merit.merit(X_new, T_new, mp_new, Ip_new, values)
        except (RuntimeError, ValueError):  # the step left the model's domain
            X_new, values, merit_new, slack_new = None, None, -math.inf, math.inf
        gain_pred = fraction * (d.predicted - it.merit)
        gain = merit_new - it.merit
        # Merit changes below rho times 1e-8 are LP round-off: HiGHS meets rows to 1e-9, and
        # a torque row met to 1e-9 N m already costs rho 1e-9 / K1 of merit.
        tiny = max(1e-12 * max(1.0, abs(it.merit)), 1e-8 * opt.rho)
        ratio = gain / gain_pred if gain_pred > tiny else (1.0 if gain >= -tiny else -1.0)
        accepted = X_new is not None and (ratio > ACCEPT_RATIO or (gain_pred <= tiny and gain >= -tiny))
        t_soc = time.perf_counter()
        linear_enough = ratio >= opt.expand_ratio  # the rollout of the step itself matches the model
        if X_new is not None and opt.correction == "projection" and ratio < opt.expand_ratio:
            region = self.trust_region
            rolled = (X_new, values) if values is not None else None  # None: the path moved the torques
            proj = project(p, opt, d.transition, self.settings, d.lp, x, (it.T, it.X, it.mp, it.Ip),
                           (region.dT0, region.dm0), self.merit, rolled)
            if proj is not None:
                merit2, slack2 = self.merit.merit(proj.X, proj.T, proj.mp, proj.Ip, proj.values)
                if merit2 - it.merit > max(gain, -tiny):
                    T_new, mp_new, Ip_new, X_new = proj.T, proj.mp, proj.Ip, proj.X
                    merit_new, slack_new = merit2, slack2
                    gain = merit_new - it.merit
                    ratio = gain / gain_pred if gain_pred > tiny else 1.0
                    accepted = ratio > ACCEPT_RATIO or gain_pred <= tiny
        elif X_new is not None and ratio < POOR_RATIO and opt.correction == "lp":
            soc = second_order_correction(p, self.lin, d.transition, self.settings, d.lp, x, X_new,
                                          self.lp_solver, self.merit)
            if soc is not None and soc[3] - it.merit > max(0.1 * gain_pred, gain):
                T_new, mp_new, Ip_new, merit_new, slack_new, X_new, zeta = soc
                gain = merit_new - it.merit
                ratio = gain / gain_pred if gain_pred > tiny else 1.0
                accepted = ratio > ACCEPT_RATIO
        return Trial(T_new, X_new, mp_new, Ip_new, merit_new, slack_new, zeta, gain_pred, float(ratio),
                     bool(accepted), linear_enough, t_soc - t_roll, time.perf_counter() - t_soc, fraction)

    def record(self, k: int, d: Direction, trial: Trial, t_start: float,
               times: tuple[float, float]) -> IterationRecord:
        """The iteration's IterationRecord, to the history and the callbacks."""
        it, region = self.iterate, self.trust_region
        state_change = float(np.abs(trial.X - it.X).max()) if trial.X is not None else math.inf
        rec = IterationRecord(self.first_iteration + k, trial.mp, trial.Ip, float(trial.zeta.max()), it.merit,
                              trial.merit, it.merit + trial.gain_predicted, trial.ratio, trial.accepted,
                              float(region.dT.max()),
                              float(region.dm), d.solution.seconds, d.solution.simplex_iterations, state_change,
                              abs(trial.mp - it.mp), time.perf_counter() - t_start, linearise_seconds=times[0],
                              assemble_seconds=times[1], rollout_seconds=trial.rollout_seconds,
                              correction_seconds=trial.correction_seconds,
                              proximal_weight=region.mu if self.proximal else 0.0, step_fraction=trial.fraction)
        self.history.append(rec)
        self._progress(rec)
        for callback in self.callbacks:
            callback(rec)
        return rec

    def accept(self, k: int, d: Direction, trial: Trial, relative: float) -> bool:
        """Move to the trial's trajectory; True when the run stops there (`stopping_criteria`)."""
        self.recovery.accepted()
        stop = self.stopping_criteria(k, d, trial, relative)
        it = self.iterate = Iterate(trial.T, trial.X, trial.mp, trial.Ip, trial.merit)
        self.lin = None
        self.iterates.accept(self.problem, it.T, it.mp, it.Ip, self.first_iteration + k)
        if self.final_level and self.iterate_feasible():
            self.iterates.feasible.append((it.mp, it.Ip, it.T, it.X, self.first_iteration + k))
        return stop

    def discretisation_outgrown(self, k: int) -> bool:
        """On the user's problem with n_sub measured on a probe (choices 'error', 'both'): whether
        the map's error on the accepted iterate itself, against the continuous model, is above
        sub_steps.OUTGROWN, measured on iterates that meet the rows (candidates for the answer;
        the early ones that do not can be far from any optimum) at a positive payload, each time
        the payload has doubled and every CHECK_EVERY iterations (see there). True ends the run
        as not_verified, and the solve goes on from the iterate on the sub-steps it needs
        (driver._refine_sub_steps)."""
        p, it = self.problem, self.iterate
        if not (self.final_level and self.opt.verify and self.opt.refine_sub_steps > 0
                and p.sub_step_choice.rule in MEASURED_RULES and it.mp > 0 and self.iterate_feasible()):
            return False
        mp_checked, k_checked = self._checked
        if it.mp < 2 * mp_checked and k - k_checked < CHECK_EVERY:
            return False
        self._checked = (it.mp, k)
        error = iterate_error(p, it.X, it.T, it.mp, it.Ip)
        if error is None or error <= OUTGROWN:
            return False
        self.status = Status.NOT_VERIFIED
        self.outcome = Event("discretisation_outgrown", k, {"error": error, "limit": OUTGROWN, "n_sub": p.n_sub_used,
                                                            "payload_mass": float(it.mp)})
        return True

    def iterate_feasible(self) -> bool:
        """The iterate meets every row the merit penalises (`feasible`)."""
        it = self.iterate
        return self.feasible(it.mp, it.Ip, it.merit)

    def feasible(self, mp: float, Ip: float, merit: float) -> bool:
        """A trajectory of payload mp [kg], inertia Ip [kg m^2] and that merit meets every row
        the merit penalises: its merit is its objective, within rho slack_tol."""
        return mp + self.merit.w_I * Ip - merit <= self.opt.rho * self.opt.slack_tol

    def stopping_criteria(self, k: int, d: Direction, trial: Trial, relative: float) -> bool:
        """The stopping tests of an accepted step (eqs. 35-37: final-state slack, state change,
        payload change, and a step the move limits did not cut short; a proximal step is
        always shortened by its weight, so only the first-order test ends it); when they
        fail but the payload has settled, arm the first-order test for the next iteration."""
        opt, it = self.opt, self.iterate
        zeta, elastic = float(trial.zeta.max()), d.elastic_violation
        state_change = float(np.abs(trial.X - it.X).max())
        payload_change = abs(trial.mp - it.mp)
        met = zeta <= opt.slack_tol and trial.slack <= opt.slack_tol
        converged = (not self.proximal and met and state_change <= opt.state_tol and payload_change <= opt.payload_tol
                     and (relative < INSIDE_LIMITS or trial.gain_predicted <= opt.payload_tol * 1e-3))
        # (with the projection only: the other corrections are the baselines and keep their
        # stopping tests; measured with it, three_link_two_modes under "lp" ended not verified
        # at 0.1004 kg where it converges, verified, at 0.1016 kg)
        # (at a trial that breaks the constraints, the same test finds a stationary violation)
        breaks = not self.feasible(trial.mp, trial.Ip, trial.merit)
        self.check_critical = ((opt.correction == "projection" or self.proximal) and not converged
                               and payload_change <= opt.payload_tol
                               and ((met and elastic <= opt.slack_tol) or breaks))
        if not converged:
            return False
        if elastic > opt.slack_tol:
            self.status = Status.LP_INFEASIBLE
            self.outcome = self._elastic_unresolved("converged", "", elastic)
        else:
            self.status, self.outcome = Status.CONVERGED, Event("stopping_tests_met", k)
        return True

    # -- the end -------------------------------------------------------------------------
    def _elastic_unresolved(self, ended: str, ended_message: str, violation: float) -> Event:
        cause = self.recovery.elastic_cause
        return Event("elastic_unresolved", cause.iteration,
                     {"cause": {"kind": cause.kind, "iteration": cause.iteration, "data": cause.data},
                      "ended": ended, "ended_message": ended_message, "violation": float(violation)})

    def finish(self, t_start: float) -> Result:
        """The run's Result: elastic mode judged (a run that ends still breaking the
        constraints is lp_infeasible), then verified (`finish_run`)."""
        it, events = self.iterate, []
        if self.recovery.elastic and self.outcome.kind != "elastic_unresolved" and self.status is not Status.INTERRUPTED:
            violation = (self.merit.path_violation(it.X, it.T, it.mp, it.Ip)
                         if self.status in (Status.MAX_ITERATIONS, Status.TRUST_REGION_COLLAPSED) else 0.0)
            if violation > self.opt.slack_tol:
                self.outcome = self._elastic_unresolved(self.status.value, self.outcome.text(), violation)
                self.status = Status.LP_INFEASIBLE
            elif (self.status in (Status.MAX_ITERATIONS, Status.TRUST_REGION_COLLAPSED, Status.CONVERGED)
                  or self.outcome.kind == "locally_infeasible"):
                events.append(Event("elastic_mode", self.recovery.elastic_cause.iteration))
        groups = self.recovery.elastic_groups if self.outcome.kind == "elastic_unresolved" else self.recovery.groups
        if self.outcome.kind == "locally_infeasible":
            # the families still broken: the final-state rows the slacks name (and those that
            # started elastic mode)
            groups = ["final_" + name.replace(" ", "_") for name in self.outcome.data["slack"]] + (
                list(self.recovery.elastic_groups) if self.recovery.elastic else [])
        final_level = self.final_level and self.status is not Status.INTERRUPTED  # verified by solve()
        end = RunEnd(self.status, [self.outcome] + events, it.T, it.mp, it.Ip, it.X, self.iterates.runs[-1][4],
                     groups, final_level, self.iterates.feasible if final_level else [])
        return finish_run(self.problem, self.opt, end, self.history, t_start)


@dataclass
class RunEnd:
    """How a run ended, as finish_run takes it: the status and the events that say why, the
    iterate it returns (torques T [N m], payload mp [kg] and Ip [kg m^2], states X) and its
    iteration number (returned), the row families to blame (groups), whether this is the
    final level (verified by the continuous model), and the earlier iterates that met the
    discrete final tolerances, (mp, Ip, T, X, iteration), to fall back on."""

    status: Status
    events: list
    T: np.ndarray
    mp: float
    Ip: float
    X: np.ndarray
    returned: int | None
    groups: list = field(default_factory=list)
    final_level: bool = True
    fallbacks: Sequence[tuple] = ()


def finish_run(problem: Problem, opt: SolverOptions, end: RunEnd, history: list, t_start: float) -> Result:
    """The Result of a run that ended as `end` says (history: its IterationRecords; t_start:
    its perf_counter start [s]): verification by the continuous model on the final level and,
    when the last iterate does not verify, the best verified of the earlier iterates that met
    the discrete final-state tolerances (up to MAX_FALLBACK_VERIFICATIONS re-simulations); the
    message rendered from the events."""
    arm, n = problem.arm, problem.arm.n_links
    status, T, mp, Ip, X, returned = end.status, end.T, end.mp, end.Ip, end.X, end.returned
    events, groups, final_level, fallbacks = list(end.events), end.groups, end.final_level, end.fallbacks
    verification = None
    if opt.verify and final_level:
        # The refined-model check is solve()'s, of the result it returns.
        verification = verify(problem, T, mp, Ip, X, rtol=opt.verify_rtol, refined_modes=0)
        if status == Status.CONVERGED and not verification.verified:
            status = Status.NOT_VERIFIED
            events.append(Event("verification_failed", data={"reasons": list(verification.reasons),
                                                               "failed": list(verification.failed)}))
        if not verification.verified:
            tried = 0
            for mp_c, Ip_c, T_c, X_c, it_c in sorted(fallbacks, key=lambda c: -(c[0] + c[1])):
                if tried == MAX_FALLBACK_VERIFICATIONS:
                    break
                if np.array_equal(T_c, T) and mp_c == mp:
                    continue
                tried += 1
                v = verify(problem, T_c, mp_c, Ip_c, X_c, rtol=opt.verify_rtol, refined_modes=0)
                if v.verified:
                    events.append(Event("earlier_iterate_returned", it_c, {
                        "last_payload_mass": float(mp), "reasons": list(verification.reasons),
                        "payload_mass": float(mp_c)}))
                    T, mp, Ip, X, verification, returned = T_c, mp_c, Ip_c, X_c, v, it_c
                    break
    if status not in (Status.CONVERGED, Status.NOT_VERIFIED, Status.LP_INFEASIBLE, Status.LP_FAILED):
        slack = Merit(problem, opt).final_slacks(X)
        if slack.max() > opt.slack_tol:
            events.append(Event("goal_missed", data={
                "slack": {nm: float(v) for nm, v in zip(FINAL_SLACK_NAMES, slack) if v > opt.slack_tol},
                "payload_mass": float(mp)}))
    cap = payload_cap(problem)
    if cap < problem.payload_bound and mp >= (1 - 1e-6) * cap:
        events.append(Event("payload_at_cap", data={"cap": cap, "factor": PAYLOAD_CAP_FACTOR}))
    K1, K2 = problem.K1, problem.K2
    qd = X[:, arm.n_coordinates:arm.n_coordinates + n]
    qd_nodes = qd if problem.linear_torque else qd[:-1]
    bounds = (-K1 - K2 * qd_nodes, K1 - K2 * qd_nodes)
    tip, rigid = arm.tip_paths(X)
    return Result(status=Status(status), message=render_message(events), payload_mass=mp, payload_inertia=Ip,
                  iterations=len(history), history=history, t=problem.t.copy(), states=X, torques=T,
                  torque_bounds=bounds, tip_path=tip, rigid_tip_path=rigid, verification=verification,
                  problem=problem.describe(), solve_seconds=time.perf_counter() - t_start, infeasible_groups=groups,
                  returned_iteration=returned, events=events)
