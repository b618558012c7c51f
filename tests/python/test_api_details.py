"""API details (issue tracker, item 7): short reprs, the package version in results and on the
command line, an infinite no-load speed (K2 = 0), the [solver] keys derived from
SolverOptions, "did you mean" for misspelt keys, torques of another problem refused by
`simulate`, messages that say what they mean, and units on the final-error rows."""
import importlib.metadata
import json
import math
from dataclasses import fields

import numpy as np
import pytest

import flexdlcc
from flexdlcc import cli
from flexdlcc.solver import SolverOptions
from flexdlcc.model import Simulation
from flexdlcc.problem_file import SOLVER_KEYS, ProblemFileError, load_problem_file, parse_problem
from flexdlcc.result import IterationRecord, Result, Verification
from flexdlcc.verify import verify

from _problems import RIGID

try:
    import tomllib
except ImportError:  # pragma: no cover - Python < 3.11
    import tomli as tomllib




def rigid(**motor):
    arm = flexdlcc.Arm([flexdlcc.Link(1.0, 1.0, 300.0, modes=0)])
    return flexdlcc.Problem(arm, [flexdlcc.Motor(**{"stall_torque": 4.0, "no_load_speed": 20.0, **motor})],
                            start=[0.0], goal=[1.0], t_final=1.0, set_points=10)


def fake_result(problem, m_rows=None, history=0):
    """A Result with zero torques for `problem` (no solve), or with m_rows grid rows."""
    m1 = problem.set_points + 1 if m_rows is None else m_rows
    ns, n = problem.arm.n_state, problem.arm.n_links
    K = m1 if problem.linear_torque else m1 - 1
    rec = IterationRecord(1, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, True, 1.0, 1.0, 0.01, 3, 0.0, 0.0, 0.01)
    return Result(status="max_iterations", message="test", payload_mass=0.0, payload_inertia=0.0,
                  iterations=history, history=[rec] * history, t=np.linspace(0.0, 1.0, m1),
                  states=np.zeros((m1, ns)), torques=np.zeros((K, n)),
                  torque_bounds=(np.zeros((K, n)), np.zeros((K, n))), tip_path=np.zeros((m1, 2)),
                  rigid_tip_path=np.zeros((m1, 2)), verification=None, problem=problem.describe(),
                  solve_seconds=0.5)


# ---- reprs ---------------------------------------------------------------------------------
def test_result_repr_is_short_and_names_what_matters():
    r = fake_result(rigid(), m_rows=20001, history=400)
    text = repr(r)
    assert len(text) < 400, len(text)
    for word in ("max_iterations", "payload_mass=0", "verified=False", "iterations=400", "seconds",
                 "(20001, 2)", "(20000, 1)"):
        assert word in text, (word, text)


def test_simulation_repr_is_short():
    s = Simulation(np.zeros(50001), np.zeros((50001, 8)), np.zeros((50001, 2)), np.zeros((50001, 2)),
                   {"steps": 10})
    text = repr(s)
    assert len(text) < 300 and "(50001, 8)" in text, text


# ---- version -------------------------------------------------------------------------------
def test_version_from_installed_metadata_with_a_fallback(monkeypatch):
    assert flexdlcc.__version__ == importlib.metadata.version("flexdlcc")

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "version", missing)
    assert flexdlcc._package_version() == "0+unknown"


def test_result_json_carries_the_version(tmp_path):
    r = fake_result(rigid())
    assert r.summary()["flexdlcc_version"] == flexdlcc.__version__
    r.save(str(tmp_path / "out"))
    d = json.loads((tmp_path / "out" / "result.json").read_text())
    assert d["flexdlcc_version"] == flexdlcc.__version__
    assert Result.load(str(tmp_path / "out")).flexdlcc_version == flexdlcc.__version__
    # a result saved by an older version (no key) loads, its version unknown
    del d["flexdlcc_version"]
    (tmp_path / "out" / "result.json").write_text(json.dumps(d))
    assert Result.load(str(tmp_path / "out")).flexdlcc_version is None


def test_cli_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"flexdlcc {flexdlcc.__version__}"


# ---- no_load_speed = inf --------------------------------------------------------------------
def test_motor_infinite_no_load_speed_is_a_pure_stall_torque_bound():
    m = flexdlcc.Motor(0.63, math.inf)
    assert m.K1 == 0.63 and m.K2 == 0.0
    lo, hi = m.torque_bounds([0.0, 100.0, -3.0])
    assert np.all(lo == -0.63) and np.all(hi == 0.63)
    for bad in (-math.inf, math.nan, 0.0, -1.0):
        with pytest.raises(ValueError, match="no_load_speed"):
            flexdlcc.Motor(0.63, bad)
    with pytest.raises(ValueError, match="stall_torque"):
        flexdlcc.Motor(math.inf, 3.5)


def test_problem_file_accepts_infinite_no_load_speed():
    pf = parse_problem(tomllib.loads(RIGID.replace("no_load_speed = 20.0", "no_load_speed = inf")), "p.toml")
    assert pf.problem.K2.tolist() == [0.0]
    with pytest.raises(ProblemFileError, match="motors.no_load_speed"):
        parse_problem(tomllib.loads(RIGID.replace("no_load_speed = 20.0", "no_load_speed = nan")), "p.toml")
    with pytest.raises(ProblemFileError, match="motors.stall_torque"):
        parse_problem(tomllib.loads(RIGID.replace("stall_torque = 4.0", "stall_torque = inf")), "p.toml")


def test_solve_with_infinite_no_load_speed_matches_a_huge_one():
    opt = dict(max_iterations=20, initial_torque="zero")
    a = flexdlcc.solve(rigid(no_load_speed=math.inf), **opt)
    b = flexdlcc.solve(rigid(no_load_speed=1e12), **opt)
    assert a.converged and a.verified, a.message
    assert a.payload_mass == pytest.approx(b.payload_mass, rel=1e-6)
    assert a.summary()["problem"]["motors"][0]["no_load_speed"] is None  # inf: null in JSON


# ---- [solver] keys ----------------------------------------------------------------------------
def test_solver_keys_are_the_serialisable_solver_options_fields():
    names = {f.name for f in fields(SolverOptions)}
    assert set(SOLVER_KEYS) == names - {"callback", "progress"}
    # the ones docs/design.md and docs/usage.md name and the old list had left out
    assert {"expand_ratio", "tolerance_continuation", "path_continuation"} <= set(SOLVER_KEYS)


@pytest.mark.parametrize("key", SOLVER_KEYS)
def test_every_solver_key_is_validated(key):
    data = tomllib.loads(RIGID)
    data["solver"] = {key: {"not": "a value"}}
    with pytest.raises(ProblemFileError, match=rf"solver\.{key}\b"):
        parse_problem(data, "p.toml")


@pytest.mark.parametrize("key, good, bad, words", [
    ("expand_ratio", 0.5, -0.5, ["solver.expand_ratio", "> 0"]),
    ("tolerance_continuation", [100.0, 10.0], [10.0, 0.5], ["solver.tolerance_continuation[1]", ">= 1"]),
    ("path_continuation", [0.1, 0.01], [0.1, -0.01], ["solver.path_continuation[1]", "> 0"]),
    ("tip_continuation", [math.inf, 1.4], [2.0, 0.5], ["solver.tip_continuation[1]", ">= 1"]),
    ("penalty_continuation", [0.1, 1.0], [0.0], ["solver.penalty_continuation[0]", "> 0"]),
    ("verify_rtol", 1e-8, 2.0, ["solver.verify_rtol"]),
    ("lp_tolerance_fraction", 1.0, 1.5, ["solver.lp_tolerance_fraction", "<= 1"]),
    ("mode_continuation", [1, 2], [1, 0], ["solver.mode_continuation[1]", "[1, 19]"]),
    ("refine_sub_steps", 1, 7, ["solver.refine_sub_steps", "[0, 6]"]),
])
def test_solver_keys_ranges(key, good, bad, words):
    data = tomllib.loads(RIGID)
    data["solver"] = {key: good}
    pf = parse_problem(data, "p.toml")
    opt = SolverOptions(**pf.solver)
    assert getattr(opt, key) == (tuple(good) if key in ("penalty_continuation", "mode_continuation", "tip_continuation")
                                 else good)
    data["solver"] = {key: bad}
    with pytest.raises(ProblemFileError) as exc:
        parse_problem(data, "p.toml")
    for w in words:
        assert w in str(exc.value), (w, str(exc.value))


# ---- did you mean -----------------------------------------------------------------------------
@pytest.mark.parametrize("old, new, words", [
    ("t_final = 1.0", "t_finale = 1.0", ["t_finale", "did you mean 't_final'"]),
    ("[motors]", "[motor]", ["motor", "did you mean 'motors'"]),
    ("length = 1.0", "lenght = 1.0", ["arm.links[0].lenght", "did you mean 'length'"]),
    ("no_load_speed = 20.0", "no_load_speed = 20.0\nstall_torq = 1.0", ["motors.stall_torq", "did you mean 'stall_torque'"]),
    ("q = [1.0]", "q = [1.0]\nelbo = 'up'", ["goal.elbo", "did you mean 'elbow'"]),
])
def test_did_you_mean(old, new, words):
    text = RIGID.replace(old, new, 1)
    assert text != RIGID
    with pytest.raises(ProblemFileError) as exc:
        parse_problem(tomllib.loads(text), "p.toml")
    for w in words:
        assert w in str(exc.value), (w, str(exc.value))


@pytest.mark.parametrize("table, key, close", [
    ("solver", "max_iteration", "max_iterations"), ("constraints", "dmax", "d_max"),
    ("objective", "payload_mass", "payload_max"), ("arm", "gravitation", "gravity"),
])
def test_did_you_mean_in_tables(table, key, close):
    data = tomllib.loads(RIGID)
    data.setdefault(table, {})[key] = 1
    with pytest.raises(ProblemFileError) as exc:
        parse_problem(data, "p.toml")
    assert f"{table}.{key}" in str(exc.value) and f"did you mean {close!r}" in str(exc.value), str(exc.value)


def test_nested_table_did_you_mean_and_misplaced_key():
    data = tomllib.loads(RIGID)
    data["constraints"] = {"final_tolerance": {"deflection_rat": 1e-3}}
    with pytest.raises(ProblemFileError, match=r"constraints\.final_tolerance\.deflection_rat.*did you mean 'deflection_rate'"):
        parse_problem(data, "p.toml")
    data = tomllib.loads(RIGID)
    data["d_max"] = 0.01  # a constraints key at the top level
    with pytest.raises(ProblemFileError, match=r"d_max.*constraints\.d_max"):
        parse_problem(data, "p.toml")
    data = tomllib.loads(RIGID)
    data["solver"] = {"zzz": 1}  # nothing close: no guess, the allowed keys
    with pytest.raises(ProblemFileError) as exc:
        parse_problem(data, "p.toml")
    assert "did you mean" not in str(exc.value) and "max_iterations" in str(exc.value)


# ---- simulate: torques of another problem ------------------------------------------------------
def test_verify_refuses_torques_of_the_wrong_shape():
    p = rigid()
    X = np.zeros((p.set_points + 1, p.arm.n_state))
    with pytest.raises(ValueError) as exc:
        verify(p, np.zeros((7, 1)), 0.0, 0.0, X)
    assert "(10, 1)" in str(exc.value) and "(7, 1)" in str(exc.value)


def test_arm_simulate_shape_message_says_what_the_rows_are():
    p = rigid()
    with pytest.raises(ValueError) as exc:
        p.arm.simulate(p.X_initial, p.t, np.zeros((7, 1)))
    msg = str(exc.value)
    assert "(10, 1)" in msg and "(7, 1)" in msg and "interval" in msg and "joint" in msg, msg


def test_cli_simulate_refuses_torques_solved_for_another_problem(tmp_path, capsys):
    a = tmp_path / "a.toml"
    a.write_text(RIGID)
    b = tmp_path / "b.toml"
    b.write_text(RIGID.replace("t_final = 1.0", "t_final = 1.5").replace("stall_torque = 4.0", "stall_torque = 3.0"))
    out = tmp_path / "res"
    fake_result(load_problem_file(str(a)).problem).save(str(out))
    # the same problem: simulated (zero torques do not reach the goal: exit 1, not 2)
    assert cli.main(["simulate", str(a), "--torques", str(out), "--quiet"]) == 1
    capsys.readouterr()
    # same shape, another problem: refused, naming what differs
    assert cli.main(["simulate", str(b), "--torques", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "another problem" in err and "t_final" in err and "motors" in err and "--other-problem" in err, err
    # the CSV beside result.json is checked the same way
    assert cli.main(["simulate", str(b), "--torques", str(out / "trajectory.csv"), "--quiet"]) == 2
    capsys.readouterr()
    # a result saved as one .npz carries its summary inside: checked too
    fake_result(load_problem_file(str(a)).problem).save(str(tmp_path / "x.npz"))
    assert cli.main(["simulate", str(b), "--torques", str(tmp_path / "x.npz"), "--quiet"]) == 2
    assert "another problem" in capsys.readouterr().err
    # asked for: simulated, with a warning, and the difference recorded
    assert cli.main(["simulate", str(b), "--torques", str(out), "--other-problem", "--json"]) == 1
    cap = capsys.readouterr()
    assert "warning" in cap.err and "t_final" in cap.err
    s = json.loads(cap.out)
    assert "t_final" in s["problem_differs"] and s["flexdlcc_version"] == flexdlcc.__version__


# ---- messages and units ------------------------------------------------------------------------
def test_solve_messages_say_what_the_stopping_tests_are():
    p = rigid()
    r = flexdlcc.solve(p, max_iterations=1, initial_torque="zero", verify=False)
    assert "eqs." not in r.message and "35" not in r.message, r.message
    assert "stopping tests" in r.message and "payload change" in r.message, r.message
    r = flexdlcc.solve(p, max_iterations=20, initial_torque="zero", verify=False)
    assert r.converged, r.message
    assert "eqs." not in r.message and "stopping tests" in r.message and f"after {r.iterations} iterations" in r.message


def test_no_equation_numbers_in_user_facing_strings():
    """Messages and docstrings say what is meant; the paper's equation numbers stay in comments."""
    import ast
    import pathlib
    for path in pathlib.Path(flexdlcc.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                assert "35-37" not in node.value, (path.name, node.value[:200])


def test_final_error_rows_and_reasons_carry_units():
    v = Verification(rtol=1e-9, final_error={"joint_position": 1e-5, "joint_velocity": 2e-5, "deflection": 3e-6,
                                             "deflection_rate": 4e-6},
                     final_tolerance={"joint_position": 1e-3, "joint_velocity": 1e-3, "deflection": 1e-4,
                                      "deflection_rate": math.inf},
                     peak_tip_deflection=0.01, d_max=None, residual_vibration=1e-4, worst_torque_violation=-0.1,
                     torque_violation_allowed=4e-3, discretisation_gap=1e-7, verified=True)
    rows = dict(cli._verification_rows(v))
    assert rows["final joint_position"] == "1e-05 rad (tolerance 0.001 rad)"
    assert rows["final joint_velocity"] == "2e-05 rad/s (tolerance 0.001 rad/s)"
    assert rows["final deflection"] == "3e-06 m (tolerance 0.0001 m)"
    assert rows["final deflection_rate"].startswith("4e-06 m/s (not imposed")
    assert rows["torque-bound violation"] == "-0.1 N m (allowed 0.004 N m)"
    # the verification's own reasons too
    p = rigid()
    X = np.zeros((p.set_points + 1, p.arm.n_state))
    w = verify(p, np.zeros((10, 1)), 0.0, 0.0, X)
    assert not w.verified
    assert any(r.startswith("final joint_position error") and r.count(" rad") == 2 for r in w.reasons), w.reasons
