#!/usr/bin/env python3
"""IPOPT on the paper case with a tip-deflection bound d_max (the d_max study).

One IPOPT run per invocation (bench/peer_casadi.solve_ipopt with flexdlcc's tip polygon), and a
table of every run found in the work directory.

    PYTHONPATH=python python3 bench/peer_dmax.py run D START MODE [--max-wall S] [--tip-points N]
                                                     [--torque-points all|flexdlcc] [--work DIR]
    PYTHONPATH=python python3 bench/peer_dmax.py table [--work DIR]

run: problem flexdlcc.cases.paper_two_link().replace(d_max=D) (m = 30, rk4, n_sub = 136).
  START: smooth (flexdlcc's 'smooth' guess) | zero (zero torques, their sub-step rollout,
         payload 0) | file:PATH.npz (the sub-step states, torques and payload of an earlier run;
         a relative PATH not found from the current directory is looked up in --work).
  MODE:  payload (maximise m_p) | feas (m_p fixed at 0, minimise the four final-state slacks,
         units SolverOptions.slack_scale: the feasibility problem).
  --tip-points N: the tip polygon at tip_substeps(n_sub, N) of every interval (default:
         SolverOptions().tip_substep_points, as flexdlcc's LP); 135 = every sub-step.
  --torque-points: motor bounds at every sub-step ('all', default) or at flexdlcc's points.
  Writes WORK/<tag>.json (summary and flexdlcc's yardstick), WORK/<tag>.npz (sub-step states,
  torques, payload: a start for later runs) and WORK/<tag>.log (a copy of stdout and stderr,
  IPOPT's iteration log included). A run takes up to --max-wall seconds of IPOPT plus ~15 s to
  build; CasADi is needed (pip install casadi).
table: reads every WORK/<tag>.json written by run (files whose name is not their tag are
  skipped) and the matching logs (found by the "[tag]" of their first line), writes
  bench/results/peer_dmax.md and bench/results/peer_dmax.json. Needs neither CasADi nor flexdlcc.

WORK defaults to $TMPDIR/flexdlcc_peer_dmax (the runs' outputs are not kept in git).
"""
from __future__ import annotations

import argparse
import glob
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results")
DEFAULT_WORK = os.path.join(tempfile.gettempdir(), "flexdlcc_peer_dmax")
DEFAULT_MAX_WALL = 900.0
GROUP_NAMES = ("joint position", "joint velocity", "deflection", "deflection rate")

# flexdlcc's own answers on the same problems, for comparison (not re-run here):
#  0.05 m: default solve, converged and verified (bench/results/torque_shape.md, 'hold' row, 71 iterations;
#          bench/results/solver_table.json paper_d005 from zero torque: the same 0.061353 kg);
#  0.02 m: elastic mode after the infeasible LP of iteration 3, max_iterations, goal missed by
#          0.0188 rad of joint position (scaled slack) after 300 iterations (flexdlcc.solve with
#          max_iterations=300) and still 0.0188 after 2000 (solver_table.json paper_d002);
#  0.01 m: the same, 0.0358 rad after 2000 iterations (solver_table.json paper_d001).
FLEXDLCC = {
    0.05: {"payload": 0.061353, "status": "converged", "verified": True,
           "text": "0.061353 kg, converged, verified"},
    0.02: {"payload": 0.0, "status": "max_iterations", "verified": False, "joint_position_slack": 0.0188,
           "text": "elastic mode, no payload, scaled joint-position slack 0.0188 rad after 300 iterations "
                   "(still 0.0188 after 2000, bench/results/solver_table.json)"},
    0.01: {"payload": 0.0, "status": "max_iterations", "verified": False, "joint_position_slack": 0.0358,
           "text": "elastic mode, no payload, scaled joint-position slack 0.0358 rad after 2000 iterations "
                   "(bench/results/solver_table.json)"},
}


# ------------------------------------------------------------------------------------------
# run
# ------------------------------------------------------------------------------------------
def make_tag(D: float, mode: str, start: str, tip_points: int | None, torque_points: str) -> str:
    base = os.path.basename(start[5:] if start.startswith("file:") else start).replace(".npz", "")
    return (f"D{D:g}_{mode}_{base}" + ("" if tip_points is None else f"_tip{tip_points}")
            + ("" if torque_points == "all" else f"_tq{torque_points}"))


class _Tee:
    """Copy file descriptors 1 and 2 (C-level output too: IPOPT's log) to a file via tee(1)."""

    def __init__(self, path: str):
        self.proc = None
        if shutil.which("tee") is None:
            print(f"(tee not found: no log file {path})", flush=True)
            return
        sys.stdout.flush()
        sys.stderr.flush()
        self.saved = (os.dup(1), os.dup(2))
        self.proc = subprocess.Popen(["tee", path], stdin=subprocess.PIPE)
        os.dup2(self.proc.stdin.fileno(), 1)
        os.dup2(self.proc.stdin.fileno(), 2)

    def close(self) -> None:
        if self.proc is None:
            return
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(self.saved[0], 1)
        os.dup2(self.saved[1], 2)
        for fd in self.saved:
            os.close(fd)
        self.proc.stdin.close()
        self.proc.wait()
        self.proc = None


def run(a) -> None:
    sys.path.insert(0, HERE)
    import numpy as np
    import peer_casadi as pc  # also puts ../python on sys.path; exits if CasADi is missing
    from flexdlcc import cases, _core
    from flexdlcc.solver import SolverOptions, initial_torques

    os.makedirs(a.work, exist_ok=True)
    prob = cases.paper_two_link().replace(d_max=a.D)
    arm = prob.arm
    n, n1, ns, m, nsub = arm.n_links, arm.n_coordinates, arm.n_state, prob.set_points, prob.n_sub_used
    tag = make_tag(a.D, a.mode, a.start, a.tip_points, a.torque_points)
    start_file = None
    if a.start.startswith("file:"):
        start_file = a.start[5:]
        if not os.path.isabs(start_file) and not os.path.exists(start_file):
            start_file = os.path.join(a.work, start_file)
        if not os.path.exists(start_file):
            sys.exit(f"start file {start_file} not found")
    elif a.start not in ("smooth", "zero"):
        sys.exit(f"bad START {a.start!r}: smooth | zero | file:PATH.npz")

    tee = _Tee(os.path.join(a.work, f"{tag}.log"))
    try:
        print(f"[{tag}] m={m} n_sub={nsub} d_max={prob.d_max} sides={prob.polygon_sides} "
              f"torque_points={a.torque_points}", flush=True)
        one = _core.DiscreteMap(prob.scheme_used, 1, prob.interval / nsub)

        def substep_rollout(T, mp):
            return _core.rollout(arm.core, one, prob.X_initial, np.repeat(T, nsub, axis=0), mp, prob.payload_inertia)

        guess = None
        if a.start == "zero":
            T0 = initial_torques(prob, "zero")
            guess = (substep_rollout(T0, 0.0), T0, 0.0)
        elif start_file is not None:
            z = np.load(start_file)
            guess = (z["substep_states"], z["torques"], float(z["payload"]))

        ip = pc.solve_ipopt(prob, max_wall=a.max_wall, torque_points=a.torque_points, tip_points=a.tip_points,
                            guess=guess, print_level=5,
                            objective="payload" if a.mode == "payload" else "final_slack",
                            payload_fixed=None if a.mode == "payload" else 0.0)
        summary = {k: v for k, v in ip.items() if k not in ("states", "torques", "substep_states")}
        print(f"[{tag}] IPOPT {ip['status']} payload {ip['payload']:.6g} kg, it {ip['iterations']}, "
              f"build {ip['build_seconds']:.1f} s + solve {ip['solve_seconds']:.1f} s, "
              f"max viol {ip['max_constraint_violation']:.2e}, "
              f"tip polygon max reach {ip.get('tip_polygon_max_reach', math.nan):.6g} "
              f"(apothem {ip.get('apothem', math.nan):.6g})"
              + (f", final slacks {ip['final_slacks']}" if "final_slacks" in ip else ""), flush=True)
        np.savez_compressed(os.path.join(a.work, f"{tag}.npz"), substep_states=ip["substep_states"],
                            torques=ip["torques"], payload=np.array(ip["payload"]))

        # flexdlcc's yardstick: its discrete rollout and continuous verification
        T, mp = ip["torques"], max(ip["payload"], 0.0)
        y = pc.yardstick(prob, T, mp)
        X = y["states"]
        opt = SolverOptions()
        tolb = opt.lp_tolerance_fraction * prob.tolerance_vector()
        grp = np.array([(1 if q >= n1 else 0) + (2 if (q - n1 if q >= n1 else q) >= n else 0) for q in range(ns)])
        e = np.maximum(np.abs(X[-1] - prob.X_final) - tolb, 0) / np.asarray(opt.slack_scale)[grp]
        slacks = [float(e[grp == g].max()) for g in range(4)]
        Xs = substep_rollout(T, mp)
        tip, rig = arm.tip_paths(Xs)
        dd = tip - rig
        normals, apo = pc.polygon(prob.d_max, prob.polygon_sides)
        reach = (dd @ normals.T).max(axis=1)
        kk = np.arange(Xs.shape[0]) % nsub
        pts = np.zeros(Xs.shape[0], bool)
        pts[nsub::nsub] = True
        for k in pc.tip_substeps(nsub, opt.tip_substep_points):
            pts |= (kk == k)
        ys = {k: v for k, v in y.items() if k != "states"}
        ys |= {"discrete_final_slacks_scaled": slacks,
               "discrete_peak_tip_deflection_all_substeps": float(np.linalg.norm(dd, axis=1).max()),
               "discrete_polygon_reach_at_lp_points": float(reach[pts].max()),
               "discrete_polygon_reach_all_substeps": float(reach.max()), "apothem": apo, "d_max": prob.d_max}
        print(f"[{tag}] yardstick: discrete final slacks (scaled, beyond 0.5 tol) {['%.3g' % s for s in slacks]}, "
              f"discrete final err {pc._fmt_err(y['discrete_final_error'])}, "
              f"continuous final err {pc._fmt_err(y['continuous_final_error'])}, "
              f"peak tip deflection cont. {y['peak_tip_deflection']:.6g} m / discrete all sub-steps "
              f"{ys['discrete_peak_tip_deflection_all_substeps']:.6g} m vs d_max {prob.d_max}; polygon reach at LP "
              f"points {ys['discrete_polygon_reach_at_lp_points']:.6g} (apothem {apo:.6g}); torque excess cont. "
              f"{y['continuous_worst_torque_violation']:+.2e}; verified {y['verified']} {y['reasons']}", flush=True)
        out = {"tag": tag, "D": a.D, "start": a.start, "mode": a.mode, "max_wall": a.max_wall,
               "tip_points": a.tip_points, "torque_points": a.torque_points,
               "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "ipopt": summary, "yardstick": ys}
        with open(os.path.join(a.work, f"{tag}.json"), "w") as f:
            json.dump(pc._plain(out), f, indent=1)
        print(f"[{tag}] wrote {os.path.join(a.work, tag)}.json/.npz/.log", flush=True)
    finally:
        tee.close()


# ------------------------------------------------------------------------------------------
# table
# ------------------------------------------------------------------------------------------
_ITER = re.compile(r"^\s*(\d+)(r?)\s*[-+]?\d\.\d+e[-+]\d+\s+\d\.\d+e[-+]\d+")


def log_info(path: str) -> dict:
    """From an IPOPT iteration log: iteration lines, restoration-phase ones ('r' after the number)."""
    its = []
    with open(path, errors="replace") as f:
        for line in f:
            mt = _ITER.match(line)
            if mt:
                its.append(mt.group(2) == "r")
    return {"log": os.path.basename(path), "log_iteration_lines": len(its),
            "restoration_iterations": int(sum(its)), "restoration_at_exit": bool(its[-1]) if its else None}


def find_logs(work: str) -> dict:
    out = {}
    for p in sorted(glob.glob(os.path.join(work, "*.log"))):
        with open(p, errors="replace") as f:
            mt = re.match(r"^\[([^\]]+)\]", f.readline())
        if mt:
            # prefer the log named after the tag
            if mt.group(1) not in out or os.path.basename(p) == mt.group(1) + ".log":
                out[mt.group(1)] = p
    return out


def _start_label(start: str) -> str:
    return "file:" + os.path.basename(start[5:]) if start.startswith("file:") else start


def summarise(r: dict, logs: dict) -> dict:
    ip, ys = r["ipopt"], r["yardstick"]
    tip_points = r.get("tip_points")
    if "tip_points" not in r:  # run files of the study's first driver: the tag says it
        mt = re.search(r"_tip(\d+)", r["tag"])
        tip_points = int(mt.group(1)) if mt else None
    s = {"tag": r["tag"], "D": r["D"], "start": _start_label(r["start"]), "mode": r["mode"],
         "tip_points": tip_points, "tip_substeps_per_interval": len(ip.get("tip_substeps", [])),
         "torque_points": ip.get("torque_points", r.get("torque_points")),
         "max_wall": r.get("max_wall", DEFAULT_MAX_WALL),
         "ipopt_status": ip["status"], "payload": ip["payload"], "iterations": ip["iterations"],
         "build_seconds": ip["build_seconds"], "solve_seconds": ip["solve_seconds"],
         "max_constraint_violation": ip["max_constraint_violation"],
         "yardstick_final_slacks_scaled": ys["discrete_final_slacks_scaled"],
         "peak_tip_deflection": ys["peak_tip_deflection"], "verified": ys["verified"], "reasons": ys["reasons"]}
    if r["mode"] == "feas":
        s["final_slacks"] = ip.get("final_slacks")
    if r["tag"] in logs:
        s |= log_info(logs[r["tag"]])
    return s


def _sort_key(s: dict):
    start_order = {"smooth": 0, "zero": 2}
    return (-s["D"], 0 if s["mode"] == "payload" else 1, s["tip_points"] or 0,
            start_order.get(s["start"], 1), s["start"])


def command(s: dict, work_arg: str) -> str:
    c = f"OMP_NUM_THREADS=1 PYTHONPATH=python .venv/bin/python bench/peer_dmax.py run {s['D']:g} {s['start']} {s['mode']}"
    c += f" --max-wall {s['max_wall']:g}"
    if s["tip_points"] is not None:
        c += f" --tip-points {s['tip_points']}"
    if s["torque_points"] not in (None, "all"):
        c += f" --torque-points {s['torque_points']}"
    return c + work_arg


def _g(x, p=6):
    return "n/a" if x is None else f"{x:.{p}g}"


def _e(x):
    return "n/a" if x is None else f"{x:.1e}"


def findings(rows: list[dict]) -> list[str]:
    F = []
    Ds = sorted({s["D"] for s in rows}, reverse=True)
    for D in Ds:
        feas = [s for s in rows if s["D"] == D and s["mode"] == "feas" and s.get("final_slacks")]
        conv = [s for s in feas if s["ipopt_status"] == "Solve_Succeeded"]
        if not conv:
            continue
        q = [s["final_slacks"][0] for s in conv]
        rest = max(abs(x) for s in conv for x in s["final_slacks"][1:])
        pay = [s for s in rows if s["D"] == D and s["mode"] == "payload"]
        txt = (f"**d_max = {D:g} m: no payload is feasible (local evidence).** The feasibility problem (payload fixed "
               f"at 0, sum of the scaled final-state slacks minimised) converges (Solve_Succeeded) from "
               f"{len(conv)} start{'s' if len(conv) > 1 else ''} ({', '.join(s['start'] for s in conv)}) to a minimum "
               f"final joint-position slack of {_g(min(q))} rad" + (
                   " (" + ", ".join(f"{s['start']} {_g(s['final_slacks'][0])}" for s in conv) + " rad)"
                   if len(conv) > 1 else "")
               + f", the other three slacks at most {rest:.1e}: even without payload the goal is missed by "
               f"{_g(min(q), 3)} rad beyond half the joint tolerance, so no payload is feasible in t_f = 1 s.")
        if D in FLEXDLCC:
            txt += f" flexdlcc: {FLEXDLCC[D]['text']}."
        if pay:
            parts = []
            for s in pay:
                r = s.get("restoration_at_exit")
                parts.append(f"{s['start']} start: {s['ipopt_status']} after {s['iterations']} iterations, "
                             + ("in the restoration phase at exit" if r else "not in restoration at exit" if r is False
                                else "log not found")
                             + (f" ({s['restoration_iterations']} restoration iterations)" if r is not None else "")
                             + f", max violation {_e(s['max_constraint_violation'])}, "
                             f"payload {_g(s['payload'], 3)} kg, verified {'yes' if s['verified'] else 'no'}")
            txt += " IPOPT's payload runs: " + "; ".join(parts) + "."
        txt += (" This is a local solver's answer from few starts, not a proof of infeasibility.")
        F.append(txt)
    for D in Ds:
        pay = [s for s in rows if s["D"] == D and s["mode"] == "payload" and s["ipopt_status"] == "Solve_Succeeded"]
        if not pay or D not in FLEXDLCC or not FLEXDLCC[D].get("payload"):
            continue
        ref = FLEXDLCC[D]["payload"]
        for s in sorted(pay, key=lambda s: s["tip_substeps_per_interval"]):
            rel = (s["payload"] / ref - 1) * 100
            where = (f"the polygon at {s['tip_substeps_per_interval']} interior sub-steps of every interval and the "
                     f"grid points" + (" (every sub-step)" if s["tip_points"] is not None
                                      and s["tip_substeps_per_interval"] == 135 else " (as flexdlcc's LP)"
                                      if s["tip_points"] is None else ""))
            v = ("verified" if s["verified"] else "not verified: " + "; ".join(s["reasons"]))
            F.append(f"**d_max = {D:g} m, {where}.** IPOPT {s['ipopt_status']}, {_g(s['payload'])} kg "
                     f"({rel:+.2f} % against flexdlcc's {ref:g} kg), {v}; continuous peak tip deflection "
                     f"{_g(s['peak_tip_deflection'])} m.")
        tips = sorted(pay, key=lambda s: s["tip_substeps_per_interval"])
        if len(tips) > 1 and not tips[0]["verified"] and tips[-1]["verified"]:
            F.append(f"At d_max = {D:g} m the polygon at flexdlcc's points lets IPOPT's trajectory bulge past d_max "
                     f"between them ({_g(tips[0]['peak_tip_deflection'])} m); with the polygon at every sub-step the "
                     f"answer verifies and its payload, {_g(tips[-1]['payload'])} kg, is "
                     f"{(tips[-1]['payload'] / FLEXDLCC[D]['payload'] - 1) * 100:.2f} % above flexdlcc's "
                     f"{FLEXDLCC[D]['payload']:g} kg (IPOPT's problem being the stricter one: motor bounds and polygon "
                     f"at every sub-step).")
    return F


def table(a) -> None:
    files = sorted(glob.glob(os.path.join(a.work, "*.json")))
    runs, skipped = [], []
    for p in files:
        try:
            with open(p) as f:
                r = json.load(f)
        except (OSError, ValueError):
            skipped.append(os.path.basename(p))
            continue
        if not isinstance(r, dict) or "ipopt" not in r or os.path.basename(p) != f"{r.get('tag')}.json":
            skipped.append(os.path.basename(p))
            continue
        runs.append(r)
    if not runs:
        sys.exit(f"no run JSON in {a.work}")
    logs = find_logs(a.work)
    rows = sorted((summarise(r, logs) for r in runs), key=_sort_key)
    work_arg = "" if os.path.abspath(a.work) == os.path.abspath(DEFAULT_WORK) else f" --work {a.work}"
    date = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    default_tip = sorted({s["tip_substeps_per_interval"] for s in rows if s["tip_points"] is None})

    L = []
    A = L.append
    A("## Peer check of d_max: CasADi + IPOPT with flexdlcc's tip polygon")
    A("")
    old = sum(1 for r in runs if "date" not in r)
    A(f"Generated by `PYTHONPATH=python .venv/bin/python bench/peer_dmax.py table{work_arg}` on {date} from "
      f"{len(rows)} run files, one IPOPT run each (commands below)"
      + ("" if not old else f"; {'all' if old == len(rows) else old} of them written by the study driver that "
         "`bench/peer_dmax.py run` was ported from (same problem, arguments and output)") + ".")
    A("")
    A("**Setup.** The paper case `flexdlcc.cases.paper_two_link().replace(d_max=D)` (m = 30, rk4, n_sub = 136, "
      "t_f = 1 s), solved by `bench/peer_casadi.solve_ipopt` (direct multiple shooting with state variables at every "
      "rk4 sub-step, exact Hessian, MUMPS, tol 1e-8, constr_viol_tol 1e-9, wall limit "
      + "/".join(sorted({f'{s["max_wall"]:g}' for s in rows})) + " s): motor bounds at every sub-step "
      "(stricter than flexdlcc's LP), final state within 0.5 x the final tolerances, and the tip polygon as "
      "flexdlcc's LP: n_s . d <= d_max cos(pi/8) for the 8 outward normals of the regular octagon inscribed in the "
      "d_max circle, d = tip minus rigid-pose tip, at the grid points and at the interior sub-steps "
      "`tip_substeps(136, tip_substep_points = 16)` of every interval"
      + (f" ({default_tip[0]} sub-steps k = 9, 18, ..., 135)" if default_tip == [15] else "")
      + ", or with `--tip-points 135` at every sub-step. Mode `payload`: maximise m_p; mode `feas`: the "
      "feasibility problem, m_p fixed at 0 and the final-state box relaxed by flexdlcc's four group slacks "
      "(units `SolverOptions.slack_scale`: 1 rad, 1 rad/s, 1e-3 m, 1e-2 m/s), their sum minimised. Starts: "
      "`smooth` (flexdlcc's 'smooth' guess, payload 0), `zero` (zero torques and their rollout), `file:` (an earlier "
      "run's answer). Every answer is judged by flexdlcc's yardstick (discrete rollout; `flexdlcc.verify.verify`). "
      "flexdlcc's own figures (not re-run here): "
      + "; ".join(f"d_max {D:g} m: {v['text']}" for D, v in sorted(FLEXDLCC.items(), reverse=True)) + ". "
      "Runs one at a time with OMP_NUM_THREADS=1 on a shared 2-core machine: the seconds are indicative.")
    A("")
    A("| d_max m | mode | start | polygon sub-steps / interval | IPOPT status | payload kg | iterations | "
      "build + solve s | max constr. viol. | restoration at exit | yardstick final slacks (scaled) | "
      "peak tip deflection m (cont.) | verified | IPOPT final slacks (feas) |")
    A("|---:|---|---|---:|---|---:|---:|---:|---:|---|---|---:|---|---|")
    for s in rows:
        r = s.get("restoration_at_exit")
        A(f"| {s['D']:g} | {s['mode']} | {s['start']} | {s['tip_substeps_per_interval']} | {s['ipopt_status']} | "
          f"{_g(s['payload'])} | {s['iterations']} | {s['build_seconds']:.1f} + {s['solve_seconds']:.1f} | "
          f"{_e(s['max_constraint_violation'])} | "
          + ("n/a" if r is None else f"{'yes' if r else 'no'} ({s['restoration_iterations']} r-iterations)") + " | "
          + "/".join(f"{x:.3g}" for x in s["yardstick_final_slacks_scaled"]) + f" | {_g(s['peak_tip_deflection'])} | "
          + ("yes" if s["verified"] else "no: " + "; ".join(s["reasons"])) + " | "
          + ("/".join(_g(x) for x in s["final_slacks"]) if s.get("final_slacks") else "") + " |")
    A("")
    A("Slacks are joint position / joint velocity / deflection / deflection rate, in units of `slack_scale`; the "
      "yardstick's are the discrete rollout's final errors beyond 0.5 x the tolerances. \"restoration at exit\": the "
      "last iteration of IPOPT's log is a restoration-phase one ('r'), with the number of such iterations.")
    A("")
    A("**Findings** (from the numbers above):")
    A("")
    for t in findings(rows):
        A(f"- {t}")
    A("")
    A("**Commands** (from the repository root; run the `D0.05 ... payload smooth` one first: the `file:` "
      "starts read its `.npz` from the work directory):")
    A("")
    A("```")
    for s in rows:
        A(command(s, work_arg))
    A(f"PYTHONPATH=python .venv/bin/python bench/peer_dmax.py table{work_arg}")
    A("```")
    A("")
    os.makedirs(RESULTS, exist_ok=True)
    md = os.path.join(RESULTS, "peer_dmax.md")
    with open(md, "w") as f:
        f.write("\n".join(L))
    js = os.path.join(RESULTS, "peer_dmax.json")
    with open(js, "w") as f:
        json.dump({"generated": date, "flexdlcc": {f"{D:g}": v for D, v in FLEXDLCC.items()}, "runs": rows},
                  f, indent=1)
    print(f"wrote {md} and {js} ({len(rows)} runs" + (f"; skipped {', '.join(skipped)}" if skipped else "") + ")")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="one IPOPT run")
    r.add_argument("D", type=float, help="d_max [m]")
    r.add_argument("start", help="smooth | zero | file:PATH.npz")
    r.add_argument("mode", choices=("payload", "feas"))
    r.add_argument("--max-wall", type=float, default=DEFAULT_MAX_WALL, help="IPOPT wall limit [s]")
    r.add_argument("--tip-points", type=int, default=None, help="tip polygon sub-step points (default flexdlcc's)")
    r.add_argument("--torque-points", default="all", choices=("all", "flexdlcc"))
    r.add_argument("--work", default=DEFAULT_WORK, help=f"output directory (default {DEFAULT_WORK})")
    t = sub.add_parser("table", help="bench/results/peer_dmax.md and .json from the runs in --work")
    t.add_argument("--work", default=DEFAULT_WORK, help=f"directory of the run outputs (default {DEFAULT_WORK})")
    a = ap.parse_args()
    run(a) if a.cmd == "run" else table(a)


if __name__ == "__main__":
    main()
