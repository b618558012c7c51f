"""How many modes an arm needs: the DLCC optimised on N clamped-free modes per link, for
N = 1, 2, ..., and each result re-simulated on N + 2 modes (`Verification.refined`).

    PYTHONPATH=python python3 bench/mode_convergence.py [--arms paper,paper_hubs] [--modes 1,2,3,4]
        [--torques hold,linear] [--scheme radau3] [--mode-shapes clamped-mass] [--from-fewer-modes] [--timeout 1800] [--jobs 1] [--out mode_convergence]
        [--append] [--no-write]
    PYTHONPATH=python python3 bench/mode_convergence.py --rewrite [--out NAME]   # the .md from the .json

The held-against-linear torque table of docs/validation.md is

    PYTHONPATH=python python3 bench/mode_convergence.py --arms paper,paper_d005,paper_hubs --modes 1 \
        --torques hold,linear --jobs 2 --out torque_shape

Each row: the payload [kg], status, verified (on its own model), iterations and wall seconds of
the solve on N modes, the highest free-joint frequency of that model and the n_sub the result was solved on, and on the
refined model (N + 2 modes): the largest joint speed and the tip speed at t_f, the tip's
distance from the goal, the worst motor-bound excess and whether it verifies; start: the
default initial guess, or with --from-fewer-modes the solutions on 1 .. N - 1 modes
(SolverOptions.mode_continuation), which make rows of their own. A converged
modal truncation shows as payloads and residuals that stop changing with N. Runs are
independent processes (--jobs at a time, one C++ thread each); a run past --timeout seconds is
reported as such. --append keeps the rows of the last table that this run does not redo (each
row with the command of the run that made it). Writes bench/results/OUT.md and .json (docs/validation.md quotes the tables).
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

#: arm name -> (description, keyword arguments of flexdlcc.cases.paper_two_link besides modes)
ARMS = {
    "paper": ("the paper's arm, massless hubs, d_max none", {}),
    "paper_d005": ("the paper's arm, massless hubs, d_max 0.05 m", {"d_max": 0.05}),
    "paper_hubs": ("the paper's arm with hubs of 0.01 kg m^2, d_max none", {"hub_inertia": 0.01}),
}

_RUN = r"""
import json, sys, time
import flexdlcc
from flexdlcc import cases
from flexdlcc.solver import SolverOptions
kw, modes, torque, fewer = json.loads(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4] == "1"
scheme = None if sys.argv[5] == "default" else sys.argv[5]
p = cases.paper_two_link(modes=modes, torque=torque, scheme=scheme, mode_shapes=sys.argv[6], **kw)
t0 = time.perf_counter()
r = flexdlcc.solve(p, SolverOptions(threads=1, progress=False, mode_continuation=list(range(1, modes)) if fewer else []))
row = dict(payload=r.payload_mass, status=str(r.status), verified=r.verification.verified, iterations=r.iterations,
           seconds=time.perf_counter() - t0, n_sub=r.problem["n_sub"], w_max=p.w_max, message=r.message)
f = r.verification.refined
if f is not None:
    row["refined"] = dict(modes=f.modes, verified=f.verified, joint_speed=f.joint_speed, tip_speed=f.tip_speed,
                          tip_deviation=f.tip_deviation, torque_excess=f.worst_torque_violation, holds=f.holds,
                          delivered_tip_deviation=f.delivered_tip_deviation,
                          tip_residual_vibration=f.tip_residual_vibration)
print("ROW " + json.dumps(row))
"""


def run(arm: str, modes: int, torque: str, fewer: bool, timeout: float, scheme: str = "default",
        mode_shapes: str = "clamped-free") -> dict:
    """One solve in its own interpreter (fewer: from the solutions on 1 .. modes - 1 modes,
    SolverOptions.mode_continuation; scheme: the discrete map, 'default' the problem's;
    mode_shapes: Link.mode_shapes): the row, or its failure."""
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    row = dict(arm=arm, modes=modes, torque=torque, start=START_FEWER if fewer else START_DEFAULT)
    if scheme != "default":
        row["scheme"] = scheme
    if mode_shapes != "clamped-free":
        row["mode_shapes"] = mode_shapes
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-c", _RUN, json.dumps(ARMS[arm][1]), str(modes), torque,
                            "1" if fewer else "0", scheme, mode_shapes], env=env,
                           capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {**row, "status": "timeout", "seconds": time.perf_counter() - t0}
    lines = [l for l in p.stdout.splitlines() if l.startswith("ROW ")]
    if p.returncode != 0 or not lines:
        return {**row, "status": "error", "error": p.stderr.strip().splitlines()[-1:] or ["?"]}
    return {**row, **json.loads(lines[-1][4:])}


START_DEFAULT, START_FEWER = "default", "fewer modes"


def _start(row: dict) -> str:
    return row.get("start", START_DEFAULT)


def _key(row: dict) -> tuple:
    """A row's identity for --append."""
    return row["arm"], row["modes"], row["torque"], _start(row), row.get("scheme", "rk4"), _shapes(row)


def _shapes(row: dict) -> str:
    return row.get("mode_shapes", "clamped-free")


def _f(x, fmt):
    return "-" if x is None else format(x, fmt)


def markdown(rows: list[dict], meta: dict) -> str:
    L = [f"## {meta.get('title', 'Mode convergence')}", "",
         f"Generated by {meta['command']} ({meta['date']}, git {meta['git']}, one C++ thread per solve, "
         f"at most {meta['jobs']} at a time on this machine). The DLCC of the paper's task (docs/method.md §6) optimised on N "
         "modes per link (clamped-free, or clamped-mass where the shapes column says so) with the torque held over each interval or linear between nodes, each result "
         "re-simulated on N + 2 modes (the 'refined' columns).", ""]
    for arm, (desc, _) in ARMS.items():
        sel = [r for r in rows if r["arm"] == arm]
        if not sel:
            continue
        L += [f"**{arm}**: {desc}.", "",
              "| modes | shapes | torque | scheme | start | payload [kg] | status | verified | iterations | s | w_max [rad/s] | "
              "n_sub | refined: joint speed [rad/s] | tip speed [m/s] | tip from goal [m] | motor excess [N m] | "
              "verified | saturating motors: tip from goal [m] | tip after t_f [m] | holds |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in sorted(sel, key=lambda r: (_shapes(r), r["torque"], r["modes"], _start(r) != START_DEFAULT,
                                            r.get("scheme", ""))):
            f = r.get("refined") or {}
            L.append(f"| {r['modes']} | {_shapes(r)} | {r['torque']} | {r.get('scheme', 'rk4')} | {_start(r)} | "
                     f"{_f(r.get('payload'), '.6f')} | {r['status']} | "
                     f"{r.get('verified', '-')} | {r.get('iterations', '-')} | {_f(r.get('seconds'), '.0f')} | "
                     f"{_f(r.get('w_max'), '.0f')} | {r.get('n_sub', '-')} | {_f(f.get('joint_speed'), '.3g')} | "
                     f"{_f(f.get('tip_speed'), '.3g')} | {_f(f.get('tip_deviation'), '.2g')} | "
                     f"{_f(f.get('torque_excess'), '.3g')} | {f.get('verified', '-')} | "
                     f"{_f(f.get('delivered_tip_deviation'), '.2g')} | {_f(f.get('tip_residual_vibration'), '.2g')} | "
                     f"{f.get('holds', '-')} |")
        L.append("")
    return "\n".join(L)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arms", default=",".join(ARMS))
    ap.add_argument("--modes", default="1,2,3,4")
    ap.add_argument("--torques", default="hold")
    ap.add_argument("--from-fewer-modes", action="store_true",
                    help="solve N modes from the solutions on 1 .. N - 1 modes (mode_continuation), rows of their own")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per solve")
    ap.add_argument("--scheme", default="default", help="discrete map of every solve (default: the problem's, rk4)")
    ap.add_argument("--mode-shapes", default="clamped-free", choices=("clamped-free", "clamped-mass"),
                    help="the links' mode shapes (Link.mode_shapes)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", default="mode_convergence", help="bench/results/OUT.md and .json")
    ap.add_argument("--append", action="store_true", help="keep the last table's rows this run does not redo")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--rewrite", action="store_true", help="rewrite the .md from the .json")
    a = ap.parse_args(argv)
    out_json, out_md = RESULTS / f"{a.out}.json", RESULTS / f"{a.out}.md"
    if a.rewrite:
        d = json.loads(out_json.read_text())
        out_md.write_text(markdown(d["rows"], d["meta"]))
        return 0
    arms = [s for s in a.arms.split(",") if s]
    unknown = [s for s in arms if s not in ARMS]
    if unknown:
        ap.error(f"unknown arm(s) {unknown}; known: {', '.join(ARMS)}")
    jobs = [(arm, int(n), t, a.from_fewer_modes and int(n) > 1) for arm in arms for t in a.torques.split(",")
            for n in a.modes.split(",")]
    command = "PYTHONPATH=python python3 bench/mode_convergence.py " + " ".join(argv or sys.argv[1:])
    with ThreadPoolExecutor(max_workers=max(1, a.jobs)) as ex:
        rows = []
        for row in ex.map(lambda j: run(*j, a.timeout, a.scheme, a.mode_shapes), jobs):
            row["command"] = command
            print(json.dumps(row), flush=True)
            rows.append(row)
    jobs_at_once = a.jobs
    if a.append and out_json.exists():
        redone = {_key(r) for r in rows}
        last = json.loads(out_json.read_text())
        jobs_at_once = max(jobs_at_once, int(last["meta"].get("jobs", 1)))
        kept = [r for r in last["rows"] if _key(r) not in redone]
        for r in kept:
            r.setdefault("command", last["meta"]["command"])
        rows = kept + rows
    git = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    title = "Held against linear torques" if a.out == "torque_shape" else "Mode convergence"
    commands = list(dict.fromkeys(r.get("command", command) for r in rows))
    meta = dict(command=" and ".join(f"`{c}`" for c in commands), date=time.strftime("%Y-%m-%d"), git=git,
                jobs=jobs_at_once, title=title)
    if not a.no_write:
        RESULTS.mkdir(exist_ok=True)
        out_json.write_text(json.dumps(dict(meta=meta, rows=rows), indent=1))
        out_md.write_text(markdown(rows, meta))
    print(markdown(rows, meta))
    return 0


if __name__ == "__main__":
    sys.exit(main())
