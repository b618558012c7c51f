"""Solve every shipped example (examples/*.toml) as `flexdlcc solve FILE --json` does, one at
a time, and check it against the outcome its header comment states. Writes
bench/results/examples.md (unless --no-write).

    PYTHONPATH=python python3 bench/examples.py [NAME ...] [--no-write] [--strict]

The requirement is that every example converges and verifies. An example whose entry in
EXPECTED names a known_issue is expected not to (the solver cannot yet); it is reported as a
known issue and fails only with --strict. Exit status 0 when every example solved has its
expected outcome (status, verified, payload within `rel`), 1 otherwise.

The solves take about 26 minutes in all on a 2-core machine (three_link_two_modes alone
about 26 minutes), so only paper_two_link runs in the test suite (tests/python/test_examples.py;
FLEXDLCC_SLOW_EXAMPLES=1 runs the others there too).
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"

#: Expected outcome of each example: status, verified, payload [kg] within the relative
#: tolerance rel, and the wall time measured here [s] (reported, not checked). Measured with
#: the defaults of the code at the time (shared 2-core machine, other jobs running).
EXPECTED = {
    # measured: 0.05946 kg, 17 iterations, 3 s beside two other solves (from the probes of
    # 'best': 62, 10 s; before the inequality projection: 201, 14 s; before the line search:
    # 0.05947 kg, 495, 25 s)
    "paper_two_link": dict(status="converged", verified=True, payload=0.0595, rel=0.10, seconds=3),
    # measured twice: 0.24473 kg, 386 iterations, 1690 and 1554 s beside other solves: on its
    # 16 tip points per interval it ends not verified at 0.24585 kg after 116 (the tip 0.050249 m
    # between them), and the refinement solves on from there on 32 points, 270 more. With the projection's rows
    # as equalities (before 8c9f1cc) it converged, verified, at 0.26667 kg in 229, 793 and 816 s;
    # from before the refinement of the tip points, not verified at 0.2459 kg after 149, 1150 s.
    "three_link_two_modes": dict(status="converged", verified=True, payload=0.2447, rel=0.05, seconds=1550),
    # measured: 0.963515 kg, 14 iterations, 5 s beside two other solves (from the probes of
    # 'best': 47, 10 s; before the inequality projection: 46, 7 s; before the line search: 59,
    # 5 s; step_cost 1e-3 in the file)
    "vertical_gravity": dict(status="converged", verified=True, payload=0.9635, rel=0.05, seconds=5),
}


def solve(path: pathlib.Path, timeout: float) -> tuple[dict | None, float, str]:
    """Run `python -m flexdlcc solve path --json --no-plots --quiet`: (summary or None, wall
    seconds, stderr)."""
    import flexdlcc
    env = dict(os.environ)
    env["PYTHONPATH"] = os.path.dirname(os.path.dirname(flexdlcc.__file__)) + os.pathsep + env.get("PYTHONPATH", "")
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-m", "flexdlcc", "solve", str(path), "--json", "--no-plots", "--quiet"],
                           capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return None, time.perf_counter() - t0, f"timed out after {timeout:g} s"
    dt = time.perf_counter() - t0
    try:
        return json.loads(p.stdout), dt, p.stderr
    except json.JSONDecodeError:
        return None, dt, f"exit code {p.returncode}: {p.stderr.strip()[-500:]}"


def check(name: str, s: dict | None) -> list[str]:
    """What differs from EXPECTED[name] (empty: as expected)."""
    e = EXPECTED[name]
    if s is None:
        return ["no result"]
    bad = []
    if s["status"] != e["status"]:
        bad.append(f"status {s['status']} (expected {e['status']})")
    if bool(s["verified"]) != e["verified"]:
        bad.append(f"verified {s['verified']} (expected {e['verified']})")
    if abs(s["payload_mass"] - e["payload"]) > e["rel"] * e["payload"]:
        bad.append(f"payload {s['payload_mass']:.4g} kg (expected {e['payload']:g} kg +-{e['rel']:.0%})")
    return bad


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="*", help="examples to run (file stems); default: all")
    ap.add_argument("--no-write", action="store_true", help="do not write bench/results/examples.md")
    ap.add_argument("--strict", action="store_true", help="a known issue (not converged) fails too")
    ap.add_argument("--timeout", type=float, default=3600.0, help="per example [s]")
    args = ap.parse_args(argv)
    files = sorted(EXAMPLES.glob("*.toml"))
    missing = [f.stem for f in files if f.stem not in EXPECTED]
    if missing:
        print(f"examples without an expected outcome in EXPECTED: {', '.join(missing)}", file=sys.stderr)
        return 1
    if args.names:
        unknown = set(args.names) - {f.stem for f in files}
        if unknown:
            print(f"no such example: {', '.join(sorted(unknown))}", file=sys.stderr)
            return 2
        files = [f for f in files if f.stem in args.names]
    lines = ["| example | status | verified | payload kg | expected | iterations | s (expected) | peak tip deflection m "
             "| outcome |", "|---|---|---|---|---|---|---|---|---|"]
    failed, known = [], []
    for f in files:
        e = EXPECTED[f.stem]
        print(f"{f.stem}: solving (expected about {e['seconds']:g} s) ...", file=sys.stderr, flush=True)
        s, dt, err = solve(f, args.timeout)
        bad = check(f.stem, s)
        requirement_met = s is not None and s["status"] == "converged" and s["verified"]
        if bad:
            outcome = "FAIL: " + "; ".join(bad)
            failed.append(f.stem)
        elif not requirement_met:
            outcome = f"known issue: {e['known_issue']}"
            known.append(f.stem)
        else:
            outcome = "ok"
        if s is None:
            lines.append(f"| {f.stem} | - | - | - | {e['payload']:g} | - | {dt:.0f} ({e['seconds']:g}) | - | "
                         f"{outcome}: {err} |")
        else:
            v = s.get("verification") or {}
            peak = v.get("peak_tip_deflection")
            lines.append(f"| {f.stem} | {s['status']} | {'yes' if s['verified'] else 'no'} | {s['payload_mass']:.4g} | "
                         f"{e['payload']:g} +-{e['rel']:.0%} | {s['iterations']} | {dt:.0f} ({e['seconds']:g}) | "
                         f"{'-' if peak is None else f'{peak:.4g}'} | {outcome} |")
        print(lines[-1], file=sys.stderr, flush=True)
    print("\n".join(lines))
    if not args.no_write and not args.names:
        out = ROOT / "bench" / "results" / "examples.md"
        out.parent.mkdir(parents=True, exist_ok=True)
        import flexdlcc
        out.write_text("# Shipped examples (bench/examples.py)\n\n"
                       f"flexdlcc {flexdlcc.__version__}, {time.strftime('%Y-%m-%d %H:%M')}, one solve at a time, "
                       "`flexdlcc solve FILE --json --no-plots --quiet`, wall time of the whole command.\n\n"
                       + "\n".join(lines) + "\n")
        print(f"wrote {out}", file=sys.stderr)
    if known:
        print(f"not converged (known issues): {', '.join(known)}", file=sys.stderr)
    if failed:
        print(f"not as expected: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed or (args.strict and known) else 0


if __name__ == "__main__":
    sys.exit(main())
