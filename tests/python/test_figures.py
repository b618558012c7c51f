"""The figures (flexdlcc.plotting) read well: joints from the continuous re-simulation, the tip
path zoomed on the motion, the payload history told apart by phase and run, the torque legend
clear of the bounds, d_max titles; and `flexdlcc case --plots` without --out is refused before
the solve."""
import dataclasses
import math

import numpy as np
import pytest

pytest.importorskip("matplotlib")

import flexdlcc
from flexdlcc import cli, plotting
from flexdlcc.result import IterationRecord


@pytest.fixture(scope="module")
def result():
    """The paper arm on 6 set points, a few iterations (about a second): a flexible result whose
    joints ring between the grid points."""
    prob = flexdlcc.cases.paper_two_link(set_points=6)
    opt = flexdlcc.SolverOptions(max_iterations=3, initial_torque="smooth", penalty_continuation=(),
                                 tolerance_continuation=(), mesh=[])
    res = flexdlcc.solve(prob, opt)
    assert math.isfinite(res.payload_mass) and res.verification is not None
    return res


@pytest.fixture
def figures():
    """make_figures, closing every figure afterwards."""
    plt = plotting.require_matplotlib()
    made = []

    def make(res, **kw):
        figs = plotting.make_figures(res, **kw)
        made.extend(figs.values())
        return figs

    yield make
    for f in made:
        plt.close(f)


def _with_history(res, phases, returned):
    """res with a made-up history of the given phases (iterations numbered in order, as the
    solver numbers a retry's after the first run's) and returned iterate."""
    base = res.history[0]
    hist = [dataclasses.replace(base, iteration=i + 1, phase=ph, payload_mass=0.1 + 0.01 * i, accepted=i % 3 != 2)
            for i, ph in enumerate(phases)]
    return dataclasses.replace(res, history=hist, iterations=len(hist), returned_iteration=returned)


# ---- joints ------------------------------------------------------------------------------------
def test_joints_drawn_from_the_continuous_resimulation(result, figures):
    m1 = result.t.size
    ax_q, ax_qd = figures(result)["joints"].axes[:2]
    for ax in (ax_q, ax_qd):
        sizes = sorted(len(l.get_xdata()) for l in ax.get_lines())
        assert sizes[-1] >= 20 * m1, sizes  # dense: the continuous model between the grid points
        grid = [l for l in ax.get_lines() if len(l.get_xdata()) == m1 and l.get_linestyle() == "None"]
        assert len(grid) == 2 and all(l.get_marker() == "o" for l in grid)  # grid points as markers
    # the dense speed line is the continuous re-simulation: it passes through the grid points
    # within the discretisation gap, and its swing between them is far larger than theirs
    n1 = result.states.shape[1] // 2
    dense = max(ax_qd.get_lines(), key=lambda l: len(l.get_xdata()))
    t, qd = np.asarray(dense.get_xdata()), np.asarray(dense.get_ydata())
    S = (t.size - 1) // (m1 - 1)
    j = [k for k in range(2) if np.allclose(qd[::S], result.states[:, n1 + k], atol=1e-2)]
    assert j, "the dense speed line does not pass through the grid points"
    assert np.ptp(qd) > 1.2 * np.ptp(result.states[:, n1 + j[0]])


def test_resimulation_reproduces_the_verification(result):
    sim = plotting.resimulate(result)
    assert sim is not None
    assert abs(sim.tip_deflection.max() - result.verification.peak_tip_deflection) \
        <= 0.05 * result.verification.peak_tip_deflection
    S = (sim.t.size - 1) // (result.t.size - 1)
    assert np.abs(sim.states[::S] - result.states).max() <= 1.01 * result.verification.discretisation_gap + 1e-9


def test_joints_fall_back_to_grid_points_without_a_resimulation(result, figures):
    res = dataclasses.replace(result, payload_mass=float("nan"))
    assert plotting.resimulate(res) is None
    ax = figures(res)["joints"].axes[0]
    assert max(len(l.get_xdata()) for l in ax.get_lines()) == result.t.size
    assert "grid points only" in ax.get_title()


# ---- tip path ----------------------------------------------------------------------------------
def test_tip_path_axes_fit_the_motion(result, figures):
    fig = figures(result)["tip_path"]
    ax = fig.axes[-1]  # the zoom on the motion (beside an overview of the whole arm)
    # the goal target: this short solve stops short of it (the goal is part of the motion's frame)
    arm = flexdlcc.Arm.from_dict(result.problem["arm"])
    target = arm.tip_position(np.r_[result.problem["q_goal"], np.zeros(arm.n_coordinates - arm.n_links)])
    pts = np.vstack([result.tip_path, result.rigid_tip_path, plotting.resimulate(result).tip_path, target])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = float((hi - lo).max())
    assert span < 0.5  # the motion is small against the arm (2.1 m reach): a zoom is needed
    for (a, b), l, h in zip((ax.get_xlim(), ax.get_ylim()), lo, hi):
        assert a <= l and b >= h  # the motion is inside
        # and fills it: at most a 15 % margin on each side of the larger extent of the motion
        assert b - a <= 1.3 * span, (a, b, l, h)
    assert ax.get_aspect() == 1.0 and ax.get_label() == "motion"
    marks = {l.get_label(): np.asarray(l.get_xydata()) for l in ax.get_lines()}
    assert np.allclose(marks["start"], result.tip_path[0]) and np.allclose(marks["goal (target)"], target)


# ---- payload -----------------------------------------------------------------------------------
PHASES = ["rigid"] * 3 + ["stage 1/2"] * 3 + ["main"] * 3 + ["retry: stage 1/2"] * 2 + ["retry: main"] * 3


@pytest.mark.parametrize("retry_kept", [True, False])
def test_payload_tells_phases_and_runs_apart(result, figures, retry_kept):
    res = _with_history(result, PHASES, returned=len(PHASES) if retry_kept else 9)
    ax = figures(res)["payload"].axes[0]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    for ph in dict.fromkeys(PHASES):
        assert legend.count(ph) == 1, (ph, legend)  # one legend entry per phase
        lines = [l for l in ax.get_lines() if l.get_gid() == f"phase:{ph}"]
        assert len(lines) == 1 and len(lines[0].get_xdata()) == PHASES.count(ph)  # its own line
        assert [t for t in ax.texts if t.get_gid() == f"phase-label:{ph}"]  # labelled boundary
    # no line spans two phases
    for l in ax.get_lines():
        x = np.asarray(l.get_xdata(), dtype=float)
        if x.size and l.get_transform() == ax.transData:  # not the axhline/axvline marks
            assert len({PHASES[int(i) - 1] for i in x}) == 1, l.get_label()
    boundaries = [l for l in ax.get_lines() if l.get_linestyle() == ":" and len(set(l.get_xdata())) == 1]
    assert sorted(float(l.get_xdata()[0]) for l in boundaries) == [3.5, 6.5, 9.5, 11.5]
    # the discarded run: shaded, labelled, drawn faint; the kept one in full colour
    assert any("discarded" in s for s in legend)
    first = {"rigid", "stage 1/2", "main"}
    for l in ax.get_lines():
        ph = (l.get_gid() or "").removeprefix("phase:")
        if ph in PHASES:
            discarded = (ph in first) == retry_kept
            assert (l.get_alpha() < 1) == discarded, ph
    assert "returned iterate" in legend


def test_payload_without_a_retry_has_no_discarded_run(result, figures):
    ax = figures(result)["payload"].axes[0]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert not any("discarded" in s for s in legend)
    assert "main" in legend


# ---- torques -----------------------------------------------------------------------------------
def test_torque_legend_clear_of_the_bounds(result, figures):
    fig = figures(result)["torques"]
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    W = fig.get_size_inches()[0] * fig.dpi
    for ax in fig.axes:
        leg = ax.get_legend().get_window_extent(r)
        box = ax.get_window_extent(r)
        # outside the data area (the bounds span it from end to end), and inside the figure
        assert leg.x0 >= box.x1 - 0.5, (leg, box)
        assert leg.x1 <= W + 0.5


# ---- titles ------------------------------------------------------------------------------------
def test_d_max_in_the_titles(result, figures):
    figs = figures(result)
    for f in figs.values():
        title = f._suptitle.get_text()
        assert "no tip-deflection bound" in title and "None" not in title
    res = dataclasses.replace(result, problem=dict(result.problem, d_max=0.02))
    figs = figures(res)
    assert "20 mm" in figs["deflection"]._suptitle.get_text()
    labels = [l.get_label() for l in figs["deflection"].axes[0].get_lines()]
    assert any("20 mm" in s for s in labels)


def test_case_table_title_without_d_max(result, monkeypatch, capsys):
    monkeypatch.setattr(cli, "solve", lambda problem, options: result)
    cli.main(["case", "paper-two-link", "--set-points", "6"])
    out = capsys.readouterr().out
    assert "no tip-deflection bound" in out and "None" not in out.split("status")[0]
    cli.main(["case", "paper-two-link", "--set-points", "6", "--d-max", "0.02"])
    assert "d_max = 0.02 m" in capsys.readouterr().out


# ---- --plots without --out ---------------------------------------------------------------------
def test_plots_without_out_is_refused_before_solving(monkeypatch, capsys, tmp_path):
    def no_solve(*a, **k):
        raise AssertionError("solved although the figures have nowhere to go")

    monkeypatch.setattr(cli, "solve", no_solve)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["case", "paper-two-link", "--plots", "--set-points", "6"]) == 2
    err = capsys.readouterr().err
    assert "--plots needs --out" in err
    assert not list(tmp_path.iterdir())  # nothing written
    sub = cli._parser()._subparsers._group_actions[0].choices["case"]
    assert "without --out is refused" in " ".join(sub.format_help().split())


def test_plots_with_out_writes_the_figures(result, monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(cli, "solve", lambda problem, options: result)
    out = tmp_path / "res"
    cli.main(["case", "paper-two-link", "--plots", "--set-points", "6", "--out", str(out)])
    for stem in plotting.FIGURES:
        assert (out / f"{stem}.png").stat().st_size > 5000
        assert (out / f"{stem}.pdf").exists()
    assert f"{out} (10 figures)" in capsys.readouterr().out
