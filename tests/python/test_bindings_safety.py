"""The raw C++ bindings (flexdlcc._core, `arm.core`) under hostile inputs.

Every call below either gives exactly the result of the same call on a contiguous float64 copy
of its arguments, or raises ValueError/TypeError: never a crash, never a silent NaN, never a
silent conversion (complex -> real dropping the imaginary part, bool/str/object -> float).

The whole case table runs once in a child interpreter (this file executed as a script), one
JSON line per finished case, so a segfault or abort fails the cases it hit (and names the one
that was running) instead of killing pytest.
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest


# ------------------------------------------------------------------------------------------
# The case table (used by the child process; the parent only needs the names).


def _setup():
    import flexdlcc
    from flexdlcc import _core

    arm = flexdlcc.Arm([flexdlcc.Link(1.0, 1.0, 300.0, modes=1, hub_inertia=0.1),
                        flexdlcc.Link(0.8, 1.0, 200.0, modes=1)], tip_mass=0.1, gravity=(0.0, -9.81))
    c = arm.core
    ns, n, n1 = c.n_state, c.n_links, c.n_coordinates
    rng = np.random.default_rng(1)
    X = rng.normal(size=(6, ns)) * 0.01
    T = rng.normal(size=(6, n)) * 0.01
    m = 8
    X1 = np.zeros(ns)
    Tm = 0.01 * np.ones((m, n))
    Xs = _core.rollout(c, _core.DiscreteMap("rk4", 40, 0.05), X1, Tm, 0.0, 0.0)
    lin = _core.linearise(c, _core.DiscreteMap("rk4", 40, 0.05), Xs, Tm, 0.0, 0.0, 1)
    t = np.linspace(0.0, 0.2, 5)
    return dict(flexdlcc=flexdlcc, core=_core, arm=arm, c=c, ns=ns, n=n, n1=n1, X=X, T=T, m=m,
                X1=X1, Tm=Tm, Xs=Xs, lin=lin, t=t)


def _lp_settings(ctx, **over):
    _core = ctx["core"]
    n, n1 = ctx["n"], ctx["n1"]
    s = _core.LpSettings()
    vals = dict(K1=np.full(n, 1.0), K2=np.full(n, 0.1), q_lo=np.full(n, -np.inf), q_hi=np.full(n, np.inf),
                qd_max=np.full(n, np.inf), delta_max=np.full(n1 - n, np.inf), X_final=ctx["Xs"][-1].copy(),
                final_tol=np.full(2 * n1, 1e-3), Delta_T=np.full(n, 0.5))
    vals.update(over)
    for k, v in vals.items():
        setattr(s, k, v)
    s.Delta_m = 1.0
    s.Delta_I = 1.0
    s.d_max = 0.05
    return s


# Array transformations. SAME_VALUE: must work and equal the float64 C-contiguous result.
SAME_VALUE = {
    "fortran": lambda a: np.asfortranarray(a),
    "transposed_view": lambda a: np.ascontiguousarray(a.T).T,
    "strided": lambda a: np.repeat(a, 2, axis=0)[::2],
    "reversed_view": lambda a: a[::-1].copy()[::-1],
    "readonly": lambda a: _readonly(a),
    "float32": lambda a: a.astype(np.float32),
    "int64": lambda a: np.round(a * 100).astype(np.int64),
    "uint8": lambda a: np.abs(np.round(a * 100)).astype(np.uint8),
    "big_endian": lambda a: a.astype(">f8"),
    "list": lambda a: a.tolist(),
}
# MUST_RAISE: wrong dtypes that a silent conversion would get wrong or accept by accident.
MUST_RAISE_DTYPE = {
    "complex": lambda a: a + 1j,
    "complex_zero_imag": lambda a: a.astype(np.complex128),
    "bool": lambda a: a > 0,
    "str": lambda a: a.astype(str),
    "object_str": lambda a: a.astype(str).astype(object),
    "object_none": lambda a: np.full(a.shape, None, dtype=object),
    "list_of_complex": lambda a: (a + 1j).tolist(),
}
MUST_RAISE_VALUE = {
    "nan": lambda a: _put(a, np.nan),
    "inf": lambda a: _put(a, np.inf),
    "neg_inf": lambda a: _put(a, -np.inf),
}


def _readonly(a):
    b = a.copy()
    b.flags.writeable = False
    return b


def _put(a, v):
    b = np.array(a, dtype=float, copy=True)
    b.flat[b.size // 2] = v
    return b


def _reference(a):
    """The contiguous float64 copy the transformed argument stands for."""
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64))


# Calls: name -> (function(ctx, args...) -> result, {argument name: base array}).
def _calls(ctx):
    c = ctx["c"]
    core = ctx["core"]
    lin = ctx["lin"]

    def lp(ctx_, K1, X_final):
        s = _lp_settings(ctx_, K1=K1, X_final=X_final)
        d = core.assemble_lp(c, lin, s)
        # Bounds may be +-inf (no bound); NaN is never allowed.
        bounds = [getattr(d, k) for k in ("col_lower", "col_upper", "row_lower", "row_upper")]
        bounds = [np.where(np.isinf(b), np.sign(b) * 1e300, b) for b in bounds]
        return [d.cost, d.a_value, d.a_index, d.a_start] + bounds

    return {
        "state_derivative_batch": (lambda X, tau: core.bench.state_derivative_batch(c, X, tau, 0.1, 0.0),
                                   dict(X=ctx["X"], tau=ctx["T"])),
        "state_derivative_batch_jac": (lambda X, tau: core.bench.state_derivative_batch(c, X, tau, 0.1, 0.0, True),
                                       dict(X=ctx["X"], tau=ctx["T"])),
        "tip_paths": (lambda X: core.tip_paths(c, X), dict(X=ctx["X"])),
        "rollout": (lambda X1, T: core.rollout(c, core.DiscreteMap("rk4", 40, 0.05), X1, T, 0.1, 0.0),
                    dict(X1=ctx["X"][0], T=ctx["Tm"])),
        "rollout_trapezoid": (lambda X1, T: core.rollout(c, core.DiscreteMap("trapezoid", 20, 0.05), X1, T, 0.1, 0.0),
                              dict(X1=ctx["X"][0], T=ctx["Tm"])),
        "track_joint_path": (lambda X1, q_path, T: core.track_joint_path(c, core.DiscreteMap("rk4", 40, 0.05), X1, q_path, T, 0.1, 0.0)[:2],
                             dict(X1=ctx["X"][0], q_path=ctx["Xs"][:, :ctx["n"]].copy(), T=ctx["Tm"])),
        "linearise": (lambda Xs, T: _lin_arrays(core.linearise(c, core.DiscreteMap("rk4", 40, 0.05), Xs, T, 0.0, 0.0, 2)),
                      dict(Xs=ctx["Xs"], T=ctx["Tm"])),
        "simulate": (lambda X0, t, tau: core.simulate(c, X0, t, tau, False, 0.1, 0.0, 1e-8, 1e-10, 1)[:2],
                     dict(X0=ctx["X"][0], t=ctx["t"], tau=ctx["T"][:4])),
        "simulate_linear": (lambda X0, t, tau: core.simulate(c, X0, t, tau, True, 0.1, 0.0, 1e-8, 1e-10, 2)[:2],
                            dict(X0=ctx["X"][0], t=ctx["t"], tau=ctx["T"][:5])),
        "assemble_lp": (lambda K1, X_final: lp(ctx, K1, X_final),
                        dict(K1=np.full(ctx["n"], 1.0), X_final=ctx["Xs"][-1].copy())),
        "state_derivative": (lambda X, tau: core.state_derivative(c, c.create_data(), X, tau, 0.1, 0.0), dict(X=ctx["X"][0], tau=ctx["T"][0])),
        "state_derivative_jacobians": (lambda X, tau: core.state_derivative_jacobians(c, c.create_data(), X, tau, 0.1, 0.0),
                                       dict(X=ctx["X"][0], tau=ctx["T"][0])),
        "interval_map": (lambda X, Ta: core.interval_map(c, c.create_data(), core.DiscreteMap("rk4", 4, 0.01), X, Ta, Ta, 0.1, 0.0, True),
                         dict(X=ctx["X"][0], Ta=ctx["T"][0])),
        "mass_matrix": (lambda z: core.mass_matrix(c, z, 0.1, 0.0), dict(z=ctx["X"][0][: ctx["n1"]])),
        "inverse_dynamics": (lambda z, zd: core.inverse_dynamics(c, z, zd, zd, 0.1, 0.0),
                             dict(z=ctx["X"][0][: ctx["n1"]], zd=ctx["X"][1][: ctx["n1"]])),
        "tip_deviation": (lambda z: core.tip_deviation(c, z), dict(z=ctx["X"][0][: ctx["n1"]])),
        "joint_positions": (lambda z: core.joint_positions(c, z), dict(z=ctx["X"][0][: ctx["n1"]])),
        "tip_angle": (lambda z: core.tip_angle(c, z), dict(z=ctx["X"][0][: ctx["n1"]])),
        "tip_jacobian": (lambda z: core.tip_jacobian(c, z), dict(z=ctx["X"][0][: ctx["n1"]])),
        "link_shape": (lambda z: core.link_shape(c, z, 5), dict(z=ctx["X"][0][: ctx["n1"]])),
        "max_natural_frequency": (lambda z: core.max_natural_frequency(c, z, 0.1, 0.0), dict(z=ctx["X"][0][: ctx["n1"]])),
        "kinetic_energy": (lambda X: core.kinetic_energy(c, X, 0.1, 0.0), dict(X=ctx["X"][0])),
        "mode_shape": (lambda x: c.mode_shape(0, 0, x), dict(x=np.linspace(0.0, 1.0, 4))),
    }


def _lin_arrays(lin):
    return [lin.next_states, lin.psi_x, lin.psi_p, lin.affine_terms]


# Shape errors and special calls: name -> function(ctx) that must raise ValueError/TypeError.
def _shape_cases(ctx):
    c, ns, n = ctx["c"], ctx["ns"], ctx["n"]
    X, T, Tm, Xs, t = ctx["X"], ctx["T"], ctx["Tm"], ctx["Xs"], ctx["t"]
    core = ctx["core"]
    rk4 = core.DiscreteMap("rk4", 4, 0.05)
    lp = core.assemble_lp(c, ctx["lin"], _lp_settings(ctx))
    other = ctx["flexdlcc"].Arm([ctx["flexdlcc"].Link(1.0, 1.0, 1.0)]).core
    return {
        "batch_wrong_width": lambda: core.bench.state_derivative_batch(c, X[:, :-1], T, 0.0, 0.0),
        "batch_3d": lambda: core.bench.state_derivative_batch(c, X[None], T, 0.0, 0.0),
        "batch_1d": lambda: core.bench.state_derivative_batch(c, X[0], T[0], 0.0, 0.0),
        "batch_scalar": lambda: core.bench.state_derivative_batch(c, 1.0, T, 0.0, 0.0),
        "batch_rows_mismatch": lambda: core.bench.state_derivative_batch(c, X, T[:3], 0.0, 0.0),
        "batch_none": lambda: core.bench.state_derivative_batch(c, None, T, 0.0, 0.0),
        "batch_ragged": lambda: core.bench.state_derivative_batch(c, [[0.0] * ns, [0.0]], T[:2], 0.0, 0.0),
        "batch_nan_payload": lambda: core.bench.state_derivative_batch(c, X, T, float("nan"), 0.0),
        "batch_negative_payload": lambda: core.bench.state_derivative_batch(c, X, T, -1.0, 0.0),
        "batch_inf_inertia": lambda: core.bench.state_derivative_batch(c, X, T, 0.0, float("inf")),
        "tip_paths_wrong_width": lambda: core.tip_paths(c, X[:, :3]),
        "tip_paths_1d": lambda: core.tip_paths(c, X[0]),
        "rollout_empty_T": lambda: core.rollout(c, rk4, X[0], np.zeros((0, n)), 0.0, 0.0),
        "rollout_trapezoid_one_row": lambda: core.rollout(c, core.DiscreteMap("trapezoid", 4, 0.05), X[0], np.zeros((1, n)), 0.0, 0.0),
        "rollout_T_transposed_shape": lambda: core.rollout(c, rk4, X[0], np.zeros((n, 3)), 0.0, 0.0),
        "rollout_X1_short": lambda: core.rollout(c, rk4, X[0][:2], Tm, 0.0, 0.0),
        "rollout_X1_2d": lambda: core.rollout(c, rk4, X[:2], Tm, 0.0, 0.0),
        "rollout_X1_empty": lambda: core.rollout(c, rk4, np.zeros(0), Tm, 0.0, 0.0),
        "rollout_n_sub_zero": lambda: core.rollout(c, core.DiscreteMap("rk4", 0, 0.05), X[0], Tm, 0.0, 0.0),
        "rollout_n_sub_negative": lambda: core.rollout(c, core.DiscreteMap("rk4", -3, 0.05), X[0], Tm, 0.0, 0.0),
        "rollout_n_sub_overflow": lambda: core.rollout(c, core.DiscreteMap("rk4", 2 ** 40, 0.05), X[0], Tm, 0.0, 0.0),
        "rollout_omega_nan": lambda: core.rollout(c, core.DiscreteMap("rk4", 4, float("nan")), X[0], Tm, 0.0, 0.0),
        "rollout_omega_inf": lambda: core.rollout(c, core.DiscreteMap("rk4", 4, float("inf")), X[0], Tm, 0.0, 0.0),
        "rollout_omega_negative": lambda: core.rollout(c, core.DiscreteMap("rk4", 4, -0.05), X[0], Tm, 0.0, 0.0),
        "rollout_bad_scheme": lambda: core.rollout(c, core.DiscreteMap("rk5", 4, 0.05), X[0], Tm, 0.0, 0.0),
        "rollout_payload_nan": lambda: core.rollout(c, rk4, X[0], Tm, float("nan"), 0.0),
        "linearise_empty": lambda: core.linearise(c, rk4, np.zeros((0, ns)), np.zeros((0, n)), 0.0, 0.0, 1),
        "linearise_one_state": lambda: core.linearise(c, rk4, Xs[:1], np.zeros((0, n)), 0.0, 0.0, 1),
        "linearise_rows_mismatch": lambda: core.linearise(c, rk4, Xs, Tm[:3], 0.0, 0.0, 1),
        "linearise_wrong_width": lambda: core.linearise(c, rk4, Xs[:, 1:], Tm, 0.0, 0.0, 1),
        "linearise_payload_negative": lambda: core.linearise(c, rk4, Xs, Tm, -1.0, 0.0, 2),
        "simulate_empty_t": lambda: core.simulate(c, X[0], np.zeros(0), np.zeros((0, n)), False, 0.0, 0.0, 1e-8, 1e-10, 1),
        "simulate_one_t": lambda: core.simulate(c, X[0], np.zeros(1), np.zeros((1, n)), True, 0.0, 0.0, 1e-8, 1e-10, 1),
        "simulate_t_decreasing": lambda: core.simulate(c, X[0], t[::-1], T[:4], False, 0.0, 0.0, 1e-8, 1e-10, 1),
        "simulate_t_repeated": lambda: core.simulate(c, X[0], np.array([0.0, 0.1, 0.1, 0.2, 0.3]), T[:4], False, 0.0, 0.0, 1e-8, 1e-10, 1),
        "simulate_tau_rows": lambda: core.simulate(c, X[0], t, T[:5], False, 0.0, 0.0, 1e-8, 1e-10, 1),
        "simulate_t_2d": lambda: core.simulate(c, X[0], t[None], T[:4], False, 0.0, 0.0, 1e-8, 1e-10, 1),
        "simulate_rtol_nan": lambda: core.simulate(c, X[0], t, T[:4], False, 0.0, 0.0, float("nan"), 1e-10, 1),
        "simulate_rtol_zero": lambda: core.simulate(c, X[0], t, T[:4], False, 0.0, 0.0, 0.0, 1e-10, 1),
        "simulate_atol_nan": lambda: core.simulate(c, X[0], t, T[:4], False, 0.0, 0.0, 1e-8, float("nan"), 1),
        "simulate_atol_inf": lambda: core.simulate(c, X[0], t, T[:4], False, 0.0, 0.0, 1e-8, float("inf"), 1),
        "simulate_samples_zero": lambda: core.simulate(c, X[0], t, T[:4], False, 0.0, 0.0, 1e-8, 1e-10, 0),
        "simulate_stages_one": lambda: core.simulate(c, X[0], t, T[:4], False, 0.0, 0.0, 1e-8, 1e-10, 1, 1),
        "lp_K1_nan": lambda: core.assemble_lp(c, ctx["lin"], _lp_settings(ctx, K1=np.array([np.nan, 1.0]))),
        "lp_K2_negative": lambda: core.assemble_lp(c, ctx["lin"], _lp_settings(ctx, K2=np.array([-1.0, 0.1]))),
        "lp_q_lo_nan": lambda: core.assemble_lp(c, ctx["lin"], _lp_settings(ctx, q_lo=np.array([np.nan, 0.0]))),
        "lp_qd_max_nan": lambda: core.assemble_lp(c, ctx["lin"], _lp_settings(ctx, qd_max=np.array([np.nan, 1.0]))),
        "lp_delta_max_nan": lambda: core.assemble_lp(c, ctx["lin"], _lp_settings(ctx, delta_max=np.array([np.nan, 1.0]))),
        "lp_Delta_T_nan": lambda: core.assemble_lp(c, ctx["lin"], _lp_settings(ctx, Delta_T=np.array([np.nan, 1.0]))),
        "lp_final_tol_short": lambda: core.assemble_lp(c, ctx["lin"], _lp_settings(ctx, final_tol=np.ones(3))),
        "lp_X_final_2d": lambda: _lp_settings(ctx, X_final=np.zeros((2, ns))),
        "lp_slack_scale_short": lambda: setattr(core.LpSettings(), "slack_scale", np.ones(3)),
        "lp_q_path_complex": lambda: setattr(core.LpSettings(), "q_path", np.ones((2, 3)) + 1j),
        "lp_condensed_without_transition": lambda: core.assemble_lp(
            c, ctx["lin"], _with(_lp_settings(ctx), form=core.LpForm.condensed)),
        "lp_other_arm": lambda: core.assemble_lp(
            ctx["flexdlcc"].Arm([ctx["flexdlcc"].Link(1.0, 1.0, 1.0)]).core, ctx["lin"], _lp_settings(ctx)),
        "arm_gravity_nan": lambda: _arm(core, gravity=[0.0, np.nan]),
        "arm_gravity_complex": lambda: _arm(core, gravity=[0.0, 1j]),
        "arm_gravity_3": lambda: _arm(core, gravity=[0.0, 0.0, 0.0]),
        "arm_length_negative": lambda: _arm(core, length=-1.0),
        "arm_EI_nan": lambda: _arm(core, EI=np.nan),
        "arm_modes_huge": lambda: _arm(core, modes=10 ** 6),
        "arm_no_links": lambda: core.ArmModel(core.ArmParams([])),
        "arm_links_not_params": lambda: core.ArmModel(core.ArmParams([1.0])),
        "arm_tip_mass_nan": lambda: _arm(core, tip_mass=np.nan),
        "data_of_other_arm": lambda: core.state_derivative(c, other.create_data(), X[0], T[0], 0.0, 0.0),
        "interval_map_data_of_other_arm": lambda: core.interval_map(c, other.create_data(), rk4, X[0], T[0], T[0],
                                                                    0.0, 0.0),
        "lp_torques_wrong_size": lambda: lp.torques(np.zeros(lp.n_col - 1)),
        "lp_payload_2d": lambda: lp.payload(np.zeros((1, lp.n_col))),
        "lp_final_state_complex": lambda: lp.predicted_final_state(np.zeros(lp.n_col) + 1j),
        "lp_with_bounds_wrong_size": lambda: lp.with_bounds(row_lower=np.zeros(lp.n_row + 1)),
        "lp_with_bounds_nan": lambda: lp.with_bounds(col_upper=np.full(lp.n_col, np.nan)),
        "lp_arrays_read_only": lambda: lp.row_upper.__setitem__(0, 1.0),
        "link_constants_index": lambda: c.link_constants(5),
        "mode_shape_index": lambda: c.mode_shape(0, 3, np.zeros(2)),
        "mode_shape_link_index": lambda: c.mode_shape(-1, 0, np.zeros(2)),
        "transition_alpha_index": lambda: ctx["lin"].transition().alpha(ctx["m"] + 1),
        "link_shape_samples": lambda: core.link_shape(c, X[0][: ctx["n1"]], 1),
    }


def _arm(core, length=1.0, EI=1.0, modes=1, tip_mass=0.0, gravity=(0.0, 0.0)):
    link = core.LinkParams(length, 1.0, EI, modes)
    return core.ArmModel(core.ArmParams([link], tip_mass, 0.0, gravity))


def _with(s, **kw):
    for k, v in kw.items():
        setattr(s, k, v)
    return s


def _flatten(r):
    if isinstance(r, (tuple, list)):
        out = []
        for x in r:
            out.extend(_flatten(x))
        return out
    if isinstance(r, dict):
        return _flatten([r[k] for k in sorted(r)])
    return [np.asarray(r, dtype=float)]


def _check_result(r, ref):
    parts = _flatten(r)
    for p in parts:
        if not np.all(np.isfinite(p)):
            return "silent non-finite result"
    if ref is not None:
        rparts = _flatten(ref)
        if len(rparts) != len(parts):
            return "result structure differs from the float64 reference"
        for a, b in zip(parts, rparts):
            if a.shape != b.shape or not np.array_equal(a, b):
                return f"result differs from the float64 reference (max |diff| {np.max(np.abs(a - b)) if a.shape == b.shape else 'shape'})"
    return None


def _run_case(fn, ref_fn, expect):
    """expect: 'same' (must work and equal ref), 'raise' (ValueError/TypeError),
    'either' (raise, or work and equal ref). Returns None if fine, else a message."""
    import warnings
    try:
        # Warnings are recorded, not raised: raised, numpy's ComplexWarning would abort the
        # conversion inside pybind11 and look like a clean TypeError.
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            r = fn()
    except (ValueError, TypeError, RuntimeError) as exc:
        if expect == "either" and ref_fn is not None:
            # Changed values (rounded to integers) may leave the model's domain: then the
            # float64 reference must fail the same way.
            try:
                ref_fn()
            except type(exc):
                return None
            except Exception as rexc:  # noqa: BLE001
                return f"raised {type(exc).__name__} ({exc}); the float64 reference raised {type(rexc).__name__}"
            return f"raised {type(exc).__name__} ({exc}); the float64 reference works"
        if isinstance(exc, RuntimeError):
            return f"raised RuntimeError (not ValueError/TypeError): {exc}"
        if expect == "same":
            return f"raised {type(exc).__name__}: {exc}"
        if not str(exc).strip():
            return f"{type(exc).__name__} without a message"
        return None
    except Exception as exc:  # noqa: BLE001
        return f"raised {type(exc).__name__} (not ValueError/TypeError): {exc}"
    if expect == "raise":
        return f"did not raise; returned {type(r).__name__}" + (
            f" (warning: {caught[0].message})" if caught else "")
    if caught:
        return f"returned with a warning (a lossy conversion?): {caught[0].category.__name__}: {caught[0].message}"
    return _check_result(r, ref_fn() if ref_fn is not None else None)


def _all_cases(ctx):
    """name -> (function, reference function or None, expect)."""
    cases = {}
    for cname, (fn, args) in _calls(ctx).items():
        base = {k: np.asarray(v, dtype=float) for k, v in args.items()}
        cases[f"{cname}:baseline"] = (lambda fn=fn, base=base: fn(**base), None, "same")
        for arg, a in base.items():
            for tname, tf in SAME_VALUE.items():
                if a.ndim < 2 and tname in ("fortran", "transposed_view"):
                    continue
                def call(fn=fn, base=base, arg=arg, tf=tf, a=a):
                    return fn(**{**base, arg: tf(a)})
                def ref(fn=fn, base=base, arg=arg, tf=tf, a=a):
                    return fn(**{**base, arg: _reference(tf(a))})
                # int64/uint8 change the values (rounded): the reference is the float64 copy of
                # the converted array; a diverging model on those values may raise.
                expect = "either" if tname in ("int64", "uint8") else "same"
                cases[f"{cname}:{arg}:{tname}"] = (call, ref, expect)
            for tname, tf in {**MUST_RAISE_DTYPE, **MUST_RAISE_VALUE}.items():
                cases[f"{cname}:{arg}:{tname}"] = (lambda fn=fn, base=base, arg=arg, tf=tf, a=a: fn(**{**base, arg: tf(a)}),
                                                   None, "raise")
    for sname, fn in _shape_cases(ctx).items():
        cases[f"shape:{sname}"] = (fn, None, "raise")
    c, ns, n, core = ctx["c"], ctx["ns"], ctx["n"], ctx["core"]
    # Empty batches are valid: empty results of the right shape.
    cases["empty:state_derivative_batch"] = (
        lambda: _expect_shape(core.bench.state_derivative_batch(c, np.zeros((0, ns)), np.zeros((0, n)), 0.0, 0.0), (0, ns)), None, "same")
    cases["empty:tip_paths"] = (lambda: [_expect_shape(p, (0, 2)) for p in core.tip_paths(c, np.zeros((0, ns)))], None, "same")
    cases["empty:mode_shape"] = (lambda: _expect_shape(c.mode_shape(0, 0, np.zeros(0)), (0, 3)), None, "same")
    # Thread counts do not change the linearisation (bit for bit), including 0 (auto) and < 0.
    for th in (0, 1, 2, 3, 7, 64, -3):
        cases[f"threads:linearise:{th}"] = (
            lambda th=th: _lin_arrays(core.linearise(c, core.DiscreteMap("rk4", 40, 0.05), ctx["Xs"], ctx["Tm"], 0.1, 0.0, th)),
            lambda: _lin_arrays(core.linearise(c, core.DiscreteMap("rk4", 40, 0.05), ctx["Xs"], ctx["Tm"], 0.1, 0.0, 1)), "same")
    # Huge but finite inputs: a clean error (RuntimeError: the model left its domain) or finite.
    cases["huge:tip_paths"] = (lambda: core.tip_paths(c, ctx["X"] * 1e306), None, "either")
    cases["huge:joint_positions"] = (lambda: core.joint_positions(c, np.full(ctx["n1"], 1e307)), None, "either")
    return cases


def _expect_shape(a, shape):
    if a.shape != shape:
        raise AssertionError(f"shape {a.shape}, expected {shape}")  # reported as a failure
    return a


HUGE_MAY_DIVERGE = ("huge:",)


def _child_main(out_path):
    import faulthandler
    faulthandler.enable()
    ctx = _setup()
    cases = _all_cases(ctx)
    with open(out_path, "w") as out:
        for name, (fn, ref, expect) in cases.items():
            out.write(json.dumps({"start": name}) + "\n")
            out.flush()
            try:
                msg = _run_case(fn, ref, expect)
            except AssertionError as exc:
                msg = f"assertion: {exc}"
            if msg is not None and name.startswith(HUGE_MAY_DIVERGE) and msg.startswith("raised RuntimeError"):
                msg = None
            out.write(json.dumps({"case": name, "error": msg}) + "\n")
            out.flush()


# ------------------------------------------------------------------------------------------
# The parent (pytest) side.


def _case_names():
    """Names of the case table, computed in the parent too (cheap: no solves)."""
    return list(_all_cases(_setup()))


@pytest.fixture(scope="module")
def child_results(tmp_path_factory):
    out = tmp_path_factory.mktemp("bindings") / "cases.jsonl"
    import flexdlcc
    # The child imports the very flexdlcc this interpreter tests (source tree or installed).
    pkg_parent = os.path.dirname(os.path.dirname(os.path.abspath(flexdlcc.__file__)))
    env = dict(os.environ)
    env["PYTHONPATH"] = pkg_parent + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run([sys.executable, "-X", "faulthandler", os.path.abspath(__file__), str(out)],
                          env=env, capture_output=True, text=True, timeout=300)
    results, running = {}, None
    if out.exists():
        for line in out.read_text().splitlines():
            d = json.loads(line)
            if "start" in d:
                running = d["start"]
            else:
                results[d["case"]] = d["error"]
                running = None
    return dict(results=results, running=running, returncode=proc.returncode, stderr=proc.stderr[-3000:])


CASES = _case_names() if __name__ != "__main__" else []


def test_child_process_did_not_crash(child_results):
    assert child_results["returncode"] == 0, (
        f"the child interpreter died (exit code {child_results['returncode']}) while running case "
        f"{child_results['running']!r}:\n{child_results['stderr']}")


@pytest.mark.parametrize("name", CASES)
def test_case(child_results, name):
    res = child_results["results"]
    if name not in res:
        pytest.fail(f"case did not finish: the child died (exit {child_results['returncode']}) at "
                    f"{child_results['running']!r}:\n{child_results['stderr']}")
    assert res[name] is None, res[name]


def test_case_table_is_broad():
    # Guard against a refactor that silently empties the table.
    assert len(CASES) > 300
    for method in ("state_derivative_batch", "rollout", "track_joint_path", "linearise", "simulate", "tip_paths",
                   "assemble_lp"):
        kinds = ("strided", "complex", "bool", "object_str", "nan", "inf", "int64", "list")
        for kind in kinds + (("fortran", "transposed_view") if method != "assemble_lp" else ()):
            assert any(n.startswith(method + ":") and n.endswith(":" + kind) for n in CASES), (method, kind)


if __name__ == "__main__":
    import flexdlcc as _f
    print("flexdlcc from", _f.__file__, file=sys.stderr)
    _child_main(sys.argv[1])
