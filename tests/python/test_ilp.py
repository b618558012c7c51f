"""The ILP solver against closed forms and physical limits (issue 3 item 5)."""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

import flexdlcc
from flexdlcc import _core
from flexdlcc.solver import SolverOptions
from flexdlcc.solver.subproblem import lp_settings
from flexdlcc.solver.engines import LpSolver

L, MU, THETA_F, T_F = 1.0, 1.0, 1.0, 1.0
J_ARM = MU * L ** 3 / 3


def single_link(modes=0, EI=1.0, **kw):
    return flexdlcc.Arm([flexdlcc.Link(L, MU, EI, modes=modes, **kw)])


def bang_bang_payload_k2(K1, K2, theta_f=THETA_F, t_f=T_F):
    """Largest inertia J moved rest to rest over theta_f in t_f by J w' = T with
    -K1 - K2 w <= T <= K1 - K2 w: accelerate on the upper bound, decelerate on the lower one.
    Returns the tip payload (J - J_arm) / L^2."""
    w0 = K1 / K2

    def travel(J):
        tau = J / K2
        # switching time ts: deceleration from ws reaches zero exactly at t_f.
        def stop_gap(ts):
            ws = w0 * (1 - math.exp(-ts / tau))
            return -w0 + (ws + w0) * math.exp(-(t_f - ts) / tau)  # speed at t_f
        ts = brentq(stop_gap, 1e-12, t_f)
        ws = w0 * (1 - math.exp(-ts / tau))
        th_acc = w0 * ts - w0 * tau * (1 - math.exp(-ts / tau))
        d = t_f - ts
        th_dec = -w0 * d + (ws + w0) * tau * (1 - math.exp(-d / tau))
        return th_acc + th_dec

    J = brentq(lambda J: travel(J) - theta_f, 1e-6, 1e3)
    return (J - J_ARM) / L ** 2


def rigid_problem(K1, no_load_speed, m, **kw):
    arm = single_link()
    return flexdlcc.Problem(arm, [flexdlcc.Motor(K1, no_load_speed)], start=[0.0], goal=[THETA_F],
                            t_final=T_F, set_points=m, **kw)


def test_rigid_single_link_bang_bang_closed_form():
    K1 = 4.0
    exact = (K1 * T_F ** 2 / (4 * THETA_F) - J_ARM) / L ** 2
    r = flexdlcc.solve(rigid_problem(K1, 1e12, 200))
    assert r.converged, r.message
    assert r.verified
    assert abs(r.payload_mass - exact) / exact < 5e-3
    # bang-bang: the torque sits on its bounds except around the single switch
    on_bound = np.isclose(np.abs(r.torques[:, 0]), K1, rtol=1e-6)
    assert on_bound.mean() > 0.95


def test_rigid_single_link_with_speed_dependent_bound():
    K1, w0 = 4.0, 3.0
    exact = bang_bang_payload_k2(K1, K1 / w0)
    r = flexdlcc.solve(rigid_problem(K1, w0, 200))
    assert r.converged, r.message
    assert r.verified
    assert abs(r.payload_mass - exact) / exact < 1e-2
    # the speed term costs payload against K2 = 0
    assert r.payload_mass < (K1 / 4 - J_ARM)


def test_piqp_engine_reaches_the_closed_form_payload_like_highs():
    """lp_method='piqp': interior-point LP solutions (not vertices) in the same ILP iteration
    reach the closed-form rigid payload that HiGHS's vertices reach."""
    K1, w0 = 4.0, 3.0
    exact = bang_bang_payload_k2(K1, K1 / w0)
    r = flexdlcc.solve(rigid_problem(K1, w0, 200), lp_method="piqp")
    assert r.converged, r.message
    assert r.verified
    assert abs(r.payload_mass - exact) / exact < 1e-2
    h = flexdlcc.solve(rigid_problem(K1, w0, 200))
    assert r.payload_mass == pytest.approx(h.payload_mass, rel=1e-4)


def test_condensed_and_sparse_forms_give_the_same_lp_optimum():
    arm, motors = flexdlcc.cases.paper_two_link_arm()
    p = flexdlcc.Problem(arm, motors, [0.0, np.pi / 2], [0.1, 1.4], 1.0, 12, d_max=0.05)
    rng = np.random.default_rng(3)
    T = 0.02 * rng.standard_normal((12, 2))
    core = arm.core
    X = _core.rollout(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), p.X_initial, T, 0.1, 0.0)
    lin = _core.linearise(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), X, T, 0.1, 0.0, 1)
    values = {}
    for form in ("sparse", "condensed"):
        s = lp_settings(p, SolverOptions(form=form))
        s.Delta_T = np.full(2, 0.05)
        s.Delta_m = 0.05
        s.Delta_I = 1e-3
        lp = _core.assemble_lp(core, lin, s, lin.transition() if form == "condensed" else None)
        sol = LpSolver().solve(lp)
        assert sol.status == "optimal"
        values[form] = (sol.objective, sol.x[:2 + 2 * 12])
    obj_s, obj_c = values["sparse"][0], values["condensed"][0]
    assert abs(obj_s - obj_c) <= 1e-8 * max(1.0, abs(obj_s))


HUB = 0.1  # hub inertia [kg m^2]: a massless hub lets a joint torque ring the link's free-joint mode


def hub_problem(modes, EI, d_max=None, m=40):
    arm = single_link(modes=modes, EI=EI, hub_inertia=HUB)
    return flexdlcc.Problem(arm, [flexdlcc.Motor(4.0, 1e12)], [0.0], [THETA_F], T_F, m, d_max=d_max)


def test_flexible_tends_to_rigid_as_EI_grows():
    rigid = flexdlcc.solve(hub_problem(0, 1.0))
    assert rigid.converged
    exact = (4.0 * T_F ** 2 / (4 * THETA_F) - J_ARM - HUB) / L ** 2
    assert abs(rigid.payload_mass - exact) / exact < 1e-2
    gaps = []
    for EI in (30.0, 3e2, 3e3):
        r = flexdlcc.solve(hub_problem(1, EI), initial_torque="rigid", max_iterations=200)
        assert r.status == "converged", r.message
        assert r.verified, r.verification.reasons
        gaps.append(abs(r.payload_mass - rigid.payload_mass) / rigid.payload_mass)
    assert gaps[-1] < 5e-3
    assert max(gaps[1:]) < gaps[0]


def test_tighter_d_max_never_raises_payload_and_is_respected():
    payloads = []
    for d_max in (None, 0.02, 0.01):
        r = flexdlcc.solve(hub_problem(1, 300.0, d_max), initial_torque="rigid", max_iterations=300)
        assert r.status == "converged", r.message
        payloads.append(r.payload_mass)
        if d_max is not None:
            # the polygon is inscribed in the circle; between grid points the continuous model
            # may exceed it by the discretisation error only
            assert r.verification.peak_tip_deflection <= d_max * 1.02
    # each optimum is found to the stopping tolerance payload_tol (not a vertex: the proximal
    # step's last iterates approach it from below, measured 2e-6 kg short at d_max none)
    tol = flexdlcc.SolverOptions().payload_tol
    assert payloads[1] <= payloads[0] + tol
    assert payloads[2] <= payloads[1] + tol


def quintic_tip_path(t):
    s = np.clip(np.asarray(t) / T_F, 0, 1)
    q = THETA_F * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
    return np.column_stack([L * np.cos(q), L * np.sin(q)])


def test_given_path_payload_is_below_optimal_and_tracks_the_path():
    """(vi) on a rigid link: the optimal trajectory carries more than the prescribed (quintic)
    path, and the given-path result follows the path within eps_path."""
    free = flexdlcc.solve(hub_problem(0, 1.0))
    arm = single_link(modes=0, hub_inertia=HUB)
    # eps_path lets the node angles move by 2 eps / Omega^2 of acceleration, and a coarse grid
    # of held torques cannot reproduce the node angles smoothly: fine grid, tight eps.
    p = flexdlcc.Problem(arm, [flexdlcc.Motor(4.0, 1e12)], [0.0], [THETA_F], T_F, 200, path=quintic_tip_path,
                         eps_path=1e-7)
    r = flexdlcc.solve(p, max_iterations=100)
    assert r.status == "converged", r.message
    assert r.verified, r.verification.reasons
    assert np.abs(r.states[:, 0] - p.q_path[:, 0]).max() <= p.eps_path + 1e-8  # + LP feasibility tolerance
    # Along the quintic the torque peaks where the acceleration does (t = 0.21 s, where
    # theta'' = 10 sqrt(3)/3 theta_f / t_f^2): m_p = K1 / (5.7735 L^2) - J_arm - J_hub ~ 0.26 kg
    # up to the velocity-independent bound and the grid; the free optimum is bang-bang.
    assert 0 < r.payload_mass < 0.6 * free.payload_mass
    peak_acc = 10 * math.sqrt(3) / 3 * THETA_F / T_F ** 2
    closed = 4.0 / peak_acc / L ** 2 - J_ARM - HUB
    assert abs(r.payload_mass - closed) / closed < 0.01


def test_result_round_trip(tmp_path):
    r = flexdlcc.solve(rigid_problem(4.0, 3.0, 20))
    for target in (str(tmp_path / "r.json"), str(tmp_path / "r.npz"), str(tmp_path / "dir")):
        r.save(target)
        back = flexdlcc.Result.load(target)
        assert back.status == r.status
        assert back.payload_mass == pytest.approx(r.payload_mass, rel=1e-15)
        np.testing.assert_allclose(back.states, r.states, rtol=1e-15)
        np.testing.assert_allclose(back.torques, r.torques, rtol=1e-15)
        assert len(back.history) == len(r.history)
        assert back.verification.verified == r.verification.verified
    csv = np.loadtxt(tmp_path / "dir" / "trajectory.csv", delimiter=",", skiprows=1)
    assert csv.shape == (21, 1 + 2 + 3 + 4)


def test_infeasible_goal_is_reported_with_its_constraint_family():
    """A goal that no torque within the bounds reaches in time: the final-state slacks keep
    the LP feasible, so the ILP must end without claiming convergence at the goal."""
    p = rigid_problem(0.05, 1e12, 20)  # 0.05 N m cannot swing the 1 kg link 1 rad in 1 s
    r = flexdlcc.solve(p, max_iterations=60)
    assert r.status != "converged"
    assert r.verification is not None and not r.verification.verified
    assert any("joint_position" in reason for reason in r.verification.reasons)


def test_same_input_same_result_bit_for_bit():
    a = flexdlcc.solve(hub_problem(1, 300.0), initial_torque="rigid", max_iterations=80)
    b = flexdlcc.solve(hub_problem(1, 300.0), initial_torque="rigid", max_iterations=80)
    assert a.payload_mass == b.payload_mass
    assert np.array_equal(a.torques, b.torques)
    assert np.array_equal(a.states, b.states)


@pytest.mark.parametrize("w_I, expect_inertia", [(2.0, True), (0.5, False)])
def test_payload_inertia_objective_on_a_rigid_link(w_I, expect_inertia):
    """Paper eq. 19 on one rigid link: payload mass costs L^2 = 1 of inertia per kg, payload
    inertia costs 1 per kg m^2, so with w_I > L^2 the whole budget K1 t_f^2/(4 theta_f) - J_arm
    goes into I_p, with w_I < L^2 into m_p."""
    budget = 4.0 * T_F ** 2 / (4 * THETA_F) - J_ARM
    r = flexdlcc.solve(rigid_problem(4.0, 1e12, 100, inertia_weight=w_I), max_iterations=200)
    assert r.status == "converged", r.message
    objective = r.payload_mass + w_I * r.payload_inertia
    assert abs(objective - max(w_I, 1.0) * budget) / budget < 1e-2
    if expect_inertia:
        assert r.payload_inertia > 0.98 * budget and r.payload_mass < 0.02 * budget
    else:
        assert r.payload_mass > 0.98 * budget and r.payload_inertia < 0.02 * budget


@pytest.mark.parametrize("payload", [0.0, 1.0])
def test_minimum_t_final_matches_bang_bang_time(payload):
    """Rigid link, K2 = 0: the shortest rest-to-rest time over theta_f carrying m_p is
    t = sqrt(4 theta_f (J_arm + m_p L^2) / K1); bisection to 1% brackets it."""
    K1 = 4.0
    exact = math.sqrt(4 * THETA_F * (J_ARM + payload * L ** 2) / K1)
    p = rigid_problem(K1, 1e12, 20).replace(t_final=0.3)
    r = flexdlcc.solve(p)
    assert r.status == "lp_infeasible" and "locally infeasible" in r.message and "--min-t-final" in r.message
    mt = flexdlcc.minimum_t_final(p, payload)
    assert mt.t_final is not None and mt.t_unreachable is not None
    assert mt.t_unreachable < exact * (1 + 1e-3) and exact * (1 - 1e-3) < mt.t_final
    assert mt.t_final - mt.t_unreachable <= 0.011 * mt.t_final
    # reached at the time found: the same problem then converges with payload >= payload
    r2 = flexdlcc.solve(p.replace(t_final=mt.t_final * 1.001))
    assert r2.converged and r2.verified and r2.payload_mass >= payload - 1e-3


def test_minimum_t_final_rejects_bad_input():
    p = rigid_problem(4.0, 1e12, 20)
    with pytest.raises(ValueError, match="payload_mass"):
        flexdlcc.minimum_t_final(p, -1.0)
    with pytest.raises(ValueError, match="rel_tol"):
        flexdlcc.minimum_t_final(p, 0.0, rel_tol=2.0)


def _interrupt_after(n):
    calls = []

    def cb(rec):
        calls.append(rec)
        if len(calls) == n:
            raise KeyboardInterrupt
    return cb, calls


@pytest.mark.parametrize("after", [3, 7])
def test_interrupt_returns_best_iterate_verified(after):
    """Ctrl-C (KeyboardInterrupt in the loop) early (3) or late (7) in the solve, which
    takes 9 iterations uninterrupted (ending locally infeasible: 10 set points cannot
    stop this arm's vibration): no further stage runs; the result is the best iterate so
    far on the user's problem, flagged 'interrupted' and re-simulated."""
    p = flexdlcc.cases.paper_two_link(set_points=10)
    cb, calls = _interrupt_after(after)
    r = flexdlcc.solve(p, callback=cb, max_iterations=40)
    assert r.status == "interrupted" and "interrupted by the user" in r.message
    assert len(calls) == after and r.iterations == after
    assert r.verification is not None
    assert r.torques.shape == (10, 2) and np.all(np.isfinite(r.states))
    assert r.returned_iteration is None or r.returned_iteration <= r.history[-1].iteration
    assert r.problem["set_points"] == 10 and r.problem["final_tolerance"] == p.describe()["final_tolerance"]


def test_unverified_last_iterate_falls_back_to_best_verified():
    """When the last iterate fails the continuous re-simulation, the best earlier iterate
    that met the discrete tolerances and verifies is returned, and the message says so."""
    import time
    from flexdlcc.solver import Event, Status
    from flexdlcc.solver.iteration import RunEnd, finish_run
    p = rigid_problem(4.0, 3.0, 20)
    good = flexdlcc.solve(p)
    assert good.verified
    bad_T = good.torques * 1.05  # breaks the torque bounds and misses the goal
    bad_X = _core.rollout(p.arm.core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), p.X_initial, bad_T, good.payload_mass * 1.1, 0.0)
    opt = SolverOptions()
    stopped = [Event("max_iterations", data={"max_iterations": 12})]
    end = RunEnd(Status.MAX_ITERATIONS, stopped, bad_T, good.payload_mass * 1.1, 0.0, bad_X, 12,
                 fallbacks=[(good.payload_mass, 0.0, good.torques, good.states, 7)])
    r = finish_run(p, opt, end, [], time.perf_counter())
    assert r.verified and r.returned_iteration == 7
    assert r.payload_mass == good.payload_mass and np.array_equal(r.torques, good.torques)
    assert "iterate 7" in r.message and "does not verify" in r.message
    # without a verified candidate, the last iterate stays, flagged unverified
    stopped = [Event("max_iterations", data={"max_iterations": 12})]
    r = finish_run(p, opt, RunEnd(Status.MAX_ITERATIONS, stopped, bad_T, good.payload_mass * 1.1, 0.0, bad_X, 12),
                   [], time.perf_counter())
    assert not r.verified and r.returned_iteration == 12


@pytest.mark.parametrize("form", ["sparse", "condensed"])
def test_elastic_lp_is_exact_penalty_when_feasible(form):
    """Elastic mode adds one penalised slack per path-constraint family; on a feasible LP with
    rho above the multipliers the optimum is the plain LP's and every elastic slack is 0."""
    arm, motors = flexdlcc.cases.paper_two_link_arm()
    p = flexdlcc.Problem(arm, motors, [0.0, np.pi / 2], [0.1, 1.4], 1.0, 12, d_max=0.05,
                         joint_upper=[2.0, 2.0], joint_speed_max=5.0, deflection_max=0.2)
    T = 0.02 * np.random.default_rng(5).standard_normal((12, 2))
    X = _core.rollout(arm.core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), p.X_initial, T, 0.1, 0.0)
    lin = _core.linearise(arm.core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), X, T, 0.1, 0.0, 1)
    out = {}
    for elastic in (False, True):
        s = lp_settings(p, SolverOptions(form=form))
        s.Delta_T, s.Delta_m, s.Delta_I = np.full(2, 0.05), 0.05, 1e-3
        s.elastic = elastic
        lp = _core.assemble_lp(arm.core, lin, s, lin.transition() if form == "condensed" else None)
        sol = LpSolver().solve(lp)
        assert sol.status == "optimal"
        out[elastic] = (sol.objective, lp, sol.x)
    (o_plain, lp_plain, _), (o_el, lp_el, x_el) = out[False], out[True]
    assert lp_plain.col_elastic == -1 and lp_el.n_col == lp_plain.n_col + _core.ELASTIC_COLUMNS
    assert lp_el.n_row > lp_plain.n_row  # two-sided rows split in two
    assert abs(o_el - o_plain) <= 1e-8 * max(1.0, abs(o_plain))
    ce = lp_el.col_elastic
    assert np.abs(x_el[ce:ce + _core.ELASTIC_COLUMNS]).max() <= 1e-9


def test_infeasible_constraints_go_elastic_and_end_named():
    """A given path that needs more torque than the motor has (a quintic 0 -> 1 rad swing of
    the 1/3 kg m^2 link in 1 s needs 1.9 N m; K1 = 0.5 N m): the first LP is infeasible
    (torque_speed or path blamed); the ILP goes on in elastic mode to the least-violating
    trajectory and ends 'lp_infeasible' naming the families and the violation left, never
    'converged'. With elastic=False it stops at the first LP."""
    def path(t):
        s = np.clip(np.asarray(t, float) / T_F, 0, 1)
        q = THETA_F * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
        return np.column_stack([L * np.cos(q), L * np.sin(q)])
    p = rigid_problem(0.5, 1e12, 20, path=path)
    r = flexdlcc.solve(p, max_iterations=40, path_continuation=())
    assert r.status == "lp_infeasible", r.message
    assert set(r.infeasible_groups) & {"torque_speed", "path"}, r.infeasible_groups
    assert ("still broken" in r.message or "still breaks them" in r.message) and "elastic mode" in r.message
    assert r.iterations > 1 and r.payload_mass >= 0
    assert np.all(np.isfinite(r.states))
    r0 = flexdlcc.solve(p, max_iterations=40, path_continuation=(), elastic=False)
    assert r0.status == "lp_infeasible" and r0.iterations == 0
    assert set(r0.infeasible_groups) & {"torque_speed", "path"}
    # A penalty continuation lowers rho for the final state only: in elastic mode the motor
    # and path rows keep the full penalty (before, at rho = 0.1 the LP bought 5.6e6 kg of
    # payload with motor-bound violations, and the verification's simulation then failed).
    r1 = flexdlcc.solve(p, max_iterations=40, path_continuation=(), penalty_continuation=(0.1,))
    assert r1.status == "lp_infeasible", r1.message
    # (The elastic slacks are one per family, a max: once the path slack is nonzero the LP may
    # add grams of payload where the worst points do not move, as the merit also allows.)
    assert max(h.payload_mass for h in r1.history if h.phase != "rigid") <= 0.01
    assert r1.verification is not None


def test_elastic_slacks_cost_rho_elastic():
    p = rigid_problem(1.0, 1e12, 10)
    core = p.arm.core
    T = np.zeros((p.torque_nodes, 1))
    X = _core.rollout(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), p.X_initial, T, 0.0, 0.0)
    lin = _core.linearise(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), X, T, 0.0, 0.0, 1)
    s = lp_settings(p, SolverOptions(rho=0.1))
    s.Delta_T, s.Delta_m, s.Delta_I, s.elastic = np.array([1.0]), 1.0, 1.0, True
    for rho_elastic, expect in ((0.0, 0.1), (1e3, 1e3)):
        s.rho_elastic = rho_elastic
        lp = _core.assemble_lp(core, lin, s, None)
        ce = lp.col_elastic
        assert np.all(lp.cost[ce:ce + _core.ELASTIC_COLUMNS] == expect)
        assert np.all(lp.cost[lp.col_zeta:lp.col_zeta + 4] == 0.1)
    s.rho_elastic = -1.0
    with pytest.raises(ValueError, match="rho_elastic"):
        _core.assemble_lp(core, lin, s, None)


def test_verification_reports_a_failed_simulation(monkeypatch):
    from flexdlcc import verify as V
    p = rigid_problem(1.0, 1e12, 10)
    T = np.zeros((p.torque_nodes, 1))
    X = _core.rollout(p.arm.core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), p.X_initial, T, 0.0, 0.0)

    def underflow(*a, **k):
        raise RuntimeError("simulate: step size underflow at t = 0.000000")
    monkeypatch.setattr(type(p.arm), "simulate", underflow)
    v = V.verify(p, T, 0.0, 0.0, X)
    assert not v.verified and "re-simulation failed" in v.reasons[0] and "underflow" in v.reasons[0]


def test_auto_mesh_grids():
    from flexdlcc.solver import auto_mesh
    flex = hub_problem(1, 300.0)
    assert auto_mesh(flex.with_set_points(100)) == []
    assert auto_mesh(flex.with_set_points(300)) == [30]
    assert auto_mesh(flex.with_set_points(1000)) == [30, 300]
    assert auto_mesh(flex.with_set_points(10000)) == [30, 300, 3000]
    assert auto_mesh(hub_problem(0, 1.0, m=1000)) == []            # rigid: cheap without
    assert auto_mesh(flex.with_set_points(1000, n_sub=8)) == []     # a fixed n_sub stays put


def test_auto_mesh_reaches_the_direct_fine_grid_answer():
    prob = hub_problem(1, 300.0, m=150)
    direct = flexdlcc.solve(prob, mesh=[], initial_torque="rigid")
    meshed = flexdlcc.solve(prob, initial_torque="rigid")
    for r in (direct, meshed):
        assert r.status == "converged", r.message
        assert r.verified, r.verification.reasons
    assert {h.phase for h in meshed.history} >= {"main", "stage 1/2"}   # m = 30, then m = 150
    assert len(meshed.t) == 151
    assert meshed.settings["mesh"] is None and meshed.settings["mesh_used"] == [30]
    assert direct.settings["mesh_used"] == []
    assert abs(meshed.payload_mass - direct.payload_mass) <= 1e-2 * direct.payload_mass


def test_retry_without_penalty_stages_keeps_the_better_result(monkeypatch):
    """When the default penalty stages end unverified, solve runs again without them and keeps
    the verified result, with both runs in the history (the second renumbered after the first)."""
    import copy
    import flexdlcc.solver.driver as driver
    p = rigid_problem(4.0, 1e12, 10)
    good = flexdlcc.solve(p)
    assert good.converged and good.verified
    bad = flexdlcc.solve(p, verify=False, max_iterations=2)
    assert not bad.verified
    calls = []

    def fake_solve(problem, options):
        calls.append(options.penalty_continuation)
        return copy.deepcopy(good)
    monkeypatch.setattr(driver, "_solve", fake_solve)  # solve() without its refined-model check
    first = copy.deepcopy(bad)
    out = flexdlcc.solver.driver._retry_without_penalty_stages(p, SolverOptions(), first)
    assert calls == [()]
    assert out.verified and out.payload_mass == good.payload_mass
    assert out.iterations == bad.iterations + good.iterations
    assert [h.iteration for h in out.history][bad.iterations] == good.history[0].iteration + bad.iterations
    assert out.history[-1].phase.startswith("retry: ") and "without the penalty stages" in out.message
    # the other way round: a verified first result is kept
    kept = flexdlcc.solver.driver._retry_without_penalty_stages(p, SolverOptions(), copy.deepcopy(good))
    assert kept.verified and "a second solve without the penalty stages ended" in kept.message


def test_penalty_stages_are_capped_at_twice_the_rigid_capacity():
    """At a tiny rho the merit pays for payload far more than it charges for missing the goal;
    the penalty stages are capped at PENALTY_STAGE_CAP x the rigid counterpart's DLCC, and the
    later stages still find the true capacity."""
    from flexdlcc.solver.driver import PENALTY_STAGE_CAP
    p = rigid_problem(4.0, 1e12, 20)
    exact = (4.0 * T_F ** 2 / (4 * THETA_F) - J_ARM) / L ** 2
    r = flexdlcc.solve(p, penalty_continuation=(1e-4,))
    stage = [h.payload_mass for h in r.history if h.phase == "stage 1/2"]
    assert stage and max(stage) <= PENALTY_STAGE_CAP * exact * 1.01
    assert max(stage) > 1.2 * exact   # the exploit the cap stops is real here
    assert r.converged and r.verified and abs(r.payload_mass - exact) / exact < 2e-2


def test_path_start_is_the_discrete_inverse_dynamics_of_the_flexible_arm(monkeypatch):
    """initial_torque='path' on the paper arm: the rollout of its torques passes through the
    path at every grid point, within the motor bounds. What Newton starts from, the interval
    means of the continuous-time path torques (the modes following the path), leaves it by
    3.5 eps_path; the rigid-pose inverse dynamics would leave it by 0.04 rad, 400 x eps_path."""
    from flexdlcc.solver import guesses
    from flexdlcc.sub_steps import path_torques
    p = flexdlcc.cases.paper_two_link_path()
    roll = lambda T: _core.rollout(p.arm.core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), p.X_initial, T, 0.0, 0.0)  # noqa: E731
    T = flexdlcc.solver.initial_torques(p, "path")
    assert np.abs(roll(T)[:, :2] - p.q_path).max() < 1e-9
    assert np.abs(T).max() < 0.5 * p.K1.min()
    monkeypatch.setattr(guesses, "track_path", lambda problem, T_guess, payload_mass=0.0: T_guess)
    assert np.abs(roll(flexdlcc.solver.initial_torques(p, "path"))[:, :2] - p.q_path).max() < 5 * p.eps_path
    assert np.abs(roll(path_torques(p, 0.0))[:, :2] - p.q_path).max() > 100 * p.eps_path


def test_given_path_end_state_is_reported_or_imposed():
    """path_end='report' (default) leaves the final joint speeds and vibration, which the path
    fixes, out of the LP; 'impose' keeps the final-state rows of a free path."""
    rep = flexdlcc.cases.paper_two_link_path()
    imp = flexdlcc.cases.paper_two_link_path(path_end="impose")
    tol = flexdlcc.FinalTolerance()
    assert rep.imposed_final_tolerance == (tol.joint_position, math.inf, math.inf, math.inf)
    assert imp.imposed_final_tolerance == tol.as_tuple()
    assert flexdlcc.cases.paper_two_link().imposed_final_tolerance == tol.as_tuple()
    with pytest.raises(ValueError, match="path_end"):
        flexdlcc.cases.paper_two_link_path(path_end="free")
    groups = {}
    for name, p in (("report", rep), ("impose", imp)):
        T = flexdlcc.solver.initial_torques(p, "path")
        X = _core.rollout(p.arm.core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), p.X_initial, T, 0.0, 0.0)
        lin = _core.linearise(p.arm.core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), X, T, 0.0, 0.0, 1)
        lp = _core.assemble_lp(p.arm.core, lin, lp_settings(p, SolverOptions()), None)
        g = np.asarray(lp.row_group)
        groups[name] = {k: int(np.sum(g == _core.ROW_GROUPS.index(k))) for k in
                        ("final_joint_position", "final_joint_velocity", "final_deflection", "final_deflection_rate")}
    assert groups["report"] == {"final_joint_position": 4, "final_joint_velocity": 0, "final_deflection": 0,
                                "final_deflection_rate": 0}
    assert groups["impose"] == {k: 4 for k in groups["impose"]}
    # The verification reports the groups that are not imposed without judging them.
    ev = flexdlcc.solver.merit.Merit(rep, SolverOptions())
    assert np.isinf(ev.tol[2:]).all() and np.isfinite(ev.tol[:2]).all()


def test_paper_given_path_is_verified_and_d_max_lowers_it():
    """The paper's given path (eq. 41), end state reported: every iterate passes through the
    path (the steps are projected back onto it), the payload climbs past 0.4 kg within 60
    iterations and is verified; d_max = 0.05 m converges to a lower, verified payload that
    the continuous model keeps within d_max."""
    p = flexdlcc.cases.paper_two_link_path()
    r = flexdlcc.solve(p, max_iterations=60)
    assert r.verified, r.verification.reasons
    assert 0.4 < r.payload_mass < 2.0
    assert np.abs(r.states[:, :2] - p.q_path).max() <= p.eps_path * (1 + 1e-6)
    assert r.verification.path_error <= p.eps_path + r.verification.discretisation_gap
    assert r.verification.path_deviation >= r.verification.path_error
    # the end state is reported, and the LP did not impose it
    assert math.isinf(r.verification.final_tolerance["deflection"])
    assert r.verification.final_error["joint_velocity"] > 0
    r5 = flexdlcc.solve(flexdlcc.cases.paper_two_link_path(d_max=0.05))
    assert r5.status == "converged", r5.message
    assert r5.verified, r5.verification.reasons
    assert r5.payload_mass <= r.payload_mass * (1 + 1e-6)
    assert r5.verification.peak_tip_deflection <= 0.05 * 1.001


@pytest.mark.parametrize("scheme", ["euler", "trapezoid", "rk4"])
def test_merit_checks_the_motor_bounds_where_the_lp_does(scheme):
    """The merit's constraint violation takes the motor bounds at the sub-step points the LP
    imposes them on (all by default): the sub-step states are the discrete map's own, and the
    violation is the brute-force maximum over them (above the grid-point one here, where the
    light arm's fast modes ring between the grid points)."""
    arm, motors = flexdlcc.cases.paper_two_link_arm()
    n_sub = 12 if scheme != "euler" else 60  # explicit Euler: h w_max = 0.25 (it grows the mode 3% a step)
    p = flexdlcc.Problem(arm, motors, [0.0, 1.5], [0.4, 1.2], 0.3, 6, scheme=scheme, n_sub=n_sub)
    rng = np.random.default_rng(1)
    T = rng.uniform(-0.7, 0.7, (p.torque_nodes, 2))
    mp = 0.1
    X = _core.rollout(arm.core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), p.X_initial, T, mp, 0.0)
    ev = flexdlcc.solver.merit.Merit(p, SolverOptions())
    # every sub-step by brute force: the same map on a grid n_sub times finer, one sub-step an
    # interval, torques held (or interpolated at the fine nodes when linear)
    if p.linear_torque:
        lam_f = np.arange(n_sub) / n_sub
        Tf = ((1 - lam_f)[None, :, None] * T[:-1, None, :] + lam_f[None, :, None] * T[1:, None, :]).reshape(-1, 2)
        Tf = np.vstack([Tf, T[-1:]])
    else:
        Tf = np.repeat(T, n_sub, axis=0)
    Xf = _core.rollout(arm.core, _core.DiscreteMap(p.scheme_used, 1, p.interval / n_sub), p.X_initial, Tf, mp, 0.0)
    np.testing.assert_allclose(Xf[::n_sub], X, rtol=0, atol=1e-12)
    sub = ev.substep_values(T, mp, 0.0)  # the map's own sub-steps, as the merit reads them
    inner = np.delete(Xf[:-1].reshape(6, n_sub, -1), 0, axis=1)
    n1 = arm.n_coordinates
    np.testing.assert_allclose(sub, np.concatenate([inner[..., :n1], inner[..., n1:n1 + 2]], axis=2), rtol=0, atol=1e-12)
    lam = np.arange(n_sub * 6 + 1) / n_sub
    j = np.minimum(lam.astype(int), 5)
    frac = lam - j
    n1 = arm.n_coordinates
    qd = Xf[:, n1:n1 + 2]
    worst = 0.0
    for side in ((0,), (1,)) if not p.linear_torque else ((0,),):
        if p.linear_torque:
            tau = (1 - frac)[:, None] * T[j] + frac[:, None] * T[np.minimum(j + 1, 6)]
        else:  # a held torque meets the speeds at both ends of its interval
            jj = j if side == (0,) else np.maximum(np.ceil(lam).astype(int) - 1, 0)
            tau = T[np.minimum(jj, 5)]
        worst = max(worst, float((np.abs(tau + p.K2 * qd) - p.K1).max() / p.K1.min()))
    grid_only = flexdlcc.solver.merit.Merit(p, SolverOptions(substep_points=0)).path_violation(X, T, mp, 0.0)
    full = ev.path_violation(X, T, mp, 0.0)
    assert full == pytest.approx(max(worst, 0.0), rel=1e-12, abs=1e-15)
    assert full > grid_only


def test_diverging_automatic_start_falls_back_to_zero_torque():
    """The paper's explicit Euler with one sub-step per interval: the automatic (smooth) start
    diverges; the solve starts from zero torque instead and returns a Result that says so."""
    p = flexdlcc.cases.paper_two_link(scheme="euler", n_sub=1)
    r = flexdlcc.solve(p, max_iterations=3, penalty_continuation=(), tolerance_continuation=())
    assert isinstance(r, flexdlcc.Result)
    assert "started from zero torque" in r.message
    assert r.iterations >= 1
    with pytest.raises(flexdlcc.solver.RolloutError):
        flexdlcc.solve(p, max_iterations=3, initial_torque="smooth", penalty_continuation=(),
                       tolerance_continuation=())


def test_rigid_counterpart_is_solved_once_per_grid():
    """initial_torque='rigid' with a penalty stage: the penalty-stage cap and the initial guess
    share one rigid solve (its iterations appear once in the history)."""
    p = flexdlcc.cases.paper_two_link()
    rigid_alone = flexdlcc.solve(flexdlcc.solver.rigid_counterpart(p), initial_torque="zero", max_iterations=2,
                                 verify=False)
    r = flexdlcc.solve(p, initial_torque="rigid", penalty_continuation=(0.1,), tolerance_continuation=(),
                       max_iterations=2, verify=False)
    assert sum(h.phase == "rigid" for h in r.history) == rigid_alone.iterations


def test_given_path_on_a_fine_grid_goes_through_the_coarse_grid():
    """A flexible link (EI = 300 N m^2) along the quintic path on 120 set points: the automatic
    coarse grid (30 points) first, its torques interpolated and put back onto the finer grid's
    path; converged and verified, following the path, just below the rigid link's closed form
    (K1 / (theta''_max L^2) - J_arm - J_hub) as a flexible arm must."""
    arm = single_link(modes=1, EI=300.0, hub_inertia=HUB)
    p = flexdlcc.Problem(arm, [flexdlcc.Motor(4.0, 1e12)], [0.0], [THETA_F], T_F, 120, path=quintic_tip_path)
    assert flexdlcc.solver.auto_mesh(p) == [30]
    r = flexdlcc.solve(p)
    assert r.status == "converged", r.message
    assert r.verified, r.verification.reasons
    assert r.settings["mesh_used"] == [30]
    assert r.verification.path_error <= p.eps_path + r.verification.discretisation_gap
    peak_acc = 10 * math.sqrt(3) / 3 * THETA_F / T_F ** 2
    rigid = 4.0 / peak_acc / L ** 2 - J_ARM - HUB
    assert 0.9 * rigid < r.payload_mass < rigid * 1.001


def test_minimum_t_final_takes_a_feasible_iterate_as_proof_of_reach(monkeypatch):
    """A trial whose ILP stops at max_iterations after an accepted iterate that meets the goal
    and every constraint has reached the goal: with the payload fixed the LP's objective is
    flat, so not converging says nothing about reachability (it made the bisection answer
    1.42 s for a one-link arm that reaches its goal in 1.0 s). A trial without such an iterate
    is not counted as reached."""
    from types import SimpleNamespace

    import flexdlcc.minimum_time as MT
    from flexdlcc.result import IterationRecord

    def fake_solve(problem, options):
        feasible = problem.t_final >= 0.8  # the goal is reachable from 0.8 s on
        rec = IterationRecord(1, 0.0, 0.0, 0.0, -1.0, 0.0 if feasible else -5.0, 0.0, 1.0, True, 1.0, 1.0,
                              0.0, 0, 0.0, 0.0, 0.0)
        rec.phase = "main"
        stalled = IterationRecord(2, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, -1.0, False, 1.0, 1.0, 0.0, 0, 0.0, 0.0, 0.0)
        stalled.phase = "main"
        return SimpleNamespace(status="max_iterations", history=[rec, stalled])

    monkeypatch.setattr(MT, "solve", fake_solve)
    p = rigid_problem(4.0, 1e12, 20)
    mt = flexdlcc.minimum_t_final(p, 0.0)
    assert mt.t_final is not None and 0.8 <= mt.t_final <= 0.81
    assert mt.t_unreachable < 0.8
    assert all(status == "max_iterations" for _, _, status in mt.trials)


def _lp_at(p, T, mp, step_cost, Delta_T=0.5, Delta_m=0.1):
    core = p.arm.core
    X = _core.rollout(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), p.X_initial, T, mp, 0.0)
    lin = _core.linearise(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), X, T, mp, 0.0, 1)
    s = lp_settings(p, SolverOptions(step_cost=step_cost))
    s.Delta_T, s.Delta_m, s.Delta_I = np.full(p.arm.n_links, Delta_T), Delta_m, 1e-3
    return _core.assemble_lp(core, lin, s, None)


def test_step_cost_columns_are_the_l1_length_of_the_torque_step():
    """With step_cost the LP has one column s >= |T - T^k| per torque node, after every other
    column, costing step_cost x capacity estimate / (stall torque x nodes); at the optimum each
    s is the step itself, and the predicted merit leaves that cost out."""
    from flexdlcc.solver.scales import payload_scale
    from flexdlcc.solver.subproblem import step_cost_paid
    p = rigid_problem(4.0, 1e12, 20)
    T = np.full((20, 1), 0.5)
    plain, lp = _lp_at(p, T, 0.1, 0.0), _lp_at(p, T, 0.1, 1e-2)
    assert plain.col_step == -1 and lp.col_step == plain.n_col
    assert lp.n_col == plain.n_col + 20 and lp.n_row == plain.n_row + 40
    c = lp.col_step
    np.testing.assert_allclose(lp.cost[c:], 1e-2 * payload_scale(p) / (4.0 * 20), rtol=1e-12)
    sol = LpSolver().solve(lp)
    assert sol.status == "optimal"
    step = np.abs(sol.x[lp.col_T:lp.col_T + 20] - T[:, 0])
    np.testing.assert_allclose(sol.x[c:], step, atol=1e-9)
    paid = step_cost_paid(lp, sol.x)
    assert paid == pytest.approx(float(lp.cost[c:] @ step), rel=1e-6, abs=1e-12) and paid > 0
    zeta = sol.x[lp.col_zeta:lp.col_zeta + 4]
    merit_model = sol.x[lp.col_mp] - SolverOptions().rho * zeta.sum()
    assert -sol.objective + paid == pytest.approx(merit_model, abs=1e-9)


def test_step_cost_takes_no_step_where_the_merit_is_flat():
    """At a converged trajectory whose payload sits at payload_max, every feasible torque step
    has the same merit: with the step cost the LP takes none (without it, a vertex of that
    flat optimal face: here 0.5 N m, the move limit)."""
    p = rigid_problem(4.0, 1e12, 20, payload_max=0.2)
    r = flexdlcc.solve(p, progress=False)
    assert r.converged and r.payload_mass == pytest.approx(0.2)
    lp = _lp_at(p, r.torques, r.payload_mass, 1e-3)
    sol = LpSolver().solve(lp)
    assert sol.status == "optimal"
    assert sol.x[lp.col_mp] == pytest.approx(0.2, abs=1e-9)
    assert np.abs(sol.x[lp.col_T:lp.col_T + 20] - r.torques[:, 0]).max() <= 1e-6


def test_unreachable_goal_ends_locally_infeasible_at_the_closed_form_shortfall():
    """A goal beyond bang-bang reach ends lp_infeasible, at the least violation, in a few
    iterations: with |T| <= K1 (K2 = 0) and no payload, the rigid link turns at most
    K1 t_f^2 / (4 J) rest to rest (3 rad here), and any final speed costs more position than
    it buys (scaled slacks, 1 rad = 1 rad/s), so the smallest final-state violation is the
    position shortfall to the 4 rad goal, 1 rad less the final tolerance."""
    K1, goal = 4.0, 4.0
    reach = K1 * T_F ** 2 / (4 * J_ARM)
    problem = flexdlcc.Problem(single_link(), [flexdlcc.Motor(K1, 1e12)], start=[0.0], goal=[goal], t_final=T_F,
                               set_points=200)
    r = flexdlcc.solve(problem)
    assert r.status == "lp_infeasible", r.message
    outcome = r.events[0]
    assert outcome.kind == "locally_infeasible"
    assert r.iterations < 20
    assert r.payload_mass == 0.0
    slack = outcome.data["slack"]
    assert set(slack) == {"joint position"}
    tolerance = problem.imposed_final_tolerance[0]
    assert goal - reach - tolerance <= slack["joint position"] <= goal - reach
    assert r.infeasible_groups == ["final_joint_position"]
    assert "locally infeasible" in r.message and "joint position slack" in r.message
