#!/usr/bin/env python3
"""Peer solution of the maximum-payload problem with CasADi + IPOPT (direct multiple shooting).

Same problem as flexdlcc.solve: the paper arm (flexdlcc.cases.paper_two_link(), 2 links, 1
mode each, d_max None) and its rigid counterpart, the problem's own discretisation (rk4,
torque held per interval, problem.n_sub_used sub-steps per interval), the motor torque-speed
bounds at the same points as flexdlcc's LP (both ends of each interval and the same interior
sub-step points), final state within lp_tolerance_fraction x the final tolerances (the box
flexdlcc's LP aims at), payload >= 0, objective max m_p.

The CasADi dynamics is a port of bench/numpy_reference.NumpyArm (same link constants from
arm.link_constants), checked against the C++ arm.state_derivative at random states.

Both answers are then judged by the same yardstick: flexdlcc's own discrete rollout
(arm.core.rollout) and its continuous verification (flexdlcc.verify.verify).

Shooting: state variables at every grid point and at every rk4 sub-step (the interval map
split into its sub-steps; one rk4-step Function mapped over all m n_sub sub-steps). The
grid-points-only form (one Function for the whole interval map, F.map(m)) is kept as
solve_ipopt(..., shooting='interval') but is far too slow at n_sub = 136 (see peer.md).
Extra rows (--strict-at, default m = 30): IPOPT with the motor bounds at every sub-step point.
solve_ipopt also models a tip-deflection bound (problem.d_max, not used by main()): flexdlcc's
tip polygon at its points (CasadiArm.tip_functions, checked against arm.tip_paths by tip_check),
and, with objective='final_slack' (and payload_fixed), the feasibility problem.
flexdlcc runs in a forked child with a soft (callback) and a hard (kill) wall-time cap.

CasADi is an optional bench dependency:   pip install casadi      (3.8.x, PyPI)

Run:   cd /work/main && PYTHONPATH=python python3 bench/peer_casadi.py [--quick]
       --quick: m = 30 only (development).
Writes bench/results/peer.md, bench/results/peer.json, bench/results/peer_solutions.npz.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

try:
    import casadi as ca
except ImportError:  # pragma: no cover
    sys.exit("bench/peer_casadi.py needs CasADi (optional bench dependency): pip install casadi  "
             "(CasADi 3.8.x from PyPI ships IPOPT with MUMPS)")

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "python"))

import flexdlcc  # noqa: E402
from flexdlcc import _core  # noqa: E402
from flexdlcc import cases  # noqa: E402
from flexdlcc.solver import SolverOptions, initial_torques, rigid_counterpart  # noqa: E402
from flexdlcc.verify import verify, GROUPS  # noqa: E402
from numpy_reference import NumpyArm  # noqa: E402

RESULTS = os.path.join(HERE, "results")


# ------------------------------------------------------------------------------------------
# The arm's state derivative in CasADi SX: a port of numpy_reference.NumpyArm
# ------------------------------------------------------------------------------------------
class CasadiArm:
    """CasADi (SX) port of bench/numpy_reference.NumpyArm: the same equations (world-frame
    chain, M = sum int mu J^T J + tip, b = inertia forces at z'' = 0 + K z + D z'), the same
    modal constants (from arm.link_constants via NumpyArm). The solve M z'' = rhs is a
    symbolic Cholesky factorisation (ca.chol) and two triangular solves (ca.solve), or
    CasADi's generic symbolic ca.solve (QR) with solve='qr'."""

    def __init__(self, arm, solve: str = "chol") -> None:
        ref = NumpyArm(arm)
        self.n, self.n1 = ref.n, ref.n1
        self.tip_mass, self.tip_inertia = ref.tip_mass, ref.tip_inertia
        self.gravity = ca.DM(ref.gravity)
        self.links = ref.links
        self.solve_method = solve
        for lk in self.links:  # E_i (N x n1) selects link i's modal coordinates
            E = np.zeros((lk["N"], self.n1))
            for k in range(lk["N"]):
                E[k, lk["first"] + k] = 1.0
            lk["E"] = ca.DM(E)

    def _chain(self, z, zd):
        n1 = self.n1
        Jp = ca.SX.zeros(2, n1)
        JA = ca.SX.zeros(n1, 1)
        A = 0
        pdd0 = -self.gravity
        frames = []
        for i, lk in enumerate(self.links):
            N, f, L = lk["N"], lk["first"], lk["L"]
            A = A + z[i]
            ei = np.zeros((n1, 1))
            ei[i] = 1.0
            JA = JA + ca.DM(ei)
            Ad = ca.dot(JA, zd)
            t = ca.vertcat(ca.cos(A), ca.sin(A))
            nrm = ca.vertcat(-ca.sin(A), ca.cos(A))
            frames.append((t, nrm, Jp, JA, Ad, pdd0))
            if N:
                d, dd = z[f:f + N], zd[f:f + N]
                e, ed = ca.sum1(d), ca.sum1(dd)
            else:
                e = ed = 0
            Jp = Jp + ca.mtimes(L * nrm - e * t, JA.T)
            if N:
                Jp = Jp + ca.mtimes(ca.repmat(nrm, 1, N), lk["E"])
            pdd0 = pdd0 - Ad ** 2 * (L * t + e * nrm) - 2.0 * Ad * ed * t
            if N:
                slope = ca.DM(lk["slope"])
                A = A + ca.dot(slope, d)
                JA = JA + ca.mtimes(lk["E"].T, slope)
        Ad = ca.dot(JA, zd)
        return frames, (Jp, JA, Ad, pdd0)

    def mass_matrix(self, z, mp, Ip):
        n1 = self.n1
        M = ca.SX.zeros(n1, n1)
        frames, (Jt, JAt, _, _) = self._chain(z, ca.SX.zeros(n1, 1))
        for i, (lk, (t, nrm, Jp, JA, _, _)) in enumerate(zip(self.links, frames)):
            N = lk["N"]
            if N:
                d = z[lk["first"]:lk["first"] + N]
                S, Mphi = ca.DM(lk["S"]), ca.DM(lk["Mphi"])
                cy = ca.dot(S, d)
                wMw = ca.mtimes([d.T, Mphi, d])
            else:
                cy = wMw = 0
            M = M + lk["mass"] * ca.mtimes(Jp.T, Jp)
            v = ca.mtimes(Jp.T, lk["Sx"] * nrm - cy * t)
            M = M + ca.mtimes(v, JA.T) + ca.mtimes(JA, v.T)
            M = M + (lk["Ixx"] + wMw) * ca.mtimes(JA, JA.T)
            if N:
                cross = ca.mtimes(ca.mtimes(Jp.T, nrm), S.T) + ca.mtimes(JA, ca.DM(lk["Sxk"]).T)
                E = lk["E"]
                M = M + ca.mtimes(cross, E) + ca.mtimes(E.T, cross.T) + ca.mtimes([E.T, Mphi, E])
            if i > 0 and lk["hub_mass"] > 0:
                M = M + lk["hub_mass"] * ca.mtimes(Jp.T, Jp)
            if lk["hub_inertia"] > 0:
                M = M + lk["hub_inertia"] * ca.mtimes(JA, JA.T)
        mt, It = mp + self.tip_mass, Ip + self.tip_inertia
        return M + mt * ca.mtimes(Jt.T, Jt) + It * ca.mtimes(JAt, JAt.T)

    def bias(self, z, zd, mp, Ip):
        b = ca.SX.zeros(self.n1, 1)
        frames, (Jt, _, _, pdd_tip) = self._chain(z, zd)
        for i, (lk, (t, nrm, Jp, JA, Ad, pdd0)) in enumerate(zip(self.links, frames)):
            N, f = lk["N"], lk["first"]
            if N:
                d, dd = z[f:f + N], zd[f:f + N]
                S = ca.DM(lk["S"])
                cy, cdy = ca.dot(S, d), ca.dot(S, dd)
                Md = ca.mtimes(ca.DM(lk["Mphi"]), d)
                ddMd = ca.dot(dd, Md)
            else:
                cy = cdy = ddMd = 0
            F = lk["mass"] * pdd0 - Ad ** 2 * (lk["Sx"] * t + cy * nrm) - 2.0 * Ad * cdy * t
            Mo = lk["Sx"] * ca.dot(nrm, pdd0) - cy * ca.dot(t, pdd0) + 2.0 * Ad * ddMd
            b = b + ca.mtimes(Jp.T, F) + JA * Mo
            if N:
                modal = (S * ca.dot(nrm, pdd0) - Ad ** 2 * Md + ca.mtimes(ca.DM(lk["K"]), d)
                         + ca.DM(lk["damping"]) * dd)
                b = b + ca.mtimes(lk["E"].T, modal)
            if i > 0 and lk["hub_mass"] > 0:
                b = b + lk["hub_mass"] * ca.mtimes(Jp.T, pdd0)
        return b + (mp + self.tip_mass) * ca.mtimes(Jt.T, pdd_tip)

    def _solve(self, M, rhs):
        if self.solve_method == "qr":
            return ca.solve(M, rhs)
        R = ca.chol(M)  # M = R^T R, R upper triangular (M is SPD)
        return ca.solve(R, ca.solve(R.T, rhs))

    def f_function(self) -> ca.Function:
        n, n1 = self.n, self.n1
        X = ca.SX.sym("X", 2 * n1)
        tau = ca.SX.sym("tau", n)
        mp, Ip = ca.SX.sym("mp"), ca.SX.sym("Ip")
        z, zd = X[:n1], X[n1:]
        rhs = -self.bias(z, zd, mp, Ip)
        rhs[:n] = rhs[:n] + tau
        zdd = self._solve(self.mass_matrix(z, mp, Ip), rhs)
        return ca.Function("f", [X, tau, mp, Ip], [ca.vertcat(zd, zdd)], ["X", "tau", "mp", "Ip"], ["Xdot"])

    def tip_functions(self) -> tuple[ca.Function, ca.Function]:
        """(tip(z) -> (p_tip, p_rigid), d(z) = p_tip - p_rigid), both SX, written out from the
        chain itself (not from _chain): link i's root angle A_i = sum_{k<=i} theta_k + the tip
        slopes of the links before it (slope . d_k), its tip at root + R(A_i) [L_i, e_i] with e_i
        the sum of its modal coordinates (shape functions 1 at the tip); the rigid pose is the
        same chain with all modal coordinates zero (angles sum_{k<=i} theta_k, tips at L_i)."""
        z = ca.SX.sym("z", self.n1)
        A = Ar = 0
        p = ca.SX.zeros(2, 1)
        pr = ca.SX.zeros(2, 1)
        for i, lk in enumerate(self.links):
            N, f, L = lk["N"], lk["first"], lk["L"]
            A = A + z[i]
            Ar = Ar + z[i]
            e = ca.sum1(z[f:f + N]) if N else 0
            p = p + ca.vertcat(L * ca.cos(A) - e * ca.sin(A), L * ca.sin(A) + e * ca.cos(A))
            pr = pr + L * ca.vertcat(ca.cos(Ar), ca.sin(Ar))
            if N:
                A = A + ca.dot(ca.DM(lk["slope"]), z[f:f + N])
        tip = ca.Function("tip", [z], [p, pr], ["z"], ["tip", "rigid"])
        dfun = ca.Function("tip_deflection", [z], [p - pr], ["z"], ["d"])
        return tip, dfun


def model_check(arm, samples: int = 200, seed: int = 0) -> dict:
    """max over random states of |f_casadi - f_C++| / |f_C++| (and the same for numpy and
    for CasADi's generic QR solve), f_C++ = arm.state_derivative."""
    rng = np.random.default_rng(seed)
    n, n1, ns = arm.n_links, arm.n_coordinates, arm.n_state
    f_chol = CasadiArm(arm, "chol").f_function()
    f_qr = CasadiArm(arm, "qr").f_function()
    na = NumpyArm(arm)
    worst = {"casadi_chol": 0.0, "casadi_qr": 0.0, "numpy": 0.0}
    for _ in range(samples):
        X = np.zeros(ns)
        X[:n] = rng.uniform(-np.pi, np.pi, n)
        X[n:n1] = rng.normal(scale=1e-2, size=n1 - n)       # deflections ~ 1 cm
        X[n1:n1 + n] = rng.normal(scale=3.0, size=n)         # joint speeds ~ 3 rad/s
        X[n1 + n:] = rng.normal(scale=0.3, size=n1 - n)      # deflection rates
        tau = rng.uniform(-0.63, 0.63, n)
        mp = rng.uniform(0.0, 2.0)
        ref = arm.state_derivative(X, tau, mp, 0.0)
        nr = np.linalg.norm(ref)
        worst["casadi_chol"] = max(worst["casadi_chol"], np.linalg.norm(np.array(f_chol(X, tau, mp, 0.0)).ravel() - ref) / nr)
        worst["casadi_qr"] = max(worst["casadi_qr"], np.linalg.norm(np.array(f_qr(X, tau, mp, 0.0)).ravel() - ref) / nr)
        worst["numpy"] = max(worst["numpy"], np.linalg.norm(na.state_derivative(X, tau, mp, 0.0) - ref) / nr)
    cond = [np.linalg.cond(arm.mass_matrix(np.r_[rng.uniform(-np.pi, np.pi, n), rng.normal(scale=1e-2, size=n1 - n)],
                                           rng.uniform(0, 2))) for _ in range(50)]
    return {"samples": samples, "max_rel_err": worst, "mass_matrix_cond_range": [float(min(cond)), float(max(cond))]}


def tip_check(arm, samples: int = 1000, seed: int = 2) -> dict:
    """max over random states of |tip_casadi - tip_C++|, |rigid tip| and |d_casadi - d_C++| [m]
    (C++: arm.tip_paths, d = tip - rigid tip), deflections ~1 cm and ~10 cm."""
    rng = np.random.default_rng(seed)
    n, n1, ns = arm.n_links, arm.n_coordinates, arm.n_state
    tipf, dfun = CasadiArm(arm).tip_functions()
    worst = {"tip": 0.0, "rigid_tip": 0.0, "deflection": 0.0}
    peak = 0.0
    X = np.zeros((samples, ns))
    X[:, :n] = rng.uniform(-np.pi, np.pi, (samples, n))
    X[:, n:n1] = rng.normal(scale=1e-2, size=(samples, n1 - n)) * np.where(rng.random((samples, 1)) < 0.5, 1.0, 10.0)
    X[:, n1:] = rng.normal(size=(samples, ns - n1))
    tip, rigid = arm.tip_paths(X)
    for k in range(samples):
        pt, pr = (np.array(v).ravel() for v in tipf(X[k, :n1]))
        d = np.array(dfun(X[k, :n1])).ravel()
        worst["tip"] = max(worst["tip"], float(np.abs(pt - tip[k]).max()))
        worst["rigid_tip"] = max(worst["rigid_tip"], float(np.abs(pr - rigid[k]).max()))
        worst["deflection"] = max(worst["deflection"], float(np.abs(d - (tip[k] - rigid[k])).max()))
        peak = max(peak, float(np.linalg.norm(tip[k] - rigid[k])))
    return {"samples": samples, "max_abs_err_m": worst, "largest_deflection_m": peak}


def tip_substeps(n_sub: int, points: int) -> list[int]:
    """Interior sub-steps k (1..n_sub-1: the state after k sub-steps of an interval) where
    flexdlcc's LP imposes the tip polygon with tip_substep_points = points
    (cpp/src/lp_assembly.cpp: tip_stride = ceil(S / points), k = tip_stride, 2 tip_stride, ...
    <= S = n_sub - 1; the motor-bound points use the same rule, interior_points)."""
    return [q + 1 for q in interior_points(n_sub, points)] if points > 0 else []


def polygon(d_max: float, sides: int) -> tuple[np.ndarray, float]:
    """Outward normals (sides x 2) and apothem of the regular polygon of `sides` sides inscribed in
    the circle of radius d_max, side s normal at angle 2 pi s / sides (as TipPolygon)."""
    ang = 2 * np.pi * np.arange(sides) / sides
    return np.column_stack([np.cos(ang), np.sin(ang)]), d_max * math.cos(math.pi / sides)


# ------------------------------------------------------------------------------------------
# Discretisation: rk4, torque held, n_sub sub-steps (as flexdlcc's discrete map)
# ------------------------------------------------------------------------------------------
def interior_points(n_sub: int, points: int = 4) -> list[int]:
    """Interior sub-step points where flexdlcc's LP also imposes the motor bounds
    (cpp/src/lp_assembly.cpp: stride = ceil(S / substep_points), q = stride-1, 2 stride-1, ...
    < S = n_sub - 1; point q is the state after q + 1 sub-steps)."""
    S = n_sub - 1
    if S <= 0:
        return []
    stride = max(1, (S + points - 1) // points)
    return list(range(stride - 1, S, stride))


def interval_function(f: ca.Function, n_sub: int, h: float, Ip: float, n: int, n1: int) -> ca.Function:
    """F(X, T, mp) -> (X after n_sub rk4 sub-steps, joint speeds at the interior points)."""
    ns = 2 * n1
    X, T, mp = ca.SX.sym("X", ns), ca.SX.sym("T", n), ca.SX.sym("mp")
    k1 = f(X, T, mp, Ip)
    k2 = f(X + 0.5 * h * k1, T, mp, Ip)
    k3 = f(X + 0.5 * h * k2, T, mp, Ip)
    k4 = f(X + h * k3, T, mp, Ip)
    step = ca.Function("rk4", [X, T, mp], [X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    idx = interior_points(n_sub)
    if n_sub <= 16:  # unrolled, pure SX
        Y, qd = X, []
        for s in range(n_sub):
            Y = step(Y, T, mp)
            if s in idx:
                qd.append(Y[n1:n1 + n])
        return ca.Function("F", [X, T, mp], [Y, ca.vertcat(*qd) if qd else ca.SX(0, 1)])
    # long intervals: MX with mapaccum over the sub-steps (keeps the expression graph small)
    acc = step.mapaccum("acc", n_sub)
    Xm, Tm, mm = ca.MX.sym("X", ns), ca.MX.sym("T", n), ca.MX.sym("mp")
    Ys = acc(Xm, ca.repmat(Tm, 1, n_sub), ca.repmat(mm, 1, n_sub))
    qd = ca.vertcat(*[Ys[n1:n1 + n, q] for q in idx]) if idx else ca.MX(0, 1)
    return ca.Function("F", [Xm, Tm, mm], [Ys[:, -1], qd])


def interval_check(prob, F: ca.Function, seed: int = 1) -> float:
    """max rel. difference of F against flexdlcc's arm.discrete_map (C++) at random inputs."""
    rng = np.random.default_rng(seed)
    arm = prob.arm
    n, n1 = arm.n_links, arm.n_coordinates
    worst = 0.0
    for _ in range(5):
        X = prob.X_initial.copy()
        X[:n] += rng.normal(scale=0.3, size=n)
        X[n:n1] = rng.normal(scale=1e-3, size=n1 - n)
        X[n1:n1 + n] = rng.normal(scale=1.0, size=n)
        X[n1 + n:] = rng.normal(scale=0.05, size=n1 - n)
        T = rng.uniform(-0.5, 0.5, n)
        mp = rng.uniform(0, 1)
        ref = arm.discrete_map(X, T, scheme=prob.scheme_used, n_sub=prob.n_sub_used, interval=prob.interval,
                               payload_mass=mp, payload_inertia=prob.payload_inertia, jacobians=False)
        ref = np.asarray(ref[0] if isinstance(ref, tuple) else ref).ravel()
        got = np.array(F(X, T, mp)[0]).ravel()
        worst = max(worst, np.linalg.norm(got - ref) / np.linalg.norm(ref))
    return float(worst)


# ------------------------------------------------------------------------------------------
# The NLP
# ------------------------------------------------------------------------------------------
def initial_guess(prob, times=None):
    """Quintic rest-to-rest joint motion from start to goal, deflections zero, torques its
    rigid-pose inverse dynamics at the interval midpoints (flexdlcc's 'smooth' guess,
    flexdlcc.solver.initial_torques(prob, 'smooth')), payload 0. States at `times` (default:
    the grid)."""
    n, n1 = prob.arm.n_links, prob.arm.n_coordinates
    T0 = initial_torques(prob, "smooth", 0.0)
    times = prob.t if times is None else times
    dur = prob.t_final - prob.t_start
    s = (times - prob.t_start) / dur
    dq = prob.q_goal - prob.q_start
    X0 = np.zeros((len(times), 2 * n1))
    X0[:, :n] = prob.q_start + np.outer(10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5, dq)
    X0[:, n1:n1 + n] = np.outer((30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / dur, dq)
    return X0, T0, 0.0


def rk4_step_function(f: ca.Function, h: float, Ip: float, n: int, ns: int) -> ca.Function:
    X, T, mp = ca.SX.sym("X", ns), ca.SX.sym("T", n), ca.SX.sym("mp")
    k1 = f(X, T, mp, Ip)
    k2 = f(X + 0.5 * h * k1, T, mp, Ip)
    k3 = f(X + 0.5 * h * k2, T, mp, Ip)
    k4 = f(X + h * k3, T, mp, Ip)
    return ca.Function("rk4", [X, T, mp], [X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


def solve_ipopt(prob, hessian: str = "exact", max_wall: float = 600.0, tol_fraction: float | None = None,
                guess=None, print_level: int = 0, shooting: str = "substep", torque_points: str = "flexdlcc",
                tip_points: int | None = None, objective: str = "payload", payload_fixed: float | None = None) -> dict:
    """Direct multiple shooting, IPOPT + MUMPS.

    shooting='substep' (default): shooting nodes at every rk4 sub-step (state variables at
      every grid point and at every interior sub-step point; the interval map is the n_sub
      sub-steps with the torque held): the same discrete map, its equations split per sub-step;
      the rk4 step Function is mapped over all m n_sub sub-steps.
    shooting='interval': state variables at the grid points only, one Function for the
      n_sub-sub-stepped interval map, F.map(m) (costly for large n_sub: see peer.md).
    The motor bounds sit at both ends of every interval and at flexdlcc's interior sub-step
    points; X(m+1) within tol_fraction (default SolverOptions.lp_tolerance_fraction) times the
    final tolerances; m_p >= 0; maximise m_p.
    torque_points='all' (substep shooting only): the motor bounds at every sub-step point
      instead (a stricter problem than flexdlcc's).
    The tip-deflection bound (prob.d_max not None; substep shooting only): as flexdlcc's LP,
      n_s . d(z) <= d_max cos(pi / P) for the P = prob.polygon_sides outward normals n_s of the
      regular polygon inscribed in the d_max circle, d(z) = tip minus rigid-pose tip
      (CasadiArm.tip_functions), at the grid points X(2..m+1) and at the interior sub-steps
      tip_substeps(n_sub, tip_points) of every interval (tip_points None:
      SolverOptions().tip_substep_points).
    objective='payload' (default): maximise m_p. objective='final_slack': the feasibility
      problem, the final-state box relaxed by flexdlcc's four group slacks zeta >= 0 (units
      SolverOptions.slack_scale: |X(m+1) - X_f| <= tol + scale_g zeta_g), minimise sum zeta.
    payload_fixed: m_p fixed at this value (None: free, >= 0).
    Not modelled (a ValueError rather than a silently different problem): joint-angle, speed
    and deflection bounds, a given path."""
    unmodelled = [name for name, given in (
        ("d_max with shooting='interval'", prob.d_max is not None and shooting != "substep"),
        ("a given path", prob.q_path is not None),
        ("joint-angle bounds", bool(np.any(np.isfinite(prob.q_lower)) or np.any(np.isfinite(prob.q_upper)))),
        ("joint-speed bounds", bool(np.any(np.isfinite(prob.qd_max)))),
        ("deflection bounds", bool(np.any(np.isfinite(prob.delta_max))))) if given]
    if unmodelled:
        raise ValueError(f"solve_ipopt does not model {', '.join(unmodelled)}: its answer would be that of another "
                         "problem")
    arm = prob.arm
    n, n1, ns, m = arm.n_links, arm.n_coordinates, arm.n_state, prob.set_points
    n_sub, h = prob.n_sub_used, prob.interval / prob.n_sub_used
    frac = SolverOptions().lp_tolerance_fraction if tol_fraction is None else tol_fraction
    K1, K2 = prob.K1, prob.K2
    idx = interior_points(n_sub)
    nq = len(idx)
    t_build = time.perf_counter()
    f = CasadiArm(arm).f_function()
    Ts, mp = ca.MX.sym("T", n, m), ca.MX.sym("mp")
    K2c = ca.DM(K2)
    if shooting == "substep":
        N = m * n_sub
        Ys = ca.MX.sym("Y", ns, N + 1)
        step = rk4_step_function(f, h, prob.payload_inertia, n, ns)
        # torque held per interval: T(j) on sub-steps j n_sub .. (j+1) n_sub - 1
        hold = ca.sparsify(ca.DM(np.kron(np.eye(m), np.ones((1, n_sub)))))
        Tsub = ca.mtimes(Ts, hold)
        g_dyn = ca.vec(step.map(N)(Ys[:, :-1], Tsub, ca.repmat(mp, 1, N)) - Ys[:, 1:])
        grid = Ys[:, ::n_sub]
        cols = np.array([j * n_sub + q + 1 for j in range(m) for q in idx], dtype=int)
        qd_int = ca.reshape(Ys[n1:n1 + n, cols.tolist()], n * nq, m) if nq else None
        Xvars = Ys
        times = prob.t_start + h * np.arange(N + 1)
    elif shooting == "interval":
        Xs = ca.MX.sym("X", ns, m + 1)
        F = interval_function(f, n_sub, h, prob.payload_inertia, n, n1)
        Xn, qd_int = F.map(m)(Xs[:, :-1], Ts, ca.repmat(mp, 1, m))
        g_dyn = ca.vec(Xn - Xs[:, 1:])
        grid = Xs
        Xvars = Xs
        times = prob.t
        if not nq:
            qd_int = None
    else:
        raise ValueError(shooting)
    g_a = ca.vec(Ts + ca.repmat(K2c, 1, m) * grid[n1:n1 + n, :-1])   # start of each interval
    g_b = ca.vec(Ts + ca.repmat(K2c, 1, m) * grid[n1:n1 + n, 1:])    # end of each interval
    g_i = ca.vec(ca.repmat(Ts, nq, 1) + ca.repmat(K2c, nq, m) * qd_int) if nq else ca.MX(0, 1)
    if torque_points == "all":
        if shooting != "substep":
            raise ValueError("torque_points='all' needs shooting='substep'")
        # every sub-step point of interval j (its start and interior points) with T(j); ends in g_b
        g_a = ca.vec(Tsub + ca.repmat(K2c, 1, N) * Ys[n1:n1 + n, :-1])
        g_i = ca.MX(0, 1)
        nq = n_sub - 1
    elif torque_points != "flexdlcc":
        raise ValueError(torque_points)
    g = ca.vertcat(g_dyn, g_a, g_b, g_i)
    n_dyn = int(g_dyn.numel())
    n_tq = int(g.numel()) - n_dyn
    K1rep = np.tile(K1, n_tq // n)
    lbg = np.concatenate([np.zeros(n_dyn), -K1rep])
    ubg = np.concatenate([np.zeros(n_dyn), K1rep])
    n_tip, tip_k, apothem = 0, [], math.nan
    if prob.d_max is not None and n1 > n:
        tp_pts = SolverOptions().tip_substep_points if tip_points is None else int(tip_points)
        tip_k = tip_substeps(n_sub, tp_pts)
        tip_cols = sorted([j * n_sub for j in range(1, m + 1)] + [j * n_sub + k for j in range(m) for k in tip_k])
        normals, apothem = polygon(prob.d_max, prob.polygon_sides)
        _, dfun = CasadiArm(arm).tip_functions()
        Dz = dfun.map(len(tip_cols))(Ys[:n1, tip_cols])              # 2 x points
        g_tip = ca.vec(ca.mtimes(ca.DM(normals), Dz))                 # sides x points
        n_tip = int(g_tip.numel())
        g = ca.vertcat(g, g_tip)
        lbg = np.concatenate([lbg, np.full(n_tip, -np.inf)])
        ubg = np.concatenate([ubg, np.full(n_tip, apothem)])
    n_zeta = 4 if objective == "final_slack" else 0
    zeta = ca.MX.sym("zeta", n_zeta)
    if objective == "final_slack":
        # group of each state component (0 joint position, 1 joint speed, 2 deflection, 3 its rate)
        grp = np.array([(1 if q >= n1 else 0) + (2 if (q - n1 if q >= n1 else q) >= n else 0) for q in range(ns)])
        sc = np.asarray(SolverOptions().slack_scale, dtype=float)
        Sel = ca.DM(np.eye(4)[grp] * sc[None, :])                    # ns x 4
        tolv = frac * prob.tolerance_vector()
        e_fin = Xvars[:, -1] - ca.DM(prob.X_final)
        g = ca.vertcat(g, e_fin + ca.mtimes(Sel, zeta), e_fin - ca.mtimes(Sel, zeta))
        lbg = np.concatenate([lbg, -tolv, np.full(ns, -np.inf)])
        ubg = np.concatenate([ubg, np.full(ns, np.inf), tolv])
    elif objective != "payload":
        raise ValueError(objective)
    w = ca.vertcat(ca.vec(Xvars), ca.vec(Ts), mp, zeta)
    K = Xvars.shape[1]
    lbX = np.full((ns, K), -np.inf)
    ubX = np.full((ns, K), np.inf)
    lbX[:, 0] = ubX[:, 0] = prob.X_initial
    tol = frac * prob.tolerance_vector()
    if objective == "payload":
        lbX[:, -1], ubX[:, -1] = prob.X_final - tol, prob.X_final + tol
    mp_lo, mp_hi = (0.0, np.inf) if payload_fixed is None else (float(payload_fixed),) * 2
    lbw = np.concatenate([lbX.ravel(order="F"), np.full(n * m, -np.inf), [mp_lo], np.zeros(n_zeta)])
    ubw = np.concatenate([ubX.ravel(order="F"), np.full(n * m, np.inf), [mp_hi], np.full(n_zeta, np.inf)])
    opts = {"ipopt.linear_solver": "mumps", "ipopt.max_wall_time": float(max_wall), "ipopt.max_iter": 3000,
            "ipopt.print_level": print_level, "print_time": False, "ipopt.tol": 1e-8,
            "ipopt.constr_viol_tol": 1e-9, "ipopt.sb": "yes"}
    if hessian == "lbfgs":
        opts["ipopt.hessian_approximation"] = "limited-memory"
    fobj = -mp if objective == "payload" else ca.sum1(zeta)
    solver = ca.nlpsol("ipopt", "ipopt", {"x": w, "f": fobj, "g": g}, opts)
    build_s = time.perf_counter() - t_build
    if guess is None:
        X0, T0, mp0 = initial_guess(prob, times)
    else:
        X0, T0, mp0 = guess
    if payload_fixed is not None:
        mp0 = float(payload_fixed)
    w0 = np.concatenate([X0.T.ravel(order="F"), T0.T.ravel(order="F"), [mp0], np.ones(n_zeta)])
    t0 = time.perf_counter()
    sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg)
    solve_s = time.perf_counter() - t0
    st = solver.stats()
    x = np.array(sol["x"]).ravel()
    Xall = x[:ns * K].reshape((K, ns))
    T = x[ns * K:ns * K + n * m].reshape((m, n))
    gval = np.array(sol["g"]).ravel()
    viol = max(float(np.abs(gval[:n_dyn]).max()),
               float(np.maximum(np.abs(gval[n_dyn:n_dyn + n_tq]) - K1rep, 0).max()) if n_tq else 0.0)
    out_tip = {}
    if n_tip:
        gt = gval[n_dyn + n_tq:n_dyn + n_tq + n_tip]
        viol = max(viol, float(np.maximum(gt - apothem, 0).max()))
        out_tip = {"n_tip_rows": n_tip, "tip_substeps": tip_k, "apothem": apothem,
                   "tip_polygon_max_reach": float(gt.max())}
    if n_zeta:
        gz = gval[n_dyn + n_tq + n_tip:]
        viol = max(viol, float(np.maximum(-tol - gz[:ns], 0).max()), float(np.maximum(gz[ns:] - tol, 0).max()))
        out_tip["final_slacks"] = x[-n_zeta:].tolist()
    xb = x[ns * K + n * m:]  # [m_p, zeta]
    return out_tip | {"status": st["return_status"], "success": bool(st["success"]), "payload": float(xb[0]),
            "iterations": int(st["iter_count"]), "build_seconds": build_s, "solve_seconds": solve_s,
            "wall_seconds": build_s + solve_s, "hessian": hessian, "shooting": shooting,
            "states": Xall[::n_sub] if shooting == "substep" else Xall, "substep_states": Xall, "torques": T,
            "max_constraint_violation": viol, "n_variables": int(w.numel()), "n_constraints": int(g.numel()),
            "n_torque_rows": int(n_tq), "interior_points": nq, "final_tol_fraction": frac,
            "torque_points": torque_points}


# ------------------------------------------------------------------------------------------
# The common yardstick
# ------------------------------------------------------------------------------------------
def yardstick(prob, T: np.ndarray, mp: float) -> dict:
    """flexdlcc's discrete rollout and continuous verification of torques T and payload mp."""
    arm = prob.arm
    n, n1 = arm.n_links, arm.n_coordinates
    X = _core.rollout(arm.core, prob.discrete_map, prob.X_initial, T, mp, prob.payload_inertia)
    e = np.abs(X[-1] - prob.X_final)
    disc = {"joint_position": float(e[:n].max()), "joint_velocity": float(e[n1:n1 + n].max()),
            "deflection": float(e[n:n1].max()) if n1 > n else 0.0,
            "deflection_rate": float(e[n1 + n:].max()) if n1 > n else 0.0}
    qd = X[:, n1:n1 + n]
    tq = float((np.maximum(np.abs(T + prob.K2 * qd[:-1]), np.abs(T + prob.K2 * qd[1:])) - prob.K1).max())
    v = verify(prob, T, mp, prob.payload_inertia, X, rtol=SolverOptions().verify_rtol)
    return {"discrete_final_error": disc, "discrete_worst_torque_violation": tq,
            "continuous_final_error": v.final_error, "continuous_worst_torque_violation": v.worst_torque_violation,
            "verified": bool(v.verified), "reasons": list(v.reasons),
            "peak_tip_deflection": v.peak_tip_deflection, "residual_vibration": v.residual_vibration,
            "states": X}


def torque_profile(prob, T: np.ndarray, X: np.ndarray, Xsub: np.ndarray | None = None) -> dict:
    """Characteristics of a torque history: per joint, fraction of intervals whose start is at
    the motor bound (|T + K2 qdot| >= 0.99 K1), the same over all rk4 sub-step points (when
    the sub-step states Xsub are given), sign changes, peak |T| [N m], peak |deflection| [m],
    peak |joint speed| [rad/s]."""
    n, n1 = prob.arm.n_links, prob.arm.n_coordinates
    u = T + prob.K2 * X[:-1, n1:n1 + n]
    at_bound = (np.abs(u) >= 0.99 * prob.K1).mean(axis=0)
    signs = [int(np.sum(np.diff(np.sign(T[:, a][np.abs(T[:, a]) > 1e-6])) != 0)) for a in range(n)]
    out = {"at_bound_fraction": at_bound.tolist(), "sign_changes": signs,
           "peak_abs_torque": np.abs(T).max(axis=0).tolist(),
           "peak_abs_deflection": float(np.abs(X[:, n:n1]).max()) if n1 > n else 0.0,
           "peak_abs_joint_speed": np.abs(X[:, n1:n1 + n]).max(axis=0).tolist()}
    if Xsub is not None:
        ns_ = prob.n_sub_used
        Tsub = np.repeat(T, ns_, axis=0)
        usub = Tsub + prob.K2 * Xsub[:-1, n1:n1 + n]
        out["at_bound_fraction_substeps"] = (np.abs(usub) >= 0.99 * prob.K1).mean(axis=0).tolist()
        out["peak_abs_deflection"] = float(np.abs(Xsub[:, n:n1]).max()) if n1 > n else 0.0
        out["peak_abs_joint_speed"] = np.abs(Xsub[:, n1:n1 + n]).max(axis=0).tolist()
    return out


# ------------------------------------------------------------------------------------------
FINISHED_FLEX = ("converged", "not_verified", "max_iterations", "trust_region_collapsed")
FINISHED_IPOPT = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


class _Deadline:
    """flexdlcc.solve callback: interrupts the solve (KeyboardInterrupt, which the ILP turns
    into status 'interrupted' with the last accepted iterate) once `seconds` have passed."""

    def __init__(self, seconds: float) -> None:
        self.seconds, self.t0, self.hit = seconds, time.perf_counter(), False

    def __call__(self, rec) -> None:
        if time.perf_counter() - self.t0 > self.seconds:
            self.hit = True
            raise KeyboardInterrupt


def _ipopt_entry(prob, ip: dict) -> tuple[dict, dict]:
    y = yardstick(prob, ip["torques"], ip["payload"])
    entry = {k: v for k, v in ip.items() if k not in ("states", "torques", "substep_states")}
    entry |= {"finished": ip["status"] in FINISHED_IPOPT, "yardstick": {k: v for k, v in y.items() if k != "states"},
              "torque_profile": torque_profile(prob, ip["torques"], y["states"],
                                               ip["substep_states"] if ip["shooting"] == "substep" else None)}
    return entry, y


HARD_EXTRA = 90.0  # s after the soft cap at which the flexdlcc subprocess is killed


def _flex_child(prob, soft: float, conn) -> None:
    deadline = _Deadline(soft)
    t0 = time.perf_counter()
    r = flexdlcc.solve(prob, SolverOptions(callback=deadline))
    wall = time.perf_counter() - t0
    conn.send({"status": r.status, "interrupted": deadline.hit, "payload": float(r.payload_mass),
               "solve_seconds": float(r.solve_seconds), "wall_seconds": wall, "iterations": int(r.iterations),
               "torques": np.asarray(r.torques), "states": np.asarray(r.states)})
    conn.close()


def run_flexdlcc(prob, soft: float, hard: float) -> dict:
    """flexdlcc.solve(prob) with default options in a forked child process: a callback
    interrupts the ILP after `soft` seconds (it then returns its last accepted iterate, status
    'interrupted'; an LP in progress still runs to its end), and the child is killed after
    `hard` seconds (no result)."""
    import multiprocessing as mp_
    ctx = mp_.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    t0 = time.perf_counter()
    proc = ctx.Process(target=_flex_child, args=(prob, soft, child))
    proc.start()
    child.close()
    out = None
    if parent.poll(hard):
        try:
            out = parent.recv()
        except EOFError:
            out = None
    wall = time.perf_counter() - t0
    if proc.is_alive():
        proc.kill()  # our own child, by its handle
    proc.join()
    if out is None:
        return {"status": f"killed after {hard:.0f} s", "interrupted": True, "finished": False, "payload": math.nan,
                "solve_seconds": wall, "wall_seconds": wall, "iterations": 0, "torques": None, "states": None}
    out["finished"] = (not out["interrupted"]) and out["status"] in FINISHED_FLEX
    return out


def run_case(label: str, prob, hessian: str, max_wall: float, log, strict: bool = False) -> list[dict]:
    """flexdlcc and IPOPT on one problem (and, with strict, IPOPT with the motor bounds at
    every sub-step point as an extra row)."""
    m = prob.set_points
    log(f"[{label} m={m}] scheme {prob.scheme_used}, n_sub {prob.n_sub_used}, "
        f"interior torque points {interior_points(prob.n_sub_used)}")
    fr = run_flexdlcc(prob, max_wall, max_wall + HARD_EXTRA)
    flex_done = fr["finished"]
    log(f"  flexdlcc: {fr['status']} payload {fr['payload']:.6g} kg, solve {fr['solve_seconds']:.2f} s "
        f"(call {fr['wall_seconds']:.2f} s), {fr['iterations']} it{'' if flex_done else '  [did not finish]'}")
    flex = {k: v for k, v in fr.items() if k not in ("torques", "states")}
    if fr["torques"] is not None:
        flex_y = yardstick(prob, fr["torques"], fr["payload"])
        Xsub_flex = None
        if prob.n_sub_used > 1:  # flexdlcc's trajectory at every sub-step (rollout on the fine grid)
            one_substep = _core.DiscreteMap(prob.scheme_used, 1, prob.interval / prob.n_sub_used)
            Xsub_flex = _core.rollout(prob.arm.core, one_substep, prob.X_initial,
                                      np.repeat(fr["torques"], prob.n_sub_used, axis=0), fr["payload"],
                                      prob.payload_inertia)
        flex |= {"yardstick": {k: v for k, v in flex_y.items() if k != "states"},
                 "torque_profile": torque_profile(prob, fr["torques"], flex_y["states"], Xsub_flex)}
    else:
        flex_y = {"verified": None}
        flex |= {"yardstick": None, "torque_profile": None}
    base = {"label": label, "m": m, "n_sub": prob.n_sub_used, "scheme": prob.scheme_used,
            "interior_torque_points": interior_points(prob.n_sub_used), "max_wall_seconds": max_wall}
    rows = []
    for tp in (("flexdlcc", "all") if strict else ("flexdlcc",)):
        ip = solve_ipopt(prob, hessian=hessian, max_wall=max_wall, torque_points=tp)
        entry, ip_y = _ipopt_entry(prob, ip)
        log(f"  IPOPT ({hessian} Hessian, motor bounds at {'flexdlcc points' if tp == 'flexdlcc' else 'every sub-step'}): "
            f"{ip['status']} payload {ip['payload']:.6g} kg, build {ip['build_seconds']:.2f} s + solve "
            f"{ip['solve_seconds']:.2f} s, {ip['iterations']} it, max constraint violation "
            f"{ip['max_constraint_violation']:.2e}{'' if entry['finished'] else '  [did not finish]'}")
        log(f"  yardstick: flexdlcc verified {flex_y['verified']}, IPOPT verified {ip_y['verified']} "
            f"{ip_y['reasons']}")
        key = f"{label}_m{m}" + ("" if tp == "flexdlcc" else "_strict")
        rows.append(base | {"variant": tp != "flexdlcc", "key": key, "flexdlcc": flex, "ipopt": entry,
                            "_arrays": {"ipopt_torques": ip["torques"], "ipopt_states": ip["states"],
                                        "ipopt_payload": np.array(ip["payload"]),
                                        "ipopt_substep_states": ip["substep_states"],
                                        "flexdlcc_torques": fr["torques"] if fr["torques"] is not None else np.zeros(0),
                                        "flexdlcc_states": fr["states"] if fr["states"] is not None else np.zeros(0),
                                        "flexdlcc_payload": np.array(fr["payload"]), "t": prob.t}})
    return rows


def _rlabel(r: dict) -> str:
    return r["label"] + (" (IPOPT: bounds at every sub-step)" if r.get("variant") else "")


def _fmt_err(e: dict) -> str:
    return "/".join(f"{e[g]:.1e}" for g in GROUPS)


def write_markdown(path: str, meta: dict, rows: list[dict]) -> None:
    mc = meta["model_check"]
    L = []
    A = L.append
    A("## Peer comparison: CasADi + IPOPT (direct multiple shooting)\n")
    A(f"Generated by `{meta['command']}` on {meta['date']} ({meta['machine']}; CasADi {meta['casadi']}, "
      f"IPOPT with MUMPS). Full run {meta['run_seconds']:.0f} s. Timings on a shared 2-core machine "
      "(other jobs running): flexdlcc and IPOPT are measured in the same run, one after the other, "
      "so the ratios mean more than the seconds.\n")
    A("**Setup.** Problem `flexdlcc.cases.paper_two_link()` (2 links, 1 mode each, d_max None, "
      "t_f = 1 s) and its rigid counterpart `flexdlcc.solver.rigid_counterpart(problem)`, at m = "
      + ", ".join(str(m) for m in meta["set_points"]) + " set points (`problem.replace(set_points=m)`). "
      "flexdlcc: `flexdlcc.solve(problem)` with default `SolverOptions`, run in a forked child process "
      f"(wall time measured around the call inside it), with only a callback added that interrupts the ILP after "
      f"{meta['max_wall']:.0f} s (status 'interrupted' = did not finish; an LP in progress runs to its end; the child is killed "
      f"{HARD_EXTRA:.0f} s later). IPOPT: `bench/peer_casadi.py`, "
      f"{meta['hessian_label']}, MUMPS, tol 1e-8, constr_viol_tol 1e-9, max wall time {meta['max_wall']:.0f} s per case; "
      "initial guess: flexdlcc's 'smooth' guess (quintic rest-to-rest joint motion, zero deflection, "
      "its rigid-pose inverse-dynamics torques at the interval midpoints, `initial_torques(problem, 'smooth')`), "
      "payload 0. flexdlcc's own default start: that 'smooth' guess on arms with light hubs, zero torque "
      "on heavy hubs (then the rigid counterpart's solution if that does not end verified).\n")
    A(f"**Model check.** The CasADi state derivative is a port of `bench/numpy_reference.NumpyArm` "
      f"(same `arm.link_constants`), solve by symbolic Cholesky (`ca.chol` + two triangular `ca.solve`). "
      f"Against the C++ `arm.state_derivative` at {mc['flexible']['samples']} random states "
      f"(angles in [-pi, pi], deflections ~1 cm, speeds ~3 rad/s, m_p in [0, 2] kg): max |f_casadi - f_C++| / |f_C++| = "
      f"{mc['flexible']['max_rel_err']['casadi_chol']:.1e} (flexible arm; cond(M) "
      f"{mc['flexible']['mass_matrix_cond_range'][0]:.0e} to {mc['flexible']['mass_matrix_cond_range'][1]:.0e}), "
      f"{mc['rigid']['max_rel_err']['casadi_chol']:.1e} (rigid counterpart); the numpy reference itself: "
      f"{mc['flexible']['max_rel_err']['numpy']:.1e}; CasADi's generic `ca.solve(M, rhs)` (QR) instead of Cholesky: "
      f"{mc['flexible']['max_rel_err']['casadi_qr']:.1e}. The CasADi rk4 interval map (n_sub sub-steps) against "
      "flexdlcc's `arm.discrete_map`: max rel. difference "
      + ", ".join(f"{v:.1e} (m={k})" for k, v in meta["interval_check"].items()) + ".\n")
    A("**Identical in both formulations.** Model (same equations and modal constants); discrete map "
      "(rk4, torque held per interval, `problem.n_sub_used` sub-steps of h = Omega / n_sub); "
      "motor bounds -K1 <= T(j) + K2 qdot <= K1 at both ends of every interval and at the same interior "
      "sub-step points as flexdlcc's LP (`cpp/src/lp_assembly.cpp`: at most 4 per interval, stride "
      "ceil((n_sub-1)/4)); X(1) given; final state |X(m+1) - X_f| <= 0.5 x the problem's final tolerances "
      "(`SolverOptions.lp_tolerance_fraction` = 0.5: the box flexdlcc's LP aims at; the verification "
      "then allows the full tolerance); m_p >= 0; no deflection bound; objective max m_p.\n")
    A("**Different.** Method: flexdlcc linearises and solves LPs with move limits and an l1 merit "
      "(final-state slacks with penalty rho, so a flexdlcc answer may sit slightly outside the box), "
      "IPOPT solves the nonlinear program directly (interior point, "
      f"{meta['hessian_label']}). Shooting: IPOPT has state variables at every grid point "
      "and at every rk4 sub-step (one rk4-step Function mapped over all m n_sub sub-steps, torque held "
      "per interval), which is the same discrete map with its equations split per sub-step; "
      + meta["shooting_note"] + " Initial guess (see setup). Stopping tests (IPOPT: KKT tol 1e-8; flexdlcc: eqs. 35-37).\n")
    A("**Extra rows \"IPOPT: bounds at every sub-step\"** (flexible arm, m in " + str(meta.get("strict_at", [])) + "): "
      "the same NLP with the motor bounds imposed at every rk4 sub-step point instead of flexdlcc's "
      "few points — a stricter problem, not the same one, so not part of the target check; the flexdlcc "
      "columns repeat the flexdlcc run of the row above. It is there because IPOPT on the same problem "
      "exploits the unchecked sub-step points (see the findings).\n")
    A("**Same yardstick.** Both torque histories are re-run through flexdlcc's own discrete rollout "
      "(`arm.core.rollout`) and continuous verification (`flexdlcc.verify.verify`, rtol 1e-9). "
      "Final-state errors are given as joint position / joint velocity / deflection / deflection rate "
      "(tolerances 1e-3 rad / 1e-3 rad/s / 1e-4 m / 1e-3 m/s).\n")
    A("| arm | m | n_sub | flexdlcc payload kg | status | wall s | IPOPT payload kg | status | wall s (build + solve) "
      "| payload rel. diff | time ratio flexdlcc/IPOPT |")
    A("|---|---:|---:|---:|---|---:|---:|---|---:|---:|---:|")
    for r in rows:
        fx, ip = r["flexdlcc"], r["ipopt"]
        fst = fx["status"] + ("" if fx["finished"] else " (did not finish)")
        ist = ip["status"] + ("" if ip["finished"] else " (did not finish)")
        both = fx["finished"] and ip["finished"]
        rel = (fx["payload"] - ip["payload"]) / ip["payload"] if ip["payload"] > 0 and fx["payload"] is not None and math.isfinite(fx["payload"]) else math.nan
        ratio = fx["wall_seconds"] / ip["wall_seconds"]
        fpay = "no result" if fx.get("yardstick") is None else f"{fx['payload']:.6g}"
        relt = f"{rel:+.1e}" if both else ("n/a" if not math.isfinite(rel) else f"n/a ({rel:+.1e})")
        A(f"| {_rlabel(r)} | {r['m']} | {r['n_sub']} | {fpay} | {fst} | {fx['wall_seconds']:.2f} | "
          f"{ip['payload']:.6g} | {ist} | {ip['wall_seconds']:.2f} ({ip['build_seconds']:.2f} + {ip['solve_seconds']:.2f}) | "
          f"{relt} | {ratio:.3g}{'' if both else ' (n/a)'} |")
    A("")
    A("Yardstick (flexdlcc rollout / continuous verification) of both answers:\n")
    A("| arm | m | who | discrete final error | continuous final error | worst torque-bound excess N m (cont.) | verified | IPOPT iterations / flexdlcc iterations |")
    A("|---|---:|---|---|---|---:|---|---:|")
    for r in rows:
        for who in (("ipopt",) if r.get("variant") else ("flexdlcc", "ipopt")):
            d = r[who]
            y = d["yardstick"]
            if y is None:
                A(f"| {_rlabel(r)} | {r['m']} | flexdlcc | no result ({d['status']}) | | | | |")
                continue
            A(f"| {_rlabel(r)} | {r['m']} | {'flexdlcc' if who == 'flexdlcc' else 'IPOPT'} | {_fmt_err(y['discrete_final_error'])} | "
              f"{_fmt_err(y['continuous_final_error'])} | {y['continuous_worst_torque_violation']:+.1e} | "
              f"{'yes' if y['verified'] else 'no: ' + '; '.join(y['reasons'])} | {d['iterations']} |")
    A("")
    A("Torque profiles (per joint: fraction of interval starts, and of all rk4 sub-step points, with "
      "|T + K2 qdot| >= 0.99 K1; sign changes; peak |T| N m; peak |modal deflection| m; peak joint speed rad/s):\n")
    A("| arm | m | who | at bound | sign changes | peak abs T | peak abs deflection | peak abs joint speed |")
    A("|---|---:|---|---|---|---|---:|---|")
    for r in rows:
        for who in (("ipopt",) if r.get("variant") else ("flexdlcc", "ipopt")):
            tp = r[who]["torque_profile"]
            if tp is None:
                A(f"| {_rlabel(r)} | {r['m']} | flexdlcc | no result | | | | |")
                continue
            sub = tp.get("at_bound_fraction_substeps")
            A(f"| {_rlabel(r)} | {r['m']} | {'flexdlcc' if who == 'flexdlcc' else 'IPOPT'} | "
              + ", ".join(f"{x:.2f}" for x in tp["at_bound_fraction"])
              + ("" if sub is None else " (sub-steps: " + ", ".join(f"{x:.2f}" for x in sub) + ")") + " | "
              + ", ".join(str(x) for x in tp["sign_changes"]) + " | "
              + ", ".join(f"{x:.3f}" for x in tp["peak_abs_torque"]) + f" | {tp['peak_abs_deflection']:.3g} | "
              + ", ".join(f"{x:.2f}" for x in tp["peak_abs_joint_speed"]) + " |")
    A("")
    t = meta["target"]
    A(f"**Target** \"flexdlcc reaches the same payload (within 0.5%) as CasADi/IPOPT in less wall time at every m "
      f"where both finish\": **{t['verdict']}**. {t['detail']}\n")
    for note in meta.get("findings", []):
        A(note + "\n")
    for note in DEV_NOTES:
        A(note + "\n")
    A(f"Regenerate: `{meta['regenerate']}` (about {meta['run_seconds'] / 60:.0f} min here); raw numbers in "
      "`bench/results/peer.json`, IPOPT torques/states/payloads in `bench/results/peer_solutions.npz`.\n")
    with open(path, "w") as fh:
        fh.write("\n".join(L))


def target_check(rows: list[dict]) -> dict:
    per = []
    for r in rows:
        if r.get("variant"):
            continue
        fx, ip = r["flexdlcc"], r["ipopt"]
        if not (fx["finished"] and ip["finished"]):
            per.append(f"{r['label']} m={r['m']}: not both finished (excluded)")
            continue
        rel = (fx["payload"] - ip["payload"]) / ip["payload"] if ip["payload"] > 0 else math.inf
        ratio = fx["wall_seconds"] / ip["wall_seconds"]
        ok = rel >= -0.005 and ratio < 1.0
        per.append(f"{r['label']} m={r['m']}: payload rel. diff {rel:+.2e}, time ratio {ratio:.3g} -> {'met' if ok else 'missed'}")
        r["target_met"] = ok
    judged = [r for r in rows if "target_met" in r]
    verdict = "met" if judged and all(r["target_met"] for r in judged) else ("missed" if judged else "not assessable")
    return {"verdict": verdict, "per_case": per,
            "detail": "Per case (payload within 0.5% means flexdlcc's payload >= 0.995 x IPOPT's): " + "; ".join(per) + "."}


def make_findings(rows: list[dict]) -> list[str]:
    out = []
    for r in rows:
        fx, ip = r["flexdlcc"], r["ipopt"]
        if fx["yardstick"] is None and ip["payload"] > 0:
            y = ip["yardstick"]
            rig = [q for q in rows if q["label"] == "rigid" and q["m"] == r["m"]]
            out.append(
                f"**Note ({r['label']}, m = {r['m']}).** flexdlcc gave no result within the cap ({fx['status']}). "
                f"IPOPT ({ip['status']}{'' if ip['finished'] else ', last iterate, max constraint violation ' + format(ip['max_constraint_violation'], '.1e')}) reaches {ip['payload']:.4g} kg"
                + (f" ({ip['payload'] / rig[0]['ipopt']['payload']:.0%} of the rigid counterpart's {rig[0]['ipopt']['payload']:.4g} kg)" if rig else "")
                + "; flexdlcc's verification: " + ("accepted" if y["verified"] else "rejected: " + "; ".join(y["reasons"]))
                + f". Saved under keys `{r['key']}_ipopt_*`.")
            continue
        if not (ip["finished"] and fx["yardstick"] is not None and ip["payload"] > 1.05 * fx["payload"] + 1e-9):
            continue
        tp = ip["torque_profile"]
        y = ip["yardstick"]
        what = ("with the motor bounds at every rk4 sub-step point (stricter than flexdlcc's points)"
                if r.get("variant") else "on the same problem (motor bounds at flexdlcc's points)")
        ok = y["verified"]
        sub = tp.get("at_bound_fraction_substeps")
        out.append(
            f"**Finding ({r['label']}, m = {r['m']}).** IPOPT {what} finds a payload of {ip['payload']:.4g} kg, "
            f"{ip['payload'] / max(fx['payload'], 1e-300):.3g} x flexdlcc's {fx['payload']:.4g} kg. "
            + ("flexdlcc's own continuous verification accepts it (final errors "
               f"{_fmt_err(y['continuous_final_error'])}, worst torque-bound excess {y['continuous_worst_torque_violation']:+.1e} N m): "
               "flexdlcc's ILP stops at a much smaller local answer. " if ok else
               "But flexdlcc's continuous verification rejects it: " + "; ".join(y["reasons"])
               + " — IPOPT exploits the points between those where the bounds are imposed (the joint speeds "
               "ring at the fast mode, and the bound is met only where it is checked). ")
            + f"Torque profile: {tp['sign_changes'][0]} / {tp['sign_changes'][1]} sign changes (joint 1 / 2), peak |T| "
            + " / ".join(f"{x:.3f}" for x in tp["peak_abs_torque"]) + " N m, at the motor bound at "
            + (" / ".join(f"{x:.0%}" for x in sub) + " of the sub-step points" if sub is not None else
               " / ".join(f"{x:.0%}" for x in tp["at_bound_fraction"]) + " of the interval starts")
            + f"; peak |deflection| {tp['peak_abs_deflection']:.3g} m, peak tip deflection "
            f"{y['peak_tip_deflection']:.3g} m, residual vibration {y['residual_vibration']:.2g} m. Saved in "
            f"`bench/results/peer_solutions.npz` (keys `{r['key']}_ipopt_torques`, `_ipopt_states`, `_ipopt_payload`, "
            f"`_ipopt_substep_states`) for use as an initial guess (`SolverOptions(initial_torque=T, initial_payload=m_p)`).")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="m = 30 only (development)")
    ap.add_argument("--hessian", choices=("exact", "lbfgs"), default="exact",
                    help="IPOPT Hessian: exact (CasADi AD) or limited-memory BFGS")
    ap.add_argument("--max-wall", type=float, default=None,
                    help="wall-time cap per solver and case [s] (default 450, --quick 600)")
    ap.add_argument("--arms", default="rigid,flexible", help="comma list of rigid, flexible")
    ap.add_argument("--out", default=RESULTS, help="output directory")
    ap.add_argument("--strict-at", default="30",
                    help="comma list of m at which IPOPT also solves the flexible arm with the motor bounds at "
                         "every sub-step point (a stricter problem; extra table row; '' for none)")
    ap.add_argument("--from-json", action="store_true", help="only rewrite peer.md from peer.json")
    args = ap.parse_args()
    if args.from_json:
        with open(os.path.join(args.out, "peer.json")) as fh:
            d = json.load(fh)
        d["meta"]["findings"] = make_findings(d["cases"])
        d["meta"]["target"] = target_check(d["cases"])
        write_markdown(os.path.join(args.out, "peer.md"), d["meta"], d["cases"])
        return
    t_run = time.perf_counter()
    os.makedirs(args.out, exist_ok=True)
    log = lambda s: print(s, flush=True)
    set_points = [30] if args.quick else [30, 300, 3000]
    max_wall = args.max_wall if args.max_wall is not None else (600.0 if args.quick else 450.0)
    base = cases.paper_two_link()
    arms = {"rigid": rigid_counterpart(base), "flexible": base}
    chosen = [a.strip() for a in args.arms.split(",")]
    strict_at = [int(x) for x in args.strict_at.split(",") if x.strip()]

    log("model check against arm.state_derivative (C++) ...")
    mcheck = {"flexible": model_check(base.arm), "rigid": model_check(arms["rigid"].arm)}
    log(f"  flexible: {mcheck['flexible']['max_rel_err']}, rigid: {mcheck['rigid']['max_rel_err']}")
    icheck = {}
    for m in set_points:
        q = base.replace(set_points=m)
        F = interval_function(CasadiArm(q.arm).f_function(), q.n_sub_used, q.interval / q.n_sub_used,
                              q.payload_inertia, q.arm.n_links, q.arm.n_coordinates)
        icheck[m] = interval_check(q, F)
    log(f"  rk4 interval map vs arm.discrete_map: {icheck}")

    rows = []
    arrays = {}
    for label in ("rigid", "flexible"):
        if label not in chosen:
            continue
        for m in set_points:
            strict = label == "flexible" and m in strict_at
            for row in run_case(label, arms[label].replace(set_points=m), args.hessian, max_wall, log, strict):
                for k, v in row.pop("_arrays").items():
                    arrays[f"{row['key']}_{k}"] = np.asarray(v)
                rows.append(row)
                # partial results after every case
                with open(os.path.join(args.out, "peer.partial.json"), "w") as fh:
                    json.dump(_plain(rows), fh, indent=1)
    target = target_check(rows)
    log(f"target: {target['verdict']}: {target['per_case']}")

    findings = make_findings(rows)
    hess_label = "exact Hessian (CasADi AD)" if args.hessian == "exact" else "limited-memory BFGS Hessian"
    meta = {
        "command": "PYTHONPATH=python python3 bench/peer_casadi.py" + (" --quick" if args.quick else "")
                   + (f" --hessian {args.hessian}" if args.hessian != "exact" else "")
                   + (f" --max-wall {args.max_wall:g}" if args.max_wall is not None else ""),
        "regenerate": "cd /work/main && pip install casadi && PYTHONPATH=python python3 bench/peer_casadi.py",
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "casadi": ca.__version__, "set_points": set_points, "strict_at": strict_at, "max_wall": max_wall, "hessian": args.hessian,
        "hessian_label": hess_label, "model_check": mcheck, "interval_check": icheck, "target": target,
        "findings": findings, "run_seconds": time.perf_counter() - t_run,
        "shooting_note": SHOOTING_NOTE,
    }
    write_markdown(os.path.join(args.out, "peer.md"), meta, rows)
    with open(os.path.join(args.out, "peer.json"), "w") as fh:
        json.dump(_plain({"meta": meta, "cases": rows}), fh, indent=1)
    np.savez_compressed(os.path.join(args.out, "peer_solutions.npz"), **arrays)
    try:
        os.remove(os.path.join(args.out, "peer.partial.json"))
    except OSError:
        pass
    log(f"wrote {args.out}/peer.md, peer.json, peer_solutions.npz in {meta['run_seconds']:.0f} s")


DEV_NOTES = [
    "*Separate development run (2026-12-13, same machine, same default options, no cap, not part of this "
    "table):* flexdlcc on the flexible arm converged at m = 30 to 0.01139 kg in 38.0 s and at m = 300 to "
    "0.00649 kg in 389 s (both verified); the flexible m = 3000 solve was not tried without a cap.",
    "*Warm start check (2026-12-14, after this run, with the working tree of 00:33 UTC):* "
    "`flexdlcc.solve(paper_two_link(), SolverOptions(initial_torque=T, initial_payload=m_p))` with T, m_p = "
    "`flexible_m30_strict_ipopt_torques`, `_payload` from `peer_solutions.npz` converged to 0.253275 kg "
    "(IPOPT: 0.253274 kg), verified, in 705 iterations and 103.5 s: started there, the ILP agrees with IPOPT; "
    "its default start is what leaves it at ~0.011 kg.",
]

SHOOTING_NOTE = ("the brief's alternative, state variables at the grid points only with one Function for the "
                 "whole n_sub-sub-stepped interval map (F.map(m)), is kept as `solve_ipopt(..., shooting='interval')` "
                 "but is too slow at large n_sub: at m = 30 (n_sub = 136) its derivatives cost, per interval and "
                 "evaluation, 0.06 s (Jacobian) and 0.23 s (Hessian) as an expanded SX graph, 0.10 s and 0.56 s as "
                 "MX mapaccum, and an exact-Hessian IPOPT run in that form was stopped at its 300 s limit after 25 "
                 "iterations, still infeasible (measured during development on this machine).")


def _plain(v):
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, (np.floating, float)):
        return float(v) if math.isfinite(float(v)) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


if __name__ == "__main__":
    main()
