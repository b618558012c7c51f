"""The projection of an LP step back onto its constraints (flexdlcc.solver.projection, docs/method.md
§5.3), and the first-order optimality of what the solver returns.

The projection is a chord iteration with the Jacobian of the step's own rollout: it must
need fewer passes the shorter the step, reach where the LP's Jacobian (the iterate's) does
not, and for a short step land on the LP's predicted final state to 1e-9 with the payload
the LP chose. A converged result must be a KKT point of the discretised problem to within
payload_tol: the LP about it gains nothing worth having at any move limit.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.sparse as sp

import flexdlcc
from flexdlcc import Arm, Link, Motor, Problem, _core, cases
from flexdlcc.solver import SolverOptions, initial_torques
from flexdlcc.solver.merit import Merit
from flexdlcc.solver.subproblem import lp_settings
from flexdlcc.solver.scales import payload_scale
from flexdlcc.solver.corrections import project
from flexdlcc.solver.engines import LpSolver
from flexdlcc.solver import projection


def _short_paper_move():
    """The paper arm (massless hubs, 298 rad/s pivot mode) moving 0.05 rad per joint in 1 s."""
    arm, motors = cases.paper_two_link_arm()
    return Problem(arm, motors, start=np.array([0.0, np.pi / 2]), goal=np.array([0.05, np.pi / 2 - 0.05]),
                   t_final=1.0, set_points=10)


def _lp_step(p, move, jacobian="step"):
    opt = SolverOptions()
    core, args = p.arm.core, (p.scheme_used, p.n_sub_used, p.interval)
    T0 = initial_torques(p, "smooth")
    X0 = _core.rollout(core, _core.DiscreteMap(*args), p.X_initial, T0, 0.0, 0.0)
    s = lp_settings(p, opt)
    s.Delta_T, s.Delta_m = np.full(2, move), move
    lp = _core.assemble_lp(core, _core.linearise(core, _core.DiscreteMap(*args), X0, T0, 0.0, 0.0), s, None)
    sol = LpSolver().solve(lp)
    assert sol.status == "optimal"
    x = sol.x
    T = lp.torques(x)
    mp = lp.payload(x)[0]
    X = _core.rollout(core, _core.DiscreteMap(*args), p.X_initial, T, mp, 0.0)
    ev = Merit(p, opt)
    predicted = lp.predicted_final_state(x)
    if jacobian == "iterate":  # the chord with the LP's own Jacobian, about the iterate
        chord = projection.project_step
        projection.project_step = lambda *a, **k: chord(*a, **{**k, "linearise": lambda: lp})
    try:
        proj = project(p, opt, None, s, lp, x, (T0, X0, 0.0, 0.0), (p.K1, payload_scale(p)), ev)
    finally:
        if jacobian == "iterate":
            projection.project_step = chord
    miss = lambda X_: float(np.abs((X_[-1] - predicted) / ev.scale).max())  # noqa: E731
    return mp, miss(X), proj, (miss(proj.X) if proj is not None else None), ev


@pytest.fixture(scope="module")
def steps():
    p = _short_paper_move()
    return p, {move: _lp_step(p, move) for move in (3e-3, 1e-3, 3e-4)}


def test_the_unprojected_step_misses_its_final_state_quadratically(steps):
    _, st = steps
    # The fast mode's phase makes the end state curved in the torques: the miss grows as the
    # square of the step (x 100 for x 10), far beyond the final-state slack unit.
    assert 50 < st[3e-3][1] / st[3e-4][1] < 200
    assert st[1e-3][1] > 0.1


def test_projection_needs_fewer_passes_for_shorter_steps(steps):
    _, st = steps
    # measured: 3e-4 converges in 3 passes, 1e-3 in 5; 3e-3 is at 8e-9 of its miss after 6
    assert st[3e-4][2].converged and st[1e-3][2].converged
    assert st[3e-4][2].passes < st[1e-3][2].passes
    assert st[3e-3][3] / st[3e-3][1] < 1e-7


def test_the_steps_own_jacobian_projects_what_the_iterates_does_not(steps):
    p, st = steps
    # measured at 1e-3: the iterate's Jacobian leaves 6.1e-7 of the miss after its 6 passes,
    # the step's converges (to 1e-9) in 5; at 3e-3: 1.2e-5 against 8e-9
    for move in (1e-3, 3e-3):
        _, miss0, proj, miss, _ = _lp_step(p, move, jacobian="iterate")
        assert not proj.converged
        assert miss / miss0 > 100 * st[move][3] / st[move][1]


def test_a_short_step_lands_on_the_lp_prediction_with_the_lp_payload(steps):
    p, st = steps
    mp, _, proj, miss, ev = st[3e-4]
    assert proj.converged and proj.passes <= 6
    assert miss <= 1e-8
    assert proj.mp == pytest.approx(mp, abs=1e-15)  # the payload is the LP's decision
    assert ev.path_violation(proj.X, proj.T, proj.mp, 0.0) <= 1e-9


def test_an_arc_of_broken_rows_is_projected_inside_its_bounds():
    """A step that breaks an arc of rows (as a rollout breaks consecutive sub-step rows of the
    tip polygon): two torques u, the final state u1 + u1^2 on the LP's prediction 0.1, and
    eight rows u2 + a_i u1^2 <= 0 (a_i from 1 to 1.2), all active in the LP about u = 0 at
    the step u = (0.1, 0). Held at their bounds as equalities the rows ask more than two
    torques can give; inside them, the correction is the least that meets the worst row."""
    a = np.linspace(1.0, 1.2, 8)
    tip = list(_core.ROW_GROUPS).index("tip_deflection")

    def rows(u, derivatives):  # the rows about u: linearised, or their values only
        g = u[1] + a * u[0] ** 2
        A = np.c_[2 * a * u[0], np.ones_like(a)] if derivatives else np.zeros((len(a), 2))
        return SimpleNamespace(A=sp.csr_matrix(A), row_lower=np.full(len(a), -np.inf), row_upper=A @ u - g,
                               final_state=sp.csr_matrix([[1 + 2 * u[0], 0.0]]),
                               row_group=np.full(len(a), tip), col_X=-1)

    lp = rows(np.zeros(2), True)
    lp.predicted_final_state = lambda v: np.array([v[0]])
    last = {}

    def evaluate(v):
        last["u"] = v.copy()
        return (v, np.array([[0.0], [v[0] + v[0] ** 2]]), 0.0, 0.0), rows(v, False)

    proj = projection.project_step(lp, np.array([0.1, 0.0]), np.zeros(2), variable_scale=np.ones(2),
                                   step_scale=np.ones(2), state_scale=np.ones(1), evaluate=evaluate,
                                   linearise=lambda: rows(last["u"], True), max_passes=6, n_states=0)
    assert proj is not None and proj.converged
    u1, u2 = proj.T
    assert u1 + u1 ** 2 == pytest.approx(0.1, abs=1e-9)
    assert np.all(u2 + a * u1 ** 2 <= 1e-9)
    assert u2 == pytest.approx(-1.2 * u1 ** 2, abs=1e-7)  # on the worst row, no further


def test_correction_option_is_validated():
    with pytest.raises(ValueError, match="correction must be one of projection, lp, none"):
        SolverOptions(correction="newton")
    with pytest.raises(ValueError, match="projection_passes"):
        SolverOptions(projection_passes=0)
    assert SolverOptions().max_iterations == 2000 and SolverOptions(correction="lp").max_iterations == 400


def test_the_result_is_first_order_optimal():
    """A light one-link arm (its 1-mode frequency ~30 rad/s rings at every torque step): the
    converged result, linearised again, admits no LP step within the full move limits that
    gains more than payload_tol."""
    arm = Arm([Link(1.0, 1.0, 30.0, modes=1)], tip_mass=0.1)
    p = Problem(arm, [Motor(4.0, 20.0)], start=[0.0], goal=[1.0], t_final=1.0, set_points=10)
    r = flexdlcc.solve(p, progress=False)
    assert r.converged and r.verified, r.message
    opt = SolverOptions()
    core, args = p.arm.core, (p.scheme_used, p.n_sub_used, p.interval)
    lin = _core.linearise(core, _core.DiscreteMap(*args), r.states, r.torques, r.payload_mass, r.payload_inertia)
    s = lp_settings(p, opt)
    s.Delta_T, s.Delta_m = p.K1, payload_scale(p)
    lp = _core.assemble_lp(core, lin, s, None)
    sol = LpSolver().solve(lp)
    merit = Merit(p, opt).merit(r.states, r.torques, r.payload_mass, r.payload_inertia)[0]
    assert sol.status == "optimal"
    assert -sol.objective - merit <= opt.payload_tol


@pytest.mark.parametrize("form", ["sparse", "condensed"])
def test_rows_about_the_rollout_values_are_the_rows_about_a_linearisation(form):
    """The projection evaluates its rows about `rollout_values` (no derivatives): every row but
    the dynamics must then have the value, at the rollout, that the LP assembled about a full
    linearisation there gives it (motor bounds at the sub-steps, the tip polygon, final state)."""
    p = cases.paper_two_link(d_max=0.05, set_points=8)
    core, args = p.arm.core, (p.scheme_used, p.n_sub_used, p.interval)
    T = initial_torques(p, "smooth") + 0.01
    X = _core.rollout(core, _core.DiscreteMap(*args), p.X_initial, T, 0.05, 0.0)
    X_v, values = _core.rollout_values(core, _core.DiscreteMap(*args), p.X_initial, T, 0.05, 0.0)
    assert not values.has_jacobians
    np.testing.assert_array_equal(X_v, X)
    s = lp_settings(p, SolverOptions(form=form))
    s.Delta_T, s.Delta_m, s.Delta_I = np.ones(2), 0.1, 0.1
    lin = _core.linearise(core, _core.DiscreteMap(*args), X, T, 0.05, 0.0)
    lps = [_core.assemble_lp(core, L, s, L.transition() if form == "condensed" else None) for L in (lin, values)]
    x = np.zeros(lps[0].n_col)
    x[lps[0].col_T:lps[0].col_T + T.size] = T.ravel()
    x[lps[0].col_mp] = 0.05
    if lps[0].col_X >= 0:
        x[lps[0].col_X:lps[0].col_X + X[1:].size] = X[1:].ravel()

    def slack(lp):  # row value minus its (finite) bound: the nonlinear constraint's slack
        A = lp.A
        return A @ x - np.where(np.isfinite(lp.row_lower), lp.row_lower, lp.row_upper)

    rows = np.asarray(lps[0].row_group) != list(_core.ROW_GROUPS).index("dynamics")
    assert lps[0].n_row == lps[1].n_row and rows.sum() > 1000
    np.testing.assert_allclose(slack(lps[1])[rows], slack(lps[0])[rows], rtol=0, atol=1e-12)


def test_min_norm_is_the_weighted_least_norm_solution_for_every_right_hand_side():
    # one factorisation serves every pass that holds the same rows: each b must give
    # W^-1 E' (E W^-1 E')^-1 b, the closed form of min 1/2 |v|_W^2 s.t. E v = b
    rng = np.random.default_rng(3)
    weight = rng.uniform(0.5, 2.0, 12)
    E = sp.random(5, 12, density=0.6, random_state=4, format="csr") + sp.eye(5, 12, format="csr")
    solve = projection._MinNorm(weight, E)
    Ed = E.toarray()
    for _ in range(3):
        b = rng.normal(size=5)
        closed = (Ed.T / weight[:, None]) @ np.linalg.solve((Ed / weight) @ Ed.T, b)
        np.testing.assert_allclose(solve(b), closed, rtol=1e-9, atol=1e-12)
    # a column with no weight and in no row leaves the KKT matrix singular: NaN, not a crash
    weight[0] = 0.0
    E_free = E.tolil()
    E_free[:, 0] = 0.0
    assert np.isnan(projection._MinNorm(weight, E_free.tocsr())(np.ones(5))).all()


def test_the_correction_qp_in_the_torques_alone_is_the_one_over_torques_and_states(steps, monkeypatch):
    """The inequality correction solved in the torques (states eliminated through the
    linearised dynamics, dense) and over torques and states (sparse) is one QP: the same
    correction, states included, and it meets the rows it may reach (each QP's own solution,
    before the closing KKT solve that would make either exact)."""
    p, st = steps
    opt = SolverOptions()
    core, args = p.arm.core, (p.scheme_used, p.n_sub_used, p.interval)
    T0 = initial_torques(p, "smooth")
    X0 = _core.rollout(core, _core.DiscreteMap(*args), p.X_initial, T0, 0.0, 0.0)
    s = lp_settings(p, opt)
    s.Delta_T, s.Delta_m = np.full(2, 1e-3), 1e-3
    lp = _core.assemble_lp(core, _core.linearise(core, _core.DiscreteMap(*args), X0, T0, 0.0, 0.0), s, None)
    assert lp.col_X >= 0  # the sparse form: states are columns
    x = LpSolver().solve(lp).x
    rows = projection._Rows.of(lp, x)
    n, K, ns, m = p.arm.n_links, p.torque_nodes, p.arm.n_state, p.set_points
    weight_all = np.zeros(lp.n_col)
    weight_all[lp.col_T:lp.col_T + n * K] = 1.0 / np.tile(p.K1, K) ** 2
    states = np.zeros(lp.n_col, dtype=bool)
    states[lp.col_X:lp.col_X + ns * m] = True
    cols = np.flatnonzero((weight_all > 0) | states)
    ev = Merit(p, opt)
    # rows pushed past their bounds and a final-state miss, as a rollout leaves them
    c = rows.value + np.where(rows.active, 1e-4 * (1 + np.abs(rows.value)), 0.0)
    final_error = np.linspace(-1e-3, 1e-3, 2 * (p.arm.n_coordinates))
    corrections = {}
    monkeypatch.setattr(projection, "_polished", lambda v, *args: v)
    for name, entries in (("dense", projection.DENSE_CORRECTION_WORK), ("sparse", 0)):
        monkeypatch.setattr(projection, "DENSE_CORRECTION_WORK", entries)
        chord = projection._Chord(lp, cols, rows.dyn, ev.scale, weight_all[cols])
        corrections[name] = chord.inequality_correction(projection.PiqpEngine(), rows, c, final_error)
        assert (chord._S is not None) == (name == "dense")
    v, w = corrections["dense"], corrections["sparse"]
    assert v is not None and w is not None
    assert np.abs(v - w).max() <= 1e-5 * np.abs(w).max()
    A = lp.A.tocsr()[:, cols]
    assert np.abs(A[rows.dyn] @ v).max() <= 1e-9 * np.abs(v).max()  # the states follow the dynamics
    value = c + A @ v
    assert np.all(value[rows.active] <= rows.hi[rows.active] + 1e-7 * (1 + np.abs(value[rows.active])))
    assert np.all(value[rows.active] >= rows.lo[rows.active] - 1e-7 * (1 + np.abs(value[rows.active])))
