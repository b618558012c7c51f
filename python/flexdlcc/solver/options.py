"""SolverOptions: every setting of a solve, validated, with the measurement behind its default.

The settings are grouped by concern, each group a dataclass that checks its own fields and
whose docstring is their manual: StoppingOptions (the stopping tests and the iteration
budget), SubproblemOptions (the LP or QP of an iteration), EngineOptions (what solves it),
TrustRegionOptions (the step's globalisation: move limits, line search, correction),
StartOptions (the initial guesses), StageOptions (the continuation stages and coarse grids),
VerificationOptions (the re-simulation and refinement) and OutputOptions (callback,
progress). SolverOptions holds all of their fields flat, as the keyword arguments of solve(),
the [solver] keys of a problem file and the settings of result.json name them; its
`stopping`, `subproblem`, ... properties give the groups."""
from __future__ import annotations

import re
from dataclasses import asdict, dataclass, fields
from typing import Any, Callable, Sequence

import numpy as np

from .. import _core
from .. import _validate as V
from ..problem import Problem
from ..result import IterationRecord

__all__ = ["SolverOptions", "StoppingOptions", "SubproblemOptions", "EngineOptions", "TrustRegionOptions",
           "StartOptions", "StageOptions", "VerificationOptions", "OutputOptions", "OPTION_GROUPS", "START_NAMES",
           "CORRECTIONS", "STEPS", "MAX_ITERATIONS", "start_label", "solve_arguments"]

#: The named initial guesses (SolverOptions.initial_torque, .starts).
START_NAMES = ("auto", "zero", "smooth", "path", "rigid", "best", "random")


#: How a step whose rollout misses the linear model is corrected (SolverOptions.correction).
CORRECTIONS = ("projection", "lp", "none")


#: Most refinements of SolverOptions.refine_sub_steps (each at least doubles n_sub or the points).
MAX_SUB_STEP_REFINEMENTS = 6
#: Most halvings of SolverOptions.line_search_halvings (a step of 2^-30 of the QP's is none).
MAX_LINE_SEARCH_HALVINGS = 30


#: The subproblem of an iteration (SolverOptions.step).
STEPS = ("auto", "lp", "proximal")


#: Default iteration budget per stage: with the projection a solve is one stage, and 2000 is
#: what the five stages of 400 of the other corrections add up to (the paper case converges
#: in 795 with the projection).
MAX_ITERATIONS = {"projection": 2000, "lp": 400, "none": 400}


@dataclass
class StoppingOptions:
    """The stopping tests of an ILP run (paper eqs. 35-37) and its iteration budget.

    max_iterations (per stage; None: MAX_ITERATIONS, 2000 with the projection, 400 with the
      other corrections, whose continuation stages add up to the same); slack_tol e1 (max
      scaled final-state slack), state_tol e2 (max change of any state between iterates),
      payload_tol e3 [kg] (change of the payload).
    """

    max_iterations: int | None = None
    slack_tol: float = 1e-6
    state_tol: float = 1e-4
    payload_tol: float = 1e-4

    def __post_init__(self) -> None:
        if self.max_iterations is not None:
            self.max_iterations = V.integer(self.max_iterations, "max_iterations", 1)
        for k in ("slack_tol", "state_tol", "payload_tol"):
            setattr(self, k, V.positive(getattr(self, k), k))


@dataclass
class SubproblemOptions:
    """The LP (or QP) of one iteration: its form, its penalties, the rows it imposes, the step.

    form: 'sparse' (states as LP variables) or 'condensed' (transition recursion).
    rho: penalty per unit of scaled slack (and of scaled nonlinear violation in the merit).
    slack_scale: units of the four slacks (joint position [rad], joint velocity [rad/s],
      deflection [m], deflection rate [m/s]).
    lp_tolerance_fraction: the LP aims at this fraction of the final-state tolerances, leaving
      the rest for the discretisation error that the verification measures.
    step_cost: the LP pays step_cost x the rough capacity [kg] (`payload_scale`) for the
      mean torque step over the nodes, per stall torque (the l1 length of the step, scaled),
      so that where the merit is flat it takes the shortest step, not a vertex of the optimal
      face at the move limit; the payload an LP gives up for it is at most 2 n_joints
      step_cost x the rough capacity. Those vertex steps move the states by more than
      state_tol without changing the payload, and the trust region cycles around them
      (accept, double, reject, quarter). Measured: the two-link vertical_gravity arm
      (max_iterations 60 a stage, 300 iterations) reaches 0.0150 kg with 0, 0.0912 kg with
      1e-3, verified; but the paper case ends max_iterations, 0.327 kg, not verified (goal
      missed by 0.012 rad; with 0: converged, verified 0.1928 kg), so it is off by default.
    step: the subproblem of an iteration: 'lp' (the paper's: an LP, whose step goes to a vertex
      of the move limits), 'proximal' (a QP, solved by PIQP: the LP's objective less 1/2 mu dm0
      times the squared step, torques in units of the initial move limits dT0, the payload in
      dm0; mu, the proximal weight, is the trust region, x PROXIMAL_INCREASE after a rejected
      step and / PROXIMAL_DECREASE after a good one, the move limits stay at their initial
      size), or 'auto' (default): 'proximal' on a flexible arm with correction 'projection',
      else 'lp'. A flexible arm's optimum is no vertex of the LP (paper case: 43 active rows for
      61 torques and payload), so the LP step reaches it only by shrinking its move limits, and
      its vertex steps chatter the torques and ring the fast modes. Measured on the paper case
      (bench/results/solver_table.md, threads=1, one solve at a time): 26 iterations, 11 s to
      0.25327 kg, against 171 and 45 s with the LP step (37 and 224 from zero torque; when the
      proximal step came: 92 against 744). A rigid arm's bang-bang optimum is a vertex: its LP step
      converges in 9 iterations on the paper's rigid counterpart, the proximal one in 66.
      proximal_weight: mu at the start (0.01). proximal_time_scale tau [s]: the squared step
      of the torques also counts their second differences between nodes, x (tau / Omega)^4 (a
      step's component at frequency w costs ~1 + (tau w)^4 times its mean square), so that
      the steps are smooth over tau and leave the fast modes alone; None: PROXIMAL_TIME_FRACTION
      (0.19) x the motion time on an arm with light hubs (see penalty_continuation), 0 on others
      (measurements at PROXIMAL_TIME_FRACTION).
      screen_rows: the proximal step's QP carries only the rows near-active at the last QP's
      solution and those its solution breaks, solved again
      (`flexdlcc.solver.engines.PiqpEngine`): the same solution from a few hundred of the 8476
      rows on the paper case, whose QPs then took 1.6 s of a 25 s solve instead of 11.1 s of
      38.5 s (docs/design.md, LP solver).
    substep_points: interior sub-step points per interval (at most, evenly spread) where the
      LP also imposes the motor bounds and the tip polygon (between the grid points the fast
      modes of a light arm ring); None: every interior sub-step of the discrete map; 0: grid
      points only. tip_substep_points: the same for the tip polygon (default 16, not every
      sub-step: 8 rows a point; measured on the paper case with d_max 0.05 m, proximal step:
      with 4 it ended first-order optimal at 0.063451 kg, not verified, the continuous tip
      peaking at 0.05166 m between the points (193 iterations, 78 s); with 16 converged and
      verified, 0.061352 kg, 73 iterations, 41 s).
    elastic: after an LP that is infeasible beyond its move limits, go on in elastic mode (the
      path constraints penalised at rho, like the merit) instead of stopping; the result is
      'lp_infeasible' unless the ILP gets back to a feasible trajectory.
    """

    form: str = "sparse"
    rho: float = 1e3
    slack_scale: Sequence[float] = (1.0, 1.0, 1e-3, 1e-2)
    lp_tolerance_fraction: float = 0.5
    step_cost: float = 0.0
    step: str = "auto"
    proximal_weight: float = 0.01
    proximal_time_scale: float | None = None
    screen_rows: bool = True
    substep_points: int | None = None
    tip_substep_points: int = 16
    elastic: bool = True

    def __post_init__(self) -> None:
        if self.form not in ("sparse", "condensed"):
            raise ValueError(f"form must be 'sparse' or 'condensed', got {self.form!r}")
        if not 0 < self.lp_tolerance_fraction <= 1:
            raise ValueError(f"lp_tolerance_fraction must be in (0, 1], got {self.lp_tolerance_fraction}")
        self.rho = V.positive(self.rho, "rho")
        self.step_cost = V.non_negative(self.step_cost, "step_cost")
        if self.step not in STEPS:
            raise ValueError(f"step must be one of {', '.join(STEPS)}, got {self.step!r}")
        self.proximal_weight = V.positive(self.proximal_weight, "proximal_weight")
        if self.proximal_time_scale is not None:
            self.proximal_time_scale = V.non_negative(self.proximal_time_scale, "proximal_time_scale")
        self.slack_scale = tuple(V.array(self.slack_scale, "slack_scale", (4,)).tolist())
        if min(self.slack_scale) <= 0:
            raise ValueError(f"slack_scale must be > 0, got {self.slack_scale}")
        if self.substep_points is not None:
            self.substep_points = V.integer(self.substep_points, "substep_points", 0, 10**6)
        self.tip_substep_points = V.integer(self.tip_substep_points, "tip_substep_points", 0, 10**6)


@dataclass
class EngineOptions:
    """What solves the subproblem, and how long it may take.

    lp_method: LP engine: 'auto' (up to AUTO_PIQP_COLUMNS = 5000 columns HiGHS: interior
      point with crossover for an LP without a basis to start from, dual simplex from the
      previous basis otherwise: measured fastest of HiGHS's, see bench/RESULTS.md; above it
      PIQP, measured 10x faster at 3000 set points), 'simplex', 'ipm', 'choose', 'pdlp' (HiGHS), or
      'piqp' (PIQP's sparse interior point on every LP); max_lp_seconds [s]: a grid whose
      first LP is estimated (`estimated_lp_seconds`) to take longer than this with HiGHS is
      refused before anything is solved, naming the estimate (inf: accept it); threads: C++
      linearisation threads (0: all cores).
    """

    lp_method: str = "auto"
    max_lp_seconds: float = 3600.0
    threads: int = 0

    def __post_init__(self) -> None:
        self.threads = V.integer(self.threads, "threads", 0, 256)
        if not (isinstance(self.max_lp_seconds, (int, float)) and self.max_lp_seconds > 0):
            raise ValueError(f"max_lp_seconds must be > 0 [s] (inf: no limit), got {self.max_lp_seconds!r}")


@dataclass
class TrustRegionOptions:
    """The step's globalisation: the move limits, the acceptance of a step, the line search
    along a rejected one, and the correction of a step whose rollout misses the linear model.

    torque_move_limit [N m] (default: each motor's stall torque), payload_move_limit [kg]
      (default: a rigid bang-bang estimate of the capacity): initial move limits.
    min_move_limit: relative size at which the trust region counts as collapsed.
    step_smoothing: if given, each LP step's jump between consecutive torque nodes is bounded
      by this fraction of the torque move limit (a trust-region shape; None: off).
    expand_ratio: step ratio above which a step at the move limit doubles them.
    line_search_halvings: a proximal step the merit rejects is tried again at 1/2, 1/4, ...
      of its length, on its own line, this many times at most (rollout, projection and merit
      each; 0: off); a shorter step that is accepted leaves the proximal weight as it is.
      The rejected steps of the paper case are steps whose projection fails where the fast
      mode's phase bends the final state, not steps the weight made too long: doubling the
      weight after each (as a rejection does) took the paper case 72 iterations with 2
      halvings, keeping it 44. Solver table (auto / zero start, iterations) with 0, 2 and 3:
      paper case 65 / 141, 44 / 89, 45 / 63; d_max 0.05 m 144 / 107, 48 / 73, 36 / 52; hubs
      0.01 kg m^2 with d_max 0.05 m 682 / 581, 216 / 165, 203 / 168; given path 58 / 54,
      17 / 14, 17 / 14; every payload the same to 2e-5 kg (docs/design.md).
    correction: what is done with an LP step whose rollout gains less than expand_ratio of the
      merit it predicted: 'projection' (default): project it back onto the final state the LP
      predicted, the rows it held active and the rows the rollout breaks, by up to
      projection_passes chord iterations (`flexdlcc.solver.projection`); 'lp': solve the LP
      again aimed at the final state minus the step's final-state error (a step to another
      vertex, not a correction of this one); 'none': judge the step as it is (the paper's ILP).
      Measured on the paper case: at the 0.1928 kg trajectory where the ILP with 'lp' stops
      (converged), an LP step of 1e-3 N m that loses 664 in merit unprojected gains the
      predicted 1.0e-3 kg after five projections (docs/design.md). projection_passes: chord
      passes at most (6; with the step's own Jacobian and 20 passes allowed, 40 of the 46
      projections that converged along the paper case took at most 6 passes, the others 7 to
      11; 20 passes took it 65 / 133 iterations from the smooth / zero start, 6 took 65 / 141).
    """

    torque_move_limit: float | None = None
    payload_move_limit: float | None = None
    min_move_limit: float = 1e-7
    step_smoothing: float | None = None
    expand_ratio: float = 0.75
    line_search_halvings: int = 3
    correction: str = "projection"
    projection_passes: int = 6

    def __post_init__(self) -> None:
        self.min_move_limit = V.positive(self.min_move_limit, "min_move_limit")
        if self.correction not in CORRECTIONS:
            raise ValueError(f"correction must be one of {', '.join(CORRECTIONS)}, got {self.correction!r}")
        self.projection_passes = V.integer(self.projection_passes, "projection_passes", 1, 100)
        self.line_search_halvings = V.integer(self.line_search_halvings, "line_search_halvings", 0,
                                              MAX_LINE_SEARCH_HALVINGS)
        if self.torque_move_limit is not None:
            self.torque_move_limit = V.positive(self.torque_move_limit, "torque_move_limit")
        if self.payload_move_limit is not None:
            self.payload_move_limit = V.positive(self.payload_move_limit, "payload_move_limit")


@dataclass
class StartOptions:
    """Where the iteration starts: the initial guess, or several solved independently.

    initial_torque: 'auto' (given path: 'path'; free path, flexible arm with light hubs (see
      penalty_continuation): 'smooth'; other arms: 'zero', and on a flexible one a run that
      ends short of an optimum (lp_infeasible, trust_region_collapsed, max_iterations,
      lp_failed) is solved again from 'rigid', the better kept (event retry_from_rigid;
      docs/design.md, Initial guess)),
      'zero', 'smooth' (inverse dynamics of a quintic rest-to-rest joint motion),
      'path' (the torques that carry the prescribed path in continuous time, put on it at the
      grid points; with initial_payload 0, at the path's continuous capacity, which they start
      from: flexdlcc.path_capacity, event path_capacity), 'rigid' (solve the rigid counterpart of
      the arm, same task, from zero torque, and start from its torques and 95% of its payload),
      'best' (probe_iterations ILP iterations from each of zero, smooth and rigid, then on
      from the one that reached the best merit), or an
      array (K, n) [N m]; initial_payload [kg] (replaced by the rigid payload for 'rigid').
    starts: several initial guesses (each an initial_torque value: 'zero', 'smooth',
      'rigid', 'best', 'random', 'random:SEED', an array), solved independently; the best
      result is returned (verified first, then converged, then the higher merit on the
      problem) and `Result.starts` lists every start's outcome. The ILP's answer can depend
      on its start (paper case: 0.253271 kg in 34 iterations from zero torque, 0.253265 kg in
      26 from the default; from the rigid solution the run ends lp_infeasible).
      start_workers: processes that solve them (None: one per start up to the number of
      cores; 1: one after another in this process).
    """

    initial_torque: Any = "auto"
    initial_payload: float = 0.0
    probe_iterations: int = 20
    starts: Sequence[Any] | None = None
    start_workers: int | None = None

    def __post_init__(self) -> None:
        self.initial_payload = V.non_negative(self.initial_payload, "initial_payload")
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


@dataclass
class StageOptions:
    """The ILP runs a solve makes before the problem itself: coarser grids, and continuations
    (loosened paths, tolerances, tip bound, smaller penalties, fewer modes), each stage from
    the previous one's solution.

    mesh: grid sizes to solve on first, coarse to fine (the problem's own set_points last);
      the continuation stages run on the first. None: automatic (`auto_mesh`): a flexible
      arm on more than AUTO_MESH_ABOVE set points (with n_sub chosen automatically) is solved
      on 30 set points first, then on x10 finer grids below half of its own, unless
      initial_torque is an array (a guess on the problem's own grid); [] for none.
    path_continuation: given-path mode: path tolerances [rad] solved for first, loosest first
      (those above the problem's eps_path), each from the previous solution; none by default
      (initial_torque 'path' starts on the path; e.g. (0.1, 0.01, 0.001) helps a start that
      is not).
    tolerance_continuation: flexible arms whose final deflections are imposed (not a given
      path with path_end 'report'): factors on the final-state tolerances solved for first,
      loosest first (each stage runs up to max_iterations); None: (100, 10) with correction
      'lp' or 'none', none with 'projection'.
    tip_continuation: a problem with a tip bound d_max: factors on d_max (>= 1, each above 1 a
      stage; inf: no tip bound) solved for first, loosest first, each stage from the previous
      one's solution;
      None: (inf, 1.4) on a flexible arm with light hubs and a free path
      (stages.AUTO_TIP_CONTINUATION, its measurement), none on others.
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
    mode_continuation: modes per flexible link of coarser models of the same arm solved
      first, fewest first, each from the previous one's torques and payload (a link with
      fewer modes keeps its own); every entry below the arm's most modes per link; () (the
      default): none. Measured on the paper task (docs/validation.md, "Starting from fewer
      modes"): it pays where the extra modes barely move the optimum (a stiff heavy-hub link:
      the same payload); on the paper arm they move it by a fifth or more, the coarse optimum
      breaks the finer model's motor bounds, and the fine stage first has to shed payload
      (hubs 0.01 kg m^2 on 2 modes: 103 iterations from the 1-mode optimum against 77 from
      the default start, the same 0.48894 kg; massless hubs on 2 modes: elastic mode from the
      first iteration, as from the default start).
    """

    mesh: Sequence[int] | None = None
    path_continuation: Sequence[float] = ()
    penalty_continuation: Sequence[float] | None = None
    tolerance_continuation: Sequence[float] | None = None
    tip_continuation: Sequence[float] | None = None
    mode_continuation: Sequence[int] = ()

    def __post_init__(self) -> None:
        if self.tip_continuation is not None:
            if isinstance(self.tip_continuation, (str, int, float)) or not isinstance(self.tip_continuation, Sequence):
                raise ValueError("tip_continuation must be a list of factors >= 1 on d_max (inf: no tip bound), "
                                 f"loosest first, got {self.tip_continuation!r}")
            self.tip_continuation = tuple(V.positive_or_inf(f, f"tip_continuation[{i}]")
                                          for i, f in enumerate(self.tip_continuation))
            if any(f < 1 for f in self.tip_continuation):
                raise ValueError(f"tip_continuation entries must be >= 1 (factors on d_max; inf: no tip bound), "
                                 f"got {list(self.tip_continuation)}")
        if self.penalty_continuation is not None:
            self.penalty_continuation = tuple(V.positive(r, "penalty_continuation entry")
                                              for r in self.penalty_continuation)
        if isinstance(self.mode_continuation, (str, int)) or not isinstance(self.mode_continuation, Sequence):
            raise ValueError(f"mode_continuation must be a list of mode counts per link, fewest first, got "
                             f"{self.mode_continuation!r}")
        modes = [V.integer(n, f"mode_continuation[{i}]", 1, _core.MAX_MODES_PER_LINK - 1)
                 for i, n in enumerate(self.mode_continuation)]
        if any(b <= a for a, b in zip(modes, modes[1:])):
            raise ValueError(f"mode_continuation must be increasing (fewest modes first), got {modes}")
        self.mode_continuation = tuple(modes)


@dataclass
class VerificationOptions:
    """What is checked of a result, and what is done when the check fails.

    verify: re-simulate the result with the continuous model (rtol verify_rtol).
    refine_sub_steps: with n_sub chosen automatically, a result that converged on the discrete
      problem but that the continuous model does not verify (or a run stopped on an outgrown
      discretisation) is solved again from there on a finer discretisation of what failed, up
      to this many times (0: never), keeping the best result (verified first): twice the points per interval of a motor bound or the tip
      polygon broken between the sub-step points where the LP holds it (substep_points,
      tip_substep_points, while fewer than the sub-steps), else the sub-steps the result's own
      torques need by the 'error' rule (flexdlcc.sub_steps.at_torques), or twice n_sub where
      the map already follows those torques within its target at the grid points.
      The same count bounds the runs a solve on the 'error' rule stops when its iterate's map
      error outgrows the discretisation (GridSolver.discretisation_outgrown). n_sub is chosen
      on a probe (or the fastest mode's phase), but at the optimum the motor bounds are
      active and take the discrete map's joint speeds at their word: hubs 0.01 kg m^2 on
      n_sub = 6 broke a bound by 6.6e-4 N m (allowed 6.3e-4) at every sample density (8 to 256
      per interval); solved on from there on n_sub = 12 it converges and verifies after 9 more
      iterations, 0.615959 -> 0.615919 kg. A tip broken between its points is not mended by
      more sub-steps (the points per interval stay the same): one link with two modes, d_max
      0.01 m, tip rows at 1 point: 1.8 % past d_max; on 2 points verified after 3 more iterations.
    """

    verify: bool = True
    refine_sub_steps: int = 2
    verify_rtol: float = 1e-9

    def __post_init__(self) -> None:
        self.verify_rtol = V.positive(self.verify_rtol, "verify_rtol")
        self.refine_sub_steps = V.integer(self.refine_sub_steps, "refine_sub_steps", 0, MAX_SUB_STEP_REFINEMENTS)


@dataclass
class OutputOptions:
    """What a solve reports while it runs.

    callback(record) after each iteration (an IterationRecord).
    progress: the progress display on stderr, one per ILP run (each stage of the solve, the
      rigid counterpart and the probes of an initial guess, the retries), named by its stage,
      with payload [kg], merit, max slack, trust region and the iteration budget (an ETA): None
      (default): a tqdm bar when stderr is a terminal or in Jupyter, else (redirected, CI)
      plain lines when a run starts and ends and every PROGRESS_INTERVAL (15) s in between;
      True: the bar even where stderr is no terminal; False: nothing. The detail goes to the
      logger 'flexdlcc' whatever the display (the library adds no handler but a NullHandler;
      configure logging to see it): a DEBUG record per iteration (every IterationRecord
      field, the run's name first; the fields as a dict in the record's attribute
      flexdlcc_iteration), INFO when a run starts and ends and for the retry, WARNING when
      the final run ends unconverged or unverified or an LP fails.
    """

    callback: Callable[[IterationRecord], None] | None = None
    progress: bool | None = None


#: The groups of SolverOptions: {the property that gives one: its dataclass}. Their fields
#: are SolverOptions' own, each in one group.
OPTION_GROUPS = {"stopping": StoppingOptions, "subproblem": SubproblemOptions, "engine": EngineOptions,
                 "trust_region": TrustRegionOptions, "start": StartOptions, "stages": StageOptions,
                 "verification": VerificationOptions, "output": OutputOptions}


@dataclass
class SolverOptions:
    """Settings of the ILP iteration: the fields of every group (OPTION_GROUPS), flat, each
    checked by its group; the defaults and their manual are the groups'.

    StoppingOptions: max_iterations, slack_tol, state_tol, payload_tol.
    SubproblemOptions: form, rho, slack_scale, lp_tolerance_fraction, step_cost, step,
      proximal_weight, proximal_time_scale, screen_rows, substep_points, tip_substep_points,
      elastic.
    EngineOptions: lp_method, max_lp_seconds [s], threads.
    TrustRegionOptions: torque_move_limit [N m], payload_move_limit [kg], min_move_limit,
      step_smoothing, expand_ratio, line_search_halvings, correction, projection_passes.
    StartOptions: initial_torque, initial_payload [kg], probe_iterations, starts, start_workers.
    StageOptions: mesh, path_continuation [rad], penalty_continuation,
      tolerance_continuation, tip_continuation, mode_continuation.
    VerificationOptions: verify, refine_sub_steps, verify_rtol.
    OutputOptions: callback, progress.

    `SolverOptions(rho=1e4)` and `solve(problem, rho=1e4)` set one field;
    `SolverOptions.from_groups(TrustRegionOptions(expand_ratio=0.5), verify=False)` sets
    groups (and fields); `options.trust_region` is the TrustRegionOptions of these settings.
    """

    form: str = SubproblemOptions.form
    max_iterations: int | None = StoppingOptions.max_iterations
    slack_tol: float = StoppingOptions.slack_tol
    state_tol: float = StoppingOptions.state_tol
    payload_tol: float = StoppingOptions.payload_tol
    rho: float = SubproblemOptions.rho
    slack_scale: Sequence[float] = SubproblemOptions.slack_scale
    initial_torque: Any = StartOptions.initial_torque
    initial_payload: float = StartOptions.initial_payload
    torque_move_limit: float | None = TrustRegionOptions.torque_move_limit
    payload_move_limit: float | None = TrustRegionOptions.payload_move_limit
    min_move_limit: float = TrustRegionOptions.min_move_limit
    step_smoothing: float | None = TrustRegionOptions.step_smoothing
    step_cost: float = SubproblemOptions.step_cost
    correction: str = TrustRegionOptions.correction
    step: str = SubproblemOptions.step
    proximal_weight: float = SubproblemOptions.proximal_weight
    proximal_time_scale: float | None = SubproblemOptions.proximal_time_scale
    screen_rows: bool = SubproblemOptions.screen_rows
    projection_passes: int = TrustRegionOptions.projection_passes
    line_search_halvings: int = TrustRegionOptions.line_search_halvings
    probe_iterations: int = StartOptions.probe_iterations
    expand_ratio: float = TrustRegionOptions.expand_ratio
    path_continuation: Sequence[float] = StageOptions.path_continuation
    penalty_continuation: Sequence[float] | None = StageOptions.penalty_continuation
    tolerance_continuation: Sequence[float] | None = StageOptions.tolerance_continuation
    tip_continuation: Sequence[float] | None = StageOptions.tip_continuation
    mode_continuation: Sequence[int] = StageOptions.mode_continuation
    lp_tolerance_fraction: float = SubproblemOptions.lp_tolerance_fraction
    mesh: Sequence[int] | None = StageOptions.mesh
    verify: bool = VerificationOptions.verify
    refine_sub_steps: int = VerificationOptions.refine_sub_steps
    verify_rtol: float = VerificationOptions.verify_rtol
    substep_points: int | None = SubproblemOptions.substep_points
    tip_substep_points: int = SubproblemOptions.tip_substep_points
    elastic: bool = SubproblemOptions.elastic
    lp_method: str = EngineOptions.lp_method
    max_lp_seconds: float = EngineOptions.max_lp_seconds
    threads: int = EngineOptions.threads
    callback: Callable[[IterationRecord], None] | None = OutputOptions.callback
    progress: bool | None = OutputOptions.progress
    starts: Sequence[Any] | None = StartOptions.starts
    start_workers: int | None = StartOptions.start_workers

    def __post_init__(self) -> None:
        if self.max_iterations is None:
            self.max_iterations = MAX_ITERATIONS[self.correction] if self.correction in CORRECTIONS else 400
        for name in OPTION_GROUPS:  # each group checks its fields; their checked values are kept
            group = getattr(self, name)
            for f in fields(group):
                setattr(self, f.name, getattr(group, f.name))

    @classmethod
    def from_groups(cls, *groups: Any, **kwargs: Any) -> "SolverOptions":
        """The options of these groups (instances of OPTION_GROUPS' dataclasses; the other
        groups at their defaults), and of the fields in kwargs over them."""
        merged: dict = {}
        for g in groups:
            if type(g) not in OPTION_GROUPS.values():
                raise ValueError(f"expected option groups ({', '.join(c.__name__ for c in OPTION_GROUPS.values())}), "
                                 f"got {type(g).__name__}")
            merged.update({f.name: getattr(g, f.name) for f in fields(g)})
        return cls(**{**merged, **kwargs})

    def _group(self, name: str) -> Any:
        cls = OPTION_GROUPS[name]
        return cls(**{f.name: getattr(self, f.name) for f in fields(cls)})

    @property
    def stopping(self) -> StoppingOptions:
        """The stopping tests and the iteration budget (a copy: set the fields here)."""
        return self._group("stopping")

    @property
    def subproblem(self) -> SubproblemOptions:
        """The LP or QP of an iteration (a copy: set the fields here)."""
        return self._group("subproblem")

    @property
    def engine(self) -> EngineOptions:
        """What solves the subproblem (a copy: set the fields here)."""
        return self._group("engine")

    @property
    def trust_region(self) -> TrustRegionOptions:
        """The step's globalisation (a copy: set the fields here)."""
        return self._group("trust_region")

    @property
    def start(self) -> StartOptions:
        """The initial guesses (a copy: set the fields here)."""
        return self._group("start")

    @property
    def stages(self) -> StageOptions:
        """The continuation stages and coarse grids (a copy: set the fields here)."""
        return self._group("stages")

    @property
    def verification(self) -> VerificationOptions:
        """The re-simulation and refinement (a copy: set the fields here)."""
        return self._group("verification")

    @property
    def output(self) -> OutputOptions:
        """Callback and progress display (a copy: set the fields here)."""
        return self._group("output")

    def check_problem(self, problem: Any) -> None:
        """Raise ValueError when an option does not fit `problem` (a mode_continuation entry
        not below the arm's most modes per link)."""
        top = problem.arm.max_modes
        for i, n in enumerate(self.mode_continuation):
            if n >= top:
                raise ValueError(
                    f"mode_continuation[{i}] = {n}: a coarser model needs fewer modes per link than the arm's "
                    f"{top}, i.e. entries in [1, {top - 1}]" if top > 1 else
                    f"mode_continuation = {list(self.mode_continuation)}: the arm has at most {top} mode per "
                    "link, so there is no coarser flexible model; use []")

    def describe(self) -> dict:
        d = asdict(self)
        d.pop("callback")
        if not isinstance(d["initial_torque"], str):
            d["initial_torque"] = "array"
        if d["starts"] is not None:
            d["starts"] = [start_label(how) for how in d["starts"]]
        return d


def start_label(how: Any) -> str:
    return how if isinstance(how, str) else f"array {np.shape(how)}"


def solve_arguments(problem: Any, options: SolverOptions | None, kwargs: dict) -> SolverOptions:
    """The options of solve(problem, options, **kwargs) (SolverOptions, or its fields as keyword
    arguments, not both), after checking that problem is a flexdlcc.Problem."""
    if options is None:
        options = SolverOptions(**kwargs)
    elif kwargs:
        raise ValueError("pass either options or keyword arguments, not both")
    if not isinstance(problem, Problem):
        raise ValueError(f"problem must be a flexdlcc.Problem, got {type(problem).__name__}")
    options.check_problem(problem)
    return options
