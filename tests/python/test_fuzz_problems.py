"""Property-based fuzzing (hypothesis) of whole solves and of the input checks.

Random small arms (1-3 links, 0-2 modes each, parameters over several decades, hubs, tip
masses, gravity on/off) and random problems, solved with a few ILP iterations and verify=True:
each ends in a Result whose numbers are finite, or in a documented exception (ValueError: bad
input; flexdlcc.solver.RolloutError / RuntimeError: the model diverged). Never a crash, a hang
(hypothesis deadline) or a NaN in a result. Malformed inputs to Link/Motor/Arm/Problem raise
ValueError naming the field.

Deterministic (derandomize=True, no example database) so CI sees the same cases every run.
"""
import math
import warnings

import numpy as np
import pytest

from hypothesis import HealthCheck, assume, event, given, settings  # noqa: E402  (a [test] dependency)
from hypothesis import strategies as st  # noqa: E402

import flexdlcc  # noqa: E402
from flexdlcc.solver import RolloutError  # noqa: E402

COMMON = dict(derandomize=True, database=None, print_blob=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

# Bounded work per solve: sub-steps over the whole motion (n_sub * set_points).
MAX_TOTAL_SUBSTEPS = 3000


def decades(lo, hi):
    """Log-uniform positive floats in [10**lo, 10**hi]."""
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False).map(lambda e: float(10.0 ** e))


@st.composite
def links(draw):
    hub = draw(st.booleans())
    return flexdlcc.Link(
        length=draw(decades(-1, 0.5)),
        mass_per_length=draw(decades(-2, 1)),
        EI=draw(decades(0, 4)),
        modes=draw(st.integers(0, 2)),
        hub_mass=draw(decades(-2, 0)) if hub else 0.0,
        hub_inertia=draw(decades(-3, -1)) if hub else 0.0,
        damping_ratio=draw(st.sampled_from([0.0, 0.0, 0.01, 0.1])),
    )


@st.composite
def arms(draw):
    ls = draw(st.lists(links(), min_size=1, max_size=3))
    tip = draw(st.sampled_from([0.0, 0.01, 0.1, 1.0]))
    gravity = draw(st.sampled_from([(0.0, 0.0), (0.0, 0.0), (0.0, -9.81), (3.0, -1.0)]))
    return flexdlcc.Arm(ls, tip_mass=tip, tip_inertia=draw(st.sampled_from([0.0, 1e-3])), gravity=gravity)


@st.composite
def problems(draw):
    arm = draw(arms())
    n = arm.n_links
    angle = st.floats(-3.0, 3.0, allow_nan=False)
    start = [draw(angle) for _ in range(n)]
    goal = [draw(angle) for _ in range(n)]
    motors = [flexdlcc.Motor(draw(decades(-1, 1.5)), draw(st.sampled_from([1e12, 3.0, 30.0])))
              for _ in range(n)]
    kw = dict(
        t_final=draw(decades(-1, 0.5)),
        set_points=draw(st.integers(2, 8)),
        d_max=draw(st.sampled_from([None, None, 0.01, 0.1])),
        scheme=draw(st.sampled_from([None, None, "rk4", "trapezoid", "euler"])),
    )
    if draw(st.booleans()):
        kw["n_sub"] = draw(st.integers(1, 8))  # explicit, possibly unstable: divergence paths
    if draw(st.booleans()):
        lo = min(min(start), min(goal)) - draw(st.floats(0.01, 1.0))
        hi = max(max(start), max(goal)) + draw(st.floats(0.01, 1.0))
        kw["joint_lower"], kw["joint_upper"] = lo, hi
    if draw(st.booleans()):
        kw["joint_speed_max"] = draw(decades(0, 2))
    if draw(st.booleans()):
        kw["deflection_max"] = draw(decades(-3, 0))
    if draw(st.booleans()):
        kw["payload_max"] = draw(decades(-2, 1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # step-size warnings for explicit n_sub
        try:
            p = flexdlcc.Problem(arm, motors, start, goal, **kw)
        except ValueError as exc:
            # A valid draw can still be an infeasible task: must be a clean, named error.
            assert str(exc)
            assume(False)
    assume(p.n_sub_used * p.set_points <= MAX_TOTAL_SUBSTEPS)
    return p


def _finite(x):
    return np.all(np.isfinite(np.asarray(x, dtype=float)))


@settings(max_examples=50, deadline=20000, **COMMON)
@given(problem=problems(), init=st.sampled_from(["zero", "smooth", "auto"]),
       form=st.sampled_from(["sparse", "condensed"]))
def test_random_solves_end_cleanly(problem, init, form):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = flexdlcc.solve(problem, max_iterations=3, probe_iterations=2, verify=True,
                               initial_torque=init, form=form, progress=False, threads=1)
    except (ValueError, RolloutError, RuntimeError) as exc:
        event(f"raised {type(exc).__name__}: {str(exc)[:50]}")
        assert str(exc), f"{type(exc).__name__} without a message"
        return
    event(f"result {r.status}")
    assert isinstance(r, flexdlcc.Result)
    assert r.status in ("converged", "not_verified", "max_iterations", "trust_region_collapsed",
                        "lp_infeasible", "lp_failed", "interrupted"), r.status
    assert isinstance(r.message, str) and r.message
    assert math.isfinite(r.payload_mass) and r.payload_mass >= -1e-9, r.payload_mass
    assert math.isfinite(r.payload_inertia)
    assert _finite(r.t)
    m = problem.set_points
    assert r.states.shape == (m + 1, problem.arm.n_state)
    assert r.torques.shape == (problem.torque_nodes, problem.arm.n_links)
    assert _finite(r.states), "NaN/inf in the result states"
    assert _finite(r.torques), "NaN/inf in the result torques"
    assert _finite(r.torque_bounds[0]) and _finite(r.torque_bounds[1])
    for rec in r.history:
        assert math.isfinite(rec.payload_mass)
    v = r.verification
    if v is not None:
        for name in ("peak_tip_deflection", "residual_vibration", "worst_torque_violation", "discretisation_gap"):
            assert not math.isnan(getattr(v, name)), name
        assert all(not math.isnan(e) for e in v.final_error.values())
        if v.verified:
            assert all(math.isfinite(e) for e in v.final_error.values())
        assert r.status != "converged" or v.verified


# ---- malformed inputs ------------------------------------------------------------------------

BAD_VALUES = st.one_of(
    st.just(float("nan")), st.just(float("inf")), st.just(-float("inf")), st.just(-1.0), st.just(0.0),
    st.just(-1e300), st.just(True), st.just(None), st.just("1.0"), st.just(1 + 2j), st.just([1.0]),
    st.just(np.array([1.0, 2.0])), st.just(object()), st.just(np.complex128(1.0)),
)
LINK_FIELDS = {  # field: allowed zero?
    "length": False, "mass_per_length": False, "EI": False,
    "hub_mass": True, "hub_inertia": True, "damping_ratio": True,
}
GOOD_LINK = dict(length=1.0, mass_per_length=1.0, EI=100.0, modes=1)


def _rejected(value, zero_ok, negative_ok=False):
    """Whether `value` must be rejected by a positive/non-negative real field."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return True
    v = float(value)
    if not math.isfinite(v):
        return True
    return (v < 0 and not negative_ok) or (v == 0 and not zero_ok)


@settings(max_examples=60, deadline=2000, **COMMON)
@given(field=st.sampled_from(sorted(LINK_FIELDS)), value=BAD_VALUES)
def test_link_rejects_bad_fields_by_name(field, value):
    kw = dict(GOOD_LINK, **{field: value})
    if not _rejected(value, LINK_FIELDS[field]):
        flexdlcc.Link(**kw)
        return
    with pytest.raises(ValueError, match=field):
        flexdlcc.Link(**kw)


@settings(max_examples=30, deadline=2000, **COMMON)
@given(value=st.one_of(BAD_VALUES, st.integers(-5, -1), st.integers(100, 10 ** 9), st.just(1.5)))
def test_link_rejects_bad_modes(value):
    with pytest.raises(ValueError, match="modes"):
        flexdlcc.Link(1.0, 1.0, 1.0, modes=value)


@settings(max_examples=40, deadline=2000, **COMMON)
@given(field=st.sampled_from(["stall_torque", "no_load_speed"]), value=BAD_VALUES)
def test_motor_rejects_bad_fields_by_name(field, value):
    kw = {"stall_torque": 1.0, "no_load_speed": 10.0, field: value}
    if field == "no_load_speed" and isinstance(value, float) and value == math.inf:
        assert flexdlcc.Motor(**kw).K2 == 0.0  # an infinite no-load speed: a pure stall-torque bound
        return
    if not _rejected(value, zero_ok=False):
        flexdlcc.Motor(**kw)
        return
    with pytest.raises(ValueError, match=field):
        flexdlcc.Motor(**kw)


@settings(max_examples=40, deadline=2000, **COMMON)
@given(field=st.sampled_from(["tip_mass", "tip_inertia", "gravity"]), value=BAD_VALUES)
def test_arm_rejects_bad_fields_by_name(field, value):
    links = [flexdlcc.Link(**GOOD_LINK)]
    if field == "gravity":
        good = isinstance(value, np.ndarray) and value.dtype.kind == "f"  # shape (2,) of reals
        if good:
            flexdlcc.Arm(links, gravity=value)
            return
        bad = [value, [0.0, value], (value, 0.0)]
        for b in bad:
            if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and b is not value:
                flexdlcc.Arm(links, gravity=b)  # a finite real entry is a valid gravity
                continue
            with pytest.raises(ValueError, match="gravity"):
                flexdlcc.Arm(links, gravity=b)
        return
    kw = {field: value}
    if not _rejected(value, zero_ok=True):
        flexdlcc.Arm(links, **kw)
        return
    with pytest.raises(ValueError, match=field):
        flexdlcc.Arm(links, **kw)


def _problem_kw():
    arm = flexdlcc.Arm([flexdlcc.Link(1.0, 1.0, 300.0, modes=1, hub_inertia=0.1)])
    return dict(arm=arm, motors=[flexdlcc.Motor(4.0, 1e12)], start=[0.0], goal=[1.0], t_final=1.0, set_points=4)


PROBLEM_SCALARS = {  # field: (allowed zero, allowed negative)
    "t_final": (False, False), "d_max": (False, False), "payload_max": (True, False),
    "inertia_weight": (False, False), "payload_inertia": (True, False), "eps_path": (False, False),
}


@settings(max_examples=60, deadline=5000, **COMMON)
@given(field=st.sampled_from(sorted(PROBLEM_SCALARS)), value=BAD_VALUES)
def test_problem_rejects_bad_scalars_by_name(field, value):
    kw = dict(_problem_kw(), **{field: value})
    zero_ok, neg_ok = PROBLEM_SCALARS[field]
    if value is None and field in ("d_max", "payload_max", "inertia_weight"):
        flexdlcc.Problem(**kw)  # None: off
        return
    if not _rejected(value, zero_ok, neg_ok):
        flexdlcc.Problem(**kw)
        return
    with pytest.raises(ValueError, match=field):
        flexdlcc.Problem(**kw)


@settings(max_examples=60, deadline=5000, **COMMON)
@given(field=st.sampled_from(["set_points", "n_sub", "polygon_sides"]),
       value=st.one_of(BAD_VALUES, st.integers(-10, 1), st.just(2.5), st.just(np.float64(4.0)), st.just(10 ** 6)))
def test_problem_rejects_bad_integers_by_name(field, value):
    kw = dict(_problem_kw(), **{field: value})
    lo = {"set_points": 2, "n_sub": 1, "polygon_sides": 3}[field]
    ok = (isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value >= lo
          and not (field == "polygon_sides" and value > 1000))
    if field == "n_sub" and value is None:
        ok = True
    if ok:
        assume(not (field == "set_points" and value > 200))  # a long solve grid: not a validation case
        assume(not (field == "n_sub" and value is not None and value > 1000))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            flexdlcc.Problem(**kw)
        return
    with pytest.raises(ValueError, match=field):
        flexdlcc.Problem(**kw)


@settings(max_examples=60, deadline=5000, **COMMON)
@given(field=st.sampled_from(["start", "goal"]),
       value=st.one_of(BAD_VALUES, st.just([float("nan")]), st.just([float("inf")]), st.just([True]),
                       st.just(["0.5"]), st.just([1 + 1j]), st.just([0.0, 1.0]), st.just([[0.0]]), st.just([])))
def test_problem_rejects_bad_end_points_by_name(field, value):
    kw = dict(_problem_kw(), **{field: value})
    if isinstance(value, list) and len(value) == 1 and type(value[0]) is float and value[0] == 1.0:
        flexdlcc.Problem(**kw)  # one joint angle: valid (start == goal is allowed)
        return
    with pytest.raises(ValueError, match=field):
        flexdlcc.Problem(**kw)


@settings(max_examples=60, deadline=5000, **COMMON)
@given(field=st.sampled_from(["joint_lower", "joint_upper", "joint_speed_max", "deflection_max"]),
       value=st.one_of(st.just(float("nan")), st.just([float("nan")]), st.just("abc"), st.just([1.0, 2.0]),
                       st.just(1 + 1j), st.just(-1.0), st.just(0.0), st.just(object())))
def test_problem_rejects_bad_bounds_by_name(field, value):
    kw = dict(_problem_kw(), **{field: value})
    if field == "joint_lower" and value in (-1.0, 0.0):
        flexdlcc.Problem(**kw)  # start = 0, goal = 1 inside; joint_lower <= start is valid
        return
    if field == "joint_upper" and value in (-1.0, 0.0):
        with pytest.raises(ValueError, match="joint_upper|goal|start"):
            flexdlcc.Problem(**kw)
        return
    with pytest.raises(ValueError, match=field.split("_max")[0]):
        flexdlcc.Problem(**kw)
