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

# A light one-link arm: no hub, EI 30 N m^2, a 0.1 kg end effector. Its one-mode result
# (0.39 kg, 10 set points) verifies; on three modes the held torque steps ring the link's
# pivoting mode and the joint ends at ~5 rad/s instead of rest.
LIGHT_TOML = """
name = "light-one-link"
t_final = 1.0
set_points = 10
[arm]
tip_mass = 0.1
[[arm.links]]
length = 1.0
mass_per_length = 1.0
EI = 30.0
modes = 1
[motors]
stall_torque = 4.0
no_load_speed = 20.0
[start]
q = [0.0]
[goal]
q = [1.0]
[solver]
max_iterations = 150
"""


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
    line = [l for l in out.splitlines() if l.startswith("refined model (3 modes)")]
    assert line, out
    assert "NOT verified" in line[0] and "joint speed" in line[0]
