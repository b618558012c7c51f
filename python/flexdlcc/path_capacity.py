"""The capacity along a given path, in continuous time (docs/method.md §4.6.1).

With the joints on a given path q_p(t), nothing is left to choose but the payload: the modal
coordinates follow the path's excitation (their equations carry no torque) and the motor
torques are what it takes, tau(t) = M_qq q_p'' + M_qd delta'' + c_q + (K z + dV_g/dz)_q, with
delta'' = -M_dd^{-1} Q_d(z, z', [q_p'', 0]). The capacity is the largest payload whose torques
stay inside the motor lines at every instant (and whose tip stays inside d_max, and whose end
state meets the final tolerances where the problem imposes them): on a rigid arm tau is
affine in the payload and the capacity a closed form; on a flexible one it is a root of the
smallest margin, found with scipy's brentq on re-simulations of the modal equations (rtol
1e-10).

It is the grid-free, tube-free version of the ILP's given-path problem, which holds the joints
within eps_path of the path at the grid points only. That tube is not a detail: on the rigid
paper path it lets the ILP ease the end, where the motor binds, and its answers stay 24 %
above the continuous capacity however fine the grid (docs/method.md §4.6.1).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _core
from . import _validate as V
from .kinematics import joint_path
from .problem import Problem, rigid_counterpart
from .serialise import plain_data

__all__ = ["PathCapacity", "path_capacity", "joint_motion", "path_torques_continuous", "SAMPLES"]

#: Samples of the motion at which the bounds are judged (evenly spaced over [t_start, t_final],
#: end points included); around the three lowest local minima of each margin the motion is
#: sampled again REFINE times finer, so a minimum between samples is found to O((dt/REFINE)^2).
SAMPLES = 2001
REFINE = 40
#: Joint-path samples the quintic spline goes through (a callable tip path). On the paper path
#: the rigid capacity, bound at the path's end, is then 3.7e-7 of itself from the analytic
#: joint motion's (the spline's second derivative is least accurate at the ends).
PATH_SAMPLES = 4001
#: Relative tolerance on the payload of a flexible arm's root search.
MASS_RTOL = 1e-7


@dataclass
class PathCapacity:
    """The capacity along a given path in continuous time (`path_capacity`).

    payload_mass [kg]: the largest payload (0.0 with feasible False when not even 0 kg can
    follow the path); binding: what limits it, {'family': 'torque_bound' | 'tip_deflection'
    | 'final_state' | 'payload_max', 'joint': index or None, 't': time [s] or None};
    feasible: a payload >= 0 follows the path within the bounds; rigid: the arm has no modes
    (closed form) or not (root search on re-simulations, `simulations` of them); t [s],
    torques [N m] (len(t), n), joint_speeds [rad/s] (len(t), n), tip_deflection [m] (len(t),)
    at the capacity; final_error: max over the final-state groups of w |X(t_f) - X_f| / tol
    (path_end 'impose'; None otherwise); seconds: wall time; searched: the (payload [kg],
    smallest margin) pairs evaluated, by payload (the margin need not fall monotonically with
    the payload on a flexible arm: the paper arm's dips to 0.11 at 0.5 kg and climbs again)."""

    payload_mass: float
    binding: dict
    feasible: bool
    rigid: bool
    t: np.ndarray = field(repr=False)
    torques: np.ndarray = field(repr=False)
    joint_speeds: np.ndarray = field(repr=False)
    tip_deflection: np.ndarray = field(repr=False)
    final_error: float | None = None
    simulations: int = 0
    seconds: float = 0.0
    searched: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """Plain data (JSON-serialisable), the arrays as lists."""
        return plain_data({k: getattr(self, k) for k in self.__dataclass_fields__})

    def text(self) -> str:
        """One line: the capacity, what binds it and how it was found."""
        b = self.binding
        where = b["family"].replace("_", " ")
        if b.get("joint") is not None:
            where += f" of joint {b['joint'] + 1}"
        if b.get("t") is not None:
            where += f" at t = {b['t']:.4g} s"
        how = ("closed form (rigid arm)" if self.rigid
               else f"{self.simulations} re-simulation{'s' if self.simulations != 1 else ''}")
        if not self.feasible:
            return f"no payload follows the path: {where} is broken even at 0 kg ({how})"
        return f"capacity along the path {self.payload_mass:.6g} kg, bound by the {where} ({how}, {self.seconds:.2g} s)"


def joint_motion(problem: Problem, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The given path's joint angles [rad], speeds [rad/s] and accelerations [rad/s^2] at times
    t (each (len(t), n)). A callable tip path is followed by inverse kinematics at PATH_SAMPLES
    times and a quintic spline through them; an array path (the grid points only) by the
    clamped cubic spline through its points that the ILP's path start uses."""
    from scipy.interpolate import CubicSpline, make_interp_spline
    if problem.q_path is None:
        raise ValueError("path_capacity needs a problem with a given path (Problem.path)")
    if callable(problem.path):
        ts = np.linspace(problem.t_start, problem.t_final, PATH_SAMPLES)
        spline = make_interp_spline(ts, joint_path(problem.arm, problem.path, ts, problem.q_start), k=5, axis=0)
    else:
        spline = CubicSpline(problem.t, problem.q_path, axis=0, bc_type="clamped")
    return spline(t), spline(t, 1), spline(t, 2)


def joint_spline(problem: Problem) -> Any:
    """q, q', q'' of the given path as one quintic spline of 3 n columns through PATH_SAMPLES
    times (`joint_motion`): one evaluation per right-hand side, and one inverse-kinematics pass
    per problem however many payloads are tried."""
    from scipy.interpolate import make_interp_spline
    ts = np.linspace(problem.t_start, problem.t_final, PATH_SAMPLES)
    return make_interp_spline(ts, np.hstack(joint_motion(problem, ts)), k=5, axis=0)


def _rigid_forces(problem: Problem, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, mp: float) -> np.ndarray:
    """Joint torques (len, n) of the rigid pose on the motion (deflections and their rates 0)."""
    arm, n, n1 = problem.arm, problem.arm.n_links, problem.arm.n_coordinates
    z, zd, zdd = (np.zeros(n1) for _ in range(3))
    out = np.empty_like(q)
    for k in range(len(q)):  # a one-off evaluation of the continuous motion, not an iteration
        z[:n], zd[:n], zdd[:n] = q[k], qd[k], qdd[k]
        out[k] = _core.inverse_dynamics(arm.core, z, zd, zdd, mp, problem.payload_inertia)[:n]
    return out


class PathMotion:
    """The arm on the given path at one payload [kg]: the joints prescribed, the modal
    coordinates integrated from the problem's initial state (scipy's solve_ivp, DOP853, rtol
    1e-10) under delta'' = -M_dd^{-1} Q_d(z, z', [q_p'', 0]), Q the generalised forces
    (Arm.inverse_dynamics) at zero modal acceleration; `at(t)` evaluates it."""

    def __init__(self, problem: Problem, payload_mass: float, motion: Any = None) -> None:
        from scipy.integrate import solve_ivp
        self.problem, self.mp = problem, float(payload_mass)
        arm, n, n1 = problem.arm, problem.arm.n_links, problem.arm.n_coordinates
        self.n, self.n1 = n, n1
        self.motion = joint_spline(problem) if motion is None else motion
        self.sol = None
        if n1 == n:
            return
        z, zd, zdd = (np.zeros(n1) for _ in range(3))
        mp, Ip = self.mp, problem.payload_inertia

        def rhs(t: float, y: np.ndarray) -> np.ndarray:
            m = self.motion(t)
            z[:n], z[n:] = m[:n], y[:n1 - n]
            zd[:n], zd[n:] = m[n:2 * n], y[n1 - n:]
            zdd[:n] = m[2 * n:]
            Qd = _core.inverse_dynamics(arm.core, z, zd, zdd, mp, Ip)[n:]
            M = _core.mass_matrix(arm.core, z, mp, Ip)
            return np.concatenate([y[n1 - n:], -np.linalg.solve(M[n:, n:], Qd)])

        X0 = problem.X_initial
        y0 = np.concatenate([X0[n:n1], X0[n1 + n:]])
        sol = solve_ivp(rhs, (problem.t_start, problem.t_final), y0, method="DOP853", rtol=1e-10, atol=1e-13,
                        dense_output=True)
        if not sol.success:
            raise RuntimeError(f"path_capacity: the modal response at {mp:g} kg did not integrate: {sol.message}")
        self.sol = sol

    def at(self, t: np.ndarray) -> dict:
        """At times t [s]: 't', 'torques' [N m] and 'joint_speeds' [rad/s] (len(t), n), 'states'
        (len(t), 2 n1) and 'tip_deflection' [m] (len(t),), the tip's distance from the rigid
        pose's tip."""
        p, n, n1 = self.problem, self.n, self.n1
        t = np.atleast_1d(np.asarray(t, dtype=float))
        m = self.motion(t)
        q, qd, qdd = m[:, :n], m[:, n:2 * n], m[:, 2 * n:]
        X = np.zeros((len(t), 2 * n1))
        X[:, :n], X[:, n1:n1 + n] = q, qd
        if self.sol is None:
            return {"t": t, "torques": _rigid_forces(p, q, qd, qdd, self.mp), "joint_speeds": qd, "states": X,
                    "tip_deflection": np.zeros(len(t))}
        y = self.sol.sol(t).T
        X[:, n:n1], X[:, n1 + n:] = y[:, :n1 - n], y[:, n1 - n:]
        tau, tip, zdd = np.empty((len(t), n)), np.empty(len(t)), np.zeros(n1)
        core, Ip = p.arm.core, p.payload_inertia
        for k in range(len(t)):  # a one-off evaluation of the continuous motion, not an iteration
            z, zd = X[k, :n1], X[k, n1:]
            zdd[:n], zdd[n:] = qdd[k], 0.0
            Qd = _core.inverse_dynamics(core, z, zd, zdd, self.mp, Ip)[n:]
            zdd[n:] = -np.linalg.solve(_core.mass_matrix(core, z, self.mp, Ip)[n:, n:], Qd)
            tau[k] = _core.inverse_dynamics(core, z, zd, zdd, self.mp, Ip)[:n]
            tip[k] = float(np.linalg.norm(_core.tip_deviation(core, z)[0]))
        return {"t": t, "torques": tau, "joint_speeds": qd, "states": X, "tip_deflection": tip}


    def grid_torques(self, samples: int = 16) -> np.ndarray:
        """The torques on the problem's grid [N m]: (m, n) each interval's mean (trapezoidal,
        `samples` sub-intervals) for held torques, (m + 1, n) the node values for linear ones."""
        p = self.problem
        if p.linear_torque:
            return self.at(p.t)["torques"]
        fine = np.linspace(p.t_start, p.t_final, samples * p.set_points + 1)
        tau = self.at(fine)["torques"]
        w = np.full(samples + 1, 1.0)
        w[[0, -1]] = 0.5
        blocks = np.stack([tau[k * samples:(k + 1) * samples + 1] for k in range(p.set_points)])
        return np.einsum("j,kjn->kn", w, blocks) / samples


def path_torques_continuous(problem: Problem, payload_mass: float, t: np.ndarray | None = None) -> dict:
    """The motion along the given path at payload_mass [kg] in continuous time (PathMotion.at)
    at times t [s] (None: SAMPLES evenly spaced over the motion)."""
    t = np.linspace(problem.t_start, problem.t_final, SAMPLES) if t is None else t
    return PathMotion(problem, payload_mass).at(t)


def _family_margins(problem: Problem, mo: dict) -> dict:
    """Per family, the margin at each sample of `mo` ((len(t),) arrays, > 0 inside) and the
    joint that sets it: motor lines per K1; the tip per d_max."""
    out = {}
    if problem.torque_limits:
        K1, K2 = problem.K1, problem.K2
        m = (K1 - np.abs(mo["torques"] + K2 * mo["joint_speeds"])) / K1  # -K1 - K2 qd <= tau <= K1 - K2 qd
        out["torque_bound"] = (m.min(axis=1), m.argmin(axis=1))
    if problem.d_max is not None and problem.arm.flexible:
        out["tip_deflection"] = (1.0 - mo["tip_deflection"] / problem.d_max, None)
    return out


def _margins(problem: Problem, motion: PathMotion) -> tuple[list[tuple[float, dict]], dict]:
    """(margin, where) per constraint family (> 0 inside) and the motion at the samples. Each
    path family's margin is its least over SAMPLES times and, around its three lowest local
    minima, REFINE times finer; the final state's per tolerance (path_end 'impose')."""
    p = problem
    t = np.linspace(p.t_start, p.t_final, SAMPLES)
    mo = motion.at(t)
    out = []
    for family, (m, joint) in _family_margins(p, mo).items():
        interior = np.r_[True, m[1:] <= m[:-1]] & np.r_[m[:-1] <= m[1:], True]  # local minima (ends too)
        k = int(m.argmin())
        best = (float(m[k]), float(t[k]), None if joint is None else int(joint[k]))  # margin, time, joint
        for k in np.flatnonzero(interior)[np.argsort(m[interior])[:3]]:
            fine = np.linspace(t[max(k - 1, 0)], t[min(k + 1, len(t) - 1)], 2 * REFINE + 1)
            mf, jf = _family_margins(p, motion.at(fine))[family]
            i = int(mf.argmin())
            if mf[i] < best[0]:
                best = (float(mf[i]), float(fine[i]), None if jf is None else int(jf[i]))
        out.append((best[0], {"family": family, "joint": best[2], "t": best[1]}))
    err = _final_error(p, mo)
    if err is not None:
        out.append((1.0 - err, {"family": "final_state", "joint": None, "t": float(t[-1])}))
    return out, mo


def _final_error(problem: Problem, motion: dict) -> float | None:
    """max w |X(t_f) - X_f| / tol over the imposed final-state components (None: none imposed)."""
    tol = problem.tolerance_vector()
    imposed = np.isfinite(tol)
    if problem.path_end != "impose" or not imposed.any():
        return None
    e = problem.final_weights() * np.abs(motion["states"][-1] - problem.X_final)
    return float(np.max(e[imposed] / tol[imposed]))


def path_capacity(problem: Problem, payload_upper: float | None = None) -> PathCapacity:
    """The largest payload [kg] the arm carries along the problem's given path in continuous
    time (module docstring): the motor lines at every one of SAMPLES instants, d_max on the
    tip's deflection, the final tolerances where path_end is 'impose', and the problem's
    payload_max. Rigid arm: the torques are affine in the payload, so the capacity is the
    smallest crossing over the samples (exact to the sampling). Flexible arm: brentq on the
    smallest margin between the last payload found inside and the first found outside, from
    payload_upper (None: the problem's payload_max, or the rigid counterpart's capacity)
    doubled until the margin turns negative; payloads inside again beyond that one (the
    margin need not be monotone) are not sought."""
    t0 = time.perf_counter()
    rigid = not problem.arm.flexible
    cap = math.inf if problem.payload_max is None else problem.payload_max
    sims = [0]
    searched: list = []
    spline = joint_spline(problem)

    seen: dict = {}

    def smallest(mp: float) -> tuple[float, dict, dict]:
        """The smallest margin at payload mp, where it is, the motion (each payload once)."""
        if mp not in seen:
            sims[0] += 0 if rigid else 1
            ms, mo = _margins(problem, PathMotion(problem, mp, spline))
            m, where = min(ms, key=lambda a: a[0]) if ms else (math.inf, {"family": "payload_max", "joint": None, "t": None})
            searched.append((float(mp), float(m)))
            seen[mp] = (m, where, mo)
        return seen[mp]

    def result(mp: float, where: dict, feasible: bool, mo: dict | None = None) -> PathCapacity:
        mo = smallest(mp)[2] if mo is None else mo
        return PathCapacity(mp, where, feasible, rigid, mo["t"], mo["torques"], mo["joint_speeds"],
                            mo["tip_deflection"], _final_error(problem, mo), sims[0], time.perf_counter() - t0,
                            sorted(searched))

    m0, where0, mo0 = smallest(0.0)
    if m0 < 0:
        return result(0.0, where0, False, mo0)
    if rigid:
        mp, where = _affine_capacity(problem, spline)
        if mp >= cap:
            return result(cap, {"family": "payload_max", "joint": None, "t": None}, True)
        return result(mp, where, True)
    from scipy.optimize import brentq
    if payload_upper is not None:
        hi = min(V.positive(payload_upper, "payload_upper"), cap)
    elif math.isfinite(cap):
        hi = cap
    else:
        hi = max(1e-3, min(_affine_capacity(rigid_counterpart(problem), spline)[0], 1e6))
    lo = 0.0
    for _ in range(40):  # bracket the root: double until the margin is negative
        m_hi, _, _ = smallest(hi)
        if m_hi < 0 or hi >= cap:
            break
        lo, hi = hi, min(2 * hi, cap)
    if m_hi >= 0:
        where = {"family": "payload_max", "joint": None, "t": None}
        return result(min(hi, cap), where, True)
    brentq(lambda x: smallest(x)[0], lo, hi, xtol=MASS_RTOL * hi, rtol=MASS_RTOL)
    # the heaviest payload tried whose margin is not negative: within xtol of the crossing
    mp = max(x for x, (m, _, _) in seen.items() if m >= 0 and x <= hi)
    m, where, mo = seen[mp]
    return result(mp, where, True, mo)


def _affine_capacity(problem: Problem, spline: Any) -> tuple[float, dict]:
    """The rigid capacity: tau(mp) = tau0 + mp b at SAMPLES x REFINE / 4 instants (a rigid
    evaluation is cheap), each motor line crossed at mp = (bound - tau0) / b where b moves
    towards it; the smallest crossing and where."""
    if not problem.torque_limits:
        return math.inf, {"family": "payload_max", "joint": None, "t": None}
    motion = PathMotion(problem, 0.0, spline)
    mo = motion.at(np.linspace(problem.t_start, problem.t_final, (SAMPLES - 1) * REFINE // 4 + 1))
    t, qd, tau0 = mo["t"], mo["joint_speeds"], mo["torques"]
    m = motion.motion(t)
    n = problem.arm.n_links
    b = _rigid_forces(problem, m[:, :n], qd, m[:, 2 * n:], 1.0) - tau0
    K1, K2 = problem.K1, problem.K2
    hi, lo = K1 - K2 * qd, -K1 - K2 * qd
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(b > 0, (hi - tau0) / b, np.inf)
        down = np.where(b < 0, (lo - tau0) / b, np.inf)
    cross = np.minimum(up, down)
    k, j = np.unravel_index(int(np.argmin(cross)), cross.shape)
    return float(cross[k, j]), {"family": "torque_bound", "joint": int(j), "t": float(t[k])}
