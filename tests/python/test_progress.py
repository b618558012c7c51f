"""Progress of long solves (issue 5): a tqdm bar on a terminal or in Jupyter, periodic plain
lines on a redirected stream, the stage of each run named, the retry announced, and the
per-iteration detail as DEBUG records of the logger 'flexdlcc'."""
import copy
import dataclasses
import logging

import pytest

import flexdlcc
import flexdlcc.solver.progress as progress_module
from flexdlcc.result import IterationRecord

from _problems import RIGID

FIELDS = [f.name for f in dataclasses.fields(IterationRecord)]

# The shared rigid one-link arm on 8 set points, at most 20 iterations per stage.
RIGID_TOML = RIGID.replace("set_points = 10", "set_points = 8") + "[solver]\nmax_iterations = 20\n"


def rigid_problem(set_points=8):
    arm = flexdlcc.Arm([flexdlcc.Link(1.0, 1.0, 1.0, modes=0)])
    return flexdlcc.Problem(arm, [flexdlcc.Motor(4.0, 1e12)], start=[0.0], goal=[1.0], t_final=1.0,
                            set_points=set_points)


def lines(err):
    return [l for l in err.splitlines() if l.strip()]


def test_redirected_progress_prints_periodic_lines_with_stage_and_payload(capsys, monkeypatch):
    """stderr is no terminal here (captured): no bar animation, plain lines naming the stage,
    the payload, the merit and the trust region; with a zero interval one per iteration."""
    monkeypatch.setattr(progress_module, "PROGRESS_INTERVAL", 0.0)
    r = flexdlcc.solve(rigid_problem(), max_iterations=20)
    err = capsys.readouterr().err
    assert "\r" not in err  # no animation in a log file
    out = lines(err)
    assert out[0].startswith("flexdlcc: main: started") and "up to 20 iterations" in out[0]
    its = [l for l in out if ": iteration " in l]
    assert len(its) == r.iterations
    assert all(l.startswith("flexdlcc: main: iteration ") for l in its)
    assert "payload" in its[-1] and "kg" in its[-1] and "merit" in its[-1] and "max slack" in its[-1]
    assert "trust region" in its[-1] and "N m" in its[-1] and "left" in its[-1]
    assert f"{r.payload_mass:.6g} kg" in its[-1]
    assert out[-1].startswith(f"flexdlcc: main: ended: {r.status} after {r.iterations} iterations")


def test_redirected_progress_is_not_one_line_per_iteration(capsys):
    """With the default interval a short run prints its start and end line only (the old
    display printed a table line per iteration, 2200-3200 lines a solve)."""
    r = flexdlcc.solve(rigid_problem(), max_iterations=20)
    out = lines(capsys.readouterr().err)
    assert r.iterations > 2
    assert len(out) == 2 and "started" in out[0] and r.status in out[1]


def test_progress_false_prints_nothing(capfd):
    r = flexdlcc.solve(rigid_problem(), max_iterations=20, progress=False)
    assert r.iterations > 0
    cap = capfd.readouterr()
    assert cap.err == "" and cap.out == ""


def test_progress_true_draws_a_tqdm_bar_with_postfix(capsys):
    r = flexdlcc.solve(rigid_problem(), max_iterations=20, progress=True)
    err = capsys.readouterr().err
    assert "main" in err and "/20" in err  # description and the iteration budget (an ETA)
    assert "payload" in err and "merit" in err and "slack" in err and "trust" in err
    assert f"{r.status}" in err  # the closed bar says how the run ended


def test_default_display_is_a_bar_on_a_terminal_or_in_jupyter(monkeypatch):
    monkeypatch.setattr(progress_module, "_in_notebook", lambda: False)
    assert flexdlcc.solver.progress.Progress.display_mode(None) == "lines"  # pytest captures stderr: no terminal
    assert flexdlcc.solver.progress.Progress.display_mode(False) is None
    assert flexdlcc.solver.progress.Progress.display_mode(True) == "bar"
    monkeypatch.setattr(progress_module, "_in_notebook", lambda: True)
    assert flexdlcc.solver.progress.Progress.display_mode(None) == "bar"


def test_logger_emits_one_debug_record_per_iteration_with_every_field(caplog, capfd):
    caplog.set_level(logging.DEBUG, logger="flexdlcc")
    r = flexdlcc.solve(rigid_problem(), max_iterations=20, progress=False)
    assert capfd.readouterr().err == ""  # the library adds no handler that prints
    debug = [rec for rec in caplog.records if rec.name == "flexdlcc" and rec.levelno == logging.DEBUG]
    assert len(debug) == r.iterations
    for rec, h in zip(debug, r.history):
        msg = rec.getMessage()
        assert msg.startswith("main: iteration=")
        for name in FIELDS:
            if name != "phase":
                assert f"{name}=" in msg, (name, msg)
        d = rec.flexdlcc_iteration
        assert sorted(d) == sorted(FIELDS) and d["phase"] == "main"
        assert d["iteration"] == h.iteration and d["payload_mass"] == h.payload_mass
        assert d["accepted"] == h.accepted
    info = [rec.getMessage() for rec in caplog.records if rec.levelno == logging.INFO]
    assert info[0].startswith("main: started") and info[-1].startswith(f"main: ended: {r.status} after")


def test_stage_changes_are_announced_in_order(capsys, caplog):
    """A penalty stage: the rigid counterpart (its payload caps the stage), the stage at
    rho 0.1, then the problem itself, each started and ended on the stream and in the log."""
    caplog.set_level(logging.INFO, logger="flexdlcc")
    r = flexdlcc.solve(rigid_problem(), max_iterations=10, penalty_continuation=(0.1,), verify=False)
    assert {h.phase for h in r.history} == {"rigid", "stage 1/2", "main"}
    out = lines(capsys.readouterr().err)
    starts = [l.split(": started")[0] for l in out if ": started" in l]
    assert starts == ["flexdlcc: rigid counterpart", "flexdlcc: stage 1/2 (rho 0.1)", "flexdlcc: main"]
    ends = [l for l in out if ": ended: " in l]
    assert len(ends) == 3
    info = [rec.getMessage() for rec in caplog.records if rec.levelno == logging.INFO]
    assert any(m.startswith("stage 1/2 (rho 0.1): started") for m in info)
    assert any(m.startswith("stage 1/2 (rho 0.1): ended: ") for m in info)


def test_retry_without_penalty_stages_is_announced_and_numbered_on(capsys, caplog):
    """The retry says why it runs, names its runs, and numbers its iterations on from the
    first solve's (its history is renumbered so; the display and the log agree)."""
    p = rigid_problem()
    first = flexdlcc.solve(p, verify=False, max_iterations=2, progress=False)
    assert not first.verified
    capsys.readouterr()
    caplog.set_level(logging.DEBUG, logger="flexdlcc")
    out = flexdlcc.solver.driver._retry_without_penalty_stages(p, flexdlcc.solver.SolverOptions(max_iterations=20), copy.deepcopy(first))
    err = lines(capsys.readouterr().err)
    assert any("solving again without the penalty stages" in l and "not verified" in l for l in err)
    assert any(l.startswith("flexdlcc: retry without penalty stages: main: started") for l in err)
    assert any(l.startswith("flexdlcc: keeping") for l in err)
    debug = [rec for rec in caplog.records if rec.levelno == logging.DEBUG]
    retry = out.history[first.iterations:]
    assert [rec.flexdlcc_iteration["iteration"] for rec in debug] == [h.iteration for h in retry]
    assert debug[0].flexdlcc_iteration["iteration"] == first.iterations + 1
    assert all(rec.getMessage().startswith("retry without penalty stages: main: ") for rec in debug)
    info = [rec.getMessage() for rec in caplog.records if rec.levelno == logging.INFO]
    assert any("solving again without the penalty stages" in m for m in info)


def test_cli_verbose_logs_every_iteration_and_quiet_prints_nothing(tmp_path, capsys):
    from flexdlcc.cli import main
    prob = tmp_path / "p.toml"
    prob.write_text(RIGID_TOML)
    logger = logging.getLogger("flexdlcc")
    level, handlers = logger.level, list(logger.handlers)
    try:
        code = main(["solve", str(prob), "--json", "--verbose"])
        assert code in (0, 1, 3)
        cap = capsys.readouterr()
        import json
        s = json.loads(cap.out)  # stdout stays JSON
        debug = [l for l in cap.err.splitlines() if l.startswith("flexdlcc DEBUG: main: iteration=")]
        assert len(debug) == s["iterations"]
        assert all("payload_mass=" in l and "merit_new=" in l for l in debug)
        assert any(l.startswith("flexdlcc INFO: main: started") for l in cap.err.splitlines())
        # a second in-process run does not add a second handler (no doubled lines)
        main(["solve", str(prob), "--json", "--verbose"])
        again = [l for l in capsys.readouterr().err.splitlines() if l.startswith("flexdlcc DEBUG: ")]
        assert len(again) == s["iterations"]
        assert main(["solve", str(prob), "--quiet"]) in (0, 1, 3)
        cap = capsys.readouterr()
        assert cap.err == ""
    finally:
        for h in list(logger.handlers):
            if h not in handlers:
                logger.removeHandler(h)
        logger.setLevel(level)
