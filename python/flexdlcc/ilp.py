"""Iterative Linear Programming (paper Figure 1, docs/method.md §5).

Each iteration: linearise the discrete dynamics about the current trajectory (C++), assemble
the LP (C++), solve it (HiGHS), roll out the nonlinear discrete dynamics with the new torques
and payload, accept or reject by an l1 merit function, adapt the move limits. Stop when the
final-state slack, the change of the trajectory and the change of the payload are all small
(the stopping tests, SolverOptions slack_tol, state_tol and payload_tol).
"""
from __future__ import annotations

import contextlib
import logging
import math
import os
import re
import sys
import time
import warnings
from contextvars import ContextVar
from dataclasses import asdict, dataclass, replace
from typing import Any, Callable, Sequence

import numpy as np

from . import _core
from . import _validate as V
from .lp import LpSolver
from .problem import FinalTolerance, Problem
from .result import IterationRecord, Result
from .verify import verify, verify_refined, warn_refined

__all__ = ["SolverOptions", "solve", "initial_torques", "auto_mesh", "RolloutError", "ProblemTooLargeError",
           "estimated_lp_seconds"]


# The stopping tests (paper eqs. 35-37), as the messages name them.
_STOPPING_TESTS = "the stopping tests (final-state slack, state change, payload change)"


class RolloutError(RuntimeError):
    """The nonlinear discrete rollout left the model's domain (diverged)."""


#: The named initial guesses (SolverOptions.initial_torque, .starts).
START_NAMES = ("auto", "zero", "smooth", "path", "rigid", "best", "random")


#: How a step whose rollout misses the linear model is corrected (SolverOptions.correction).
CORRECTIONS = ("projection", "lp", "none")
#: The subproblem of an iteration (SolverOptions.step).
STEPS = ("auto", "lp", "proximal")
#: Default iteration budget per stage: with the projection a solve is one stage, and 2000 is
#: what the five stages of 400 of the other corrections add up to (the paper case converges
#: in 795 with the projection).
MAX_ITERATIONS = {"projection": 2000, "lp": 400, "none": 400}


@dataclass
class SolverOptions:
    """Settings of the ILP iteration.

    form: 'sparse' (states as LP variables) or 'condensed' (transition recursion).
    max_iterations (per stage; None: MAX_ITERATIONS, 2000 with the projection, 400 with the
      other corrections, whose continuation stages add up to the same); the stopping tests: slack_tol e1 (max scaled final-state slack), state_tol e2
    (max change of any state between iterates), payload_tol e3 [kg] (change of the payload).
    rho: penalty per unit of scaled slack (and of scaled nonlinear violation in the merit).
    slack_scale: units of the four slacks (joint position [rad], joint velocity [rad/s],
      deflection [m], deflection rate [m/s]).
    initial_torque: 'auto' (given path: 'path'; free path, flexible arm with light hubs (see
      penalty_continuation): 'smooth', other flexible arms: 'best'; rigid arm: 'zero'),
      'zero', 'smooth' (inverse dynamics of a quintic rest-to-rest joint motion),
      'path' (inverse dynamics of the prescribed path), 'rigid' (solve the rigid counterpart of
      the arm, same task, from zero torque, and start from its torques and 95% of its payload),
      'best' (probe_iterations ILP iterations from each of zero, smooth and rigid, then on
      from the one that reached the best merit), or an
      array (K, n) [N m]; initial_payload [kg] (replaced by the rigid payload for 'rigid').
    torque_move_limit [N m] (default: each motor's stall torque), payload_move_limit [kg]
      (default: a rigid bang-bang estimate of the capacity): initial move limits.
    min_move_limit: relative size at which the trust region counts as collapsed.
    step_smoothing: if given, each LP step's jump between consecutive torque nodes is bounded
      by this fraction of the torque move limit (a trust-region shape; None: off).
    step_cost: the LP pays step_cost x the rough capacity [kg] (`_payload_scale`) for the
      mean torque step over the nodes, per stall torque (the l1 length of the step, scaled),
      so that where the merit is flat it takes the shortest step, not a vertex of the optimal
      face at the move limit; the payload an LP gives up for it is at most 2 n_joints
      step_cost x the rough capacity. Those vertex steps move the states by more than
      state_tol without changing the payload, and the trust region cycles around them
      (accept, double, reject, quarter). Measured: the two-link vertical_gravity arm
      (max_iterations 60 a stage, 300 iterations) reaches 0.0150 kg with 0, 0.0912 kg with
      1e-3, verified; but the paper case ends max_iterations, 0.327 kg, not verified (goal
      missed by 0.012 rad; with 0: converged, verified 0.1928 kg), so it is off by default.
    correction: what is done with an LP step whose rollout gains less than expand_ratio of the
      merit it predicted: 'projection' (default): project it back onto the final state the LP
      predicted, the rows it held active and the rows the rollout breaks, by up to
      projection_passes chord iterations (`flexdlcc.projection`); 'lp': solve the LP again
      aimed at the final state minus the step's final-state error (a step to another vertex,
      not a correction of this one); 'none': judge the step as it is (the paper's ILP).
      Measured on the paper case: at the 0.1928 kg trajectory where the ILP with 'lp' stops
      (converged), an LP step of 1e-3 N m that loses 664 in merit unprojected gains the
      predicted 1.0e-3 kg after five projections (docs/design.md). projection_passes: chord
      passes at most (6: the passes that converge on the paper case take 3 to 6).
    step: the subproblem of an iteration: 'lp' (the paper's: an LP, whose step goes to a vertex
      of the move limits), 'proximal' (a QP, solved by PIQP: the LP's objective less 1/2 mu dm0
      times the squared step, torques in units of the initial move limits dT0, the payload in
      dm0; mu, the proximal weight, is the trust region, x PROXIMAL_INCREASE after a rejected
      step and / PROXIMAL_DECREASE after a good one, the move limits stay at their initial
      size), or 'auto' (default): 'proximal' on a flexible arm with correction 'projection',
      else 'lp'. A flexible arm's optimum is no vertex of the LP (paper case: 43 active rows for
      61 torques and payload), so the LP step reaches it only by shrinking its move limits, and
      its vertex steps chatter the torques and ring the fast modes. Measured on the paper case
      (threads=1, loaded machine): 92 iterations, 41 s to 0.25327 kg, against 744 and 189 s
      with the LP step (749 and 485 s before the projection read its rows off rollout_values);
      from zero torque 202 iterations. A rigid arm's bang-bang optimum is a vertex: its LP step
      converges in 9 iterations on the paper's rigid counterpart, the proximal one in 66.
      proximal_weight: mu at the start (0.01). proximal_time_scale tau [s]: the squared step
      of the torques also counts their second differences between nodes, x (tau / Omega)^4 (a
      step's component at frequency w costs ~1 + (tau w)^4 times its mean square), so that
      the steps are smooth over tau and leave the fast modes alone; None: PROXIMAL_TIME_FRACTION
      (0.19) x the motion time on an arm with light hubs (see penalty_continuation), 0 on others
      (measurements at PROXIMAL_TIME_FRACTION).
    lp_tolerance_fraction: the LP aims at this fraction of the final-state tolerances, leaving
      the rest for the discretisation error that the verification measures.
    mesh: grid sizes to solve on first, coarse to fine (the problem's own set_points last);
      the continuation stages run on the first. None: automatic (`auto_mesh`): a flexible
      arm on more than AUTO_MESH_ABOVE set points (with n_sub chosen automatically) is solved
      on 30 set points first, then on x10 finer grids below half of its own; [] for none.
    path_continuation: given-path mode: path tolerances [rad] solved for first, loosest first
      (those above the problem's eps_path), each from the previous solution; none by default
      (initial_torque 'path' starts on the path; e.g. (0.1, 0.01, 0.001) helps a start that
      is not).
    tolerance_continuation: flexible arms whose final deflections are imposed (not a given
      path with path_end 'report'): factors on the final-state tolerances solved for first,
      loosest first (each stage runs up to max_iterations); None: (100, 10) with correction
      'lp' or 'none', none with 'projection'.
    penalty_continuation: smaller penalties rho solved for before everything else, smallest
      first (each a stage of up to max_iterations); None: with correction 'lp' or 'none',
      (0.1, 1.0) on a flexible arm whose final deflections are imposed, with light hubs (a hub
      inertia below LIGHT_HUB_FRACTION = 0.1 of its link's own inertia about the joint, as the
      paper's massless hubs: fast link-pivoting modes make the end state hypersensitive), else
      none. Both continuations let the uncorrected ILP take larger steps while the end
      condition is loose; with the projection they are not needed and cost: the paper case
      converges to 0.253275 kg without them (795 iterations, 403 s) and had not finished after
      25 min with them; examples/paper_two_link.toml climbs to 0.5 kg in the loose stages and
      ends max_iterations at 0.49 kg, 0.04 rad short of the goal, against converged 0.059705 kg
      without them.
    expand_ratio: step ratio above which a step at the move limit doubles them.
    verify: re-simulate the result with the continuous model (rtol verify_rtol).
    elastic: after an LP that is infeasible beyond its move limits, go on in elastic mode (the
      path constraints penalised at rho, like the merit) instead of stopping; the result is
      'lp_infeasible' unless the ILP gets back to a feasible trajectory.
    substep_points: interior sub-step points per interval (at most, evenly spread) where the
      LP also imposes the motor bounds and the tip polygon (between the grid points the fast
      modes of a light arm ring); None: every interior sub-step of the discrete map; 0: grid
      points only. tip_substep_points: the same for the tip polygon (default 16, not every
      sub-step: 8 rows a point; measured on the paper case with d_max 0.05 m, proximal step:
      with 4 it ended first-order optimal at 0.063451 kg, not verified, the continuous tip
      peaking at 0.05166 m between the points (193 iterations, 78 s); with 16 converged and
      verified, 0.061352 kg, 73 iterations, 41 s).
    lp_method: LP engine: 'auto' (HiGHS: interior point with crossover for an LP without a
      basis to start from, dual simplex from the previous basis otherwise: measured fastest
      of HiGHS's, see bench/RESULTS.md), 'simplex', 'ipm', 'choose', 'pdlp' (HiGHS), or
      'piqp' (PIQP's sparse interior point on every LP); max_lp_seconds [s]: a grid whose
      first LP is estimated (`estimated_lp_seconds`) to take longer than this with a HiGHS
      method is refused before anything is solved, naming the estimate (inf: accept it);
      threads: C++ linearisation threads
      (0: all cores). callback(record) after each iteration.
    progress: the progress display on stderr, one per ILP run (each stage of the solve, the
      rigid counterpart and the probes of an initial guess, the retry without the penalty
      stages), named by its stage, with payload [kg], merit, max slack, trust region and the
      iteration budget (an ETA): None (default): a tqdm bar when stderr is a terminal or in
      Jupyter, else (redirected, CI) plain lines when a run starts and ends and every
      PROGRESS_INTERVAL (15) s in between; True: the bar even where stderr is no terminal;
      False: nothing. The detail goes to the logger 'flexdlcc' whatever the display (the
      library adds no handler but a NullHandler; configure logging to see it): a DEBUG
      record per iteration (every IterationRecord field, the run's name first; the fields
      as a dict in the record's attribute flexdlcc_iteration), INFO when a run starts and
      ends and for the retry, WARNING when the final run ends unconverged or unverified or
      an LP fails.
    starts: several initial guesses (each an initial_torque value: 'zero', 'smooth',
      'rigid', 'best', 'random', 'random:SEED', an array), solved independently; the best
      result is returned (verified first, then converged, then the higher merit on the
      problem) and `Result.starts` lists every start's outcome. The ILP's answer depends on
      its start (paper case: 0.053 kg from zero torque, 0.193 kg from the default start).
      start_workers: processes that solve them (None: one per start up to the number of
      cores; 1: one after another in this process).
    """

    form: str = "sparse"
    max_iterations: int | None = None
    slack_tol: float = 1e-6
    state_tol: float = 1e-4
    payload_tol: float = 1e-4
    rho: float = 1e3
    slack_scale: Sequence[float] = (1.0, 1.0, 1e-3, 1e-2)
    initial_torque: Any = "auto"
    initial_payload: float = 0.0
    torque_move_limit: float | None = None
    payload_move_limit: float | None = None
    min_move_limit: float = 1e-7
    step_smoothing: float | None = None
    step_cost: float = 0.0
    correction: str = "projection"
    step: str = "auto"
    proximal_weight: float = 0.01
    proximal_time_scale: float | None = None
    projection_passes: int = 6
    probe_iterations: int = 20
    expand_ratio: float = 0.75
    path_continuation: Sequence[float] = ()
    penalty_continuation: Sequence[float] | None = None
    tolerance_continuation: Sequence[float] | None = None
    lp_tolerance_fraction: float = 0.5
    mesh: Sequence[int] | None = None
    verify: bool = True
    verify_rtol: float = 1e-9
    substep_points: int | None = None
    tip_substep_points: int = 16
    elastic: bool = True
    lp_method: str = "auto"
    max_lp_seconds: float = 3600.0
    threads: int = 0
    callback: Callable[[IterationRecord], None] | None = None
    progress: bool | None = None
    starts: Sequence[Any] | None = None
    start_workers: int | None = None

    def __post_init__(self) -> None:
        if self.form not in ("sparse", "condensed"):
            raise ValueError(f"form must be 'sparse' or 'condensed', got {self.form!r}")
        if self.max_iterations is None:
            self.max_iterations = MAX_ITERATIONS[self.correction] if self.correction in CORRECTIONS else 400
        self.max_iterations = V.integer(self.max_iterations, "max_iterations", 1)
        if not 0 < self.lp_tolerance_fraction <= 1:
            raise ValueError(f"lp_tolerance_fraction must be in (0, 1], got {self.lp_tolerance_fraction}")
        for k in ("slack_tol", "state_tol", "payload_tol", "rho", "min_move_limit", "verify_rtol"):
            setattr(self, k, V.positive(getattr(self, k), k))
        self.step_cost = V.non_negative(self.step_cost, "step_cost")
        if self.correction not in CORRECTIONS:
            raise ValueError(f"correction must be one of {', '.join(CORRECTIONS)}, got {self.correction!r}")
        self.projection_passes = V.integer(self.projection_passes, "projection_passes", 1, 100)
        if self.step not in STEPS:
            raise ValueError(f"step must be one of {', '.join(STEPS)}, got {self.step!r}")
        self.proximal_weight = V.positive(self.proximal_weight, "proximal_weight")
        if self.proximal_time_scale is not None:
            self.proximal_time_scale = V.non_negative(self.proximal_time_scale, "proximal_time_scale")
        self.slack_scale = tuple(V.array(self.slack_scale, "slack_scale", (4,)).tolist())
        if min(self.slack_scale) <= 0:
            raise ValueError(f"slack_scale must be > 0, got {self.slack_scale}")
        self.initial_payload = V.non_negative(self.initial_payload, "initial_payload")
        if self.torque_move_limit is not None:
            self.torque_move_limit = V.positive(self.torque_move_limit, "torque_move_limit")
        if self.payload_move_limit is not None:
            self.payload_move_limit = V.positive(self.payload_move_limit, "payload_move_limit")
        self.threads = V.integer(self.threads, "threads", 0, 256)
        if not (isinstance(self.max_lp_seconds, (int, float)) and self.max_lp_seconds > 0):
            raise ValueError(f"max_lp_seconds must be > 0 [s] (inf: no limit), got {self.max_lp_seconds!r}")
        if self.penalty_continuation is not None:
            self.penalty_continuation = tuple(V.positive(r, "penalty_continuation entry")
                                              for r in self.penalty_continuation)
        if self.substep_points is not None:
            self.substep_points = V.integer(self.substep_points, "substep_points", 0, 10**6)
        self.tip_substep_points = V.integer(self.tip_substep_points, "tip_substep_points", 0, 10**6)
        if self.starts is not None:
            if isinstance(self.starts, (str, np.ndarray)) or not isinstance(self.starts, Sequence) or not self.starts:
                raise ValueError("starts must be a non-empty list of initial guesses (e.g. ['zero', 'smooth', "
                                 f"'rigid', 'random']), got {self.starts!r}")
            self.starts = list(self.starts)
            for i, how in enumerate(self.starts):
                if isinstance(how, str) and not (how in START_NAMES or re.fullmatch(r"random:\d+", how)):
                    raise ValueError(f"starts[{i}] must be one of {', '.join(START_NAMES)}, 'random:SEED' or an "
                                     f"array (K, n) [N m], got {how!r}")
        if self.start_workers is not None:
            self.start_workers = V.integer(self.start_workers, "start_workers", 1, 256)

    def describe(self) -> dict:
        d = asdict(self)
        d.pop("callback")
        if not isinstance(d["initial_torque"], str):
            d["initial_torque"] = "array"
        if d["starts"] is not None:
            d["starts"] = [_start_label(how) for how in d["starts"]]
        return d


def initial_torques(problem: Problem, how: Any, payload_mass: float = 0.0) -> np.ndarray:
    """Initial torque guess (K, n) [N m]: 'zero'; 'path': the discrete inverse dynamics of
    the flexible arm along the prescribed joint path (`track_path`: the discrete map's joint
    angles hit the path at every grid point); 'smooth': rigid-pose inverse dynamics
    (deflections zero) of a quintic rest-to-rest joint motion from start to goal, at the
    interval midpoints (held torque) or at the nodes (linear torque); or a given array."""
    n, n1, K = problem.arm.n_links, problem.arm.n_coordinates, problem.torque_nodes
    if isinstance(how, str):
        if how == "auto":
            how = "path" if problem.q_path is not None else "zero"
        if how == "zero":
            return np.zeros((K, n))
        if how == "random" or how.startswith("random:"):
            return _random_torques(problem, how)
        t = problem.t
        tt = t if problem.linear_torque else 0.5 * (t[:-1] + t[1:])
        if how == "smooth":
            # Quintic rest-to-rest joint motion from start to goal (zero end speeds and accelerations).
            T = problem.t_final - problem.t_start
            s = (tt - problem.t_start) / T
            dq = problem.q_goal - problem.q_start
            h = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
            hd = (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T
            hdd = (60 * s - 180 * s ** 2 + 120 * s ** 3) / T ** 2
            q = problem.q_start + np.outer(h, dq)
            qd, qdd = np.outer(hd, dq), np.outer(hdd, dq)
        elif how == "path":
            if problem.q_path is None:
                raise ValueError("initial_torque='path' needs a problem with a prescribed path")
            # Joint path derivatives by a cubic spline through the grid points.
            from scipy.interpolate import CubicSpline
            sp = CubicSpline(t, problem.q_path, axis=0, bc_type="clamped")
            q, qd, qdd = sp(tt), sp(tt, 1), sp(tt, 2)
        else:
            raise ValueError(f"initial_torque must be 'auto', 'zero', 'smooth', 'path', 'rigid', 'best', "
                             f"'random' ('random:SEED'), or an array (K, n) [N m], got {how!r}")
        out = np.empty((K, n))
        z, zd, zdd = (np.zeros(n1) for _ in range(3))
        for k in range(K):  # once per solve, not per iteration
            z[:n], zd[:n], zdd[:n] = q[k], qd[k], qdd[k]
            out[k] = problem.arm.inverse_dynamics(z, zd, zdd, payload_mass, problem.payload_inertia)[:n]
        if how == "path":
            out = track_path(problem, out, payload_mass)
        return out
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
        T, _, _, failed = problem.arm.core.track_joint_path(
            problem.scheme_used, problem.n_sub_used, problem.interval, problem.X_initial, problem.q_path,
            T_guess, payload_mass, problem.payload_inertia)
    except (RuntimeError, ValueError) as exc:
        warnings.warn(f"initial_torque='path': the discrete inverse dynamics failed ({exc}); "
                      "starting from the rigid-pose inverse dynamics", RuntimeWarning, stacklevel=3)
        return T_guess
    if failed >= 0:
        warnings.warn(f"initial_torque='path': the path is tracked up to t = {problem.t[failed]:.4g} s only "
                      "(Newton failed there); the rigid-pose inverse dynamics from there on",
                      RuntimeWarning, stacklevel=3)
    return np.asarray(T)


def _payload_scale(problem: Problem) -> float:
    """Rough capacity [kg]: per joint, the rigid bang-bang payload of its reach."""
    L = np.array([l.length for l in problem.arm.links])
    reach = np.cumsum(L[::-1])[::-1]
    dq = np.maximum(np.abs(problem.q_goal - problem.q_start), 0.1)
    T = problem.t_final - problem.t_start
    est = problem.K1 * T * T / (4 * dq * reach ** 2)
    return float(max(est.min(), 1e-3))


PAYLOAD_CAP_FACTOR = 1e3


def _payload_cap(problem: Problem) -> float:
    """Upper bound on the LP's payload [kg]: the problem's own bound (payload_max, SLCC), and
    PAYLOAD_CAP_FACTOR x the rigid bang-bang estimate (_payload_scale). The l1 merit penalises
    a bounded violation (the arm cannot miss its goal by more than the whole motion) and
    rewards the payload without bound, so far from feasibility an ILP could otherwise climb to payloads
    no motor moves (measured: 8.6e8 kg on the paper arm with d_max = 0.02 m). A payload_max
    given by the user replaces the factor."""
    if problem.payload_max is not None:
        return float(problem.payload_bound)
    return float(min(problem.payload_bound, PAYLOAD_CAP_FACTOR * _payload_scale(problem)))


class _Evaluator:
    """Nonlinear measures of a trajectory: the l1 merit and its parts."""

    def __init__(self, problem: Problem, opt: SolverOptions) -> None:
        self.p = problem
        self.opt = opt
        n, n1 = problem.arm.n_links, problem.arm.n_coordinates
        self.n, self.n1 = n, n1
        self.tol = opt.lp_tolerance_fraction * problem.tolerance_vector()
        g = np.concatenate([np.zeros(n), np.full(n1 - n, 2), np.ones(n), np.full(n1 - n, 3)]).astype(int)
        self.group = g
        self.scale = np.asarray(opt.slack_scale)[g]
        self.w_I = problem.inertia_weight or 0.0

    def final_slacks(self, X: np.ndarray) -> np.ndarray:
        """The four scaled slacks the final state needs (zeta of the LP)."""
        e = np.maximum(np.abs(X[-1] - self.p.X_final) - self.tol, 0.0) / self.scale
        return np.array([e[self.group == k].max() if np.any(self.group == k) else 0.0 for k in range(4)])

    def substep_points(self, points: int) -> np.ndarray:
        """Interior sub-step indices k (1..n_sub-1) of each interval where the LP imposes a
        bound with `points` points per interval (the assembly's evenly spread stride)."""
        S = self.p.n_sub_used - 1
        if points <= 0 or S <= 0:
            return np.zeros(0, dtype=int)
        stride = max(1, (S + points - 1) // points)
        return np.arange(stride, S + 1, stride)

    def substep_states(self, T: np.ndarray, mp: float, Ip: float) -> np.ndarray:
        """States at every sub-step (m n_sub + 1, 2 n1): the same discrete map, one sub-step
        per interval of length Omega / n_sub (torques held, or interpolated at the sub-step
        nodes when linear)."""
        p = self.p
        ns = p.n_sub_used
        if p.linear_torque:
            lam = np.arange(ns) / ns
            Tf = ((1 - lam)[None, :, None] * T[:-1, None, :] + lam[None, :, None] * T[1:, None, :]).reshape(-1, self.n)
            Tf = np.vstack([Tf, T[-1:]])
        else:
            Tf = np.repeat(T, ns, axis=0)
        return p.arm.core.rollout(p.scheme_used, 1, p.interval / ns, p.X_initial, Tf, mp, Ip)

    def path_violation(self, X: np.ndarray, T: np.ndarray, mp: float, Ip: float) -> float:
        """Scaled violation of the LP's hard constraints by the nonlinear trajectory, at the
        grid points and at the sub-step points where the LP imposes the motor bounds and the
        tip polygon (a step whose sub-steps break a bound the LP holds would be accepted and
        then leave the next LP infeasible inside its move limits)."""
        p, n, n1, opt = self.p, self.n, self.n1, self.opt
        v = 0.0
        qd = X[:, n1:n1 + n]
        ns = p.n_sub_used
        k_torque = self.substep_points(ns if opt.substep_points is None else opt.substep_points) if p.torque_limits else []
        k_tip = self.substep_points(opt.tip_substep_points) if p.d_max is not None and n1 > n else []
        Xf = self.substep_states(T, mp, Ip) if len(k_torque) or len(k_tip) else None
        if p.torque_limits:
            if p.linear_torque:
                viol = np.abs(T + p.K2 * qd) - p.K1
            else:
                viol = np.maximum(np.abs(T + p.K2 * qd[:-1]), np.abs(T + p.K2 * qd[1:])) - p.K1
            v_T = float(np.maximum(viol / p.K1, 0.0).max())
            if len(k_torque):
                idx = (np.arange(p.set_points)[:, None] * ns + k_torque[None, :])  # (m, points)
                qd_s = Xf[idx, n1:n1 + n]                                          # (m, points, n)
                if p.linear_torque:
                    lam = (k_torque / ns)[None, :, None]
                    tau = (1 - lam) * T[:-1, None, :] + lam * T[1:, None, :]
                else:
                    tau = T[:, None, :]
                v_T = max(v_T, float(np.maximum((np.abs(tau + p.K2 * qd_s) - p.K1) / p.K1, 0.0).max()))
            v += v_T
        q = X[1:, :n]
        v += float(np.maximum(np.maximum(p.q_lower - q, q - p.q_upper), 0.0).max())
        if np.any(np.isfinite(p.qd_max)):
            v += float(np.maximum(np.abs(qd[1:]) - p.qd_max, 0.0).max())
        if np.any(np.isfinite(p.delta_max)):
            v += float(np.maximum(np.abs(X[1:, n:n1]) - p.delta_max, 0.0).max() / 1e-3)
        if p.d_max is not None and n1 > n:
            Xd = X if not len(k_tip) else np.vstack([X, Xf[(np.arange(p.set_points)[:, None] * ns + k_tip[None, :]).ravel()]])
            tip, rigid = p.arm.tip_paths(Xd)
            d = np.linalg.norm(tip - rigid, axis=1)
            v += float(np.maximum(d - p.d_max, 0.0).max() / p.d_max)
        if p.q_path is not None:
            v += float(np.maximum(np.abs(X[1:, :n] - p.q_path[1:]) - p.eps_path, 0.0).max())
        return v

    def merit(self, X: np.ndarray, T: np.ndarray, mp: float, Ip: float) -> tuple[float, float]:
        slack = self.final_slacks(X)
        # Violations below slack_tol count as met, like the LP's own feasibility tolerance: an
        # active bound that the rollout breaks by 1e-8 would otherwise keep rejecting steps
        # that gain 1e-7 kg until the trust region collapses (given path, paper arm).
        viol = float(slack.sum()) + max(self.path_violation(X, T, mp, Ip) - self.opt.slack_tol, 0.0)
        return mp + self.w_I * Ip - self.opt.rho * viol, float(slack.max())

    def breaks_rows(self, X: np.ndarray, mp: float, Ip: float, merit: float) -> bool:
        """Whether the trajectory whose merit is `merit` breaks the LP's hard rows by more than
        slack_tol: read off the merit (its part beyond the final-state slacks), without the
        sub-step rollout that path_violation makes."""
        slack = float(self.final_slacks(X).sum())
        excess = (mp + self.w_I * Ip - merit) / self.opt.rho - slack
        return excess > 1e-12 * (1.0 + slack)


#: Re-simulations spent looking for a verified earlier iterate when the last one fails.
MAX_FALLBACK_VERIFICATIONS = 4


#: A hub is light below this fraction of its link's own inertia about the joint (mu L^3 / 3).
#: Measured on the paper arm with added rotor inertia: at 0.2 the ILP alone converged to a
#: verified 0.48 kg; at 0.06 and below it stalled at small payloads or lost the end state.
LIGHT_HUB_FRACTION = 0.1


def _light_hubs(problem: Problem) -> bool:
    """Some flexible link's hub inertia is below LIGHT_HUB_FRACTION of the link's own inertia
    about its joint: the arm has fast link-pivoting modes that every torque step rings."""
    return any(l.modes > 0 and l.hub_inertia < LIGHT_HUB_FRACTION * l.mass_per_length * l.length ** 3 / 3
               for l in problem.arm.links)


class _Iterates:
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


class _Interrupted(Exception):
    """Ctrl-C inside a run that cannot return a result of the user's problem itself."""


def _lp_settings(problem: Problem, opt: SolverOptions) -> Any:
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
    s.slack_scale = np.asarray(opt.slack_scale, dtype=float)
    s.rho = opt.rho
    s.optimise_inertia = problem.inertia_weight is not None
    s.w_I = problem.inertia_weight or 0.0
    s.payload_max = _payload_cap(problem)
    if problem.q_path is not None:
        s.q_path = np.ascontiguousarray(problem.q_path.T)
        s.eps_path = problem.eps_path
    s.Delta_T = np.ones(n)
    if opt.step_cost > 0:
        torque_scale = np.where(np.isfinite(problem.K1) & (problem.K1 > 0), problem.K1, 1.0)
        s.step_cost = opt.step_cost * _payload_scale(problem) / (torque_scale * problem.torque_nodes)
    every = problem.n_sub_used  # more than the interior sub-steps: all of them
    s.substep_points = every if opt.substep_points is None else opt.substep_points
    s.tip_substep_points = opt.tip_substep_points
    s.torque_bound_substeps = s.substep_points > 0
    s.tip_bound_substeps = s.tip_substep_points > 0
    return s


_log = logging.getLogger("flexdlcc")
_log.addHandler(logging.NullHandler())  # no output unless the user configures logging

# The name of the ILP run under way, for the progress display and the log: a stage of solve(),
# the rigid counterpart, a probe; in the retry without the penalty stages, a prefix and the
# offset of its iteration numbers (its history is numbered on from the first solve's).
_RUN_LABEL: ContextVar[str] = ContextVar("flexdlcc_run_label", default="main")
_RUN_PREFIX: ContextVar[tuple] = ContextVar("flexdlcc_run_prefix", default=("", 0))


def _in_notebook() -> bool:
    """A Jupyter session (an IPython kernel), as tqdm.autonotebook decides."""
    ipython = sys.modules.get("IPython")
    try:
        shell = ipython.get_ipython() if ipython is not None else None
        return shell is not None and "IPKernelApp" in getattr(shell, "config", {})
    except Exception:  # noqa: BLE001 - an unusual shell: no notebook
        return False


def _log_value(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _clock(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.1f} s"
    from tqdm import tqdm
    return tqdm.format_interval(seconds)


PROGRESS_INTERVAL = 15.0  # [s] between two progress lines on a stream that is no terminal


class _Progress:
    """Progress of one ILP run (SolverOptions.progress): a tqdm bar (tqdm.auto: a widget in
    Jupyter) on a terminal; on another stream (a file, a pipe, CI) no animation, whose carriage
    returns would pile up in a log, but plain lines: when the run starts, every
    PROGRESS_INTERVAL seconds (so a redirected run is never silent for long, however fast or slow its
    iterations) and when it ends. Whatever the display: the logger 'flexdlcc' (INFO at the
    start and end of the run, one DEBUG record per iteration, WARNING for a failed end)."""

    @staticmethod
    @contextlib.contextmanager
    def stage(label: str):
        """The runs inside are named `label` (a stage, 'rigid counterpart', a probe)."""
        token = _RUN_LABEL.set(label)
        try:
            yield
        finally:
            _RUN_LABEL.reset(token)

    @staticmethod
    @contextlib.contextmanager
    def retry(prefix: str, offset: int):
        """Runs inside are named prefix + label, their iterations numbered on from offset."""
        token = _RUN_PREFIX.set((prefix, offset))
        try:
            yield
        finally:
            _RUN_PREFIX.reset(token)

    @staticmethod
    def stage_label(stages: list, level: int, problem: Problem) -> str:
        """'main' for the last stage of solve(), else 'stage k/N (what it changes)'."""
        if level == len(stages) - 1:
            return "main"
        s, notes = stages[level], []
        if "_rho" in s:
            notes.append(f"rho {s['_rho']:g}")
        if "eps_path" in s:
            notes.append(f"path tolerance {s['eps_path']:g} rad")
        if "final_tolerance" in s:
            f = [a / b for a, b in zip(s["final_tolerance"].as_tuple(), problem.final_tolerance.as_tuple())
                 if math.isfinite(a) and math.isfinite(b) and b > 0]
            notes.append(f"final tolerances x{max(f):g}" if f else "loose final tolerances")
        if s.get("set_points", problem.set_points) != problem.set_points:
            notes.append(f"{s['set_points']} set points")
        return f"stage {level + 1}/{len(stages)}" + (f" ({', '.join(notes)})" if notes else "")

    @staticmethod
    def display_mode(setting: bool | None) -> str | None:
        """'bar', 'lines' or None (nothing) for SolverOptions.progress."""
        if (setting is not None and not setting) or sys.stderr is None:  # False; or no stderr (pythonw)
            return None
        if setting or _in_notebook():
            return "bar"
        try:
            tty = sys.stderr.isatty()
        except (AttributeError, ValueError):  # not a stream, or a closed one
            tty = False
        return "bar" if tty else "lines"

    @classmethod
    def announce(cls, setting: bool | None, message: str) -> None:
        """An event between runs (the retry): INFO, and a line on the display."""
        _log.info("%s", message)
        mode = cls.display_mode(setting)
        if mode == "bar":
            from tqdm.auto import tqdm
            tqdm.write(f"flexdlcc: {message}", file=sys.stderr)
        elif mode == "lines":
            print(f"flexdlcc: {message}", file=sys.stderr, flush=True)

    def __init__(self, setting: bool | None, problem: Problem, total: int, final_level: bool = False) -> None:
        prefix, self.offset = _RUN_PREFIX.get()
        self.label = prefix + _RUN_LABEL.get()
        self.mode = self.display_mode(setting)
        self.total, self.final_level, self.n = total, final_level, 0
        self.t0 = self.last = time.perf_counter()
        self.bar = None
        what = f"{problem.set_points} set points, up to {total} iterations"
        _log.info("%s: started (%s)", self.label, what)
        if self.mode == "bar":
            from tqdm.auto import tqdm
            # the budget as total gives the ETA (an upper bound: a run may converge earlier)
            self.bar = tqdm(total=total, desc=self.label, unit="it", file=sys.stderr, dynamic_ncols=True,
                            leave=True, mininterval=0.2,
                            bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}{postfix}]")
        elif self.mode == "lines":
            self._line(f"started ({what})")

    def _line(self, text: str) -> None:
        print(f"flexdlcc: {self.label}: {text}", file=sys.stderr, flush=True)

    @staticmethod
    def _trust(r: IterationRecord) -> str:
        """The trust region: the proximal weight of a proximal step, else the move limits."""
        if r.proximal_weight > 0:
            return f"proximal weight {r.proximal_weight:.2g}"
        return f"trust region {r.move_limit_torque:.3g} N m / {r.move_limit_payload:.3g} kg"

    @classmethod
    def _state(cls, r: IterationRecord) -> str:
        return (f"payload {r.payload_mass:.6g} kg, merit {r.merit_new:.6g}, max slack {r.max_slack:.2e}, "
                f"{cls._trust(r)}")

    def __call__(self, r: IterationRecord) -> None:
        self.n += 1
        if _log.isEnabledFor(logging.DEBUG):
            d = asdict(r)
            d["iteration"] += self.offset
            d["phase"] = self.label
            _log.debug("%s: %s", self.label, ", ".join(f"{k}={_log_value(v)}" for k, v in d.items() if k != "phase"),
                       extra={"flexdlcc_iteration": d})
        if self.bar is not None:
            self.bar.set_postfix_str(f"payload {r.payload_mass:.6g} kg, merit {r.merit_new:.4g}, slack "
                                     f"{r.max_slack:.1e}, {self._trust(r)}", refresh=False)
            self.bar.update(1)
        elif self.mode == "lines":
            now = time.perf_counter()
            if now - self.last >= PROGRESS_INTERVAL:
                self.last = now
                spent = now - self.t0
                left = spent / self.n * max(self.total - self.n, 0)
                self._line(f"iteration {self.n}/{self.total} (#{r.iteration + self.offset}), {self._state(r)}, "
                           f"{_clock(spent)} spent, at most {_clock(left)} left")

    def close(self, result: Result) -> None:
        """The run's end: how it ended, on the display and in the log."""
        spent = time.perf_counter() - self.t0
        text = f"ended: {result.status} after {self.n} iterations, payload {result.payload_mass:.6g} kg, {_clock(spent)}"
        if result.verification is not None:
            text += ", verified" if result.verified else ", not verified"
        failed = result.status in ("lp_failed", "not_verified") or (
            self.final_level and result.status not in ("converged", "interrupted"))
        _log.log(logging.WARNING if failed else logging.INFO, "%s: %s: %s", self.label, text, result.message)
        if self.bar is not None:
            self.bar.set_description_str(f"{self.label}: {result.status}", refresh=False)
            self.bar.close()
        elif self.mode == "lines":
            self._line(text)


def solve(problem: Problem, options: SolverOptions | None = None, **kwargs: Any) -> Result:
    """Maximum payload of `problem` by Iterative Linear Programming.

    options: SolverOptions (or its fields as keyword arguments). The solve runs in stages,
    each from the previous one's torques and payload, each for up to max_iterations: in
    given-path mode, first with the path tolerances of options.path_continuation; on a
    flexible arm, with the final-state tolerances multiplied by each factor of
    options.tolerance_continuation (loose first); then on each grid of options.mesh; last,
    the problem itself. Returns a Result (payload [kg], trajectory, history, verification)."""
    if options is None:
        options = SolverOptions(**kwargs)
    elif kwargs:
        raise ValueError("pass either options or keyword arguments, not both")
    if not isinstance(problem, Problem):
        raise ValueError(f"problem must be a flexdlcc.Problem, got {type(problem).__name__}")
    result = _solve_from_starts(problem, options) if options.starts is not None else _solve(problem, options)
    _check_refined(problem, options, result)
    return result


def _check_refined(problem: Problem, options: SolverOptions, result: Result) -> None:
    """The refined-model verification (verify_refined), once, of the result solve() returns:
    not of the candidates it discards (earlier iterates tried when the last does not verify,
    the run that a retry or another start beats)."""
    v = result.verification
    if options.verify and v is not None:
        v.refined = verify_refined(problem, result.torques, result.payload_mass, result.payload_inertia,
                                   rtol=options.verify_rtol)
        warn_refined(v.refined)


def _solve(problem: Problem, options: SolverOptions) -> Result:
    """solve() without the refined-model check: the stages, coarse grids and the retry."""
    mesh = auto_mesh(problem) if options.mesh is None else options.mesh
    grids = [V.integer(int(m), "mesh entry", 2) for m in mesh] + [problem.set_points]
    _refuse_hopeless_lps(problem, options, grids)
    flexible = problem.arm.n_coordinates > problem.arm.n_links
    # The continuation stages below serve the hypersensitive end state of a flexible arm;
    # along a given path with path_end 'report' the LP imposes none of it.
    end_vibration = flexible and math.isfinite(problem.imposed_final_tolerance[2])
    base_tol = np.array(problem.final_tolerance.as_tuple())
    stages: list[dict] = []
    # Given path: tighten the path tolerance step by step (a ringing initial rollout is far
    # from any trajectory within 1e-4 rad of the path).
    for eps in (options.path_continuation if problem.q_path is not None else ()):
        if eps > problem.eps_path:
            stages.append({"set_points": grids[0], "eps_path": eps})
    # Loose final-state tolerances first: the nonlinearity of the final vibration state
    # limits the ILP's steps, and a loose end condition lets it find the payload first.
    factors = options.tolerance_continuation
    if factors is None:
        factors = () if options.correction == "projection" else (100.0, 10.0)
    for f in (factors if end_vibration else ()):
        if f > 1:
            stages.append({"set_points": grids[0], "final_tolerance": FinalTolerance(*(f * base_tol))})
    # A small penalty first: the ILP may then trade final-state error for payload and climb to
    # a heavier payload than it reaches while the end condition binds every step; the stages
    # after it pull the end state back (a penalty continuation, like an infeasible-path method).
    penalties = options.penalty_continuation
    if penalties is None:
        light = end_vibration and _light_hubs(problem) and options.correction != "projection"
        penalties = (0.1, 1.0) if light else ()
    stages[:0] = [{"set_points": grids[0], "_rho": r} for r in penalties if r < options.rho]
    stages += [{"set_points": m} for m in grids]
    t0 = time.perf_counter()
    result = None
    history: list[IterationRecord] = []
    iterates = _Iterates()
    penalty_cap = None
    start_note = ""
    try:
        for level, changes in enumerate(stages):
            last = level == len(stages) - 1
            changes = dict(changes)
            stage_opt = options if "_rho" not in changes else replace(options, rho=changes.pop("_rho"))
            if stage_opt is not options:
                if penalty_cap is None:
                    penalty_cap = _penalty_stage_cap(problem.replace(set_points=grids[0]), options, history, iterates)
                if math.isfinite(penalty_cap):
                    changes["payload_max"] = penalty_cap
            elastic_rho = None if stage_opt is options else options.rho
            prob = problem if last else problem.replace(**changes)

            label = _Progress.stage_label(stages, level, problem)

            def run(T0: np.ndarray, mp0: float, dT: float | None, dm: float | None, Ip0: float | None = None) -> Result:
                with _Progress.stage(label):
                    return _solve_grid(prob, stage_opt, T0, mp0, dT, dm, len(history), last, Ip0, iterates, elastic_rho)

            if result is None:
                dT, dm = options.torque_move_limit, options.payload_move_limit
                try:
                    result = run(*_initial_guess(prob, options, history, iterates), dT, dm)
                except RolloutError as exc:
                    if not (isinstance(options.initial_torque, str) and options.initial_torque == "auto"):
                        raise
                    # The automatic guess diverged (e.g. explicit Euler with n_sub = 1 rings up a
                    # torque step); zero torque keeps the arm at rest, which every map rolls out.
                    start_note = f"; the automatic initial guess diverged ({exc}), so the solve started from zero torque"
                    result = run(initial_torques(prob, "zero"), options.initial_payload, dT, dm)
            else:
                T0 = _interpolate_torques(result, prob)
                mp0, Ip0 = result.payload_mass, result.payload_inertia
                if prob.q_path is not None and prob.set_points != result.t.size - 1:
                    # held coarse torques leave a finer grid's path points: back onto the path
                    T0 = track_path(prob, T0, mp0)
                dT = 0.25 * float(prob.K1.max()) if options.torque_move_limit is None else options.torque_move_limit
                dm = max(0.05 * mp0, 1e-3) if options.payload_move_limit is None else options.payload_move_limit
                result = run(T0, mp0, dT, dm, Ip0)
            for h in result.history:
                h.phase = "main" if last else f"stage {level + 1}/{len(stages)}"
            history.extend(result.history)
            if result.status == "interrupted":  # the best iterate of every run, verified
                raise _Interrupted
            going_on = ("converged", "not_verified", "max_iterations", "trust_region_collapsed")
            if options.elastic:  # the next stage goes on from the least-violating trajectory
                going_on += ("lp_infeasible",)
            if result.status not in going_on and not last:
                break
    except (KeyboardInterrupt, _Interrupted):
        result = _interrupted_result(problem, options, iterates, history)
    result.history = history
    result.iterations = len(history)
    result.message += start_note
    result.solve_seconds = time.perf_counter() - t0
    result.settings = options.describe()
    result.settings["mesh_used"] = list(grids[:-1])  # the coarse grids actually solved on
    if (options.penalty_continuation is None and any(r < options.rho for r in penalties)
            and result.status in ("max_iterations", "trust_region_collapsed", "not_verified", "lp_infeasible")
            and not result.verified):
        result = _retry_without_penalty_stages(problem, options, result)
    return result


def _start_label(how: Any) -> str:
    return how if isinstance(how, str) else f"array {np.shape(how)}"


def _solve_one_start(problem: Problem, options: SolverOptions, how: Any) -> Result:
    """One of the starts: a whole solve from initial_torque = how (in a worker process)."""
    return _solve(problem, replace(options, starts=None, start_workers=None, initial_torque=how))


def _solve_from_starts(problem: Problem, options: SolverOptions) -> Result:
    """SolverOptions.starts: one independent solve per initial guess, the best returned."""
    starts = options.starts
    workers = options.start_workers or min(len(starts), os.cpu_count() or 1)
    t0 = time.perf_counter()
    _Progress.announce(options.progress, f"solving from {len(starts)} starts ({', '.join(map(_start_label, starts))})"
                       f" on {workers} process{'es' if workers > 1 else ''}")
    if workers == 1:
        results = [_solve_one_start(problem, options, how) for how in starts]
    else:
        import concurrent.futures as cf
        # Each start is a whole solve; callbacks and progress bars stay in this process. The
        # platform's start method (fork on Linux: a script needs no __main__ guard there).
        worker_opt = replace(options, callback=None, progress=False)
        with cf.ProcessPoolExecutor(workers) as pool:
            futures = [pool.submit(_solve_one_start, problem, worker_opt, how) for how in starts]
            try:
                results = [f.result() for f in futures]
            except KeyboardInterrupt:
                for f in futures:
                    f.cancel()
                pool.shutdown(wait=False, cancel_futures=True)
                raise
    ev = _Evaluator(problem, options)

    def rank(r: Result) -> tuple:
        merit = ev.merit(r.states, r.torques, r.payload_mass, r.payload_inertia)[0] if r.states.size else -math.inf
        return r.verified, r.converged, merit

    best_i = max(range(len(results)), key=lambda i: rank(results[i]))
    best = results[best_i]
    best.starts = [{"start": _start_label(how), "status": r.status, "verified": r.verified,
                    "payload_mass": r.payload_mass, "iterations": r.iterations,
                    "solve_seconds": r.solve_seconds, "returned": i == best_i, "message": r.message}
                   for i, (how, r) in enumerate(zip(starts, results))]
    others = "; ".join(f"{d['start']}: {d['status']}, {d['payload_mass']:.6g} kg, "
                       f"{'verified' if d['verified'] else 'not verified'}"
                       for d in best.starts if not d["returned"])
    best.message += f" (best of {len(starts)} starts, from {best.starts[best_i]['start']}; {others})"
    best.solve_seconds = time.perf_counter() - t0
    best.settings = options.describe()
    _Progress.announce(options.progress, f"keeping the result from the {best.starts[best_i]['start']} start "
                       f"({best.status}, {best.payload_mass:.6g} kg)")
    return best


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
    m = problem.set_points if set_points is None else set_points
    n, ns = problem.arm.n_links, problem.arm.n_state
    K = m + 1 if problem.linear_torque else m
    columns = 2 + n * K + 4 + ns * m
    return LP_TIME_AT_COLUMNS * (columns / LP_TIME_COLUMNS) ** LP_TIME_EXPONENT


def _refuse_hopeless_lps(problem: Problem, options: SolverOptions, grids: Sequence[int]) -> None:
    """Refuse, before any work, a grid whose single HiGHS LP would outlast max_lp_seconds (a
    user asking for 10^5 set points waited 11 minutes inside the first LP)."""
    if options.lp_method == "piqp" or not math.isfinite(options.max_lp_seconds):
        return
    m = max(grids)  # the problem's own grid (the coarse grids of a mesh come before it)
    est = estimated_lp_seconds(problem, m)
    if est > options.max_lp_seconds:
        fit = [k for k in (10000, 3000, 1000, 300, 100, 30) if estimated_lp_seconds(problem, k) <= options.max_lp_seconds]
        raise ProblemTooLargeError(
            f"set_points = {m}: one LP is estimated to take {_duration(est)} with HiGHS (cold interior point, "
            f"{LP_TIME_AT_COLUMNS:g} s x (columns / {LP_TIME_COLUMNS})^{LP_TIME_EXPONENT:g}, measured on the paper "
            f"case), above max_lp_seconds = {options.max_lp_seconds:g} s, and a solve takes tens to hundreds of "
            f"them; use set_points <= {fit[0] if fit else 30}, or lp_method='piqp' (its LPs measured 1.4 s at "
            "10^4 set points, though the ILP converges less reliably with it), or max_lp_seconds=inf "
            "(CLI: --accept-long) to run it anyway")


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.0f} h"


PENALTY_STAGE_CAP = 2.0


def _penalty_stage_cap(problem: Problem, options: SolverOptions, history: list, iterates: _Iterates) -> float:
    """Payload bound [kg] of the penalty stages: PENALTY_STAGE_CAP x the DLCC of the rigid
    counterpart (inf without motor limits, or if that solve does not converge). At rho = 0.1
    the merit rewards payload far more than it penalises a missed goal (a bounded violation),
    so a stage could climb to payloads that no later stage pulls back (paper arm, d_max =
    0.02 m: 7,000 kg within 34 iterations)."""
    if not problem.torque_limits:
        return math.inf
    _, _, rigid = _rigid_start(problem, options, iterates)
    history.extend(rigid.history)
    if rigid.status == "interrupted":
        raise _Interrupted
    if rigid.status != "converged":
        return math.inf
    return float(min(problem.payload_bound, PENALTY_STAGE_CAP * rigid.payload_mass))


def _retry_without_penalty_stages(problem: Problem, options: SolverOptions, first: Result) -> Result:
    """The default penalty stages can climb to a payload whose end state the later stages
    cannot pull back (paper arm, d_max = 0.05 m: 0.57 kg, 0.042 rad short of the goal after
    1648 iterations). Solve again without them and keep the better of the two results:
    verified first, then converged, then the higher merit. The history holds both runs."""
    said = lambda r: f"{r.status}, {r.payload_mass:.6g} kg, {'verified' if r.verified else 'not verified'}"  # noqa: E731
    offset = len(first.history)
    _Progress.announce(options.progress, f"the solve ended after {offset} iterations ({said(first)}); solving again "
                       f"without the penalty stages (iterations numbered on from {offset + 1})")
    with _Progress.retry("retry without penalty stages: ", offset):
        retry = _solve(problem, replace(options, penalty_continuation=()))
    for h in retry.history:
        h.iteration += offset
        h.phase = "retry: " + h.phase
    if retry.returned_iteration is not None:
        retry.returned_iteration += offset
    ev = _Evaluator(problem, options)

    def rank(r: Result) -> tuple:
        # verified first, then converged, then the merit on the problem itself (rho = options.rho)
        return r.verified, r.converged, ev.merit(r.states, r.torques, r.payload_mass, r.payload_inertia)[0]

    if rank(retry) > rank(first):
        best = retry
        best.message = (f"{retry.message} (solved again without the penalty stages: with them the solve ended "
                        f"{said(first)})")
    else:
        best = first
        best.message = f"{first.message} (a second solve without the penalty stages ended {said(retry)})"
    best.history = first.history + retry.history
    best.iterations = len(best.history)
    best.solve_seconds = first.solve_seconds + retry.solve_seconds
    _Progress.announce(options.progress, f"keeping the {'retry' if best is retry else 'first solve'} ("
                       f"{said(best)}; the {'first solve' if best is retry else 'retry'} ended "
                       f"{said(first if best is retry else retry)})")
    return best


AUTO_MESH_ABOVE = 100  # set points; on the paper arm a coarse start is measured 4x faster from 300 on
AUTO_MESH_COARSE = 30


def auto_mesh(problem: Problem) -> list[int]:
    """The coarse grids (set points, coarse to fine) that `solve` uses with mesh=None.

    A flexible arm's continuation stages take hundreds of iterations; on a coarse grid each
    costs a fraction of a fine one, and the fine grid then starts from the interpolated coarse
    torques (paper arm at m = 300: 34 iterations on the fine grid, 153 s in all, against no
    convergence in 200 fine iterations). Rigid arms and problems with a fixed n_sub (whose
    coarse step would be longer) get none."""
    m = problem.set_points
    flexible = problem.arm.n_coordinates > problem.arm.n_links
    if not flexible or problem.n_sub is not None or m <= AUTO_MESH_ABOVE:
        return []
    grids = [AUTO_MESH_COARSE]
    while 10 * grids[-1] < m / 2:
        grids.append(10 * grids[-1])
    return grids


def _initial_guess(prob: Problem, options: SolverOptions, history: list,
                   iterates: _Iterates | None = None) -> tuple[np.ndarray, float]:
    """Torques (K, n) and payload to start the ILP from (SolverOptions.initial_torque)."""
    how = options.initial_torque
    if isinstance(how, str) and how == "auto":
        flexible = prob.arm.n_coordinates > prob.arm.n_links
        how = "path" if prob.q_path is not None else (
            ("smooth" if _light_hubs(prob) else "best") if flexible else "zero")
    if not (isinstance(how, str) and how in ("rigid", "best")):
        return initial_torques(prob, how, options.initial_payload), options.initial_payload
    dT, dm = options.torque_move_limit, options.payload_move_limit
    candidates = [(initial_torques(prob, "zero"), options.initial_payload),
                  (initial_torques(prob, "smooth", options.initial_payload), options.initial_payload)]
    if prob.torque_limits:
        T_r, mp_r, rigid = _rigid_start(prob, options, iterates)
        history.extend(rigid.history)
        if rigid.status == "interrupted":
            raise _Interrupted
        if how == "rigid":
            return T_r, mp_r
        candidates.append((T_r, mp_r))
    # 'best': a short probe ILP from each guess; go on from the best merit reached (the merit
    # of the guesses themselves says little: a guess that stops short of the goal looks
    # better than one that arrives ringing).
    ev = _Evaluator(prob, options)
    core = prob.arm.core
    probe_opt = replace(options, max_iterations=options.probe_iterations, verify=False)
    best = None
    for start, (T_c, mp_c) in zip(("zero", "smooth", "rigid"), candidates):
        try:
            with _Progress.stage(f"probe ({start} start)"):
                r = _solve_grid(prob, probe_opt, T_c, mp_c, dT, dm, 0, False, None, iterates)
        except RolloutError:
            continue
        for h in r.history:
            h.phase = "probe"
        history.extend(r.history)
        if r.status == "interrupted":
            raise _Interrupted
        X = core.rollout(prob.scheme_used, prob.n_sub_used, prob.interval, prob.X_initial, r.torques,
                         r.payload_mass, r.payload_inertia)
        score = ev.merit(X, r.torques, r.payload_mass, r.payload_inertia)[0]
        if best is None or score > best[0]:
            best = (score, r.torques, r.payload_mass)
    if best is None:
        raise RolloutError("the nonlinear rollout of every initial guess failed (zero, smooth, rigid): "
                           "the discrete map is unstable for this arm"
                           + (f"; {prob.step_warning}" if prob.step_warning else ""))
    return best[1], best[2]


def rigid_counterpart(problem: Problem) -> Problem:
    """The same task for the arm with every link rigid (modes = 0) and no deflection
    constraints."""
    from .model import Arm, Link
    arm = problem.arm
    links = [Link(l.length, l.mass_per_length, l.EI, 0, l.hub_mass, l.hub_inertia, 0.0) for l in arm.links]
    kw = {f: getattr(problem, f) for f in problem.__dataclass_fields__}
    kw.update(arm=Arm(links, arm.tip_mass, arm.tip_inertia, arm.gravity), d_max=None, deflection_max=None,
              scheme=None if problem.scheme_used == "rk4" else problem.scheme_used, n_sub=None,
              start=problem.q_start, goal=problem.q_goal)
    kw["name"] = (problem.name or "problem") + " (rigid counterpart)"
    return Problem(**kw)


def _rigid_start(problem: Problem, options: SolverOptions,
                 iterates: _Iterates | None = None) -> tuple[np.ndarray, float, Result]:
    """Initial guess from the rigid counterpart solved from zero torque: its torques, and
    95% of its payload (flexibility costs capacity; the margin keeps the first LP feasible).
    Solved once per grid and solve (the penalty-stage cap and the initial guess both ask);
    a repeated call returns the Result with an empty history (its iterations are counted once)."""
    if iterates is not None and problem.set_points in iterates.rigid:
        T, mp, r = iterates.rigid[problem.set_points]
        return T, mp, replace(r, history=[])
    rigid = rigid_counterpart(problem)
    opt = replace(options, initial_torque="zero", mesh=[], verify=False, callback=options.callback)
    with _Progress.stage("rigid counterpart"):
        r = _solve_grid(rigid, opt, np.zeros((rigid.torque_nodes, rigid.arm.n_links)), options.initial_payload,
                        options.torque_move_limit, options.payload_move_limit, 0, False, None, iterates)
    for h in r.history:
        h.phase = "rigid"
    if r.status != "converged":
        out = np.zeros((problem.torque_nodes, problem.arm.n_links)), options.initial_payload, r
    else:
        T = r.torques
        if rigid.torque_nodes != problem.torque_nodes:
            T = _interpolate_torques(r, problem)
        out = T, 0.95 * r.payload_mass, r
    if iterates is not None and r.status != "interrupted":
        iterates.rigid[problem.set_points] = out
    return out


def _interpolate_torques(coarse: Result, fine: Problem) -> np.ndarray:
    """Coarse torques on a finer grid (mesh refinement): held values at interval midpoints,
    linear values at nodes, interpolated linearly in time."""
    return _torques_on_grid(coarse.t, coarse.torques, fine)


def _torques_on_grid(t: np.ndarray, torques: np.ndarray, fine: Problem) -> np.ndarray:
    """Torques (held on the intervals of grid t, or linear at its nodes) on fine's grid."""
    tc = t if torques.shape[0] == len(t) else 0.5 * (t[:-1] + t[1:])
    tf = fine.t if fine.linear_torque else 0.5 * (fine.t[:-1] + fine.t[1:])
    return np.column_stack([np.interp(tf, tc, torques[:, a]) for a in range(torques.shape[1])])


def _lp_final_state(lp: dict, x: np.ndarray, tr: Any, n_state: int, m: int, n: int) -> np.ndarray:
    """The LP's prediction of X(m+1)."""
    if lp["col_X"] >= 0:
        c = int(lp["col_X"]) + n_state * (m - 1)
        return x[c:c + n_state]
    a = tr.alpha(m)
    T = x[int(lp["col_T"]):int(lp["col_T"]) + a.shape[1]]
    return tr.X0[m] + tr.gamma_m[m] * x[int(lp["col_mp"])] + tr.gamma_I[m] * x[int(lp["col_Ip"])] + a @ T


def _step_cost_paid(lp: dict, x: np.ndarray) -> float:
    """The part of the LP objective that is the cost of the torque step (SolverOptions.step_cost)."""
    c = int(lp["col_step"])
    if c < 0:
        return 0.0
    k = int(lp["n_col"]) - c
    return float(lp["cost"][c:c + k] @ x[c:c + k])


def _second_order_correction(problem, core, lin, tr, settings, lp, x, X_new, lp_solver, evaluator,
                             scheme, n_sub, Omega):
    n, ns, m = problem.arm.n_links, problem.arm.n_state, problem.set_points
    defect = X_new[-1] - _lp_final_state(lp, x, tr, ns, m, n)
    settings.X_final = problem.X_final - defect
    try:
        lp2 = _core.assemble_lp(core, lin, settings, tr)
        sol = lp_solver.solve(lp2)
    finally:
        settings.X_final = problem.X_final
    if sol.status != "optimal":
        return None
    x2 = sol.x
    c_T = lp2["col_T"]
    T2 = x2[c_T:c_T + n * problem.torque_nodes].reshape(problem.torque_nodes, n)
    mp2, Ip2 = max(0.0, float(x2[lp2["col_mp"]])), max(0.0, float(x2[lp2["col_Ip"]]))
    try:
        T2, X2 = _step_rollout(problem, T2, mp2, Ip2)
    except (RuntimeError, ValueError):
        return None
    merit2, slack2 = evaluator.merit(X2, T2, mp2, Ip2)
    return T2, mp2, Ip2, merit2, slack2, X2, x2[lp2["col_zeta"]:lp2["col_zeta"] + 4]


def _project(problem: Problem, opt: SolverOptions, tr: Any, settings: Any, lp: dict, x: np.ndarray,
             iterate: tuple, units: tuple, evaluator: _Evaluator):
    """The LP solution x projected back onto the rows it relies on (`flexdlcc.projection`):
    iterate is (T, X, m_p, I_p); units the initial move limits (N m per joint, kg), which scale
    the corrections and the step they are measured against."""
    import scipy.sparse as sp
    from .projection import project_step
    core, n, m, ns = problem.arm.core, problem.arm.n_links, problem.set_points, problem.arm.n_state
    args = (problem.scheme_used, problem.n_sub_used, problem.interval)
    K = problem.torque_nodes
    c_T, c_mp, c_Ip, c_X = int(lp["col_T"]), int(lp["col_mp"]), int(lp["col_Ip"]), int(lp["col_X"])
    n_col = int(lp["n_col"])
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
        T = v[c_T:c_T + n * K].reshape(K, n)
        return T, max(0.0, float(v[c_mp])), (max(0.0, float(v[c_Ip])) if inertia else iterate[3])

    def evaluate(v: np.ndarray) -> tuple:
        # the rollout and the rows assembled about its values (no derivatives: a fifth of a
        # linearisation's cost; the condensed form expands them by their own recursion)
        T, mp, Ip = unpack(v)
        X, values = core.rollout_values(*args, problem.X_initial, T, mp, Ip)
        return (T, X, mp, Ip), _core.assemble_lp(core, values, settings, values.transition() if tr is not None else None)

    if c_X >= 0:
        J = sp.csr_matrix((np.ones(ns), (np.arange(ns), c_X + ns * (m - 1) + np.arange(ns))), shape=(ns, n_col))
    else:
        J = np.zeros((ns, n_col))
        a = tr.alpha(m)
        J[:, c_T:c_T + a.shape[1]] = a
        J[:, c_mp] = tr.gamma_m[m]
        J[:, c_Ip] = tr.gamma_I[m]
        J = sp.csr_matrix(J)
    proj = project_step(lp, x, columns(*iterate), final_state=_lp_final_state(lp, x, tr, ns, m, n), final_jacobian=J,
                        variable_scale=scale, step_scale=step_scale, state_scale=evaluator.scale, evaluate=evaluate,
                        max_passes=opt.projection_passes, n_states=ns * m if c_X >= 0 else 0)
    if proj is not None and problem.q_path is not None:
        # the path rows are met to first order: grid points just outside the band go back in
        proj.T, proj.X = _step_rollout(problem, proj.T, proj.mp, proj.Ip)
    return proj


#: Fraction of payload_tol below which the LP's gain over the initial move limits counts as
#: first-order optimal. Measured on examples/paper_two_link.toml (projection, no tolerance
#: stages): at 1.0 the run stopped at 0.059477 kg, 2.3e-4 kg below where its steps were still
#: creeping (0.059705 kg): the linear model's gain underestimates the curved path's.
CRITICALITY_FRACTION = 0.1


def _full_radius_gain(lp_solver: LpSolver, core: Any, lin: Any, settings: Any, tr: Any, dT0: np.ndarray,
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
    return -sol.objective + _step_cost_paid(lp, sol.x) - merit


#: Smallest proximal weight mu (SolverOptions.proximal_weight): the subproblem stays a strictly
#: convex QP in the torques.
MIN_PROXIMAL_WEIGHT = 1e-9
#: The proximal weight is the trust region of the proximal step: x PROXIMAL_INCREASE after a
#: rejected step (or a ratio below 0.25), / PROXIMAL_DECREASE after a ratio above expand_ratio.
#: On the paper case an accepted step's ratio is ~1 and a rejected one's projection failed, so
#: the pair sets the share of rejected iterations (log 1.25 / log 2.5 = 1 in 4). Measured there
#: (identity metric, no smoothing): 4 / 2: 472 iterations, 149 rejected; 4 / 1.25: 387, 49
#: rejected; 2 / 1.25: 347, 72 rejected.
PROXIMAL_INCREASE, PROXIMAL_DECREASE = 2.0, 1.25
#: / PROXIMAL_FAST_DECREASE instead after a good step that needed no projection: the linear
#: model holds at this step size without correction, far from where projections fail. Measured
#: (near-vertex optima, where a small mu only slows the approach): the single flexible link of
#: the EI tests from the rigid start took 73 / 86 / 68 iterations (EI 30 / 300 / 3000 N m^2)
#: with 1.25 and 36 / 45 / 31 with 4 (the LP step: 11 / 19 / 11); the paper case is unchanged
#: (87: its steps all need the projection).
PROXIMAL_FAST_DECREASE = 4.0
#: The proximal step's smoothing time tau (SolverOptions.proximal_time_scale) on an arm with
#: light hubs (`_light_hubs`), as a fraction of the motion time. Measured on the paper case
#: (m = 30, the weights written there as alpha I + (1 - alpha) D' D, tau / Omega =
#: (1 / alpha)^(1/4)): iterations to the optimum 347 without smoothing; with first differences
#: D 165 (alpha 0.1), 157 (0.01), 135 (1e-4); with second differences 128 (alpha 0.01: tau =
#: 0.105 s), 97 (alpha 1e-3: tau = 0.187 s). On arms with heavier hubs it costs: the one-link
#: examples/vertical_gravity.toml took 378 iterations with it and 60 without (the LP step:
#: 59), examples/paper_two_link.toml (hub rotors) 302 with it, 390 without (LP step: 464), so
#: those arms get none.
PROXIMAL_TIME_FRACTION = 0.19


def _proximal_step(problem: Problem, opt: SolverOptions) -> bool:
    """SolverOptions.step: 'auto' takes the proximal step on a flexible arm with the projection
    (its optimum is no vertex of the LP) and the LP step otherwise (a rigid arm's bang-bang
    optimum is a vertex; the 'lp' and 'none' corrections are the baselines)."""
    if opt.step != "auto":
        return opt.step == "proximal"
    return opt.correction == "projection" and problem.arm.n_coordinates > problem.arm.n_links


def _proximal_terms(lp: dict, T: np.ndarray, mp: float, Ip: float, weights: tuple, smoothing: float) -> tuple:
    """P and q of the proximal step's term 1/2 u' W^1/2 (I + smoothing D2' D2) W^1/2 u + 1/2 w_m
    (m_p - m_p^k)^2 + 1/2 w_I (I_p - I_p^k)^2 over the LP's columns, u = T - T^k node by node;
    weights: (W per joint [kg per (N m)^2], w_m [1/kg], w_I [kg per (kg m^2)^2]); D2 the second
    difference between consecutive nodes of one joint (smoothing: (tau / Omega)^4): a torque
    step's component at frequency w costs about 1 + (tau w)^4 times its mean square."""
    import scipy.sparse as sp
    n_col, c_T, c_mp, c_Ip = int(lp["n_col"]), int(lp["col_T"]), int(lp["col_mp"]), int(lp["col_Ip"])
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


def _step_rollout(problem: Problem, T: np.ndarray, mp: float, Ip: float) -> tuple[np.ndarray, np.ndarray]:
    """The nonlinear rollout of an LP step (torques, states). Along a given path, grid points
    that the rollout takes out of the band q_path +- eps_path are pulled back to its edge by
    re-solving the torques (`track_joint_path` from the step's torques): the LP meets the path
    rows to first order only, and its vertex steps chatter the torques, so the second-order
    path error would outweigh the payload gained unless the move limit were tiny (paper arm:
    115 rad per (N m)^2; 0.0065 kg after 370 iterations at 4e-5 N m). Points inside the band
    keep their angles, so the step keeps the room the LP found in it."""
    core = problem.arm.core
    args = (problem.scheme_used, problem.n_sub_used, problem.interval, problem.X_initial)
    X = core.rollout(*args, T, mp, Ip)
    if problem.q_path is not None:
        band = problem.eps_path * (1 - 1e-6)  # inside, not on, the edge
        q = X[:, :problem.arm.n_links]
        target = np.clip(q, problem.q_path - band, problem.q_path + band)
        if np.any(target != q):
            T_p, X_p, _, failed = core.track_joint_path(*args, target, T, mp, Ip)
            if failed < 0:
                return np.asarray(T_p), np.asarray(X_p)
    return T, X


def _solve_grid(problem: Problem, opt: SolverOptions, T: np.ndarray, mp: float, dT: float | None,
                dm: float | None, it0: int, final_level: bool, Ip: float | None = None,
                iterates: _Iterates | None = None, elastic_rho: float | None = None) -> Result:
    arm, core = problem.arm, problem.arm.core
    n = arm.n_links
    scheme, n_sub, Omega = problem.scheme_used, problem.n_sub_used, problem.interval
    if Ip is None or problem.inertia_weight is None:  # I_p is a variable only with an inertia weight
        Ip = problem.payload_inertia
    K1 = problem.K1
    dT_vec = (K1.copy() if dT is None else np.full(n, dT)).astype(float)
    dT0 = dT_vec.copy()
    dm = _payload_scale(problem) if dm is None else dm
    dm0 = dm
    # inertia move limit: the payload one times the squared reach (same effect on the arm)
    dI = dm * float(sum(l.length for l in arm.links)) ** 2
    evaluator = _Evaluator(problem, opt)
    settings = _lp_settings(problem, opt)
    # The elastic slacks keep the user's penalty in a penalty-continuation stage: at a small
    # rho the elastic LP would buy payload with motor-bound violations (measured: 6e9 kg).
    # (The merit keeps the stage's rho for both parts: that the nonlinear rollout may break
    # the motor bounds a little at rho 0.1 is what lets those stages climb: 0.166 kg on the
    # paper case, 0.055 kg with the path part at the full penalty.)
    settings.rho_elastic = opt.rho if elastic_rho is None else elastic_rho
    lp_solver = LpSolver(opt.lp_method)

    try:
        X = core.rollout(scheme, n_sub, Omega, problem.X_initial, T, mp, Ip)
    except (RuntimeError, ValueError) as exc:
        raise RolloutError(f"the nonlinear rollout of the initial guess failed ({exc}); with scheme "
                           f"{scheme}, n_sub = {n_sub} at w_max = {problem.w_max:.4g} rad/s the discrete "
                           f"map is likely unstable" + (f": {problem.step_warning}" if problem.step_warning else "")) from None
    merit, max_slack = evaluator.merit(X, T, mp, Ip)
    iterates = _Iterates() if iterates is None else iterates
    iterates.start_run(problem, T, mp, Ip, it0)
    progress = _Progress(opt.progress, problem, opt.max_iterations, final_level)
    history: list[IterationRecord] = []
    status, message, groups = "max_iterations", f"stopped after {opt.max_iterations} iterations without meeting {_STOPPING_TESTS}", []
    t_start = time.perf_counter()
    k = 0
    widen = 0  # trust-region widenings forced by infeasible LPs since the last accepted step
    elastic_from = None  # (iteration, message, groups) of the infeasible LP that started elastic mode
    failed = 0  # HiGHS failures in a row in elastic mode
    check_critical = False  # the last step settled the payload: test first-order optimality
    dI0 = dI
    # The proximal step: the subproblem pays 1/2 mu dm0 (|(T - T^k) / dT0|^2 (smoothed, see
    # _proximal_terms) + ((m_p - m_p^k) / dm0)^2), mu the trust region (Levenberg-Marquardt);
    # the move limits are a safeguard at their initial size while the iterate meets the rows.
    proximal = _proximal_step(problem, opt)
    mu = opt.proximal_weight
    tau = opt.proximal_time_scale
    if tau is None:
        tau = PROXIMAL_TIME_FRACTION * (problem.t_final - problem.t_start) if _light_hubs(problem) else 0.0
    smoothing = (tau / Omega) ** 4
    lin = None  # the linearisation about the iterate
    iterate_breaks_rows = False  # the iterate breaks rows the LP holds (proximal step: see below)
    try:
        for k in range(1, opt.max_iterations + 1):
            t_it = time.perf_counter()
            if lin is None:  # a rejected step leaves the iterate, and its linearisation, as they were
                lin = core.linearise(scheme, n_sub, Omega, X, T, mp, Ip, opt.threads)
                if proximal:
                    iterate_breaks_rows = evaluator.breaks_rows(X, mp, Ip, merit)
            t_lin = time.perf_counter()
            tr = lin.transition() if opt.form == "condensed" else None
            if check_critical:
                # The payload has settled but the trajectory still moves (the LP's vertex walks
                # along a nearly flat optimal face, or the steps creep towards an optimum that is
                # no vertex). At a KKT point the LP gains nothing at any move limit, so its gain
                # over the initial move limits measures first-order optimality.
                check_critical = False
                gain_full = _full_radius_gain(lp_solver, core, lin, settings, tr, dT0, dm0, dI0, merit)
                if gain_full is not None and gain_full <= CRITICALITY_FRACTION * opt.payload_tol:
                    status = "converged"
                    message = (f"first-order optimal after {k - 1} iterations: the LP over the initial move limits "
                               f"gains {gain_full:.2g} <= {CRITICALITY_FRACTION:g} payload_tol")
                    break
            settings.Delta_T = dT_vec
            if opt.step_smoothing is not None:
                settings.Delta_jump = opt.step_smoothing * dT_vec
            settings.Delta_m = dm
            settings.Delta_I = dI
            lp = _core.assemble_lp(core, lin, settings, tr)
            t_asm = time.perf_counter()
            try:
                if proximal:
                    w = mu * dm0  # the weight in units of the capacity
                    P, q = _proximal_terms(lp, T, mp, Ip, (w / dT0 ** 2, w / dm0 ** 2, w / dI0 ** 2), smoothing)
                    sol = lp_solver.solve(lp, P, q)
                else:
                    sol = lp_solver.solve(lp)
            except RuntimeError as exc:  # HiGHS refused the LP (e.g. coefficients of 1e75)
                status, message = "lp_failed", f"iteration {k}: {exc}; the linearised dynamics are out of range"
                break
            if sol.status != "optimal":
                if sol.status == "infeasible":
                    groups = lp_solver.diagnose_infeasible(lp)
                    if "move_limits" in groups and widen < 6:
                        # Infeasible only inside the trust region: widen it and try again.
                        widen += 1
                        dT_vec *= 4.0
                        dm *= 4.0
                        dI *= 4.0
                        groups = []
                        continue
                    blame = ", ".join(groups) if groups else "no single constraint family (a combination)"
                    message = f"the LP of iteration {k} is infeasible; relaxing {blame} alone would make it feasible"
                    if opt.elastic and not settings.elastic:
                        # Elastic mode (Sl1QP): the path constraints become penalised like the
                        # merit, so the ILP goes on towards the least-violating trajectory.
                        settings.elastic = True
                        elastic_from = (k, message, list(groups))
                        status, message = "max_iterations", f"stopped after {opt.max_iterations} iterations without meeting {_STOPPING_TESTS}"
                        continue
                    status = "lp_infeasible"
                else:
                    status, message = "lp_failed", f"HiGHS returned '{sol.status}' at iteration {k}"
                    if opt.elastic and not settings.elastic:
                        # HiGHS fails this way on nearly infeasible, badly scaled LPs
                        # ("excessive dual values"); the elastic LP is always feasible.
                        settings.elastic = True
                        elastic_from = (k, message + " (a nearly infeasible LP)", [])
                        status, message = "max_iterations", f"stopped after {opt.max_iterations} iterations without meeting {_STOPPING_TESTS}"
                        continue
                    if settings.elastic and failed < 6:
                        # Still failing: a smaller step is a better scaled LP.
                        failed += 1
                        dT_vec *= 0.25
                        dm *= 0.25
                        dI *= 0.25
                        status, message = "max_iterations", f"stopped after {opt.max_iterations} iterations without meeting {_STOPPING_TESTS}"
                        continue
                break
            failed = 0
            x = sol.x
            c_T = lp["col_T"]
            T_new = x[c_T:c_T + n * problem.torque_nodes].reshape(problem.torque_nodes, n)
            mp_new = max(0.0, float(x[lp["col_mp"]]))
            Ip_new = max(0.0, float(x[lp["col_Ip"]]))
            zeta = x[lp["col_zeta"]:lp["col_zeta"] + 4]
            ce = int(lp["col_elastic"])
            elastic_max = float(x[ce:ce + _core.ELASTIC_COLUMNS].max()) if ce >= 0 else 0.0
            predicted = -sol.objective + _step_cost_paid(lp, x)  # the merit has no step cost
            t_roll = time.perf_counter()
            try:
                T_new, X_new = _step_rollout(problem, T_new, mp_new, Ip_new)
                merit_new, slack_new = evaluator.merit(X_new, T_new, mp_new, Ip_new)
            except (RuntimeError, ValueError):  # the step left the model's domain
                X_new, merit_new, slack_new = None, -math.inf, math.inf
            gain_pred = predicted - merit
            gain = merit_new - merit
            # Merit changes below rho times 1e-8 are LP round-off: HiGHS meets rows to 1e-9, and
            # a torque row met to 1e-9 N m already costs rho 1e-9 / K1 of merit.
            tiny = max(1e-12 * max(1.0, abs(merit)), 1e-8 * opt.rho)
            ratio = gain / gain_pred if gain_pred > tiny else (1.0 if gain >= -tiny else -1.0)
            accepted = X_new is not None and (ratio > 0.1 or (gain_pred <= tiny and gain >= -tiny))
            t_soc = time.perf_counter()
            linear_enough = ratio >= opt.expand_ratio  # the rollout of the step itself matches the model
            if X_new is not None and opt.correction == "projection" and ratio < opt.expand_ratio:
                proj = _project(problem, opt, tr, settings, lp, x, (T, X, mp, Ip), (dT0, dm0), evaluator)
                if proj is not None:
                    merit2, slack2 = evaluator.merit(proj.X, proj.T, proj.mp, proj.Ip)
                    if merit2 - merit > max(gain, -tiny):
                        T_new, mp_new, Ip_new, X_new = proj.T, proj.mp, proj.Ip, proj.X
                        merit_new, slack_new = merit2, slack2
                        gain = merit_new - merit
                        ratio = gain / gain_pred if gain_pred > tiny else 1.0
                        accepted = ratio > 0.1 or gain_pred <= tiny
            elif X_new is not None and ratio < 0.25 and opt.correction == "lp":
                # Aim the same linear model at X_f minus the final-state defect of the rejected
                # step, so that the nonlinear rollout lands nearer X_f.
                soc = _second_order_correction(problem, core, lin, tr, settings, lp, x, X_new, lp_solver,
                                               evaluator, scheme, n_sub, Omega)
                if soc is not None and soc[3] - merit > max(0.1 * gain_pred, gain):
                    T_new, mp_new, Ip_new, merit_new, slack_new, X_new, zeta = soc
                    gain = merit_new - merit
                    ratio = gain / gain_pred if gain_pred > tiny else 1.0
                    accepted = ratio > 0.1
            state_change = float(np.abs(X_new - X).max()) if X_new is not None else math.inf
            payload_change = abs(mp_new - mp)
            step_T = float((np.abs(T_new - T) / dT_vec).max())
            step_m = max(payload_change / dm, abs(Ip_new - Ip) / dI)
            rec = IterationRecord(it0 + k, mp_new, Ip_new, float(zeta.max()), merit, merit_new, predicted,
                                  float(ratio), bool(accepted), float(dT_vec.max()), float(dm), sol.seconds,
                                  sol.simplex_iterations, state_change, payload_change,
                                  time.perf_counter() - t_start, linearise_seconds=t_lin - t_it,
                                  assemble_seconds=t_asm - t_lin, rollout_seconds=t_soc - t_roll,
                                  correction_seconds=time.perf_counter() - t_soc,
                                  proximal_weight=mu if proximal else 0.0)
            history.append(rec)
            progress(rec)
            if opt.callback is not None:
                opt.callback(rec)
            # Trust region: the move limits, and the proximal step's weight.
            poor = not accepted or ratio < 0.25
            if poor and proximal and not iterate_breaks_rows:
                mu *= PROXIMAL_INCREASE
            elif poor:
                # (with the proximal step too while the iterate breaks rows the subproblem holds,
                # a ringing start's motor bounds: any step must restore them whatever the weight,
                # so the move limits shorten it until the iterate is feasible)
                f = 0.25 if not accepted else 0.5
                dT_vec *= f
                dm *= f
                dI *= f
            elif proximal:
                if ratio > opt.expand_ratio:
                    mu = max(mu / (PROXIMAL_FAST_DECREASE if linear_enough else PROXIMAL_DECREASE),
                             MIN_PROXIMAL_WEIGHT)
                # back towards their initial size
                dT_vec, dm, dI = np.minimum(2 * dT_vec, dT0), min(2 * dm, dm0), min(2 * dI, dI0)
            elif ratio > opt.expand_ratio and max(step_T, step_m) > 0.9:
                dT_vec = np.minimum(dT_vec * 2, 4 * dT0)
                dm = min(dm * 2, 1e3 * dm0)
                dI *= 2
            if accepted:
                widen = 0
                # Eqs. 35-37, and a step that the move limits did not cut short (a small step
                # forced by a small trust region is no sign of convergence; a proximal step is
                # always shortened by its weight, so only the first-order test below ends it).
                converged = (not proximal and zeta.max() <= opt.slack_tol and state_change <= opt.state_tol
                             and payload_change <= opt.payload_tol and slack_new <= opt.slack_tol
                             and (max(step_T, step_m) < 0.99 or gain_pred <= opt.payload_tol * 1e-3))
                # (with the projection only: the other corrections are the baselines and keep
                # their stopping tests; measured with it, three_link_two_modes under "lp" ended
                # not verified at 0.1004 kg where it converges, verified, at 0.1016 kg)
                check_critical = ((opt.correction == "projection" or proximal) and not converged and zeta.max() <= opt.slack_tol
                                  and slack_new <= opt.slack_tol and payload_change <= opt.payload_tol
                                  and elastic_max <= opt.slack_tol)
                X, T, mp, Ip, merit = X_new, T_new, mp_new, Ip_new, merit_new
                lin = None
                iterates.accept(problem, T, mp, Ip, it0 + k)
                if final_level and mp + evaluator.w_I * Ip - merit <= opt.rho * opt.slack_tol:
                    iterates.feasible.append((mp, Ip, T, X, it0 + k))
                if converged and elastic_max > opt.slack_tol:
                    status = "lp_infeasible"
                    message = (elastic_from[1] + f"; elastic mode from there on converged to a trajectory that "
                               f"still breaks them (largest scaled violation {elastic_max:.3g}): no feasible "
                               "trajectory near this one")
                    groups = elastic_from[2]
                    break
                if converged:
                    status, message = "converged", f"{_STOPPING_TESTS} were met after {k} iterations"
                    if elastic_from is not None:
                        message += f" (elastic mode after the infeasible LP of iteration {elastic_from[0]})"
                    break
            weight_grown = proximal and mu * opt.min_move_limit > opt.proximal_weight
            if weight_grown or (dT_vec.max() < opt.min_move_limit * dT0.max() and dm < opt.min_move_limit * dm0):
                status = "trust_region_collapsed"
                shrunk = (f"the proximal weight grew above {1 / opt.min_move_limit:g} times its start" if weight_grown
                          else f"move limits shrank below {opt.min_move_limit:g} of their initial size")
                message = f"{shrunk} at iteration {k}: the linearisation does not predict the nonlinear rollout"
                break
    except KeyboardInterrupt:
        status, message = "interrupted", f"interrupted by the user at iteration {k}; the last accepted iterate is returned"

    if elastic_from is not None and status in ("max_iterations", "trust_region_collapsed"):
        violation = evaluator.path_violation(X, T, mp, Ip)
        if violation > opt.slack_tol:
            message = (elastic_from[1] + f"; elastic mode from there on ended ({status}: {message}) with the "
                       f"constraints still broken (scaled violation {violation:.3g})")
            status, groups = "lp_infeasible", elastic_from[2]
        else:
            message += f" (elastic mode after the infeasible LP of iteration {elastic_from[0]})"
    if status == "interrupted":
        final_level = False  # verified by solve() on the user's problem
    result = _finish(problem, opt, status, message, T, mp, Ip, X, history, groups, t_start,
                     final_level, iterates.runs[-1][4], iterates.feasible if final_level else [])
    progress.close(result)
    return result


def _finish(problem: Problem, opt: SolverOptions, status: str, message: str, T: np.ndarray, mp: float,
            Ip: float, X: np.ndarray, history: list, groups: list, t_start: float, final_level: bool,
            returned: int | None, fallbacks: Sequence[tuple] = ()) -> Result:
    """The Result of a run: verification by the continuous model on the final level and, when
    the last iterate does not verify, the best verified of the earlier iterates that met the
    discrete final-state tolerances (up to MAX_FALLBACK_VERIFICATIONS re-simulations)."""
    arm, n = problem.arm, problem.arm.n_links
    verification = None
    if opt.verify and final_level:
        # The refined-model check is solve()'s, of the result it returns (_check_refined).
        verification = verify(problem, T, mp, Ip, X, rtol=opt.verify_rtol, refined_modes=0)
        if status == "converged" and not verification.verified:
            status = "not_verified"
            message += "; but the continuous re-simulation breaks: " + "; ".join(verification.reasons)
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
                    message += (f"; the last iterate ({mp:.6g} kg) does not verify ("
                                + "; ".join(verification.reasons)
                                + f"), so iterate {it_c} ({mp_c:.6g} kg), the best that does, is returned")
                    T, mp, Ip, X, verification, returned = T_c, mp_c, Ip_c, X_c, v, it_c
                    break
    if status not in ("converged", "not_verified", "lp_infeasible", "lp_failed"):
        slack = _Evaluator(problem, opt).final_slacks(X)
        if slack.max() > opt.slack_tol:
            names = ("joint position", "joint velocity", "deflection", "deflection rate")
            missed = ", ".join(f"{nm} {v:.3g}" for nm, v in zip(names, slack) if v > opt.slack_tol)
            message += (f"; the goal is not reached (final-state slack, in units of slack_scale: {missed}): "
                        f"it may be unreachable in t_final with {mp:.4g} kg, or the ILP stalled short of it "
                        "(another initial_torque or more iterations may get there); flexdlcc.minimum_t_final "
                        "(CLI: --min-t-final) finds the shortest t_final that reaches it with a given payload")
    cap = _payload_cap(problem)
    if cap < problem.payload_bound and mp >= (1 - 1e-6) * cap:
        message += (f"; the payload is at the ILP's cap of {cap:.4g} kg (PAYLOAD_CAP_FACTOR = {PAYLOAD_CAP_FACTOR:g} x "
                    f"a rigid bang-bang estimate): the iterates are far from feasible (a Problem.payload_max replaces "
                    f"the cap if a payload that heavy is meant)")
    K1, K2 = problem.K1, problem.K2
    qd = X[:, arm.n_coordinates:arm.n_coordinates + n]
    qd_nodes = qd if problem.linear_torque else qd[:-1]
    bounds = (-K1 - K2 * qd_nodes, K1 - K2 * qd_nodes)
    tip, rigid = arm.tip_paths(X)
    return Result(status=status, message=message, payload_mass=mp, payload_inertia=Ip, iterations=len(history),
                  history=history, t=problem.t.copy(), states=X, torques=T, torque_bounds=bounds, tip_path=tip,
                  rigid_tip_path=rigid, verification=verification, problem=problem.describe(),
                  solve_seconds=time.perf_counter() - t_start, infeasible_groups=groups,
                  returned_iteration=returned)


def _interrupted_result(problem: Problem, opt: SolverOptions, iterates: _Iterates, history: list) -> Result:
    """Ctrl-C: the best iterate so far, judged by the merit on the user's own problem (the
    last accepted iterate of each run, on the problem's grid), verified, flagged 'interrupted'."""
    t_start = time.perf_counter()
    core, ev = problem.arm.core, _Evaluator(problem, opt)
    best = None
    for prob, T, mp, Ip, it in iterates.runs:
        if T.shape[0] != problem.torque_nodes:
            T = _torques_on_grid(prob.t, T, problem)
        if problem.inertia_weight is None:
            Ip = problem.payload_inertia
        try:
            X = core.rollout(problem.scheme_used, problem.n_sub_used, problem.interval, problem.X_initial,
                             T, mp, Ip)
        except (RuntimeError, ValueError):
            continue
        merit = ev.merit(X, T, mp, Ip)[0]
        if best is None or merit > best[0]:
            best = (merit, T, mp, Ip, X, it)
    if best is None:  # interrupted before any run started: the zero-torque trajectory
        T = np.zeros((problem.torque_nodes, problem.arm.n_links))
        mp, Ip = 0.0, problem.payload_inertia
        X = core.rollout(problem.scheme_used, problem.n_sub_used, problem.interval, problem.X_initial, T, mp, Ip)
        best = (None, T, mp, Ip, X, None)
    _, T, mp, Ip, X, it = best
    where = f"iteration {history[-1].iteration}" if history else "the start"
    chosen = "" if it is None else f"; returned: the best iterate so far (iteration {it}, {mp:.6g} kg)"
    r = _finish(problem, opt, "interrupted", f"interrupted by the user after {where}{chosen}", T, mp, Ip, X,
                history, [], t_start, opt.verify, it)
    return r
