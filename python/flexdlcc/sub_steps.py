"""Sub-steps per interval (docs/method.md §2.3): how finely the discrete map integrates the arm.

Rules that choose n_sub when a problem does not give it:

- 'auto' (the default): 'phase' on a flexible arm, 'error' on a rigid one.
- 'both': the larger of the two below, measured from the phase rule's n_sub up.
- 'error': the smallest n_sub whose map, rolled out under a probe torque, stays
  within ERROR_TARGET of the continuous model in the quantities the problem constrains (the
  final state in units of its tolerances, the joint speeds in units of the motor-bound
  allowance, the tip deflection in units of d_max's allowance, the joint path in units of
  eps_path). The probe is the rigid-pose inverse dynamics of a quintic rest-to-rest motion
  from start to goal. The same measure, on a result's own torques, refines n_sub when a result
  does not verify (`at_torques`).
- 'phase': the smallest n_sub whose fastest linearised mode accumulates at most PHASE_TOL of
  phase error over the motion (and, for rk4, h w_max <= 0.5). It knows only the top
  frequency: a rigid arm gets n_sub = 1 whatever its dynamics.

Measured (bench/results/sub_steps.md): on the flexible paper arms 'error' alone gives 0.4 to
0.9 times the phase rule's sub-steps but no reliable gain: the paper case ran 30 % faster, the
hub arm with two clamped-mass modes 12 times slower (903 ILP iterations on 25 sub-steps against
33 on 36), and with three modes it ended not verified (71 against 163). The final-state rows
bound every modal rate, so the fastest mode's phase is part of the response that matters, and
the phase rule is a fair bound there. On some arms the error rule asks for far more than the
phase rule's sub-steps, at a cost not shown to be needed: the paper arm with three modes on
radau3 4096 against 605 (14 s to choose), two modes on rk4 1269 against 827. So 'auto' keeps
the phase rule where there is a fastest mode, and measures the map where there is none (a
rigid arm, where the phase rule gives 1 sub-step whatever the dynamics).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.interpolate import CubicSpline

from . import _core

if TYPE_CHECKING:  # the problem is passed in, never built here
    from .problem import Problem

__all__ = ["SUB_STEP_RULES", "MEASURED_RULES", "ERROR_TARGET", "PHASE_TOL", "SubStepChoice", "choose_sub_steps", "map_error",
           "by_error", "at_torques", "iterate_error", "continuous_states", "probe_torques", "quintic_torques", "path_torques", "stability_function"]

#: The rules that choose n_sub when the problem does not give it (the first is the default).
SUB_STEP_RULES = ("auto", "both", "error", "phase")
#: The choices that measured the map on a probe: a solve on them watches its own iterates.
MEASURED_RULES = ("both", "error")

#: h * w_max bounds: accurate (rk4, trapezoid) and stable (rk4) step sizes. The implicit
#: collocation schemes (gauss2, radau3) are A-stable: no h * w_max bound.
ACCURATE_H_OMEGA = 0.5
RK4_STABLE_H_OMEGA = 2.8
#: Accumulated phase error [rad] of the fastest mode allowed by the 'phase' rule.
PHASE_TOL = 1e-4
#: Schemes stable at any h w (implicit collocation Runge-Kutta).
A_STABLE_SCHEMES = ("gauss2", "radau3")

#: The 'error' rule's bound on the map's error under the probe, in units of each constrained
#: quantity's tolerance. The LP aims at half of each final tolerance (SolverOptions.
#: lp_tolerance_fraction) and leaves the other half to the discretisation; the bound is a tenth
#: of that half because an optimum excites the map's error more than the smooth probe does.
#: Measured at each scheme's n_sub (paper arm, m = 30): the optimum's error over the probe's is
#: 2.6 (massless hubs, rk4), 0.3 / 2 (0.01 kg m^2 hubs, 2 clamped-free / clamped-mass modes,
#: radau3) and 7 (3 clamped-free modes, radau3).
ERROR_TARGET = 0.05
#: A solve on the 'error' rule's n_sub measures the map's error on its own iterate as it goes
#: (GridSolver.discretisation_outgrown): on iterates that meet the rows, first at a positive
#: payload, then each time the payload has doubled since the last check, or CHECK_EVERY
#: accepted iterations after it. An error above OUTGROWN (the half of each final tolerance
#: that the LP leaves to the discretisation) ends the run, to be solved on from there on the
#: sub-steps that iterate needs. Measured on the rigid
#: counterpart of examples/three_link_two_modes.toml: the probe asks for 1 sub-step, and on it
#: the payload climbed to 6.7 kg in 2000 iterations, the continuous model missing the goal by
#: 10.5 rad.
OUTGROWN = 0.5
CHECK_EVERY = 50
#: Convergence order of each scheme's map (measured in tests/python/test_discretisation.py):
#: the 'error' rule interpolates n_sub between two trials with it.
ORDER = {"euler": 1, "trapezoid": 2, "rk4": 4, "gauss2": 4, "radau3": 5}
#: The interpolated n_sub aims at this fraction of the target, so that one measurement there
#: usually confirms it (at AIM = 1 the 3-mode hub arm on rk4 came out at 1.01 of the target).
AIM = 0.8
#: The largest n_sub the 'error' rule tries (Problem.n_sub's own limit is 100000).
MAX_TRIAL = 4096


def _phase_error(scheme: str, hw: float, steps: int) -> float:
    """Accumulated phase error [rad] of an undamped mode over `steps` steps of h w = hw
    (leading term; for radau3 also its amplitude loss, relative to the mode's amplitude).

    A Runge-Kutta step maps a mode y' = i w y by its stability function R(i x), x = h w;
    per step the error against e^(i x) is that of R as a Pade approximant of exp:
    gauss2 ((2,2) Pade, order 4): |R(ix)| = 1 and the phase lags by x^5 / 720;
    radau3 ((2,3) Pade, order 5): the amplitude falls by x^6 / 7200 and the phase lags by
    x^7 / 42000 (constants k! j! / ((k+j)! (k+j+1)!) of the (k, j) Pade error, and measured
    on R(ix) from the Butcher tableau, tests/python/test_discretisation.py)."""
    if scheme == "rk4":
        return steps * hw ** 5 / 120
    if scheme == "trapezoid":
        return steps * hw ** 3 / 12
    if scheme == "gauss2":
        return steps * hw ** 5 / 720
    if scheme == "radau3":
        return steps * (hw ** 6 / 7200 + hw ** 7 / 42000)
    return math.inf


def stability_function(scheme: str, z: complex) -> complex:
    """R(z) of one step of an implicit collocation scheme on y' = lambda y, z = h lambda:
    gauss2 the (2,2) Pade approximant of exp(z), radau3 the (2,3) one."""
    if scheme == "gauss2":
        return (1 + z / 2 + z * z / 12) / (1 - z / 2 + z * z / 12)
    if scheme == "radau3":
        return (1 + 2 * z / 5 + z * z / 20) / (1 - 3 * z / 5 + 3 * z * z / 20 - z ** 3 / 60)
    raise ValueError(f"no stability function for scheme {scheme!r}")


def stable_minimum(scheme: str, interval: float, w_max: float) -> int:
    """The fewest sub-steps at which the scheme is stable on the w_max [rad/s] mode: rk4
    h w_max <= RK4_STABLE_H_OMEGA, explicit Euler and the trapezoid h w_max <= 0.5 (Euler is
    never stable on an undamped mode), 1 for the A-stable schemes."""
    if scheme in A_STABLE_SCHEMES or w_max <= 0:
        return 1
    bound = RK4_STABLE_H_OMEGA if scheme == "rk4" else ACCURATE_H_OMEGA
    return max(1, math.ceil(interval * w_max / bound))


def choose_sub_steps(scheme: str, interval: float, w_max: float, n_sub: int | None,
                     intervals: int = 1, phase_tol: float = PHASE_TOL) -> tuple[int, str | None]:
    """The 'phase' rule: n_sub for a scheme at the model's highest frequency w_max [rad/s], and
    a warning text when an explicit n_sub is unstable or inaccurate.

    Default: the smallest n_sub with h w_max <= 0.5 whose accumulated phase error of the
    w_max mode over the `intervals` intervals stays below phase_tol [rad] (the fast mode of a
    light arm is excited by every torque step, so its phase decides the final state).
    gauss2 and radau3 are A-stable: no h w_max bound, the smallest n_sub whose phase error
    (radau3: and amplitude loss) stays below phase_tol (see _phase_error); an explicit smaller
    n_sub is stable, and the warning says how far the w_max mode drifts (gauss2) or is damped
    (radau3)."""
    a_stable = scheme in A_STABLE_SCHEMES
    need = 1 if a_stable else max(1, math.ceil(interval * w_max / ACCURATE_H_OMEGA))
    if scheme in ("rk4", "trapezoid", *A_STABLE_SCHEMES) and w_max > 0:
        while _phase_error(scheme, interval * w_max / need, intervals * need) > phase_tol:
            need = max(need + 1, int(need * 1.1))
    if n_sub is None:
        return need, None
    hw = interval / n_sub * w_max
    msg = None
    if scheme == "euler" and hw > 0:
        growth = (1 + hw * hw) ** 0.5
        msg = (f"explicit Euler amplifies the {w_max:.4g} rad/s mode by {growth:.4g} per sub-step "
               f"(h w_max = {hw:.3g}); it is never stable for undamped modes, and accurate only for "
               f"h w_max <= {ACCURATE_H_OMEGA} (n_sub >= {need} with rk4)")
    elif scheme == "rk4" and hw > RK4_STABLE_H_OMEGA:
        msg = (f"rk4 is unstable at h w_max = {hw:.3g} > {RK4_STABLE_H_OMEGA} (w_max = {w_max:.4g} rad/s); "
               f"use n_sub >= {math.ceil(interval * w_max / RK4_STABLE_H_OMEGA)} for stability, "
               f">= {need} for accuracy")
    elif n_sub < need and a_stable:
        steps = intervals * n_sub
        R = stability_function(scheme, 1j * hw)
        if scheme == "gauss2":
            drift = abs(math.remainder(steps * (hw - math.atan2(R.imag, R.real)), 2 * math.pi))
            what = f"drifts by {drift:.3g} rad of phase over the motion (amplitude kept)"
        else:
            what = f"is damped to {abs(R) ** steps:.3g} of its amplitude over the motion"
        msg = (f"{scheme} is stable but inaccurate at h w_max = {hw:.3g}: the {w_max:.4g} rad/s mode {what}; "
               f"the minimum n_sub for {phase_tol} rad is {need}")
    elif n_sub < need:
        msg = (f"{scheme} is inaccurate at h w_max = {hw:.3g}: the {w_max:.4g} rad/s mode drifts by "
               f"{_phase_error(scheme, hw, intervals * n_sub):.3g} rad of phase over the motion; "
               f"the minimum n_sub for h w_max <= {ACCURATE_H_OMEGA} and {phase_tol} rad is {need}")
    return n_sub, msg


@dataclass(frozen=True)
class SubStepChoice:
    """How n_sub was chosen. rule: 'both', 'error', 'phase' or 'given'; n_sub: the sub-steps per
    interval; phase_n_sub: what the 'phase' rule gives; probe: the torques measured ('smooth':
    the quintic rest-to-rest probe, 'result': a result's own); trials: (n_sub, error) per
    trial, error the largest of map_error's parts in units of their tolerances (inf: the map
    diverged), the last at n_sub when it was interpolated between two doublings with the
    scheme's order; error: the error measured at n_sub; target: the bound it meets (ERROR_TARGET); note: why the rule fell
    back, if it did."""

    rule: str
    n_sub: int
    phase_n_sub: int
    probe: str = ""
    trials: tuple[tuple[int, float], ...] = ()
    error: float | None = None
    target: float | None = None
    note: str = ""

    @property
    def met(self) -> bool:
        """Whether the 'error' rule found an n_sub within its target."""
        return self.error is not None and self.target is not None and self.error <= self.target

    def to_dict(self) -> dict:
        """Plain data (JSON): the fields, the trials as [n_sub, error] pairs (error None for inf)."""
        fin = lambda x: None if x is None or not math.isfinite(x) else float(x)  # noqa: E731
        return {"rule": self.rule, "n_sub": self.n_sub, "phase_n_sub": self.phase_n_sub, "probe": self.probe,
                "trials": [[n, fin(e)] for n, e in self.trials], "error": fin(self.error),
                "target": self.target, "note": self.note}


def probe_torques(problem: "Problem") -> np.ndarray:
    """The 'error' rule's probe (K, n) [N m] at 0 kg: the rigid-pose inverse dynamics of the
    motion the problem asks for, along its given path (path_torques) or, on a free path, of a
    quintic rest-to-rest motion from start to goal (quintic_torques)."""
    return quintic_torques(problem, 0.0) if problem.q_path is None else path_torques(problem, 0.0)


def _torque_times(problem: "Problem") -> np.ndarray:
    """Where the torques are: interval midpoints (held) or nodes (linear) [s]."""
    t = problem.t
    return t if problem.linear_torque else 0.5 * (t[:-1] + t[1:])


def quintic_torques(problem: "Problem", payload_mass: float) -> np.ndarray:
    """Torques (K, n) [N m]: the rigid-pose inverse dynamics (deflections zero) of a quintic
    rest-to-rest joint motion from start to goal (zero end speeds and accelerations), at the
    torque times, for payload_mass [kg]. Also the solver's 'smooth' initial guess."""
    tt = _torque_times(problem)
    T = problem.t_final - problem.t_start
    s = (tt - problem.t_start) / T
    dq = problem.q_goal - problem.q_start
    h = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
    hd = (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T
    hdd = (60 * s - 180 * s ** 2 + 120 * s ** 3) / T ** 2
    q = problem.q_start + np.outer(h, dq)
    return rigid_pose_inverse_dynamics(problem, q, np.outer(hd, dq), np.outer(hdd, dq), payload_mass)


def path_torques(problem: "Problem", payload_mass: float) -> np.ndarray:
    """Torques (K, n) [N m]: the rigid-pose inverse dynamics along the given joint path, its
    derivatives from a cubic spline through the grid points (clamped: at rest at both ends)."""
    tt = _torque_times(problem)
    sp = CubicSpline(problem.t, problem.q_path, axis=0, bc_type="clamped")
    return rigid_pose_inverse_dynamics(problem, sp(tt), sp(tt, 1), sp(tt, 2), payload_mass)


def rigid_pose_inverse_dynamics(problem: "Problem", q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                                payload_mass: float) -> np.ndarray:
    """Joint torques (K, n) [N m] of the arm moving its joints along (q, qd, qdd) (K, n) [rad,
    rad/s, rad/s^2] with every deflection zero, carrying payload_mass [kg]."""
    arm, n, n1 = problem.arm, problem.arm.n_links, problem.arm.n_coordinates
    out = np.empty(q.shape)
    z, zd, zdd = (np.zeros(n1) for _ in range(3))
    for k in range(q.shape[0]):  # once per problem or solve, not per iteration
        z[:n], zd[:n], zdd[:n] = q[k], qd[k], qdd[k]
        out[k] = arm.inverse_dynamics(z, zd, zdd, payload_mass, problem.payload_inertia)[:n]
    return out


def _tip_deflections(problem: "Problem", X: np.ndarray) -> np.ndarray:
    """The tip's deflection [m] (its distance from the rigid arm's tip) at each state row of X."""
    core, n1 = problem.arm.core, problem.arm.n_coordinates
    return np.array([np.linalg.norm(_core.tip_deviation(core, x[:n1])[0]) for x in X])


def map_error(problem: "Problem", X_map: np.ndarray, X_true: np.ndarray) -> dict:
    """The map's error at the grid points (states X_map against X_true, (m+1, 2 n1)) in the
    quantities the problem constrains, each in units of its tolerance:
    final_state: max w |dX(t_f)| / tol over the imposed final-state components (w the final
    rows' weights); motor_bound: max K2 |d qdot| over the grid points, per 1e-3 of the smallest
    stall torque (the verification's allowance) when the motor bounds are on; tip_deflection:
    max |d tip deflection| per 1e-3 d_max when d_max is set; path: max |d q| per eps_path on
    a given path. {part: error}."""
    n, n1 = problem.arm.n_links, problem.arm.n_coordinates
    tol = problem.tolerance_vector()
    imposed = np.isfinite(tol)
    d_end = np.abs(X_map[-1] - X_true[-1]) * problem.final_weights()
    out = {"final_state": float(np.max(d_end[imposed] / tol[imposed])) if imposed.any() else 0.0}
    if problem.torque_limits and np.any(problem.K2 > 0):
        allowed = 1e-3 * float(problem.K1.min())
        out["motor_bound"] = float(np.max(np.abs(X_map[:, n1:n1 + n] - X_true[:, n1:n1 + n]) * problem.K2)) / allowed
    if problem.d_max is not None and problem.arm.flexible:
        d = np.abs(_tip_deflections(problem, X_map) - _tip_deflections(problem, X_true))
        out["tip_deflection"] = float(d.max()) / (1e-3 * problem.d_max)
    if problem.q_path is not None:
        out["path"] = float(np.abs(X_map[:, :n] - X_true[:, :n]).max()) / problem.eps_path
    return out


def continuous_states(problem: "Problem", torques: np.ndarray, payload_mass: float,
                      payload_inertia: float | None = None) -> np.ndarray:
    """The continuous model's states (m+1, 2 n1) at the grid points under the torques (K, n)
    [N m] and payload [kg] (payload_inertia None: the problem's): Arm.simulate at rtol 1e-10.
    RuntimeError or ValueError where it fails."""
    Ip = problem.payload_inertia if payload_inertia is None else payload_inertia
    return problem.arm.simulate(problem.X_initial, problem.t, torques, payload_mass, Ip,
                                torque="linear" if problem.linear_torque else "hold", rtol=1e-10, atol=1e-12,
                                samples_per_interval=1).states


def iterate_error(problem: "Problem", X: np.ndarray, torques: np.ndarray, payload_mass: float,
                  payload_inertia: float) -> float | None:
    """The largest map_error part of an iterate: its map states X (m+1, 2 n1) against the
    continuous model under its torques [N m] and payload [kg, kg m^2] (None where the
    continuous simulation fails)."""
    try:
        true = continuous_states(problem, torques, payload_mass, payload_inertia)
    except (RuntimeError, ValueError):
        return None
    return max(map_error(problem, X, true).values())


def _rollout_error(problem: "Problem", n_sub: int, torques: np.ndarray, payload_mass: float,
                   X_true: np.ndarray) -> float:
    """The largest map_error part of the map on n_sub sub-steps (inf where it diverges)."""
    dmap = _core.DiscreteMap(problem.scheme_used, n_sub, problem.interval,
                             "linear" if problem.linear_torque else "hold")
    try:
        X = _core.rollout(problem.arm.core, dmap, problem.X_initial, torques, payload_mass, problem.payload_inertia)
    except (RuntimeError, ValueError):  # the map diverged (a non-finite state)
        return math.inf
    if not np.all(np.isfinite(X)):
        return math.inf
    return max(map_error(problem, X, X_true).values())


def _interpolate(scheme: str, n_lo: int, e_lo: float, n_hi: int, e_hi: float, target: float) -> int:
    """The n_sub in (n_lo, n_hi] at which the error, falling as n^-p from e_lo at n_lo (p the
    scheme's ORDER), meets target: n_hi when the two trials are not in the asymptotic range
    (the error fell by less than half of 2^p per doubling)."""
    p = ORDER.get(scheme, 1)
    if not (math.isfinite(e_lo) and e_hi > 0 and e_lo / e_hi >= 0.5 * (n_hi / n_lo) ** p):
        return n_hi
    return min(n_hi, max(n_lo + 1, math.ceil(n_lo * (e_lo / target) ** (1.0 / p))))


def by_error(problem: "Problem", torques: np.ndarray, payload_mass: float, n_min: int = 1,
             target: float = ERROR_TARGET, probe: str = "smooth", rule: str = "error") -> SubStepChoice:
    """The 'error' rule on given torques (K, n) [N m] and payload_mass [kg]: the continuous
    model (Arm.simulate, rtol 1e-10) is the reference; n_sub = n_min, 2 n_min, 4 n_min, ...
    until the map's error (map_error, largest part) is within target, then interpolated back
    between the last two trials with the scheme's order and measured there (kept if within
    target). Where no trial up to MAX_TRIAL is within target, the phase rule's n_sub (at
    least n_min), error None and the reason in the note. A continuous simulation that fails
    falls back to the 'phase' rule, with the reason in the note. rule: the name it is
    recorded under ('both' when n_min is the phase rule's n_sub)."""
    phase = problem.phase_n_sub
    try:
        true = continuous_states(problem, torques, payload_mass)
    except (RuntimeError, ValueError) as exc:
        return SubStepChoice("phase", max(phase, n_min), phase, probe, note=f"the continuous simulation failed: {exc}")
    trials: list[tuple[int, float]] = []
    n = max(1, n_min)
    while True:
        e = _rollout_error(problem, n, torques, payload_mass, true)
        trials.append((n, e))
        if e <= target or n >= MAX_TRIAL:
            break
        n = min(2 * n, MAX_TRIAL)
    if e > target:  # nowhere within reach (e.g. a motion the continuous model follows chaotically)
        fallback = max(phase, n_min)
        best = min(trials, key=lambda t: t[1])
        return SubStepChoice(rule, fallback, phase, probe, tuple(trials), None, target,
                             f"the map's error stays above {target} of the tolerances up to n_sub = {n} (least "
                             f"{best[1]:.3g} at {best[0]}): n_sub = {fallback}, the phase rule's or the least tried")
    note = ""
    if len(trials) > 1:
        (n_lo, e_lo), (n_hi, e_hi) = trials[-2], trials[-1]
        n_mid = _interpolate(problem.scheme_used, n_lo, e_lo, n_hi, e_hi, AIM * target)
        if n_mid < n_hi:  # measured, not only predicted
            e_mid = _rollout_error(problem, n_mid, torques, payload_mass, true)
            trials.append((n_mid, e_mid))
            if e_mid <= target:
                n, e = n_mid, e_mid
    return SubStepChoice(rule, n, phase, probe, tuple(trials), e, target, note)


def at_torques(problem: "Problem", torques: np.ndarray, payload_mass: float, n_min: int = 1,
               target: float = ERROR_TARGET) -> SubStepChoice:
    """The 'error' rule measured on a result's own torques and payload (probe 'result'): the
    n_sub its torques need, at least n_min."""
    return by_error(problem, torques, payload_mass, n_min=n_min, target=target, probe="result")
