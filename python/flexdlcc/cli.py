"""Command line: `flexdlcc case NAME` runs a built-in reference case.

Exit codes: 0 converged and verified, 1 the solver stopped without a verified optimum,
2 bad input."""
from __future__ import annotations

import argparse
import json
import sys
import warnings

from . import cases
from .ilp import SolverOptions, solve

CASES = {"paper-two-link": (cases.paper_two_link, cases.paper_two_link_path)}


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="flexdlcc", description="Dynamic load carrying capacity of flexible-link arms (ILP).")
    sub = ap.add_subparsers(dest="command", required=True)
    c = sub.add_parser("case", help="run a built-in reference case")
    c.add_argument("name", choices=sorted(CASES), help="reference case")
    c.add_argument("--d-max", type=float, default=None, help="end-effector deflection bound [m] (default: off)")
    c.add_argument("--path", action="store_true", help="DLCC along the case's prescribed path instead of the optimal trajectory")
    c.add_argument("--set-points", type=int, default=None, help="number of intervals m (default: the case's)")
    c.add_argument("--scheme", choices=("euler", "trapezoid", "rk4"), default=None, help="discrete map (default rk4)")
    c.add_argument("--n-sub", type=int, default=None, help="sub-steps per interval (default: from the highest frequency)")
    c.add_argument("--form", choices=("sparse", "condensed"), default="sparse", help="LP form")
    c.add_argument("--max-iterations", type=int, default=100)
    c.add_argument("--out", default=None, help="folder for result.json, trajectory.npz and trajectory.csv")
    c.add_argument("--json", action="store_true", help="print the result summary as JSON on stdout")
    g = c.add_mutually_exclusive_group()
    g.add_argument("--quiet", action="store_true", help="no progress lines")
    g.add_argument("--verbose", action="store_true", help="progress lines even when not on a terminal")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    free, path = CASES[args.name]
    kw = {}
    if args.set_points is not None:
        kw["set_points"] = args.set_points
    if args.scheme is not None:
        kw["scheme"] = args.scheme
    if args.n_sub is not None:
        kw["n_sub"] = args.n_sub
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore" if args.quiet else "default")
            problem = (path if args.path else free)(d_max=args.d_max, **kw)
        options = SolverOptions(form=args.form, max_iterations=args.max_iterations,
                                progress=False if args.quiet else (True if args.verbose else None))
    except ValueError as exc:
        print(f"flexdlcc: error: {exc}", file=sys.stderr)
        return 2
    result = solve(problem, options)
    if args.out:
        result.save(args.out)
    if args.json:
        print(json.dumps(result.summary(), indent=2))
    elif not args.quiet:
        v = result.verification
        print(f"case {args.name}{' (given path)' if args.path else ''}, d_max = {args.d_max} m, "
              f"m = {problem.set_points}, scheme {problem.scheme_used} n_sub {problem.n_sub_used}")
        print(f"status      {result.status}: {result.message}")
        print(f"payload     {result.payload_mass:.6g} kg after {result.iterations} iterations, {result.solve_seconds:.2f} s")
        if v is not None:
            print(f"verified    {v.verified}" + ("" if v.verified else " (" + "; ".join(v.reasons) + ")"))
            print(f"peak tip deflection {v.peak_tip_deflection:.4g} m, residual vibration {v.residual_vibration:.3g} m, "
                  f"worst torque-bound violation {v.worst_torque_violation:.3g} N m")
        if args.out:
            print(f"saved       {args.out}")
    return 0 if result.converged and result.verified else 1


if __name__ == "__main__":
    sys.exit(main())
