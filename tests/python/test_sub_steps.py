"""n_sub from the map's error against the continuous model (flexdlcc.sub_steps: the 'error'
rule, the 'phase' rule, 'both', the larger of the two, and 'auto', the default: phase on a
flexible arm, error on a rigid one), and where each choice is made, kept and checked during a
solve."""
import json
import tomllib
import types

import numpy as np
import pytest

import flexdlcc
from flexdlcc import _core, sub_steps
from flexdlcc.cases import paper_two_link
from flexdlcc.problem_file import ProblemFileError, parse_problem
from flexdlcc.solver.driver import _refinement
from flexdlcc.sub_steps import ERROR_TARGET, map_error, probe_torques

from _problems import one_link_toml


def _measured(p, n, T, mp=0.0):
    """The largest map_error part of p's map on n sub-steps under T, against Arm.simulate."""
    sim = p.arm.simulate(p.X_initial, p.t, T, mp, p.payload_inertia, torque="linear" if p.linear_torque else "hold",
                         rtol=1e-11, atol=1e-13, samples_per_interval=1)
    X = _core.rollout(p.arm.core, _core.DiscreteMap(p.scheme_used, n, p.interval, "linear" if p.linear_torque else "hold"),
                      p.X_initial, T, mp, p.payload_inertia)
    return max(map_error(p, X, sim.states).values())


def _fast_rigid_two_link():
    link = flexdlcc.Link(1.0, 1.0, 100.0, modes=0)
    arm = flexdlcc.Arm([link, link], tip_mass=0.1)
    return flexdlcc.Problem(arm, [flexdlcc.Motor(2.0, 10.0)] * 2, [0.0, 0.5], [1.0, 1.5], 0.3, 20)


def test_a_rigid_link_in_the_plane_needs_one_sub_step():
    """J q'' = tau with tau held: q is quadratic on every interval, which rk4 integrates
    exactly, so one sub-step is within the target by ten orders of magnitude."""
    arm = flexdlcc.Arm([flexdlcc.Link(1.0, 1.0, 100.0, modes=0, hub_inertia=0.1)], tip_mass=0.1)
    p = flexdlcc.Problem(arm, [flexdlcc.Motor(2.0, 10.0)], [0.0], [1.0], 1.0, 20)
    c = p.sub_step_choice
    assert c.rule == "error" and p.n_sub_used == 1 and c.trials[0][0] == 1 and c.error < 1e-8 * ERROR_TARGET


def test_a_fast_rigid_two_link_motion_gets_the_sub_steps_its_dynamics_need():
    """Two rigid links turning 1 rad in 0.3 s: the centripetal and Coriolis terms make the map
    err; the phase rule (no elastic mode) says 1 sub-step, the error rule measures more, and
    its choice (the default's: 'error' on a rigid arm) is within the target where one sub-step
    is not."""
    p = _fast_rigid_two_link()
    T = probe_torques(p)
    assert p.phase_n_sub == 1 and p.n_sub_used > 1
    assert _measured(p, p.n_sub_used, T) <= ERROR_TARGET < _measured(p, 1, T)


@pytest.mark.parametrize("kw", [dict(), dict(hub_inertia=0.01, modes=2, scheme="radau3")],
                         ids=["paper-rk4", "hubs-2-modes-radau3"])
def test_the_error_rule_meets_its_target_and_the_trial_below_does_not(kw):
    """On the probe, the chosen n_sub's map is within ERROR_TARGET of the continuous model
    (measured here again, at a tighter simulation tolerance); every trial below it is not; the
    last doubling fell at about the scheme's order (the rule's interpolation assumes it)."""
    p = paper_two_link(sub_steps="error", **kw)
    c, T = p.sub_step_choice, probe_torques(p)
    assert c.rule == "error" and c.n_sub == p.n_sub_used
    assert _measured(p, p.n_sub_used, T) <= ERROR_TARGET
    below = [n for n, _ in c.trials if n < c.n_sub]
    assert below and all(_measured(p, n, T) > ERROR_TARGET for n in below)
    doublings = [(a, b) for a, b in zip(c.trials, c.trials[1:]) if b[0] == 2 * a[0]]
    (n_lo, e_lo), (_, e_hi) = doublings[-1]
    assert e_lo / e_hi > 0.5 * 2 ** sub_steps.ORDER[p.scheme_used], c.trials


def test_the_phase_rule_both_rules_and_a_given_n_sub():
    """sub_steps='phase' is the fastest mode's phase rule (136 sub-steps on the paper case), the
    default's on a flexible arm; 'both' is the larger of it and the error rule (the paper case's
    136 meet the error target, so 136, measured once); a given n_sub is used as given."""
    p = paper_two_link(sub_steps="phase")
    assert p.n_sub_used == p.phase_n_sub == 136 and p.sub_step_choice.rule == "phase"
    assert p.n_sub_used == sub_steps.choose_sub_steps("rk4", p.interval, p.w_max, None, p.set_points)[0]
    with pytest.warns(UserWarning, match="rk4 is inaccurate"):
        q = paper_two_link(n_sub=40)
    assert q.n_sub_used == 40 and q.sub_step_choice.rule == "given"
    assert paper_two_link(sub_steps="error").n_sub_used < 136  # the error rule alone needs fewer here
    assert paper_two_link().sub_step_choice == paper_two_link(sub_steps="phase").sub_step_choice
    both = paper_two_link(sub_steps="both").sub_step_choice
    assert both.rule == "both" and both.n_sub == 136 and both.trials[0][0] == 136 and both.met


def test_replace_keeps_the_choice_only_where_the_discretisation_stays():
    """A solver stage's looser tolerances keep the problem's sub-steps (one discretisation for
    the whole continuation); another grid, arm or scheme chooses again."""
    p = paper_two_link(hub_inertia=0.01, sub_steps="error")
    loose = p.replace(final_tolerance=flexdlcc.FinalTolerance(1e-2, 1e-2, 1e-3, 1e-2), d_max=0.1, eps_path=1e-3)
    assert loose.sub_step_choice is p.sub_step_choice and loose.n_sub_used == p.n_sub_used
    finer = p.replace(set_points=60)
    assert finer.sub_step_choice is not p.sub_step_choice
    assert finer.sub_step_choice.trials != p.sub_step_choice.trials
    assert p.replace(sub_steps="phase").sub_step_choice.rule == "phase"


def test_the_choice_is_plain_data_in_the_description():
    d = paper_two_link(sub_steps="both").describe()
    back = json.loads(json.dumps(d))
    assert back["sub_steps"]["rule"] == "both" and back["sub_steps"]["n_sub"] == back["n_sub"]
    assert back["sub_steps"]["target"] == ERROR_TARGET and len(back["sub_steps"]["trials"]) >= 1


def test_bad_rules_name_the_field_and_the_choices():
    with pytest.raises(ValueError, match=r"sub_steps must be one of 'auto', 'both', 'error', 'phase', got 'fast'"):
        paper_two_link(sub_steps="fast")
    with_rule = lambda rule: tomllib.loads(one_link_toml(300.0).replace("t_final", f'sub_steps = "{rule}"\nt_final', 1))  # noqa: E731
    with pytest.raises(ProblemFileError, match="sub_steps"):
        parse_problem(with_rule("fast"), "one.toml")
    assert parse_problem(with_rule("phase"), "one.toml").problem.sub_step_choice.rule == "phase"


def test_a_failed_final_state_refines_n_sub_to_what_the_result_needs():
    """_refinement measures the result's own torques: torques that excite the arm more than the
    probe need more sub-steps than the problem's, and get them in one step; torques the map
    already follows within the target double n_sub (the error is then between the grid points)."""
    p = paper_two_link()
    n = p.n_sub_used
    gentle = types.SimpleNamespace(torques=probe_torques(p), payload_mass=0.0)
    assert _refinement(p, flexdlcc.SolverOptions(), ["final_state"], gentle) == {"n_sub": (n, 2 * n)}
    T = np.zeros((p.set_points, 2))
    T[: p.set_points // 2], T[p.set_points // 2:] = 0.1, -0.1  # bang-bang at 16 % of the stall torque
    harsh = types.SimpleNamespace(torques=T, payload_mass=0.0)
    new = _refinement(p, flexdlcc.SolverOptions(), ["final_state"], harsh)["n_sub"]
    assert new[0] == n and new[1] > n and _measured(p, new[1], T) <= ERROR_TARGET


def test_the_run_measures_its_own_iterate_and_stops_where_the_map_is_outgrown():
    """GridSolver.discretisation_outgrown: on an iterate that meets the rows, at a positive
    payload, it measures the iterate against the continuous model and stops the run
    (not_verified, event discretisation_outgrown) when the error is above OUTGROWN; it
    measures again only when the payload has doubled or CHECK_EVERY iterations have passed; an
    iterate that breaks rows, or a given n_sub, is not measured."""
    from flexdlcc.solver import GridSolver
    from flexdlcc.sub_steps import CHECK_EVERY, OUTGROWN, iterate_error
    p = _fast_rigid_two_link()
    harsh = 3 * probe_torques(p)  # three times the probe's accelerations: the map errs more

    def solver(problem, T, meets_rows=True):
        g = GridSolver(problem, flexdlcc.SolverOptions(progress=False), final_level=True)
        it = g.start(T, 0.2)
        g.iterate_feasible = lambda: meets_rows  # the schedule and the threshold, whatever the rows
        return g, iterate_error(problem, it.X, it.T, it.mp, it.Ip)

    g, error = solver(p, probe_torques(p))
    assert error <= OUTGROWN and not g.discretisation_outgrown(3) and g._checked == (0.2, 3)
    assert not g.discretisation_outgrown(3 + CHECK_EVERY - 1) and g._checked == (0.2, 3)  # not measured
    assert not g.discretisation_outgrown(3 + CHECK_EVERY) and g._checked == (0.2, 3 + CHECK_EVERY)
    g, error = solver(p, harsh)
    assert error > OUTGROWN and g.discretisation_outgrown(3)
    assert g.status == "not_verified" and g.outcome.kind == "discretisation_outgrown"
    assert g.outcome.data["error"] == pytest.approx(error) and g.outcome.data["n_sub"] == p.n_sub_used
    g, _ = solver(p, harsh, meets_rows=False)
    assert not g.discretisation_outgrown(3) and g._checked == (0.0, 0)
    g, _ = solver(p.replace(n_sub=p.n_sub_used), harsh)
    assert not g.discretisation_outgrown(3)  # a given n_sub is the user's


def test_a_run_whose_iterate_outgrows_the_probes_sub_steps_goes_on_finer():
    """The rigid counterpart of examples/three_link_two_modes.toml: the smooth probe is followed
    within 0.003 of the tolerances on one sub-step, but the ILP's iterates are not. The first
    run stops on its own iterate's error and the solve goes on from there on the sub-steps
    that iterate needs (measured on it, more than one)."""
    import pathlib
    from flexdlcc.problem_file import load_problem_file
    from flexdlcc.problem import rigid_counterpart
    root = pathlib.Path(__file__).resolve().parents[2]
    p = rigid_counterpart(load_problem_file(str(root / "examples" / "three_link_two_modes.toml")).problem)
    assert p.sub_step_choice.rule == "error" and p.n_sub_used == 1 and p.sub_step_choice.error < 0.01
    r = flexdlcc.solve(p, max_iterations=30, refine_sub_steps=1, progress=False)
    refined = next(e for e in r.events if e.kind == "sub_steps_refined")
    assert refined.data["n_sub"][0] == 1 and refined.data["n_sub"][1] > 1
    assert refined.data["reasons"][0].startswith("stopped at iteration")
    assert "error on its trajectory" in refined.data["reasons"][0] and "on n_sub = 1 " in refined.data["reasons"][0]
    first = [h for h in r.history if h.phase == "n_sub 1"]
    assert 0 < len(first) < 30  # stopped before its iteration limit


def test_a_map_that_diverges_or_never_meets_the_target_is_said_not_used(monkeypatch):
    """A trial whose rollout diverges (RuntimeError, or ValueError for a non-finite state)
    counts as an infinite error; torques the map meets nowhere up to MAX_TRIAL give the phase
    rule's n_sub (at least n_min) with the reason, not MAX_TRIAL sub-steps."""
    p = paper_two_link()
    c = sub_steps.by_error(p, np.full((p.set_points, 2), 1e3), 0.0, n_min=1)
    assert c.trials[0][1] == float("inf") and c.n_sub == p.phase_n_sub and not c.met
    assert c.error is None and "stays above 0.05" in c.note and c.trials[-1][0] == sub_steps.MAX_TRIAL

    def nan_state(*args):
        raise ValueError("X[3] must be finite, got nan")
    monkeypatch.setattr(sub_steps._core, "rollout", nan_state)
    c = sub_steps.by_error(p, probe_torques(p), 0.0, n_min=p.phase_n_sub)
    assert all(e == float("inf") for _, e in c.trials) and c.n_sub == p.phase_n_sub and not c.met
