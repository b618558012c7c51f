"""Ctrl-C during a long LP: HiGHS runs in its solver thread and stops at its next iteration
when asked, so an interrupt ends the LP within a second instead of after it (minutes at 10^4
to 10^5 set points), and a solve returns its best iterate."""
from __future__ import annotations

import math
import os
import signal
import threading
import time
import warnings

import numpy as np
import pytest

import flexdlcc
from flexdlcc import _core, cases
from flexdlcc.solver import SolverOptions, initial_torques
from flexdlcc.solver.subproblem import lp_settings
from flexdlcc.solver.engines import LpSolver


def _sigint_after(seconds: float):
    """A timer that sends SIGINT to this process, with Python's KeyboardInterrupt handler
    installed (a background job without job control inherits SIGINT ignored)."""
    timer = threading.Timer(seconds, lambda: os.kill(os.getpid(), signal.SIGINT))
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    return timer, before


def _lp(set_points: int, payload_move: float, elastic: bool = False):
    """The paper case's first LP from the smooth start on set_points intervals (cold)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = cases.paper_two_link(set_points=set_points)
    core = p.arm.core
    T = initial_torques(p, "smooth")
    X = _core.rollout(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), p.X_initial, T, 0.0, 0.0)
    lin = _core.linearise(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), X, T, 0.0, 0.0)
    s = lp_settings(p, SolverOptions())
    s.Delta_T = p.K1.copy()
    s.Delta_m = s.Delta_I = payload_move
    s.elastic = elastic
    return _core.assemble_lp(core, lin, s, None)


def test_ctrl_c_stops_a_long_highs_lp_within_a_second():
    lp = _lp(300, 1.0)  # the dual simplex takes 20-35 s on it here
    solver = LpSolver("simplex")
    timer, before = _sigint_after(0.5)
    t0 = time.perf_counter()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            solver.solve(lp)
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, before)
    assert time.perf_counter() - t0 < 3.0
    # the solver is usable afterwards (a small LP solves)
    small = LpSolver("simplex")
    assert small.solve(_lp(4, 0.1, elastic=True)).status == "optimal"


def test_ctrl_c_during_the_first_lp_of_a_solve_returns_an_interrupted_result():
    """The first LP of a 300-point solve by cold dual simplex takes tens of seconds: Ctrl-C in
    it ends the solve with status 'interrupted' (the start, re-simulated) within seconds."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = cases.paper_two_link(set_points=300)
    timer, before = _sigint_after(3.0)
    t0 = time.perf_counter()
    timer.start()
    try:
        r = flexdlcc.solve(p, initial_torque="smooth", mesh=[], lp_method="simplex", progress=False)
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, before)
    assert r.status == "interrupted", r.message
    assert time.perf_counter() - t0 < 20.0
    assert r.verification is not None


def test_a_grid_whose_lp_would_take_hours_is_refused_with_the_estimate():
    """10^5 set points: one cold HiGHS LP is estimated at ~24 h (the measured law), so a solve by
    a HiGHS method is refused before any work, naming the estimate and the ways out;
    max_lp_seconds=inf (CLI --accept-long) accepts it, and lp_method 'auto' (PIQP above
    AUTO_PIQP_COLUMNS) or 'piqp' are not refused."""
    from flexdlcc.solver import ProblemTooLargeError, estimated_lp_seconds
    from flexdlcc.solver.stages import refuse_hopeless_lps
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = cases.paper_two_link(set_points=100000)
    assert estimated_lp_seconds(p) > 3600 * 10
    assert estimated_lp_seconds(cases.paper_two_link(set_points=30)) < 1.0
    t0 = time.perf_counter()
    with pytest.raises(ProblemTooLargeError, match=r"set_points = 100000: one LP is estimated to take \d+ h"):
        flexdlcc.solve(p, lp_method="ipm")
    assert time.perf_counter() - t0 < 1.0  # refused before linearising anything
    for options in (SolverOptions(), SolverOptions(lp_method="piqp"), SolverOptions(lp_method="ipm", max_lp_seconds=math.inf)):
        refuse_hopeless_lps(p, options, [30, 100000])  # accepted
    with pytest.raises(ValueError, match="max_lp_seconds"):
        SolverOptions(max_lp_seconds=0.0)


def test_cli_refuses_a_hopeless_grid_with_exit_2_and_accept_long_is_an_option(capsys, tmp_path):
    from flexdlcc import cli
    from _problems import RIGID
    f = tmp_path / "long.toml"
    f.write_text(RIGID.replace("set_points = 10", "set_points = 100000") + '\n[solver]\nlp_method = "ipm"\n')
    rc = cli.main(["solve", str(f), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "estimated to take" in err and "--accept-long" in err
    args = cli._parser().parse_args(["solve", str(f), "--accept-long"])
    assert args.accept_long
