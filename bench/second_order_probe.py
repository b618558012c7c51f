#!/usr/bin/env python3
"""Measurements for a step with second-order information on the paper case (m = 30, rk4,
n_sub = 136, motor bounds at every sub-step), with the building blocks in the core:
multiple shooting (`shoot`), the Hessian of the Lagrangian's dynamics part
(`lagrangian_hessian`, central differences of the exact Jacobians) and the rows' curvature
map (`LpData.curvature`), solved by PIQP (`flexdlcc.solver.engines.PiqpEngine`).

1. Cost per call of linearise, shoot and lagrangian_hessian.
2. At the CasADi/IPOPT optimum (bench/results/peer_solutions.npz, 0.25327 kg): the LP with
   move limits 1e-4 (PIQP), its multipliers, and the spectrum of the Hessian of the
   Lagrangian from them: per interval block, and reduced to the null space of the dynamics
   rows (the 61 torques and payload).
3. From the smooth start's rollout: the LP step at move limits 1e-2 .. 1e-5 (torque N m and
   payload kg alike), the node-state change it predicts and the nonlinear defects of its
   multiple-shooting iterate (scaled by the slack units), i.e. how far the linear model of
   one interval holds on this arm.
4. Along the default solve (the iterate after 40 iterations, ~0.243 kg): five steps of the
   proximal QP against five steps of an SQP with the exact Hessian of the Lagrangian (the
   proximal QP's multipliers), convexified by sigma A_a' A_a over the equality and active rows
   (sigma x 4 until positive semidefinite, then any negative eigenvalue clipped), each judged
   by the solver's own try_step (rollout, projection, merit); and the inertia of the Hessian
   reduced to the null space of the rows and column bounds active at the QP's solution.

Run:  .venv/bin/python bench/second_order_probe.py   (the installed package; writes bench/results/second_order.md)
"""
from __future__ import annotations

import os
import time

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

HERE = os.path.dirname(os.path.abspath(__file__))

from flexdlcc import _core, cases  # noqa: E402
from flexdlcc.solver import SolverOptions, initial_torques
from flexdlcc.solver.subproblem import lp_settings  # noqa: E402
from flexdlcc.solver.engines import PiqpEngine  # noqa: E402

SCALE = np.array([1, 1, 1e-3, 1e-3, 1, 1, 1e-2, 1e-2])  # rad, m, rad/s, m/s (slack units)


def lp_at(p, Xs, T, mp, move):
    core = p.arm.core
    s = lp_settings(p, SolverOptions())
    s.form = _core.LpForm.sparse
    s.Delta_T = np.full(p.arm.n_links, move)
    s.Delta_m = move
    s.Delta_I = move
    lin = _core.linearise(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), Xs, T, mp, 0.0)
    return lin, _core.assemble_lp(core, lin, s, None)


def matrices(lp):
    A = lp.A
    C = lp.curvature
    return A, C


def unpack(p, lp, x):
    T = x[lp.col_T:lp.col_T + 2 * p.torque_nodes].reshape(p.torque_nodes, 2)
    Xs = np.vstack([p.X_initial, x[lp.col_X:lp.col_X + 8 * p.set_points].reshape(p.set_points, 8)])
    return Xs, T, float(x[lp.col_mp])


def _hessian_columns(p, lp, H):
    """The Hessian blocks (m, 12, 12) over [X(j), T(j), m_p, I_p] placed on the LP's columns (dense)."""
    m, ns, size = p.set_points, p.arm.n_state, H.shape[1]
    idx = np.full((m, size), -1)
    j = np.arange(m)
    idx[1:, :ns] = lp.col_X + ns * (j[1:, None] - 1) + np.arange(ns)
    idx[:, ns:ns + 2] = lp.col_T + 2 * j[:, None] + np.arange(2)
    idx[:, ns + 2], idx[:, ns + 3] = lp.col_mp, lp.col_Ip
    r, c = np.broadcast_to(idx[:, :, None], H.shape), np.broadcast_to(idx[:, None, :], H.shape)
    keep = (r >= 0) & (c >= 0)
    return sp.csc_matrix((H[keep], (r[keep], c[keep])), shape=(lp.n_col, lp.n_col)).toarray()


def sqp_steps(p, start_iterations: int = 40, steps: int = 5, mu: float = 0.04) -> list[str]:
    """Section 4: proximal against convexified exact-Hessian steps from the same iterate."""
    import flexdlcc
    from flexdlcc.solver.iteration import Direction, GridSolver, Iterate
    from flexdlcc.solver.subproblem import iterate_columns, proximal_terms
    core, m = p.arm.core, p.set_points
    dmap = _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval)
    start = flexdlcc.solve(p, progress=False, max_iterations=start_iterations, verify=False, threads=1)
    rows, runs = [], {}
    for kind in ("proximal", "sqp"):
        gs = GridSolver(p, SolverOptions(progress=False, threads=1))
        gs.start(start.torques, start.payload_mass)
        weight, payloads, seconds = mu, [], []
        for k in range(steps):
            it = gs.iterate
            gs.lin = None
            gs.linearise()
            region = gs.trust_region
            region.mu = weight
            s = gs.settings
            s.Delta_T, s.Delta_m, s.Delta_I = region.dT, region.dm, region.dI
            lp = _core.assemble_lp(core, gs.lin, s, None)
            P0, q0 = proximal_terms(lp, it.T, it.mp, it.Ip, region.proximal_weights(), gs.smoothing)
            sol = PiqpEngine().solve(lp, P0, q0)
            t0 = time.perf_counter()
            if kind == "sqp":
                W = (lp.curvature.T @ sol.y).reshape(m, -1)
                step = 1e-5 * np.concatenate([SCALE, [0.63, 0.63], [max(it.mp, 0.1), 1.0]])
                PH = _hessian_columns(p, lp, _core.bench.lagrangian_hessian(core, dmap, it.X, it.T, it.mp, 0.0, W,
                                                                            step, 1))
                A = lp.A.toarray()
                eq = lp.row_lower == lp.row_upper
                act = (~eq) & (np.abs(sol.y) > 1e-9)
                at_bound = (sol.x <= lp.col_lower + 1e-9) | (sol.x >= lp.col_upper - 1e-9)
                Z = sla.null_space(np.vstack([A[eq | act], np.eye(lp.n_col)[at_bound]]))
                er = np.linalg.eigvalsh(Z.T @ PH @ Z)
                Aa, sigma = A[eq | act], 1.0
                while True:
                    Pt = PH + sigma * Aa.T @ Aa + P0.toarray()
                    w, V = np.linalg.eigh(0.5 * (Pt + Pt.T))
                    if w.min() > -1e-10 * np.abs(w).max() or sigma > 1e12:
                        break
                    sigma *= 4
                Pt = (V * np.maximum(w, 0.0)) @ V.T
                xk = iterate_columns(lp, it.T, it.X, it.mp, it.Ip)
                sol = PiqpEngine().solve(lp, sp.csc_matrix(Pt), -(Pt @ xk))
                rows.append(f"| {k + 1} | {Z.shape[1]} | {int((er < 0).sum())} | {er.min():.3g} .. {er.max():.3g} | "
                            f"{sigma:g} |")
            seconds.append(time.perf_counter() - t0)
            if sol.status != "optimal":
                payloads.append(f"QP {sol.status}")
                break
            trial = gs.try_step(Direction(lp, sol.x, sol, None, -float(lp.cost @ sol.x), 0.0))
            if trial.accepted:
                gs.iterate = Iterate(trial.T, trial.X, trial.mp, trial.Ip, trial.merit)
                payloads.append(f"{trial.mp:.6f}")
            else:
                weight *= 2
                payloads.append("rejected")
        runs[kind] = (payloads, seconds)
    out = ["## Exact-Hessian steps along the solve", "",
           f"From the default solve's iterate after {start_iterations} iterations ({start.payload_mass:.6f} kg), "
           f"{steps} steps each, proximal weight mu = {mu} (doubled after a rejection), every step judged by the "
           "solver's own try_step (rollout, projection, merit). SQP: the exact Hessian of the Lagrangian at the "
           "proximal QP's multipliers plus the proximal term, convexified by sigma A_a' A_a over the equality and "
           "active rows, then any negative eigenvalue clipped.", "",
           "| step | proximal: payload kg | SQP: payload kg | SQP: Hessian + QP s |", "|---|---|---|---|"]
    for k in range(steps):
        cell = [runs[kind][0][k] if k < len(runs[kind][0]) else "-" for kind in ("proximal", "sqp")]
        t = f"{runs['sqp'][1][k]:.2f}" if k < len(runs["sqp"][1]) else "-"
        out.append(f"| {k + 1} | {cell[0]} | {cell[1]} | {t} |")
    out += ["", "The Hessian reduced to the null space of the rows and column bounds active at the proximal QP's "
            "solution (one C++ thread):", "",
            "| step | dimension | negative eigenvalues | eigenvalues | sigma |", "|---|---|---|---|---|"] + rows
    last = {kind: next((float(v) for v in reversed(runs[kind][0]) if v[0].isdigit()), start.payload_mass)
            for kind in runs}
    out += ["", f"After {steps} steps: proximal {last['proximal']:.6f} kg, SQP {last['sqp']:.6f} kg, each SQP step "
            f"{min(runs['sqp'][1]):.1f} to {max(runs['sqp'][1]):.1f} s for its Hessian and QP. On the active manifold "
            "the Hessian has about as many negative eigenvalues as positive, of the same size: the convexified "
            "model drops the negative half of the curvature, and its steps gain no more than the proximal ones.", ""]
    return out


def main() -> None:
    p = cases.paper_two_link()
    core, args = p.arm.core, (p.scheme_used, p.n_sub_used, p.interval)
    out = ["# Second-order information on the paper case (m = 30, rk4, n_sub = 136)", "",
           "Generated by `bench/second_order_probe.py`.", ""]

    d = np.load(os.path.join(HERE, "results", "peer_solutions.npz"))
    T = d["flexible_m30_strict_ipopt_torques"]
    mp = float(d["flexible_m30_strict_ipopt_payload"])
    Xs = d["flexible_m30_strict_ipopt_states"]

    # 1. cost per call
    def best(f, k=3):
        t = []
        for _ in range(k):
            t0 = time.perf_counter()
            f()
            t.append(time.perf_counter() - t0)
        return min(t)
    lin, lp = lp_at(p, Xs, T, mp, 1e-4)
    A, C = matrices(lp)
    W = np.random.default_rng(0).standard_normal((p.set_points, C.shape[1] // p.set_points))
    step = 1e-5 * np.concatenate([SCALE, [0.63, 0.63], [max(mp, 0.1), 1.0]])
    t_lin = best(lambda: _core.linearise(core, _core.DiscreteMap(*args), Xs, T, mp, 0.0))
    t_shoot = best(lambda: _core.bench.shoot(core, _core.DiscreteMap(*args), Xs, T, mp, 0.0))
    t_hess = best(lambda: _core.bench.lagrangian_hessian(core, _core.DiscreteMap(*args), Xs, T, mp, 0.0, W, step), 2)
    out += ["## Cost per call (2 cores)", "", "| linearise | shoot | lagrangian_hessian |", "|---|---|---|",
            f"| {t_lin:.3f} s | {t_shoot:.3f} s | {t_hess:.3f} s |", ""]

    # 2. at the IPOPT optimum
    sol = PiqpEngine().solve(lp)
    g = lp.cost + A.T @ sol.y
    free = (sol.x > lp.col_lower + 1e-7) & (sol.x < lp.col_upper - 1e-7)
    Wy = (C.T @ sol.y).reshape(p.set_points, -1)
    H = _core.bench.lagrangian_hessian(core, _core.DiscreteMap(*args), Xs, T, mp, 0.0, Wy, step)
    ev = np.linalg.eigvalsh(H)
    neg = (ev < -1e-9 * np.abs(ev).max()).sum(axis=1)
    n_col = int(lp.n_col)
    P = _hessian_columns(p, lp, H)
    lo, hi = lp.row_lower, lp.row_upper
    eq = lo == hi
    cols = np.r_[lp.col_mp, np.arange(lp.col_T, lp.col_T + 60), np.arange(lp.col_X, n_col)]
    Z = sla.null_space(A.toarray()[eq][:, cols])
    er = np.linalg.eigvalsh(Z.T @ P[np.ix_(cols, cols)] @ Z)
    Ax = A @ sol.x
    active = (~eq) & ((np.abs(Ax - lo) < 1e-7 * (1 + np.abs(lo))) | (np.abs(Ax - hi) < 1e-7 * (1 + np.abs(hi))))
    out += ["## At the IPOPT optimum (0.25327 kg), LP with move limits 1e-4, PIQP", "",
            f"- LP payload {sol.x[lp.col_mp]:.6f} kg (inside its move limits), PIQP {sol.iterations} iterations, "
            f"{sol.seconds:.3f} s; stationarity |cost + A'y| on the {int(free.sum())} free columns: "
            f"{np.abs(g[free]).max():.1e}; largest |y|: {np.abs(sol.y).max():.3g}.",
            f"- Active rows at the LP's solution: {int(active.sum())} (a vertex: as many as the 61 torques and "
            "payload), where the NLP optimum has 43.",
            "- The Hessian below uses these multipliers (those of the LP's vertex, which need not be "
            "the NLP's).",
            f"- Hessian blocks (12 x 12 per interval): eigenvalues {ev.min():.3g} .. {ev.max():.3g}, "
            f"negative ones per block {neg.min()} .. {neg.max()}.",
            f"- Reduced to the null space of the dynamics rows ({Z.shape[1]} dimensions): eigenvalues "
            f"{er.min():.3g} .. {er.max():.3g}, {int((er < 0).sum())} negative.", "",
            "So clipping each block's negative eigenvalues discards most of the curvature, and even the "
            "reduced Hessian is indefinite: a convex QP step needs the curvature on the active manifold "
            "(the null space of the active rows), not a per-block projection.", ""]

    # 3. linear model validity from the smooth start
    T0 = initial_torques(p, "smooth")
    X0 = _core.rollout(core, _core.DiscreteMap(*args), p.X_initial, T0, 0.0, 0.0)
    out += ["## The LP step from the smooth start: predicted node-state change and nonlinear defects", "",
            "| move limit | payload kg | max node change: q1, q2 rad | dq1, dq2 rad/s | delta rates m/s | "
            "defects (scaled sum) |", "|---|---|---|---|---|---|"]
    for move in (1e-2, 1e-3, 1e-4, 1e-5):
        _, lpm = lp_at(p, X0, T0, 0.0, move)
        s = PiqpEngine().solve(lpm)
        Xn, Tn, mpn = unpack(p, lpm, s.x)
        F, _ = _core.bench.shoot(core, _core.DiscreteMap(*args), Xn, Tn, max(mpn, 0.0), 0.0)
        defect = float((np.abs(F - Xn[1:]) / SCALE).sum())
        dX = np.abs(Xn - X0).max(axis=0)
        out.append(f"| {move:g} | {mpn:.3g} | {dX[0]:.2g}, {dX[1]:.2g} | {dX[4]:.2g}, {dX[5]:.2g} | "
                   f"{dX[6]:.2g}, {dX[7]:.2g} | {defect:.3g} |")
    out += ["", "The linear model lets a step of 1e-4 (N m and kg) change the joint speeds and "
            "deflection rates of later nodes by tenths (the light arm's fast mode), and the interval "
            "maps' second-order error on that change (the defects, x 1e3 in the merit) outweighs "
            "the payload the step gains until the move limits are ~1e-5.", ""]
    out += sqp_steps(p)
    path = os.path.join(HERE, "results", "second_order.md")
    with open(path, "w") as f:
        f.write("\n".join(out))
    print("\n".join(out))


if __name__ == "__main__":
    main()
