"""Input validation: bad input raises ValueError naming the offending field -- never a crash,
a TypeError from the binding layer, or a silent NaN."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import flexdlcc
from flexdlcc import Arm, Link, Motor, _core

NAN, INF = float("nan"), float("inf")
GOOD_LINK = dict(length=1.0, mass_per_length=1.0, EI=1.0, modes=1)


def link(**kw):
    return Link(**{**GOOD_LINK, **kw})


@pytest.fixture(scope="module")
def arm():
    return Arm([link(hub_mass=0.1), link(modes=2, damping_ratio=0.02)], tip_mass=0.1, gravity=(0.0, -9.81))


def raises_naming(field, fn, *args, **kwargs):
    with pytest.raises(ValueError) as exc:
        fn(*args, **kwargs)
    assert field in str(exc.value), f"message does not name {field!r}: {exc.value}"
    return str(exc.value)


# ---- model description -------------------------------------------------------------------
@pytest.mark.parametrize("field", ["length", "mass_per_length", "EI"])
@pytest.mark.parametrize("value", [0.0, -1.0, -1e-300, NAN, INF, -INF, np.float64(NAN)])
def test_link_positive_fields(field, value):
    raises_naming(field, link, **{field: value})


@pytest.mark.parametrize("field", ["hub_mass", "hub_inertia", "damping_ratio"])
@pytest.mark.parametrize("value", [-1e-12, -1.0, NAN, INF])
def test_link_non_negative_fields(field, value):
    raises_naming(field, link, **{field: value})


@pytest.mark.parametrize("field", ["length", "mass_per_length", "EI", "hub_mass", "hub_inertia", "damping_ratio"])
@pytest.mark.parametrize("value", [True, False, "1.0", None, [1.0], 1 + 0j, np.array([1.0])])
def test_link_fields_must_be_real_numbers(field, value):
    msg = raises_naming(field, link, **{field: value})
    assert "real number" in msg


@pytest.mark.parametrize("value", [-1, _core.MAX_MODES_PER_LINK + 1, 1000, np.int64(-2)])
def test_link_modes_range(value):
    msg = raises_naming("modes", link, modes=value)
    assert str(_core.MAX_MODES_PER_LINK) in msg


@pytest.mark.parametrize("value", [1.0, 1.5, True, "1", None, NAN])
def test_link_modes_must_be_integer(value):
    msg = raises_naming("modes", link, modes=value)
    assert "integer" in msg


def test_link_valid_edge_values_are_accepted():
    assert link(modes=0).modes == 0
    assert link(modes=_core.MAX_MODES_PER_LINK).modes == _core.MAX_MODES_PER_LINK
    assert link(modes=np.int64(2)).modes == 2
    assert link(hub_mass=0, hub_inertia=0, damping_ratio=0).hub_mass == 0.0
    assert isinstance(link(length=2).length, float)


@pytest.mark.parametrize("length", [1e150, 1e-150])
def test_link_parameters_overflowing_double_precision(length):
    raises_naming("links[0]", Arm, [link(length=length)])


@pytest.mark.parametrize("kwargs, field", [
    (dict(tip_mass=-1.0), "tip_mass"), (dict(tip_mass=NAN), "tip_mass"), (dict(tip_mass=True), "tip_mass"),
    (dict(tip_inertia=-1e-9), "tip_inertia"), (dict(tip_inertia=INF), "tip_inertia"), (dict(tip_inertia="0"), "tip_inertia"),
    (dict(gravity=(1.0,)), "gravity"), (dict(gravity=(0.0, 0.0, -9.81)), "gravity"), (dict(gravity=(NAN, 0.0)), "gravity"),
    (dict(gravity=(0.0, -INF)), "gravity"), (dict(gravity="ab"), "gravity"), (dict(gravity=(True, False)), "gravity"),
    (dict(gravity=("0", "-9.81")), "gravity"), (dict(gravity=(1j, 0)), "gravity"), (dict(gravity=None), "gravity"),
])
def test_arm_fields(kwargs, field):
    raises_naming(field, Arm, [link()], **kwargs)


@pytest.mark.parametrize("links", [[], [1.0], [link(), "link"], link(), None])
def test_arm_links(links):
    raises_naming("links", Arm, links)


def test_arm_from_dict_validates():
    raises_naming("EI", Arm.from_dict, {"links": [{**GOOD_LINK, "EI": -2.0}]})


@pytest.mark.parametrize("args, field", [((0.0, 1.0), "stall_torque"), ((-1.0, 1.0), "stall_torque"),
                                         ((1.0, 0.0), "no_load_speed"), ((1.0, NAN), "no_load_speed"),
                                         ((True, 1.0), "stall_torque"), ((1.0, "3.5"), "no_load_speed")])
def test_motor_fields(args, field):
    raises_naming(field, Motor, *args)


@pytest.mark.parametrize("qdot", [NAN, [0.0, INF], True, "1", [[0.0, NAN]]])
def test_motor_torque_bounds_speed(qdot):
    raises_naming("qdot", Motor(0.63, 3.5).torque_bounds, qdot)


def test_link_index(arm):
    for i in (-1, 2, 1.0, True, "0"):
        raises_naming("link index", arm.link_constants, i)


# ---- states, torques, payload --------------------------------------------------------------
def bad_vectors(n):
    """(value, message fragment) pairs for a vector that must have length n."""
    ok = np.zeros(n)
    return [
        (np.zeros(n - 1), "shape"), (np.zeros(n + 1), "shape"), (np.zeros((n, 1)), "shape"), (0.0, "shape"),
        (np.r_[ok[:-1], NAN], "finite"), (np.r_[INF, ok[1:]], "finite"), (np.r_[ok[:-1], -INF], "finite"),
        ([True] * n, "real numbers"), ([0.0] * (n - 1) + [False], "real numbers"), (["0"] * n, "real numbers"),
        (ok + 1j, "real numbers"), (None, "real numbers"), ([[0.0], [0.0, 1.0]], "real numbers"),
    ]


def _vector_calls(arm):
    n, n1, ns = arm.n_links, arm.n_coordinates, arm.n_state
    z, X, tau = np.zeros(n1), np.zeros(ns), np.zeros(n)
    return [
        ("z", n1, lambda v: arm.mass_matrix(v)),
        ("z", n1, lambda v: arm.inverse_dynamics(v, z, z)),
        ("zdot", n1, lambda v: arm.inverse_dynamics(z, v, z)),
        ("zddot", n1, lambda v: arm.inverse_dynamics(z, z, v)),
        ("z", n1, lambda v: arm.static_stiffness(v)),
        ("z", n1, lambda v: arm.potential_energy(v)),
        ("z", n1, lambda v: arm.tip_position(v)),
        ("z", n1, lambda v: arm.tip_jacobian(v)),
        ("z", n1, lambda v: arm.tip_angle(v)),
        ("z", n1, lambda v: arm.tip_deviation(v)),
        ("z", n1, lambda v: arm.joint_positions(v)),
        ("z", n1, lambda v: arm.link_shape(v)),
        ("z", n1, lambda v: arm.natural_frequencies(v)),
        ("z", n1, lambda v: arm.max_natural_frequency(v)),
        ("X", ns, lambda v: arm.state_derivative(v, tau)),
        ("tau", n, lambda v: arm.state_derivative(X, v)),
        ("X", ns, lambda v: arm.state_derivative_jacobians(v, tau)),
        ("tau", n, lambda v: arm.state_derivative_jacobians(X, v)),
        ("X", ns, lambda v: arm.kinetic_energy(v)),
        ("X", ns, lambda v: arm.energy(v)),
        ("X", ns, lambda v: arm.discrete_map(v, tau, interval=0.01)),
        ("Ta", n, lambda v: arm.discrete_map(X, v, interval=0.01)),
        ("Tb", n, lambda v: arm.discrete_map(X, tau, v, scheme="trapezoid", interval=0.01)),
        ("X1", ns, lambda v: arm.rollout(v, np.zeros((2, n)), interval=0.01)),
        ("X0", ns, lambda v: arm.simulate(v, [0.0, 0.01], np.zeros((1, n)))),
    ]


def test_vectors_shape_finiteness_type(arm):
    count = 0
    for field, size, call in _vector_calls(arm):
        for value, fragment in bad_vectors(size):
            if field == "Tb" and value is None:
                continue  # Tb = None means "same as Ta" (held torque)
            msg = raises_naming(field, call, value)
            assert fragment in msg, (field, value, msg)
            count += 1
        call(np.zeros(size))  # and the good value passes
    assert count > 300


@pytest.mark.parametrize("mp, Ip, field", [(-1.0, 0.0, "payload_mass"), (NAN, 0.0, "payload_mass"),
                                           (INF, 0.0, "payload_mass"), (True, 0.0, "payload_mass"),
                                           ("1", 0.0, "payload_mass"), (0.0, -1e-9, "payload_inertia"),
                                           (0.0, NAN, "payload_inertia"), (0.0, [0.1], "payload_inertia")])
def test_payload(arm, mp, Ip, field):
    n, n1, ns = arm.n_links, arm.n_coordinates, arm.n_state
    z, X, tau = np.zeros(n1), np.zeros(ns), np.zeros(n)
    raises_naming(field, arm.mass_matrix, z, mp, Ip)
    raises_naming(field, arm.inverse_dynamics, z, z, z, mp, Ip)
    raises_naming(field, arm.static_stiffness, z, mp, Ip)
    raises_naming(field, arm.state_derivative, X, tau, mp, Ip)
    raises_naming(field, arm.state_derivative_jacobians, X, tau, mp, Ip)
    raises_naming(field, arm.kinetic_energy, X, mp, Ip)
    raises_naming(field, arm.potential_energy, z, mp, Ip)
    raises_naming(field, arm.natural_frequencies, z, mp, Ip)
    raises_naming(field, arm.max_natural_frequency, z, mp, Ip)
    raises_naming(field, arm.simulate, X, [0.0, 0.01], np.zeros((1, n)), mp, Ip)
    raises_naming(field, arm.discrete_map, X, tau, interval=0.01, payload_mass=mp, payload_inertia=Ip)
    raises_naming(field, arm.rollout, X, np.zeros((2, n)), interval=0.01, payload_mass=mp, payload_inertia=Ip)


def test_core_binding_validates_directly():
    """The C++ core checks what the Python layer checks (for callers of flexdlcc._core)."""
    link = dict(length=1.0, mass_per_length=1.0, EI=1.0, modes=1, hub_mass=0.0, hub_inertia=0.0, damping_ratio=0.0)
    body = dict(tip_mass=0.0, tip_inertia=0.0, gravity=np.zeros(2))

    def model(**changes):
        l = _core.LinkParams(**{**link, **{k: v for k, v in changes.items() if k in link}})
        return _core.ArmModel(_core.ArmParams([l], **{**body, **{k: v for k, v in changes.items() if k in body}}))

    for field, bad in [("length", 0.0), ("mass_per_length", NAN), ("EI", -1.0), ("modes", _core.MAX_MODES_PER_LINK + 1),
                       ("modes", -1), ("hub_mass", -1.0), ("hub_inertia", INF), ("damping_ratio", -0.1),
                       ("tip_mass", -1.0), ("tip_inertia", NAN), ("gravity", np.array([NAN, 0.0]))]:
        raises_naming(field, model, **{field: bad})
    core = model()
    data = core.create_data()
    raises_naming("z", _core.mass_matrix, core, np.zeros(3), 0.0, 0.0)
    raises_naming("X", _core.state_derivative, core, data, np.r_[NAN, 0.0, 0.0, 0.0], np.zeros(1), 0.0, 0.0)
    raises_naming("tau", _core.state_derivative, core, data, np.zeros(4), np.array([INF]), 0.0, 0.0)
    raises_naming("payload_mass", _core.state_derivative, core, data, np.zeros(4), np.zeros(1), -1.0, 0.0)
    raises_naming("data", _core.state_derivative, core, model(modes=2).create_data(), np.zeros(4), np.zeros(1), 0.0, 0.0)
    raises_naming("scheme", _core.DiscreteMap, "midpoint", 1, 0.01)
    raises_naming("n_sub", _core.DiscreteMap, "rk4", 0, 0.01)
    raises_naming("t", _core.simulate, core, np.zeros(4), np.array([0.0, 0.0]), np.zeros((1, 1)), False, 0.0, 0.0,
                  1e-8, 1e-10, 1)
    raises_naming("mode index", _core.clamped_free_root, 0)


# ---- simulate ------------------------------------------------------------------------------
@pytest.mark.parametrize("t, msg", [([0.0, 0.1, 0.1], "increasing"), ([0.0, 0.2, 0.1], "increasing"),
                                    ([0.1, 0.0], "increasing"), ([0.0, NAN, 0.2], "finite"),
                                    ([0.0, 0.1, INF], "finite"), ([0.0], "at least 2"), ([[0.0, 0.1]], "shape"),
                                    ([0.0, True], "real numbers"), (["0", "0.1"], "real numbers")])
def test_simulate_time(arm, t, msg):
    K = max(np.size(t) - 1, 1)
    m = raises_naming("t", arm.simulate, np.zeros(arm.n_state), t, np.zeros((K, arm.n_links)))
    assert msg in m


@pytest.mark.parametrize("kwargs, field", [
    (dict(tau=np.zeros((3, 2))), "tau"), (dict(tau=np.zeros((2, 3))), "tau"), (dict(tau=np.zeros(2)), "tau"),
    (dict(tau=np.full((2, 2), NAN)), "tau"), (dict(tau=[[0.0, INF], [0.0, 0.0]]), "tau"),
    (dict(tau=np.zeros((2, 2)), torque="linear"), "tau"), (dict(torque="cubic"), "torque"), (dict(torque=None), "torque"),
    (dict(rtol=0.0), "rtol"), (dict(rtol=1.0), "rtol"), (dict(rtol=-1e-8), "rtol"), (dict(rtol=NAN), "rtol"),
    (dict(rtol="1e-8"), "rtol"), (dict(rtol=True), "rtol"), (dict(atol=0.0), "atol"), (dict(atol=-1.0), "atol"),
    (dict(atol=INF), "atol"), (dict(samples_per_interval=0), "samples_per_interval"),
    (dict(samples_per_interval=2.0), "samples_per_interval"), (dict(samples_per_interval=True), "samples_per_interval"),
])
def test_simulate_arguments(arm, kwargs, field):
    kw = dict(tau=np.zeros((2, arm.n_links)))
    kw.update(kwargs)
    tau = kw.pop("tau")
    raises_naming(field, arm.simulate, np.zeros(arm.n_state), [0.0, 0.01, 0.02], tau, **kw)


# ---- discrete maps -------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, field", [
    (dict(scheme="rk5"), "scheme"), (dict(scheme="RK4"), "scheme"), (dict(scheme=""), "scheme"),
    (dict(scheme=None), "scheme"), (dict(scheme=4), "scheme"),
    (dict(n_sub=0), "n_sub"), (dict(n_sub=-3), "n_sub"), (dict(n_sub=1.0), "n_sub"), (dict(n_sub=True), "n_sub"),
    (dict(n_sub="2"), "n_sub"), (dict(interval=0.0), "interval"), (dict(interval=-0.01), "interval"),
    (dict(interval=NAN), "interval"), (dict(interval=INF), "interval"), (dict(interval="0.01"), "interval"),
    (dict(interval=True), "interval"), (dict(jacobians="yes"), "jacobians"), (dict(jacobians=None), "jacobians"),
])
def test_discrete_map_arguments(arm, kwargs, field):
    kw = dict(interval=0.01)
    kw.update(kwargs)
    raises_naming(field, arm.discrete_map, np.zeros(arm.n_state), np.zeros(arm.n_links), **kw)


@pytest.mark.parametrize("T, scheme, field", [
    (np.zeros((3, 3)), "rk4", "T"), (np.zeros(2), "rk4", "T"), (np.zeros((0, 2)), "rk4", "T"),
    (np.zeros((1, 2)), "trapezoid", "T"), (np.full((3, 2), NAN), "euler", "T"), ([[True, False]], "rk4", "T"),
    (np.zeros((3, 2)), "implicit", "scheme"), (np.zeros((3, 2)), None, "scheme"),
])
def test_rollout_arguments(arm, T, scheme, field):
    raises_naming(field, arm.rollout, np.zeros(arm.n_state), T, scheme=scheme, interval=0.01)
    raises_naming("n_sub", arm.rollout, np.zeros(arm.n_state), np.zeros((2, 2)), n_sub=0, interval=0.01)
    raises_naming("interval", arm.rollout, np.zeros(arm.n_state), np.zeros((2, 2)), interval=-1.0)


def test_other_arguments(arm):
    z = np.zeros(arm.n_coordinates)
    raises_naming("joints", arm.natural_frequencies, z, joints="clamped")
    raises_naming("samples_per_link", arm.link_shape, z, 1)
    raises_naming("samples_per_link", arm.link_shape, z, 3.0)
    raises_naming("states", arm.tip_paths, np.zeros((4, arm.n_state - 1)))
    raises_naming("states", arm.tip_paths, np.full((4, arm.n_state), NAN))


# ---- no silent NaN ---------------------------------------------------------------------------
def test_overflowing_inputs_fail_loudly(arm):
    """Finite but absurd values overflow inside the model: the result is an error, not NaN."""
    n1, ns = arm.n_coordinates, arm.n_state
    huge = np.full(n1, 1e200)
    for fn, args in [(arm.mass_matrix, (huge,)), (arm.inverse_dynamics, (huge, huge, huge)),
                     (arm.static_stiffness, (huge,)), (arm.potential_energy, (huge,)),
                     (arm.kinetic_energy, (np.full(ns, 1e200),)), (arm.natural_frequencies, (huge,))]:
        with pytest.raises(ValueError, match="overflow"):
            fn(*args)
    with pytest.raises((ValueError, RuntimeError)):
        arm.state_derivative(np.full(ns, 1e200), np.zeros(arm.n_links))


_floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=150, deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(x=st.lists(st.one_of(_floats, st.sampled_from([0.0, 1.0, -1.0, 1e-3, 1e3, 1e150, -1e300])),
                  min_size=10, max_size=10),
       tau=st.lists(_floats, min_size=2, max_size=2), mp=_floats)
def test_fuzz_state_derivative_never_silent_nan(arm, x, tau, mp):
    """Any combination of floats: either a finite result or a ValueError/RuntimeError."""
    X = np.array(x)
    valid = bool(np.all(np.isfinite(X)) and np.all(np.isfinite(tau)) and math.isfinite(mp) and mp >= 0)
    try:
        f = arm.state_derivative(X, tau, mp)
    except ValueError as exc:
        msg = str(exc)
        if valid:  # finite input rejected: only for overflow
            assert "overflow" in msg, msg
        else:
            assert any(k in msg for k in ("X", "tau", "payload_mass")), msg
        return
    except RuntimeError:  # e.g. M not positive definite at an absurd state
        assert valid
        return
    assert valid, "invalid input accepted"
    assert np.all(np.isfinite(f))


def test_bad_input_does_not_poison_later_calls(arm):
    X = np.zeros(arm.n_state)
    X[1] = 0.3
    before = arm.state_derivative(X, [0.1, -0.1], 0.2)
    for bad in ([NAN] * arm.n_state, [INF] * arm.n_state):
        with pytest.raises(ValueError):
            arm.state_derivative(bad, [0.1, -0.1], 0.2)
    with pytest.raises((ValueError, RuntimeError)):
        arm.state_derivative(np.full(arm.n_state, 1e200), [0.1, -0.1], 0.2)
    np.testing.assert_array_equal(arm.state_derivative(X, [0.1, -0.1], 0.2), before)


@pytest.mark.parametrize("S", [10**9, 10**12, 2**70])
def test_simulate_refuses_outputs_beyond_memory(S):
    """A huge samples_per_interval is a clear ValueError naming the field and the allowed
    range, not a MemoryError, an integer overflow in the binding or a killed process."""
    arm, _ = flexdlcc.cases.paper_two_link_arm()
    X0 = np.zeros(arm.n_state)
    with pytest.raises(ValueError, match=r"samples_per_interval = \d+ .*allowed: 1 to \d+"):
        arm.simulate(X0, [0.0, 1.0], np.zeros((1, 2)), samples_per_interval=S)


def test_long_simulation_is_interruptible():
    """Ctrl-C reaches a long continuous simulation (the C++ integrator polls Python's signal
    handlers): KeyboardInterrupt within a fraction of a second, not after the whole span."""
    import os
    import signal
    import threading
    import time
    arm, _ = flexdlcc.cases.paper_two_link_arm()
    X0 = np.zeros(arm.n_state)
    X0[1] = 1.57
    timer = threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    # A shell that starts a job in the background without job control makes it ignore SIGINT;
    # Python then installs no KeyboardInterrupt handler. Install it for this test.
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    t0 = time.perf_counter()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            arm.simulate(X0, [0.0, 5000.0], np.full((1, 2), 0.01), rtol=1e-10)  # ~minutes uninterrupted
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, before)
    assert time.perf_counter() - t0 < 5.0
    # the arm is still usable afterwards
    assert arm.simulate(X0, [0.0, 0.1], np.zeros((1, 2))).states.shape == (2, arm.n_state)
