"""The solver object: the stage plan, the trust region, the recovery policy, Status and events
(flexdlcc.solver), through its public classes."""
import dataclasses
import json
import math
import types

import numpy as np
import pytest

import flexdlcc
from flexdlcc.cases import paper_two_link, paper_two_link_path
from flexdlcc.solver import (EVENT_KINDS, Event, GridSolver, Solver, SolverOptions, Stage, Status, TrustRegion,
                             plan_stages)
from flexdlcc.solver.subproblem import halving_weight, iterate_columns, proximal_cost, proximal_terms
from flexdlcc.solver.recovery import ELASTIC_SHRINK, MAX_ELASTIC_SHRINKS, MAX_WIDENINGS, WIDEN, Recovery
from flexdlcc.status import is_outcome, render_message
from flexdlcc.solver.trust_region import (MIN_PROXIMAL_WEIGHT, PROXIMAL_DECREASE, PROXIMAL_FAST_DECREASE,
                                          PROXIMAL_INCREASE)

from test_ilp import T_F, THETA_F, J_ARM, L, rigid_problem


# -- the stage plan ------------------------------------------------------------------------

def test_default_plan_of_the_paper_case_is_the_problem_alone():
    """With the proximal step and the projection no continuation is needed: one stage, the
    problem itself, labelled 'main'."""
    p = paper_two_link()
    stages = Solver(p).stages
    assert stages == [Stage(30, final=True)]
    assert stages[0].problem(p) is p and stages[0].label(0, 1, p) == "main"


def test_baseline_plan_has_penalty_and_tolerance_stages_before_the_problem():
    """The 'lp' correction on the light-hubbed paper arm: penalties 0.1 and 1 first, then the
    final tolerances x100 and x10, then the problem; each stage's problem carries its change."""
    p = paper_two_link()
    stages = plan_stages(p, SolverOptions(correction="lp"))
    assert [s.rho for s in stages] == [0.1, 1.0, None, None, None]
    assert [s.final for s in stages] == [False] * 4 + [True]
    base = np.array(p.final_tolerance.as_tuple())
    for s, f in zip(stages[2:4], (100.0, 10.0)):
        assert np.allclose(s.final_tolerance.as_tuple(), f * base)
        assert np.allclose(s.problem(p).final_tolerance.as_tuple(), f * base)
    assert stages[0].label(0, 5, p) == "stage 1/5 (rho 0.1)"
    assert stages[2].label(2, 5, p) == "stage 3/5 (final tolerances x100)"
    # a heavy-hubbed arm gets no penalty stages, a rigid one no continuation at all
    assert [s.rho for s in plan_stages(paper_two_link(hub_inertia=0.01), SolverOptions(correction="lp"))] == [None] * 3
    assert plan_stages(rigid_problem(4.0, 3.0, 20), SolverOptions(correction="lp")) == [Stage(20, final=True)]


def test_plan_of_a_tip_bound_loosens_it_first_on_light_hubs():
    """A tip bound on the light-hubbed paper arm: first the feasibility check (the problem at
    0 kg on its own grid), then solved without the bound, then at 1.4 d_max, then the problem;
    a heavy-hubbed arm, a given path or no d_max get no tip stages; the option sets them (inf:
    no bound) or removes them, and refuses factors below 1."""
    p = paper_two_link(d_max=0.05)
    check, *stages = plan_stages(p, SolverOptions())
    assert check == Stage(30, feasibility=True) and not check.grid_only
    assert check.problem(p).payload_max == 0.0 and check.problem(p).d_max == 0.05
    assert check.label(0, 4, p) == "stage 1/4 (d_max 0.05 m at 0 kg, from rest)"
    assert [s.d_max for s in stages] == [math.inf, pytest.approx(0.07), None] and stages[-1].final
    assert stages[0].problem(p).d_max is None and stages[1].problem(p).d_max == pytest.approx(0.07)
    assert stages[0].label(1, 4, p) == "stage 2/4 (no tip bound)"
    assert stages[1].label(2, 4, p) == "stage 3/4 (d_max 0.07 m)"
    assert not stages[0].grid_only
    assert plan_stages(paper_two_link(d_max=0.05, hub_inertia=0.01), SolverOptions()) == [Stage(30, final=True)]
    assert plan_stages(paper_two_link_path(d_max=0.05), SolverOptions()) == [Stage(30, final=True)]
    assert plan_stages(paper_two_link(), SolverOptions()) == [Stage(30, final=True)]
    assert plan_stages(p, SolverOptions(tip_continuation=())) == [Stage(30, final=True)]
    assert [s.d_max for s in plan_stages(p, SolverOptions(tip_continuation=[2.0, 1.0]))] == [None, pytest.approx(0.1), None]
    for bad, match in (([0.5], "tip_continuation entries must be >= 1"), (2.0, "must be a list"),
                       ([math.nan], r"tip_continuation\[0\]")):
        with pytest.raises(ValueError, match=match):
            SolverOptions(tip_continuation=bad)


def test_plan_on_a_fine_grid_goes_through_the_coarse_ones():
    """m = 3000 on the paper arm: the automatic mesh solves on 30 and 300 set points first;
    an explicit mesh replaces it, and mesh=[] removes it."""
    p = paper_two_link(set_points=3000)
    assert [(s.set_points, s.final) for s in plan_stages(p, SolverOptions())] == [(30, False), (300, False),
                                                                                   (3000, True)]
    assert [s.set_points for s in plan_stages(p, SolverOptions(mesh=[100]))] == [100, 3000]
    assert plan_stages(p, SolverOptions(mesh=[])) == [Stage(3000, final=True)]
    coarse = plan_stages(p, SolverOptions())[0]
    assert coarse.problem(p).set_points == 30 and coarse.label(0, 3, p) == "stage 1/3 (30 set points)"
    # a guess on the problem's own grid: no automatic coarse grids (an explicit mesh stays)
    guess = np.zeros((p.torque_nodes, 2))
    assert plan_stages(p, SolverOptions(initial_torque=guess)) == [Stage(3000, final=True)]
    assert [s.set_points for s in plan_stages(p, SolverOptions(initial_torque=guess, mesh=[300]))] == [300, 3000]


def test_an_initial_torque_array_on_a_fine_grid_is_the_first_iterate():
    """m = 300 with the automatic mesh: an array of the problem's shape is taken as it is (it
    was refused for not having the 30-point stage's shape)."""
    p = paper_two_link(set_points=300)
    T0 = flexdlcc.solver.initial_torques(p, "smooth")
    r = flexdlcc.solve(p, initial_torque=T0, max_iterations=1, verify=False, progress=False)
    assert r.history[0].phase == "main" and r.torques.shape == T0.shape


def test_plan_of_a_given_path_tightens_its_tolerance_first():
    """path_continuation: the path tolerances above the problem's, loosest first, on the first
    grid; the one not above eps_path is dropped."""
    p = paper_two_link_path()
    stages = plan_stages(p, SolverOptions(path_continuation=(0.1, 0.01, p.eps_path)))
    assert [s.eps_path for s in stages] == [0.1, 0.01, None]
    assert stages[1].problem(p).eps_path == 0.01
    assert stages[0].label(0, 3, p) == "stage 1/3 (path tolerance 0.1 rad)"


def test_plan_of_a_mode_continuation_solves_coarser_models_of_the_arm_first():
    """mode_continuation (1, 2) on the paper arm with 3 modes: stages on 1 and 2 modes per link,
    then the problem; a rigid link stays rigid; entries not below the arm's modes are refused
    before any work, naming the field and the range."""
    p = paper_two_link(modes=3)
    stages = plan_stages(p, SolverOptions(mode_continuation=[1, 2]))
    assert [(s.modes, s.final) for s in stages] == [(1, False), (2, False), (None, True)]
    coarse = stages[0].problem(p)
    assert [l.modes for l in coarse.arm.links] == [1, 1] and coarse.arm.n_state == 8
    assert coarse.set_points == p.set_points and np.array_equal(coarse.q_goal, p.q_goal) and coarse.d_max == p.d_max
    assert coarse.n_sub_used < p.n_sub_used  # the coarse model's top frequency is lower
    assert stages[1].label(1, 3, p) == "stage 2/3 (2 modes per link)"
    assert Solver(p, SolverOptions(mode_continuation=[1])).solve is not None
    mixed = p.replace(arm=flexdlcc.Arm([p.arm.links[0].__class__(1.0, 1.0, 10.0, modes=0), p.arm.links[1]],
                                        p.arm.tip_mass))
    assert [l.modes for l in plan_stages(mixed, SolverOptions(mode_continuation=[2]))[0].problem(mixed).arm.links] \
        == [0, 2]
    with pytest.raises(ValueError, match=r"mode_continuation\[1\] = 3.*\[1, 2\]"):
        plan_stages(p, SolverOptions(mode_continuation=[1, 3]))
    with pytest.raises(ValueError, match="no coarser flexible model"):
        flexdlcc.solve(paper_two_link(), mode_continuation=[1])
    with pytest.raises(ValueError, match="increasing"):
        SolverOptions(mode_continuation=[2, 1])
    with pytest.raises(ValueError, match=r"mode_continuation\[0\] must be an integer"):
        SolverOptions(mode_continuation=[1.5])


def test_plan_needs_no_solve_and_a_penalty_stage_caps_the_payload():
    p = paper_two_link()
    stage = plan_stages(p, SolverOptions(penalty_continuation=(0.5,)))[0]
    assert stage.rho == 0.5 and stage.problem(p, payload_max=1.5).payload_max == 1.5


# -- the trust region ----------------------------------------------------------------------

def _region(proximal=False):
    return TrustRegion(np.array([1.0, 2.0]), 0.1, 0.4, proximal=proximal, weight=0.01, expand_ratio=0.75,
                       min_move_limit=1e-3)


def test_lp_step_trust_region_shrinks_on_poor_steps_and_grows_at_its_limit():
    r = _region()
    r.update(-1.0, False)                   # rejected: a quarter
    assert np.allclose(r.dT, [0.25, 0.5]) and math.isclose(r.dm, 0.025) and math.isclose(r.dI, 0.1)
    r.update(0.2, True)                     # accepted but poor: a half
    assert np.allclose(r.dT, [0.125, 0.25])
    r.update(0.9, True, at_limit=False)     # good, inside the limits: unchanged
    assert np.allclose(r.dT, [0.125, 0.25])
    for _ in range(10):                     # good at the limit: doubles, up to 4 x its start
        r.update(0.9, True, at_limit=True)
    assert np.allclose(r.dT, [4.0, 8.0]) and math.isclose(r.dm, 2 ** 10 * 0.0125)
    assert r.relative_step(np.array([2.0, -8.0]), 0.0, 0.0) == 1.0
    assert r.collapsed() is None


def test_lp_step_trust_region_collapses_below_min_move_limit():
    r = _region()
    for _ in range(4):
        r.update(-1.0, False)
    assert r.collapsed() is None            # 4^-4 = 3.9e-3: not yet below 1e-3
    r.update(-1.0, False)                   # 4^-5 = 9.8e-4
    assert r.collapsed() == {"cause": "move_limits", "factor": 1e-3}
    e = Event("trust_region_collapsed", 5, r.collapsed())
    assert e.text().startswith("move limits shrank below 0.001 of their initial size at iteration 5")


def test_proximal_weight_is_the_trust_region_of_the_proximal_step():
    """Rejected: mu x PROXIMAL_INCREASE, the move limits stay; good: mu / PROXIMAL_DECREASE, or
    / PROXIMAL_FAST_DECREASE when the step needed no correction, never below the floor; while
    the iterate breaks the subproblem's rows a poor step shortens the move limits instead, and
    a good one brings them back to their initial size."""
    r = _region(proximal=True)
    w0 = r.proximal_weights()
    assert np.allclose(w0[0], 0.01 * 0.1 / np.array([1.0, 4.0])) and math.isclose(w0[1], 0.01 / 0.1)
    r.update(-1.0, False)
    assert math.isclose(r.mu, 0.01 * PROXIMAL_INCREASE) and np.allclose(r.dT, [1.0, 2.0])
    r.update(0.9, True)
    assert math.isclose(r.mu, 0.01 * PROXIMAL_INCREASE / PROXIMAL_DECREASE)
    r.update(0.9, True, linear_enough=True)
    assert math.isclose(r.mu, 0.01 * PROXIMAL_INCREASE / PROXIMAL_DECREASE / PROXIMAL_FAST_DECREASE)
    for _ in range(40):
        r.update(1.0, True, linear_enough=True)
    assert r.mu == MIN_PROXIMAL_WEIGHT
    mu = r.mu
    r.update(-1.0, False, iterate_breaks_rows=True)
    assert r.mu == mu and np.allclose(r.dT, [0.25, 0.5])
    r.update(1.0, True)
    assert np.allclose(r.dT, [0.5, 1.0])
    r.update(1.0, True)
    r.update(1.0, True)
    assert np.allclose(r.dT, [1.0, 2.0]) and r.dm == 0.1   # back to, not beyond, the start
    r.mu = 0.011 / 1e-3
    assert r.collapsed() == {"cause": "proximal_weight", "factor": 1e3}


def test_a_rejected_proximal_step_halves_even_when_rows_set_its_length():
    """A step whose length the rows set (mu far below the weight that would shorten it) raises
    mu to the halving weight G / C at once, not by doubling: on the step's own line the
    subproblem max t G - mu t^2 C then takes t = 1/2 (measured on the paper case: 106 -> 93
    iterations, 25 -> 18 rejected, 7 of them a run of rejections of the same step)."""
    G, C = 0.003, 2e-5                      # a payload gain [kg] and its proximal cost at mu = 1
    mu_half = halving_weight(G, C)
    t = G / (2 * mu_half * C)
    assert math.isclose(t, 0.5)
    r = _region(proximal=True)
    r.update(-1.0, False, halving_weight=mu_half)
    assert math.isclose(r.mu, mu_half)      # 150, where doubling gives 0.02
    # a step the weight set (G = 2 mu C): the halving weight is the doubling
    r = _region(proximal=True)
    assert math.isclose(halving_weight(2 * r.mu * C, C), PROXIMAL_INCREASE * r.mu)
    r.update(-1.0, False, halving_weight=1e-6)
    assert math.isclose(r.mu, PROXIMAL_INCREASE * 0.01)
    r.update(0.2, True, halving_weight=1e3)  # accepted but poor: doubling only
    assert math.isclose(r.mu, PROXIMAL_INCREASE ** 2 * 0.01)
    assert halving_weight(0.0, C) == 0.0 and halving_weight(G, 0.0) == 0.0


def test_a_rejected_proximal_step_is_tried_shorter_on_its_line_and_keeps_the_weight():
    """The line search: a proximal step the merit rejects is judged again at 1/2, 1/4, ... of
    its length on the line x^k + t (x - x^k), against that share of the predicted gain; the
    first one accepted is the trial, recorded with its fraction, and the proximal weight
    stays as it was."""
    from flexdlcc.solver import initial_torques
    with pytest.raises(ValueError, match="line_search_halvings"):
        SolverOptions(line_search_halvings=-1)
    p = paper_two_link(set_points=10)
    opt = SolverOptions(correction="none", step="proximal", line_search_halvings=3, max_iterations=2,
                        progress=False)
    g = GridSolver(p, opt)
    judged = []
    judge = g.judge

    def only_a_quarter(d, x, fraction):   # the merit, made to accept a quarter step at most
        trial = judge(d, x, fraction)
        trial.accepted = fraction <= 0.25
        judged.append((fraction, trial, d))
        return trial

    g.judge = only_a_quarter
    result = g.solve(initial_torques(p, "smooth"), 0.0)
    assert [f for f, _, _ in judged][:3] == [1.0, 0.5, 0.25]
    (_, full, d), _, (_, quarter, _) = judged[:3]
    T0 = initial_torques(p, "smooth")
    assert np.allclose(quarter.T, T0 + 0.25 * (d.lp.torques(d.x) - T0), rtol=0, atol=1e-12)
    assert math.isclose(quarter.gain_predicted, 0.25 * full.gain_predicted, rel_tol=1e-12)
    first, second = result.history[:2]
    assert first.step_fraction == 0.25 and first.accepted
    assert second.proximal_weight == first.proximal_weight == opt.proximal_weight
    assert second.move_limit_torque == first.move_limit_torque
    # off: the rejected step is the trial, and the region shrinks (here by its move limits:
    # the smooth start breaks the motor rows, see TrustRegion.update)
    g = GridSolver(p, SolverOptions(correction="none", step="proximal", line_search_halvings=0, max_iterations=2,
                                    progress=False))
    judge = g.judge
    g.judge = lambda d, x, fraction: dataclasses.replace(judge(d, x, fraction), accepted=False)
    first, second = g.solve(initial_torques(p, "smooth"), 0.0).history[:2]
    assert first.step_fraction == 1.0 and not first.accepted
    assert (second.proximal_weight > first.proximal_weight
            or second.move_limit_torque < first.move_limit_torque)


def test_proximal_cost_is_the_subproblems_quadratic_term_of_the_step():
    """1/2 d' P d of proximal_cost equals the QP's 1/2 x' P x + q' x plus its constant 1/2 x^k' P x^k
    (P, q of proximal_terms), with the torque smoothing on."""
    rng = np.random.default_rng(3)
    K, n = 6, 2
    lp = types.SimpleNamespace(n_col=2 + K * n + 4 + 3 * 3, col_T=2, col_mp=0, col_Ip=1, col_X=2 + K * n + 4)
    T, mp, Ip = rng.standard_normal((K, n)), 0.3, 0.01
    X = rng.standard_normal((4, 3))
    P, q = proximal_terms(lp, T, mp, Ip, (np.array([2.0, 0.5]), 3.0, 7.0), smoothing=0.4)
    xk = iterate_columns(lp, T, X, mp, Ip)
    assert np.array_equal(xk[2:2 + K * n], T.ravel()) and np.array_equal(xk[lp.col_X:], X[1:].ravel())
    assert xk[0] == mp and xk[1] == Ip and not xk[2 + K * n:lp.col_X].any()
    x = xk + rng.standard_normal(lp.n_col)
    qp = 0.5 * x @ (P @ x) + q @ x + 0.5 * xk @ (P @ xk)
    assert math.isclose(proximal_cost(P, x, xk), qp, rel_tol=1e-12)
    assert proximal_cost(P, xk, xk) == 0.0


# -- the recovery policy -------------------------------------------------------------------

def test_recovery_widens_then_goes_elastic_and_shrinks_failing_lps():
    settings = types.SimpleNamespace(elastic=False)
    region = _region()
    rec = Recovery(settings, elastic=True)
    for _ in range(MAX_WIDENINGS):          # infeasible only inside the move limits: widen
        assert rec.after_infeasible(3, ["move_limits"], region) is None
    assert np.allclose(region.dT, WIDEN ** MAX_WIDENINGS * np.array([1.0, 2.0])) and not rec.elastic
    assert rec.after_infeasible(4, ["move_limits", "torque_speed"], region) is None   # then elastic
    assert settings.elastic and rec.elastic and rec.elastic_cause.iteration == 4
    assert rec.elastic_groups == ["move_limits", "torque_speed"]
    dT = region.dT.copy()
    for _ in range(MAX_ELASTIC_SHRINKS):    # elastic, still failing: smaller steps
        assert rec.after_failure(5, "unknown", region) is None
    assert np.allclose(region.dT, dT * ELASTIC_SHRINK ** MAX_ELASTIC_SHRINKS)
    stop = rec.after_failure(5, "unknown", region)
    assert stop.kind == "lp_failed" and stop.text() == "the LP engine returned 'unknown' at iteration 5"
    # an elastic LP is feasible by construction: "infeasible" is the engine failing on it
    settings.elastic, dT = True, region.dT.copy()
    rec = Recovery(settings, elastic=True)
    assert rec.after_infeasible(6, [], region) is None and np.allclose(region.dT, dT * ELASTIC_SHRINK)
    # a region that shrank after a rejected step is not widened back: elastic mode instead
    rec = Recovery(types.SimpleNamespace(elastic=False), elastic=True)
    rec.rejected()
    dT = region.dT.copy()
    assert rec.after_infeasible(7, ["move_limits"], region) is None
    assert rec.elastic and np.array_equal(region.dT, dT)
    rec = Recovery(types.SimpleNamespace(elastic=False), elastic=True)
    rec.rejected()
    rec.accepted()                          # an accepted step ends that
    assert rec.after_infeasible(8, ["move_limits"], region) is None and not rec.elastic
    # without elastic mode an infeasible LP ends the run, named by its families
    rec = Recovery(types.SimpleNamespace(elastic=False), elastic=False)
    stop = rec.after_infeasible(1, ["path"], region)
    assert stop.kind == "lp_infeasible" and "relaxing path alone" in stop.text()


# -- one run, Status and events ------------------------------------------------------------

def test_grid_solver_is_the_run_that_solve_makes():
    """On a rigid arm a solve is one run from zero torque: the GridSolver of the plan's final
    stage, stepped by hand, records the same iterations and ends where solve() does, with a
    callback called once per iteration."""
    p = rigid_problem(4.0, 3.0, 20)
    full = flexdlcc.solve(p, progress=False)
    seen = []
    solver = Solver(p, progress=False).grid_solver(final_level=True, callbacks=[seen.append])
    assert isinstance(solver, GridSolver) and not solver.proximal
    r = solver.solve(np.zeros((p.torque_nodes, 1)), 0.0)
    assert r.status == full.status == Status.CONVERGED
    assert r.payload_mass == full.payload_mass and len(seen) == r.iterations == full.iterations
    assert [h.merit_new for h in r.history] == [h.merit_new for h in full.history]
    assert r.events[0].kind == "stopping_tests_met" and r.message == render_message(r.events)
    assert solver.trust_region.dm > 0 and solver.recovery.widenings == 0


def test_status_is_a_str_and_events_round_trip(tmp_path):
    """Result.status is a Status that compares, formats and serialises as its value; the
    events serialise to JSON and load back; the message is rendered from them, outcome first."""
    p = rigid_problem(4.0, 3.0, 20)
    r = flexdlcc.solve(p, progress=False, max_iterations=3)
    assert r.status is Status.MAX_ITERATIONS and r.status == "max_iterations" and f"{r.status}" == "max_iterations"
    assert [e.kind for e in r.events if is_outcome(e)] == ["max_iterations"]
    assert r.message.startswith("stopped after 3 iterations") and r.message == render_message(r.events)
    d = json.loads(r.to_json())
    assert d["status"] == "max_iterations" and d["events"][0]["kind"] == "max_iterations"
    r.save(str(tmp_path / "res"))
    back = flexdlcc.Result.load(str(tmp_path / "res"))
    assert back.status is Status.MAX_ITERATIONS and back.events == r.events
    with pytest.raises(ValueError, match="unknown event kind"):
        Event("no_such_kind")
    assert {"elastic_mode", "earlier_iterate_returned", "retry_without_penalty_stages"} <= set(EVENT_KINDS)


def test_elastic_outcome_is_an_event_with_its_cause():
    """The infeasible given path of test_ilp: the run ends lp_infeasible, its outcome event is
    elastic_unresolved, which carries the infeasible LP that started elastic mode."""
    def path(t):
        s = np.clip(np.asarray(t, float) / T_F, 0, 1)
        q = THETA_F * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
        return np.column_stack([L * np.cos(q), L * np.sin(q)])
    p = rigid_problem(0.5, 1e12, 20, path=path)
    r = flexdlcc.solve(p, max_iterations=40, path_continuation=(), progress=False)
    assert r.status == Status.LP_INFEASIBLE
    outcome = [e for e in r.events if is_outcome(e)]
    assert len(outcome) == 1 and outcome[0].kind == "elastic_unresolved"
    assert outcome[0].data["cause"]["kind"] == "lp_infeasible" and outcome[0].data["violation"] > 0
    assert r.infeasible_groups == outcome[0].data["cause"]["data"]["groups"]


def test_closed_form_payload_through_the_solver_object():
    """The rigid bang-bang capacity K1 t_f^2 / (4 theta_f) - J_arm (over L^2) by Solver.solve."""
    p = rigid_problem(4.0, 1e12, 20)
    r = Solver(p, progress=False).solve()
    exact = (4.0 * T_F ** 2 / (4 * THETA_F) - J_ARM) / L ** 2
    assert r.converged and r.verified and abs(r.payload_mass - exact) / exact < 2e-2


def test_merit_measures_the_tip_by_the_lps_own_polygon():
    """The merit's tip violation is that of the LP's tip rows at the same trajectory (the LP
    linearised there holds each row's nonlinear value at it), not the d_max circle's."""
    from flexdlcc import _core
    from flexdlcc.solver import initial_torques
    from flexdlcc.solver.merit import Merit
    from flexdlcc.solver.subproblem import lp_settings
    p = paper_two_link(d_max=0.02)
    opt = SolverOptions(tip_substep_points=0)  # rows at the grid points only
    core, args = p.arm.core, (p.scheme_used, p.n_sub_used, p.interval)
    T = initial_torques(p, "smooth")
    X = _core.rollout(core, _core.DiscreteMap(*args), p.X_initial, T, 0.0, 0.0)
    lp = _core.assemble_lp(core, _core.linearise(core, _core.DiscreteMap(*args), X, T, 0.0, 0.0), lp_settings(p, opt), None)
    x = np.zeros(int(lp.n_col))
    c_T, c_X = int(lp.col_T), int(lp.col_X)
    x[c_T:c_T + T.size] = T.ravel()
    x[c_X:c_X + X[1:].size] = X[1:].ravel()
    A = lp.A
    tip = np.asarray(lp.row_group) == list(_core.ROW_GROUPS).index("tip_deflection")
    value = (A @ x)[tip]
    rows = max(float((value - np.asarray(lp.row_upper)[tip]).max()),
               float((np.asarray(lp.row_lower)[tip] - value).max()), 0.0) / p.d_max
    merit = Merit(p, opt)
    assert rows > 0.1                       # the smooth start swings the tip far out
    assert merit.tip_violation(X) == pytest.approx(rows, rel=1e-9)


# -- the diagnosis of an infeasible subproblem ----------------------------------------------

def test_an_infeasible_lp_is_blamed_on_the_same_families_by_piqp_and_by_highs():
    """Smooth torques scaled to 1.01 K1 at their peak, move limits of 1e-3 K1, the motor bounds
    at the grid points only: the motor rows cannot be met inside the move limits, so the LP is
    infeasible; dropping the motor rows, or the move limits, makes it feasible. PIQP (the
    diagnosis engine) and HiGHS (its fallback, here forced) blame the same families;
    move_limits_first stops at the move limits."""
    from flexdlcc import _core
    from flexdlcc.solver.engines import LpSolver
    from flexdlcc.solver import initial_torques
    from flexdlcc.solver.subproblem import lp_settings
    p = paper_two_link(set_points=8)
    T = initial_torques(p, "smooth")
    T *= 1.01 * p.K1.max() / np.abs(T).max()
    X = p.rollout(T, 0.0, 0.0)
    s = lp_settings(p, SolverOptions())
    s.torque_bound_substeps = False
    s.Delta_T, s.Delta_m = 1e-3 * p.K1, 1e-3
    lp = _core.assemble_lp(p.arm.core, p.linearise(X, T, 0.0, 0.0), s)
    solver = LpSolver()
    assert solver.solve(lp).status == "infeasible"
    by_piqp = solver.diagnose_infeasible(lp)
    assert by_piqp == ["torque_speed", "move_limits"]

    class Failing:
        def feasibility(self, *args):
            return "failed"

    highs = LpSolver()
    highs._lp_engine = Failing()  # the PIQP engine of its tests
    assert highs.diagnose_infeasible(lp) == by_piqp
    assert solver.diagnose_infeasible(lp, move_limits_first=True) == ["move_limits"]


def test_a_mode_continuation_reaches_the_direct_solves_optimum():
    """A stiff one-link arm with 2 modes, solved on 1 mode first: the run goes through the coarse
    stage (its iterations recorded as such) and ends at the optimum the direct 2-mode solve
    finds, both converged and verified."""
    arm = flexdlcc.Arm([flexdlcc.Link(1.0, 1.0, 3000.0, modes=2, hub_inertia=0.3)], tip_mass=0.1)
    p = flexdlcc.Problem(arm, [flexdlcc.Motor(4.0, 20.0)], start=[0.0], goal=[1.0], t_final=1.0, set_points=10,
                         final_tolerance=flexdlcc.FinalTolerance(1e-3, 2e-2, 1e-3, 3e-2))
    direct = flexdlcc.solve(p, max_iterations=150, initial_torque="rigid")
    staged = flexdlcc.solve(p, max_iterations=150, initial_torque="rigid", mode_continuation=[1])
    for r in (direct, staged):
        assert r.converged and r.verified, r.message
    phases = [h.phase for h in staged.history if h.phase != "rigid"]
    first_main = phases.index("main")
    assert first_main > 0 and set(phases[:first_main]) == {"stage 1/2"} and set(phases[first_main:]) == {"main"}
    assert list(staged.settings["mode_continuation"]) == [1]
    assert staged.payload_mass == pytest.approx(direct.payload_mass, rel=1e-4)


def test_a_result_the_continuous_model_rejects_is_solved_on_finer_sub_steps():
    """Hubs of 0.01 kg m^2: on the automatic n_sub = 6 the optimum breaks a motor bound in the
    continuous re-simulation by a hair (6.4e-4 N m from the default start, allowed 6.3e-4;
    6.6e-4 from the old probes' optimum, at every sample density from 8 to 256 per interval); the solve goes
    on from it on n_sub = 12, where the same optimum (to 1e-4) verifies. Without the
    refinement it ends not_verified (returning an earlier iterate that verifies)."""
    p = paper_two_link(hub_inertia=0.01)
    assert p.n_sub_used == 6
    plain = flexdlcc.solve(p, refine_sub_steps=0, progress=False)
    assert plain.status == "not_verified"
    failure = next(e for e in plain.events if e.kind == "verification_failed")
    assert failure.data["failed"] == ["torque_bound"]
    r = flexdlcc.solve(p, progress=False)
    assert r.status == "converged" and r.verified, r.message
    assert r.problem["n_sub"] == 12 and r.verification.worst_torque_violation < 6.3e-4
    event = next(e for e in r.events if e.kind == "sub_steps_refined")
    assert event.data["n_sub"] == [6, 12] and event.data["kept"] == "refined"
    assert event.data["refined"] == {"n_sub": [6, 12]}  # the bounds are held at every sub-step
    assert event.data["other"]["status"] == "not_verified" and "n_sub = 12" in r.message
    # the reasons are those of the converged iterate, also when the run on n_sub = 6 returned
    # an earlier iterate that verifies (as from the default start and from the rigid one)
    rigid = flexdlcc.solve(p, initial_torque="rigid", progress=False)
    for e in (event, next(e for e in rigid.events if e.kind == "sub_steps_refined")):
        assert any("torque bound violated" in reason for reason in e.data["reasons"]), e.data
    phases = [h.phase for h in r.history]
    assert "n_sub 6" in phases and phases[-1] == "main" and len(r.history) > plain.iterations
    assert r.payload_mass == pytest.approx(plain.payload_mass, rel=1e-4)
    # an explicit n_sub is the user's: not refined
    fixed = flexdlcc.solve(p.replace(n_sub=6), progress=False)
    assert fixed.status == "not_verified" and not any(e.kind == "sub_steps_refined" for e in fixed.events)


def test_a_tip_broken_between_its_points_is_solved_on_twice_the_points():
    """A one-link arm with two modes and d_max 0.01 m, the tip rows held at one sub-step point
    per interval: between the points the continuous tip passes d_max by 1.8 %. The result is
    solved again from itself with the tip rows at two points (n_sub unchanged, 139), where it
    verifies; doubling n_sub instead would have kept one point per interval."""
    arm = flexdlcc.Arm([flexdlcc.Link(1.0, 1.0, 100.0, modes=2, hub_inertia=0.1)])
    p = flexdlcc.Problem(arm, [flexdlcc.Motor(4.0, 1e12)], [0.0], [1.0], 1.0, 20, d_max=0.01)
    r = flexdlcc.solve(p, tip_substep_points=1, initial_torque="rigid", progress=False)  # 28 iterations; zero: 134
    assert r.status == "converged" and r.verified, r.message
    assert r.verification.peak_tip_deflection <= 0.01 * 1.001 and r.problem["n_sub"] == p.n_sub_used
    event = next(e for e in r.events if e.kind == "sub_steps_refined")
    assert event.data["refined"] == {"tip_substep_points": [1, 2]} and event.data["kept"] == "refined"
    assert event.data["other"]["status"] == "not_verified"
    assert any(reason.startswith("peak tip deflection") for reason in event.data["reasons"]), event.data
    assert "solved again on tip_substep_points = 2" in r.message


def test_an_infeasible_tip_bound_is_said_by_the_feasibility_stage():
    """d_max 0.02 m on the paper arm: no trajectory near rest meets it even at 0 kg. The
    feasibility stage says so in 10 iterations (the tip stages took 333): lp_infeasible at 0 kg,
    the tip polygon blamed first, the least miss the final joint angle's 0.0188 rad that IPOPT
    finds too (bench/results/peer_dmax.md), and no other stage run."""
    r = flexdlcc.solve(paper_two_link(d_max=0.02), progress=False)
    assert r.status == "lp_infeasible" and r.payload_mass == 0.0 and not r.verified
    assert r.infeasible_groups[0] == "tip_deflection" and "final_joint_position" in r.infeasible_groups
    assert {h.phase for h in r.history} == {"stage 1/4"} and r.iterations < 40
    miss = next(e for e in r.events if e.kind == "locally_infeasible").data["slack"]
    assert miss["joint position"] == pytest.approx(0.0188, abs=2e-4), miss
    assert "not even 0 kg meets d_max = 0.02 m" in r.message and r.problem["payload_max"] is None


def test_what_a_failed_check_refines():
    """The refinement plan: a bound broken between sparser points than the sub-steps doubles
    those points; the final state, or a bound already held at every sub-step, refines n_sub
    (doubles it here: the map follows these torques within its target at the grid points)."""
    from flexdlcc.solver.driver import _refinement
    from flexdlcc.sub_steps import probe_torques
    p = paper_two_link(d_max=0.05, sub_steps="phase")  # n_sub 136: 135 interior sub-steps
    r = types.SimpleNamespace(torques=probe_torques(p), payload_mass=0.0)
    opt = SolverOptions()
    assert _refinement(p, opt, ["tip_deflection"], r) == {"tip_substep_points": (16, 32)}
    assert _refinement(p, opt, ["torque_bound"], r) == {"n_sub": (136, 272)}  # held at every sub-step
    assert _refinement(p, SolverOptions(substep_points=0), ["torque_bound"], r) == {"substep_points": (0, 1)}
    assert _refinement(p, opt, ["final_state", "tip_deflection"], r) == {"tip_substep_points": (16, 32),
                                                                         "n_sub": (136, 272)}
    assert _refinement(p, SolverOptions(tip_substep_points=135), ["tip_deflection"], r) == {"n_sub": (136, 272)}
    assert _refinement(p, opt, [], r) == {"n_sub": (136, 272)}