"""The refined-model verification (issue 16 item 1): every result re-simulated on the same arm
with two more modes per link, judged against the problem's own tolerances."""
import json
import math
import warnings

import numpy as np
import pytest

import flexdlcc
from flexdlcc import Arm, FinalTolerance, Link, Motor, Problem, Result
from flexdlcc.cli import main
from flexdlcc.verify import refined_arm, verify_refined

from _problems import one_link_toml

# A light one-link arm: no hub, EI 30 N m^2, a 0.1 kg end effector. Its one-mode result
# (0.39 kg, 10 set points) verifies; on three modes the held torque steps ring the link's
# pivoting mode and the joint ends at ~5 rad/s instead of rest.
LIGHT_TOML = one_link_toml(30.0, name="light-one-link", solver="max_iterations = 150")


def light_problem():
    arm = Arm([Link(1.0, 1.0, 30.0, modes=1)], tip_mass=0.1)
    return Problem(arm, [Motor(4.0, 20.0)], start=[0.0], goal=[1.0], t_final=1.0, set_points=10)


@pytest.fixture(scope="module")
def light():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = flexdlcc.solve(light_problem(), max_iterations=450)  # converges in ~180
    return r, [str(w.message) for w in caught]


def test_refined_arm_adds_two_modes_to_flexible_links_only():
    arm = Arm([Link(1.0, 1.0, 30.0, modes=1), Link(1.0, 1.0, 30.0, modes=0)])
    assert [l.modes for l in refined_arm(arm).links] == [3, 0]
    assert refined_arm(arm, 0) is None
    assert refined_arm(Arm([Link(1.0, 1.0, 30.0, modes=0)])) is None


def test_heavy_hub_stiff_arm_passes_the_refined_check():
    # Hub inertia 0.3 kg m^2 (0.9 of the link's own), EI 3000 N m^2: the higher modes barely
    # move the joint, and the 3-mode end state stays within the problem's tolerances.
    arm = Arm([Link(1.0, 1.0, 3000.0, modes=1, hub_inertia=0.3)], tip_mass=0.1)
    p = Problem(arm, [Motor(4.0, 20.0)], start=[0.0], goal=[1.0], t_final=1.0, set_points=10,
                final_tolerance=FinalTolerance(1e-3, 2e-2, 1e-3, 3e-2))
    r = flexdlcc.solve(p, max_iterations=150)
    assert r.converged and r.verified, r.message
    ref = r.verification.refined
    assert ref is not None and ref.modes == [3]
    assert ref.verified, ref.reasons
    for g, e in ref.final_error.items():
        assert e <= ref.final_tolerance[g], (g, e)
    assert ref.worst_torque_violation <= ref.torque_violation_allowed
    assert ref.tip_deviation < 1e-3 and ref.joint_speed <= 2e-2


def test_light_arm_rings_on_the_refined_model_and_is_flagged(light):
    r, caught = light
    # The optimised model's result stands: converged and verified on one mode.
    assert r.converged and r.verified, r.message
    ref = r.verification.refined
    assert ref.modes == [3]
    assert not ref.verified
    assert ref.joint_speed > 1.0 and ref.final_error["joint_velocity"] > ref.final_tolerance["joint_velocity"]
    assert any("joint_velocity" in s for s in ref.reasons)
    assert any("refined model" in m for m in caught), caught
    # With zero extra modes nothing is refined; the normal check is unchanged.
    p = light_problem()
    v = flexdlcc.verify.verify(p, r.torques, r.payload_mass, r.payload_inertia, r.states, refined_modes=0)
    assert v.refined is None and v.verified


def test_refined_simulation_starts_at_rest_and_matches_a_direct_simulation(light):
    r, _ = light
    p = light_problem()
    ref = verify_refined(p, r.torques, r.payload_mass, r.payload_inertia)
    arm3 = refined_arm(p.arm)
    X0 = np.zeros(arm3.n_state)
    sim = arm3.simulate(X0, p.t, r.torques, r.payload_mass, r.payload_inertia, rtol=1e-9)
    qd = sim.states[-1, arm3.n_coordinates]
    # two adaptive integrations at rtol 1e-9 on different output grids of a ringing arm
    assert math.isclose(ref.joint_speed, abs(qd), rel_tol=1e-5)
    assert math.isclose(ref.final_error["joint_position"], abs(sim.states[-1, 0] - 1.0), rel_tol=1e-6, abs_tol=1e-12)


def test_refined_fields_round_trip_through_result_json(light, tmp_path):
    r, _ = light
    d = json.loads(r.to_json())
    assert d["verification"]["refined"]["verified"] is False
    assert d["verification"]["refined"]["modes"] == [3]
    for path in (str(tmp_path / "r.json"), str(tmp_path / "dir")):
        back = Result.load(r.save(path)).verification.refined
        assert back == r.verification.refined


def test_cli_summary_shows_the_refined_line(tmp_path, capsys):
    f = tmp_path / "light.toml"
    f.write_text(LIGHT_TOML)
    main(["solve", str(f), "--no-plots"])
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0].startswith("capacity") and "verified on the optimised model only" in lines[0], out
    line = [l for l in lines if l.startswith("refined model (3 modes)")]
    assert line, out
    assert "does NOT hold with saturating motors" in line[0] and "residual vibration" in line[0]
    command = [l for l in lines if l.startswith("refined command")]
    assert command and "NOT verified" in command[0] and "joint speed" in command[0]


def test_light_arm_does_not_hold_at_the_tip(light):
    # On three modes with saturating motors the tip ends 2.7 mm from the goal and rings up to
    # 3.7 mm after t_f, against the 1.1 mm the final tolerances allow at the tip.
    r, caught = light
    ref = r.verification.refined
    assert not ref.holds and r.verdict == flexdlcc.Verdict.OPTIMISED_MODEL_ONLY
    assert ref.tip_tolerance == pytest.approx(1e-3 * 1.0 + 1e-4)
    assert ref.delivered_tip_deviation > ref.tip_tolerance and ref.tip_residual_vibration > ref.tip_tolerance
    assert ref.tip_residual_vibration >= ref.delivered_tip_deviation  # the window starts at t_f
    assert "final_state" in ref.holds_failed and len(ref.holds_reasons) == 2
    assert any("saturating motors" in m and "tip" in m for m in caught), caught
    # the motors saturate: the command exceeds their bounds on the refined model
    assert ref.worst_torque_violation > 1.0


def test_tip_tolerances_are_the_final_tolerances_at_the_tip():
    from flexdlcc.verify import tip_tolerances
    link = lambda length, modes: Link(length, 1.0, 30.0, modes=modes)  # noqa: E731
    arm = Arm([link(1.0, 1), link(0.5, 2), link(0.25, 0)])
    p = Problem(arm, [Motor(4.0, 20.0)] * 3, start=[0.0, 0.0, 0.0], goal=[0.1, 0.1, 0.1], t_final=1.0, set_points=4,
                final_tolerance=FinalTolerance(1e-3, 2e-3, 1e-4, 3e-3))
    # joint 1 is 1.75 m from the tip, joint 2 0.75 m, joint 3 0.25 m; two flexible links
    pos, speed = tip_tolerances(p)
    assert pos == pytest.approx(1e-3 * 2.75 + 2 * 1e-4)
    assert speed == pytest.approx(2e-3 * 2.75 + 2 * 3e-3)


def test_residual_vibration_of_a_link_on_a_heavy_hub_is_its_modal_amplitude():
    # A hub of 1e4 kg m^2 holds the joint still: a tip deflected by 1 mm at rest rings about the
    # goal point with that amplitude (the mode shape is 1 at the tip), and nothing drifts.
    from flexdlcc.verify import slowest_elastic_frequency, tip_residual_vibration
    arm = Arm([Link(1.0, 1.0, 30.0, modes=1, hub_inertia=1e4)])
    X = np.array([0.3, 1e-3, 0.0, 0.0])
    goal = arm.tip_position([0.3, 0.0])
    assert tip_residual_vibration(arm, X, np.array([0.3]), goal, 0.0, 0.0) == pytest.approx(1e-3, rel=1e-3)
    # the window is two periods of the clamped-free mode, beta_1^2 sqrt(EI / (mu L^4))
    assert slowest_elastic_frequency(arm, X[:2], 0.0, 0.0) == pytest.approx(1.87510407 ** 2 * math.sqrt(30.0),
                                                                           rel=1e-3)


def test_saturating_motors_deliver_their_torque_speed_line():
    # A rigid link, J = 0.1 + 1/3 kg m^2, commanded 10 N m from rest by a motor of K1 = 4 N m,
    # K2 = 0.2 N m s/rad: J qd' = K1 - K2 qd, so qd(t) = K1 / K2 (1 - exp(-K2 t / J)).
    arm = Arm([Link(1.0, 1.0, 30.0, modes=0, hub_inertia=0.1)])
    J = 0.1 + 1.0 / 3.0
    motor = Motor(4.0, 20.0)
    t = np.linspace(0.0, 1.0, 3)
    sim = arm.simulate([0.0, 0.0], t, [[10.0], [10.0]], rtol=1e-12, samples_per_interval=4, motors=[motor])
    qd = sim.states[:, 1]
    exact = 4.0 / 0.2 * (1 - np.exp(-0.2 * sim.t / J))
    np.testing.assert_allclose(qd, exact, rtol=1e-9, atol=1e-12)
    free = arm.simulate([0.0, 0.0], t, [[10.0], [10.0]], rtol=1e-12, samples_per_interval=4)
    np.testing.assert_allclose(free.states[:, 1], 10.0 * free.t / J, rtol=1e-9, atol=1e-12)
    # within the line the motor delivers the command
    inside = arm.simulate([0.0, 0.0], t, [[1.0], [1.0]], rtol=1e-12, motors=[motor])
    np.testing.assert_allclose(inside.states[:, 1], 1.0 * inside.t / J, rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="motors must be 1 flexdlcc.Motor"):
        arm.simulate([0.0, 0.0], t, [[1.0], [1.0]], motors=[motor, motor])


def test_a_run_stopped_early_returns_a_lower_bound_not_the_capacity(tmp_path, capsys):
    """The stiff link stopped after three iterations: its iterate verifies, so the arm carries
    at least that payload, and the API, result.json and the summary say so; the converged run
    carries more and is the capacity."""
    from flexdlcc import cases
    early = flexdlcc.solve(cases.stiff_one_link(), progress=False, max_iterations=3)
    full = flexdlcc.solve(cases.stiff_one_link(), progress=False)
    assert early.status == "max_iterations" and early.verified
    assert early.verdict == flexdlcc.Verdict.LOWER_BOUND and not early.verdict.is_capacity
    assert full.verdict == flexdlcc.Verdict.HOLDS and full.verdict.is_capacity
    assert early.payload_mass <= full.payload_mass
    back = Result.load(early.save(str(tmp_path / "early")))
    assert back.verdict == flexdlcc.Verdict.LOWER_BOUND
    assert json.loads(early.to_json())["verdict"] == "lower_bound"
    code = main(["case", "stiff-one-link", "--max-iterations", "3", "--quiet"])
    assert code == 1
    main(["case", "stiff-one-link", "--max-iterations", "3"])
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("capacity") and ">= 0.367" in first and "lower bound" in first
    assert "the run ended max_iterations" in first
