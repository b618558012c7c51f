"""Bit-for-bit reproducibility across C++ linearisation thread counts.

The linearisation splits the m intervals over threads (cpp/src/discretisation.cpp); every
interval is computed independently into its own columns, so the thread count must not change a
single bit of the Jacobians, and hence of the LP, its HiGHS solution and the whole ILP run.
"""
import numpy as np
import pytest

import flexdlcc
from flexdlcc import _core
from flexdlcc.solver import SolverOptions


def _two_link_problem(m=12):
    arm = flexdlcc.Arm([flexdlcc.Link(1.0, 1.0, 30.0, modes=1, hub_inertia=0.1),
                        flexdlcc.Link(0.8, 1.0, 20.0, modes=1)], tip_mass=0.1)
    motors = [flexdlcc.Motor(4.0, 1e12), flexdlcc.Motor(2.0, 1e12)]
    return flexdlcc.Problem(arm, motors, start=[0.0, 0.5], goal=[1.0, 0.0], t_final=1.0, set_points=m)


def _one_link_problem(m=40):
    arm = flexdlcc.Arm([flexdlcc.Link(1.0, 1.0, 300.0, modes=1, hub_inertia=0.1)])
    return flexdlcc.Problem(arm, [flexdlcc.Motor(4.0, 1e12)], [0.0], [1.0], 1.0, m, d_max=0.05)


def _same(a, b):
    assert a.status == b.status
    assert a.payload_mass == b.payload_mass
    assert a.payload_inertia == b.payload_inertia
    assert np.array_equal(a.torques, b.torques)
    assert np.array_equal(a.states, b.states)
    assert len(a.history) == len(b.history)
    assert [h.payload_mass for h in a.history] == [h.payload_mass for h in b.history]
    if a.verification is not None:
        assert a.verification.final_error == b.verification.final_error
        assert a.verification.peak_tip_deflection == b.verification.peak_tip_deflection


@pytest.mark.parametrize("make, form, iters", [(_one_link_problem, "sparse", 15), (_two_link_problem, "condensed", 4)])
def test_thread_count_does_not_change_the_result(make, form, iters):
    problem = make()
    assert problem.set_points >= 8  # below 8 intervals the linearisation runs single-threaded
    base = dict(initial_torque="rigid", max_iterations=iters, form=form, progress=False)
    one = flexdlcc.solve(problem, SolverOptions(threads=1, **base))
    two = flexdlcc.solve(problem, SolverOptions(threads=2, **base))
    assert len(one.history) > 1, "the run must iterate for the comparison to mean anything"
    assert np.all(np.isfinite(one.torques)) and np.isfinite(one.payload_mass)
    _same(one, two)
    # 0 = all cores, and more threads than intervals (clamped to m)
    if make is _one_link_problem:
        for th in (0, 64):
            _same(one, flexdlcc.solve(problem, SolverOptions(threads=th, **base)))


def test_linearisation_bit_identical_across_threads():
    problem = _two_link_problem(m=24)
    arm = problem.arm
    rng = np.random.default_rng(3)
    T = 0.05 * rng.standard_normal((problem.set_points, arm.n_links))
    X1 = np.zeros(arm.n_state)
    X1[: arm.n_links] = problem.q_start
    n_sub, Omega = problem.n_sub_used, problem.interval
    Xs = _core.rollout(arm.core, _core.DiscreteMap("rk4", n_sub, Omega), X1, T, 0.2, 0.0)
    ref = _core.linearise(arm.core, _core.DiscreteMap("rk4", n_sub, Omega), Xs, T, 0.2, 0.0, 1)
    for th in (2, 3, 5, 24, 100):
        lin = _core.linearise(arm.core, _core.DiscreteMap("rk4", n_sub, Omega), Xs, T, 0.2, 0.0, th)
        for name in ("psi_x", "psi_p", "next_states", "affine_terms"):
            assert np.array_equal(getattr(lin, name), getattr(ref, name)), (th, name)
