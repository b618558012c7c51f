"""Command line.

    flexdlcc case NAME            a built-in reference case
    flexdlcc solve PROBLEM.toml   a problem file (see flexdlcc.problem_file)
    flexdlcc simulate PROBLEM.toml --torques FILE
                                  re-simulate given torques with the continuous model
    flexdlcc plot RESULT_DIR      figures of a saved result
    flexdlcc sweep PROBLEM.toml --goal-grid X0:X1:NX,Y0:Y1:NY --out DIR
                                  a payload map: one solve per grid point (flexdlcc.sweep)

    flexdlcc converge PROBLEM.toml
                                  a convergence study: set points, torque shape and modes
                                  refined until the payload stops moving (flexdlcc.converge)

Exit codes: 0 an answer that holds: converged, verified, and it holds on the refined model
(converge: the study converged and its answer holds; simulate: the re-simulation meets every
tolerance; plot: figures written), 3 verified on the optimised model only (the refined model
says the answer does not hold there, or the check was off; converge: the study did not converge
but its last level verified), 1 the solver stopped without a verified optimum: its payload is a
verified lower bound (verdict 'lower_bound', the summary's capacity line says '>=') or not
verified at all (simulate: a tolerance is broken; sweep: some point's task failed with an
exception, status 'error'), 2 bad input
(nothing is written then; sweep: also an --out holding another sweep), 130 interrupted by
Ctrl-C (case/solve: after the current LP; the best iterate so far is saved to --out, status
'interrupted'; sweep: the finished points are kept, a rerun solves the others)."""
from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import warnings
from typing import Any

import numpy as np

from . import cases
from ._version import __version__
from .convergence import converge
from .minimum_time import minimum_t_final
from .model import MODE_SHAPES, SCHEMES, TORQUE_SHAPES
from .plotting import PlottingUnavailable, plot_result, require_matplotlib
from .problem_file import ProblemFileError, load_problem_file
from .result import Verdict
from .serialise import plain_data
from .solver import ProblemTooLargeError, SolverOptions, solve
from .sub_steps import SUB_STEP_RULES
from .sweep import (INSTALL_HINT, SweepError, parse_goal_grid, parse_set, parse_values, plot_sweep,
                    sweep as run_sweep)
from .verify import UNITS, verify

#: Built-in cases: name -> (the free task, the task along its prescribed path or None).
CASES = {"paper-two-link": (cases.paper_two_link, cases.paper_two_link_path),
         "stiff-one-link": (cases.stiff_one_link, None)}


class _BadInput(Exception):
    """Bad input: exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own exit code is 2 already; keep the text short
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def _add_output(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout (nothing else on stdout)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--quiet", action="store_true", help="no progress display, no summary table, no warnings")
    g.add_argument("--verbose", action="store_true",
                   help="the solver's log on stderr: a DEBUG line per ILP iteration (every field of its history "
                        "record), INFO lines when a stage starts and ends (below a progress bar on a terminal, "
                        "instead of the progress lines elsewhere)")


def _add_grid(p: argparse.ArgumentParser, default_note: str) -> None:
    p.add_argument("--set-points", type=int, default=None, help=f"number of intervals m (default: {default_note})")
    p.add_argument("--scheme", choices=SCHEMES, default=None,
                   help="discrete map (default rk4; gauss2, radau3: implicit, A-stable)")
    p.add_argument("--n-sub", type=int, default=None, help="sub-steps per interval (default: by --sub-steps)")
    p.add_argument("--sub-steps", choices=SUB_STEP_RULES, default=None,
                   help="how n_sub is chosen when not given: phase (the fastest mode's phase error), error "
                        "(the fewest whose map stays within 5%% of the tolerances of the continuous model under a "
                        "smooth probe), both (the larger), auto (default: phase on a flexible arm, error on a "
                        "rigid one)")
    p.add_argument("--torque", choices=TORQUE_SHAPES, default=None,
                   help="torque held over each interval or linear between nodes (default: the scheme's, hold for rk4)")


def _add_mode_continuation(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode-continuation", default=None, metavar="N,...",
                   help="solve the same arm with N modes per link first (fewest first, each below the arm's), "
                        "each from the previous solution, e.g. 1 for a 3-mode arm")


#: The convergence study's flags and their defaults.
STUDY_DEFAULTS = {"rtol": 0.01, "max_seconds": math.inf, "max_modes": 4, "max_set_points": 960}


def _add_study(p: argparse.ArgumentParser) -> None:
    d = STUDY_DEFAULTS
    p.add_argument("--rtol", type=float, default=d["rtol"],
                   help="convergence study: the relative payload change that counts as converged (default 0.01)")
    p.add_argument("--max-seconds", type=float, default=d["max_seconds"],
                   help="convergence study: start no new level after this many seconds (default: no limit)")
    p.add_argument("--max-modes", type=int, default=d["max_modes"],
                   help="convergence study: most modes per link tried (default 4)")
    p.add_argument("--max-set-points", type=int, default=d["max_set_points"],
                   help="convergence study: most set points tried (default 960)")


def _mode_list(text: str | None) -> list[int] | None:
    """--mode-continuation's comma-separated mode counts."""
    if text is None:
        return None
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise _BadInput(f"--mode-continuation must be comma-separated integers (modes per link), got {text!r}") from None


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="flexdlcc", description="Dynamic load carrying capacity of flexible-link arms (ILP).")
    ap.add_argument("--version", action="version", version=f"flexdlcc {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)
    c = sub.add_parser("case", help="run a built-in reference case")
    c.add_argument("name", choices=sorted(CASES), help="reference case")
    c.add_argument("--d-max", type=float, default=None, help="end-effector deflection bound [m] (default: off)")
    c.add_argument("--path", action="store_true", help="DLCC along the case's prescribed path instead of the optimal trajectory")
    c.add_argument("--path-end", choices=("report", "impose"), default=None,
                   help="with --path: report (default) the final joint speeds and vibration the path fixes, "
                        "or impose the free path's final-state rows")
    _add_grid(c, "the case's")
    c.add_argument("--hub-inertia", type=float, default=None,
                   help="hub inertia at every joint [kg m^2] (default: the case's, massless on the paper arm)")
    c.add_argument("--modes", type=int, default=None,
                   help="modes per link of the case's arm (default: the case's, 1 on the paper arm)")
    c.add_argument("--mode-shapes", choices=MODE_SHAPES, default=None,
                   help="the links' mode shapes: clamped-free (default, the paper's) or clamped-mass (each link "
                        "clamped at its hub carrying the outboard arm at its tip: fewer modes for the same frequencies)")
    _add_mode_continuation(c)
    c.add_argument("--converge", action="store_true",
                   help="a convergence study from the case (flexdlcc converge): set points doubled, the other "
                        "torque shape, one more mode per link, until the payload moves by at most --rtol")
    _add_study(c)
    c.add_argument("--form", choices=("sparse", "condensed"), default="sparse", help="LP form")
    c.add_argument("--max-iterations", type=int, default=None, help="ILP iterations per stage (default 2000: one stage with the step projection)")
    c.add_argument("--out", default=None, help="folder for result.json, trajectory.npz and trajectory.csv")
    c.add_argument("--plots", action="store_true",
                   help="also write the figures (png and pdf) into --out, drawn from the saved result (needs "
                        "matplotlib); --plots without --out is refused at once, before the solve (exit code 2), "
                        "rather than solving and then having nowhere to write them")
    _add_output(c)

    s = sub.add_parser("solve", help="solve a problem file (TOML)")
    s.add_argument("problem", help="problem file (TOML)")
    _add_grid(s, "the file's")
    s.add_argument("--form", choices=("sparse", "condensed"), default=None, help="LP form (default: the file's, else sparse)")
    s.add_argument("--max-iterations", type=int, default=None, help="ILP iterations per stage (default: the file's, else 2000: one stage with the step projection)")
    s.add_argument("--accept-long", action="store_true",
                   help="solve even when one LP of the file's HiGHS lp_method is estimated to take longer than its "
                        "max_lp_seconds (default an hour; refused otherwise)")
    s.add_argument("--initial-torque", choices=("auto", "zero", "smooth", "rigid", "best"), default=None,
                   help="initial guess (default: the file's, else auto)")
    s.add_argument("--starts", default=None, metavar="START,...",
                   help="solve from each of these initial guesses (zero, smooth, rigid, best, random, "
                        "random:SEED) in parallel processes and keep the best result")
    _add_mode_continuation(s)
    s.add_argument("--min-t-final", action="store_true",
                   help="if the goal is not reached, find the shortest t_final that reaches it without payload "
                        "(bisection, one ILP per trial) and report it")
    s.add_argument("--out", default=None, help="folder for result.json, trajectory.npz/.csv and the figures")
    s.add_argument("--no-plots", action="store_true", help="do not write the figures into --out")
    s.add_argument("--format", default="png,pdf", help="figure formats, comma separated (default png,pdf)")
    _add_output(s)

    m = sub.add_parser("simulate", help="re-simulate torques with the continuous model and check the tolerances")
    m.add_argument("problem", help="problem file (TOML)")
    m.add_argument("--torques", required=True, help="trajectory.npz or trajectory.csv (or a result folder) with the torques")
    m.add_argument("--payload-mass", type=float, default=None,
                   help="payload [kg] (default: from result.json next to the torques, else 0)")
    m.add_argument("--payload-inertia", type=float, default=None,
                   help="payload inertia [kg m^2] (default: from result.json next to the torques, else the file's)")
    _add_grid(m, "the file's")
    m.add_argument("--rtol", type=float, default=1e-9, help="relative tolerance of the adaptive integrator")
    m.add_argument("--other-problem", action="store_true",
                   help="re-simulate torques whose result.json says they were solved for another problem (another "
                        "arm, motors, end points, times or torque grid) instead of refusing them (a warning says what differs)")
    m.add_argument("--out", default=None, help="folder for simulation.json and simulation.csv")
    _add_output(m)

    v = sub.add_parser("converge", help="a convergence study of a problem file: its capacity refined in set "
                                        "points, torque shape and modes until it stops moving")
    v.add_argument("problem", help="problem file (TOML): the first level of the study")
    _add_grid(v, "the file's")
    _add_study(v)
    v.add_argument("--out", default=None, help="folder for convergence.json, levels.csv, convergence.png, "
                                               "result/ (the answer) and levels/NN/ (every level)")
    v.add_argument("--no-plots", action="store_true", help="do not write convergence.png")
    _add_output(v)

    p = sub.add_parser("plot", help="figures of a saved result folder")
    p.add_argument("result", help="result folder (result.json, trajectory.npz)")
    p.add_argument("--out", default=None, help="folder for the figures (default: the result folder)")
    p.add_argument("--format", default="png,pdf", help="figure formats, comma separated (default png,pdf)")
    _add_output(p)

    w = sub.add_parser("sweep", help="a payload map: one solve per point of a grid (goal tip points, t_final, "
                                     "any problem-file key), resumable")
    w.add_argument("problem", help="problem file (TOML)")
    w.add_argument("--goal-grid", default=None, metavar="X0:X1:NX,Y0:Y1:NY",
                   help="goal tip points [m]: NX x values from X0 to X1 by NY y values from Y0 to Y1")
    w.add_argument("--t-final", default=None, metavar="T1,T2,...",
                   help="motion times [s], comma separated or START:STOP:COUNT")
    w.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="an axis on a problem-file key by its dotted path, e.g. arm.links[0].EI=1,2,4, "
                        "arm.links[*].EI=1:4:4, constraints.d_max=0.02,0.05, solver.max_iterations=100 "
                        "(repeatable)")
    w.add_argument("--out", required=True, help="folder of the sweep (points/, summary.csv/.parquet, figures); "
                                                "a rerun with the same folder resumes it")
    g = w.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, help="local worker processes (default: the number of cores)")
    g.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the points on this Dask cluster (needs dask.distributed: pip install flexdlcc[sweep]; "
                        "the workers must see --out at the same path)")
    w.add_argument("--no-plots", action="store_true", help="do not write the figures into --out")
    w.add_argument("--format", default="png", help="figure formats, comma separated (default png)")
    _add_output(w)
    return ap


#: Options whose value may start with a minus (a negative coordinate), which argparse would
#: take for an option: glued to their option ("--goal-grid=-1:1:5,...") before parsing.
_SIGNED_VALUES = ("--goal-grid", "--t-final", "--set")


def _glue_signed(argv: list[str]) -> list[str]:
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        if a == "--":
            return out + argv[i:]
        if a in _SIGNED_VALUES and i + 1 < len(argv) and argv[i + 1].startswith("-") and argv[i + 1] != "--":
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(_glue_signed(sys.argv[1:] if argv is None else list(argv)))
    try:
        with warnings.catch_warnings():
            if getattr(args, "quiet", False):  # --quiet: no warnings (the refined-model check's either)
                warnings.simplefilter("ignore")
            return {"case": _case, "solve": _solve, "simulate": _simulate, "plot": _plot,
                    "sweep": _sweep, "converge": _converge}[args.command](args)
    except _BadInput as exc:
        print(f"flexdlcc: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("flexdlcc: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (| head): not an error of the run
        sys.stdout = open(os.devnull, "w")
        return 0


def _progress(args: argparse.Namespace):
    """SolverOptions.progress for --quiet/--verbose, and the log: --verbose shows the logger
    'flexdlcc' down to DEBUG on stderr (a bar on a terminal stays below it; elsewhere the log
    replaces the progress lines, which would repeat its INFO lines); --quiet shows nothing."""
    _log_to_stderr(args.verbose)
    if args.quiet:
        return False
    if args.verbose:
        try:
            return None if sys.stderr.isatty() else False
        except (AttributeError, ValueError):
            return False
    return None


class _StderrLog(logging.Handler):
    """The --verbose log on stderr, through tqdm.write: a progress bar stays below the lines."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            from tqdm import tqdm
            tqdm.write(self.format(record), file=sys.stderr)
        except Exception:  # noqa: BLE001 - logging's own convention
            self.handleError(record)


def _log_to_stderr(on: bool) -> None:
    """Install (on) or remove the --verbose handler of the logger 'flexdlcc' (one at most,
    however often main() runs in a process)."""
    logger = logging.getLogger("flexdlcc")
    for h in [h for h in logger.handlers if isinstance(h, _StderrLog)]:
        logger.removeHandler(h)
        logger.setLevel(logging.NOTSET)
    if on:
        h = _StderrLog(logging.DEBUG)
        h.setFormatter(logging.Formatter("%(name)s %(levelname)s: %(message)s"))
        logger.addHandler(h)
        logger.setLevel(logging.DEBUG)


def _formats(text: str) -> tuple:
    fmts = tuple(f.strip().lower() for f in text.split(",") if f.strip())
    bad = [f for f in fmts if f not in ("png", "pdf", "svg")]
    if bad or not fmts:
        raise _BadInput(f"--format {text!r}: allowed formats are png, pdf, svg (comma separated)")
    return fmts


def _check_out(path: str | None) -> None:
    if path and os.path.exists(path) and not os.path.isdir(path):
        raise _BadInput(f"--out {path}: exists and is not a folder")


def _load(args: argparse.Namespace, solver_overrides: dict | None = None):
    over = {"set_points": args.set_points, "scheme": args.scheme, "n_sub": args.n_sub, "sub_steps": args.sub_steps,
            "torque": args.torque}
    over.update({f"solver.{k}": v for k, v in (solver_overrides or {}).items()})
    try:
        with warnings.catch_warnings():  # the step-size warning is printed below, once
            warnings.simplefilter("ignore")
            pf = load_problem_file(args.problem, over)
    except ProblemFileError as exc:
        raise _BadInput(str(exc)) from None
    if pf.problem.step_warning and not args.quiet:
        print(f"flexdlcc: warning: {pf.problem.step_warning}", file=sys.stderr)
    return pf


def _sub_step_note(problem: Any) -> str:
    """How the problem's n_sub was chosen, for the summary's grid line."""
    c = problem.sub_step_choice
    if c.rule == "given":
        return "given"
    if c.rule == "phase":
        return "phase rule" + (f"; {c.note}" if c.note else "")
    err = "" if c.error is None else f", map error {c.error:.2g} of the tolerances"
    return f"{c.rule} rule{err}; phase rule {c.phase_n_sub}" + (f"; {c.note}" if c.note else "")


# ---- case -----------------------------------------------------------------------------------
def _case(args: argparse.Namespace) -> int:
    free, path = CASES[args.name]
    kw = {}
    if args.set_points is not None:
        kw["set_points"] = args.set_points
    if args.scheme is not None:
        kw["scheme"] = args.scheme
    if args.n_sub is not None:
        kw["n_sub"] = args.n_sub
    if args.sub_steps is not None:
        kw["sub_steps"] = args.sub_steps
    if args.torque is not None:
        kw["torque"] = args.torque
    if args.modes is not None:
        kw["modes"] = args.modes
    if args.hub_inertia is not None:
        kw["hub_inertia"] = args.hub_inertia
    if args.mode_shapes is not None:
        kw["mode_shapes"] = args.mode_shapes
    if args.path and path is None:
        raise _BadInput(f"case {args.name} has no prescribed path (--path)")
    if args.path_end is not None:
        if not args.path:
            raise _BadInput("--path-end needs --path (it says what happens to the end state along a given path)")
        kw["path_end"] = args.path_end
    _check_out(args.out)
    if args.plots and not args.out:
        raise _BadInput("--plots needs --out FOLDER: the figures are drawn from the result saved there "
                        "(e.g. --out results/paper --plots); nothing was solved")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore" if args.quiet else "default")
            problem = (path if args.path else free)(d_max=args.d_max, **kw)
        kw = {} if args.max_iterations is None else {"max_iterations": args.max_iterations}
        if args.mode_continuation is not None:
            kw["mode_continuation"] = _mode_list(args.mode_continuation)
        options = SolverOptions(form=args.form, progress=_progress(args), **kw)
    except ValueError as exc:
        raise _BadInput(str(exc)) from None
    if args.plots:
        _need_matplotlib()
    if args.converge:
        return _study(args, problem, options, f"case {args.name}", plots=args.plots)
    study_flags = [f"--{k.replace('_', '-')}" for k, default in STUDY_DEFAULTS.items() if getattr(args, k) != default]
    if study_flags:
        raise _BadInput(f"{', '.join(study_flags)} belong to the convergence study: add --converge")
    result = _run_solve(problem, options)
    figures = []
    if args.out:
        result.save(args.out)
        if args.plots:
            figures = plot_result(args.out)
    bound = "no tip-deflection bound" if args.d_max is None else f"d_max = {args.d_max:g} m"
    title = f"case {args.name}{' (given path)' if args.path else ''}, {bound}"
    _report(args, result, problem, title, figures)
    return _exit_code(result)


# ---- solve ----------------------------------------------------------------------------------
def _solve(args: argparse.Namespace) -> int:
    over = {"form": args.form, "max_iterations": args.max_iterations, "initial_torque": args.initial_torque,
            "starts": None if args.starts is None else [x.strip() for x in args.starts.split(",")],
            "mode_continuation": _mode_list(args.mode_continuation)}
    for k in ("max_iterations",):
        if over[k] is not None and over[k] < 1:
            raise _BadInput(f"--max-iterations must be >= 1, got {over[k]}")
    _check_out(args.out)
    plots = bool(args.out) and not args.no_plots
    fmts = _formats(args.format)
    pf = _load(args, over)  # the problem file first: its errors are the ones to report
    try:
        options = SolverOptions(**{**pf.solver, **({"max_lp_seconds": math.inf} if args.accept_long else {})},
                                progress=_progress(args))
    except ValueError as exc:
        raise _BadInput(f"{pf.path}: solver: {exc}") from None
    if plots:
        _need_matplotlib()
    result = _run_solve(pf.problem, options)
    if args.min_t_final and result.status != "interrupted" and _goal_missed(result, options):
        if not args.quiet:
            print("flexdlcc: the goal is not reached; bisecting on t_final (payload 0) ...", file=sys.stderr)
        mt = minimum_t_final(pf.problem, 0.0, options=SolverOptions(**pf.solver))
        result.minimum_t_final = mt.t_final
        result.message += "; " + mt.describe()
    figures = []
    if args.out:
        result.save(args.out)
        if plots:
            figures = plot_result(args.out, formats=fmts)
    _report(args, result, pf.problem, f"problem {pf.path} ({pf.problem.name})", figures)
    return _exit_code(result)


def _run_solve(problem, options: SolverOptions):
    """solve(), with a problem too large for its LP engine reported as bad input (exit 2)."""
    try:
        options.check_problem(problem)
    except ValueError as exc:
        raise _BadInput(f"{exc}") from None
    try:
        return solve(problem, options)
    except ProblemTooLargeError as exc:
        raise _BadInput(f"{exc}") from None


def _goal_missed(result, options: SolverOptions) -> bool:
    """The last iterate ends outside the final-state tolerances (LP slack left), or the LP
    itself was infeasible."""
    if result.status == "lp_infeasible":
        return True
    return bool(result.history) and result.history[-1].max_slack > options.slack_tol and not result.converged


#: Exit code of each verdict (module docstring).
EXIT_CODES = {Verdict.HOLDS: 0, Verdict.OPTIMISED_MODEL_ONLY: 3, Verdict.LOWER_BOUND: 1, Verdict.NOT_VERIFIED: 1}


def _exit_code(result) -> int:
    if result.status == "interrupted":
        return 130  # the shell's code for SIGINT; the best iterate so far is saved
    return EXIT_CODES[result.verdict]


def _verdict_row(result) -> tuple:
    """The summary's first line: the capacity and what it is worth."""
    v = result.verdict
    if v == Verdict.LOWER_BOUND:
        # Not the capacity: the solver stopped before an optimum, at a payload that verifies.
        text = f">= {result.payload_mass:.6g} kg, {v.describe()}: the run ended {result.status}"
    else:
        text = f"{result.payload_mass:.6g} kg, {v.describe()}"
    r = result.verification.refined if result.verification is not None else None
    if r is not None:
        # What the refined model says, where the verdict does not say it already.
        detail = ("holds" if v == Verdict.LOWER_BOUND else "") if r.holds else "; ".join(r.holds_reasons)
        text += f" ({'/'.join(map(str, r.modes))} modes per link" + (f": {detail})" if detail else ")")
    elif v == Verdict.NOT_VERIFIED:
        text += f" ({result.status})"
    return ("capacity", text)


# ---- converge -------------------------------------------------------------------------------
def _converge(args: argparse.Namespace) -> int:
    _check_out(args.out)
    pf = _load(args)
    try:
        options = SolverOptions(**{**pf.solver, "progress": False if args.quiet else None})
    except ValueError as exc:
        raise _BadInput(f"{pf.path}: solver: {exc}") from None
    if args.out and not args.no_plots:
        _need_matplotlib()
    return _study(args, pf.problem, options, f"problem {pf.path} ({pf.problem.name})",
                  plots=bool(args.out) and not args.no_plots)


def _study(args: argparse.Namespace, problem, options: SolverOptions, title: str, plots: bool) -> int:
    """Run flexdlcc.converge, save it into --out, print it; the exit code of its verdict."""
    for name in ("max_modes", "max_set_points"):
        if getattr(args, name) < 1:
            raise _BadInput(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    try:
        study = converge(problem, rtol=args.rtol, options=options, max_modes=args.max_modes,
                         max_set_points=args.max_set_points, max_seconds=args.max_seconds,
                         progress=not (args.quiet or args.json))
    except ValueError as exc:
        raise _BadInput(str(exc)) from None
    if args.out:
        study.save(args.out, plots=plots)
    if args.json:
        d = study.summary()
        if args.out:
            d["saved"] = args.out
        print(json.dumps(d, indent=2))
    elif not args.quiet:
        print(f"convergence study of {title}")
        print(study.describe())
        if args.out:
            print(f"saved {args.out}")
    if study.holds:
        return 0
    return EXIT_CODES[study.result.verdict] if study.result.verdict != Verdict.HOLDS else 3


def _report(args, result, problem, title: str, figures: list) -> None:
    if args.json:
        d = result.summary()
        if args.out:
            d["saved"] = args.out
            d["figures"] = figures
        print(json.dumps(d, indent=2))
        return
    if args.quiet:
        return
    v = result.verification
    rows = [_verdict_row(result), ("problem", title),
            ("grid", f"m = {problem.set_points}, scheme {problem.scheme_used}, n_sub {problem.n_sub_used} "
                     f"({_sub_step_note(problem)}), w_max {problem.w_max:.4g} rad/s"),
            ("status", f"{result.status}: {result.message}"),
            ("payload", f"{result.payload_mass:.6g} kg" + (f", I_p {result.payload_inertia:.4g} kg m^2"
                                                          if problem.inertia_weight is not None else "")),
            ("iterations", f"{result.iterations} in {result.solve_seconds:.2f} s")]
    if math.isfinite(problem.slcc):
        rows.append(("SLCC bound", f"{problem.slcc:.6g} kg (static capacity at the end points)"))
    along = next((e for e in result.events if e.kind == "path_capacity"), None)
    if along is not None and along.data["feasible"]:
        rows.append(("path, continuous time", f"{along.data['payload_mass']:.6g} kg with the joints exactly on the "
                                              "path and smooth torques (flexdlcc.path_capacity: no grid, no eps_path)"))
    if v is not None:
        rows.append(("verified", f"{v.verified}" + ("" if v.verified else " (" + "; ".join(v.reasons) + ")")))
        rows += _verification_rows(v)
    if args.out:
        rows.append(("saved", args.out + (f" ({len(figures)} figures)" if figures else "")))
    _table(rows)


def _verification_rows(v) -> list:
    rows = []
    for g, e in v.final_error.items():
        tol = v.final_tolerance.get(g)
        imposed = tol is not None and math.isfinite(tol)
        u = UNITS.get(g, "")
        rows.append((f"final {g}", f"{e:.3g} {u} " + (f"(tolerance {tol:.3g} {u})" if imposed
                                                      else "(not imposed: the path fixes it)")))
    rows.append(("peak tip deflection", f"{v.peak_tip_deflection:.4g} m" + ("" if v.d_max is None else f" (d_max {v.d_max:.4g} m)")))
    rows.append(("residual vibration", f"{v.residual_vibration:.3g} m"))
    rows.append(("torque-bound violation", f"{v.worst_torque_violation:.3g} N m (allowed {v.torque_violation_allowed:.3g} N m)"))
    rows.append(("discretisation gap", f"{v.discretisation_gap:.3g} (largest state difference, in the state's own "
                                       "units: rad, rad/s, m, m/s)"))
    if v.path_error is not None:
        rows.append(("path error at grid points", f"{v.path_error:.3g} rad"))
    if v.path_deviation is not None:
        rows.append(("path deviation, all samples", f"{v.path_deviation:.3g} rad"))
    r = getattr(v, "refined", None)
    if r is not None:
        name = f"refined model ({'/'.join(map(str, r.modes))} modes)"
        rows.append((name, f"{'holds' if r.holds else 'does NOT hold'} with saturating motors: tip "
                           f"{r.delivered_tip_deviation:.3g} m from the goal (tolerance {r.tip_tolerance:.3g} m), "
                           f"residual vibration {r.tip_residual_vibration:.3g} m after t_f; tip speed "
                           f"{r.delivered_tip_speed:.3g} m/s at t_f (reported, not judged)"))
        rows.append(("refined command", f"{'verified' if r.verified else 'NOT verified'} as commanded: exceeds the "
                                        f"motor bounds by {r.worst_torque_violation:.3g} N m, joint speed "
                                        f"{r.joint_speed:.3g} rad/s at t_f"
                     + ("" if r.verified else " (" + "; ".join(r.reasons) + ")")))
    return rows


def _table(rows: list) -> None:
    w = max(len(k) for k, _ in rows)
    for k, val in rows:
        print(f"{k:<{w}}  {val}")


# ---- simulate -------------------------------------------------------------------------------
def _read_torques(path: str):
    """(torques array or None for the CSV rows, payload dict) from a trajectory file."""
    folder = path if os.path.isdir(path) else os.path.dirname(path)
    if os.path.isdir(path):
        path = os.path.join(path, "trajectory.npz")
    if not os.path.isfile(path):
        raise _BadInput(f"--torques {path}: no such file")
    meta = {}
    rj = os.path.join(folder or ".", "result.json")
    if os.path.isfile(rj):
        try:
            with open(rj) as f:
                d = json.load(f)
            meta = {"payload_mass": d.get("payload_mass"), "payload_inertia": d.get("payload_inertia"),
                    "problem": d.get("problem"), "described_by": rj}
        except (OSError, ValueError):
            meta = {}
    try:
        if path.endswith(".npz"):
            with np.load(path) as z:
                if "torques" not in z.files:
                    raise _BadInput(f"--torques {path}: no 'torques' array (found {', '.join(z.files)})")
                if meta.get("problem") is None and "summary" in z.files:  # Result.save("x.npz"): the summary inside
                    try:
                        meta = {**meta, "problem": json.loads(str(z["summary"])).get("problem"),
                                "described_by": f"the summary in {path}"}
                    except (ValueError, AttributeError):
                        pass
                return np.asarray(z["torques"], dtype=float), False, meta
        if path.endswith(".csv"):
            with open(path) as f:
                header = f.readline().strip().split(",")
            cols = [i for i, h in enumerate(header) if h.startswith("torque") and h.endswith("_Nm")
                    and "_lower" not in h and "_upper" not in h]
            if not cols:
                raise _BadInput(f"--torques {path}: no torque<i>_Nm columns in the header")
            data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
            return data[:, cols], True, meta
    except _BadInput:
        raise
    except (OSError, ValueError) as exc:
        raise _BadInput(f"--torques {path}: cannot read: {exc}") from None
    raise _BadInput(f"--torques {path}: expected a .npz or .csv trajectory file (or a result folder)")


# What makes torques belong to a problem: the model they drive and the task and grid they were
# solved on. The constraints and tolerances are left out on purpose: checking a solution
# against a tighter d_max or final tolerance is what `simulate` is for.
_FINGERPRINT = ("arm", "motors", "q_start", "q_goal", "t_start", "t_final", "set_points")


def _same(a, b) -> bool:
    """Equal descriptions (JSON data), floats to 1e-9 relative; dicts on their common keys (a
    result saved by another version may describe more or fewer fields)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return all(_same(a[k], b[k]) for k in a.keys() & b.keys())
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    num = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool)
    if num(a) and num(b):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def _problem_differs(stored, problem) -> list:
    """(field, description) for each field of the problem the torques were solved for (the
    `problem` of the result.json beside them) that differs from `problem`; [] when the same,
    or when there is no description to compare with."""
    if not isinstance(stored, dict):
        return []
    now = plain_data(problem.describe())
    out = []
    for k in _FINGERPRINT:
        if k in stored and k in now and not _same(stored[k], now[k]):
            scalar = not isinstance(now[k], (dict, list))
            out.append((k, f"{k} ({stored[k]!r} there, {now[k]!r} here)" if scalar else k))
    stored_linear = stored["torque"] == "linear" if "torque" in stored else stored.get("scheme") == "trapezoid"
    if ("torque" in stored or "scheme" in stored) and stored_linear != problem.linear_torque:
        there, here = ("linear" if stored_linear else "held"), ("linear" if problem.linear_torque else "held")
        out.append(("torque", f"torque ({there} there, {here} here)"))
    return out


def _simulate(args: argparse.Namespace) -> int:
    _check_out(args.out)
    if not 1e-14 <= args.rtol < 1:
        raise _BadInput(f"--rtol must be in [1e-14, 1), got {args.rtol}")
    pf = _load(args)
    problem = pf.problem
    T, from_csv, meta = _read_torques(args.torques)
    K, n = problem.torque_nodes, problem.arm.n_links
    if from_csv and not problem.linear_torque and T.shape[0] == K + 1:
        T = T[:K]  # the CSV repeats the last held torque on the final grid row
    if T.ndim != 2 or T.shape != (K, n) or not np.all(np.isfinite(T)):
        raise _BadInput(f"--torques {args.torques}: torques of shape {T.shape} do not fit the problem: expected "
                        f"({K}, {n}) finite values ({'m + 1 node' if problem.linear_torque else 'm held'} torques "
                        f"for m = {problem.set_points}, {n} joints)")
    differs = _problem_differs(meta.get("problem"), problem)
    if differs:
        what = (f"--torques {args.torques}: solved for another problem: {meta['described_by']} describes one that "
                f"differs from {pf.path} in " + "; ".join(d for _, d in differs))
        if not args.other_problem:
            raise _BadInput(what + "; pass --other-problem to re-simulate them on this problem anyway")
        if not args.quiet:
            print(f"flexdlcc: warning: {what}; re-simulated on this problem (--other-problem)", file=sys.stderr)
    mp = args.payload_mass if args.payload_mass is not None else (meta.get("payload_mass") or 0.0)
    Ip = args.payload_inertia if args.payload_inertia is not None else (meta.get("payload_inertia") or problem.payload_inertia)
    for name, val in (("--payload-mass", mp), ("--payload-inertia", Ip)):
        if not (math.isfinite(val) and val >= 0):
            raise _BadInput(f"{name} must be a finite number >= 0, got {val}")
    arm = problem.arm
    X = problem.rollout(T, mp, Ip)
    v = verify(problem, T, mp, Ip, X, rtol=args.rtol)
    summary = plain_data({"flexdlcc_version": __version__, "problem_file": pf.path, "name": problem.name,
                      "torques": args.torques, "problem_differs": [k for k, _ in differs],
                      "payload_mass": mp, "payload_inertia": Ip, "set_points": problem.set_points,
                      "scheme": problem.scheme_used, "n_sub": problem.n_sub_used,
                      "verified": v.verified, "verification": v.__dict__})
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        with open(os.path.join(args.out, "simulation.json"), "w") as f:
            json.dump(summary, f, indent=2)
        sim = arm.simulate(problem.X_initial, problem.t, T, mp, Ip,
                           torque="linear" if problem.linear_torque else "hold", rtol=args.rtol, samples_per_interval=8)
        n1 = arm.n_coordinates
        hdr = ["t_s"] + [f"z{i}" for i in range(n1)] + [f"zdot{i}" for i in range(n1)] + \
              ["tip_x_m", "tip_y_m", "rigid_tip_x_m", "rigid_tip_y_m", "tip_deflection_m"]
        table = np.column_stack([sim.t, sim.states, sim.tip_path, sim.rigid_tip_path, sim.tip_deflection])
        np.savetxt(os.path.join(args.out, "simulation.csv"), table, delimiter=",", header=",".join(hdr), comments="")
    if args.json:
        print(json.dumps(summary, indent=2))
    elif not args.quiet:
        rows = [("problem", f"{pf.path} ({problem.name})"), ("torques", args.torques),
                ("payload", f"{mp:.6g} kg, I_p {Ip:.4g} kg m^2"),
                ("verified", f"{v.verified}" + ("" if v.verified else " (" + "; ".join(v.reasons) + ")"))]
        rows += _verification_rows(v)
        if args.out:
            rows.append(("saved", args.out))
        _table(rows)
    return 0 if v.verified else 1


# ---- plot -----------------------------------------------------------------------------------
def _need_matplotlib() -> None:
    try:
        require_matplotlib()
    except PlottingUnavailable as exc:
        raise _BadInput(str(exc)) from None


def _plot(args: argparse.Namespace) -> int:
    fmts = _formats(args.format)
    if not os.path.isdir(args.result) or not os.path.isfile(os.path.join(args.result, "result.json")):
        raise _BadInput(f"{args.result}: not a result folder (expected result.json and trajectory.npz from "
                        f"`flexdlcc solve --out` or Result.save)")
    _check_out(args.out)
    _need_matplotlib()
    try:
        files = plot_result(args.result, args.out, formats=fmts)
    except (OSError, ValueError, KeyError) as exc:
        raise _BadInput(f"{args.result}: cannot read the result: {exc}") from None
    if args.json:
        print(json.dumps({"result": args.result, "figures": files}, indent=2))
    elif not args.quiet:
        for f in files:
            print(f)
    return 0


# ---- sweep ----------------------------------------------------------------------------------
def _sweep(args: argparse.Namespace) -> int:
    fmts = _formats(args.format)
    _check_out(args.out)
    if args.workers is not None and args.workers < 1:
        raise _BadInput(f"--workers must be >= 1, got {args.workers}")
    try:
        grid = parse_goal_grid(args.goal_grid) if args.goal_grid is not None else {}
        if args.t_final is not None:
            grid["t_final"] = parse_values(args.t_final, "--t-final")
        for text in args.set:
            key, values = parse_set(text)
            if key in grid:
                raise SweepError(f"--set {key}: the axis {key} is given twice")
            grid[key] = values
    except SweepError as exc:
        raise _BadInput(str(exc)) from None
    if not grid:
        raise _BadInput("sweep needs at least one axis: --goal-grid X0:X1:NX,Y0:Y1:NY, --t-final T1,T2,... or "
                        "--set KEY=V1,V2,...")
    if not args.no_plots:
        _need_matplotlib()
    client = None
    if args.scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise _BadInput(f"--scheduler needs dask.distributed, which is not installed: {INSTALL_HINT}") from None
        try:
            client = Client(args.scheduler)  # waits up to Dask's distributed.comm.timeouts.connect (30 s)
        except (OSError, TimeoutError, ValueError) as exc:
            raise _BadInput(f"--scheduler {args.scheduler}: cannot connect: {exc}") from None
    progress = _progress(args)
    try:
        res = run_sweep(args.problem, grid, args.out, workers=args.workers, client=client, progress=progress)
        if not args.no_plots:
            res.files += plot_sweep(res, formats=fmts)
    except (SweepError, ProblemFileError) as exc:
        raise _BadInput(str(exc)) from None
    finally:
        if client is not None:
            client.close()
    counts = res.counts
    errors = counts.get("error", 0)
    if not args.quiet and not any(f.endswith("summary.parquet") for f in res.files):
        print(f"flexdlcc: warning: summary.parquet not written: it needs pyarrow ({INSTALL_HINT}); "
              "summary.csv has the same table", file=sys.stderr)
    if args.json:
        print(json.dumps({"out": res.out, "points": len(res.rows), "counts": counts, "computed": res.computed,
                          "skipped": res.skipped, "files": res.files}, indent=2))
    elif not args.quiet:
        ok = [r for r in res.rows if r["status"] == "converged" and r["verified"]]
        pay = [r["payload_mass"] for r in ok]
        rows = [("problem", args.problem), ("grid", " x ".join(f"{k} ({len(v)})" for k, v in res.axes)
                                            + f" = {len(res.rows)} points"),
                ("solved", f"{res.computed} now, {res.skipped} finished before"),
                ("outcomes", ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))]
        if pay:
            rows.append(("payload", f"{min(pay):.6g} to {max(pay):.6g} kg over {len(ok)} converged and verified points"))
        summ = [os.path.basename(f) for f in res.files if os.path.basename(f).startswith("summary.")]
        figs = len(res.files) - len(summ)
        rows.append(("saved", f"{res.out}: points/, {', '.join(summ)}" + (f", {figs} figure files" if figs else "")))
        _table(rows)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
