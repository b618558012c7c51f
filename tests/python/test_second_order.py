"""Second-order information for an SQP step: multiple shooting (`shoot`), the Hessian of the
Lagrangian's dynamics part (`lagrangian_hessian`), the rows' curvature map (`curvature` of
`assemble_lp`), and the PIQP engine's multipliers.

The Hessian is checked against second differences of values only (no Jacobian involved), and
the second-order model of sum_j W_j . G_j against the nonlinear map: its error must shrink as
the cube of the step.
"""
from __future__ import annotations

import numpy as np
import pytest

from flexdlcc import _core, cases
from flexdlcc.solver import SolverOptions, initial_torques
from flexdlcc.solver.subproblem import lp_settings
from flexdlcc.solver.engines import PiqpEngine
from flexdlcc.problem import Problem

# h w_max <= 0.8 for rk4 and euler on the paper arm (w_max ~ 300 rad/s) over 0.2 s
SCHEMES = [("rk4", 20), ("trapezoid", 4), ("euler", 100)]
# Second-difference steps along a unit direction: small enough for the fast mode's
# derivatives (rk4, euler), large enough for the 1e-12 noise of the trapezoid's Newton solves.
DIFF_STEP = {"rk4": 5e-4, "trapezoid": 2e-3, "euler": 5e-4}


def _problem(scheme: str, n_sub: int, m: int = 4, d_max: float | None = None):
    """The paper arm over 0.2 s (m = 4 intervals), moving by 0.02 rad per joint (within its
    motors: peak smooth-start torque 0.3 N m)."""
    arm, motors = cases.paper_two_link_arm()
    return Problem(arm, motors, start=np.array([0.0, np.pi / 2]), goal=np.array([0.02, np.pi / 2 - 0.02]),
                   t_final=0.2, set_points=m, scheme=scheme, n_sub=n_sub, d_max=d_max)


def _iterate(p, seed: int = 0, noise: float = 1.0):
    """A multiple-shooting iterate: the smooth start's torques (perturbed) and rollout with node
    states perturbed (so the defects are not zero), and a payload."""
    rng = np.random.default_rng(seed)
    T = initial_torques(p, "smooth") + 0.01 * noise * rng.standard_normal((p.torque_nodes, p.arm.n_links))
    mp = 0.05
    Xs = _core.rollout(p.arm.core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), p.X_initial, T, mp, 0.0)
    scale = np.array([1, 1, 1e-3, 1e-3, 1, 1, 1e-2, 1e-2])
    Xs[1:] += 1e-3 * noise * scale * rng.standard_normal(Xs[1:].shape)
    return Xs, T, mp


def _values(p, Xs, T, mp):
    """G_j = [F_j, interior sub-step [z, thetadot]] per interval, (m, 2n1 + w S)."""
    F, sub = _core.bench.shoot(p.arm.core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), Xs, T, mp, 0.0)
    return np.hstack([F, sub])


@pytest.mark.parametrize("scheme,n_sub", SCHEMES)
def test_shoot_from_a_rollout_ends_on_its_next_nodes(scheme, n_sub):
    p = _problem(scheme, n_sub)
    core = p.arm.core
    T = initial_torques(p, "smooth")
    Xs = _core.rollout(core, _core.DiscreteMap(p.scheme_used, n_sub, p.interval), p.X_initial, T, 0.1, 0.0)
    F, sub = _core.bench.shoot(core, _core.DiscreteMap(p.scheme_used, n_sub, p.interval), Xs, T, 0.1, 0.0)
    assert np.abs(F - Xs[1:]).max() <= 1e-12 * max(1.0, np.abs(Xs).max())
    # The interior sub-steps are those of a rollout with one sub-step per interval of Omega/n_sub.
    if p.linear_torque:
        lam = np.arange(n_sub) / n_sub
        Tf = ((1 - lam)[None, :, None] * T[:-1, None, :] + lam[None, :, None] * T[1:, None, :]).reshape(-1, 2)
        Tf = np.vstack([Tf, T[-1:]])
    else:
        Tf = np.repeat(T, n_sub, axis=0)
    fine = _core.rollout(core, _core.DiscreteMap(p.scheme_used, 1, p.interval / n_sub), p.X_initial, Tf, 0.1, 0.0)
    w = p.arm.n_coordinates + p.arm.n_links
    inner = fine[:-1].reshape(p.set_points, n_sub, -1)[:, 1:, :w].reshape(p.set_points, -1)
    assert np.abs(sub - inner).max() <= 1e-9 * max(1.0, np.abs(inner).max())


def _random_weights(p, rng):
    ns, w, S = p.arm.n_state, p.arm.n_coordinates + p.arm.n_links, p.n_sub_used - 1
    return rng.standard_normal((p.set_points, ns + w * S))


def _steps(p, mp):
    ns = p.arm.n_state
    nT = p.arm.n_links * (2 if p.linear_torque else 1)
    typ = np.concatenate([np.array([1, 1, 1e-3, 1e-3, 1, 1, 1e-2, 1e-2])[:ns], np.full(nT, 0.1), [max(mp, 0.1), 1.0]])
    return 1e-5 * typ


@pytest.mark.parametrize("scheme,n_sub", SCHEMES)
def test_lagrangian_hessian_matches_second_differences_of_the_values(scheme, n_sub):
    p = _problem(scheme, n_sub)
    core = p.arm.core
    rng = np.random.default_rng(1)
    Xs, T, mp = _iterate(p)
    W = _random_weights(p, rng)
    H = _core.bench.lagrangian_hessian(core, _core.DiscreteMap(p.scheme_used, n_sub, p.interval), Xs, T, mp, 0.0, W, _steps(p, mp))
    ns, n = p.arm.n_state, p.arm.n_links
    nT = H.shape[1] - ns - 2
    assert H.shape == (p.set_points, ns + nT + 2, ns + nT + 2)
    assert np.allclose(H, np.transpose(H, (0, 2, 1)))
    # One direction per interval (states, torques, payload), the payload shared: the value
    # phi(w) = sum_j W_j . G_j(w) along it, by second differences of values alone.
    dX = rng.standard_normal(Xs.shape) * np.array([1, 1, 1e-3, 1e-3, 1, 1, 1e-2, 1e-2])
    dT = rng.standard_normal(T.shape) * 0.1
    dm = 0.02
    phi = lambda t: float((W * _values(p, Xs + t * dX, T + t * dT, mp + t * dm)).sum())  # noqa: E731
    diff2 = lambda h: (phi(h) - 2 * phi(0) + phi(-h)) / h ** 2  # noqa: E731
    h = DIFF_STEP[scheme]
    second = (4 * diff2(h) - diff2(2 * h)) / 3  # Richardson: O(h^4)
    # the same from the blocks: d_j = [dX(j), dT part, dm, 0]
    if p.linear_torque:
        dp = np.hstack([dT[:-1], dT[1:]])
    else:
        dp = dT
    d = np.hstack([dX[:-1], dp, np.full((p.set_points, 1), dm), np.zeros((p.set_points, 1))])
    model = float(np.einsum("mi,mij,mj->", d, H, d))
    assert model == pytest.approx(second, rel=1e-4, abs=1e-8 * np.abs(W).sum())


def test_second_order_model_error_is_third_order_in_the_step():
    """phi(w + t d) against phi(w) + t phi'(w) d + t^2/2 d' H d, with phi' from the exact
    Jacobians of `linearise` (the map part of G) and H from `lagrangian_hessian`: the error of
    the first-order model falls as t^2, that of the second-order one as t^3 (and is
    smaller at the smallest step: 0.12 of it, measured)."""
    p = _problem("rk4", 20)
    core = p.arm.core
    rng = np.random.default_rng(2)
    Xs, T, mp = _iterate(p)
    ns = p.arm.n_state
    W = np.zeros((p.set_points, ns + (p.arm.n_coordinates + p.arm.n_links) * (p.n_sub_used - 1)))
    W[:, :ns] = rng.standard_normal((p.set_points, ns))  # the map part: its Jacobian is exposed
    H = _core.bench.lagrangian_hessian(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), Xs, T, mp, 0.0, W, _steps(p, mp))
    lin = _core.linearise(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), Xs, T, mp, 0.0)
    dX = rng.standard_normal(Xs.shape) * np.array([1, 1, 1e-3, 1e-3, 1, 1, 1e-2, 1e-2])
    dT = rng.standard_normal(T.shape) * 0.1
    dm = 0.02
    d = np.hstack([dX[:-1], dT, np.full((p.set_points, 1), dm), np.zeros((p.set_points, 1))])
    J = np.concatenate([lin.psi_x, lin.psi_p], axis=2)  # (m, ns, ns + np)
    slope = float(np.einsum("mi,mij,mj->", W[:, :ns], J, d))
    curvature = float(np.einsum("mi,mij,mj->", d, H, d))
    phi = lambda t: float((W[:, :ns] * _values(p, Xs + t * dX, T + t * dT, mp + t * dm)[:, :ns]).sum())  # noqa: E731
    phi0 = phi(0.0)
    first, second = [], []
    ts = [0.01, 0.005, 0.0025, 0.00125]
    for t in ts:
        v = phi(t)
        first.append(abs(v - phi0 - t * slope))
        second.append(abs(v - phi0 - t * slope - 0.5 * t * t * curvature))
    orders_first = np.log2(np.array(first[:-1]) / np.array(first[1:]))
    orders_second = np.log2(np.array(second[:-1]) / np.array(second[1:]))
    # measured: first 2.38, 2.27, 2.17 (towards 2), second 2.90, 2.98, 2.99
    assert orders_first[-1] == pytest.approx(2, abs=0.3), orders_first
    assert np.all(np.abs(orders_second - 3) < 0.2), orders_second
    assert second[-1] < 0.25 * first[-1]  # measured 0.12


def _lp(p, Xs, T, mp, elastic: bool = False):
    core = p.arm.core
    s = lp_settings(p, SolverOptions())
    s.elastic = elastic
    s.form = _core.LpForm.sparse
    s.Delta_T = p.K1.copy()
    s.Delta_m = 0.05
    s.Delta_I = 0.05
    lin = _core.linearise(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), Xs, T, mp, 0.0)
    return _core.assemble_lp(core, lin, s, None)


def _column_vector(lp, Xs, T, mp):
    x = np.zeros(lp.n_col)
    x[lp.col_mp] = mp
    x[lp.col_T:lp.col_T + T.size] = T.ravel()
    x[lp.col_X:lp.col_X + Xs[1:].size] = Xs[1:].ravel()
    return x


@pytest.mark.parametrize("d_max", [None, 0.05])
def test_curvature_map_names_the_values_each_row_depends_on(d_max):
    """Dynamics rows X(j+1) - F_j(X(j), p) = 0 carry -1 on F_j; sub-step rows carry their
    coefficients on the sub-step values: at the iterate, each row's activity is its curvature
    part C G(w) plus its linear part."""
    p = _problem("rk4", 20, d_max=d_max)
    Xs, T, mp = _iterate(p)
    lp = _lp(p, Xs, T, mp)
    C = lp.curvature.tocsr()
    A = lp.A.tocsr()
    G = _values(p, Xs, T, mp).ravel()
    cg = C @ G
    x = _column_vector(lp, Xs, T, mp)
    activity = A @ x
    groups = np.asarray(lp.row_group)
    names = list(_core.ROW_GROUPS)
    dyn = np.flatnonzero(groups == names.index("dynamics"))
    ns, m = p.arm.n_state, p.set_points
    assert dyn.size == ns * m and np.all(np.diff(C.indptr)[dyn] == 1)
    # row (j, r): activity - rhs = X(j+1)_r - F_j,r  (the defect; for j = 0 X(1) sits in the rhs)
    defect_rows = activity[dyn] - lp.row_lower[dyn]
    assert np.allclose(defect_rows - Xs[1:].ravel(), cg[dyn], atol=1e-10)
    # grid-point motor rows and final rows: linear in the columns, no curvature entries
    nonlinear = np.diff(C.indptr) > 0
    assert not np.any(nonlinear[np.isin(groups, [names.index(g) for g in names if g.startswith("final")])])
    # sub-step motor rows lo <= K2 qdot_s(w) + T_a(j) <= K1, linearised about w: at the
    # iterate the activity is K2 qdot_s(w) + T_a(j) - c0 with c0 = K1 - upper bound, and the
    # curvature part is K2 qdot_s(w) at the right interval, sub-step and joint
    motor = np.flatnonzero((groups == names.index("torque_speed")) & nonlinear)
    assert motor.size > 0
    idx = C.indices[C.indptr[motor]]                # one value per motor row: qdot_a at (j, q)
    n_values = C.shape[1] // m
    n1, w = p.arm.n_coordinates, p.arm.n_coordinates + p.arm.n_links
    j = idx // n_values
    a = (idx - n_values * j - ns) % w - n1
    assert np.all((a >= 0) & (a < p.arm.n_links))
    assert np.allclose(C.data[C.indptr[motor]], p.K2[a])
    c0 = p.K1[a] - lp.row_upper[motor]
    assert np.allclose(cg[motor], activity[motor] - T[j, a] + c0, atol=1e-10)
    if d_max is not None:
        tip = np.flatnonzero((groups == names.index("tip_deflection")) & nonlinear)
        assert tip.size > 0


def test_piqp_multipliers_satisfy_stationarity_of_the_lp():
    """cost + A' y = 0 on the columns off their bounds: the sign convention the Hessian's
    weights W = C' y rely on."""
    p = _problem("rk4", 20)
    Xs, T, mp = _iterate(p)
    lp = _lp(p, Xs, T, mp, elastic=True)  # the start rings: its sub-step motor rows are infeasible
    sol = PiqpEngine().solve(lp)
    assert sol.status == "optimal"
    A = lp.A
    g = lp.cost + A.T @ sol.y
    free = (sol.x > lp.col_lower + 1e-6) & (sol.x < lp.col_upper - 1e-6)
    assert free.sum() > p.arm.n_state * p.set_points
    assert np.abs(g[free]).max() < 1e-6
