"""The C++ core against a straightforward numpy implementation of the same linearisation and
sparse-form LP assembly (paper arm, m = 100 and m = 1000 set points).

Run:  cd /work/main && PYTHONPATH=python python3 bench/numpy_assembly.py [--repeats R]

Writes bench/results/numpy_assembly.md (a markdown section for bench/RESULTS.md) and
bench/results/numpy_assembly.json.

The numpy side (nothing from the C++ core but the model's modal constants, which NumpyArm
also takes from arm.link_constants):
- f(X, tau, m_p, I_p): `BatchArm`, the NumpyArm formulas (bench/numpy_reference.py) with a
  leading batch axis (einsum / matmul / batched np.linalg.solve), checked against C++ f;
- Jacobians of f by central differences (steps of NumpyArm.fd_jacobians, h = 6e-6 max(1, |p|)
  on p = [X, tau, m_p, I_p], except 6e-6 max(I_char, |I_p|) for I_p, see BatchArm;
  2 (2 n1 + n + 2) = 24 perturbed states);
- the discrete map: rk4 with n_sub sub-steps, torque held, and its Jacobians by the chain
  rule through the stages (the variational equations of the discrete map) with the FD
  Jacobians of f: the same recursion as cpp/src/discretisation.cpp;
  vectorised over all m intervals at once (intervals are independent given the iterate), a
  Python loop over the n_sub sub-steps and the 4 stages;
- the LP: the same rows, in the same order, as cpp/src/lp_assembly.cpp (sparse form) for this
  problem (d_max = None, no joint / speed / deflection bounds, no Delta_jump): dynamics
  equality rows, torque-speed rows at both ends of every interval, torque-speed rows at the
  interior sub-step points (at most 4 per interval, same stride), final-state rows with the 4
  slacks, and the payload bound and move limits as column bounds; built with vectorised
  index arithmetic into COO arrays, then scipy.sparse coo -> csc.
A second numpy baseline, the unbatched per-interval loop with NumpyArm.state_derivative /
NumpyArm.fd_jacobians, is timed on a few intervals and extrapolated (said so in the table),
and a plainer LP assembly with a Python loop over intervals and rows is timed as well.
"""
from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import scipy
import scipy.sparse as sp
from scipy.optimize import linprog

from flexdlcc import _core
from flexdlcc.cases import paper_two_link
from flexdlcc.solver import SolverOptions, initial_torques
from flexdlcc.solver.subproblem import lp_settings
from flexdlcc.solver.scales import payload_scale
from flexdlcc.solver.engines import LpSolver

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from numpy_reference import NumpyArm  # noqa: E402

OUT = HERE / "results"
SET_POINTS = (100, 1000)
PAYLOAD = 0.01          # kg, the iterate's payload (the paper arm's capacity is ~0.01-0.02 kg)
REL_STEP = 6e-6         # FD step, as NumpyArm.fd_jacobians
SUBSTEP_POINTS = 4      # LpSettings default
DM_FACTOR = 10.0        # payload move limit / the ILP's initial one
LP_METHOD = {100: ("simplex", "highs-ds"), 1000: ("ipm", "highs-ipm")}   # LpSolver, linprog (dual simplex
#                        takes 140-210 s on the m = 1000 LP here, the interior point method ~20 s)


# ------------------------------------------------------------------------------------------
# numpy f, batched
# ------------------------------------------------------------------------------------------
class BatchArm:
    """NumpyArm's f with a leading batch axis: X (B, 2n1), tau (B, n), mp, Ip (B,)."""

    def __init__(self, arm):
        ref = NumpyArm(arm)
        self.n, self.n1 = ref.n, ref.n1
        self.links = ref.links
        self.tip_mass, self.tip_inertia, self.gravity = ref.tip_mass, ref.tip_inertia, ref.gravity
        # Inertia scale of the FD step in I_p: the payload inertia acts through the tip slope on
        # the modal coordinates (I_p s_k^2 against the modal mass), so f is far from linear in I_p
        # on the scale 1 kg m^2; a step of rel_step * 1 kg m^2 has 1.6e-4 relative truncation error
        # on the paper arm (step scan), rel_step * I_char about 1e-8.
        lk = self.links[-1]
        sl = np.abs(lk["slope"]) if lk["N"] else np.zeros(0)
        self.I_char = float(min(np.diag(lk["Mphi"])[sl > 0] / sl[sl > 0] ** 2)) if np.any(sl > 0) else 1.0

    def _chain(self, z, zd):
        B, n1 = z.shape
        Jp = np.zeros((B, 2, n1))
        JA = np.zeros((B, n1))
        A = np.zeros(B)
        pdd0 = np.broadcast_to(-self.gravity, (B, 2)).copy()
        frames = []
        for i, lk in enumerate(self.links):
            N, f, L = lk["N"], lk["first"], lk["L"]
            A = A + z[:, i]
            JA[:, i] += 1.0
            Ad = np.einsum("bi,bi->b", JA, zd)
            t = np.stack([np.cos(A), np.sin(A)], axis=1)
            nrm = np.stack([-t[:, 1], t[:, 0]], axis=1)
            frames.append((t, nrm, Jp.copy(), JA.copy(), Ad, pdd0.copy()))
            d, dd = z[:, f:f + N], zd[:, f:f + N]
            e, ed = d.sum(1), dd.sum(1)
            Jp = Jp + (L * nrm - e[:, None] * t)[:, :, None] * JA[:, None, :]
            Jp[:, :, f:f + N] += nrm[:, :, None]
            pdd0 = pdd0 - (Ad ** 2)[:, None] * (L * t + e[:, None] * nrm) - (2.0 * Ad * ed)[:, None] * t
            A = A + d @ lk["slope"]
            JA[:, f:f + N] += lk["slope"]
        Ad = np.einsum("bi,bi->b", JA, zd)
        return frames, (Jp, JA, Ad, pdd0)

    def mass_and_bias(self, z, zd, mp, Ip):
        B, n1 = z.shape
        M = np.zeros((B, n1, n1))
        b = np.zeros((B, n1))
        frames, (Jt, JAt, _, pdd_tip) = self._chain(z, zd)
        for i, (lk, (t, nrm, Jp, JA, Ad, pdd0)) in enumerate(zip(self.links, frames)):
            N, f = lk["N"], lk["first"]
            d, dd = z[:, f:f + N], zd[:, f:f + N]
            cy, cdy = d @ lk["S"], dd @ lk["S"]
            Md = d @ lk["Mphi"]                                   # Mphi symmetric
            wMw = np.einsum("bi,bi->b", Md, d)
            JpT = Jp.transpose(0, 2, 1)                            # (B, n1, 2)
            JAJA = JA[:, :, None] * JA[:, None, :]
            # mass matrix
            Mi = lk["mass"] * (JpT @ Jp)
            v = np.einsum("bki,bk->bi", Jp, lk["Sx"] * nrm - cy[:, None] * t)
            vJ = v[:, :, None] * JA[:, None, :]
            Mi += vJ + vJ.transpose(0, 2, 1)
            Mi += (lk["Ixx"] + wMw)[:, None, None] * JAJA
            if N:
                cross = (np.einsum("bki,bk->bi", Jp, nrm)[:, :, None] * lk["S"][None, None, :]
                         + JA[:, :, None] * lk["Sxk"][None, None, :])
                Mi[:, :, f:f + N] += cross
                Mi[:, f:f + N, :] += cross.transpose(0, 2, 1)
                Mi[:, f:f + N, f:f + N] += lk["Mphi"]
            if i > 0 and lk["hub_mass"] > 0:
                Mi += lk["hub_mass"] * (JpT @ Jp)
            if lk["hub_inertia"] > 0:
                Mi += lk["hub_inertia"] * JAJA
            M += Mi
            # bias
            tp, np_ = np.einsum("bk,bk->b", t, pdd0), np.einsum("bk,bk->b", nrm, pdd0)
            F = (lk["mass"] * pdd0 - (Ad ** 2)[:, None] * (lk["Sx"] * t + cy[:, None] * nrm)
                 - (2.0 * Ad * cdy)[:, None] * t)
            Mo = lk["Sx"] * np_ - cy * tp + 2.0 * Ad * np.einsum("bi,bi->b", dd, Md)
            b += np.einsum("bki,bk->bi", Jp, F) + JA * Mo[:, None]
            if N:
                b[:, f:f + N] += np_[:, None] * lk["S"] - (Ad ** 2)[:, None] * Md
                b[:, f:f + N] += d @ lk["K"].T + dd * lk["damping"]
            if i > 0 and lk["hub_mass"] > 0:
                b += lk["hub_mass"] * np.einsum("bki,bk->bi", Jp, pdd0)
        mt, It = mp + self.tip_mass, Ip + self.tip_inertia
        M += mt[:, None, None] * (Jt.transpose(0, 2, 1) @ Jt) + It[:, None, None] * (JAt[:, :, None] * JAt[:, None, :])
        b += mt[:, None] * np.einsum("bki,bk->bi", Jt, pdd_tip)
        return M, b

    def f(self, X, tau, mp, Ip):
        n, n1 = self.n, self.n1
        z, zd = X[:, :n1], X[:, n1:]
        M, b = self.mass_and_bias(z, zd, mp, Ip)
        rhs = -b
        rhs[:, :n] += tau
        zdd = np.linalg.solve(M, rhs[:, :, None])[:, :, 0]        # batched LU, partial pivoting
        return np.concatenate([zd, zdd], axis=1)

    def f_fd(self, X, tau, mp, Ip, rel_step=REL_STEP):
        """f and its central-difference Jacobians for P points at once: f (P, ns),
        fX (P, ns, ns), fp (P, ns, n + 2) with columns [tau, m_p, I_p]."""
        P, ns = X.shape
        n = self.n
        p = np.concatenate([X, tau, mp[:, None], Ip[:, None]], axis=1)       # (P, q)
        q = p.shape[1]
        h = rel_step * np.maximum(1.0, np.abs(p))                            # (P, q)
        h[:, -1] = rel_step * np.maximum(self.I_char, np.abs(p[:, -1]))
        E = np.zeros((P, 2 * q + 1, q))
        idx = np.arange(q)
        E[:, 1 + idx, idx] = h
        E[:, 1 + q + idx, idx] = -h
        pp = (p[:, None, :] + E).reshape(-1, q)
        fv = self.f(pp[:, :ns], pp[:, ns:ns + n], pp[:, -2], pp[:, -1]).reshape(P, 2 * q + 1, ns)
        J = (fv[:, 1:1 + q] - fv[:, 1 + q:]) / (2.0 * h[:, :, None])         # (P, q, ns)
        J = J.transpose(0, 2, 1)
        return fv[:, 0], J[:, :, :ns], J[:, :, ns:]


# ------------------------------------------------------------------------------------------
# numpy linearisation (rk4, torque held) and LP assembly
# ------------------------------------------------------------------------------------------
def numpy_linearise(barm, n_sub, Omega, Xs, T, mp, Ip):
    """All intervals at once. Returns dict F (m, ns), Px (m, ns, ns), Pp (m, ns, n+2),
    sub_x (m, S, w), sub_Jx (m, S, w, ns), sub_Jp (m, S, w, n+2), S = n_sub - 1, w = n1 + n."""
    m = Xs.shape[0] - 1
    ns, n, n1 = Xs.shape[1], barm.n, barm.n1
    npar, w = n + 2, n1 + n
    h = Omega / n_sub
    Y = Xs[:-1].copy()
    mpv, Ipv = np.full(m, mp), np.full(m, Ip)
    I = np.eye(ns)
    Jx = np.broadcast_to(I, (m, ns, ns)).copy()
    Jp = np.zeros((m, ns, npar))
    S = n_sub - 1
    sub_x, sub_Jx, sub_Jp = np.empty((m, S, w)), np.empty((m, S, w, ns)), np.empty((m, S, w, npar))
    for s in range(n_sub):
        f1, x1, p1 = barm.f_fd(Y, T, mpv, Ipv)
        f2, x2, p2 = barm.f_fd(Y + 0.5 * h * f1, T, mpv, Ipv)
        f3, x3, p3 = barm.f_fd(Y + 0.5 * h * f2, T, mpv, Ipv)
        f4, x4, p4 = barm.f_fd(Y + h * f3, T, mpv, Ipv)
        k2x = x2 @ (I + 0.5 * h * x1)
        k2p = x2 @ (0.5 * h * p1) + p2
        k3x = x3 @ (I + 0.5 * h * k2x)
        k3p = x3 @ (0.5 * h * k2p) + p3
        k4x = x4 @ (I + h * k3x)
        k4p = x4 @ (h * k3p) + p4
        Sx = I + (h / 6) * (x1 + 2 * k2x + 2 * k3x + k4x)
        Sp = (h / 6) * (p1 + 2 * k2p + 2 * k3p + k4p)
        Y = Y + (h / 6) * (f1 + 2 * f2 + 2 * f3 + f4)
        Jp = Sx @ Jp + Sp
        Jx = Sx @ Jx
        if s + 1 < n_sub:
            sub_x[:, s] = Y[:, :w]
            sub_Jx[:, s] = Jx[:, :w]
            sub_Jp[:, s] = Jp[:, :w]
    return dict(F=Y, Px=Jx, Pp=Jp, sub_x=sub_x, sub_Jx=sub_Jx, sub_Jp=sub_Jp)


def numpy_assemble(lin, Xs, T, mp, Ip, cfg, substeps=True):
    """The sparse-form LP of cpp/src/lp_assembly.cpp for held torque (rk4) and this problem's
    constraint set, rows in the C++ order. Returns (A csc, row_lower, row_upper, cost,
    col_lower, col_upper, layout dict)."""
    Px, Pp, F = lin["Px"], lin["Pp"], lin["F"]
    m, ns = F.shape
    n, n1 = cfg["n"], cfg["n1"]
    K1, K2, dT, dm = cfg["K1"], cfg["K2"], cfg["Delta_T"], cfg["Delta_m"]
    K = m
    col_mp, col_Ip, col_T = 0, 1, 2
    col_zeta = 2 + n * K
    col_X = col_zeta + 4
    n_col = col_X + ns * m
    npar = n + 2
    R, C, V, lo, hi = [], [], [], [], []
    r0 = 0

    # columns: cost and bounds
    cost = np.zeros(n_col)
    cl = np.full(n_col, -np.inf)
    cu = np.full(n_col, np.inf)
    cost[col_mp] = -1.0
    cl[col_mp] = max(0.0, mp - dm)
    cu[col_mp] = min(cfg["payload_max"], mp + dm)
    cl[col_Ip] = cu[col_Ip] = Ip
    cl[col_T:col_zeta] = (T - dT).ravel()
    cu[col_T:col_zeta] = (T + dT).ravel()
    cost[col_zeta:col_X] = cfg["rho"]
    cl[col_zeta:col_X] = 0.0

    # 1. dynamics: X(j+1) - Px_j X(j) - Pp_j p_j = psi_j (+ Px_0 X(1) for j = 0)
    pk = np.concatenate([T, np.full((m, 1), mp), np.full((m, 1), Ip)], axis=1)     # (m, npar)
    psi = F - np.einsum("jrc,jc->jr", Px, Xs[:-1]) - np.einsum("jrc,jc->jr", Pp, pk)
    rhs = psi.copy()
    rhs[0] += Px[0] @ Xs[0]
    rows = r0 + np.arange(m * ns).reshape(m, ns)
    R.append(rows.ravel()); C.append((col_X + rows - r0).ravel()); V.append(np.ones(m * ns))
    xc = col_X + ns * (np.arange(1, m)[:, None, None] - 1) + np.arange(ns)[None, None, :]   # (m-1, 1, ns)
    R.append(np.broadcast_to(rows[1:, :, None], (m - 1, ns, ns)).ravel())
    C.append(np.broadcast_to(xc, (m - 1, ns, ns)).ravel())
    V.append(-Px[1:].ravel())
    pc = np.concatenate([col_T + n * np.arange(m)[:, None] + np.arange(n)[None, :],
                         np.full((m, 1), col_mp), np.full((m, 1), col_Ip)], axis=1)       # (m, npar)
    R.append(np.broadcast_to(rows[:, :, None], (m, ns, npar)).ravel())
    C.append(np.broadcast_to(pc[:, None, :], (m, ns, npar)).ravel())
    V.append(-Pp.ravel())
    lo.append(rhs.ravel()); hi.append(rhs.ravel())
    r0 += m * ns

    # 2. torque-speed rows at both ends of interval i: -K1 <= T(i) + K2 qdot(j) <= K1, j = i, i+1
    nr = 2 * n * K
    rows = r0 + np.arange(nr).reshape(K, n, 2)
    tcol = col_T + n * np.arange(K)[:, None] + np.arange(n)[None, :]                       # (K, n)
    R.append(rows.ravel()); C.append(np.repeat(tcol.ravel(), 2)); V.append(np.ones(nr))
    shift = np.zeros((K, n, 2))
    shift[0, :, 0] = K2 * Xs[0, n1:n1 + n]                                                # X(1) is given
    jst = np.arange(K)[:, None, None] + np.arange(2)[None, None, :]                       # state index j
    st_rows = np.broadcast_to(rows, (K, n, 2))
    st_cols = col_X + ns * (jst - 1) + n1 + np.arange(n)[None, :, None]
    keep = np.broadcast_to(jst > 0, (K, n, 2))
    R.append(st_rows[keep]); C.append(st_cols[keep])
    V.append(np.broadcast_to(K2[None, :, None], (K, n, 2))[keep])
    lo.append((-K1[None, :, None] - shift).ravel()); hi.append((K1[None, :, None] - shift).ravel())
    r0 += nr

    # 3. torque-speed rows at the interior sub-step points (linearised): x_s = x_s^k + Jx (X(j) - X^k(j)) + Jp (p - p^k)
    S = lin["sub_x"].shape[1] if substeps else 0
    if S > 0:
        stride = max(1, (S + SUBSTEP_POINTS - 1) // SUBSTEP_POINTS)
        qs = np.arange(stride - 1, S, stride)
        nq = len(qs)
        a = np.arange(n)
        gx = K2[None, None, :, None] * lin["sub_Jx"][:, qs][:, :, n1 + a, :]               # (m, nq, n, ns)
        gp = K2[None, None, :, None] * lin["sub_Jp"][:, qs][:, :, n1 + a, :]               # (m, nq, n, npar)
        xs = lin["sub_x"][:, qs][:, :, n1 + a]                                            # (m, nq, n)
        c0 = (K2 * xs - np.einsum("jqac,jc->jqa", gx, Xs[:-1]) - np.einsum("jqac,jc->jqa", gp, pk))
        sh = np.zeros((m, nq, n))
        sh[0] = gx[0] @ Xs[0]
        rows = r0 + np.arange(m * nq * n).reshape(m, nq, n)
        R.append(rows.ravel()); C.append(np.broadcast_to(tcol[:, None, :], (m, nq, n)).ravel()); V.append(np.ones(rows.size))
        xc = col_X + ns * (np.arange(1, m)[:, None, None, None] - 1) + np.arange(ns)
        R.append(np.broadcast_to(rows[1:, :, :, None], (m - 1, nq, n, ns)).ravel())
        C.append(np.broadcast_to(xc, (m - 1, nq, n, ns)).ravel())
        V.append(gx[1:].ravel())
        R.append(np.broadcast_to(rows[:, :, :, None], (m, nq, n, npar)).ravel())
        C.append(np.broadcast_to(pc[:, None, None, :], (m, nq, n, npar)).ravel())
        V.append(gp.ravel())
        lo.append((-K1 - c0 - sh).ravel()); hi.append((K1 - c0 - sh).ravel())
        r0 += rows.size

    # 4. final state with slacks: X_s - sc zeta <= X_f + tol, X_s + sc zeta >= X_f - tol
    q = np.arange(ns)
    vel = q >= n1
    modal = np.where(vel, q - n1, q) >= n
    g = np.where(modal, np.where(vel, 3, 2), np.where(vel, 1, 0))
    sc = cfg["slack_scale"][g]
    rows = r0 + np.arange(2 * ns).reshape(ns, 2)
    R.append(rows.ravel()); C.append(np.repeat(col_X + ns * (m - 1) + q, 2)); V.append(np.ones(2 * ns))
    R.append(rows.ravel()); C.append(np.repeat(col_zeta + g, 2)); V.append(np.stack([-sc, sc], 1).ravel())
    Xf, tol = cfg["X_final"], cfg["final_tol"]
    lo.append(np.stack([np.full(ns, -np.inf), Xf - tol], 1).ravel())
    hi.append(np.stack([Xf + tol, np.full(ns, np.inf)], 1).ravel())
    r0 += 2 * ns

    R, C, V = np.concatenate(R), np.concatenate(C), np.concatenate(V)
    nz = V != 0
    A = sp.coo_matrix((V[nz], (R[nz], C[nz])), shape=(r0, n_col)).tocsc()   # sums duplicates
    layout = dict(col_mp=col_mp, col_Ip=col_Ip, col_T=col_T, col_zeta=col_zeta, col_X=col_X, n_col=n_col, n_row=r0)
    return A, np.concatenate(lo), np.concatenate(hi), cost, cl, cu, layout


def numpy_assemble_loop(lin, Xs, T, mp, Ip, cfg):
    """The same LP (same rows, same order) built the plainer way: a Python loop over the
    intervals appending each interval's dense blocks (np.nonzero) to triplet lists, then
    coo -> csc. Row bounds and column data are computed as in numpy_assemble."""
    Px, Pp, F = lin["Px"], lin["Pp"], lin["F"]
    m, ns = F.shape
    n, n1 = cfg["n"], cfg["n1"]
    K1, K2, dT, dm = cfg["K1"], cfg["K2"], cfg["Delta_T"], cfg["Delta_m"]
    col_mp, col_Ip, col_T = 0, 1, 2
    col_zeta = 2 + n * m
    col_X = col_zeta + 4
    n_col = col_X + ns * m
    cost = np.zeros(n_col)
    cl = np.full(n_col, -np.inf)
    cu = np.full(n_col, np.inf)
    cost[col_mp] = -1.0
    cl[col_mp] = max(0.0, mp - dm)
    cu[col_mp] = min(cfg["payload_max"], mp + dm)
    cl[col_Ip] = cu[col_Ip] = Ip
    cl[col_T:col_zeta] = (T - dT).ravel()
    cu[col_T:col_zeta] = (T + dT).ravel()
    cost[col_zeta:col_X] = cfg["rho"]
    cl[col_zeta:col_X] = 0.0
    R, C, V, lo, hi = [], [], [], [], []
    r0 = 0
    ar_ns = np.arange(ns)
    def block(rows, cols, M):
        i, k = np.nonzero(M)
        R.append(rows[i]); C.append(cols[k]); V.append(M[i, k])
    for j in range(m):                                        # dynamics rows of interval j
        pk = np.concatenate([T[j], [mp, Ip]])
        rhs = F[j] - Px[j] @ Xs[j] - Pp[j] @ pk
        if j == 0:
            rhs = rhs + Px[0] @ Xs[0]
        rows = r0 + ar_ns
        R.append(rows); C.append(col_X + ns * j + ar_ns); V.append(np.ones(ns))
        if j > 0:
            block(rows, col_X + ns * (j - 1) + ar_ns, -Px[j])
        block(rows, np.concatenate([col_T + n * j + np.arange(n), [col_mp, col_Ip]]), -Pp[j])
        lo.append(rhs); hi.append(rhs)
        r0 += ns
    for i in range(m):                                        # torque-speed rows at both ends
        for a in range(n):
            for j in (i, i + 1):
                R.append([r0]); C.append([col_T + n * i + a]); V.append([1.0])
                if j == 0:
                    sh = K2[a] * Xs[0, n1 + a]
                else:
                    sh = 0.0
                    R.append([r0]); C.append([col_X + ns * (j - 1) + n1 + a]); V.append([K2[a]])
                lo.append([-K1[a] - sh]); hi.append([K1[a] - sh])
                r0 += 1
    S = lin["sub_x"].shape[1]
    if S > 0:                                                 # sub-step torque-speed rows
        stride = max(1, (S + SUBSTEP_POINTS - 1) // SUBSTEP_POINTS)
        for j in range(m):
            pk = np.concatenate([T[j], [mp, Ip]])
            pcols = np.concatenate([col_T + n * j + np.arange(n), [col_mp, col_Ip]])
            for q in range(stride - 1, S, stride):
                for a in range(n):
                    gx = K2[a] * lin["sub_Jx"][j, q, n1 + a]
                    gp = K2[a] * lin["sub_Jp"][j, q, n1 + a]
                    c0 = K2[a] * lin["sub_x"][j, q, n1 + a] - gx @ Xs[j] - gp @ pk
                    R.append([r0]); C.append([col_T + n * j + a]); V.append([1.0])
                    if j == 0:
                        sh = gx @ Xs[0]
                    else:
                        sh = 0.0
                        block(np.array([r0]), col_X + ns * (j - 1) + ar_ns, gx[None, :])
                    block(np.array([r0]), pcols, gp[None, :])
                    lo.append([-K1[a] - c0 - sh]); hi.append([K1[a] - c0 - sh])
                    r0 += 1
    for q in range(ns):                                       # final state with slacks
        vel = q >= n1
        modal = (q - n1 if vel else q) >= n
        g = (3 if vel else 2) if modal else (1 if vel else 0)
        sc = cfg["slack_scale"][g]
        for sgn, l, u in ((-1.0, -np.inf, cfg["X_final"][q] + cfg["final_tol"][q]),
                          (1.0, cfg["X_final"][q] - cfg["final_tol"][q], np.inf)):
            R.append([r0, r0]); C.append([col_X + ns * (m - 1) + q, col_zeta + g]); V.append([1.0, sgn * sc])
            lo.append([l]); hi.append([u])
            r0 += 1
    R, C, V = np.concatenate(R), np.concatenate(C), np.concatenate(V)
    nz = V != 0
    A = sp.coo_matrix((V[nz], (R[nz], C[nz])), shape=(r0, n_col)).tocsc()
    layout = dict(col_mp=col_mp, col_Ip=col_Ip, col_T=col_T, col_zeta=col_zeta, col_X=col_X, n_col=n_col, n_row=r0)
    return A, np.concatenate(lo), np.concatenate(hi), cost, cl, cu, layout


# ------------------------------------------------------------------------------------------
# unbatched baseline: a loop over intervals and sub-steps with NumpyArm (one state at a time)
# ------------------------------------------------------------------------------------------
def loop_linearise_intervals(narm, n_sub, Omega, Xs, T, mp, Ip, intervals):
    ns = Xs.shape[1]
    h = Omega / n_sub
    I = np.eye(ns)
    out = []
    for j in intervals:
        Y = Xs[j].copy()
        Jx, Jp = np.eye(ns), np.zeros((ns, narm.n + 2))
        subs = []
        for s in range(n_sub):
            ks = []
            Yi = Y
            for c in (0.0, 0.5, 0.5, 1.0):
                if ks:
                    Yi = Y + c * h * ks[-1][0]
                f = narm.state_derivative(Yi, T[j], mp, Ip)
                fX, fT, fm, fI = narm.fd_jacobians(Yi, T[j], mp, Ip)
                ks.append((f, fX, np.column_stack([fT, fm, fI])))
            (f1, x1, p1), (f2, x2, p2), (f3, x3, p3), (f4, x4, p4) = ks
            k2x = x2 @ (I + 0.5 * h * x1); k2p = x2 @ (0.5 * h * p1) + p2
            k3x = x3 @ (I + 0.5 * h * k2x); k3p = x3 @ (0.5 * h * k2p) + p3
            k4x = x4 @ (I + h * k3x); k4p = x4 @ (h * k3p) + p4
            Sx = I + (h / 6) * (x1 + 2 * k2x + 2 * k3x + k4x)
            Sp = (h / 6) * (p1 + 2 * k2p + 2 * k3p + k4p)
            Y = Y + (h / 6) * (f1 + 2 * f2 + 2 * f3 + f4)
            Jp = Sx @ Jp + Sp
            Jx = Sx @ Jx
            if s + 1 < n_sub:
                subs.append((Y[:narm.n1 + narm.n].copy(), Jx[:narm.n1 + narm.n].copy(), Jp[:narm.n1 + narm.n].copy()))
        out.append((Y, Jx, Jp, subs))
    return out


# ------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------
def cpp_csc(lp):
    return lp.A


def linprog_solve(A, lo, hi, cost, cl, cu, method="highs"):
    """scipy linprog (HiGHS) on rows lo <= A x <= hi."""
    A = sp.csr_matrix(A)
    eq = lo == hi
    up = ~eq & np.isfinite(hi)
    dn = ~eq & np.isfinite(lo)
    A_ub = sp.vstack([A[up], -A[dn]]).tocsc()
    b_ub = np.concatenate([hi[up], -lo[dn]])
    bounds = np.column_stack([np.where(np.isfinite(cl), cl, -np.inf), np.where(np.isfinite(cu), cu, np.inf)])
    t0 = time.perf_counter()
    res = linprog(cost, A_ub=A_ub, b_ub=b_ub, A_eq=A[eq].tocsc(), b_eq=lo[eq], bounds=bounds, method=method,
                  options=dict(primal_feasibility_tolerance=1e-9, dual_feasibility_tolerance=1e-9))
    return res, time.perf_counter() - t0


def rel(a, b):
    """max |a - b| / max |b|."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def median_time(times):
    return statistics.median(times)


def git_rev():
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE.parent, capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "cpp", "python"], cwd=HERE.parent,
                               capture_output=True, text=True).stdout.strip()
        return rev + (" (+ uncommitted changes in cpp/ or python/)" if dirty else "")
    except OSError:
        return "?"


# ------------------------------------------------------------------------------------------
def setup(m):
    p = paper_two_link().replace(set_points=m)
    core = p.arm.core
    scheme, n_sub, Omega = p.scheme_used, p.n_sub_used, p.interval
    assert scheme == "rk4", scheme
    T = initial_torques(p, "smooth", PAYLOAD)
    Xs = np.asarray(_core.rollout(core, _core.DiscreteMap(scheme, n_sub, Omega), p.X_initial, T, PAYLOAD, 0.0))
    s = lp_settings(p, SolverOptions())
    s.Delta_T = p.K1.copy()                      # the ILP's first-iteration move limits
    # Payload move limit: 10x the ILP's first-iteration one, so that the LP optimum is decided by
    # the torque rows and dynamics, not by the payload's column bound (with the ILP's own
    # 0.36 kg the optimum sits on that bound, a degenerate and trivial check).
    s.Delta_m = DM_FACTOR * payload_scale(p)
    cfg = dict(n=p.arm.n_links, n1=p.arm.n_coordinates, K1=p.K1, K2=p.K2, Delta_T=np.asarray(s.Delta_T),
               Delta_m=s.Delta_m, payload_max=p.payload_bound, rho=s.rho, slack_scale=np.asarray(s.slack_scale),
               X_final=np.asarray(s.X_final), final_tol=np.asarray(s.final_tol))
    s_nosub = lp_settings(p, SolverOptions())     # the same without the sub-step torque rows (breakdown)
    s_nosub.Delta_T, s_nosub.Delta_m, s_nosub.torque_bound_substeps = s.Delta_T, s.Delta_m, False
    return dict(p=p, core=core, scheme=scheme, n_sub=n_sub, Omega=Omega, T=T, Xs=Xs, s=s, s_nosub=s_nosub, cfg=cfg,
                Ip=p.payload_inertia)


def checks(c, barm, narm):
    """Equivalence of the numpy linearisation and LP with the C++ ones."""
    p, core = c["p"], c["core"]
    Xs, T, Ip = c["Xs"], c["T"], c["Ip"]
    m = Xs.shape[0] - 1
    out = {}
    # f on the iterate's states
    nf = barm.f(Xs[:-1], T, np.full(m, PAYLOAD), np.full(m, Ip))
    cf = np.array([p.arm.state_derivative(Xs[j], T[j], PAYLOAD, Ip) for j in range(m)])
    out["f_rel"] = rel(nf, cf)
    lin_c = _core.linearise(core, _core.DiscreteMap(c["scheme"], c["n_sub"], c["Omega"]), Xs, T, PAYLOAD, Ip, 1)
    lin_n = numpy_linearise(barm, c["n_sub"], c["Omega"], Xs, T, PAYLOAD, Ip)
    Pp_c = np.asarray(lin_c.psi_p)
    n = p.arm.n_links
    out["F_rel"] = rel(lin_n["F"], np.asarray(lin_c.next_states))
    out["Psi_x_rel"] = rel(lin_n["Px"], np.asarray(lin_c.psi_x))
    out["Psi_T_rel"] = rel(lin_n["Pp"][:, :, :n], Pp_c[:, :, :n])
    out["Psi_m_rel"] = rel(lin_n["Pp"][:, :, n], Pp_c[:, :, n])
    out["Psi_I_rel"] = rel(lin_n["Pp"][:, :, n + 1], Pp_c[:, :, n + 1])
    out["affine_rel"] = rel(lin_n["F"] - np.einsum("jrc,jc->jr", lin_n["Px"], Xs[:-1])
                            - np.einsum("jrc,jc->jr", lin_n["Pp"],
                                        np.concatenate([T, np.full((m, 1), PAYLOAD), np.full((m, 1), Ip)], 1)),
                            np.asarray(lin_c.affine_terms))
    # the batched numpy linearisation against the unbatched NumpyArm loop on a few intervals
    js = [0, m // 2, m - 1]
    loop = loop_linearise_intervals(narm, c["n_sub"], c["Omega"], Xs, T, PAYLOAD, Ip, js)
    out["loop_vs_batched_Psi_rel"] = max(max(rel(Jx, lin_n["Px"][j]), rel(Jp[:, :-1], lin_n["Pp"][j][:, :-1]))
                                         for j, (_, Jx, Jp, _) in zip(js, loop))
    # LP matrices
    lp = _core.assemble_lp(core, lin_c, c["s"], None)
    A_c = cpp_csc(lp)
    A_n, lo_n, hi_n, cost_n, cl_n, cu_n, lay = numpy_assemble(lin_n, Xs, T, PAYLOAD, Ip, c["cfg"])
    assert A_n.shape == A_c.shape, (A_n.shape, A_c.shape)
    for k in ("col_mp", "col_Ip", "col_T", "col_zeta", "col_X"):
        assert lay[k] == lp[k], k
    out["n_row"], out["n_col"], out["nnz_cpp"], out["nnz_numpy"] = int(lp.n_row), int(lp.n_col), int(A_c.nnz), int(A_n.nnz)
    out["rows_by_group"] = {_core.ROW_GROUPS[g]: int(k) for g, k in enumerate(np.bincount(lp.row_group)) if k}
    D = (A_n - A_c).tocoo()
    out["A_rel"] = float(np.abs(D.data).max() / np.abs(A_c.data).max()) if D.nnz else 0.0
    out["pattern_equal"] = bool(((A_n != 0) != (A_c != 0)).nnz == 0)
    fin_c = np.isfinite(lp.row_lower), np.isfinite(lp.row_upper)
    assert np.array_equal(fin_c[0], np.isfinite(lo_n)) and np.array_equal(fin_c[1], np.isfinite(hi_n))
    rb = np.concatenate([lo_n[fin_c[0]], hi_n[fin_c[1]]])
    rc = np.concatenate([lp.row_lower[fin_c[0]], lp.row_upper[fin_c[1]]])
    out["row_bounds_abs"] = float(np.max(np.abs(rb - rc)))
    out["row_bounds_rel"] = rel(rb, rc)
    out["col_bounds_equal"] = bool(np.array_equal(cl_n, lp.col_lower) and np.array_equal(cu_n, lp.col_upper))
    out["cost_equal"] = bool(np.array_equal(cost_n, lp.cost))
    # LP optima
    lp0 = _core.assemble_lp(core, lin_c, c["s_nosub"], None)
    A0 = numpy_assemble(lin_n, Xs, T, PAYLOAD, Ip, c["cfg"], substeps=False)[0]
    out["nosub_n_row"], out["nosub_nnz_cpp"] = int(lp0.n_row), int(len(lp0.a_value))
    out["nosub_A_rel"] = float(abs(A0 - cpp_csc(lp0)).max() / np.abs(lp0.a_value).max())
    # numpy-only entries: FD noise where the C++ Jacobian is exactly zero
    extra = ((A_n != 0) > (A_c != 0))
    ex = extra.tocoo()
    out["numpy_only_entries"] = int(ex.nnz)
    out["numpy_only_max_abs"] = float(np.abs(np.asarray(A_n[ex.row, ex.col])).max()) if ex.nnz else 0.0
    out["cpp_only_entries"] = int(((A_c != 0) > (A_n != 0)).nnz)
    out["numpy_only_cols"] = sorted({int((cc - lp.col_X) % (2 * p.arm.n_coordinates)) for cc in ex.col
                                     if cc >= lp.col_X})
    A_l, lo_l, hi_l, cost_l, cl_l, cu_l, _ = numpy_assemble_loop(lin_n, Xs, T, PAYLOAD, Ip, c["cfg"])
    out["loop_assembly_identical"] = bool((A_l != A_n).nnz == 0 and np.array_equal(np.isfinite(lo_l), np.isfinite(lo_n))
                                          and np.array_equal(np.isfinite(hi_l), np.isfinite(hi_n))
                                          and np.array_equal(cost_l, cost_n) and np.array_equal(cl_l, cl_n)
                                          and np.array_equal(cu_l, cu_n))
    out["loop_assembly_max_abs_diff"] = float(abs(A_l - A_n).max())
    fl, fh = np.isfinite(lo_n), np.isfinite(hi_n)
    out["loop_assembly_bounds_max_abs_diff"] = float(max(np.abs(lo_l[fl] - lo_n[fl]).max(), np.abs(hi_l[fh] - hi_n[fh]).max()))
    meth, lmeth = LP_METHOD[m]
    out["lp_methods"] = dict(LpSolver=meth, linprog=lmeth)
    sol = LpSolver(meth).solve(lp)
    assert sol.status == "optimal", sol.status
    res_c, t_c = linprog_solve(A_c, np.asarray(lp.row_lower), np.asarray(lp.row_upper), np.asarray(lp.cost),
                               np.asarray(lp.col_lower), np.asarray(lp.col_upper), lmeth)
    res_n, t_n = linprog_solve(A_n, lo_n, hi_n, cost_n, cl_n, cu_n, lmeth)
    assert res_c.status == 0 and res_n.status == 0, (res_c.message, res_n.message)
    zc = slice(lay["col_zeta"], lay["col_zeta"] + 4)
    out["lp"] = dict(
        cpp_LpSolver=dict(objective=sol.objective, payload=float(sol.x[0]), zeta=sol.x[zc].tolist(), seconds=sol.seconds),
        cpp_linprog=dict(objective=float(res_c.fun), payload=float(res_c.x[0]), zeta=res_c.x[zc].tolist(), seconds=t_c),
        numpy_linprog=dict(objective=float(res_n.fun), payload=float(res_n.x[0]), zeta=res_n.x[zc].tolist(), seconds=t_n),
    )
    out["lp_obj_rel_numpy_vs_cpp"] = abs(res_n.fun - sol.objective) / abs(sol.objective)
    out["lp_obj_rel_linprog_vs_LpSolver"] = abs(res_c.fun - sol.objective) / abs(sol.objective)
    out["lp_payload_rel_numpy_vs_cpp"] = abs(res_n.x[0] - sol.x[0]) / abs(sol.x[0])
    out["lp_torque_max_abs_numpy_vs_cpp"] = float(np.max(np.abs(res_n.x[lay["col_T"]:lay["col_zeta"]]
                                                                - sol.x[lay["col_T"]:lay["col_zeta"]])))
    return out


def timings(cases, barm, narm, repeats):
    """Interleaved: per repeat, per m: C++ linearise (threads 1, 2), C++ assemble, numpy
    linearise, numpy assemble. Median over repeats."""
    keys = ("cpp_lin_t1", "cpp_lin_t2", "cpp_asm", "np_lin", "np_asm", "np_asm_loop", "cpp_asm_nosub",
            "np_asm_nosub", "np_loop_lin_per_interval")
    tt = {m: {k: [] for k in keys} for m in cases}
    kloop = {m: max(1, min(4, 400 // (c["n_sub"] * 4 * 25))) for m, c in cases.items()}
    for rep in range(repeats):
        for m, c in cases.items():
            core, Xs, T, Ip = c["core"], c["Xs"], c["T"], c["Ip"]
            t0 = time.perf_counter()
            lin = _core.linearise(core, _core.DiscreteMap(c["scheme"], c["n_sub"], c["Omega"]), Xs, T, PAYLOAD, Ip, 1)
            t1 = time.perf_counter()
            _core.linearise(core, _core.DiscreteMap(c["scheme"], c["n_sub"], c["Omega"]), Xs, T, PAYLOAD, Ip, 2)
            t2 = time.perf_counter()
            _core.assemble_lp(core, lin, c["s"], None)
            t3 = time.perf_counter()
            ln = numpy_linearise(barm, c["n_sub"], c["Omega"], Xs, T, PAYLOAD, Ip)
            t4 = time.perf_counter()
            numpy_assemble(ln, Xs, T, PAYLOAD, Ip, c["cfg"])
            t5 = time.perf_counter()
            numpy_assemble_loop(ln, Xs, T, PAYLOAD, Ip, c["cfg"])
            t6 = time.perf_counter()
            _core.assemble_lp(core, lin, c["s_nosub"], None)
            t7 = time.perf_counter()
            numpy_assemble(ln, Xs, T, PAYLOAD, Ip, c["cfg"], substeps=False)
            t8 = time.perf_counter()
            # unbatched NumpyArm loop: a few intervals per repeat (different ones each time)
            k = kloop[m]
            js = [(rep * k + i) % m for i in range(k)]
            loop_linearise_intervals(narm, c["n_sub"], c["Omega"], Xs, T, PAYLOAD, Ip, js)
            t9 = time.perf_counter()
            for key, v in zip(keys, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5, t7 - t6, t8 - t7, (t9 - t8) / k)):
                tt[m][key].append(v)
    loop = {m: dict(intervals_timed_per_repeat=kloop[m], per_interval=median_time(tt[m]["np_loop_lin_per_interval"]),
                    extrapolated=median_time(tt[m]["np_loop_lin_per_interval"]) * m) for m in cases}
    return tt, loop


def fmt_t(s):
    if s >= 1:
        return f"{s:.2f} s"
    if s >= 1e-3:
        return f"{s * 1e3:.1f} ms"
    return f"{s * 1e6:.0f} us"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=11)
    args = ap.parse_args()
    t_start = time.perf_counter()
    load0 = os.getloadavg()
    cases = {m: setup(m) for m in SET_POINTS}
    p0 = cases[SET_POINTS[0]]["p"]
    barm, narm = BatchArm(p0.arm), NumpyArm(p0.arm)
    chk = {m: checks(c, barm, narm) for m, c in cases.items()}
    tt, loop = timings(cases, barm, narm, args.repeats)
    load1 = os.getloadavg()

    res = {"generated": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "git": git_rev(),
           "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()}",
           "python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
           "core_so": str(Path(_core.__file__).name), "core_so_mtime": datetime.fromtimestamp(
               Path(_core.__file__).stat().st_mtime, timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
           "repeats": args.repeats, "payload_iterate": PAYLOAD, "dm_factor": DM_FACTOR, "loadavg_start": load0, "loadavg_end": load1,
           "cases": {}}
    for m, c in cases.items():
        med = {k: median_time(v) for k, v in tt[m].items()}
        r = dict(set_points=m, scheme=c["scheme"], n_sub=c["n_sub"], Omega=c["Omega"],
                 times_median_s=med, times_all_s=tt[m], checks=chk[m], numpy_loop=loop[m])
        r["ratios"] = dict(
            linearise_t1=med["np_lin"] / med["cpp_lin_t1"], linearise_t2=med["np_lin"] / med["cpp_lin_t2"],
            assemble=med["np_asm"] / med["cpp_asm"], assemble_loop=med["np_asm_loop"] / med["cpp_asm"],
            assemble_nosub=med["np_asm_nosub"] / med["cpp_asm_nosub"],
            total_t1=(med["np_lin"] + med["np_asm"]) / (med["cpp_lin_t1"] + med["cpp_asm"]),
            total_t2=(med["np_lin"] + med["np_asm"]) / (med["cpp_lin_t2"] + med["cpp_asm"]),
            loop_linearise_t1=loop[m]["extrapolated"] / med["cpp_lin_t1"])
        # per-repeat ratios (the pair measured back to back), median
        r["ratios"]["assemble_paired_median"] = statistics.median(
            a / b for a, b in zip(tt[m]["np_asm"], tt[m]["cpp_asm"]))
        r["ratios"]["linearise_t1_paired_median"] = statistics.median(
            a / b for a, b in zip(tt[m]["np_lin"], tt[m]["cpp_lin_t1"]))
        res["cases"][str(m)] = r
    res["run_seconds"] = time.perf_counter() - t_start
    r1000 = res["cases"]["1000"]["ratios"]["assemble"]
    r1000l = res["cases"]["1000"]["ratios"]["assemble_loop"]
    res["target"] = dict(text="C++ assembly at least 20x faster than numpy at m = 1000",
                         baseline="numpy vectorised assembly", met=bool(r1000 >= 20), ratio=r1000,
                         loop_baseline=dict(baseline="numpy loop over intervals and rows", met=bool(r1000l >= 20),
                                            ratio=r1000l))
    OUT.mkdir(exist_ok=True)
    (OUT / "numpy_assembly.json").write_text(json.dumps(res, indent=1, default=float))
    (OUT / "numpy_assembly.md").write_text(markdown(res))
    print(markdown(res))


def markdown(res):
    L = []
    L.append("## C++ core vs numpy: linearisation and LP assembly\n")
    L.append(f"Generated by `bench/numpy_assembly.py` ({res['generated']}; git {res['git']}; "
             f"{res['core_so']} built {res['core_so_mtime']}). Machine: {res['machine']}, Python {res['python']}, "
             f"numpy {res['numpy']}, scipy {res['scipy']}, numpy BLAS single-threaded. Load average at start / end: "
             f"{' '.join(f'{x:.2f}' for x in res['loadavg_start'])} / {' '.join(f'{x:.2f}' for x in res['loadavg_end'])} "
             f"(2 cores shared with other work: absolute times are noisy, the ratios less so). "
             f"Run time {res['run_seconds']:.0f} s.\n")
    c1 = res["cases"]
    L.append("**Setup.** `flexdlcc.cases.paper_two_link()` (d_max = None) with `.replace(set_points=m)`; scheme and "
             "n_sub chosen by the package: " + "; ".join(
                 f"m = {m}: {c1[str(m)]['scheme']}, n_sub = {c1[str(m)]['n_sub']}, Omega = {c1[str(m)]['Omega']:g} s"
                 for m in SET_POINTS) +
             f". Iterate: the 'smooth' initial torques (inverse dynamics of a quintic rest-to-rest joint motion) "
             f"with m_p = {res['payload_iterate']} kg, I_p = 0, states from the C++ rollout. LP settings: "
             "`flexdlcc.solver.subproblem.lp_settings(problem, SolverOptions())`, sparse form, Delta_T = K1 (the ILP's first torque move "
             f"limit) and Delta_m = {res['dm_factor']:g} x the ILP's first payload move limit (so that the LP optimum is "
             "set by the constraints, not by the payload's column bound).\n")
    L.append("**C++.** `_core.linearise(arm.core, _core.DiscreteMap(scheme, n_sub, Omega), X, T, m_p, I_p, threads)` (exact AutoDiff "
             "Jacobians of f, chain rule through the rk4 stages) and `flexdlcc._core.assemble_lp(core, lin, settings, "
             "None)` (Eigen triplets -> compressed column matrix, handed to numpy as read-only views of the `LpData`), both timed from Python.\n")
    L.append("**numpy.** `bench/numpy_assembly.py`: f is `NumpyArm`'s formulas (bench/numpy_reference.py) with a "
             "leading batch axis (einsum/matmul, batched `np.linalg.solve`); the Jacobians of f are central "
             "differences (step 6e-6 max(1, |p|) as `NumpyArm.fd_jacobians`, except 6e-6 max(I_char, |I_p|) for I_p with "
             "I_char = min_k M_kk / s_k^2 of the last link's modes (f is far from linear in I_p on the scale "
             "1 kg m^2: that step gives 1.6e-4 relative error in df/dI_p, this one ~1e-8); 24 perturbed states); the Psi matrices "
             "are the chain rule through the rk4 stages and sub-steps with those FD Jacobians (the discrete "
             "variational equations, the same recursion as the C++), vectorised over all m intervals at once, a Python "
             "loop over the n_sub sub-steps x 4 stages. The LP is assembled by vectorised index arithmetic into COO "
             "arrays and `scipy.sparse.coo_matrix(...).tocsc()`, with the same rows in the same order as "
             "cpp/src/lp_assembly.cpp: dynamics equality rows, torque-speed rows at both ends of each interval, "
             "torque-speed rows at the interior sub-step points (at most 4 per interval, same stride), final-state "
             "rows with the 4 slacks; payload bound and move limits are column bounds, as in the C++. (This problem "
             "has no joint, speed or deflection bounds and d_max = None, so the C++ builds no other rows.) "
             "'LP assembly (numpy loop over intervals and rows)' is the same LP built the plainer way: a Python loop "
             "over intervals and rows appending each block's non-zeros (np.nonzero) to triplet lists, then coo -> csc "
             "(checked identical to the vectorised one). "
             "'linearisation, numpy loop' is the unbatched alternative: a Python loop over intervals with "
             "`NumpyArm.state_derivative` and `NumpyArm.fd_jacobians` one state at a time; it is **timed on a few "
             "intervals per repeat only (different ones each repeat) and extrapolated linearly to m** (every interval "
             "costs the same: same n_sub, same work).\n")
    L.append("### Equivalence checks\n")
    L.append("Relative errors are max |numpy - C++| / max |C++| over all intervals (entries).\n")
    L.append("| check | " + " | ".join(f"m = {m}" for m in SET_POINTS) + " |")
    L.append("|---|" + "---:|" * len(SET_POINTS))
    ck = {m: c1[str(m)]["checks"] for m in SET_POINTS}
    def row(name, fn):
        L.append(f"| {name} | " + " | ".join(fn(ck[m]) for m in SET_POINTS) + " |")
    row("LP size rows x cols (non-zeros C++ / numpy)", lambda c: f"{c['n_row']} x {c['n_col']} ({c['nnz_cpp']} / {c['nnz_numpy']})")
    row("rows by group (C++)", lambda c: ", ".join(f"{k} {v}" for k, v in c["rows_by_group"].items()))
    row("f on the iterate's states", lambda c: f"{c['f_rel']:.1e}")
    row("F_j (next states of the discrete map)", lambda c: f"{c['F_rel']:.1e}")
    row("Psi_x", lambda c: f"{c['Psi_x_rel']:.1e}")
    row("Psi_T", lambda c: f"{c['Psi_T_rel']:.1e}")
    row("Psi_m", lambda c: f"{c['Psi_m_rel']:.1e}")
    row("Psi_I", lambda c: f"{c['Psi_I_rel']:.1e}")
    row("affine terms Psi_j", lambda c: f"{c['affine_rel']:.1e}")
    row("batched numpy vs NumpyArm loop, Psi_x, Psi_T, Psi_m (3 intervals)", lambda c: f"{c['loop_vs_batched_Psi_rel']:.1e}")
    row("LP matrix A: max abs diff / max abs entry", lambda c: f"{c['A_rel']:.1e}")
    row("sparsity: entries only in numpy / only in C++ (max abs of the numpy-only ones)",
        lambda c: f"{c['numpy_only_entries']} / {c['cpp_only_entries']} ({c['numpy_only_max_abs']:.1e})")
    row("loop assembly vs vectorised: A, costs, column bounds identical; row bounds max abs diff",
        lambda c: f"{'yes' if c['loop_assembly_identical'] else 'no'}; {c['loop_assembly_bounds_max_abs_diff']:.1e}")
    row("LP without sub-step rows (breakdown timing only): A max abs diff / max abs entry", lambda c: f"{c['nosub_A_rel']:.1e}")
    row("finite row bounds: max abs diff (rel)", lambda c: f"{c['row_bounds_abs']:.1e} ({c['row_bounds_rel']:.1e})")
    row("column bounds, costs identical", lambda c: "yes" if c["col_bounds_equal"] and c["cost_equal"] else "no")
    row("LP solver (LpSolver / linprog method)", lambda c: f"{c['lp_methods']['LpSolver']} / {c['lp_methods']['linprog']}")
    row("LP optimum (minimised objective) C++ LP, LpSolver", lambda c: f"{c['lp']['cpp_LpSolver']['objective']:.10g}")
    row("LP optimum C++ LP, linprog", lambda c: f"{c['lp']['cpp_linprog']['objective']:.10g}")
    row("LP optimum numpy LP, linprog", lambda c: f"{c['lp']['numpy_linprog']['objective']:.10g}")
    row("rel. diff numpy LP vs C++ LP (objective)", lambda c: f"{c['lp_obj_rel_numpy_vs_cpp']:.1e}")
    row("rel. diff linprog vs LpSolver on the C++ LP", lambda c: f"{c['lp_obj_rel_linprog_vs_LpSolver']:.1e}")
    row("LP payload m_p: C++ / numpy (rel. diff)", lambda c: f"{c['lp']['cpp_LpSolver']['payload']:.8g} / "
        f"{c['lp']['numpy_linprog']['payload']:.8g} ({c['lp_payload_rel_numpy_vs_cpp']:.1e})")
    row("LP slacks zeta (numpy LP)", lambda c: ", ".join(f"{z:.1e}" for z in c["lp"]["numpy_linprog"]["zeta"]))
    row("LP solve time [s]: LpSolver C++ / linprog C++ / linprog numpy", lambda c: f"{c['lp']['cpp_LpSolver']['seconds']:.1f} / "
        f"{c['lp']['cpp_linprog']['seconds']:.1f} / {c['lp']['numpy_linprog']['seconds']:.1f}")
    L.append("")
    L.append("Entries only in numpy are central-difference noise where the C++ Jacobian is exactly zero: the "
             "derivatives with respect to the first joint angle (state column(s) " + ", ".join(
                 str(x) for x in sorted(set(sum((ck[m]["numpy_only_cols"] for m in SET_POINTS), [])))) +
             "; the horizontal arm's dynamics does not depend on theta_1), which the C++ "
             "AutoDiff Jacobian gets exactly. The optimal torques are not compared: the LP optimum need not be unique.\n")
    L.append("Tolerances (pass/fail below): F, Psi_x, Psi_T, Psi_m, Psi_I <= 1e-6 relative "
             "(central differences); LP optimum (objective) <= 1e-6 relative. Status: " + ", ".join(
                 f"m = {m}: {'pass' if passes(ck[m]) else 'FAIL'}" for m in SET_POINTS) + ".\n")
    L.append(f"### Times (median of {res['repeats']} interleaved repeats; ratio = numpy / C++)\n")
    L.append("| m | n_sub | step | C++ threads=1 | C++ threads=2 | numpy | ratio (t=1) | ratio (t=2) |")
    L.append("|---:|---:|---|---:|---:|---:|---:|---:|")
    for m in SET_POINTS:
        c = c1[str(m)]
        t, r = c["times_median_s"], c["ratios"]
        lp_ = c["numpy_loop"]
        L.append(f"| {m} | {c['n_sub']} | linearisation | {fmt_t(t['cpp_lin_t1'])} | {fmt_t(t['cpp_lin_t2'])} | "
                 f"{fmt_t(t['np_lin'])} | {r['linearise_t1']:,.1f}x | {r['linearise_t2']:,.1f}x |")
        L.append(f"| {m} | {c['n_sub']} | linearisation, numpy loop (extrapolated: {lp_['intervals_timed_per_repeat']} "
                 f"interval(s) per repeat) | {fmt_t(t['cpp_lin_t1'])} | {fmt_t(t['cpp_lin_t2'])} | {fmt_t(lp_['extrapolated'])} | "
                 f"{r['loop_linearise_t1']:,.0f}x | {lp_['extrapolated'] / t['cpp_lin_t2']:,.0f}x |")
        L.append(f"| {m} | {c['n_sub']} | LP assembly (numpy vectorised) | {fmt_t(t['cpp_asm'])} | (single-threaded) | {fmt_t(t['np_asm'])} | "
                 f"{r['assemble']:,.1f}x | |")
        L.append(f"| {m} | {c['n_sub']} | LP assembly (numpy loop over intervals and rows) | {fmt_t(t['cpp_asm'])} | (single-threaded) | "
                 f"{fmt_t(t['np_asm_loop'])} | {r['assemble_loop']:,.1f}x | |")
        L.append(f"| {m} | {c['n_sub']} | breakdown: LP assembly without the sub-step torque rows "
                 f"({c['checks']['nosub_n_row']} rows, {c['checks']['nosub_nnz_cpp']} nnz) | {fmt_t(t['cpp_asm_nosub'])} | "
                 f"(single-threaded) | {fmt_t(t['np_asm_nosub'])} | {r['assemble_nosub']:,.1f}x | |")
        L.append(f"| {m} | {c['n_sub']} | linearisation + assembly (numpy vectorised) | {fmt_t(t['cpp_lin_t1'] + t['cpp_asm'])} | "
                 f"{fmt_t(t['cpp_lin_t2'] + t['cpp_asm'])} | {fmt_t(t['np_lin'] + t['np_asm'])} | {r['total_t1']:,.1f}x | "
                 f"{r['total_t2']:,.1f}x |")
    L.append("")
    L.append("Median of the per-repeat (back-to-back) ratios: " + "; ".join(
        f"m = {m}: assembly {c1[str(m)]['ratios']['assemble_paired_median']:.1f}x, linearisation (t=1) "
        f"{c1[str(m)]['ratios']['linearise_t1_paired_median']:.1f}x" for m in SET_POINTS) + ".\n")
    L.append("Notes: the C++ assembly time is `_core.assemble_lp` as Python sees it (triplets, compression, the "
             "copy of the CSC arrays and bounds into numpy, the dict); the C++ code is general (any scheme, every optional "
             "row family), the vectorised numpy assembly is written for this LP's row set only (held torque; dynamics, "
             "torque-speed, sub-step torque-speed, final-state rows). The numpy linearisation is vectorised over the "
             "intervals, so its cost is about (n_sub x 4 stages) batched f calls of 25 m states each, nearly the same "
             "number of f evaluations at m = 100 (n_sub = 39) and m = 1000 (n_sub = 4); the C++ linearisation is "
             "likewise ~m n_sub 4 AutoDiff f+Jacobian evaluations.\n")
    tg = res["target"]
    L.append(f"**Target check: C++ assembly at least 20x faster than numpy at m = 1000: "
             f"{'met' if tg['met'] else 'missed'} ({tg['ratio']:.1f}x against the vectorised numpy assembly).** "
             f"Against the plainer numpy assembly with a Python loop over intervals and rows it is "
             f"{tg['loop_baseline']['ratio']:.1f}x ({'met' if tg['loop_baseline']['met'] else 'missed'}).\n")
    L.append("Regenerate: `cd /work/main && PYTHONPATH=python python3 bench/numpy_assembly.py` "
             "(writes bench/results/numpy_assembly.md and .json).\n")
    return "\n".join(L)


def passes(c):
    return (c["F_rel"] <= 1e-6 and c["Psi_x_rel"] <= 1e-6 and c["Psi_T_rel"] <= 1e-6 and c["Psi_m_rel"] <= 1e-6
            and c["Psi_I_rel"] <= 1e-6 and c["lp_obj_rel_numpy_vs_cpp"] <= 1e-6)


if __name__ == "__main__":
    main()
