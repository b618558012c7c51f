"""The solver table: each case solved by each method from each start, side by side.

    PYTHONPATH=python python3 bench/solver_table.py [--cases paper,paper_hubs] [--starts auto,zero]
        [--methods none,lp,projection,proximal] [--ipopt] [--jobs 2] [--note TEXT] [--append] [--no-write]
    PYTHONPATH=python python3 bench/solver_table.py --rewrite   # the .md again from the .json

Methods (METHODS: SolverOptions.correction and .step): 'none' is the paper's ILP (each LP step
judged as it is), 'lp' the second-order correction by a second LP, 'projection' the LP step
projected back onto its constraints, 'proximal' the proximal QP step with the projection (the
default on a flexible arm). Each row: payload [kg], status, verified, iterations, wall
seconds. --append keeps the rows of the last table that this run does not redo (each case's
rows are written with the command and note of the run that made them). --ipopt adds CasADi/IPOPT (bench/peer_casadi.py, exact Hessian,
multiple shooting at every sub-step, motor bounds at every sub-step) on the same problems in
the same run (minutes per case). Writes bench/results/solver_table.md and .json.

Runs are independent processes (--jobs at a time, one C++ thread each), so the times of a
parallel run are those of a loaded 2-core machine.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"

#: case name -> (description, Python expression building the Problem with flexdlcc.cases)
CASES = {
    "paper": ("paper case, massless hubs, d_max none (m = 30, rk4, n_sub = 136)", "cases.paper_two_link()"),
    "paper_d005": ("paper case, d_max 0.05 m", "cases.paper_two_link(d_max=0.05)"),
    "paper_d002": ("paper case, d_max 0.02 m", "cases.paper_two_link(d_max=0.02)"),
    "paper_d001": ("paper case, d_max 0.01 m", "cases.paper_two_link(d_max=0.01)"),
    "paper_linear": ("paper case, torques linear between the nodes", "cases.paper_two_link(torque='linear')"),
    "paper_path": ("paper case, given path (eq. 41), report mode", "cases.paper_two_link_path()"),
    "paper_hubs": ("hubs 0.01 kg m^2, d_max none", "cases.paper_two_link(hub_inertia=0.01)"),
    "paper_hubs_d005": ("hubs 0.01 kg m^2, d_max 0.05 m (examples/paper_two_link.toml)",
                        "cases.paper_two_link(d_max=0.05, hub_inertia=0.01)"),
}

#: method name -> SolverOptions fields
METHODS = {
    "none": dict(correction="none", step="lp"),
    "lp": dict(correction="lp", step="lp"),
    "projection": dict(correction="projection", step="lp"),
    "proximal": dict(correction="projection", step="proximal"),
}

_ONE = r"""
import json, sys, time
from flexdlcc import cases, solve
p = {expr}
t = time.perf_counter()
r = solve(p, **{options!r}, initial_torque={start!r}, threads=1, progress=False)
v = r.verification
print(json.dumps(dict(payload=r.payload_mass, status=r.status, verified=bool(v and v.verified),
                      iterations=len(r.history), seconds=time.perf_counter() - t, message=r.message)))
"""

_IPOPT = r"""
import json, sys, time
sys.path.insert(0, {bench!r})
from flexdlcc import cases
from flexdlcc.verify import verify
import numpy as np
import peer_casadi as pc
p = {expr}
out = pc.solve_ipopt(p, torque_points="all", max_wall=900.0)
T, mp = np.asarray(out["torques"]), float(out["payload"])
v = verify(p, T, mp, p.payload_inertia, p.rollout(T, mp, p.payload_inertia))
print(json.dumps(dict(payload=mp, status=str(out.get("status")), verified=bool(v.verified),
                      iterations=int(out.get("iterations", -1)), seconds=float(out["wall_seconds"]), message="")))
"""


def run(code: str, timeout: float) -> dict:
    # the flexdlcc this interpreter imports (an install, or the tree on the caller's PYTHONPATH)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    t = time.perf_counter()
    try:
        cp = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return dict(payload=float("nan"), status=f"killed after {timeout:.0f} s", verified=False, iterations=-1,
                    seconds=time.perf_counter() - t, message="")
    lines = [l for l in cp.stdout.splitlines() if l.startswith("{")]
    if cp.returncode != 0 or not lines:
        return dict(payload=float("nan"), status="error", verified=False, iterations=-1,
                    seconds=time.perf_counter() - t, message=cp.stderr.strip().splitlines()[-1] if cp.stderr else "")
    return json.loads(lines[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default="paper,paper_hubs_d005")
    ap.add_argument("--starts", default="auto,zero")
    ap.add_argument("--methods", default="none,lp,projection,proximal")
    ap.add_argument("--ipopt", action="store_true")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per solve")
    ap.add_argument("--append", action="store_true", help="keep the last table's rows that this run does not redo")
    ap.add_argument("--rewrite", action="store_true", help="only write the .md again from the .json")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--note", default="", help="a line on the conditions of the run, written under the header")
    a = ap.parse_args()
    if a.rewrite:
        write(json.loads((RESULTS / "solver_table.json").read_text()))
        return 0
    jobs = []
    for case in a.cases.split(","):
        for method in a.methods.split(","):
            for start in a.starts.split(","):
                jobs.append((case, method, start, _ONE.format(expr=CASES[case][1], options=METHODS[method],
                                                              start=start)))
        if a.ipopt:
            jobs.append((case, "IPOPT", "(its own)", _IPOPT.format(bench=str(ROOT / "bench"), expr=CASES[case][1])))
    t0 = time.perf_counter()

    def one(job):
        case, method, start, code = job
        r = dict(case=case, method=method, start=start, **run(code, a.timeout))
        print(f"{r['case']:16s} {r['method']:10s} {r['start']:9s} {r['payload']:.6f} {r['status']:16s} "
              f"{'verified' if r['verified'] else 'NOT verified':12s} {r['iterations']:6d} {r['seconds']:8.1f} s", flush=True)
        return r

    with ThreadPoolExecutor(a.jobs) as pool:
        rows = list(pool.map(one, jobs))
    if a.no_write:
        return 0
    command = (f"`bench/solver_table.py --cases {a.cases} --starts {a.starts} --methods {a.methods}"
               f"{' --ipopt' if a.ipopt else ''} --jobs {a.jobs}` ({time.perf_counter() - t0:.0f} s)")
    for r in rows:
        r["run"], r["note"] = command, a.note
    if a.append and (RESULTS / "solver_table.json").exists():
        redone = {(r["case"], r["method"], r["start"]) for r in rows}
        rows = [r for r in json.loads((RESULTS / "solver_table.json").read_text())
                if (r["case"], r["method"], r["start"]) not in redone] + rows
    write(rows)
    return 0


def write(rows: list[dict]) -> None:
    """bench/results/solver_table.md and .json from the rows (each with the run that made it)."""
    md = ["## Solver table: each method from each start", "",
          "Generated by `bench/solver_table.py` (one C++ thread a solve, on a 2-core machine); under each case, "
          "the runs that made its rows.", "",
          "Methods: none = the paper's ILP, lp = a second LP aimed past the final-state error, projection = the LP "
          "step projected back onto its constraints, proximal = the proximal QP step, projected (the default on a "
          "flexible arm).", ""]
    order = list(METHODS) + ["IPOPT"]
    for case in [c for c in CASES if any(r["case"] == c for r in rows)]:
        mine = sorted((r for r in rows if r["case"] == case), key=lambda r: (order.index(r["method"]), r["start"]))
        md += [f"### {CASES[case][0]}", ""]
        for run_line in dict.fromkeys((r.get("run", "?"), r.get("note", "")) for r in mine):
            md.append(f"- {run_line[0]}" + (f": {run_line[1]}" if run_line[1] else ""))
        md += ["", "| method | start | payload kg | status | verified | iterations | seconds |",
               "|---|---|---:|---|---|---:|---:|"]
        for r in mine:
            md.append(f"| {r['method']} | {r['start']} | {r['payload']:.6f} | {r['status']} | "
                      f"{'yes' if r['verified'] else 'no'} | {r['iterations']} | {r['seconds']:.1f} |")
        md.append("")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "solver_table.md").write_text("\n".join(md))
    (RESULTS / "solver_table.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    sys.exit(main())
