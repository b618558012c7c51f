"""Global search over initial guesses (SolverOptions.starts): every start solved on its own,
in worker processes or in this one, the best result returned and the others reported."""
import json
import pickle
import sys

import numpy as np
import pytest

import flexdlcc
from flexdlcc import _core
from flexdlcc import cases
from flexdlcc.solver import SolverOptions, initial_torques

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from test_ilp import rigid_problem  # noqa: E402


def test_arm_and_problem_pickle_to_the_same_model():
    p = cases.paper_two_link()
    q = pickle.loads(pickle.dumps(p))
    z = np.array([0.1, 0.7, 1e-3, -2e-3])
    np.testing.assert_array_equal(_core.mass_matrix(q.arm.core, z, 0.1, 0.0), _core.mass_matrix(p.arm.core, z, 0.1, 0.0))
    np.testing.assert_array_equal(q.X_final, p.X_final)
    assert q.set_points == p.set_points and q.arm.links == p.arm.links


def test_random_start_is_seeded_and_within_the_motor_bounds():
    p = rigid_problem(4.0, 1e12, 20)
    a, b = initial_torques(p, "random:3"), initial_torques(p, "random:3")
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, initial_torques(p, "random:4"))
    np.testing.assert_array_equal(initial_torques(p, "random"), initial_torques(p, "random:0"))
    assert a.shape == (20, 1) and np.abs(a).max() <= 0.5 * 4.0 and np.abs(a).std() > 0.1
    with pytest.raises(ValueError, match="seed"):
        initial_torques(p, "random:x")


def test_starts_returns_the_best_and_reports_every_start(tmp_path):
    p = rigid_problem(4.0, 3.0, 20)
    starts = ["zero", "smooth", "random:1"]
    r = flexdlcc.solve(p, starts=starts, start_workers=2, progress=False)
    assert [d["start"] for d in r.starts] == starts
    assert sum(d["returned"] for d in r.starts) == 1
    mine = next(d for d in r.starts if d["returned"])
    assert mine["payload_mass"] == r.payload_mass and mine["status"] == r.status
    assert r.verified
    # the best verified payload of all the starts (all converge here, to within 1 %)
    best = max(d["payload_mass"] for d in r.starts if d["verified"])
    assert r.payload_mass == pytest.approx(best, rel=1e-2)
    assert "best of 3 starts" in r.message
    # each start alone gives what the pool gave
    for d, how in zip(r.starts, starts):
        alone = flexdlcc.solve(p, initial_torque=how, progress=False)
        assert alone.payload_mass == pytest.approx(d["payload_mass"], rel=1e-12)
        assert alone.status == d["status"]
    r.save(str(tmp_path / "res"))
    saved = json.loads((tmp_path / "res" / "result.json").read_text())
    assert saved["starts"] == json.loads(json.dumps(r.starts))
    assert flexdlcc.Result.load(str(tmp_path / "res")).starts == saved["starts"]
    assert saved["settings"]["starts"] == starts


def test_starts_in_this_process_equal_the_pool():
    p = rigid_problem(4.0, 3.0, 12)
    a = flexdlcc.solve(p, starts=["smooth", "random:2"], start_workers=1, progress=False)
    b = flexdlcc.solve(p, starts=["smooth", "random:2"], start_workers=2, progress=False)
    assert [d["payload_mass"] for d in a.starts] == [d["payload_mass"] for d in b.starts]
    np.testing.assert_array_equal(a.torques, b.torques)


@pytest.mark.parametrize("bad, match", [("zero", "non-empty list"), ([], "non-empty list"),
                                        (["zero", "nope"], r"starts\[1\]"), (["random:"], r"starts\[0\]"),
                                        (["random:-1"], r"starts\[0\]")])
def test_bad_starts_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        SolverOptions(starts=bad)


def test_start_workers_must_be_positive():
    with pytest.raises(ValueError, match="start_workers"):
        SolverOptions(starts=["zero"], start_workers=0)


ONE_LINK = """
name = "one-link"
t_final = 1.0
set_points = 12
[[arm.links]]
length = 1.0
mass_per_length = 1.0
EI = 1.0
modes = 0
[motors]
stall_torque = 4.0
no_load_speed = 3.0
[start]
q = [0.0]
[goal]
q = [1.0]
"""


def test_cli_starts(tmp_path):
    import subprocess
    f = tmp_path / "one.toml"
    f.write_text(ONE_LINK)
    run = lambda *a: subprocess.run([sys.executable, "-m", "flexdlcc", "solve", str(f), *a],  # noqa: E731
                                    capture_output=True, text=True, timeout=300)
    p = run("--starts", "zero,random:1", "--json", "--quiet")
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert [d["start"] for d in s["starts"]] == ["zero", "random:1"] and s["verified"]
    bad = run("--starts", "zero,nope", "--quiet")
    assert bad.returncode == 2 and "starts[1]" in bad.stderr


def test_auto_on_heavy_hubs_starts_from_zero_and_falls_back_to_the_rigid_solution():
    """initial_torque 'auto' on heavy hubs: zero torque. On the stiff one-link arm with a 0.3
    kg m^2 hub that run ends locally infeasible (0.624 kg, the torques bang-bang but for one
    interval); the solve goes on from the rigid counterpart's solution, where it converges
    and verifies as the rigid start alone does. A zero start that verifies is kept as it is."""
    arm = flexdlcc.Arm([flexdlcc.Link(1.0, 1.0, 3000.0, modes=1, hub_inertia=0.3)], tip_mass=0.1)
    p = flexdlcc.Problem(arm, [flexdlcc.Motor(4.0, 20.0)], start=[0.0], goal=[1.0], t_final=1.0, set_points=10,
                         final_tolerance=flexdlcc.FinalTolerance(1e-3, 2e-2, 1e-3, 3e-2))
    zero = flexdlcc.solve(p, initial_torque="zero", progress=False)
    rigid = flexdlcc.solve(p, initial_torque="rigid", progress=False)
    auto = flexdlcc.solve(p, progress=False)
    assert zero.status == "lp_infeasible" and not zero.verified
    assert rigid.converged and rigid.verified
    assert auto.converged and auto.verified, auto.message
    assert auto.payload_mass == pytest.approx(rigid.payload_mass, rel=1e-9)
    event = next(e for e in auto.events if e.kind == "retry_from_rigid")
    assert event.data["kept"] == "retry" and event.data["other"]["status"] == "lp_infeasible"
    assert "solved again from the rigid counterpart's solution" in auto.message
    assert auto.iterations == zero.iterations + rigid.iterations
    assert [h.iteration for h in auto.history] == list(range(1, auto.iterations + 1))
    assert {h.phase for h in auto.history[zero.iterations:]} == {"rigid start: rigid", "rigid start: main"}
    heavy = cases.paper_two_link(d_max=0.05, hub_inertia=0.01)
    r = flexdlcc.solve(heavy, progress=False)
    assert r.converged and r.verified and not any(e.kind == "retry_from_rigid" for e in r.events)
    zero = flexdlcc.solve(heavy, initial_torque="zero", progress=False)
    assert r.payload_mass == pytest.approx(zero.payload_mass, rel=1e-12)
