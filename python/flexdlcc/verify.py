"""Verification of a result by the continuous model (docs/method.md §5.7): re-simulate the optimal torques
with the adaptive integrator and measure what the discrete map may have hidden."""
from __future__ import annotations

import logging
import warnings

import numpy as np
from scipy.linalg import eigh

from .kinematics import joint_path
from .model import Arm
from .problem import Problem, holding_torque
from .result import RefinedVerification, Verification

__all__ = ["verify", "verify_refined", "refined_arm", "warn_refined", "residual_vibration", "check_torques",
           "tip_residual_vibration", "tip_tolerances"]

_log = logging.getLogger("flexdlcc")
#: Modes added to every flexible link by the refined-model verification (0: off).
REFINED_MODES = 2

GROUPS = ("joint_position", "joint_velocity", "deflection", "deflection_rate")
#: Units of the final-state groups (the deflections are each mode's peak deflection along its
#: link, Problem.final_weights; for clamped-free shapes its tip deflection).
UNITS = {"joint_position": "rad", "joint_velocity": "rad/s", "deflection": "m", "deflection_rate": "m/s"}
D_MAX_ALLOWANCE = 1e-3


def group_errors(problem: Problem, X_end: np.ndarray) -> dict:
    """max w |X(t_f) - X_f| per final-state group, w = Problem.final_weights (a modal
    coordinate's error as the peak deflection it leaves along its link)."""
    n, n1 = problem.arm.n_links, problem.arm.n_coordinates
    e = problem.final_weights() * np.abs(X_end - problem.X_final)
    parts = {"joint_position": e[:n], "joint_velocity": e[n1:n1 + n],
             "deflection": e[n:n1], "deflection_rate": e[n1 + n:]}
    return {k: float(v.max()) if v.size else 0.0 for k, v in parts.items()}


def residual_vibration(problem: Problem, X_end: np.ndarray, payload_mass: float, payload_inertia: float,
                       periods: float = 2.0, samples: int = 4000) -> float:
    """Peak tip deflection [m] after the stop with the joints locked: the modal state at t_f
    evolved by the linearised locked-joint model over `periods` of its slowest mode."""
    arm = problem.arm
    n, n1 = arm.n_links, arm.n_coordinates
    if n1 == n:
        return 0.0
    z = X_end[:n1]
    M = arm.mass_matrix(z, payload_mass, payload_inertia)[n:, n:]
    K = arm.static_stiffness(z, payload_mass, payload_inertia)[n:, n:]
    lam, Phi = eigh(0.5 * (K + K.T), M)  # Phi^T M Phi = I
    w = np.sqrt(np.clip(lam, 1e-300, None))
    eta = Phi.T @ M @ X_end[n:n1]
    eta_d = Phi.T @ M @ X_end[n1 + n:]
    _, Jd = arm.tip_deviation(z)
    G = Jd[:, n:] @ Phi  # tip deviation per modal amplitude
    t = np.linspace(0.0, periods * 2 * np.pi / w.min(), samples)
    modal = eta[:, None] * np.cos(np.outer(w, t)) + (eta_d / w)[:, None] * np.sin(np.outer(w, t))
    d0 = arm.tip_deviation(z)[0] - Jd[:, n:] @ X_end[n:n1]  # higher-order part at t_f
    return float(np.linalg.norm(G @ modal + d0[:, None], axis=0).max())


def check_torques(problem: Problem, torques: np.ndarray, name: str = "torques") -> np.ndarray:
    """torques as a float array if their shape fits problem (K torque nodes x n joints), else a
    ValueError naming both shapes."""
    T = np.asarray(torques, dtype=float)
    K, n = problem.torque_nodes, problem.arm.n_links
    if T.shape != (K, n):
        what = "m + 1 node torques, linear between the nodes" if problem.linear_torque else "m held torques, one per interval"
        raise ValueError(f"{name} of shape {T.shape} do not fit the problem: expected ({K}, {n}) ({what}, for "
                         f"m = {problem.set_points} intervals; one column per joint, {n} joints)")
    return T


#: The checks a re-simulation can fail (Verification.failed): the final state, the tip
#: deflection against d_max, the motor bounds, the given path, the simulation itself.
CHECKS = ("final_state", "tip_deflection", "torque_bound", "path", "simulation")


def _failures(problem: Problem, errors: dict, tol: dict, peak: float, worst: float,
              allowed: float) -> list[tuple[str, str]]:
    """Why a re-simulation fails the problem's tolerances, as (check, reason) pairs (check in
    CHECKS): final-state errors (per group, in the group's units), the peak tip deflection [m]
    against d_max and the worst motor-bound excess [N m] against the allowance. Empty: it passes."""
    failures = [("final_state", f"final {g} error {errors[g]:.3g} {UNITS[g]} > tolerance {tol[g]:.3g} {UNITS[g]}")
                for g in GROUPS if errors[g] > tol[g]]
    # The LP bounds the deflection at the grid and sub-step points; between them the continuous
    # model may pass d_max by the discretisation error: 0.1% is allowed, like 1e-3 of K1.
    if problem.d_max is not None and peak > problem.d_max * (1 + D_MAX_ALLOWANCE):
        failures.append(("tip_deflection", f"peak tip deflection {peak:.5g} m > d_max {problem.d_max:.5g} m "
                                           f"(+{D_MAX_ALLOWANCE:.1%})"))
    if problem.torque_limits and worst > allowed:
        failures.append(("torque_bound", f"torque bound violated by {worst:.3g} N m (allowed {allowed:.3g})"))
    return failures


def _checks(failures: list[tuple[str, str]]) -> list[str]:
    """The failed checks of (check, reason) pairs, each once, in CHECKS order."""
    return [c for c in CHECKS if any(f[0] == c for f in failures)]


def torque_excess(problem: Problem, torques: np.ndarray, qd: np.ndarray, S: int) -> float:
    """Worst motor-bound excess [N m] (negative: margin) at every output sample of a simulation
    with S samples per interval; qd: the joint speeds at the samples."""
    # Torque at every output sample (held or linear within each interval).
    m = problem.set_points
    frac = np.tile(np.arange(S) / S, m)
    idx = np.repeat(np.arange(m), S)
    if problem.linear_torque:
        tau = (1 - frac)[:, None] * torques[idx] + frac[:, None] * torques[idx + 1]
        tau = np.vstack([tau, torques[-1:]])
    else:
        tau = np.vstack([torques[idx], torques[-1:]])
    # Interval ends carry the torque of the interval on their left too.
    K1, K2 = problem.K1, problem.K2
    viol = np.abs(tau + K2 * qd) - K1
    if not problem.linear_torque:
        ends = np.arange(1, m + 1) * S
        viol_end = np.abs(torques + K2 * qd[ends]) - K1
        worst = float(max(viol.max(), viol_end.max()))
    else:
        worst = float(viol.max())
    return worst


#: Periods of the slowest elastic mode over which the tip is watched after t_f (refined check).
VIBRATION_PERIODS = 2.0


def tip_tolerances(problem: Problem) -> tuple[float, float]:
    """The final-state tolerances said at the tip: (position [m], speed [m/s]). A joint error
    of tol moves the tip by at most tol times the distance from that joint to the tip (at most
    the links beyond it, end to end); a link's tip deflection moves it by the deflection. So
    position = tol_q sum_i sum_{k>=i} L_k + tol_delta (flexible links), and likewise for the
    speed with the joint-velocity and deflection-rate tolerances. The refined check judges the
    tip against these: what the problem allows of the end effector, in metres."""
    tp, tv, td, tr = problem.final_tolerance.as_tuple()
    lengths = np.array([l.length for l in problem.arm.links])
    lever = float(np.cumsum(lengths[::-1]).sum())  # sum over joints of the distance to the tip
    flexible = sum(1 for l in problem.arm.links if l.modes > 0)
    return tp * lever + td * flexible, tv * lever + tr * flexible


def slowest_elastic_frequency(arm: Arm, z: np.ndarray, payload_mass: float, payload_inertia: float) -> float:
    """The lowest non-zero natural frequency [rad/s] of the linearised arm at z with free joints
    (the joints' rigid-body modes, at zero frequency without gravity, left out); 0 for a rigid arm."""
    M = arm.mass_matrix(z, payload_mass, payload_inertia)
    K = arm.static_stiffness(z, payload_mass, payload_inertia)
    lam = eigh(0.5 * (K + K.T), M, eigvals_only=True)
    elastic = lam[lam > 1e-9 * max(float(np.abs(lam).max()), 1e-300)]
    return float(np.sqrt(elastic.min())) if elastic.size else 0.0


def tip_residual_vibration(arm: Arm, X_end: np.ndarray, q_goal: np.ndarray, goal_tip: np.ndarray,
                           payload_mass: float, payload_inertia: float, rtol: float = 1e-9,
                           samples: int = 400) -> float:
    """The largest distance [m] of the tip from the goal tip point after t_f, when the motors
    hold the goal's static torque (zero without gravity) and the arm moves on from its state
    X_end at t_f by the nonlinear model (free joints, as a motor that stops driving leaves
    them), watched for VIBRATION_PERIODS periods of the slowest elastic mode: what ringing and
    drift the end effector shows once the motion is over."""
    n1 = arm.n_coordinates
    w = slowest_elastic_frequency(arm, X_end[:n1], payload_mass, payload_inertia)
    if w <= 0:
        return float(np.linalg.norm(arm.tip_position(X_end[:n1]) - goal_tip))
    window = VIBRATION_PERIODS * 2 * np.pi / w
    hold = holding_torque(arm, q_goal, payload_mass)
    sim = arm.simulate(X_end, [0.0, window], hold[None, :], payload_mass, payload_inertia, torque="hold",
                       rtol=rtol, atol=1e-12, samples_per_interval=samples)
    return float(np.linalg.norm(sim.tip_path - goal_tip, axis=1).max())


def _physical_failures(problem: Problem, tip_dev: float, vibration: float, peak: float,
                       tip_tol: float) -> list[tuple[str, str]]:
    """Why a re-simulation does not hold at the end effector, as (check, reason) pairs: the tip
    at t_f farther from the goal than tip_tol [m], ringing or drifting after t_f beyond
    tip_tol, the peak tip deflection [m] over d_max. NaN fails its check.

    The tip speed at t_f is reported, not judged: precision is a position. A slow motion left
    at t_f shows as the tip's excursion in the window after it; a fast mode's speed says
    nothing of precision (a stiff link, EI 2e4 N m^2, 0.2 kg m^2 hub: on three modes its tip
    rings at 8.8 mm/s with 0.5 mm of excursion, within the 1.1 mm tolerance)."""
    out = []
    if not tip_dev <= tip_tol:
        out.append(("final_state", f"tip {tip_dev:.3g} m from the goal at t_f (tolerance {tip_tol:.3g} m)"))
    if not vibration <= tip_tol:
        out.append(("final_state", f"tip rings or drifts up to {vibration:.3g} m from the goal after t_f "
                                   f"(tolerance {tip_tol:.3g} m)"))
    if problem.d_max is not None and not peak <= problem.d_max * (1 + D_MAX_ALLOWANCE):
        out.append(("tip_deflection", f"peak tip deflection {peak:.5g} m > d_max {problem.d_max:.5g} m"))
    return out


def refined_arm(arm: Arm, extra_modes: int = REFINED_MODES) -> Arm | None:
    """The same arm with extra_modes more clamped-free modes on every flexible link (at most
    MAX_MODES_PER_LINK); rigid links (modes = 0) stay rigid. None when no link is flexible or
    nothing is added."""
    refined = arm.with_modes(lambda n: n + extra_modes)
    if extra_modes <= 0 or all(a.modes == b.modes for a, b in zip(refined.links, arm.links)):
        return None
    return refined


def verify_refined(problem: Problem, torques: np.ndarray, payload_mass: float, payload_inertia: float,
                   extra_modes: int | None = None, rtol: float = 1e-9, samples_per_interval: int | None = None,
                   torque_violation_allowed: float | None = None) -> RefinedVerification | None:
    """Re-simulate the torques on the refined model (refined_arm: extra_modes, None: REFINED_MODES, more modes per
    flexible link) and judge the end state against the same tolerances as verify: the joint
    angles and speeds are the optimised model's, the modal coordinates the refined model's own,
    at rest at the start; at t_f each link's tip deflection (the sum of its modal tip
    deflections, what a one-mode coordinate is) and its rate are compared with the goal's zero. Reports besides the tip
    deviation from the goal tip point [m], the tip speed [m/s] and the largest joint speed
    [rad/s] at t_f, the peak tip deflection (judged against d_max as in verify) and the worst
    motor-bound excess at the samples (judged against the same allowance). None when the arm
    has no flexible link (nothing to refine).

    The verdict (RefinedVerification.holds) is the end effector's: the same torques commanded
    to motors that saturate on their torque-speed lines (Arm.simulate's motors: the refined
    joints ring faster than the optimised ones, and a DC motor delivers no more than its line
    at the joint's speed), re-simulated on the refined model; it holds when the tip ends within
    tip_tolerances of the goal point, stays there for VIBRATION_PERIODS periods of the
    slowest mode after t_f, and stays within d_max (the delivered_* fields and
    tip_residual_vibration). The other fields are of the command as given: the modal residuals
    (`verified`, `reasons`), tip_deviation, tip_speed, joint_speed, the peak tip deflection and
    the worst excess of the command over the motor bounds.

    The refined model's highest mode is much faster than the optimised one's (the massless-hub
    paper arm: 298 rad/s free-joint with one mode per link, 3297 rad/s with three); the adaptive
    integrator shortens its own steps for it, so the same rtol serves and no smaller step needs
    setting: on the result of examples/paper_two_link.toml the three-mode end state changes by
    less than 1e-7 relative between rtol 1e-9 and 1e-11, and the simulation takes ~0.1 s. The motor bounds and the deflection are sampled as in verify
    (samples_per_interval); between the samples the refined joints may ring faster still."""
    torques = check_torques(problem, torques)
    arm = refined_arm(problem.arm, REFINED_MODES if extra_modes is None else int(extra_modes))
    if arm is None:
        return None
    if samples_per_interval is None:
        samples_per_interval = min(max(8, problem.n_sub_used), 64)
    S = samples_per_interval
    n, n1 = arm.n_links, arm.n_coordinates
    allowed = 1e-3 * float(problem.K1.min()) if torque_violation_allowed is None else float(torque_violation_allowed)
    tol = dict(zip(GROUPS, problem.imposed_final_tolerance))
    modes = [l.modes for l in arm.links]
    X0 = np.zeros(2 * n1)
    X0[:n] = problem.X_initial[:n]
    X0[n1:n1 + n] = problem.X_initial[problem.arm.n_coordinates:problem.arm.n_coordinates + n]
    Xf = np.zeros(2 * n1)
    Xf[:n] = problem.X_final[:n]
    goal_tip = arm.tip_position(Xf[:n1])
    nan = float("nan")
    try:
        sim = arm.simulate(X0, problem.t, torques, payload_mass, payload_inertia,
                           torque="linear" if problem.linear_torque else "hold", rtol=rtol, atol=1e-12,
                           samples_per_interval=S)
    except (RuntimeError, ValueError) as exc:
        why = [f"the refined re-simulation failed: {exc}"]
        tip_tol, speed_tol = tip_tolerances(problem)
        return RefinedVerification(modes=modes, rtol=rtol, final_error={g: nan for g in GROUPS}, final_tolerance=tol,
                                   tip_deviation=nan, tip_speed=nan, joint_speed=nan, peak_tip_deflection=nan,
                                   d_max=problem.d_max, worst_torque_violation=nan, torque_violation_allowed=allowed,
                                   verified=False, reasons=why, failed=["simulation"], tip_residual_vibration=nan,
                                   tip_tolerance=tip_tol, tip_speed_tolerance=speed_tol, holds=False,
                                   holds_reasons=why, holds_failed=["simulation"])
    XT = sim.states[-1]
    e = np.abs(XT - Xf)
    # Each link's modal tip deflections sum to its tip deflection, the quantity the optimised
    # model's (one-mode) coordinate is: compare the sums, link by link, and their rates.
    link_of = np.repeat(np.arange(n), modes)
    link_sum = lambda v: np.abs(np.bincount(link_of, weights=v, minlength=n))[np.asarray(modes) > 0]  # noqa: E731
    parts = {"joint_position": e[:n], "joint_velocity": e[n1:n1 + n], "deflection": link_sum(XT[n:n1]),
             "deflection_rate": link_sum(XT[n1 + n:])}
    errors = {k: float(v.max()) if v.size else 0.0 for k, v in parts.items()}
    peak = float(sim.tip_deflection.max())
    worst = torque_excess(problem, torques, sim.states[:, n1:n1 + n], S)
    failures = _failures(problem, errors, tol, peak, worst, allowed)
    tip_dev = float(np.linalg.norm(sim.tip_path[-1] - goal_tip))
    tip_speed = float(np.linalg.norm(arm.tip_jacobian(XT[:n1]) @ XT[n1:]))
    joint_speed = float(np.abs(XT[n1:n1 + n]).max())
    # The verdict: the same torques commanded to motors that saturate on their torque-speed
    # lines (what the motors deliver), judged at the end effector.
    physical: list[tuple[str, str]] = []
    tip_delivered = speed_delivered = vibration = peak_delivered = nan
    try:
        delivered = sim if not problem.torque_limits else arm.simulate(
            X0, problem.t, torques, payload_mass, payload_inertia,
            torque="linear" if problem.linear_torque else "hold", rtol=rtol, atol=1e-12, samples_per_interval=S,
            motors=problem.motors)
        XD = delivered.states[-1]
        tip_delivered = float(np.linalg.norm(delivered.tip_path[-1] - goal_tip))
        speed_delivered = float(np.linalg.norm(arm.tip_jacobian(XD[:n1]) @ XD[n1:]))
        peak_delivered = float(delivered.tip_deflection.max())
        vibration = tip_residual_vibration(arm, XD, problem.q_goal, goal_tip, payload_mass, payload_inertia, rtol)
    except (RuntimeError, ValueError) as exc:
        physical.append(("simulation", f"the refined simulation with saturating motors failed: {exc}"))
    tip_tol, speed_tol = tip_tolerances(problem)
    physical += _physical_failures(problem, tip_delivered, vibration, peak_delivered, tip_tol)
    return RefinedVerification(modes=modes, rtol=rtol, final_error=errors, final_tolerance=tol, tip_deviation=tip_dev,
                               tip_speed=tip_speed, joint_speed=joint_speed, peak_tip_deflection=peak,
                               d_max=problem.d_max, worst_torque_violation=worst, torque_violation_allowed=allowed,
                               verified=not failures, reasons=[f[1] for f in failures], failed=_checks(failures),
                               delivered_tip_deviation=tip_delivered, delivered_tip_speed=speed_delivered,
                               delivered_peak_tip_deflection=peak_delivered,
                               tip_residual_vibration=vibration, tip_tolerance=tip_tol, tip_speed_tolerance=speed_tol,
                               holds=not physical, holds_reasons=[f[1] for f in physical],
                               holds_failed=_checks(physical))


def warn_refined(r: RefinedVerification | None) -> str | None:
    """Warn (warnings.warn and the 'flexdlcc' logger) when the result does not hold on the
    refined model (RefinedVerification.holds); the text, or None."""
    if r is None or r.holds:
        return None
    text = (f"the result does not hold on the refined model ({'/'.join(map(str, r.modes))} modes per link, "
            "saturating motors): " + "; ".join(r.holds_reasons) + " (the optimised model's result and status "
            "stand; more modes in the problem's arm would optimise for it: flexdlcc.converge)")
    _log.warning("%s", text)
    warnings.warn(text, stacklevel=4)
    return text


def verify(problem: Problem, torques: np.ndarray, payload_mass: float, payload_inertia: float,
           discrete_states: np.ndarray, rtol: float = 1e-9, samples_per_interval: int | None = None,
           torque_violation_allowed: float | None = None, refined_modes: int | None = None) -> Verification:
    """Re-simulate with the continuous model and check final-state tolerances, d_max (0.1%
    allowed) and the motor bounds; refined_modes > 0 (None: REFINED_MODES = 2, which solve()
    uses; set flexdlcc.verify.REFINED_MODES = 0 to turn it off there): re-simulate on the
    refined model too (verify_refined: Verification.refined, which does not change `verified`;
    a refined check that fails warns, warn_refined). torque_violation_allowed [N m] defaults
    to 1e-3 of the smallest stall torque (the LP imposes the bounds at the grid and sub-step
    points).
    samples_per_interval: where the motor bounds and the tip deflection are checked; None:
    the discrete map's sub-steps, 8 to 64 (on the paper arm the joint speeds ring at 298 rad/s
    and 8 samples per interval missed a 0.011 N m violation between them)."""
    torques = check_torques(problem, torques)  # torques of another problem are an error, not "not verified"
    extra = REFINED_MODES if refined_modes is None else int(refined_modes)

    def refined(T: np.ndarray) -> RefinedVerification | None:
        if extra <= 0:
            return None
        r = verify_refined(problem, T, payload_mass, payload_inertia, extra, rtol, samples_per_interval,
                           torque_violation_allowed)
        warn_refined(r)
        return r
    if samples_per_interval is None:
        samples_per_interval = min(max(8, problem.n_sub_used), 64)
    arm = problem.arm
    n, n1 = arm.n_links, arm.n_coordinates
    allowed = 1e-3 * float(problem.K1.min()) if torque_violation_allowed is None else float(torque_violation_allowed)
    tol = dict(zip(GROUPS, problem.imposed_final_tolerance))  # inf: not imposed (given path)
    try:
        sim = arm.simulate(problem.X_initial, problem.t, torques, payload_mass, payload_inertia,
                           torque="linear" if problem.linear_torque else "hold", rtol=rtol, atol=1e-12,
                           samples_per_interval=samples_per_interval)
    except (RuntimeError, ValueError) as exc:
        # An iterate the continuous model cannot follow (e.g. a step-size underflow) is not
        # verified; the solve reports it instead of failing.
        nan = float("nan")
        return Verification(rtol=rtol, final_error={g: nan for g in GROUPS}, final_tolerance=tol,
                            peak_tip_deflection=nan, d_max=problem.d_max, residual_vibration=nan,
                            worst_torque_violation=nan, torque_violation_allowed=allowed, discretisation_gap=nan,
                            verified=False, reasons=[f"the continuous re-simulation failed: {exc}"],
                            failed=["simulation"],
                            refined=refined(torques))
    S = samples_per_interval
    errors = group_errors(problem, sim.states[-1])
    peak = float(sim.tip_deflection.max())
    worst = torque_excess(problem, torques, sim.states[:, n1:n1 + n], S)
    failures = _failures(problem, errors, tol, peak, worst, allowed)

    gap = float(np.abs(sim.states[::S] - discrete_states).max())
    path_error = path_deviation = None
    if problem.q_path is not None:
        # The LP holds the joint angles within eps_path of the path at the grid points; the
        # continuous model may differ from the discrete map there by the gap.
        path_error = float(np.abs(sim.states[::S, :n] - problem.q_path).max())
        if callable(problem.path):  # between the grid points too (reported, not judged)
            idx = np.arange(0, sim.t.size, max(1, sim.t.size // 20000))  # an IK per sample: cap them
            q_d = joint_path(arm, problem.path, sim.t[idx], problem.q_start)
            path_deviation = float(np.abs(sim.states[idx, :n] - q_d).max())
        if path_error > problem.eps_path + gap:
            failures.append(("path", f"path error {path_error:.3g} rad > eps_path {problem.eps_path:.3g} rad + "
                                     f"discretisation gap {gap:.2g}"))
    resid = residual_vibration(problem, sim.states[-1], payload_mass, payload_inertia)
    return Verification(rtol=rtol, final_error=errors, final_tolerance=tol, peak_tip_deflection=peak,
                        d_max=problem.d_max, residual_vibration=resid, worst_torque_violation=worst,
                        torque_violation_allowed=allowed, discretisation_gap=gap,
                        verified=not failures, reasons=[f[1] for f in failures], failed=_checks(failures),
                        path_error=path_error,
                        path_deviation=path_deviation, refined=refined(torques))
