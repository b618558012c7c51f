"""Implicit collocation maps (gauss2, radau3) against rk4 on the paper arm with hubs.

Run:  python3 bench/implicit_maps.py [--modes 1,2,3] [--threads 1] [--solve [--solve-schemes radau3,gauss2,rk4]]

Case: flexdlcc.cases.paper_two_link(hub_inertia=0.01) with 1, 2, 3 modes per link, m = 30,
held torque. Torques: a smooth profile inside the motors' stall torque, held at each
interval's midpoint value: tau_1(t) = 0.3 sin(2 pi t), tau_2(t) = -0.2 sin(2 pi t) + 0.1 cos(pi t).
(a) seconds per problem.linearise(X, T, mp, Ip) about that rollout (median of repeats, C++
threads as given), rk4 at its default n_sub and gauss2 / radau3 at n_sub = 1, 2, 4, 8 (and 16,
32, 64: where their joint-angle error falls below 1e-4 rad with 2 and 3 modes);
(b) the largest difference at the m + 1 grid points between the map's rollout and the adaptive
simulation Arm.simulate(rtol 1e-10) of the same held torques: joint angles [rad], joint speeds
[rad/s], tip position [m]. With --solve, (c) one flexdlcc.solve per mode count with the
scheme at the smallest n_sub whose (b) errors are within 1e-4 rad and 1e-4 m (in a child
process capped at 10 minutes). Writes bench/results/implicit_maps.md.
"""
from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import json
import statistics
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import flexdlcc

HERE = Path(__file__).resolve().parent
PAYLOAD_MASS, PAYLOAD_INERTIA = 0.5, 0.0
SOLVE_TIMEOUT = 600.0  # s


def problem_for(modes: int, scheme: str | None = None, n_sub: int | None = None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an explicit n_sub below the phase-error default warns
        return flexdlcc.cases.paper_two_link(hub_inertia=0.01, modes=modes, scheme=scheme, n_sub=n_sub)


def smooth_torques(problem) -> np.ndarray:
    t = problem.t
    tm = 0.5 * (t[:-1] + t[1:])  # held at each interval's midpoint value
    return np.column_stack([0.3 * np.sin(2 * np.pi * tm), -0.2 * np.sin(2 * np.pi * tm) + 0.1 * np.cos(np.pi * tm)])


def reference(problem, T: np.ndarray):
    sim = problem.arm.simulate(problem.X_initial, problem.t, T, PAYLOAD_MASS, PAYLOAD_INERTIA, torque="hold",
                               rtol=1e-10)
    return sim.states


def errors(problem, X: np.ndarray, Xref: np.ndarray) -> tuple[float, float, float]:
    n, n1 = problem.arm.n_links, problem.arm.n_coordinates
    tip = lambda S: np.array([problem.arm.tip_position(x[:n1]) for x in S])
    return (float(np.abs(X[:, :n] - Xref[:, :n]).max()), float(np.abs(X[:, n1:n1 + n] - Xref[:, n1:n1 + n]).max()),
            float(np.abs(tip(X) - tip(Xref)).max()))


def time_linearise(problem, X, T, threads: int, budget: float = 3.0) -> float:
    problem.linearise(X, T, PAYLOAD_MASS, PAYLOAD_INERTIA, threads)  # warm
    times = []
    t_end = time.perf_counter() + budget
    while len(times) < 3 or (time.perf_counter() < t_end and len(times) < 50):
        t0 = time.perf_counter()
        problem.linearise(X, T, PAYLOAD_MASS, PAYLOAD_INERTIA, threads)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def measure(modes: int, threads: int) -> list[dict]:
    base = problem_for(modes)
    T = smooth_torques(base)
    Xref = reference(base, T)
    rows = []
    # 1..8 as asked; 16..64 to find where the joint-angle error falls below 1e-4 rad with 2-3 modes
    runs = [("rk4", None)] + [(s, k) for s in ("gauss2", "radau3") for k in (1, 2, 4, 8, 16, 32, 64)]
    for scheme, n_sub in runs:
        p = problem_for(modes, scheme, n_sub)
        row = {"modes": modes, "scheme": scheme, "n_sub": p.n_sub_used, "h_w_max": p.interval / p.n_sub_used * p.w_max}
        try:
            X = p.rollout(T, PAYLOAD_MASS, PAYLOAD_INERTIA)
            row["err_q"], row["err_qd"], row["err_tip"] = errors(p, X, Xref)
            row["seconds"] = time_linearise(p, X, T, threads)
        except RuntimeError as exc:
            row["failed"] = str(exc)
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


SOLVE_CHILD = r"""
import json, sys, time, warnings
import flexdlcc
modes, scheme, n_sub = int(sys.argv[1]), sys.argv[2], (None if sys.argv[3] == "None" else int(sys.argv[3]))
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    p = flexdlcc.cases.paper_two_link(hub_inertia=0.01, modes=modes, scheme=None if scheme == "rk4" else scheme, n_sub=n_sub)
t0 = time.perf_counter()
r = flexdlcc.solve(p)
sec = time.perf_counter() - t0
ver = r.verification
ref = getattr(ver, "refined", None)
print("RESULT " + json.dumps({"modes": modes, "scheme": scheme, "n_sub": p.n_sub_used, "iterations": r.iterations,
    "seconds": sec, "payload": r.payload_mass, "verified": bool(ver.verified),
    "refined_verified": None if ref is None else bool(ref.verified), "status": str(getattr(r, "status", "")),
    "reasons": list(ver.reasons), "refined_reasons": [] if ref is None else list(ref.reasons),
    "discretisation_gap": float(ver.discretisation_gap)}))
"""


def solve_one(modes: int, scheme: str, n_sub: int | None) -> dict:
    try:
        out = subprocess.run([sys.executable, "-c", SOLVE_CHILD, str(modes), scheme, str(n_sub)], capture_output=True,
                             text=True, timeout=SOLVE_TIMEOUT)
    except subprocess.TimeoutExpired:
        return {"modes": modes, "scheme": scheme, "n_sub": n_sub, "unfinished": f"> {SOLVE_TIMEOUT:.0f} s"}
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    return {"modes": modes, "scheme": scheme, "n_sub": n_sub, "failed": (out.stderr or out.stdout)[-400:]}


def fmt(x, spec=".3g"):
    return "-" if x is None else format(x, spec)


def write(rows: list[dict], solves: list[dict], threads: int) -> None:
    lines = ["# Implicit collocation maps (gauss2, radau3) vs rk4", "",
             "Made by `python3 bench/implicit_maps.py` (see its docstring for the case and torques). "
             f"paper_two_link(hub_inertia=0.01), m = 30, held torque, payload {PAYLOAD_MASS} kg; "
             f"linearise with threads = {threads}, median of repeats; errors: max over the 31 grid points "
             "against Arm.simulate(rtol 1e-10).", "",
             "| modes/link | scheme | n_sub | h w_max | linearise [s] | max err q [rad] | max err qdot [rad/s] | max err tip [m] |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "failed" in r:
            lines.append(f"| {r['modes']} | {r['scheme']} | {r['n_sub']} | {r['h_w_max']:.3g} | failed: {r['failed']} | | | |")
            continue
        lines.append(f"| {r['modes']} | {r['scheme']} | {r['n_sub']} | {r['h_w_max']:.3g} | {r['seconds']:.4g} | "
                     f"{r['err_q']:.2e} | {r['err_qd']:.2e} | {r['err_tip']:.2e} |")
    if solves:
        lines += ["", "Full solves (flexdlcc.solve, default settings, one at a time, 10 min cap):", "",
                  "| modes/link | scheme | n_sub | iterations | seconds | payload [kg] | status | verified | refined verified | discretisation gap | why not verified (continuous model; refined model) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for s in solves:
            if "payload" not in s:
                lines.append(f"| {s['modes']} | {s['scheme']} | {s['n_sub']} | {s.get('unfinished') or 'failed: ' + s.get('failed', '')} | | | | | | | |")
                continue
            why = "; ".join(s["reasons"]) or "-"
            why_ref = "; ".join(s["refined_reasons"]) or "-"
            lines.append(f"| {s['modes']} | {s['scheme']} | {s['n_sub']} | {s['iterations']} | {s['seconds']:.1f} | "
                         f"{s['payload']:.4f} | {s['status']} | {s['verified']} | {s['refined_verified']} | "
                         f"{s['discretisation_gap']:.2g} | {why}; refined: {why_ref} |")
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "implicit_maps.md").write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", default="1,2,3")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--solve", action="store_true")
    ap.add_argument("--solve-schemes", default="radau3",
                    help="comma-separated; rk4 solves at its default n_sub, the others at the smallest measured "
                         "n_sub within 1e-4 rad / 1e-4 m")
    ap.add_argument("--extra-solves", default="", metavar="MODES:SCHEME:N_SUB,...",
                    help="further solves at a given n_sub (with --solve), e.g. 1:radau3:4,3:radau3:128")
    a = ap.parse_args()
    rows, solves = [], []
    for modes in (int(x) for x in a.modes.split(",")):
        rows += measure(modes, a.threads)
    write(rows, solves, a.threads)
    if a.solve:
        for scheme in a.solve_schemes.split(","):
            for modes in sorted({r["modes"] for r in rows}):
                if scheme == "rk4":
                    s = solve_one(modes, scheme, None)
                else:
                    ok = [r for r in rows if r["modes"] == modes and r["scheme"] == scheme and "failed" not in r
                          and r["err_q"] <= 1e-4 and r["err_tip"] <= 1e-4]
                    if not ok:
                        s = {"modes": modes, "scheme": scheme, "n_sub": None,
                             "failed": "no measured n_sub within 1e-4 rad / 1e-4 m"}
                    else:
                        s = solve_one(modes, scheme, min(r["n_sub"] for r in ok))
                print(json.dumps(s), flush=True)
                solves.append(s)
                write(rows, solves, a.threads)
        for item in filter(None, a.extra_solves.split(",")):
            modes, scheme, n_sub = item.split(":")
            s = solve_one(int(modes), scheme, int(n_sub))
            print(json.dumps(s), flush=True)
            solves.append(s)
            write(rows, solves, a.threads)


if __name__ == "__main__":
    main()
