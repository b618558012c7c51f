"""The smallest travel time that reaches the goal (feasibility, on request).

When a problem's goal cannot be reached in t_final even without payload, the ILP ends with a
final-state slack it cannot remove. The smallest change that helps is a longer t_final: this
finds the shortest one by bisection, each trial an ILP with the payload fixed (payload_max)
that counts as reachable when one of its accepted iterates meets the goal and every
constraint (see _reachable)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from . import _validate as V
from .solver import RolloutError, SolverOptions, solve
from .model import Arm
from .problem import Problem

__all__ = ["MinimumTime", "minimum_t_final"]


@dataclass
class MinimumTime:
    """Bisection outcome: t_final [s] reachable (None if no trial up to t_max reached the goal),
    t_unreachable [s]: the longest time tried that did not (None if even the shortest tried
    did); payload_mass [kg] carried; trials: (t_final [s], reachable, status) per ILP solve."""

    t_final: float | None
    t_unreachable: float | None
    payload_mass: float
    trials: list = field(default_factory=list)

    def describe(self) -> str:
        if self.t_final is None:
            return (f"no t_final up to {self.t_unreachable:.4g} s reaches the goal with "
                    f"{self.payload_mass:g} kg")
        lo = "" if self.t_unreachable is None else f" ({self.t_unreachable:.4g} s does not)"
        return (f"the goal is reached with {self.payload_mass:g} kg in t_final = {self.t_final:.4g} s{lo}, "
                f"by bisection over {len(self.trials)} ILP solves")


def _reachable(problem: Problem, t_final: float, payload: float, options: SolverOptions) -> tuple[bool, str]:
    """Whether the goal is reached at rest in t_final [s] with `payload` [kg]: the ILP minimises
    the final-state slack with the payload fixed, and the goal counts as reached when any
    accepted iterate of its last stage meets every constraint of the problem (final-state slack
    and path violation within slack_tol): a trajectory that does is a certificate, whether or
    not the iteration then converges. With the payload fixed the LP's objective is flat once the
    goal is met, so its vertex steps may wander without meeting the convergence tests; reading
    "did not converge" as "unreachable" made the answer depend on the ILP's path, not on t_final
    (one link, 0 -> 3 rad: 1.414 s "unreachable" although t_final = 1.0 s carries 0.015 kg)."""
    # The payload is carried as part of the end effector, and the LP's own payload is held at 0.
    a = problem.arm
    arm = Arm(a.links, a.tip_mass + payload, a.tip_inertia + problem.payload_inertia, a.gravity)
    trial = problem.replace(arm=arm, t_final=problem.t_start + t_final, payload_max=0.0, payload_inertia=0.0,
                            inertia_weight=None)
    opt = replace(options, initial_payload=0.0, verify=False, progress=False, callback=None)
    try:
        r = solve(trial, opt)
    except RolloutError as exc:
        return False, f"rollout failed ({exc})"
    # merit = m_p - rho (violation) with m_p = 0: an accepted iterate with merit >= -rho slack_tol
    # meets the final state and every path constraint (violations below slack_tol count as met).
    final_stage = [h for h in r.history if h.phase.endswith("main")]
    certified = any(h.accepted and h.merit_new >= -opt.rho * opt.slack_tol for h in final_stage)
    at_goal = certified or (r.status == "converged" and bool(r.history) and r.history[-1].max_slack <= opt.slack_tol)
    return bool(at_goal), r.status


def minimum_t_final(problem: Problem, payload_mass: float = 0.0, rel_tol: float = 0.01,
                    t_max_factor: float = 64.0, options: SolverOptions | None = None) -> MinimumTime:
    """Shortest travel time t_final - t_start [s] within rel_tol (relative) in which the arm
    reaches the problem's goal at rest carrying payload_mass [kg] (with the problem's
    payload_inertia [kg m^2]) under the problem's constraints. Doubles the time from problem's own until the goal is reached (at most
    t_max_factor times it), then bisects. Each trial is a full ILP solve (options: the solver
    settings; their max_iterations bounds each trial). Returns t_final = t_start + the time."""
    if not isinstance(problem, Problem):
        raise ValueError(f"problem must be a flexdlcc.Problem, got {type(problem).__name__}")
    if problem.path is not None:
        raise ValueError("minimum_t_final needs a free-path problem: a prescribed path (path=...) "
                         "fixes the timing of the motion")
    payload_mass = V.non_negative(payload_mass, "payload_mass")
    rel_tol = V.positive(rel_tol, "rel_tol")
    if not rel_tol < 1:
        raise ValueError(f"rel_tol must be in (0, 1), got {rel_tol}")
    t_max_factor = V.positive(t_max_factor, "t_max_factor")
    if not t_max_factor > 1:
        raise ValueError(f"t_max_factor must be > 1, got {t_max_factor}")
    options = SolverOptions() if options is None else options
    trials = []

    def test(T: float) -> bool:
        ok, status = _reachable(problem, T, payload_mass, options)
        trials.append((problem.t_start + T, ok, status))
        return ok

    T0 = problem.t_final - problem.t_start
    lo, hi = None, None
    if test(T0):
        hi = T0
        T = T0
        while T > T0 / t_max_factor:  # shrink until unreachable
            T /= 2
            if test(T):
                hi = T
            else:
                lo = T
                break
    else:
        lo = T0
        T = T0
        while T < T0 * t_max_factor:
            T *= 2
            if test(T):
                hi = T
                break
            lo = T
    if hi is None:
        return MinimumTime(None, problem.t_start + lo, payload_mass, trials)
    if lo is None:
        return MinimumTime(problem.t_start + hi, None, payload_mass, trials)
    while (hi - lo) > rel_tol * hi:
        mid = math.sqrt(lo * hi)
        if test(mid):
            hi = mid
        else:
            lo = mid
    return MinimumTime(problem.t_start + hi, problem.t_start + lo, payload_mass, trials)
