"""Pure-numpy reference of the flexible-arm state derivative X' = f(X, tau, m_p, I_p).

docs/method.md §1: planar arm, n links, N_i clamped-free assumed modes per link (N_i = 0: rigid),
coordinates z = [theta_1..theta_n, delta_11..delta_nNn], state X = [z, z'].

Only the dynamics is re-implemented here; the modal integrals of each link (mass, S_k, Sx_k,
Mphi, K, tip slopes, damping) are taken from ``arm.link_constants(i)``, so the comparison with
the C++ core tests the mass matrix, the bias forces and the solve, not the quadrature.

Written the way a Python programmer would: a loop over the links, numpy for the 2-D geometry
and the (n1 x n1) matrices, scipy's Cholesky for the solve. Everything is in the world frame:

    point of link i at abscissa x:  r(x) = p_i + R(A_i) [x, w(x)],  t = R e_x, nrm = R e_y
    dr/dz = Jp_i + (x nrm - w t) JA_i^T + nrm phi(x)^T E_i        (E_i selects link i's modes)
    M     = sum_i int mu J^T J dx + hubs + tip (mass and inertia)
    b     = generalised inertia forces at z'' = 0 (velocity products, Kane/virtual power form)
            + K z + D z' + dV_g/dz         (gravity enters as a base acceleration -g)
    f     = [z', M^-1 (B tau - b)]
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve


class NumpyArm:
    """Numpy re-implementation of ``flexdlcc.Arm.state_derivative`` for any links / modes."""

    def __init__(self, arm):
        self.n = arm.n_links
        self.n1 = arm.n_coordinates
        self.tip_mass = float(arm.tip_mass)
        self.tip_inertia = float(arm.tip_inertia)
        self.gravity = np.asarray(arm.gravity, dtype=float)
        self.links = []
        for i, link in enumerate(arm.links):
            c = arm.link_constants(i)
            N = int(link.modes)
            self.links.append(dict(
                L=float(link.length), N=N, first=int(c["first_mode"]),
                mass=float(c["mass"]), Sx=float(c["Sx"]), Ixx=float(c["Ixx"]),
                S=np.asarray(c["S"], float).reshape(N), Sxk=np.asarray(c["Sxk"], float).reshape(N),
                Mphi=np.asarray(c["Mphi"], float).reshape(N, N), K=np.asarray(c["K"], float).reshape(N, N),
                slope=np.asarray(c["tip_slope"], float).reshape(N),
                damping=np.asarray(c["damping"], float).reshape(N),
                hub_mass=float(link.hub_mass), hub_inertia=float(link.hub_inertia)))

    # ---- kinematics -------------------------------------------------------------------------
    def _chain(self, z, zd):
        """Per link: (t, nrm, Jp, JA, Ad, pdd0) at its root, and the same at the tip.

        Jp = dp_i/dz (2 x n1), JA = dA_i/dz (n1), Ad = A_i', pdd0 = p_i'' at z'' = 0 minus g."""
        n1 = self.n1
        Jp = np.zeros((2, n1))
        JA = np.zeros(n1)
        A = 0.0
        pdd0 = -self.gravity.copy()
        frames = []
        for i, lk in enumerate(self.links):
            N, f, L = lk["N"], lk["first"], lk["L"]
            A += z[i]
            JA[i] += 1.0
            Ad = JA @ zd
            t = np.array([np.cos(A), np.sin(A)])
            nrm = np.array([-t[1], t[0]])
            frames.append((t, nrm, Jp.copy(), JA.copy(), Ad, pdd0.copy()))
            d, dd = z[f:f + N], zd[f:f + N]
            e, ed = d.sum(), dd.sum()                   # phi_k(L) = 1
            # p_{i+1} = p_i + L t + e nrm
            Jp = Jp + np.outer(L * nrm - e * t, JA)
            Jp[:, f:f + N] += nrm[:, None]
            pdd0 = pdd0 - Ad ** 2 * (L * t + e * nrm) - 2.0 * Ad * ed * t
            A += lk["slope"] @ d
            JA[f:f + N] += lk["slope"]
        Ad = JA @ zd
        return frames, (Jp, JA, Ad, pdd0)

    # ---- dynamics ---------------------------------------------------------------------------
    def mass_matrix(self, z, mp=0.0, Ip=0.0):
        z = np.asarray(z, float)
        n1 = self.n1
        M = np.zeros((n1, n1))
        frames, (Jt, JAt, _, _) = self._chain(z, np.zeros(n1))
        for i, (lk, (t, nrm, Jp, JA, _, _)) in enumerate(zip(self.links, frames)):
            N, f = lk["N"], lk["first"]
            d = z[f:f + N]
            cy = lk["S"] @ d
            wMw = d @ lk["Mphi"] @ d
            M += lk["mass"] * Jp.T @ Jp
            v = Jp.T @ (lk["Sx"] * nrm - cy * t)      # int mu Jp^T (x nrm - w t)
            M += np.outer(v, JA) + np.outer(JA, v)
            M += (lk["Ixx"] + wMw) * np.outer(JA, JA)
            if N:
                cross = np.outer(Jp.T @ nrm, lk["S"]) + np.outer(JA, lk["Sxk"])   # n1 x N
                M[:, f:f + N] += cross
                M[f:f + N, :] += cross.T
                M[f:f + N, f:f + N] += lk["Mphi"]
            if i > 0 and lk["hub_mass"] > 0:
                M += lk["hub_mass"] * Jp.T @ Jp
            if lk["hub_inertia"] > 0:
                M += lk["hub_inertia"] * np.outer(JA, JA)
        mt, It = mp + self.tip_mass, Ip + self.tip_inertia
        M += mt * Jt.T @ Jt + It * np.outer(JAt, JAt)
        return M

    def bias(self, z, zd, mp=0.0, Ip=0.0):
        """b(z, z') = c(z, z') + K z + D z' + dV_g/dz: the inverse dynamics at z'' = 0."""
        z, zd = np.asarray(z, float), np.asarray(zd, float)
        b = np.zeros(self.n1)
        frames, (Jt, _, _, pdd_tip) = self._chain(z, zd)
        for i, (lk, (t, nrm, Jp, JA, Ad, pdd0)) in enumerate(zip(self.links, frames)):
            N, f = lk["N"], lk["first"]
            d, dd = z[f:f + N], zd[f:f + N]
            cy, cdy = lk["S"] @ d, lk["S"] @ dd
            Md = lk["Mphi"] @ d
            # a(x) at z'' = 0: pdd0 - Ad^2 (x t + w nrm) - 2 Ad w' t
            F = lk["mass"] * pdd0 - Ad ** 2 * (lk["Sx"] * t + cy * nrm) - 2.0 * Ad * cdy * t
            Mo = lk["Sx"] * (nrm @ pdd0) - cy * (t @ pdd0) + 2.0 * Ad * (dd @ Md)
            b += Jp.T @ F + JA * Mo
            if N:
                b[f:f + N] += lk["S"] * (nrm @ pdd0) - Ad ** 2 * Md
                b[f:f + N] += lk["K"] @ d + lk["damping"] * dd
            if i > 0 and lk["hub_mass"] > 0:
                b += lk["hub_mass"] * Jp.T @ pdd0
        b += (mp + self.tip_mass) * Jt.T @ pdd_tip   # tip inertia: A'' = JA z'' = 0 here
        return b

    def state_derivative(self, X, tau, mp=0.0, Ip=0.0):
        X = np.asarray(X, float)
        n, n1 = self.n, self.n1
        z, zd = X[:n1], X[n1:]
        M = self.mass_matrix(z, mp, Ip)
        rhs = -self.bias(z, zd, mp, Ip)
        rhs[:n] += tau
        zdd = cho_solve(cho_factor(M), rhs)
        return np.concatenate([zd, zdd])

    def fd_jacobians(self, X, tau, mp=0.0, Ip=0.0, rel_step=6e-6):
        """Central-difference Jacobians (fX, fT, fm, fI): 2 (2 n1 + n + 2) evaluations of f.

        Step h_j = rel_step * max(1, |p_j|) on p = [X, tau, m_p, I_p]; needs I_p, m_p > h."""
        X, tau = np.asarray(X, float), np.asarray(tau, float)
        p = np.concatenate([X, tau, [mp, Ip]])
        ns, n = 2 * self.n1, self.n
        J = np.empty((ns, p.size))
        for j in range(p.size):
            h = rel_step * max(1.0, abs(p[j]))
            cols = []
            for sgn in (1.0, -1.0):
                q = p.copy()
                q[j] += sgn * h
                cols.append(self.state_derivative(q[:ns], q[ns:ns + n], q[-2], q[-1]))
            J[:, j] = (cols[0] - cols[1]) / (2.0 * h)
        return J[:, :ns], J[:, ns:ns + n], J[:, -2], J[:, -1]
