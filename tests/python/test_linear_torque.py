"""Piecewise-linear torques (Problem(torque='linear')): m + 1 node torques, continuous at the
nodes, through the discrete map (rk4 reads the torque at each stage's time), the LP, the
solver and the verification (simulate(torque='linear'))."""
import numpy as np
import pytest

import flexdlcc
from flexdlcc.cli import _problem_differs
from flexdlcc.problem_file import ProblemFileError, load_problem_file
from flexdlcc.result import plain_data
from flexdlcc.solver import SolverOptions

from _problems import RIGID


def _one_link(torque, set_points=20):
    arm = flexdlcc.Arm([flexdlcc.Link(1.0, 1.0, 300.0, modes=1, hub_inertia=0.1)])
    motor = flexdlcc.Motor(stall_torque=4.0, no_load_speed=float("inf"))
    return flexdlcc.Problem(arm, [motor], start=[0.0], goal=[1.0], t_final=1.0, set_points=set_points, torque=torque)


def test_the_option_and_its_checks():
    p = _one_link("linear")
    assert p.linear_torque and p.torque_nodes == p.set_points + 1 and p.discrete_map.linear_torque
    assert p.describe()["torque"] == "linear" and _one_link(None).describe()["torque"] == "hold"
    assert not _one_link("hold").linear_torque
    with pytest.raises(ValueError, match="torque"):
        _one_link("ramp")
    with pytest.raises(ValueError, match="trapezoid"):
        _one_link("hold").replace(scheme="trapezoid")
    # held torques solved for one problem are not those of the other
    differs = _problem_differs(plain_data(_one_link("hold").describe()), p)  # as result.json holds it
    assert [k for k, _ in differs] == ["torque"]


def test_problem_file_key(tmp_path):
    f = tmp_path / "rigid.toml"
    f.write_text('torque = "linear"\n' + RIGID)
    assert load_problem_file(str(f)).problem.linear_torque
    assert not load_problem_file(str(f), {"torque": "hold"}).problem.linear_torque
    f.write_text('torque = "smooth"\n' + RIGID)
    with pytest.raises(ProblemFileError, match="torque"):
        load_problem_file(str(f))


def test_a_linear_torque_solve_converges_and_verifies_with_linear_torques():
    """The one-link arm of docs/usage.md, m = 20: converged and verified with 21 node torques;
    the verification re-simulates them linear between the nodes, and so does this test."""
    p = _one_link("linear")
    r = flexdlcc.solve(p, SolverOptions(threads=1, progress=False))
    assert r.status == "converged" and r.verification.verified, r.message
    assert r.torques.shape == (p.set_points + 1, 1)
    sim = p.arm.simulate(p.X_initial, p.t, r.torques, r.payload_mass, torque="linear", rtol=1e-9)
    err = np.abs(sim.states[-1] - p.X_final) / p.tolerance_vector()
    assert err.max() <= 1.0, err
    # the same torques held on each interval (the last node dropped) are another motion
    held = p.arm.simulate(p.X_initial, p.t, r.torques[:-1], r.payload_mass, rtol=1e-9)
    assert (np.abs(held.states[-1] - p.X_final) / p.tolerance_vector()).max() > 1.0
