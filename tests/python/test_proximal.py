"""The proximal step (SolverOptions.step = 'proximal', docs/method.md §5.4): the QP subproblem
is the LP plus 1/2 mu times a smoothed squared step. Its term must be the quadratic form it is
documented to be (convex, high frequencies penalised as 1 + (tau w)^4), its step must shrink
as the weight grows and become the LP's as the weight vanishes, and the solver must reach the
same optimum with it as with the LP step, from different starts."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import flexdlcc
from flexdlcc import Problem, _core, cases
from flexdlcc.solver import SolverOptions, initial_torques
from flexdlcc.solver.subproblem import lp_settings, takes_proximal_step, proximal_terms
from flexdlcc.solver.engines import LpSolver


def _short_paper_move(set_points: int = 10):
    """The paper arm (massless hubs, 298 rad/s pivot mode) moving 0.05 rad per joint in 1 s."""
    arm, motors = cases.paper_two_link_arm()
    return Problem(arm, motors, start=np.array([0.0, np.pi / 2]), goal=np.array([0.05, np.pi / 2 - 0.05]),
                   t_final=1.0, set_points=set_points)


def _lp_at_smooth_start(p, move=0.05):
    core, args = p.arm.core, (p.scheme_used, p.n_sub_used, p.interval)
    T0 = initial_torques(p, "smooth")
    X0 = _core.rollout(core, _core.DiscreteMap(*args), p.X_initial, T0, 0.0, 0.0)
    s = lp_settings(p, SolverOptions())
    s.Delta_T, s.Delta_m = np.full(2, move), move
    return _core.assemble_lp(core, _core.linearise(core, _core.DiscreteMap(*args), X0, T0, 0.0, 0.0), s, None), T0


def test_the_proximal_term_is_the_documented_quadratic_form():
    K, n, smoothing = 12, 2, 7.0
    lp = SimpleNamespace(n_col=2 + n * K + 5, col_T=2, col_mp=0, col_Ip=1)  # the column layout it reads
    rng = np.random.default_rng(3)
    Tk, mk = rng.normal(size=(K, n)), 0.3
    weights = (np.array([2.0, 0.5]), 4.0, 0.0)
    P, q = proximal_terms(lp, Tk, mk, 0.0, weights, smoothing)
    assert np.linalg.eigvalsh(P.toarray()).min() >= -1e-12
    x = rng.normal(size=lp.n_col)
    xk = np.zeros_like(x)
    xk[2:2 + n * K], xk[0] = Tk.ravel(), mk
    u = (x - xk)[2:2 + n * K].reshape(K, n) * np.sqrt(weights[0])
    d2 = u[2:] - 2 * u[1:-1] + u[:-2]
    expected = 0.5 * ((u ** 2).sum() + smoothing * (d2 ** 2).sum() + weights[1] * (x[0] - mk) ** 2)
    # 1/2 x' P x + q x is the form up to its constant 1/2 xk' P xk
    got = 0.5 * x @ (P @ x) + q @ x + 0.5 * xk @ (P @ xk)
    assert got == pytest.approx(expected, rel=1e-12)
    # a step alternating from node to node (the Nyquist frequency) costs 1 + 16 smoothing
    # times its mean square at the interior nodes, a constant step costs its mean square
    alt = np.zeros_like(x)
    alt[2:2 + n * K] = np.repeat((-1.0) ** np.arange(K), n)
    const = np.zeros_like(x)
    const[2:2 + n * K] = 1.0
    ratio = (alt @ (P @ alt)) / (const @ (P @ const))
    assert ratio == pytest.approx(1 + 16 * smoothing * (K - 2) / K, rel=1e-12)


def test_the_proximal_step_shrinks_with_its_weight_and_becomes_the_lp_step():
    p = _short_paper_move()
    lp, T0 = _lp_at_smooth_start(p)
    solver = LpSolver()
    lp_sol = solver.solve(lp)
    assert lp_sol.status == "optimal"
    c_T, K = lp.col_T, p.torque_nodes
    lengths, objectives = [], []
    for mu in (1e-8, 1e-4, 1e-2, 1.0, 100.0):
        P, q = proximal_terms(lp, T0, 0.0, 0.0, (mu / p.K1 ** 2, mu, 0.0), 0.0)
        sol = solver.solve(lp, P, q)
        assert sol.status == "optimal"
        lengths.append(np.linalg.norm(sol.x[c_T:c_T + 2 * K] - T0.ravel()))
        objectives.append(sol.objective)  # the LP part of the QP's objective
    # (not to zero: the smooth start's rollout breaks motor bounds that the LP holds, and the
    # step that meets them is forced whatever the weight)
    # (from mu = 1e-4 on: at 1e-8 the proximal term is below the engine's tolerances, so its
    # step is any point of the LP's optimal face, here one shorter than mu = 1e-4's)
    assert all(a >= b - 1e-9 for a, b in zip(lengths[1:], lengths[2:]))
    assert lengths[-1] < 0.5 * lengths[0]
    # the LP's objective is the best any step reaches; the nearly unweighted QP reaches it
    assert all(o >= lp_sol.objective - 1e-7 for o in objectives)
    assert objectives[0] == pytest.approx(lp_sol.objective, abs=1e-6)


def test_step_auto_is_proximal_on_flexible_arms_with_the_projection():
    flex = _short_paper_move()
    rigid = flexdlcc.solver.rigid_counterpart(flex)
    assert takes_proximal_step(flex, SolverOptions())
    assert not takes_proximal_step(rigid, SolverOptions())
    assert not takes_proximal_step(flex, SolverOptions(correction="lp"))
    assert not takes_proximal_step(flex, SolverOptions(step="lp"))
    assert takes_proximal_step(rigid, SolverOptions(step="proximal"))
    with pytest.raises(ValueError, match="step must be one of auto, lp, proximal"):
        SolverOptions(step="qp")
    with pytest.raises(ValueError, match="proximal_weight"):
        SolverOptions(proximal_weight=0.0)
    with pytest.raises(ValueError, match="proximal_time_scale"):
        SolverOptions(proximal_time_scale=-1.0)


@pytest.fixture(scope="module")
def hub_solves():
    """The paper arm with 0.01 kg m^2 hub rotors on 20 set points (a few seconds a solve)."""
    p = cases.paper_two_link(hub_inertia=0.01, set_points=20)
    return p, {(step, start): flexdlcc.solve(p, step=step, initial_torque=start, progress=False)
               for step, start in (("proximal", "auto"), ("proximal", "zero"), ("lp", "auto"))}


def test_the_proximal_step_reaches_the_lp_steps_optimum_from_two_starts(hub_solves):
    # measured: 0.597795 / 0.597791 kg (proximal from the default start / zero torque, 61 / 82
    # iterations), 0.597792 kg (LP step, 151 iterations)
    p, r = hub_solves
    for key, res in r.items():
        assert res.status == "converged" and res.verified, (key, res.message)
    ref = r[("lp", "auto")].payload_mass
    tol = SolverOptions().payload_tol
    for start in ("auto", "zero"):
        assert r[("proximal", start)].payload_mass == pytest.approx(ref, abs=2 * tol)
    h = [x for x in r[("proximal", "zero")].history if x.phase == "main"]
    assert h and all(x.proximal_weight > 0 for x in h)
    assert all(x.proximal_weight == 0 for x in r[("lp", "auto")].history)


def test_screened_rows_give_the_whole_qps_solution():
    """PiqpEngine(screen_rows=True) carries only the rows near-active at its last solution.
    Solving a sequence of QPs whose active rows change (weights from small to large, then a
    motor bound tightened so that rows inactive before become active) it returns the solution
    of the whole QP each time, from fewer rows once it has a solution to screen by."""
    from flexdlcc.solver.engines import PiqpEngine
    p = _short_paper_move()
    lp, T0 = _lp_at_smooth_start(p)
    whole, screened = PiqpEngine(), PiqpEngine(screen_rows=True)
    motor = lp.row_group == list(_core.ROW_GROUPS).index("torque_speed")
    tight = lp.with_bounds(row_lower=np.where(motor, 0.3 * lp.row_lower, lp.row_lower),
                           row_upper=np.where(motor, 0.3 * lp.row_upper, lp.row_upper))
    A = lp.A
    c_T = int(lp.col_T)
    rows = []
    for this, mu in ((lp, 1e-2), (lp, 1e-3), (lp, 1.0), (tight, 1.0), (tight, 1e-3)):
        P, q = proximal_terms(this, T0, 0.0, 0.0, (mu / p.K1 ** 2, mu, 0.0), 0.0)
        a, b = whole.solve(this, P, q), screened.solve(this, P, q)
        assert a.status == b.status == "optimal"
        # the same optimum (the states follow the torques through the light arm's fast mode,
        # so they agree to the engine's tolerance times that sensitivity), every row met
        assert b.objective == pytest.approx(a.objective, rel=1e-8, abs=1e-10)
        T_a, T_b = (s.x[c_T:c_T + T0.size] for s in (a, b))
        assert np.abs(T_a - T_b).max() <= 1e-5 * p.K1.max()
        value = A @ b.x
        assert np.all(value >= np.asarray(this.row_lower) - 1e-8) and np.all(value <= np.asarray(this.row_upper) + 1e-8)
        rows.append(screened.rows_solved)
    assert rows[0] == int(lp.n_row) and max(rows[1:]) < 0.5 * int(lp.n_row)


def test_a_first_screened_qp_starts_from_the_rows_near_active_at_the_iterate():
    """Without a last solution to screen by, PiqpEngine(screen_rows=True) given the iterate's
    columns (`reference`) carries the rows near-active there, adds those its solution breaks,
    and returns the whole QP's solution. From the smooth start (inside every motor bound) no
    motor row is near-active, and a step weighted lightly enough to reach the bounds breaks
    some: at least two rounds, and the optimum of the whole QP."""
    from flexdlcc.solver.engines import PiqpEngine
    from flexdlcc.solver.subproblem import iterate_columns
    p = _short_paper_move()
    lp, T0 = _lp_at_smooth_start(p)
    P, q = proximal_terms(lp, T0, 0.0, 0.0, (1e-3 / p.K1 ** 2, 1e-3, 0.0), 0.0)
    whole = PiqpEngine().solve(lp, P, q)
    screened = PiqpEngine(screen_rows=True)
    rounds = []
    solve_rows = screened._solve_rows

    def counted(*args, **kwargs):
        rounds.append(int(args[6].sum()))  # the rows this round carries
        return solve_rows(*args, **kwargs)

    screened._solve_rows = counted
    X0 = p.rollout(T0, 0.0, 0.0)
    x_k = iterate_columns(lp, T0, X0, 0.0, 0.0)
    first = screened.solve(lp, P, q, reference=x_k)
    assert whole.status == first.status == "optimal"
    equalities = int(np.sum(lp.row_lower == lp.row_upper))
    assert len(rounds) >= 2 and rounds[0] < int(lp.n_row) and rounds[0] >= equalities
    assert first.objective == pytest.approx(whole.objective, rel=1e-8, abs=1e-10)
    value = lp.A @ first.x
    assert np.all(value >= np.asarray(lp.row_lower) - 1e-8) and np.all(value <= np.asarray(lp.row_upper) + 1e-8)



def test_a_screening_round_starts_at_the_setting_that_solved_the_round_before(monkeypatch):
    """A screening round is the same QP with more rows: it starts at the setting that solved
    the round before (at m = 10000 the first tight setting ran its 100 iterations again in
    every round the second then solved in about 20). With the first tight setting given one
    iteration, the first round runs both tight settings and every later round the second
    only; the next QP starts at the beginning of the chain again."""
    from flexdlcc.solver.engines import PiqpEngine
    from flexdlcc.solver.subproblem import iterate_columns
    p = _short_paper_move()
    lp, T0 = _lp_at_smooth_start(p)
    P, q = proximal_terms(lp, T0, 0.0, 0.0, (1e-3 / p.K1 ** 2, 1e-3, 0.0), 0.0)
    whole = PiqpEngine().solve(lp, P, q)
    one_iteration = {**PiqpEngine.TIGHT[0], "max_iter": 1}
    monkeypatch.setattr(PiqpEngine, "TIGHT", (one_iteration, PiqpEngine.TIGHT[1]))
    monkeypatch.setattr(PiqpEngine, "CHAIN", PiqpEngine.TIGHT + PiqpEngine.CLARABEL + PiqpEngine.REDUCED
                        + PiqpEngine.ROBUST)
    screened = PiqpEngine(screen_rows=True)
    tried = []
    solve_rows = screened._solve_rows

    def recorded(*args, **kwargs):
        result = solve_rows(*args, **kwargs)
        tried.append(list(screened.settings_tried))
        return result

    screened._solve_rows = recorded
    x_k = iterate_columns(lp, T0, p.rollout(T0, 0.0, 0.0), 0.0, 0.0)
    first = screened.solve(lp, P, q, reference=x_k)
    assert first.status == "optimal" and len(tried) >= 2
    assert tried[0] == list(PiqpEngine.TIGHT) and all(t == [PiqpEngine.TIGHT[1]] for t in tried[1:])
    assert first.objective == pytest.approx(whole.objective, rel=1e-7)
    assert screened.first_setting == 0


def test_screening_ends_when_the_rows_left_out_hold_though_a_carried_row_is_missed_by_tolerance():
    """Only rows a round left out can ask for another round: the rows it carried are met to the
    setting's own tolerance, which at REDUCED_EPS_REL exceeds the screening's (at m = 3000 with
    d_max 0.05 m such a QP was solved again with the same rows four times, then whole). Here
    the engine's solve returns the whole QP's solution, and the QP has one upper bound that
    solution holds lowered by 1e-6: a row the screened solve carries, missed by 1e-6, every
    row left out met. One round, that solution."""
    from flexdlcc.solver.engines import PiqpEngine
    p = _short_paper_move()
    lp, T0 = _lp_at_smooth_start(p)
    P, q = proximal_terms(lp, T0, 0.0, 0.0, (1e-3 / p.K1 ** 2, 1e-3, 0.0), 0.0)
    whole = PiqpEngine().solve(lp, P, q)
    engine = PiqpEngine(screen_rows=True)
    engine.solve(lp, P, q)  # a last solution: the next solve carries the rows near-active at it
    value, lo, hi = lp.A @ whole.x, np.asarray(lp.row_lower), np.asarray(lp.row_upper)
    held = np.flatnonzero((lo != hi) & np.isfinite(hi) & (hi - value <= 1e-9 * (1 + np.abs(value))))
    assert held.size
    missed = lp.with_bounds(row_upper=np.where(np.arange(lp.n_row) == held[0], hi - 1e-6, hi))
    free = np.asarray(lp.col_lower) != np.asarray(lp.col_upper)
    calls = []

    def whole_solution(P_upper, c, A, lo, hi, eq, rows, col_lower, col_upper, chain=None, start=None):
        calls.append(int(rows.sum()))
        zeros = np.zeros(int((~eq & rows).sum()))
        result = SimpleNamespace(x=whole.x[free], y=np.zeros(int((eq & rows).sum())), z_u=zeros, z_l=zeros)
        return "optimal", SimpleNamespace(result=result), 1

    engine._solve_rows = whole_solution
    second = engine.solve(missed, P, q)
    assert second.status == "optimal" and len(calls) == 1 and calls[0] < int(lp.n_row)
    assert np.array_equal(second.x, whole.x)

def test_piqp_leaves_fixed_columns_out_and_solves_the_same_problem():
    """The payload inertia column is fixed (I_p not optimised); PiqpEngine moves fixed columns
    into the row bounds. Fixed at a nonzero inertia, the LP solved by PIQP and by HiGHS has the
    same objective, the column keeps its value, the rows hold, and cost + A'y vanishes on the
    free columns off their bounds (the multipliers are the whole LP's)."""
    from flexdlcc.solver.engines import PiqpEngine
    p = _short_paper_move()
    lp, _ = _lp_at_smooth_start(p)
    lo, hi = np.array(lp.col_lower), np.array(lp.col_upper)
    assert lo[lp.col_Ip] == hi[lp.col_Ip]  # fixed
    lo[lp.col_Ip] = hi[lp.col_Ip] = 1e-4  # (at 2e-3 kg m^2 the LP is infeasible within its move limits)
    lp2 = lp.with_bounds(None, None, lo, hi)
    highs = LpSolver().solve(lp2)
    for screen in (False, True):
        sol = PiqpEngine(screen_rows=screen).solve(lp2)
        assert sol.status == highs.status == "optimal"
        assert sol.objective == pytest.approx(highs.objective, abs=1e-7)
        assert sol.x[lp.col_Ip] == 1e-4
        value = lp2.A @ sol.x
        assert np.all(value >= lp2.row_lower - 1e-7) and np.all(value <= lp2.row_upper + 1e-7)
        free = (sol.x > lo + 1e-6) & (sol.x < hi - 1e-6)
        assert np.abs((lp2.cost + lp2.A.T @ sol.y)[free]).max() < 1e-6


def test_the_smoothing_weight_is_capped_where_it_would_wreck_the_qp():
    """(tau / Omega)^4 on the paper case: 1056 at m = 30 (tau = 0.19 s), capped at
    MAX_PROXIMAL_SMOOTHING from m ~ 530 on (at m = 3000 it would be 1.06e11, and PIQP fails)."""
    from flexdlcc.solver.subproblem import MAX_PROXIMAL_SMOOTHING, proximal_smoothing
    opt = SolverOptions()
    assert proximal_smoothing(cases.paper_two_link(), opt) == pytest.approx((0.19 * 30) ** 4)
    assert proximal_smoothing(cases.paper_two_link(set_points=3000), opt) == MAX_PROXIMAL_SMOOTHING
    assert proximal_smoothing(cases.paper_two_link(set_points=300), opt) == pytest.approx((0.19 * 300) ** 4)


def test_a_qp_the_engine_fails_on_is_solved_as_the_lp_and_timed_with_it():
    """The LP fallback of a failed QP reports the QP's time too (the iteration record's LP time
    hid 25 s a QP at m = 3000 before its smoothing was capped)."""
    from flexdlcc.solver.engines import QpSolution
    p = cases.paper_two_link(set_points=10)
    opt = SolverOptions()
    s = lp_settings(p, opt)
    s.Delta_T, s.Delta_m, s.Delta_I = p.K1.copy(), 0.1, 0.1
    T = initial_torques(p, "smooth")
    lin = p.linearise(p.rollout(T, 0.0, 0.0), T, 0.0, 0.0)
    lp = _core.assemble_lp(p.arm.core, lin, s, None)
    solver = LpSolver("auto")
    solver._qp = SimpleNamespace(solve=lambda lp, P, q, reference=None: QpSolution("failed", None, None, float("nan"), 5.0, 100))
    P, q = proximal_terms(lp, T, 0.0, 0.0, (np.ones(2), 1.0, 1.0), 0.0)
    sol = solver.solve(lp, P, q)
    plain = LpSolver("auto").solve(lp)
    assert sol.status == "optimal" and sol.seconds >= 5.0
    assert np.allclose(sol.x, plain.x) and sol.objective == pytest.approx(plain.objective)


def test_a_qp_out_of_reach_of_the_tight_tolerance_is_solved_reduced_and_the_next_starts_there(monkeypatch):
    """PiqpEngine falls back to REDUCED_EPS_REL when its tight settings do not solve a QP (the
    proximal QPs at m = 10000 stall above eps_rel 1e-10), and the next QP of the engine starts
    at the reduced settings. Here the tight settings get one interior-point iteration, which
    solves nothing: the QP is solved reduced, to within the reduced tolerance of the tight
    solution (an engine with the tight settings intact), and the second solve runs the
    reduced settings only, from the one that solved the first."""
    from flexdlcc.solver.engines import PiqpEngine, REDUCED_EPS_REL
    p = _short_paper_move()
    lp, T0 = _lp_at_smooth_start(p)
    P, q = proximal_terms(lp, T0, 0.0, 0.0, (1e-2 / p.K1 ** 2, 1e-2, 0.0), 0.0)
    tight = PiqpEngine().solve(lp, P, q)
    assert tight.status == "optimal"
    engine = PiqpEngine()
    assert not engine.reduced_accuracy
    monkeypatch.setattr(PiqpEngine, "TIGHT", tuple({**s, "max_iter": 1} for s in PiqpEngine.TIGHT))
    monkeypatch.setattr(PiqpEngine, "CHAIN", PiqpEngine.TIGHT + PiqpEngine.REDUCED + PiqpEngine.ROBUST)
    first = engine.solve(lp, P, q)
    assert first.status == "optimal" and engine.reduced_accuracy
    tried = engine.settings_tried
    assert [s["max_iter"] for s in tried[:2]] == [1, 1] and "eps_rel" not in tried[0] and "eps_rel" not in tried[1]
    assert tried[2]["eps_rel"] == REDUCED_EPS_REL
    assert first.objective == pytest.approx(tight.objective, rel=1e-6)
    value = lp.A @ first.x
    assert np.all(value >= lp.row_lower - 1e-8) and np.all(value <= lp.row_upper + 1e-8)
    second = engine.solve(lp, P, q)
    # the second QP starts at the (reduced) setting that solved the first
    assert second.status == "optimal" and engine.settings_tried[0] == tried[-1] and tried[-1] in PiqpEngine.REDUCED
    assert second.objective == pytest.approx(first.objective, rel=1e-9)


def test_a_qp_piqp_cannot_solve_is_solved_by_clarabel_and_the_next_starts_there(monkeypatch):
    """After the tight PIQP settings, PiqpEngine tries Clarabel at the same tolerances (the
    proximal QPs of the paper case at m = 300 that failed every PIQP setting). With the tight
    settings given one iteration, Clarabel solves the QP: the tight solution's objective, every
    row met, and multipliers for which cost + q + P x + A'y vanishes on the columns off their
    bounds (PIQP's sign convention); the next QP starts at Clarabel."""
    from flexdlcc.solver.engines import PiqpEngine, _symmetric
    p = _short_paper_move()
    lp, T0 = _lp_at_smooth_start(p)
    P, q = proximal_terms(lp, T0, 0.0, 0.0, (1e-2 / p.K1 ** 2, 1e-2, 0.0), 0.0)
    tight = PiqpEngine().solve(lp, P, q)
    monkeypatch.setattr(PiqpEngine, "TIGHT", tuple({**s, "max_iter": 1} for s in PiqpEngine.TIGHT))
    monkeypatch.setattr(PiqpEngine, "CHAIN", PiqpEngine.TIGHT + PiqpEngine.CLARABEL + PiqpEngine.REDUCED
                        + PiqpEngine.ROBUST)
    engine = PiqpEngine()
    first = engine.solve(lp, P, q)
    assert first.status == tight.status == "optimal"
    assert [s.get("engine") for s in engine.settings_tried] == [None, None, "clarabel"]
    # (the objective reported is the LP's cost . x, whose gradient is not zero at the QP's
    # optimum: it moves with x at the engines' tolerances; measured 1.1e-8 relative apart)
    assert first.objective == pytest.approx(tight.objective, rel=1e-7)
    value = lp.A @ first.x
    assert np.all(value >= lp.row_lower - 1e-8) and np.all(value <= lp.row_upper + 1e-8)
    gradient = lp.cost + q + _symmetric(P) @ first.x + lp.A.T @ first.y
    inside = (first.x > lp.col_lower + 1e-6) & (first.x < lp.col_upper - 1e-6)
    assert np.abs(gradient[inside]).max() <= 1e-6 * (1 + np.abs(lp.cost).max())
    second = engine.solve(lp, P, q)
    assert second.status == "optimal" and engine.settings_tried[0].get("engine") == "clarabel"
