"""Discrete maps (docs/method.md §2): convergence to the continuous solution at each scheme's order,
rollout = repeated discrete_map, linear torque (trapezoid) = simulate(torque='linear').

The reference is `arm.simulate` (order-14 extrapolation) at rtol 1e-12; its own error is
~1e-13 relative here, far below the smallest discretisation error that enters an order estimate.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import flexdlcc
from flexdlcc import Arm, Link


def soft_arm() -> Arm:
    """Two soft links (w_max ~ 40 rad/s with free joints), hubs, damping, gravity: a smooth
    case where h w << 1 is reached with few sub-steps, so the asymptotic regime is visible."""
    return Arm([Link(0.6, 1.0, 2.0, 1, 0.3, 0.005, 0.02), Link(0.5, 0.8, 1.0, 1, 0.1, 0.002, 0.02)],
               0.2, 0.002, (0.0, -9.81))


X0 = np.array([-1.2, 0.5, 0.002, -0.001, 0.3, -0.2, 0.0, 0.0])
M_INT, T_F = 4, 0.2
T_HELD = np.array([[0.5, -0.2], [-0.3, 0.4], [0.2, 0.1], [-0.4, -0.3]])
T_LIN = np.vstack([T_HELD, [[0.1, 0.2]]])


def observed_orders(errs):
    errs = np.asarray(errs)
    return np.log2(errs[:-1] / errs[1:])


@pytest.fixture(scope="module")
def references():
    arm = soft_arm()
    ts = np.linspace(0.0, T_F, M_INT + 1)
    held = arm.simulate(X0, ts, T_HELD, rtol=1e-12, atol=1e-15).states
    lin = arm.simulate(X0, ts, T_LIN, torque="linear", rtol=1e-12, atol=1e-15).states
    return arm, held, lin


# (scheme, order, n_sub sequence of successive halvings of the sub-step h = Omega / n_sub)
ORDER_CASES = [("euler", 1, [256, 512, 1024, 2048]), ("trapezoid", 2, [16, 32, 64, 128]),
               ("rk4", 4, [16, 32, 64, 128])]


@pytest.mark.parametrize("scheme, order, n_subs", ORDER_CASES)
def test_order_by_substep_halving(references, scheme, order, n_subs):
    """m = 4 intervals with different torques; n_sub doubled: the error at all nodes falls
    by 2^order. Measured orders: euler 1.011 1.005 1.003; trapezoid 2.000 2.000 2.000;
    rk4 3.929 3.969 3.985."""
    arm, held, lin = references
    T, ref = (T_LIN, lin) if scheme == "trapezoid" else (T_HELD, held)
    Omega = T_F / M_INT
    errs = []
    for ns in n_subs:
        Xs = arm.rollout(X0, T, scheme=scheme, n_sub=ns, interval=Omega)
        assert Xs.shape == ref.shape
        np.testing.assert_array_equal(Xs[0], X0)
        errs.append(np.abs(Xs - ref).max() / np.abs(ref).max())
    p = observed_orders(errs)
    print(f"{scheme}: n_sub {n_subs}, relative errors {np.array(errs)}, observed orders {p}")
    assert np.all(np.abs(p - order) < 0.06 * order + 0.03), p
    assert errs[-1] < {1: 1e-3, 2: 1e-4, 4: 1e-9}[order]


@pytest.mark.parametrize("scheme, order, n_subs", [("euler", 1, [256, 512, 1024, 2048]), ("rk4", 4, [16, 32, 64, 128])])
def test_linear_torque_keeps_the_schemes_order(references, scheme, order, n_subs):
    """torque='linear' on the explicit schemes: their stages read the torque interpolated at
    their own times, so they converge at their order to simulate(torque='linear'), and not to
    the held-torque solution. Measured orders: euler 1.008 1.004 1.002; rk4 3.919 3.963 3.982."""
    arm, held, lin = references
    errs = []
    for ns in n_subs:
        Xs = arm.rollout(X0, T_LIN, scheme=scheme, n_sub=ns, interval=T_F / M_INT, torque="linear")
        errs.append(np.abs(Xs - lin).max() / np.abs(lin).max())
    p = observed_orders(errs)
    print(f"{scheme} linear torque: relative errors {np.array(errs)}, observed orders {p}")
    assert np.all(np.abs(p - order) < 0.06 * order + 0.03), p
    assert errs[-1] < {1: 2e-3, 4: 1e-9}[order]  # measured 1.1e-3 and 5.2e-10
    assert np.abs(Xs - held).max() / np.abs(held).max() > 100 * errs[-1]
    with pytest.raises(ValueError, match="torque"):
        arm.rollout(X0, T_LIN, scheme="trapezoid", n_sub=2, interval=0.05, torque="hold")
    with pytest.raises(ValueError, match="torque"):
        arm.rollout(X0, T_LIN, n_sub=2, interval=0.05, torque="ramp")


# (scheme, order, m sequence: the interval Omega = t_f / m halved, n_sub = 1)
INTERVAL_CASES = [("euler", 1, [256, 512, 1024, 2048]), ("trapezoid", 2, [64, 128, 256, 512]),
                  ("rk4", 4, [64, 128, 256])]


@pytest.mark.parametrize("scheme, order, ms", INTERVAL_CASES)
def test_order_by_interval_halving(scheme, order, ms):
    """Omega halved (m doubled, n_sub = 1) under one torque law that every grid represents
    exactly: constant (held) or linear in t (trapezoid). Measured orders: euler 1.035 1.017
    1.009, trapezoid 1.973 1.993 1.998, rk4 3.930 3.967."""
    arm = soft_arm()
    tau = np.array([0.3, -0.2])
    if scheme == "trapezoid":
        ref = arm.simulate(X0, np.array([0.0, T_F]), np.array([tau, -tau]), torque="linear", rtol=1e-12,
                           atol=1e-15).states[-1]
    else:
        ref = arm.simulate(X0, np.array([0.0, T_F]), tau[None], rtol=1e-12, atol=1e-15).states[-1]
    errs = []
    for m in ms:
        if scheme == "trapezoid":
            T = np.outer(1 - 2 * np.linspace(0, 1, m + 1), tau)  # tau -> -tau linearly
        else:
            T = np.tile(tau, (m, 1))
        Xs = arm.rollout(X0, T, scheme=scheme, n_sub=1, interval=T_F / m)
        assert Xs.shape == (m + 1, arm.n_state)
        errs.append(np.abs(Xs[-1] - ref).max() / np.abs(ref).max())
    p = observed_orders(errs)
    print(f"{scheme}: m {ms}, relative errors {np.array(errs)}, observed orders {p}")
    assert np.all(np.abs(p - order) < 0.06 * order + 0.04), p


@pytest.mark.parametrize("scheme", ["euler", "rk4", "trapezoid", "gauss2", "radau3"])
@pytest.mark.parametrize("n_sub", [1, 3])
def test_rollout_equals_repeated_discrete_map(scheme, n_sub):
    arm = soft_arm()
    Omega = 0.01
    lin = scheme == "trapezoid"
    T = T_LIN if lin else T_HELD
    mp, Ip = 0.4, 0.003
    Xs = arm.rollout(X0, T, scheme=scheme, n_sub=n_sub, interval=Omega, payload_mass=mp, payload_inertia=Ip)
    X = X0.copy()
    for j in range(M_INT):
        X = arm.discrete_map(X, T[j], T[j + 1] if lin else None, scheme=scheme, n_sub=n_sub, interval=Omega,
                             payload_mass=mp, payload_inertia=Ip, jacobians=False)
        np.testing.assert_array_equal(Xs[j + 1], X)
        # with jacobians the state is the same
        Xj, _, _ = arm.discrete_map(Xs[j], T[j], T[j + 1] if lin else None, scheme=scheme, n_sub=n_sub,
                                    interval=Omega, payload_mass=mp, payload_inertia=Ip, jacobians=True)
        np.testing.assert_allclose(Xj, Xs[j + 1], rtol=0, atol=1e-13 * np.abs(Xs[j + 1]).max())
    # n_sub sub-steps of one interval = n_sub intervals of one sub-step (held torque)
    if not lin:
        X1 = arm.discrete_map(X0, T[0], scheme=scheme, n_sub=n_sub, interval=Omega, jacobians=False)
        Xr = arm.rollout(X0, np.tile(T[0], (n_sub, 1)), scheme=scheme, n_sub=1, interval=Omega / n_sub)
        np.testing.assert_allclose(X1, Xr[-1], rtol=0, atol=1e-14 * np.abs(X1).max())


def test_trapezoid_linear_torque_matches_simulate_linear(references):
    """The trapezoid map treats T linear between nodes: at fine sub-steps it converges to
    simulate(torque='linear') -- and not to the held-torque solution."""
    arm, held, lin = references
    Xs = arm.rollout(X0, T_LIN, scheme="trapezoid", n_sub=256, interval=T_F / M_INT)
    e_lin = np.abs(Xs - lin).max() / np.abs(lin).max()
    e_held = np.abs(Xs - held).max() / np.abs(held).max()
    assert e_lin < 1e-5, e_lin                 # measured 7.9e-6 / 4 at n_sub = 256 (order 2)
    assert e_held > 1e3 * e_lin, (e_lin, e_held)
    # simulate(torque='linear') with equal node torques is the held-torque simulation
    ts = np.linspace(0.0, T_F, M_INT + 1)
    const = np.tile(T_HELD[0], (M_INT + 1, 1))
    a = arm.simulate(X0, ts, const, torque="linear", rtol=1e-12, atol=1e-15).states
    b = arm.simulate(X0, ts, const[:-1], rtol=1e-12, atol=1e-15).states
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-11 * np.abs(b).max())
    # and the trapezoid's torque at a sub-step is the linear interpolant: n_sub = 2 over one
    # interval equals two n_sub = 1 intervals with the mid-point torque as a node
    mid = 0.5 * (T_LIN[0] + T_LIN[1])
    X2 = arm.discrete_map(X0, T_LIN[0], T_LIN[1], scheme="trapezoid", n_sub=2, interval=0.02, jacobians=False)
    Xr = arm.rollout(X0, np.array([T_LIN[0], mid, T_LIN[1]]), scheme="trapezoid", n_sub=1, interval=0.01)
    np.testing.assert_allclose(X2, Xr[-1], rtol=0, atol=1e-12 * np.abs(X2).max())


def test_simulate_outputs_are_consistent():
    """Dense output (samples_per_interval) reproduces the node states; tightening rtol moves
    the result by no more than the looser tolerance allows."""
    arm = soft_arm()
    ts = np.linspace(0.0, T_F, M_INT + 1)
    a = arm.simulate(X0, ts, T_HELD, rtol=1e-12, atol=1e-15)
    b = arm.simulate(X0, ts, T_HELD, rtol=1e-12, atol=1e-15, samples_per_interval=5)
    np.testing.assert_allclose(b.t[::5], ts, rtol=0, atol=1e-15)
    np.testing.assert_allclose(b.states[::5], a.states, rtol=0, atol=1e-11 * np.abs(a.states).max())
    c = arm.simulate(X0, ts, T_HELD, rtol=1e-8)
    err = np.abs(c.states - a.states).max() / np.abs(a.states).max()
    assert 0 < err < 1e-6, err
    # tip paths belong to the states
    np.testing.assert_allclose(a.tip_path[-1], arm.tip_position(a.states[-1, :arm.n_coordinates]), atol=1e-15)


def test_rk4_default_substep_rule_on_paper_arm():
    """docs/method.md §2.3 default: rk4 with n_sub so that h w_max <= 0.5 on the stiff paper arm
    (Omega = 1/30 s, 30 intervals, torque steps at every node, payload 1 kg): stable and
    already in the 4th-order regime. Measured relative errors (per component, max over the
    nodes): n_sub = 20 -> up to 0.12 (the torque steps excite the ~300 rad/s mode, whose
    phase error dominates), 40 -> 7e-3, 80 -> 4.2e-4 (ratio ~16 per doubling)."""
    arm, _ = flexdlcc.cases.paper_two_link_arm()
    n1 = arm.n_coordinates
    X = np.zeros(arm.n_state)
    X[1] = math.pi / 2
    m, Omega = 30, 1 / 30
    wmax = arm.max_natural_frequency(X[:n1], 1.0)
    n_sub = math.ceil(Omega * wmax / 0.5)
    t = np.linspace(0.0, 1.0, m + 1)
    T = np.column_stack([0.05 * np.cos(2 * np.pi * t[:-1]), -0.03 * np.sin(2 * np.pi * t[:-1])])
    ref = arm.simulate(X, t, T, payload_mass=1.0, rtol=1e-11).states
    errs = []
    for ns in (n_sub, 2 * n_sub, 4 * n_sub):
        Xs = arm.rollout(X, T, scheme="rk4", n_sub=ns, interval=Omega, payload_mass=1.0)
        errs.append(np.abs(Xs - ref).max(axis=0) / np.abs(ref).max(axis=0))
    errs = np.array(errs)
    print(f"paper arm rk4, n_sub = {n_sub}, x2, x4: max relative error per state component\n{errs}")
    assert np.all(errs[0] < 0.25)
    assert np.all(errs[0] / errs[1] > 8) and np.all(errs[1] / errs[2] > 12), errs[:-1] / errs[1:]


def test_trapezoid_newton_converges_on_ill_conditioned_arm():
    """The paper arm (cond(M) ~ 1e4, accelerations ~ 1e3): the round-off floor of the Newton
    step is ~1e-12, so a bare |dY| <= 1e-12 (1 + |Y|) test used to fail at random sub-step
    counts (n_sub = 64 with m_p = 0.5 here). Every n_sub must solve its steps, and the result
    must satisfy the trapezoid rule of each sub-step and converge at order 2."""
    arm, _ = flexdlcc.cases.paper_two_link_arm()
    X = np.array([0.2, 1.4, 0.004, -0.002, 0.5, -0.7, 0.05, -0.03])
    Ta, Tb = np.array([0.3, -0.2]), np.array([-0.1, 0.25])
    out = {}
    for n_sub in (16, 32, 64, 128, 256):
        for mp in (0.0, 0.5):
            out[n_sub, mp] = arm.discrete_map(X, Ta, Tb, scheme="trapezoid", n_sub=n_sub, interval=1 / 30,
                                              payload_mass=mp, payload_inertia=0.001, jacobians=False)
    # one sub-step of n_sub = 1 over Omega / 64 satisfies the implicit rule
    h = 1 / 30 / 64
    Xn = arm.discrete_map(X, Ta, Ta + (Tb - Ta) / 64, scheme="trapezoid", n_sub=1, interval=h, payload_mass=0.5,
                          payload_inertia=0.001, jacobians=False)
    res = Xn - X - h / 2 * (arm.state_derivative(X, Ta, 0.5, 0.001)
                            + arm.state_derivative(Xn, Ta + (Tb - Ta) / 64, 0.5, 0.001))
    assert np.abs(res).max() <= 1e-9 * (1 + np.abs(Xn).max())
    e = [np.abs(out[k, 0.5] - out[2 * k, 0.5]).max() for k in (32, 64, 128)]
    assert all(3 < e[i] / e[i + 1] < 5 for i in range(2)), e  # order 2: ratio 4


def test_trapezoid_paper_faithful_step_converges():
    """docs/method.md §2.3: paper-faithful runs (trapezoid, n_sub = 1, m = 30) must stay possible. From
    the paper's start (rest, q = (0, 90 deg)) under moderate torques the implicit step must be
    solved (the trapezoid rule is A-stable; the physical root is near X(j))."""
    arm, _ = flexdlcc.cases.paper_two_link_arm()
    X = np.array([0.0, math.pi / 2, 0, 0, 0, 0, 0, 0])
    Ta, Tb = np.array([0.3, -0.2]), np.array([-0.1, 0.25])
    h = 1 / 30
    Xn = arm.discrete_map(X, Ta, Tb, scheme="trapezoid", n_sub=1, interval=h, payload_mass=0.5,
                          payload_inertia=0.001, jacobians=False)
    res = Xn - X - h / 2 * (arm.state_derivative(X, Ta, 0.5, 0.001) + arm.state_derivative(Xn, Tb, 0.5, 0.001))
    assert np.abs(res).max() <= 1e-9 * (1 + np.abs(Xn).max())
    assert np.abs(Xn[:2] - X[:2]).max() < 0.5  # the physical root, not a spurious one


# ------------------------------------------------------------------------------------------
# The implicit collocation maps gauss2 (order 4) and radau3 (order 5).

COLLOCATION_ORDER_CASES = [("gauss2", 4, [4, 8, 16, 32]), ("radau3", 5, [4, 8, 16, 32])]


@pytest.mark.parametrize("torque", ["hold", "linear"])
@pytest.mark.parametrize("scheme, order, n_subs", COLLOCATION_ORDER_CASES)
def test_collocation_order_by_substep_halving(references, scheme, order, n_subs, torque):
    """m = 4 intervals, n_sub doubled: the error at all nodes against simulate (rtol 1e-12) falls
    by 2^4 (gauss2) / 2^5 (radau3), held or linear torque (the stages read the torque at
    their own times c_i). Measured orders in the print of a verbose run."""
    arm, held, lin = references
    T, ref = (T_LIN, lin) if torque == "linear" else (T_HELD, held)
    errs = []
    for ns in n_subs:
        Xs = arm.rollout(X0, T, scheme=scheme, n_sub=ns, interval=T_F / M_INT, torque=torque)
        errs.append(np.abs(Xs - ref).max() / np.abs(ref).max())
    p = observed_orders(errs)
    print(f"{scheme} {torque}: n_sub {n_subs}, relative errors {np.array(errs)}, observed orders {p}")
    assert np.all(np.abs(p - order) < 0.5), p
    assert errs[-1] < {"gauss2": 1e-7, "radau3": 1e-9}[scheme], errs


def _top_mode(arm, z):
    """The fastest free-joint mode at z: (w [rad/s], M-normalised shape phi, mass matrix M)."""
    import scipy.linalg
    M = arm.mass_matrix(z)
    K = arm.static_stiffness(z)
    w2, phi = scipy.linalg.eigh(0.5 * (K + K.T), M)
    return math.sqrt(w2[-1]), phi[:, -1], M


def test_collocation_maps_are_a_stable_on_the_stiff_arm():
    """The paper arm with 3 modes per link (w_max ~ 3100 rad/s) on the paper grid (Omega = 1/30 s),
    n_sub = 1: h w_max ~ 100, far past rk4's stability limit 2.8. Zero torque, from rest with a
    small deflection along the top mode, 30 intervals: rk4 blows up; gauss2 and radau3 stay
    bounded; gauss2 (|R(iy)| = 1) keeps the top mode's amplitude, radau3 (L-stable) damps it."""
    arm, _ = flexdlcc.cases.paper_two_link_arm(modes=3)
    n, n1 = arm.n_links, arm.n_coordinates
    z0 = np.zeros(n1)
    z0[1] = math.pi / 2
    w, phi, M = _top_mode(arm, z0)
    Omega, m = 1 / 30, 30
    assert Omega * w > 50
    amp0 = 1e-6  # modal amplitude (phi^T M phi = 1): a tiny, linear-regime deflection
    X0s = np.concatenate([z0 + amp0 * phi, np.zeros(n1)])

    def top_amplitude(X):
        a = phi @ M @ (X[:n1] - z0)
        b = phi @ M @ X[n1:] / w
        return math.hypot(a, b)

    T = np.zeros((m, n))
    with pytest.raises(RuntimeError):  # rk4 diverges: a non-finite state or a broken mass matrix
        arm.rollout(X0s, T, scheme="rk4", n_sub=1, interval=Omega)
    amps = {}
    for scheme in ("gauss2", "radau3"):
        Xs = arm.rollout(X0s, T, scheme=scheme, n_sub=1, interval=Omega)
        assert np.all(np.isfinite(Xs))
        amps[scheme] = np.array([top_amplitude(X) for X in Xs]) / amp0
        # bounded: joint angles stay at the start, speeds and deflections at the start's scale
        assert np.abs(Xs[:, :n] - z0[:n]).max() < 1e-3, scheme
        assert np.abs(Xs[:, n1:]).max() < 10 * amp0 * w * np.abs(phi).max(), scheme
    print(f"top mode w = {w:.1f} rad/s, h w = {Omega * w:.1f}: amplitude / initial, gauss2 "
          f"{amps['gauss2'][[1, 10, 30]]}, radau3 {amps['radau3'][[1, 10, 30]]}")
    assert np.all(np.abs(amps["gauss2"] - 1) < 0.05), amps["gauss2"]
    assert amps["radau3"][-1] < 1e-6 and amps["radau3"][1] < 0.1, amps["radau3"]


@pytest.mark.parametrize("scheme", ["gauss2", "radau3"])
def test_stability_function_and_phase_error_constants(scheme):
    """sub_steps.stability_function is R(z) = 1 + z b^T (I - z A)^-1 1 of the C++ tableau, and the
    leading phase / amplitude errors that choose_sub_steps uses (_phase_error) are R's: gauss2
    |R(ix)| = 1, phase lag x^5 / 720; radau3 amplitude loss x^6 / 7200, phase lag x^7 / 42000."""
    from flexdlcc import _core
    from flexdlcc.sub_steps import _phase_error, stability_function
    A, b, c = _core.butcher_tableau(scheme)
    np.testing.assert_allclose(A.sum(axis=1), c, atol=1e-15)
    for z in (0.3j, 2j, 50j, -1.0, -200.0 + 3j, 0.5 + 0.5j):
        R = 1 + z * b @ np.linalg.solve(np.eye(len(b)) - z * A, np.ones(len(b)))
        assert abs(stability_function(scheme, z) - R) < 1e-13 * max(1, abs(R))
    for x in ((0.02, 0.05) if scheme == "gauss2" else (0.05, 0.1)):  # above round-off of 1 - |R|
        R = stability_function(scheme, 1j * x)
        lag, loss = x - math.atan2(R.imag, R.real), 1 - abs(R)
        if scheme == "gauss2":
            assert abs(loss) < 1e-15
            assert lag * 720 / x ** 5 == pytest.approx(1, rel=2e-3)
            assert _phase_error(scheme, x, 10) == pytest.approx(10 * lag, rel=2e-3)
        else:
            assert loss * 7200 / x ** 6 == pytest.approx(1, rel=2e-3)
            assert lag * 42000 / x ** 7 == pytest.approx(1, rel=2e-3)
            assert _phase_error(scheme, x, 10) == pytest.approx(10 * (loss + lag), rel=2e-3)
    # A-stable: |R| <= 1 on the imaginary axis and in the left half plane; radau3 L-stable
    for y in (1.0, 10.0, 1e3):
        assert abs(stability_function(scheme, 1j * y)) <= 1 + 1e-15
        assert abs(stability_function(scheme, -y + 1j * y)) < 1
    if scheme == "radau3":
        assert abs(stability_function(scheme, 1e6j)) < 1e-5


def test_choose_sub_steps_for_the_a_stable_schemes():
    """gauss2 / radau3: the default n_sub is set by the phase-error tolerance alone (no h w_max
    bound, fewer than rk4's); an explicit n_sub = 1 far past rk4's limit is stable and warns of
    the phase drift (gauss2) or the damping (radau3); rk4's rule is unchanged."""
    from flexdlcc.sub_steps import PHASE_TOL, _phase_error, choose_sub_steps
    Omega, w, m = 1 / 30, 1044.7, 30
    rk4, msg = choose_sub_steps("rk4", Omega, w, None, m)
    assert msg is None
    for scheme in ("gauss2", "radau3"):
        need, msg = choose_sub_steps(scheme, Omega, w, None, m)
        assert msg is None and need < rk4
        assert _phase_error(scheme, Omega * w / need, m * need) <= PHASE_TOL
        least = next(k for k in range(1, rk4 + 1) if _phase_error(scheme, Omega * w / k, m * k) <= PHASE_TOL)
        assert least <= need <= 1.1 * least + 1  # the search grows n_sub by 10 %, as for rk4
        ns, msg = choose_sub_steps(scheme, Omega, w, 1, m)
        assert ns == 1 and "stable but inaccurate" in msg
        assert ("drifts" if scheme == "gauss2" else "damped") in msg
    # slow modes: one sub-step suffices
    assert choose_sub_steps("gauss2", Omega, 3.0, None, m)[0] == 1


@pytest.mark.filterwarnings("ignore:.*stable but inaccurate")
def test_collocation_schemes_are_wired_everywhere():
    """gauss2 / radau3 by name through the bindings, Arm, Problem, problem files and the CLI;
    torque held or linear (as rk4); rk4 stays the default."""
    from flexdlcc import _core
    from flexdlcc.cli import _parser
    from flexdlcc.model import SCHEMES
    from flexdlcc.problem_file import parse_problem
    assert {"gauss2", "radau3"} <= set(SCHEMES)
    for scheme in ("gauss2", "radau3"):
        assert _core.DiscreteMap(scheme, 2, 0.1).linear_torque is False
        dm = _core.DiscreteMap(scheme, 2, 0.1, "linear")
        assert dm.scheme == scheme and dm.linear_torque and dm.torque_params(2) == 4
        assert repr(_core.DiscreteMap(scheme, 3, 0.1, "hold")) == f"DiscreteMap('{scheme}', n_sub=3, Omega=0.1, torque='hold')"
        for torque in ("hold", "linear"):
            p = flexdlcc.cases.paper_two_link(set_points=4, scheme=scheme, n_sub=2, torque=torque)
            assert p.scheme_used == scheme and p.n_sub_used == 2 and p.describe()["scheme"] == scheme
            T = np.full((p.torque_nodes, 2), 0.05)
            X = p.rollout(T, 0.3, 0.0)
            lin = p.linearise(X, T, 0.3, 0.0)
            assert lin.psi_p.shape == (4, p.arm.n_state, (4 if torque == "linear" else 2) + 2)
            assert lin.substep_values.shape == (4, p.arm.n_coordinates + 2)
            np.testing.assert_allclose(lin.next_states, X[1:], rtol=0, atol=1e-13)
        data = {"t_final": 1.0, "scheme": scheme, "n_sub": 3,
                "arm": {"links": [{"length": 1.0, "mass_per_length": 1.0, "EI": 50.0}] * 2},
                "motors": {"stall_torque": 5.0, "no_load_speed": 3.0}, "start": {"q": [0.0, 1.0]},
                "goal": {"q": [0.5, 1.0]}}
        pf = parse_problem(data)
        assert pf.problem.scheme_used == scheme and pf.problem.n_sub_used == 3
        args = _parser().parse_args(["case", "paper-two-link", "--scheme", scheme])
        assert args.scheme == scheme
    assert flexdlcc.cases.paper_two_link().scheme_used == "rk4"
    with pytest.raises(ValueError, match="gauss2"):
        _core.DiscreteMap("gauss3", 1, 0.1)
