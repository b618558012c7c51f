"""The convergence study (flexdlcc.converge): the capacity of the arm, refined in set points,
torque shape and modes until it stops moving."""
import csv
import json
import warnings

import pytest

import flexdlcc
from flexdlcc.cli import main
from flexdlcc.convergence import Level, _refine, richardson_error

from _problems import one_link_toml

# cases.stiff_one_link: a stiff link on a heavy hub, motor without speed limit (K2 = 0). As EI
# grows it tends to the rigid arm, whose rest-to-rest capacity over an angle th in t_f is
# closed form (bang-bang, switching at t_f / 2): J = K1 t_f^2 / (4 th) = hub + mu L^3 / 3 + (m_e + m_p) L^2.
RIGID_CAPACITY = (4.0 * 1.0 / 4 - 0.2 - 1.0 / 3) - 0.1  # 0.3667 kg, by hand
STIFF_TOML = one_link_toml(2000.0, name="stiff-one-link", hub_inertia=0.2, no_load_speed="inf")


def stiff_problem(set_points=10):
    return flexdlcc.cases.stiff_one_link(set_points=set_points)


def test_the_rigid_limit_by_hand():
    assert flexdlcc.cases.stiff_rigid_capacity() == pytest.approx(RIGID_CAPACITY, rel=1e-15)


@pytest.fixture(scope="module")
def study():
    lines = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = flexdlcc.converge(stiff_problem(), rtol=0.01, max_modes=1, max_set_points=160, progress=lines.append,
                              options=flexdlcc.SolverOptions(progress=False))
    return s, lines


def test_stiff_link_converges_to_its_rigid_capacity(study):
    s, lines = study
    assert s.converged and s.holds, s.message
    # the flexible link carries what the rigid arm does, to the study's 1 %
    assert abs(s.payload_mass - RIGID_CAPACITY) <= 0.01 * RIGID_CAPACITY, (s.payload_mass, RIGID_CAPACITY)
    assert s.exhausted == ["modes"] and "modes not refinable further" in s.message
    final = s.levels[s.final_level]
    assert final.status == "converged" and final.verified and final.refined_verified
    # every neighbour of the final level moved the payload by at most rtol
    neighbours = [lv for lv in s.levels if lv.parent == s.final_level]
    assert {lv.refines for lv in neighbours} == {"set_points", "torque"}
    for lv in neighbours:
        assert abs(lv.payload_mass - final.payload_mass) <= 0.01 * final.payload_mass, lv
    # held torques carry a bang-bang optimum on a coarse grid, linear ones need more points:
    # the study kept the held shape and refined the set points
    assert s.levels[0].torque == "hold" and final.torque == "hold" and final.set_points > 10
    coarse_linear = next(lv for lv in s.levels if lv.torque == "linear" and lv.set_points == 10)
    assert coarse_linear.payload_mass < 0.8 * s.levels[0].payload_mass
    assert 0 < s.error_estimate <= 0.01 * s.payload_mass
    assert s.result.payload_mass == s.payload_mass and s.levels[s.answer_level].payload_mass == s.payload_mass
    assert len(lines) == len(s.levels) + 1 and lines[0].startswith("converge: level 0 (m = 10, hold, modes 1")


def test_levels_start_from_their_parent(study):
    s, _ = study
    for lv in s.levels[1:]:
        parent = s.levels[lv.parent]
        assert lv.start.startswith(("previous", "options"))
        assert lv.change == pytest.approx(abs(lv.payload_mass - parent.payload_mass)
                                          / max(lv.payload_mass, parent.payload_mass))
        same = (lv.set_points == parent.set_points, lv.torque == parent.torque, lv.modes == parent.modes)
        assert sum(same) == 2, (lv, parent)  # one direction at a time
    # Each level names the sub-steps its result was solved on (after any refinement).
    assert [lv.n_sub for lv in s.levels] == [r.problem["n_sub"] for r in s.results]


def test_study_is_saved_as_open_files(study, tmp_path):
    s, _ = study
    written = s.save(str(tmp_path / "st"))
    d = json.loads((tmp_path / "st" / "convergence.json").read_text())
    assert d["converged"] is True and d["holds"] is True and len(d["levels"]) == len(s.levels)
    assert d["payload_mass"] == s.payload_mass and d["result"]["payload_mass"] == s.payload_mass
    with open(tmp_path / "st" / "levels.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(s.levels) and rows[0]["modes"] == "1" and rows[0]["torque"] == "hold"
    assert (tmp_path / "st" / "result" / "result.json").is_file()
    assert (tmp_path / "st" / "levels" / "00" / "trajectory.npz").is_file()
    assert (tmp_path / "st" / "convergence.png").stat().st_size > 1000
    assert str(tmp_path / "st" / "convergence.png") in written
    back = flexdlcc.Result.load(str(tmp_path / "st" / "result"))
    assert back.payload_mass == s.payload_mass and back.verdict == flexdlcc.Verdict.HOLDS


def _level(i, m, P, torque="hold", modes=(1,), parent=None):
    return Level(index=i, set_points=m, torque=torque, modes=list(modes), n_sub=1, payload_mass=P,
                 status="converged", verified=True, refined_verified=True, iterations=1, seconds=0.0,
                 refines="set_points" if parent is not None else "start", parent=parent)


@pytest.mark.parametrize("order", [1, 2])
def test_richardson_estimate_is_exact_for_a_power_law(order):
    # P(m) = P_inf - C / m^p: the error of the finest level is estimated exactly, p measured.
    P = lambda m: 0.5 - 0.3 / m ** order  # noqa: E731
    levels = [_level(0, 10, P(10)), _level(1, 20, P(20), parent=0), _level(2, 40, P(40), parent=1)]
    assert richardson_error(levels, 1) == pytest.approx(0.5 - P(40), rel=1e-12)
    # without the coarse level the torque shape's order is assumed: 1 for hold, 2 for linear
    two = [_level(0, 20, P(20), torque="linear"), _level(1, 40, P(40), torque="linear", parent=0)]
    assert richardson_error(two, 0) == pytest.approx((P(40) - P(20)) / 3, rel=1e-12)
    assert richardson_error(levels, 2) == 0.0  # no finer level: nothing to estimate from


def test_neighbours_in_each_direction():
    p = stiff_problem()
    assert _refine(p, "set_points", 960, 4).set_points == 20
    assert _refine(p, "set_points", 15, 4) is None
    lin = _refine(p, "torque", 960, 4)
    assert lin.linear_torque and lin.torque_nodes == 11
    assert not _refine(lin, "torque", 960, 4).linear_torque  # the other shape, both ways
    assert [l.modes for l in _refine(p, "modes", 960, 4).arm.links] == [2]
    more = _refine(p, "modes", 960, 4, mode_scheme="radau3")
    assert more.scheme_used == "radau3" and more.n_sub_used < _refine(p, "modes", 960, 4).n_sub_used
    assert _refine(p, "modes", 960, 1) is None
    trap = p.replace(scheme="trapezoid")
    assert _refine(trap, "torque", 960, 4) is None  # the trapezoid scheme is linear only
    rigid = flexdlcc.cases.stiff_one_link(modes=0)
    assert _refine(rigid, "modes", 960, 4) is None


def test_bad_study_arguments_are_named():
    p = stiff_problem()
    with pytest.raises(ValueError, match="rtol must be in"):
        flexdlcc.converge(p, rtol=1.5)
    with pytest.raises(ValueError, match="directions must be"):
        flexdlcc.converge(p, directions=("mesh",))
    with pytest.raises(ValueError, match="flexdlcc.Problem"):
        flexdlcc.converge("paper")
    assert main(["converge", "nonexistent.toml", "--quiet"]) == 2


def test_cli_study_that_runs_out_of_set_points_exits_3(tmp_path, capsys):
    # Up to 20 set points only: held and linear torques still differ by 13 % there, so the
    # study cannot converge; its last level verifies and holds: exit 3, files written.
    f = tmp_path / "stiff.toml"
    f.write_text(STIFF_TOML)
    code = main(["converge", str(f), "--max-set-points", "20", "--max-modes", "1", "--out", str(tmp_path / "o")])
    out = capsys.readouterr().out
    assert code == 3, out
    assert "NOT converged" in out and "cannot be refined further" in out
    d = json.loads((tmp_path / "o" / "convergence.json").read_text())
    assert d["converged"] is False and d["payload_mass"] is None  # no answer: NaN, null in JSON
    assert (tmp_path / "o" / "convergence.png").is_file()


def test_cli_case_converge_is_the_readme_main_job(capsys):
    # flexdlcc case stiff-one-link --converge --max-modes 1: converged, holds, exit 0; no path
    assert main(["case", "stiff-one-link", "--converge", "--max-modes", "1"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[1].startswith("capacity 0.367") and "holds on the refined model" in out
    assert main(["case", "stiff-one-link", "--path", "--quiet"]) == 2


def test_study_flags_without_converge_are_refused(capsys):
    assert main(["case", "stiff-one-link", "--rtol", "0.05", "--quiet"]) == 2
    assert "--rtol belong to the convergence study: add --converge" in capsys.readouterr().err
