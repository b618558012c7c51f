"""Physics validation of the flexible-arm model: the four checks of docs/method.md §1.5.

(a) rigid limit, (b) energy conservation / dissipation, (c) natural frequencies and mode
shapes, (d) an independent symbolic (sympy) derivation of T and V for n = 2 links with
N = (1, 1) and (2, 2) modes, compared with M(z) and the bias forces of the C++ core.

Every reference here is computed independently of the core: the rigid arm in closed form,
the clamped-free roots by brentq, the mode shapes in 30-digit mpmath, the energies by sympy.
"""
from __future__ import annotations

import math

import mpmath as mpm
import numpy as np
import pytest
import sympy as sp
from numpy.polynomial.legendre import leggauss
from scipy.integrate import simpson, solve_ivp
from scipy.optimize import brentq

import flexdlcc
from flexdlcc import Arm, Link
from flexdlcc import _core
from flexdlcc.cases import PAPER_E, PAPER_I, PAPER_L, PAPER_MU, PAPER_TIP_MASS

from _numdiff import directional, jacobian

PAPER_EI = PAPER_E * PAPER_I


# ------------------------------------------------------------------------------------------
# Independent references
# ------------------------------------------------------------------------------------------
def cf_root(k: int) -> float:
    """k-th root of 1 + cos x cosh x = 0, by brentq on the well-scaled cos x + 1/cosh x."""
    return brentq(lambda x: math.cos(x) + 1 / math.cosh(x), (k - 1) * math.pi + 0.1,
                  k * math.pi - 0.1, xtol=1e-15, rtol=1e-15)


def mp_mode(L: float, k: int):
    """Clamped-free mode k of a link of length L in 30-digit arithmetic, phi(L) = 1.

    Returns (phi, phi', phi'', beta_k L) with the functions taking mpf/float abscissae."""
    with mpm.workdps(30):
        bL = mpm.findroot(lambda x: 1 + mpm.cos(x) * mpm.cosh(x), mpm.mpf(cf_root(k)))
        b = bL / mpm.mpf(L)
        s = (mpm.cosh(bL) + mpm.cos(bL)) / (mpm.sinh(bL) + mpm.sin(bL))

    def raw(x, d=0):
        bx = b * mpm.mpf(x)
        if d == 0:
            return mpm.cosh(bx) - mpm.cos(bx) - s * (mpm.sinh(bx) - mpm.sin(bx))
        if d == 1:
            return b * (mpm.sinh(bx) + mpm.sin(bx) - s * (mpm.cosh(bx) - mpm.cos(bx)))
        return b**2 * (mpm.cosh(bx) + mpm.cos(bx) - s * (mpm.sinh(bx) + mpm.sin(bx)))

    with mpm.workdps(30):
        nrm = raw(L)

    def f(d):
        def g(x):
            with mpm.workdps(30):
                return float(raw(x, d) / nrm)
        return g

    return f(0), f(1), f(2), float(bL)


def link_integrals(L: float, mu: float, EI: float, N: int, nq: int = 48) -> dict:
    """Spatial integrals of link basis g = (1, x, phi_1..phi_N) by nq-point Gauss-Legendre
    (the integrands are entire functions with at most ~1 wavelength per mode: nq = 48 is
    exact to round-off for N <= 2)."""
    xg, wg = leggauss(nq)
    x = 0.5 * L * (xg + 1)
    w = 0.5 * L * wg
    modes = [mp_mode(L, k) for k in range(1, N + 1)]
    G = np.empty((2 + N, nq))
    G[0], G[1] = 1.0, x
    D2 = np.empty((N, nq))
    for k, (phi, _, d2, _) in enumerate(modes):
        G[2 + k] = [phi(xx) for xx in x]
        D2[k] = [d2(xx) for xx in x]
    return dict(
        gram=mu * (G * w) @ G.T,             # int mu g_a g_b dx
        first=mu * G @ w,                    # int mu g_a dx
        K=EI * (D2 * w) @ D2.T,              # int EI phi_k'' phi_l'' dx
        slope=np.array([m[1](L) for m in modes]),  # phi_k'(L)
        omega=np.array([m[3] ** 2 * math.sqrt(EI / (mu * L**4)) for m in modes]),
    )


def rigid_two_link(L1, L2, mu1, mu2, mh2=0.0, J1=0.0, J2=0.0, mt=0.0, It=0.0, g=(0.0, 0.0)):
    """Closed-form rigid two-link arm of uniform rods (inertia mu L^3/3 about the joint),
    hub 2 (mass mh2, inertia J2) at the elbow, hub inertia J1 at the base, point mass mt
    with inertia It at the tip. Returns (M(q), bias(q, qd)) with M qdd + bias = tau."""
    m1, m2 = mu1 * L1, mu2 * L2
    a = m1 * L1**2 / 3 + J1 + (m2 + mh2 + mt) * L1**2
    b = (m2 * L2 / 2 + mt * L2) * L1
    d = m2 * L2**2 / 3 + J2 + It + mt * L2**2
    k1 = m1 * L1 / 2 + (mh2 + m2 + mt) * L1   # first moments multiplying e(q1)
    k2 = m2 * L2 / 2 + mt * L2                # ... and e(q1 + q2)
    gx, gy = g

    def M(q):
        c2 = math.cos(q[1])
        return np.array([[a + 2 * b * c2 + d, b * c2 + d], [b * c2 + d, d]])

    def bias(q, qd):
        h = b * math.sin(q[1])
        cor = np.array([-h * (2 * qd[0] * qd[1] + qd[1] ** 2), h * qd[0] ** 2])
        # V_g = -g . (k1 e(q1) + k2 e(q1 + q2)), e(a) = (cos a, sin a)
        q1, q12 = q[0], q[0] + q[1]
        d12 = -k2 * (-gx * math.sin(q12) + gy * math.cos(q12))
        d1 = -k1 * (-gx * math.sin(q1) + gy * math.cos(q1)) + d12
        return cor + np.array([d1, d12])

    return M, bias


def rigid_rhs(M, bias, tau=np.zeros(2)):
    def f(t, y):
        return np.concatenate([y[2:], np.linalg.solve(M(y[:2]), tau - bias(y[:2], y[2:]))])
    return f


def paper_arm(EI_scale=1.0, modes=1, gravity=(0.0, 0.0)) -> Arm:
    link = Link(PAPER_L, PAPER_MU, PAPER_EI * EI_scale, modes)
    return Arm([link, link], tip_mass=PAPER_TIP_MASS, gravity=gravity)


# ------------------------------------------------------------------------------------------
# (a) rigid limit
# ------------------------------------------------------------------------------------------
RIGID_CASES = [
    # L1, L2, mu1, mu2, hub masses, hub inertias, tip mass, tip inertia, payload (m, I), g
    dict(L=(PAPER_L, PAPER_L), mu=(PAPER_MU, PAPER_MU), mh=(0, 0), Jh=(0, 0), me=0.1, Ie=0.0,
         pl=(0.0, 0.0), g=(0.0, 0.0)),
    dict(L=(0.7, 0.45), mu=(1.3, 0.6), mh=(0.8, 0.35), Jh=(0.02, 0.007), me=0.25, Ie=0.004,
         pl=(0.6, 0.003), g=(1.2, -9.81)),
]


@pytest.mark.parametrize("case", RIGID_CASES)
def test_rigid_two_link_modes0_matches_closed_form(case):
    """modes = 0: M and the joint accelerations equal the closed-form rigid arm to 1e-12."""
    L, mu = case["L"], case["mu"]
    arm = Arm([Link(L[i], mu[i], 5.0, 0, case["mh"][i], case["Jh"][i]) for i in range(2)],
              case["me"], case["Ie"], case["g"])
    mp, Ip = case["pl"]
    M, bias = rigid_two_link(L[0], L[1], mu[0], mu[1], case["mh"][1], case["Jh"][0], case["Jh"][1],
                             case["me"] + mp, case["Ie"] + Ip, case["g"])
    rng = np.random.default_rng(7)
    for _ in range(8):
        q = rng.uniform(-np.pi, np.pi, 2)
        qd = rng.uniform(-3, 3, 2)
        tau = rng.uniform(-1, 1, 2)
        Mr = M(q)
        np.testing.assert_allclose(arm.mass_matrix(q, mp, Ip), Mr, rtol=1e-13, atol=1e-14 * np.abs(Mr).max())
        b_ref = bias(q, qd)
        b = arm.inverse_dynamics(q, qd, np.zeros(2), mp, Ip)
        assert np.max(np.abs(b - b_ref)) <= 1e-12 * max(1.0, np.abs(b_ref).max())
        acc_ref = np.linalg.solve(Mr, tau - b_ref)
        f = arm.state_derivative(np.concatenate([q, qd]), tau, mp, Ip)
        np.testing.assert_array_equal(f[:2], qd)
        assert np.max(np.abs(f[2:] - acc_ref)) <= 1e-12 * np.abs(acc_ref).max()
        # energies of the rigid arm: T = qd M qd / 2
        assert arm.kinetic_energy(np.concatenate([q, qd]), mp, Ip) == pytest.approx(0.5 * qd @ Mr @ qd, rel=1e-13)


def test_rigid_one_link_modes0_matches_closed_form():
    L, mu, Jh, me, Ie, mp, Ip, g = 0.8, 2.1, 0.015, 0.3, 0.002, 0.4, 0.001, np.array([0.7, -9.81])
    arm = Arm([Link(L, mu, 3.0, 0, hub_mass=5.0, hub_inertia=Jh)], me, Ie, g)  # hub 1 mass: at the base
    J = Jh + mu * L**3 / 3 + (me + mp) * L**2 + Ie + Ip
    k = mu * L**2 / 2 + (me + mp) * L
    for q, qd, tau in [(0.3, 1.5, 0.2), (-2.0, -0.7, -1.0), (3.0, 0.0, 0.0)]:
        # V_g = -k g . (cos q, sin q)
        dV = -k * (-g[0] * math.sin(q) + g[1] * math.cos(q))
        acc = (tau - dV) / J
        f = arm.state_derivative([q, qd], [tau], mp, Ip)
        assert f[1] == pytest.approx(acc, rel=1e-13, abs=1e-13)
        assert arm.mass_matrix([q], mp, Ip)[0, 0] == pytest.approx(J, rel=1e-14)
        assert arm.potential_energy([q], mp, Ip) == pytest.approx(-k * (g[0] * math.cos(q) + g[1] * math.sin(q)), rel=1e-13)


def test_rigid_one_link_large_EI_converges():
    """One flexible link driven by a constant torque: the joint response tends to the rigid
    one as O(1/EI) (quasi-static deflection ~ load / EI)."""
    L, mu, me, tau = 0.6, 0.5, 0.2, 0.05
    J = mu * L**3 / 3 + me * L**2
    ts = np.linspace(0.0, 0.5, 11)
    q_ref = 0.5 * tau / J * ts**2
    errs = []
    for scale in (1e1, 1e2, 1e3):
        arm = Arm([Link(L, mu, 1.0 * scale, 2)], me)
        sim = arm.simulate(np.zeros(6), ts, np.full((10, 1), tau), rtol=1e-10)
        errs.append(np.max(np.abs(sim.states[:, 0] - q_ref)))
    errs = np.array(errs)
    assert np.all(np.diff(errs) < 0)
    # O(1/EI): a decade of EI gains about a decade of accuracy
    assert np.all(errs[:-1] / errs[1:] > 5), errs
    assert errs[-1] < 1e-2 * np.abs(q_ref).max()


def _rigid_reference(arm_g, q0, qd0, ts):
    M, bias = rigid_two_link(PAPER_L, PAPER_L, PAPER_MU, PAPER_MU, mt=PAPER_TIP_MASS, g=arm_g)
    sol = solve_ivp(rigid_rhs(M, bias), (ts[0], ts[-1]), np.concatenate([q0, qd0]), method="DOP853",
                    rtol=1e-12, atol=1e-13, t_eval=ts)
    assert sol.success
    return sol.y.T


def test_fig3_experiment_at_rest_in_horizontal_plane():
    """The paper's Fig. 3 condition taken literally (q1 = -1.75, q2 = -0.5, zero torque, all
    else zero) in the horizontal plane is an equilibrium: nothing may move."""
    X0 = np.zeros(8)
    X0[:2] = [-1.75, -0.5]
    sim = paper_arm().simulate(X0, np.linspace(0, 1, 5), np.zeros((4, 2)), rtol=1e-10)
    assert np.max(np.abs(sim.states - X0)) <= 1e-14


@pytest.mark.parametrize("gravity, qd0, bound", [
    # Fig. 3 initial angles; with gravity (vertical plane) the arm falls from rest ...
    ((0.0, -9.81), (0.0, 0.0), 5e-6),
    # ... and in the horizontal plane the arm is set spinning instead.
    ((0.0, 0.0), (1.0, -1.0), 6e-8),
])
def test_fig3_large_EI_joint_response_converges_to_rigid(gravity, qd0, bound):
    """q1(0) = -1.75, q2(0) = -0.5, tau = 0, over 1 s: the paper arm's joint response
    converges to the rigid arm's as EI grows, first order in 1/EI. Measured max joint-angle
    errors for EI x 1e1..1e4: falling 1.8e-3, 1.8e-4, 1.6e-5, 1.6e-6 rad; spinning 2.0e-5,
    1.8e-6, 1.9e-7, 1.9e-8 rad. (EI x 1e6 takes ~10 s of stiff integration: not run.)"""
    q0 = np.array([-1.75, -0.5])
    ts = np.linspace(0.0, 1.0, 21)
    ref = _rigid_reference(gravity, q0, np.array(qd0), ts)
    # modes = 0 reproduces the rigid response to integration accuracy
    rigid = paper_arm(modes=0, gravity=gravity).simulate(np.concatenate([q0, qd0]), ts, np.zeros((20, 2)),
                                                         rtol=1e-12)
    assert np.max(np.abs(rigid.states - ref)) <= 1e-9
    errs = []
    for scale in (1e1, 1e2, 1e3, 1e4):
        X0 = np.zeros(8)
        X0[:2], X0[4:6] = q0, qd0
        sim = paper_arm(scale, gravity=gravity).simulate(X0, ts, np.zeros((20, 2)), rtol=1e-9)
        errs.append(np.max(np.abs(sim.states[:, :2] - ref[:, :2])))
    errs = np.array(errs)
    assert np.all(np.diff(errs) < 0), errs
    ratios = errs[:-1] / errs[1:]
    assert np.all((ratios > 5) & (ratios < 20)), ratios   # first order in 1/EI
    assert errs[-1] < bound, errs
    # the motion is large (the comparison is not vacuous)
    assert np.abs(ref[-1, :2] - q0).max() > 0.1


# ------------------------------------------------------------------------------------------
# (b) energy
# ------------------------------------------------------------------------------------------
def three_link_arm(gravity=(0.0, 0.0), damping=0.0) -> Arm:
    links = [Link(0.5, 1.0, 1.0, 2, 0.1, 0.002, damping), Link(0.4, 0.8, 0.6, 2, 0.08, 0.001, damping),
             Link(0.3, 0.6, 0.3, 2, 0.0, 0.0, damping)]
    return Arm(links, 0.05, 0.0005, gravity)


def _energy_drift(arm, X0, tf=10.0, m=10, samples=20, rtol=1e-10, mp=0.0, Ip=0.0):
    ts = np.linspace(0.0, tf, m + 1)
    sim = arm.simulate(X0, ts, np.zeros((m, arm.n_links)), mp, Ip, rtol=rtol, samples_per_interval=samples)
    E = np.array([arm.energy(x, mp, Ip) for x in sim.states])
    T = np.array([arm.kinetic_energy(x, mp, Ip) for x in sim.states])
    # relative to the energy exchanged in the motion (not to an arbitrary potential datum)
    scale = max(abs(E[0]), T.max())
    return np.max(np.abs(E - E[0])) / scale, sim


def test_energy_conserved_paper_arm():
    """Measured drift over 10 s: 4.3e-9 at rtol 1e-10, 1.3e-10 at rtol 1e-12 -- it scales
    with the integrator tolerance, i.e. the model itself conserves energy."""
    arm, _ = flexdlcc.cases.paper_two_link_arm()
    X0 = np.array([0.3, 1.2, 0.02, -0.015, 0.8, -1.0, 0.3, -0.2])
    assert arm.potential_energy(X0[:4]) > 0.02 * arm.kinetic_energy(X0)  # deflected and moving
    drift, sim = _energy_drift(arm, X0, samples=10)
    assert drift < 1e-8, drift
    assert np.abs(sim.states[:, 2:4]).max() > 0.05  # real elastic motion happened
    drift_tight, _ = _energy_drift(arm, X0, samples=10, rtol=1e-12)
    assert drift_tight < 1e-9, drift_tight


def test_energy_conserved_three_links_two_modes():
    arm = three_link_arm()
    n1 = arm.n_coordinates
    assert n1 == 9
    X0 = np.zeros(2 * n1)
    shape = np.array([1, -0.3, -1, 0.2, 0.8, -0.1])
    X0[:3], X0[3:n1] = [0.2, 0.7, -0.5], 1e-3 * shape
    X0[n1:n1 + 3], X0[n1 + 3:] = [0.4, -0.3, 0.5], 1e-2 * shape
    drift, _ = _energy_drift(arm, X0, mp=0.02, Ip=1e-4)
    assert drift < 1e-8, drift


def test_energy_conserved_with_gravity():
    # paper arm hanging in a vertical plane, swinging
    arm = paper_arm(gravity=(0.0, -9.81))
    X0 = np.array([-np.pi / 2 + 0.4, 0.3, 0.0, 0.0, 0.5, -0.4, 0.0, 0.0])
    drift, sim = _energy_drift(arm, X0, tf=5.0, m=5)
    assert drift < 1e-8, drift
    # 3 links, 2 modes, hubs, tip inertia, gravity in an oblique direction
    arm3 = three_link_arm(gravity=(3.0, -9.0))
    n1 = arm3.n_coordinates
    X0 = np.zeros(2 * n1)
    X0[:3] = [-1.25 + 0.3, 0.2, -0.2]
    X0[n1:n1 + 3] = [0.5, -0.5, 0.5]
    X0[n1 + 3:] = 0.01
    drift3, sim3 = _energy_drift(arm3, X0, tf=5.0, m=5)
    assert drift3 < 1e-8, drift3
    # gravity did work: the potential energy changed by a sizeable fraction
    V = np.array([arm3.potential_energy(x[:n1]) for x in sim3.states])
    assert V.max() - V.min() > 0.05 * abs(V[0])


def test_energy_strictly_decreases_with_damping():
    """Damping only (tau = 0): E decreases at every sample, and its loss equals the damping
    work int zdot^T D zdot dt, D = diag(2 z w_k M_kk) built from independent w_k and M_kk."""
    zeta = 0.03
    arm = three_link_arm(damping=zeta)
    n, n1 = 3, arm.n_coordinates
    X0 = np.zeros(2 * n1)
    X0[:3], X0[3:n1] = [0.2, 0.7, -0.5], 2e-3 * np.array([1, -0.3, -1, 0.2, 0.8, -0.1])
    X0[n1:n1 + 3] = [0.4, -0.3, 0.5]
    m, S, tf = 4, 1600, 1.0  # Simpson on 6400 panels: quadrature error ~2e-7 (4e-5 with 1600)
    ts = np.linspace(0.0, tf, m + 1)
    sim = arm.simulate(X0, ts, np.zeros((m, n)), rtol=1e-10, samples_per_interval=S)
    E = np.array([arm.energy(x) for x in sim.states])
    assert np.all(np.diff(E) < 0)
    D = []
    for l in arm.links:
        for k in range(1, l.modes + 1):
            omega = cf_root(k) ** 2 * math.sqrt(l.EI / (l.mass_per_length * l.length**4))
            D.append(2 * zeta * omega * l.mass_per_length * l.length / 4)  # int mu phi^2 = mu L / 4
    D = np.array(D)
    v = sim.states[:, n1 + n:]
    P = (v**2) @ D
    W = simpson(P, x=sim.t)
    loss = E[0] - E[-1]
    assert loss > 0.01 * E[0]  # the damping is doing something (measured: 1.7 %)
    assert W == pytest.approx(loss, rel=2e-6)


@pytest.mark.parametrize("which", ["paper", "three", "three_gravity_damped"])
def test_power_balance_at_random_states(which):
    """dE/dt along f equals tau . thetadot - zdot^T D zdot at any state (exact identity of
    Lagrangian dynamics; E from the core's T + V, checked against sympy in (d))."""
    if which == "paper":
        arm = paper_arm()
    elif which == "three":
        arm = three_link_arm()
    else:
        arm = three_link_arm(gravity=(2.0, -9.81), damping=0.05)
    n, n1 = arm.n_links, arm.n_coordinates
    Dd = np.concatenate([np.zeros(n)] + [arm.link_constants(i)["damping"] for i in range(n)])
    rng = np.random.default_rng(3)
    for _ in range(5):
        X = np.concatenate([rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.02, 0.02, n1 - n),
                            rng.uniform(-1, 1, n), rng.uniform(-0.3, 0.3, n1 - n)])
        tau = rng.uniform(-0.5, 0.5, n)
        mp, Ip = 0.3, 0.002
        f = arm.state_derivative(X, tau, mp, Ip)
        z, zdot, zdd = X[:n1], X[n1:], f[n1:]
        assert np.array_equal(f[:n1], zdot)
        # dE/dt = dT/dz . zdot + zdot . M zddot + dV/dz . zdot; the z-derivatives along zdot
        # by a 4th-order central difference (T and V vary on the scale of z, not of the
        # stiff accelerations, so this is accurate to ~1e-12)
        h = 1e-3 / np.abs(zdot).max()
        dT = directional(lambda zz: arm.kinetic_energy(np.concatenate([zz, zdot]), mp, Ip), z, zdot, h)
        dV = directional(lambda zz: arm.potential_energy(zz, mp, Ip), z, zdot, h)
        dE = dT + zdot @ arm.mass_matrix(z, mp, Ip) @ zdd + dV
        power = tau @ zdot[:n] - zdot @ (Dd * zdot)
        # natural scale: |zdot| . (|M zddot| + |bias|), the terms that cancel in dE/dt
        b = arm.inverse_dynamics(z, zdot, np.zeros(n1), mp, Ip)
        scale = np.abs(zdot) @ (np.abs(arm.mass_matrix(z, mp, Ip) @ zdd) + np.abs(b))
        assert abs(dE - power) <= 1e-8 * scale, (dE, power, scale)


# ------------------------------------------------------------------------------------------
# (c) frequencies and mode shapes
# ------------------------------------------------------------------------------------------
def test_clamped_free_roots():
    spec = [1.87510407, 4.69409113, 7.85475744, 10.99554073]
    for k in range(1, _core.MAX_MODES_PER_LINK + 1):
        r = _core.clamped_free_root(k)
        assert r == pytest.approx(cf_root(k), rel=2e-15)
        assert abs(1 + math.cos(r) * math.cosh(r)) <= 1e-14 * math.cosh(r)
        if k <= 4:
            assert r == pytest.approx(spec[k - 1], abs=1e-8)
        else:
            assert r == pytest.approx((2 * k - 1) * math.pi / 2, rel=1e-6)


@pytest.mark.parametrize("N", [1, 3, 8, _core.MAX_MODES_PER_LINK])
def test_locked_frequencies_no_tip_mass_exact(N):
    """The clamped-free modes are the exact eigenfunctions: any N gives beta_k^2 sqrt(EI/(mu L^4))."""
    L, mu, EI = 0.9, 1.2, 7.0
    arm = Arm([Link(L, mu, EI, N, hub_mass=0.3, hub_inertia=0.01)])
    _, w = arm.natural_frequencies(np.zeros(1 + N), joints="locked")
    ref = np.array([cf_root(k) ** 2 * math.sqrt(EI / (mu * L**4)) for k in range(1, N + 1)])
    assert w.shape == (N,)
    assert np.max(np.abs(w - ref) / ref) < 1e-11  # measured 1.3e-12 at N = 20
    # also for the outer link of a 2-link arm, locked at an arbitrary pose
    arm2 = Arm([Link(0.5, 2.0, 30.0, 0), Link(L, mu, EI, min(N, 4))])
    _, w2 = arm2.natural_frequencies(np.array([0.4, -1.1] + [0.0] * min(N, 4)))
    assert np.max(np.abs(w2 - ref[: min(N, 4)]) / ref[: min(N, 4)]) < 1e-11


def clamped_mass_roots(r: float, count: int) -> np.ndarray:
    """First roots of 1 + cos x cosh x + r x (cos x sinh x - sin x cosh x) = 0 (divided by cosh x)."""
    F = lambda x: math.cos(x) + 1 / math.cosh(x) + r * x * (math.cos(x) * math.tanh(x) - math.sin(x))
    xs = np.linspace(1e-3, (count + 1) * math.pi, 200 * (count + 1))
    v = [F(x) for x in xs]
    roots = [brentq(F, xs[i], xs[i + 1], xtol=1e-15, rtol=1e-15) for i in range(len(xs) - 1) if v[i] * v[i + 1] < 0]
    assert len(roots) >= count
    return np.array(roots[:count])


@pytest.mark.parametrize("ratio, bound1", [(0.5, 4e-5), (2.0, 6e-5)])
def test_locked_frequencies_with_tip_mass_converge(ratio, bound1):
    """Tip mass m_t = ratio mu L: the Ritz frequencies with N = 1..8 clamped-free modes
    approach the exact clamped-mass roots monotonically from above.

    The clamped-free modes have zero tip shear, the true modes do not (natural boundary
    condition), so the convergence is algebraic: measured error of mode 1 ~ N^-3
    (1.4e-4 at N = 4 -> 1.8e-5 at N = 8 for ratio 0.5). Bound at N = 8: 2x the measured
    error (1.8e-5 / 3.2e-5) -- anything that breaks the tip-mass coupling misses it by
    orders of magnitude."""
    L, mu, EI = 0.9, 1.2, 7.0
    roots = clamped_mass_roots(ratio, 8)
    exact = roots**2 * math.sqrt(EI / (mu * L**4))
    errs = {}
    prev = None
    for N in range(1, 9):
        arm = Arm([Link(L, mu, EI, N)], tip_mass=ratio * mu * L)
        _, w = arm.natural_frequencies(np.zeros(1 + N), joints="locked")
        assert np.all(w >= exact[:N] * (1 - 1e-12)), (N, w, exact[:N])   # Ritz: upper bounds
        if prev is not None:
            assert np.all(w[: N - 1] <= prev * (1 + 1e-12))               # nested spaces: monotone
        errs[N] = (w - exact[:N]) / exact[:N]
        prev = w
    e1 = np.array([errs[N][0] for N in range(1, 9)])
    assert np.all(np.diff(e1) < 0)
    p = math.log(e1[3] / e1[7]) / math.log(2)  # observed algebraic rate from N = 4 to 8
    assert 2.5 < p < 3.5, p
    assert e1[-1] < bound1, e1[-1]
    assert errs[8][1] < 10 * bound1
    # also the payload enters exactly like the end-effector mass
    arm_p = Arm([Link(L, mu, EI, 4)])
    _, wp = arm_p.natural_frequencies(np.zeros(5), payload_mass=ratio * mu * L)
    arm_e = Arm([Link(L, mu, EI, 4)], tip_mass=ratio * mu * L)
    np.testing.assert_allclose(wp, arm_e.natural_frequencies(np.zeros(5))[1], rtol=1e-13)


@pytest.mark.parametrize("N", [4, _core.MAX_MODES_PER_LINK])
def test_mode_shapes_and_modal_integrals(N):
    L, mu, EI = 1.3, 0.7, 4.0
    arm = Arm([Link(L, mu, EI, N)])
    core = arm.core
    xs = np.linspace(0.0, L, 9)
    for k in range(N):
        vals = core.mode_shape(0, k, np.array([0.0, L]))
        assert abs(vals[1, 0] - 1.0) < 1e-13           # phi(L) = 1
        assert abs(vals[0, 0]) < 1e-13                 # phi(0) = 0
        beta = cf_root(k + 1) / L
        assert abs(vals[0, 1]) < 1e-13 * beta          # phi'(0) = 0
        assert abs(vals[1, 2]) < 1e-11 * beta**2       # free end: phi''(L) = 0
        if k < 8:  # against the 30-digit reference
            phi, d1, d2, _ = mp_mode(L, k + 1)
            sh = core.mode_shape(0, k, xs)
            np.testing.assert_allclose(sh[:, 0], [phi(x) for x in xs], atol=1e-12)
            np.testing.assert_allclose(sh[:, 1], [d1(x) for x in xs], atol=1e-12 * beta)
            np.testing.assert_allclose(sh[:, 2], [d2(x) for x in xs], atol=1e-12 * beta**2)
    c = arm.link_constants(0)
    Mphi, K, omega = c["Mphi"], c["K"], c["omega"]
    # orthogonality, phi(L) = 1 normalisation: int mu phi_k^2 = mu L / 4 exactly
    np.testing.assert_allclose(np.diag(Mphi), mu * L / 4, rtol=1e-12)
    off = Mphi - np.diag(np.diag(Mphi))
    assert np.abs(off).max() < 1e-12 * mu * L
    ref_w = np.array([cf_root(k) ** 2 * math.sqrt(EI / (mu * L**4)) for k in range(1, N + 1)])
    np.testing.assert_allclose(omega, ref_w, rtol=1e-14)
    np.testing.assert_allclose(np.diag(K), ref_w**2 * mu * L / 4, rtol=1e-11)
    Koff = K - np.diag(np.diag(K))
    assert np.abs(Koff).max() < 1e-11 * np.abs(np.diag(K)).max()
    # first moments: int mu phi_k = mu (-1)^(k+1) s_k L / (beta_k L)
    for k in range(1, min(N, 8) + 1):
        bL = cf_root(k)
        s = (math.cosh(bL) + math.cos(bL)) / (math.sinh(bL) + math.sin(bL))
        assert c["S"][k - 1] == pytest.approx(mu * (-1) ** (k + 1) * s * L / bL, rel=1e-12)
    d = link_integrals(L, mu, EI, 2)
    np.testing.assert_allclose(c["S"][:2], d["first"][2:], rtol=1e-12)
    np.testing.assert_allclose(c["Sxk"][:2], d["gram"][1, 2:], rtol=1e-12)
    np.testing.assert_allclose(c["tip_slope"][:2], d["slope"], rtol=1e-13)
    assert c["mass"] == pytest.approx(mu * L, rel=1e-15)
    assert c["Sx"] == pytest.approx(mu * L**2 / 2, rel=1e-15)
    assert c["Ixx"] == pytest.approx(mu * L**3 / 3, rel=1e-15)


# ------------------------------------------------------------------------------------------
# (d) independent symbolic derivation
# ------------------------------------------------------------------------------------------
def _rot(a):
    return sp.Matrix([[sp.cos(a), -sp.sin(a)], [sp.sin(a), sp.cos(a)]])


def derive_energies(links, tip_mass, tip_inertia, gravity):
    """T and V of docs/method.md §1.3 for the arm `links` (dicts L, mu, EI, N, mh, Jh, zeta), symbolic in
    z, zdot and the payload (mp, Ip). The link integrals int mu |r_i'|^2 dx are built from
    the exact representation r_i'(x) = sum_a g_a(x) V_a with g = (1, x, phi_1..phi_N):
    int mu |r'|^2 = sum_ab (int mu g_a g_b) V_a . V_b, the Gram matrix by Gauss-Legendre."""
    n = len(links)
    th = sp.symbols(f"th1:{n + 1}")
    thd = sp.symbols(f"thd1:{n + 1}")
    d = [sp.symbols(f"d{i + 1}_1:{l['N'] + 1}") if l["N"] else () for i, l in enumerate(links)]
    dd = [sp.symbols(f"dd{i + 1}_1:{l['N'] + 1}") if l["N"] else () for i, l in enumerate(links)]
    z = list(th) + [s for di in d for s in di]
    zd = list(thd) + [s for di in dd for s in di]
    zv, zdv = sp.Matrix(z), sp.Matrix(zd)
    mp, Ip = sp.symbols("m_p I_p")
    gv = sp.Matrix(gravity)
    X = sp.Symbol("x")

    def ddt(e):  # time derivative of an expression of z
        return e.jacobian(zv) * zdv

    T, Vg, Ve, D = sp.S(0), sp.S(0), sp.S(0), []
    A_prev, s_prev = sp.S(0), sp.S(0)
    p = sp.zeros(2, 1)  # p_1 = 0: hub 1 at the fixed base
    for i, l in enumerate(links):
        N = l["N"]
        ld = link_integrals(l["L"], l["mu"], l["EI"], N)
        A = A_prev + s_prev + th[i]                 # A_i = A_{i-1} + s_{i-1} + theta_i
        P = sp.symbols(f"P1:{N + 1}") if N else ()  # P_k stands for phi_k(x)
        w = sum((P[k] * d[i][k] for k in range(N)), sp.S(0))
        r = p + _rot(A) * sp.Matrix([X, w])        # r_i(x) = p_i + R(A_i) [x, w_i(x)]
        v = ddt(r)
        basis = [X] + list(P)
        at0 = {b: 0 for b in basis}
        Va = [v.subs(at0)] + [sp.diff(v, b) for b in basis]
        ra = [r.subs(at0)] + [sp.diff(r, b) for b in basis]
        for a in range(len(Va)):
            for b in range(len(Va)):
                T += sp.Float(ld["gram"][a, b] / 2, 20) * (Va[a].T * Va[b])[0]
            Vg -= sp.Float(ld["first"][a], 20) * (gv.T * ra[a])[0]
        # hub i at p_i (mass m_h,i, inertia J_h,i rotating at A_i)
        pd, Ad = ddt(p), ddt(sp.Matrix([A]))[0]
        T += sp.Rational(1, 2) * (l["mh"] * (pd.T * pd)[0] + l["Jh"] * Ad**2)
        Vg -= l["mh"] * (gv.T * p)[0]
        for k in range(N):
            for q in range(N):
                Ve += sp.Float(ld["K"][k, q] / 2, 20) * d[i][k] * d[i][q]
            D.append(2 * l["zeta"] * ld["omega"][k] * ld["gram"][2 + k, 2 + k])
        e = sum(d[i], sp.S(0))                      # tip deflection e_i = w_i(L_i)
        s_i = sum((ld["slope"][k] * d[i][k] for k in range(N)), sp.S(0))
        p = p + _rot(A) * sp.Matrix([l["L"], e])   # p_{i+1} = p_i + R(A_i) [L_i, e_i]
        A_prev, s_prev = A, s_i
    Atip = A_prev + s_prev
    pd, Atd = ddt(p), ddt(sp.Matrix([Atip]))[0]
    T += sp.Rational(1, 2) * ((tip_mass + mp) * (pd.T * pd)[0] + (tip_inertia + Ip) * Atd**2)
    Vg -= (tip_mass + mp) * (gv.T * p)[0]

    M = sp.hessian(T, zd)
    # c = d/dt(dT/dzdot) - dT/dz at zddot = 0
    c = (M * zdv).jacobian(zv) * zdv - sp.Matrix([sp.diff(T, q) for q in z])
    gradVe = sp.Matrix([sp.diff(Ve, q) for q in z])
    gradVg = sp.Matrix([sp.diff(Vg, q) for q in z])
    args = z + zd + [mp, Ip]
    lam = lambda e: sp.lambdify(args, e, modules="numpy", cse=True)
    return dict(n=n, n1=len(z), M=lam(M), c=lam(c), Kz=lam(gradVe), G=lam(gradVg), T=lam(T), V=lam(Ve + Vg),
                ptip=lam(p), Atip=lam(Atip), D=np.array(D))


SYM_CASES = {
    "N11": dict(links=[dict(L=1.05, mu=0.9, EI=8.0, N=1, mh=0.7, Jh=0.012, zeta=0.0),
                       dict(L=0.75, mu=0.5, EI=3.0, N=1, mh=0.25, Jh=0.006, zeta=0.04)],
                tip_mass=0.15, tip_inertia=0.002, gravity=(0.0, -9.81)),
    "N22": dict(links=[dict(L=0.8, mu=1.3, EI=30.0, N=2, mh=0.4, Jh=0.01, zeta=0.02),
                       dict(L=0.6, mu=0.7, EI=12.0, N=2, mh=0.3, Jh=0.02, zeta=0.05)],
                tip_mass=0.2, tip_inertia=0.003, gravity=(1.5, -9.81)),
}


@pytest.fixture(scope="module", params=sorted(SYM_CASES))
def symbolic(request):
    case = SYM_CASES[request.param]
    ref = derive_energies(case["links"], case["tip_mass"], case["tip_inertia"], case["gravity"])
    arm = Arm([Link(l["L"], l["mu"], l["EI"], l["N"], l["mh"], l["Jh"], l["zeta"]) for l in case["links"]],
              case["tip_mass"], case["tip_inertia"], case["gravity"])
    return ref, arm


def _random_states(n, n1, count, seed):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        z = np.concatenate([rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.1, 0.1, n1 - n)])
        zd = np.concatenate([rng.uniform(-2, 2, n), rng.uniform(-0.5, 0.5, n1 - n)])
        yield z, zd


def test_symbolic_mass_matrix_and_bias_forces(symbolic):
    ref, arm = symbolic
    n, n1 = ref["n"], ref["n1"]
    assert arm.n_coordinates == n1
    worst = dict(M=0.0, Q=0.0, Qacc=0.0, T=0.0, V=0.0)
    for (z, zd), (mp, Ip) in zip(_random_states(n, n1, 6, 11), [(0, 0), (0.5, 0.004), (1.3, 0), (0, 0.01), (0.2, 0.002), (2.0, 0.05)]):
        a = list(z) + list(zd) + [mp, Ip]
        Ms = np.array(ref["M"](*a), dtype=float)
        Mc = arm.mass_matrix(z, mp, Ip)
        # entrywise, scaled by sqrt(M_ii M_jj) (the natural scale of an SPD matrix)
        sc = np.sqrt(np.outer(np.diag(Ms), np.diag(Ms)))
        worst["M"] = max(worst["M"], np.max(np.abs(Mc - Ms) / sc))
        parts = [np.asarray(ref[k](*a), dtype=float).ravel() for k in ("c", "Kz", "G")]
        parts.append(np.concatenate([np.zeros(n), ref["D"] * zd[n:]]))
        Qs = sum(parts)
        Qc = arm.inverse_dynamics(z, zd, np.zeros(n1), mp, Ip)
        # each component relative to the largest of its terms (no cancellation artefacts)
        scale = np.max(np.abs(parts), axis=0)
        worst["Q"] = max(worst["Q"], np.max(np.abs(Qc - Qs) / scale))
        zdd = np.random.default_rng(5).uniform(-3, 3, n1)
        Qa = arm.inverse_dynamics(z, zd, zdd, mp, Ip)
        Qa_ref = Ms @ zdd + Qs
        scale_a = np.maximum(scale, np.abs(Ms) @ np.abs(zdd))
        worst["Qacc"] = max(worst["Qacc"], np.max(np.abs(Qa - Qa_ref) / scale_a))
        X = np.concatenate([z, zd])
        worst["T"] = max(worst["T"], abs(arm.kinetic_energy(X, mp, Ip) / float(ref["T"](*a)) - 1))
        Vs = float(ref["V"](*a))
        Vscale = abs(float(np.asarray(ref["Kz"](*a), float).ravel() @ z)) + abs(Vs) + 1e-300
        worst["V"] = max(worst["V"], abs(arm.potential_energy(z, mp, Ip) - Vs) / Vscale)
        np.testing.assert_allclose(arm.tip_position(z), np.asarray(ref["ptip"](*a), float).ravel(), rtol=0, atol=1e-14)
        assert arm.tip_angle(z) == pytest.approx(float(ref["Atip"](*a)), abs=1e-14)
        assert np.abs(Mc - Mc.T).max() <= 1e-15 * np.abs(Mc).max()
        np.linalg.cholesky(Mc)
    print(f"symbolic cross-check n1={n1}: max relative errors {worst}")
    for k, v in worst.items():
        assert v < 1e-9, (k, v)


def test_symbolic_static_stiffness(symbolic):
    """d(Kz + dV_g/dz)/dz (exact AutoDiff in the core) vs FD of the symbolic gradient."""
    ref, arm = symbolic
    n, n1 = ref["n"], ref["n1"]
    for z, _ in _random_states(n, n1, 2, 23):
        mp, Ip = 0.4, 0.003
        grad = lambda zz: (np.asarray(ref["Kz"](*zz, *np.zeros(n1), mp, Ip), float).ravel()
                           + np.asarray(ref["G"](*zz, *np.zeros(n1), mp, Ip), float).ravel())
        Kc = arm.static_stiffness(z, mp, Ip)
        Kfd = jacobian(grad, z, 1e-5)
        for j in range(n1):
            assert np.max(np.abs(Kc[:, j] - Kfd[:, j])) <= 1e-7 * np.abs(Kc).max()


def test_damping_decays_a_single_mode_as_the_analytic_damped_oscillator():
    """One mode on a link whose 1e8 kg m^2 hub holds the joint still: with modal damping ratio
    zeta, delta(t) = delta0 e^(-zeta w t) (cos w_d t + zeta / sqrt(1 - zeta^2) sin w_d t),
    w = beta_1^2 sqrt(EI / (mu L^4)), w_d = w sqrt(1 - zeta^2). The continuous model follows it,
    and so do the discrete map's rollout and its Jacobians with damping."""
    zeta, EI, d0 = 0.05, 30.0, 1e-3
    arm = Arm([Link(1.0, 1.0, EI, modes=1, hub_inertia=1e8, damping_ratio=zeta)])
    w = cf_root(1) ** 2 * math.sqrt(EI)
    wd = w * math.sqrt(1 - zeta ** 2)
    exact = lambda t: d0 * np.exp(-zeta * w * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta ** 2)  # noqa: E731
                                                    * np.sin(wd * t))
    X0 = np.array([0.0, d0, 0.0, 0.0])
    m, tf = 10, 1.0  # 1 s: the amplitude decays by e^-(zeta w) = 0.38
    t = np.linspace(0.0, tf, m + 1)
    sim = arm.simulate(X0, t, np.zeros((m, 1)), rtol=1e-11, samples_per_interval=50)
    # the hub still turns a little (its coupling shifts w by ~1e-8 relative)
    np.testing.assert_allclose(sim.states[:, 1], exact(sim.t), rtol=0, atol=2e-6 * d0)
    assert np.abs(sim.states[sim.t > 0.8, 1]).max() < 0.5 * d0  # it did decay (to 0.38 d0 at 1 s)
    X = arm.rollout(X0, np.zeros((m, 1)), scheme="rk4", n_sub=200, interval=tf / m)
    np.testing.assert_allclose(X[:, 1], exact(t), rtol=0, atol=2e-6 * d0)
    # the map's Jacobian with damping against central differences
    Ta = np.array([0.3])
    _, Px, _ = arm.discrete_map(X0, Ta, scheme="rk4", n_sub=20, interval=0.01)
    num = jacobian(lambda x: arm.discrete_map(x, Ta, scheme="rk4", n_sub=20, interval=0.01, jacobians=False),
                   X0, 1e-5 * np.array([1.0, d0, w * d0, w * d0]))
    np.testing.assert_allclose(Px, num, rtol=1e-6, atol=1e-8)
    undamped = Arm([Link(1.0, 1.0, EI, modes=1, hub_inertia=1e8)])
    _, Px0, _ = undamped.discrete_map(X0, Ta, scheme="rk4", n_sub=20, interval=0.01)
    assert np.abs(Px - Px0).max() > 1e-3  # the damping is in the Jacobian
