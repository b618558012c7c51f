"""Exact Jacobians (AutoDiff and chain rule through the sub-steps) against finite differences.

All finite differences are 4th-order central (stencil -2, -1, 1, 2), with a step scaled to
each variable, so the FD truncation error is ~h^4 and the comparison tolerance can be tight.
"""
from __future__ import annotations

import numpy as np
import pytest

import flexdlcc
from flexdlcc import Arm, Link

from _numdiff import derivative, jacobian


def rel_col_err(A, B):
    """Largest column error relative to that column's max-norm, the scale floored at 1% of
    the matrix scale: the FD round-off is eps cond(M) |f| / h (M has condition numbers 1e4..1e8
    on light arms), which swamps columns that are (nearly) zero."""
    A, B = np.atleast_2d(A), np.atleast_2d(B)
    scale = np.maximum(np.abs(B).max(axis=0), 1e-2 * np.abs(B).max())
    return float(np.max(np.abs(A - B).max(axis=0) / scale))


def arm_cases():
    paper, _ = flexdlcc.cases.paper_two_link_arm()
    full = Arm([Link(0.7, 1.1, 9.0, 2, 0.5, 0.01, 0.03), Link(0.5, 0.6, 4.0, 1, 0.3, 0.006, 0.05)],
               0.2, 0.003, (1.0, -9.81))
    mixed = Arm([Link(0.6, 1.5, 20.0, 0, 0.4, 0.02), Link(0.5, 0.8, 6.0, 2, 0.2, 0.004, 0.02),
                 Link(0.4, 0.5, 3.0, 0, 0.1, 0.001), Link(0.3, 0.4, 2.0, 1, 0.05, 0.0, 0.01)],
                0.1, 0.001, (0.0, -9.81))
    six = Arm([Link(0.3, 0.6, 5.0, 3, 0.05, 0.001, 0.02) for _ in range(6)], 0.05, 0.0005, (0.5, -9.81))
    return {"paper": paper, "full": full, "mixed": mixed, "six_links_3_modes": six}


ARMS = arm_cases()


def random_state(arm, rng, defl=0.02, vel=1.0):
    n, n1 = arm.n_links, arm.n_coordinates
    return np.concatenate([rng.uniform(-np.pi, np.pi, n), rng.uniform(-defl, defl, n1 - n),
                           rng.uniform(-vel, vel, n), rng.uniform(-0.3 * vel, 0.3 * vel, n1 - n)])


def state_steps(arm, X):
    n, n1 = arm.n_links, arm.n_coordinates
    scale = np.concatenate([np.ones(n), np.full(n1 - n, 0.01), np.ones(n), np.full(n1 - n, 0.1)])
    return 1e-3 * scale


H_M, H_I = 1e-3, 1e-5  # FD steps for payload mass [kg] and inertia [kg m^2] (the paper arm's
#                         rotational inertia at the tip is ~1e-3 kg m^2: f is rational in I_p on that scale)


def fd_noise(arm, X, mp, Ip):
    """Round-off level of f: eps cond(M) |f| (the solve with M amplifies round-off by cond)."""
    n1 = arm.n_coordinates
    f = arm.state_derivative(X, np.zeros(arm.n_links), mp, Ip)
    return np.finfo(float).eps * np.linalg.cond(arm.mass_matrix(X[:n1], mp, Ip)) * np.abs(f).max()


def jac_excess(A, B, h, noise, rtol=1e-6):
    """max_j |A_j - B_j| / (rtol |B_j| + 20 noise / h_j): <= 1 passes. The second term is the
    FD round-off of a 4th-order stencil with step h_j (sum |w| = 1.5, safety ~10)."""
    A, B = np.atleast_2d(A), np.atleast_2d(B)
    h = np.broadcast_to(np.asarray(h, float), (A.shape[1],))
    allow = rtol * np.abs(B).max(axis=0) + 20 * noise / h
    return float(np.max(np.abs(A - B).max(axis=0) / allow))


def check_state_jacobians(arm, X, tau, mp, Ip):
    """Compares the exact Jacobians with (i) FD of f directly (tolerance: 1e-6 relative plus
    the round-off floor of the ill-conditioned solve) and (ii) the identity M df/dX = -dID/dX
    at zddot = f, dID by FD of the inverse dynamics (well conditioned; ID is affine in m_p, I_p,
    so its FD there is exact). Returns the measured column-relative errors."""
    n, n1, ns = arm.n_links, arm.n_coordinates, arm.n_state
    J = arm.state_derivative_jacobians(X, tau, mp, Ip)
    np.testing.assert_array_equal(J.f, arm.state_derivative(X, tau, mp, Ip))
    assert J.fX.shape == (ns, ns) and J.fT.shape == (ns, n) and J.fm.shape == (ns,) and J.fI.shape == (ns,)
    hX = state_steps(arm, X)
    noise = fd_noise(arm, X, mp, Ip)
    fX = jacobian(lambda x: arm.state_derivative(x, tau, mp, Ip), X, hX)
    fT = jacobian(lambda t: arm.state_derivative(X, t, mp, Ip), tau, np.full(n, 1e-2))
    fm = derivative(lambda m: arm.state_derivative(X, tau, m, Ip), mp, H_M)[:, None]
    fI = derivative(lambda i: arm.state_derivative(X, tau, mp, i), Ip, H_I)[:, None]
    ex = {"X": jac_excess(J.fX, fX, hX, noise), "T": jac_excess(J.fT, fT, 1e-2, noise),
          "m": jac_excess(J.fm[:, None], fm, H_M, noise), "I": jac_excess(J.fI[:, None], fI, H_I, noise)}
    for k, v in ex.items():
        assert v <= 1.0, (k, v)
    errs = {"X": rel_col_err(J.fX, fX), "T": rel_col_err(J.fT, fT), "m": rel_col_err(J.fm[:, None], fm),
            "I": rel_col_err(J.fI[:, None], fI)}
    # (ii) in inverse-dynamics space
    z, zdd = X[:n1], J.f[n1:]
    M = arm.mass_matrix(z, mp, Ip)
    ID = lambda x, m=mp, i=Ip: arm.inverse_dynamics(x[:n1], x[n1:], zdd, m, i)
    dID = jacobian(ID, X, hX)
    res = M @ J.fX[n1:] + dID
    errs["ID_X"] = float(np.abs(res).max() / np.abs(dID).max())
    dIDm = (ID(X, mp + 0.1) - ID(X, mp)) / 0.1  # affine: one-sided differences are exact
    dIDI = (ID(X, mp, Ip + 0.1) - ID(X, mp, Ip)) / 0.1
    errs["ID_m"] = float(np.abs(M @ J.fm[n1:] + dIDm).max() / np.abs(dIDm).max())
    errs["ID_I"] = float(np.abs(M @ J.fI[n1:] + dIDI).max() / max(np.abs(dIDI).max(), 1e-300))
    for k in ("ID_X", "ID_m", "ID_I"):
        assert errs[k] < 1e-7, (k, errs[k])
    # structure: d(zdot)/d(zdot) = I, positions do not depend on tau / payload, df/dtau = [0; M^-1 B]
    np.testing.assert_array_equal(J.fX[:n1, :n1], 0)
    np.testing.assert_array_equal(J.fX[:n1, n1:], np.eye(n1))
    np.testing.assert_array_equal(J.fT[:n1], 0)
    np.testing.assert_array_equal(J.fm[:n1], 0)
    np.testing.assert_array_equal(J.fI[:n1], 0)
    np.testing.assert_allclose(M @ J.fT[n1:], np.eye(n1)[:, :n], atol=1e-10)
    if not np.any(arm.gravity):  # rotation invariance: f does not depend on theta_1
        np.testing.assert_array_equal(J.fX[:, 0], 0)
    return errs


@pytest.mark.parametrize("name", sorted(ARMS))
def test_state_derivative_jacobians_vs_fd(name):
    arm = ARMS[name]
    rng = np.random.default_rng(sum(map(ord, name)))
    errs = []
    for _ in range(2):
        X = random_state(arm, rng)
        tau = rng.uniform(-0.5, 0.5, arm.n_links)
        errs.append(check_state_jacobians(arm, X, tau, 0.3, 0.002))
    worst = {k: max(e[k] for e in errs) for k in errs[0]}
    print(f"{name}: n1 = {arm.n_coordinates}, max column-relative errors {worst}")


@pytest.mark.parametrize("modes", [(4, 4, 4, 3, 3, 3, 3), (3,) * 8])
def test_state_derivative_jacobians_autodiff_storage_boundary(modes):
    """2 n1 + 2 AutoDiff directions: n1 = 31 -> 64 (the largest fixed-size stack storage),
    n1 = 32 -> 66 (heap storage). The 6-link 3-mode arm above has n1 = 24 (50 directions)."""
    links = [Link(0.4 - 0.02 * i, 0.5, 3.0, N, 0.05, 0.001, 0.02) for i, N in enumerate(modes)]
    arm = Arm(links, 0.05, 0.0005, (0.0, -9.81))
    n1 = arm.n_coordinates
    assert n1 == len(modes) + sum(modes) and n1 in (31, 32)
    rng = np.random.default_rng(n1)
    X = random_state(arm, rng, defl=0.005)
    tau = rng.uniform(-0.5, 0.5, arm.n_links)
    errs = check_state_jacobians(arm, X, tau, 0.2, 0.001)
    print(f"n1 = {n1} ({2 * n1 + 2} AutoDiff directions): max column-relative errors {errs}")
    # static stiffness goes through the same dispatch
    K = arm.static_stiffness(X[:n1], 0.2, 0.001)
    Kfd = jacobian(lambda z: arm.inverse_dynamics(z, np.zeros(n1), np.zeros(n1), 0.2, 0.001), X[:n1],
                   state_steps(arm, X)[:n1])
    assert rel_col_err(K, Kfd) < 1e-7


@pytest.mark.parametrize("name", sorted(ARMS))
def test_static_stiffness_vs_fd(name):
    arm = ARMS[name]
    n1 = arm.n_coordinates
    rng = np.random.default_rng(17)
    z = random_state(arm, rng)[:n1]
    for mp, Ip in [(0.0, 0.0), (0.7, 0.004)]:
        K = arm.static_stiffness(z, mp, Ip)
        Kfd = jacobian(lambda zz: arm.inverse_dynamics(zz, np.zeros(n1), np.zeros(n1), mp, Ip), z,
                       state_steps(arm, np.zeros(2 * n1))[:n1])
        err = rel_col_err(K, Kfd)
        assert err < 1e-7, err
    # without gravity the static stiffness is the modal stiffness, block diagonal, constant
    if not np.any(arm.gravity):
        np.testing.assert_allclose(K[:arm.n_links], 0, atol=1e-14)


# ------------------------------------------------------------------------------------------
# discrete maps
# ------------------------------------------------------------------------------------------
def soft_arm():
    return Arm([Link(0.7, 1.1, 9.0, 2, 0.5, 0.01, 0.03), Link(0.5, 0.6, 4.0, 1, 0.3, 0.006, 0.05)],
               0.2, 0.003, (1.0, -9.81))


@pytest.mark.parametrize("scheme", ["euler", "rk4", "trapezoid", "gauss2", "radau3", "gauss2-linear", "radau3-linear"])
@pytest.mark.parametrize("n_sub", [1, 3])
def test_discrete_map_jacobians_vs_fd(scheme, n_sub):
    arm = soft_arm()
    n, ns = arm.n_links, arm.n_state
    wmax = arm.max_natural_frequency(np.zeros(arm.n_coordinates))
    Omega = 0.6 / wmax * n_sub  # h w_max = 0.6: every scheme is stable here
    rng = np.random.default_rng(5)
    X = random_state(arm, rng)
    Ta = rng.uniform(-0.5, 0.5, n)
    Tb = rng.uniform(-0.5, 0.5, n)
    mp, Ip = 0.4, 0.003
    scheme, _, torque = scheme.partition("-")  # "gauss2-linear": the collocation map with linear torque
    torque = torque or None
    lin = scheme == "trapezoid" or torque == "linear"

    def F(x=X, ta=Ta, tb=Tb, m=mp, i=Ip):
        return arm.discrete_map(x, ta, tb if lin else None, scheme=scheme, n_sub=n_sub, interval=Omega,
                                payload_mass=m, payload_inertia=i, jacobians=False, torque=torque)

    Xn, Px, Pp = arm.discrete_map(X, Ta, Tb if lin else None, scheme=scheme, n_sub=n_sub, interval=Omega,
                                  payload_mass=mp, payload_inertia=Ip, jacobians=True, torque=torque)
    np.testing.assert_allclose(Xn, F(), rtol=0, atol=1e-13 * np.abs(Xn).max())
    npar = (2 * n if lin else n) + 2
    assert Px.shape == (ns, ns) and Pp.shape == (ns, npar)
    hX = state_steps(arm, X)
    Px_fd = jacobian(lambda x: F(x=x), X, hX)
    PTa_fd = jacobian(lambda t: F(ta=t), Ta, np.full(n, 1e-2))
    cols = [PTa_fd]
    if lin:
        cols.append(jacobian(lambda t: F(tb=t), Tb, np.full(n, 1e-2)))
    cols.append(derivative(lambda m: F(m=m), mp, H_M)[:, None])
    cols.append(derivative(lambda i: F(i=i), Ip, H_I)[:, None])
    Pp_fd = np.hstack(cols)
    ex, ep = rel_col_err(Px, Px_fd), rel_col_err(Pp, Pp_fd)
    print(f"{scheme} n_sub={n_sub}: FD errors Psi_x {ex:.2e}, Psi_p {ep:.2e}")
    assert ex < 1e-7 and ep < 1e-7, (ex, ep)
    # the T(j+1) columns of the trapezoid are real (torque is linear over the interval)
    if lin:
        assert np.abs(Pp[:, n:2 * n]).max() > 0.1 * np.abs(Pp[:, :n]).max()


def test_discrete_map_euler_one_step_is_explicit_euler():
    """n_sub = 1 euler is paper eq. 4: X + Omega f(X), Psi_x = I + Omega f_X, Psi_T = Omega f_T."""
    arm = soft_arm()
    rng = np.random.default_rng(9)
    X = random_state(arm, rng)
    T = rng.uniform(-0.5, 0.5, arm.n_links)
    Om = 1e-3
    Xn, Px, Pp = arm.discrete_map(X, T, scheme="euler", n_sub=1, interval=Om, payload_mass=0.3, payload_inertia=0.001)
    J = arm.state_derivative_jacobians(X, T, 0.3, 0.001)
    np.testing.assert_allclose(Xn, X + Om * J.f, rtol=0, atol=1e-15 * np.abs(X).max())
    np.testing.assert_allclose(Px, np.eye(arm.n_state) + Om * J.fX, rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(Pp, Om * np.column_stack([J.fT, J.fm, J.fI]), rtol=1e-14, atol=1e-18)


def test_trapezoid_one_step_satisfies_implicit_rule():
    """n_sub = 1 trapezoid is paper eq. 38: X+ = X + Omega/2 (f(X, T(j)) + f(X+, T(j+1)))."""
    arm = soft_arm()
    rng = np.random.default_rng(10)
    X = random_state(arm, rng)
    Ta, Tb = rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.5, 0.5, 2)
    Om = 0.5 / arm.max_natural_frequency(X[:arm.n_coordinates])
    Xn = arm.discrete_map(X, Ta, Tb, scheme="trapezoid", n_sub=1, interval=Om, jacobians=False)
    res = Xn - X - Om / 2 * (arm.state_derivative(X, Ta) + arm.state_derivative(Xn, Tb))
    assert np.abs(res).max() <= 1e-11 * (1 + np.abs(Xn).max())


@pytest.mark.parametrize("scheme, n_sub", [("trapezoid", 8), ("euler", 1), ("rk4", None), ("gauss2", 1),
                                           ("radau3", 1), ("gauss2", 4)])
def test_discrete_map_jacobians_paper_arm(scheme, n_sub):
    """The paper's stiff arm (w_max ~ 300 rad/s, cond(M) ~ 1e4) on the paper's grid
    (Omega = 1/30 s): euler n_sub = 1 (eq. 4; unstable but differentiable), trapezoid with
    h w_max ~ 1.2 and rk4 with the default sub-step rule h w_max <= 0.5; gauss2 / radau3 at
    h w_max ~ 10 (n_sub = 1), past rk4's stability limit. (Trapezoid n_sub = 1 is left to
    test_discretisation: its Newton does not converge from this state.)"""
    arm, _ = flexdlcc.cases.paper_two_link_arm()
    n, n1 = arm.n_links, arm.n_coordinates
    Omega = 1 / 30
    X = np.array([0.2, 1.4, 0.004, -0.002, 0.5, -0.7, 0.05, -0.03])
    if n_sub is None:
        n_sub = int(np.ceil(Omega * arm.max_natural_frequency(X[:n1], 0.5) / 0.5))
    lin = scheme == "trapezoid"
    Ta, Tb = np.array([0.3, -0.2]), np.array([-0.1, 0.25])
    mp, Ip = 0.5, 0.001

    def F(x=X, ta=Ta, tb=Tb, m=mp, i=Ip):
        return arm.discrete_map(x, ta, tb if lin else None, scheme=scheme, n_sub=n_sub, interval=Omega,
                                payload_mass=m, payload_inertia=i, jacobians=False)

    Xn, Px, Pp = arm.discrete_map(X, Ta, Tb if lin else None, scheme=scheme, n_sub=n_sub, interval=Omega,
                                  payload_mass=mp, payload_inertia=Ip)
    hX = state_steps(arm, X)
    Px_fd = jacobian(lambda x: F(x=x), X, hX)
    cols = [jacobian(lambda t: F(ta=t), Ta, np.full(n, 1e-3))]
    if lin:
        cols.append(jacobian(lambda t: F(tb=t), Tb, np.full(n, 1e-3)))
    cols += [derivative(lambda m: F(m=m), mp, H_M)[:, None], derivative(lambda i: F(i=i), Ip, H_I)[:, None]]
    Pp_fd = np.hstack(cols)
    ex, ep = rel_col_err(Px, Px_fd), rel_col_err(Pp, Pp_fd)
    print(f"paper arm {scheme} n_sub={n_sub}: FD errors Psi_x {ex:.2e}, Psi_p {ep:.2e}")
    # FD noise of the map: the trapezoid's Newton stops at 1e-12 (1 + |X|) (docs/method.md §2.1), the
    # explicit schemes carry the round-off of f (eps cond(M) |f|) times the interval
    implicit = scheme in ("trapezoid", "gauss2", "radau3")
    noise = 1e-12 * (1 + np.abs(Xn).max()) if implicit else fd_noise(arm, X, mp, Ip) * Omega
    hp = np.concatenate([np.full(n * (2 if lin else 1), 1e-3), [H_M, H_I]])
    assert jac_excess(Px, Px_fd, hX, noise) <= 1 and jac_excess(Pp, Pp_fd, hp, noise) <= 1, (ex, ep)
    assert ex < 1e-5 and ep < 1e-5, (ex, ep)
