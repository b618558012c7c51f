"""The command line with problem files end to end in subprocesses: solve, simulate, plot,
exit codes, malformed problem files, the examples, and the figures."""
import json
import os
import pathlib
import subprocess
import sys

import pytest
from _problems import RIGID

ROOT = pathlib.Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / "examples").glob("*.toml"))
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FIGS = ("joints", "torques", "tip_path", "payload", "deflection")



# A two-link flexible arm, small enough for a quick solve.
TWO_LINK = """
name = "two-link-small"
t_final = 1.0
set_points = 6
[arm]
tip_mass = 0.1
[[arm.links]]
length = 1.05
mass_per_length = 4.05e-3
EI = 2.0394
modes = 1
[[arm.links]]
length = 1.05
mass_per_length = 4.05e-3
EI = 2.0394
modes = 1
[motors]
stall_torque = 0.63
no_load_speed = 3.5
[start]
q = [0.0, 1.5707963267948966]
[goal]
tip = [0.8833333333333333, 0.9666666666666667]
[constraints]
d_max = 0.01
[solver]
max_iterations = 3
initial_torque = "zero"
"""


def run(*args, cwd=None):
    # the child imports the same flexdlcc as this process (the installed one in CI)
    import flexdlcc
    env = dict(os.environ)
    env["PYTHONPATH"] = os.path.dirname(os.path.dirname(flexdlcc.__file__)) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "flexdlcc", *map(str, args)], capture_output=True, text=True,
                          timeout=600, env=env, cwd=cwd)


def write(tmp_path, text, name="problem.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def assert_png(path):
    data = pathlib.Path(path).read_bytes()
    assert data[:8] == PNG_MAGIC, path
    assert len(data) > 5000, f"{path} is suspiciously small ({len(data)} bytes)"


@pytest.fixture(scope="module")
def rigid_result(tmp_path_factory):
    """A solved, verified rigid case saved with its figures."""
    d = tmp_path_factory.mktemp("rigid")
    prob = write(d, RIGID)
    out = d / "out"
    p = run("solve", prob, "--out", out, "--json")
    return prob, out, p


# ---- solve ------------------------------------------------------------------------------------
def test_solve_converged_exit_0_json_and_files(rigid_result):
    prob, out, p = rigid_result
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)  # stdout is JSON only
    assert s["status"] == "converged" and s["verified"] is True
    assert s["payload_mass"] > 0
    assert s["problem"]["set_points"] == 10
    for f in ("result.json", "trajectory.npz", "trajectory.csv"):
        assert (out / f).stat().st_size > 0
    for stem in FIGS:
        assert_png(out / f"{stem}.png")
        assert (out / f"{stem}.pdf").read_bytes()[:5] == b"%PDF-"
    assert sorted(s["figures"]) == sorted(str(out / f"{stem}.{e}") for stem in FIGS for e in ("png", "pdf"))


def test_solve_not_converged_exit_1_and_summary_table(tmp_path):
    prob = write(tmp_path, TWO_LINK)
    p = run("solve", prob, "--max-iterations", "1", "--no-plots", "--out", tmp_path / "o")
    assert p.returncode == 1, p.stderr
    assert "status" in p.stdout and "payload" in p.stdout and "verified" in p.stdout
    assert (tmp_path / "o" / "result.json").exists()
    assert not list((tmp_path / "o").glob("*.png"))  # --no-plots


def test_solve_json_with_verbose_progress_keeps_stdout_json(tmp_path):
    prob = write(tmp_path, TWO_LINK)
    p = run("solve", prob, "--json", "--verbose", "--set-points", "4")
    assert p.returncode in (0, 1, 3), p.stderr
    s = json.loads(p.stdout)
    assert s["problem"]["set_points"] == 4
    # --verbose: one DEBUG log line per iteration on stderr, with the history record's fields
    its = [l for l in p.stderr.splitlines() if l.startswith("flexdlcc DEBUG: ") and " iteration=" in l]
    assert len(its) == s["iterations"] and all("payload_mass=" in l for l in its)


def test_solve_quiet_prints_nothing(tmp_path):
    prob = write(tmp_path, TWO_LINK)
    p = run("solve", prob, "--quiet")
    assert p.returncode == 1
    assert p.stdout == "" and p.stderr == ""


# ---- examples ----------------------------------------------------------------------------------
def test_there_are_the_three_examples():
    names = {p.name for p in EXAMPLES}
    assert {"paper_two_link.toml", "three_link_two_modes.toml", "vertical_gravity.toml"} <= names


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda p: p.stem)
def test_example_loads_and_runs(example, tmp_path):
    p = run("solve", example, "--set-points", "4", "--max-iterations", "2", "--initial-torque", "zero",
            "--json", "--quiet", "--out", tmp_path / "o", "--format", "png")
    assert p.returncode in (0, 1, 3), p.stderr
    s = json.loads(p.stdout)
    assert s["problem"]["set_points"] == 4
    assert s["iterations"] >= 1
    assert (p.returncode == 0) == (s["verdict"] == "holds")
    assert (p.returncode in (0, 3)) == (s["status"] == "converged" and s["verified"])
    for stem in FIGS:
        assert_png(tmp_path / "o" / f"{stem}.png")


def test_examples_describe_what_they_say():
    from flexdlcc.problem_file import load_problem_file
    paper = load_problem_file(ROOT / "examples" / "paper_two_link.toml").problem
    assert paper.arm.n_links == 2 and paper.d_max == 0.05 and paper.set_points == 30
    assert [l.hub_inertia for l in paper.arm.links] == [0.01, 0.01]  # motor rotor inertia (the paper: none)
    assert paper.motors[0].K1 == 0.63 and abs(paper.motors[0].K2 - 0.18) < 1e-12
    three = load_problem_file(ROOT / "examples" / "three_link_two_modes.toml").problem
    assert three.arm.n_links == 3 and [l.modes for l in three.arm.links] == [2, 2, 2]
    vert = load_problem_file(ROOT / "examples" / "vertical_gravity.toml").problem
    assert vert.arm.gravity[1] < 0 and vert.arm.n_links == 1 and vert.arm.n_coordinates == 2
    # gravity: the static load capacity bounds the payload below payload_max
    assert 0 < vert.slcc < vert.payload_max and vert.payload_bound == vert.slcc


# ---- simulate ----------------------------------------------------------------------------------
def test_simulate_npz_and_csv_agree_and_match_solve(rigid_result, tmp_path):
    prob, out, p0 = rigid_result
    s0 = json.loads(p0.stdout)
    a = run("simulate", prob, "--torques", out / "trajectory.npz", "--json", "--out", tmp_path / "sim")
    b = run("simulate", prob, "--torques", out / "trajectory.csv", "--json")
    assert a.returncode == 0, a.stderr
    assert b.returncode == 0, b.stderr
    sa, sb = json.loads(a.stdout), json.loads(b.stdout)
    assert sa["payload_mass"] == pytest.approx(s0["payload_mass"])  # read from result.json
    assert sa["verified"] is True
    for g, e in sa["verification"]["final_error"].items():
        assert e == pytest.approx(sb["verification"]["final_error"][g], abs=1e-12)
        assert e == pytest.approx(s0["verification"]["final_error"][g], abs=1e-9)
    assert (tmp_path / "sim" / "simulation.json").stat().st_size > 0
    assert (tmp_path / "sim" / "simulation.csv").stat().st_size > 0


def test_simulate_heavier_payload_fails_exit_1(rigid_result):
    prob, out, p0 = rigid_result
    p = run("simulate", prob, "--torques", out / "trajectory.npz", "--payload-mass", "5")
    assert p.returncode == 1
    assert "verified" in p.stdout and "False" in p.stdout


def test_simulate_wrong_torque_shape_exit_2(rigid_result, tmp_path):
    prob, out, _ = rigid_result
    p = run("simulate", prob, "--torques", out / "trajectory.npz", "--set-points", "7", "--out", tmp_path / "sim")
    assert p.returncode == 2
    assert "do not fit" in p.stderr and "(7, 1)" in p.stderr
    assert not (tmp_path / "sim").exists()
    p = run("simulate", prob, "--torques", tmp_path / "missing.npz")
    assert p.returncode == 2 and "no such file" in p.stderr


# ---- plot --------------------------------------------------------------------------------------
def test_plot_result_folder(rigid_result, tmp_path):
    _, out, _ = rigid_result
    figs = tmp_path / "figs"
    p = run("plot", out, "--out", figs, "--format", "png")
    assert p.returncode == 0, p.stderr
    assert sorted(pathlib.Path(l).name for l in p.stdout.split()) == sorted(f"{s}.png" for s in FIGS)
    for stem in FIGS:
        assert_png(figs / f"{stem}.png")
    assert not list(figs.glob("*.pdf"))


def test_plot_bad_folder_exit_2(tmp_path):
    p = run("plot", tmp_path)
    assert p.returncode == 2 and "not a result folder" in p.stderr
    p = run("plot", tmp_path, "--format", "gif")
    assert p.returncode == 2 and "gif" in p.stderr


def test_missing_matplotlib_is_a_clear_error(rigid_result, monkeypatch, capsys):
    from flexdlcc import cli, plotting
    _, out, _ = rigid_result
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    with pytest.raises(plotting.PlottingUnavailable, match="pip install"):
        plotting.require_matplotlib()
    assert cli.main(["plot", str(out)]) == 2
    assert "matplotlib" in capsys.readouterr().err


def test_bad_problem_file_reported_before_the_figures(tmp_path, monkeypatch, capsys):
    # with --out the figures are on by default; a bad value in the file is the error to report,
    # whether or not matplotlib can be imported
    from flexdlcc import cli
    prob = write(tmp_path, BAD[0][1](TWO_LINK), "bad.toml")  # EI = -1.0 on the second link
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    assert cli.main(["solve", str(prob), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "arm.links[1].EI" in err and "-1.0" in err, err
    assert "matplotlib" not in err, err
    assert not (tmp_path / "out").exists()


# ---- bad problem files -------------------------------------------------------------------------
def _mutate(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


BAD = [
    # (id, mutation of TWO_LINK, words the message must contain)
    ("negative-EI", lambda s: s[::-1].replace("EI = 2.0394"[::-1], "EI = -1.0"[::-1], 1)[::-1],
     ["arm.links[1].EI", "-1.0", "> 0"]),
    ("EI-string", lambda s: _mutate(s, "EI = 2.0394", 'EI = "stiff"'), ["arm.links[0].EI", "stiff", "real number"]),
    ("too-many-modes", lambda s: _mutate(s, "modes = 1", "modes = 99"), ["arm.links[0].modes", "99"]),
    ("unknown-link-key", lambda s: _mutate(s, "modes = 1", "modes = 1\nstiffness = 3"),
     ["arm.links[0].stiffness", "unknown key", "EI", "mass_per_length"]),
    ("unknown-top-key", lambda s: "colour = 'red'\n" + s, ["colour", "unknown key", "t_final"]),
    ("missing-t_final", lambda s: _mutate(s, "t_final = 1.0", ""), ["t_final", "missing"]),
    ("zero-t_final", lambda s: _mutate(s, "t_final = 1.0", "t_final = 0.0"), ["t_final", "> 0"]),
    ("set_points-1", lambda s: _mutate(s, "set_points = 6", "set_points = 1"), ["set_points", "[2, 100000]"]),
    ("set_points-float", lambda s: _mutate(s, "set_points = 6", "set_points = 6.5"), ["set_points", "integer"]),
    ("bad-scheme", lambda s: "scheme = 'rk5'\n" + s, ["scheme", "rk5", "rk4"]),
    ("three-motors", lambda s: _mutate(s, "[motors]\nstall_torque = 0.63\nno_load_speed = 3.5",
                                        "[[motors]]\nstall_torque = 1.0\nno_load_speed = 2.0\n" * 3),
     ["motors", "3", "one per joint"]),
    ("negative-stall", lambda s: _mutate(s, "stall_torque = 0.63", "stall_torque = -0.63"),
     ["motors.stall_torque", "-0.63"]),
    ("missing-no-load", lambda s: _mutate(s, "no_load_speed = 3.5", ""), ["motors.no_load_speed", "missing"]),
    ("start-q-length", lambda s: _mutate(s, "q = [0.0, 1.5707963267948966]", "q = [0.0]"),
     ["start.q", "2 values"]),
    ("start-both", lambda s: _mutate(s, "q = [0.0, 1.5707963267948966]", "q = [0.0, 1.0]\ntip = [1.0, 1.0]"),
     ["start", "exactly one of"]),
    ("goal-out-of-reach", lambda s: _mutate(s, "tip = [0.8833333333333333, 0.9666666666666667]", "tip = [5.0, 0.0]"),
     ["goal.tip", "out of reach"]),
    ("bad-elbow", lambda s: _mutate(s, "tip = [0.8833333333333333, 0.9666666666666667]",
                                    "tip = [0.8833333333333333, 0.9666666666666667]\nelbow = 'sideways'"),
     ["goal.elbow", "sideways", "nearest"]),
    ("d_max-negative", lambda s: _mutate(s, "d_max = 0.01", "d_max = -0.01"), ["constraints.d_max", "-0.01", "> 0"]),
    ("d_max-string", lambda s: _mutate(s, "d_max = 0.01", "d_max = 'big'"), ["constraints.d_max", "big"]),
    ("polygon-2", lambda s: _mutate(s, "d_max = 0.01", "d_max = 0.01\npolygon_sides = 2"),
     ["constraints.polygon_sides", "[3, 1000]"]),
    ("torque-not-bool", lambda s: _mutate(s, "d_max = 0.01", "d_max = 0.01\ntorque = 1"),
     ["constraints.torque", "true or false"]),
    ("nothing-bounds", lambda s: _mutate(s, "d_max = 0.01", "torque = false"), ["constraints.torque", "payload_max"]),
    ("joint-bounds-order", lambda s: _mutate(s, "d_max = 0.01", "d_max = 0.01\njoint_lower = 1.0\njoint_upper = 0.0"),
     ["constraints.joint_lower", "joint_upper"]),
    ("speed-per-joint", lambda s: _mutate(s, "d_max = 0.01", "d_max = 0.01\njoint_speed_max = [1.0, 2.0, 3.0]"),
     ["constraints.joint_speed_max", "one per joint"]),
    ("final-tol-zero", lambda s: s + "\n[constraints.final_tolerance]\ndeflection = 0.0\n",
     None),  # TOML: [constraints.final_tolerance] after [solver] is fine; checked below
    ("final-tol-unknown", lambda s: _mutate(s, "d_max = 0.01", "d_max = 0.01\nfinal_tolerance = {angle = 1e-3}"),
     ["constraints.final_tolerance.angle", "unknown key", "joint_position"]),
    ("payload-max-negative", lambda s: s + "\n[objective]\npayload_max = -1.0\n", ["objective.payload_max", ">= 0"]),
    ("solver-form", lambda s: _mutate(s, "max_iterations = 3", "max_iterations = 3\nform = 'dense'"),
     ["solver.form", "dense", "sparse"]),
    ("solver-iterations-0", lambda s: _mutate(s, "max_iterations = 3", "max_iterations = 0"),
     ["solver.max_iterations", "[1, 100000]"]),
    ("solver-unknown", lambda s: _mutate(s, "max_iterations = 3", "max_iterations = 3\nspeed = 'fast'"),
     ["solver.speed", "unknown key", "max_iterations"]),
    ("mesh-entry", lambda s: _mutate(s, "max_iterations = 3", "max_iterations = 3\nmesh = [3, 1]"),
     ["solver.mesh[1]", "[2, 100000]"]),
    ("not-toml", lambda s: s + "\nthis is = not = toml\n", ["not valid TOML"]),
    ("links-empty", lambda s: "t_final = 1.0\n[arm]\nlinks = []\n[motors]\nstall_torque = 1.0\nno_load_speed = 1.0\n"
                              "[start]\nq = [0.0]\n[goal]\nq = [1.0]\n", ["arm.links", "one or more"]),
]


@pytest.mark.parametrize("case", BAD, ids=[b[0] for b in BAD])
def test_bad_problem_file_exit_2_names_key_and_writes_nothing(case, tmp_path):
    ident, mutate, words = case
    text = mutate(TWO_LINK)
    if ident == "final-tol-zero":  # a table after [solver]: put it in the right place instead
        text = _mutate(TWO_LINK, "d_max = 0.01", "d_max = 0.01\nfinal_tolerance = {deflection = 0.0}")
        words = ["constraints.final_tolerance.deflection", "> 0"]
    prob = write(tmp_path, text, "bad.toml")
    out = tmp_path / "out"
    p = run("solve", prob, "--out", out)
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    assert str(prob) in p.stderr  # the file is named
    for w in words:
        assert w in p.stderr, (w, p.stderr)
    assert p.stderr.count("\n") <= 3, p.stderr  # a message, not a traceback
    assert "Traceback" not in p.stderr
    assert p.stdout == ""
    assert not out.exists()  # nothing written
    # simulate checks the same file the same way
    q = run("simulate", prob, "--torques", tmp_path / "none.npz")
    assert q.returncode == 2 and words[0] in q.stderr


def test_missing_problem_file_and_bad_options_exit_2(tmp_path):
    p = run("solve", tmp_path / "nope.toml", "--out", tmp_path / "o")
    assert p.returncode == 2 and "no such file" in p.stderr
    assert not (tmp_path / "o").exists()
    prob = write(tmp_path, TWO_LINK)
    for args in (["--set-points", "1"], ["--max-iterations", "0"], ["--scheme", "rk5"], ["--set-points", "x"]):
        p = run("solve", prob, "--out", tmp_path / "o", *args)
        assert p.returncode == 2, (args, p.stderr)
        assert not (tmp_path / "o").exists()
    p = run("frobnicate")
    assert p.returncode == 2


def test_unreachable_goal_reports_minimum_t_final(tmp_path):
    """A goal out of reach in t_final: exit 1, the message says the run is locally infeasible
    and names the final-state slack left, and
    --min-t-final reports the shortest reachable t_final, above the bang-bang bound of the
    same arm without back-EMF (K2 = 0), sqrt(4 theta J / K1)."""
    p = write(tmp_path, RIGID.replace("t_final = 1.0", "t_final = 0.2"))
    out = tmp_path / "res"
    r = run("solve", p, "--min-t-final", "--out", out, "--no-plots", "--quiet")
    assert r.returncode == 1, r.stderr
    saved = json.loads((out / "result.json").read_text())
    assert saved["status"] == "lp_infeasible"
    assert "locally infeasible" in saved["message"] and "final joint position slack" in saved["message"]
    t_min = saved["minimum_t_final"]
    J = 1.0 / 3 + 0.1
    assert (4 * 1.0 * J / 4.0) ** 0.5 < t_min < 2.0
    assert "bisection" in saved["message"]
