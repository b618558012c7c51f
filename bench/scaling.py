#!/usr/bin/env python3
"""Scaling of the default solver with the number of set points m.

    python bench/scaling.py [--budget 60] [--quick]
    python bench/scaling.py --report      # the tables and plot again from scaling.json

Writes bench/results/scaling.md (tables), bench/results/scaling.json (raw numbers) and
bench/scaling.png (log-log plot), then assembles bench/RESULTS.md (bench/make_results.py).
The full run took 38 min on 2 cores; --quick runs m <= 1000 with 30 s budgets.

Every measurement runs in its own process: its peak resident memory (ru_maxrss: interpreter,
numpy, C++ and the LP/QP engines) is that measurement's alone, and a process that outlives
its hard limit (budget + HARD_MARGIN) is killed and reported as such.

1. Per iteration: the paper case (`flexdlcc.cases.paper_two_link().with_set_points(m)`) with
   d_max none and 0.05 m, and the two 3-link x 2-mode arms at m = 1000: the first ITERATIONS
   iterations on the grid itself from the smooth start (mesh [], one C++ thread,
   verification off). Medians over those iterations of their time and of its parts as the
   iteration records time them (QP: the subproblem's engine, a failed QP's LP fallback
   included; projection: the step correction; linearise, rollout, assemble; other: the
   rest), and the share of the iterations' time outside the QP (sums).
2. Complete solves with the defaults (coarse-to-fine mesh, starts, verification) under a
   wall budget: a callback interrupts the solve after the first iteration past it, and the
   result is then the last accepted iterate, verified (status 'interrupted').
3. The rigid counterpart (`flexdlcc.solver.rigid_counterpart`), complete solves, against
   CasADi + IPOPT on the same discrete problem (bench/peer_casadi.py, exact Hessian, MUMPS),
   where CasADi is installed.
4. The two 3-link x 2-mode arms against the paper arm at m = 1000: sub-steps per interval and
   in all, and the eigenvalues of the rigid counterpart's mass matrix at the start; and the
   rigid counterpart of the target's arm (arm3x2) at m = 100 solved by flexdlcc and by IPOPT.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import platform
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
HERE = ROOT / "bench"
RESULTS = HERE / "results"
ITERATIONS = 5
HARD_MARGIN = 180.0  # s past a measurement's budget before its process is killed
ITERATION_BUDGET = 120.0  # s: an iteration measurement's budget (it has no callback: killed past the margin)
FULL_M = [30, 100, 300, 1000, 3000, 10000]
QUICK_M = [30, 100, 300, 1000]


# --------------------------------------------------------------------------- problems

def problem(case: str, m: int, d_max: float | None = None):
    """'paper': the paper case; 'rigid': its rigid counterpart; 'arm3x2': three equal links of
    two modes each (the paper's link scaled to a 2.1 m reach, paper motors, 0.1 kg tip mass),
    every joint moving 0.3 rad in 1 s, rest to rest; 'rigid_arm3x2': its rigid counterpart;
    'example3x2': examples/three_link_two_modes.toml (another three links of two modes each,
    hub inertias, stronger motors, 2 s) without its tip bound."""
    import numpy as np
    import flexdlcc
    if case in ("paper", "rigid"):
        p = flexdlcc.cases.paper_two_link().with_set_points(m)
        if d_max is not None:
            p = p.replace(d_max=d_max)
        return flexdlcc.solver.rigid_counterpart(p) if case == "rigid" else p
    if case == "example3x2":
        from flexdlcc.problem_file import load_problem_file
        p = load_problem_file(str(ROOT / "examples" / "three_link_two_modes.toml")).problem
        return p.with_set_points(m).replace(d_max=d_max)
    if case == "rigid_arm3x2":
        return flexdlcc.solver.rigid_counterpart(problem("arm3x2", m, d_max))
    if case == "arm3x2":
        from flexdlcc.cases import PAPER_E, PAPER_I, PAPER_MU, PAPER_NO_LOAD_SPEED, PAPER_STALL_TORQUE
        n = 3
        link = flexdlcc.Link(2.1 / n, PAPER_MU, PAPER_E * PAPER_I, modes=2)
        arm = flexdlcc.Arm([link] * n, tip_mass=0.1)
        motors = [flexdlcc.Motor(PAPER_STALL_TORQUE, PAPER_NO_LOAD_SPEED)] * n
        q0 = np.r_[0.0, np.full(n - 1, 0.3)]
        return flexdlcc.Problem(arm, motors, start=q0, goal=q0 + 0.3, t_final=1.0, set_points=m, d_max=d_max,
                                name="3-link x 2 modes")
    raise ValueError(f"case must be 'paper', 'rigid', 'arm3x2', 'rigid_arm3x2' or 'example3x2', got {case!r}")


def _peak_mb() -> float:
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


# --------------------------------------------------------------------------- child side

class _Budget:
    """Solver callback: interrupt the solve after the first iteration that ends past `seconds`."""

    def __init__(self, seconds: float) -> None:
        self.deadline = time.perf_counter() + seconds
        self.hit = False

    def __call__(self, record) -> None:
        if time.perf_counter() > self.deadline:
            self.hit = True
            raise KeyboardInterrupt


def child_iterations(spec: dict) -> dict:
    import numpy as np
    import flexdlcc
    p = problem(spec["case"], spec["m"], spec.get("d_max"))
    t0 = time.perf_counter()
    r = flexdlcc.solve(p, max_iterations=spec["iterations"], mesh=[], initial_torque="smooth", verify=False,
                       threads=1, progress=False)
    wall = time.perf_counter() - t0
    totals, prev = [], 0.0
    for h in r.history:
        totals.append(h.seconds - prev)
        prev = h.seconds
    parts = {"qp": [h.lp_seconds for h in r.history], "projection": [h.correction_seconds for h in r.history],
             "linearise": [h.linearise_seconds for h in r.history], "rollout": [h.rollout_seconds for h in r.history],
             "assemble": [h.assemble_seconds for h in r.history]}
    other = [t - sum(v[i] for v in parts.values()) for i, t in enumerate(totals)]
    med = lambda xs: float(np.median(xs)) if xs else math.nan  # noqa: E731
    return {"n_sub": p.n_sub_used, "n_state": p.arm.n_state, "iterations": len(r.history),
            "accepted": sum(h.accepted for h in r.history), "per_iteration": med(totals),
            "qp_iterations": med([h.lp_iterations for h in r.history]),
            **{k: med(v) for k, v in parts.items()}, "other": med(other),
            "non_qp_share": 1.0 - sum(parts["qp"]) / sum(totals) if totals else math.nan,
            "wall": wall, "payload": r.payload_mass, "peak_mb": _peak_mb()}


def per_stage(p, history) -> list[list]:
    """[label, iterations, seconds, payload kg at the stage's last iteration] per stage of the
    solve in the order run: the stage's set points (and 'final' for the problem itself), or
    'rigid' / 'probe' for the initial guesses' runs."""
    from flexdlcc.solver import SolverOptions
    from flexdlcc.solver.stages import plan_stages
    stages = plan_stages(p, SolverOptions())
    out: list[list] = []
    prev = 0.0
    for h in history:
        if h.phase == "main":
            label = f"{p.set_points} (final)"
        elif h.phase.startswith("stage "):
            st = stages[int(h.phase.split()[1].split("/")[0]) - 1]
            label = f"{st.set_points}" + (f" d_max {st.d_max:g}" if st.d_max is not None else "")
        else:
            label = h.phase
        if not out or out[-1][0] != label:
            out.append([label, 0, 0.0, 0.0])
        out[-1][1] += 1
        out[-1][2] += h.seconds - prev if h.seconds >= prev else h.seconds  # (seconds restart with a run)
        out[-1][3] = h.payload_mass
        prev = h.seconds
    return out


def child_solve(spec: dict) -> dict:
    import flexdlcc
    p = problem(spec["case"], spec["m"], spec.get("d_max"))
    cb = _Budget(spec["budget"])
    t0 = time.perf_counter()
    r = flexdlcc.solve(p, progress=False, callback=cb)
    wall = time.perf_counter() - t0
    return {"n_sub": p.n_sub_used, "status": str(r.status), "payload": r.payload_mass, "verified": bool(r.verified),
            "iterations": len(r.history), "wall": wall, "budget_hit": cb.hit, "peak_mb": _peak_mb(),
            "stages": per_stage(p, r.history)}


def child_ipopt(spec: dict) -> dict:
    sys.path.insert(0, str(HERE))
    import peer_casadi  # noqa: E402  (CasADi is an optional bench dependency)
    p = problem(spec["case"], spec["m"], spec.get("d_max"))
    ip = peer_casadi.solve_ipopt(p, max_wall=spec["budget"])
    return {"status": ip["status"], "success": ip["success"], "payload": ip["payload"],
            "iterations": ip["iterations"], "wall": ip["wall_seconds"], "build": ip["build_seconds"],
            "violation": ip["max_constraint_violation"], "peak_mb": _peak_mb()}


def child_arm(spec: dict) -> dict:
    """What sets an arm's cost and difficulty at m set points: its sub-steps (the fastest
    mode's), and the eigenvalues of its rigid counterpart's mass matrix at the start [kg m^2]
    (a small one: a torque direction in which a small torque change moves the joints far)."""
    import numpy as np
    import flexdlcc
    p = problem(spec["case"], spec["m"])
    arm = flexdlcc.solver.rigid_counterpart(p).arm
    z = np.r_[p.start, np.zeros(arm.n_state // 2 - len(p.start))]
    eig = np.linalg.eigvalsh(arm.mass_matrix(z))
    return {"n_sub": p.n_sub_used, "sub_steps": p.n_sub_used * p.set_points, "joints": p.arm.n_links,
            "mass_eigenvalues": eig.tolist(), "condition": float(eig[-1] / eig[0])}


CHILDREN = {"iterations": child_iterations, "solve": child_solve, "ipopt": child_ipopt, "arm": child_arm}


# --------------------------------------------------------------------------- parent side

def measure(kind: str, budget: float, **spec) -> dict:
    """Run one measurement in its own process; killed after budget + HARD_MARGIN s."""
    spec = dict(spec, kind=kind, budget=budget)
    t0 = time.perf_counter()
    try:
        out = subprocess.run([sys.executable, __file__, "--child", json.dumps(spec)], capture_output=True, text=True,
                             timeout=budget + HARD_MARGIN, env=dict(os.environ, OMP_NUM_THREADS="1"))
    except subprocess.TimeoutExpired:
        row = dict(spec, error=f"killed after {budget + HARD_MARGIN:.0f} s")
    else:
        lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
        if out.returncode != 0 or not lines:
            tail = out.stderr.strip().splitlines()[-1:] or ["no output"]
            row = dict(spec, error=f"exit {out.returncode}: {tail[0][:200]}")
        else:
            row = dict(spec, **json.loads(lines[-1]))
    row["process_seconds"] = time.perf_counter() - t0
    print(json.dumps(row), flush=True)
    return row


def _d(d_max) -> str:
    return "none" if d_max is None else f"{d_max:g} m"


def _g(x, fmt=".3g") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def growth(rows: list[dict], key: str = "per_iteration") -> tuple[float, int] | None:
    """The exponent k of key ~ m^k from the smallest m >= 1000 to the largest m measured, and
    that largest m."""
    ok = sorted((r for r in rows if "error" not in r and r["m"] >= 1000), key=lambda r: r["m"])
    if len(ok) < 2 or ok[0][key] <= 0:
        return None
    return math.log(ok[-1][key] / ok[0][key]) / math.log(ok[-1]["m"] / ok[0]["m"]), ok[-1]["m"]


def iteration_table(rows: list[dict]) -> list[str]:
    md = ["| case | m | d_max | n_sub | its (accepted) | s / iteration | QP | QP IPM its | projection | linearise "
          "| rollout | assemble | other | non-QP share | peak MB |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        head = f"| {r['case']} | {r['m']} | {_d(r.get('d_max'))} |"
        if "error" in r:
            md.append(f"{head} - | {r['error']} | | | | | | | | | | |")
            continue
        md.append(f"{head} {r['n_sub']} | {r['iterations']} ({r['accepted']}) | {_g(r['per_iteration'])} | "
                  f"{_g(r['qp'])} | {_g(r.get('qp_iterations'), '.0f')} | {_g(r['projection'])} | "
                  f"{_g(r['linearise'])} | {_g(r['rollout'])} | "
                  f"{_g(r['assemble'])} | {_g(r['other'])} | {r['non_qp_share']:.0%} | {r['peak_mb']:.0f} |")
    return md


def solve_table(rows: list[dict]) -> list[str]:
    md = ["| case | m | d_max | status | payload kg | verified | iterations | wall s | peak MB | per stage: set points "
          "(iterations, s, payload kg) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        head = f"| {r['case']} | {r['m']} | {_d(r.get('d_max'))} |"
        if "error" in r:
            md.append(f"{head} {r['error']} | | | | | | |")
            continue
        status = r["status"] + (f" (budget {r['budget']:.0f} s)" if r["budget_hit"] else "")
        stages = "; ".join(f"{lab}: {n}, {sec:.1f} s, {mp:.4f}" for lab, n, sec, mp in r.get("stages", []))
        md.append(f"{head} {status} | {r['payload']:.6f} | {'yes' if r['verified'] else 'no'} | {r['iterations']} | "
                  f"{r['wall']:.1f} | {r['peak_mb']:.0f} | {stages} |")
    return md


def rigid_table(pairs: list[tuple[dict, dict | None]]) -> list[str]:
    md = ["| m | flexdlcc: payload kg, status | s | IPOPT: payload kg, status | s (build + solve) | IPOPT / flexdlcc |",
          "|---|---|---|---|---|---|"]
    for f, ip in pairs:
        fl = f["error"] if "error" in f else f"{f['payload']:.6f}, {f['status']}"
        fs = "-" if "error" in f else f"{f['wall']:.2f}"
        if ip is None:
            md.append(f"| {f['m']} | {fl} | {fs} | not run (no CasADi) | | |")
            continue
        il = ip["error"] if "error" in ip else f"{ip['payload']:.6f}, {ip['status']}"
        is_ = "-" if "error" in ip else f"{ip['wall']:.2f} ({ip['build']:.2f} + {ip['wall'] - ip['build']:.2f})"
        ratio = "-" if "error" in ip or "error" in f else f"{ip['wall'] / f['wall']:.2f}"
        md.append(f"| {f['m']} | {fl} | {fs} | {il} | {is_} | {ratio} |")
    return md


def arm_table(data: dict) -> list[str]:
    """The arms' sub-steps and mass matrices, and the 3-link arm's rigid counterpart at m = 100
    solved by flexdlcc and by IPOPT."""
    md = ["| case | n_sub | sub-steps | joints | mass matrix eigenvalues at the start, kg m^2 | condition |",
          "|---|---|---|---|---|---|"]
    for r in data["arms"]:
        if "error" in r:
            md.append(f"| {r['case']} | {r['error']} | | | | |")
            continue
        eig = ", ".join(f"{e:.3g}" for e in r["mass_eigenvalues"])
        md.append(f"| {r['case']} | {r['n_sub']} | {r['sub_steps']} | {r['joints']} | {eig} | {r['condition']:.3g} |")
    f, ip = data["rigid_arm3x2"]
    md += ["", "The rigid counterpart of arm3x2 (the target's arm) at m = 100, complete solves (budget as above; "
           "IPOPT as in the rigid table):", "",
           "| solver | payload kg | status | iterations | s |", "|---|---|---|---|---|"]
    md.append(f"| flexdlcc | {f['error']} | | | |" if "error" in f else
              f"| flexdlcc | {f['payload']:.6f} | {f['status']}, verified {f['verified']} | {f['iterations']} | "
              f"{f['wall']:.1f} |")
    if ip is not None:
        md.append(f"| IPOPT | {ip['error']} | | | |" if "error" in ip else
                  f"| IPOPT | {ip['payload']:.6f} | {ip['status']} | {ip['iterations']} | {ip['wall']:.1f} |")
    return md


def plot(rows: list[dict], path: pathlib.Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for d_max, style in ((None, "-"), (0.05, "--")):
        ok = sorted((r for r in rows if r["case"] == "paper" and r.get("d_max") == d_max and "error" not in r),
                    key=lambda r: r["m"])
        if not ok:
            continue
        m = [r["m"] for r in ok]
        # (not the linearisation: its median is 0 where most iterations rejected their step)
        for key, colour in (("per_iteration", "k"), ("qp", "C0"), ("projection", "C1"), ("rollout", "C3")):
            ax.loglog(m, [r[key] for r in ok], style, color=colour, marker="o", ms=3,
                      label=f"{key}, d_max {_d(d_max)}")
    ms = [r["m"] for r in rows if "error" not in r and r["case"] == "paper"]
    if ms:
        lo, hi = min(ms), max(ms)
        ref = [r for r in rows if r["case"] == "paper" and r.get("d_max") is None and "error" not in r and r["m"] == lo]
        if ref:
            base = ref[0]["per_iteration"]
            ax.loglog([lo, hi], [base, base * hi / lo], ":", color="grey", label="~ m")
    ax.set_xlabel("set points m")
    ax.set_ylabel("seconds per iteration (median)")
    ax.set_title("Paper case: an iteration of the default solver and its parts")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def targets(its: list[dict], solves: list[dict], rigid: list[tuple[dict, dict | None]]) -> list[str]:
    out = []
    for d_max in (None, 0.05):
        s = [r for r in solves if r["case"] == "paper" and r["m"] == 10000 and r.get("d_max") == d_max]
        if s:
            r = s[0]
            ok = ("error" not in r and r["status"] == "converged" and r["verified"] and r["wall"] <= 60
                  and r["peak_mb"] <= 2048)
            what = r.get("error") or (f"{r['status']}, verified {r['verified']}, {r['wall']:.0f} s, "
                                      f"{r['peak_mb']:.0f} MB")
            out.append(f"- Paper case at m = 10000, d_max {_d(d_max)}, converged and verified in <= 60 s and "
                       f"<= 2 GiB: {'met' if ok else 'missed'} ({what}).")
    for d_max in (None, 0.05):
        rows = [r for r in its if r["case"] == "paper" and r.get("d_max") == d_max]
        g = growth(rows)
        largest = [r for r in rows if r["m"] == max(r["m"] for r in rows)] if rows else []
        if largest and "error" in largest[0]:  # the target's end point did not finish
            partial = f"; m^{g[0]:.2f} from 1000 to {g[1]}" if g is not None else ""
            out.append(f"- Per-iteration growth from m = 1000 to {largest[0]['m']}, d_max {_d(d_max)}, <= m^1.1: "
                       f"missed (m = {largest[0]['m']}: {largest[0]['error']}{partial}).")
        elif g is not None:
            out.append(f"- Per-iteration growth from m = 1000 to {g[1]}, d_max {_d(d_max)}, "
                       f"<= m^1.1: {'met' if g[0] <= 1.1 else 'missed'} (m^{g[0]:.2f}).")
        big = [r for r in rows if "error" not in r and r["m"] >= 1000]
        if big:
            worst = max(r["non_qp_share"] for r in big)
            out.append(f"- Outside the QP <= 10 % of an iteration at m >= 1000, d_max {_d(d_max)}: "
                       f"{'met' if worst <= 0.10 else 'missed'} (up to {worst:.0%}).")
    for case, what in (("arm3x2", "3-link x 2-mode arm"),
                       ("example3x2", "(not the target's arm) the example's 3-link x 2-mode arm")):
        arm = [r for r in solves if r["case"] == case]
        if arm:
            r = arm[0]
            out.append(f"- {what} at m = 1000 completes: "
                       + (f"missed ({r['error']})" if "error" in r else
                          f"{'met' if not r['budget_hit'] else 'missed'} ({r['status']}, {r['iterations']} "
                          f"iterations, {r['wall']:.0f} s)"))
    for f, ip in rigid:
        if f["m"] == 3000 and ip is not None and "error" not in ip and "error" not in f:
            ratio = ip["wall"] / f["wall"]
            out.append(f"- Rigid counterpart at m = 3000, >= 5x faster than IPOPT at equal payload: "
                       f"{'met' if ratio >= 5 and abs(f['payload'] - ip['payload']) <= 1e-4 else 'missed'} "
                       f"({ratio:.1f}x; {f['payload']:.6f} against {ip['payload']:.6f} kg).")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--budget", type=float, default=60.0, help="wall budget of a complete solve [s]")
    ap.add_argument("--quick", action="store_true", help="m <= 1000 and shorter budgets (a smoke run)")
    ap.add_argument("--report", action="store_true",
                    help="rebuild scaling.md, the plot and RESULTS.md from bench/results/scaling.json, measuring nothing")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child is not None:
        spec = json.loads(a.child)
        print(json.dumps(CHILDREN[spec["kind"]](spec)))
        return
    if a.report:
        report(json.loads((RESULTS / "scaling.json").read_text()))
        return
    ms = QUICK_M if a.quick else FULL_M
    budget = 30.0 if a.quick else a.budget
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    t0 = time.perf_counter()
    its = [measure("iterations", ITERATION_BUDGET, case="paper", m=m, d_max=d, iterations=ITERATIONS)
           for d in (None, 0.05) for m in ms]
    # the 3-link x 2-mode arms: a complete solve only if its iterations finish
    arms3 = [measure("iterations", ITERATION_BUDGET, case=c, m=1000, iterations=ITERATIONS)
             for c in ("arm3x2", "example3x2")]
    its += arms3
    solves = [measure("solve", budget, case="paper", m=m, d_max=d) for d in (None, 0.05) for m in ms]
    solves += [measure("solve", budget, case=r["case"], m=1000) if "error" not in r else
               dict(case=r["case"], m=1000, budget=budget, error="not run: its first iterations did not finish")
               for r in arms3]
    import importlib.util
    have_casadi = importlib.util.find_spec("casadi") is not None
    rigid = []
    for m in ([300, 1000] if a.quick else [300, 1000, 3000]):
        f = measure("solve", budget, case="rigid", m=m)
        ip = measure("ipopt", 300.0, case="rigid", m=m) if have_casadi else None
        rigid.append((f, ip))
    # why the 3-link arm costs what it does: its sub-steps and mass matrix against the paper
    # arm's, and its rigid counterpart solved by both at m = 100
    arms = [measure("arm", 60.0, case=c, m=1000) for c in ("paper", "arm3x2", "example3x2")]
    rigid_arm = (measure("solve", budget, case="rigid_arm3x2", m=100),
                 measure("ipopt", 300.0, case="rigid_arm3x2", m=100) if have_casadi else None)
    command = "bench/scaling.py" + (" --quick" if a.quick else f" --budget {budget:g}")
    data = {"generated": started, "command": command, "minutes": (time.perf_counter() - t0) / 60,
            "budget": budget, "iterations": its, "solves": solves, "rigid": [list(p) for p in rigid],
            "arms": arms, "rigid_arm3x2": list(rigid_arm)}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "scaling.json").write_text(json.dumps(data, indent=1) + "\n")
    report(data)


def report(data: dict) -> None:
    """scaling.md, scaling.png and RESULTS.md from the measurements (scaling.json's content)."""
    its, solves, budget = data["iterations"], data["solves"], data["budget"]
    rigid = [tuple(p) for p in data["rigid"]]
    md = ["## Scaling with the number of set points", "",
          f"Generated by `{data['command']}` on {data['generated']} ({data['minutes']:.0f} min; {os.cpu_count()} cores, "
          f"{platform.machine()}). Each measurement ran in its own process; *peak MB* is its resident high-water mark "
          "(the interpreter and its libraries are about 100 MB of it).", "",
          f"### Per iteration (the first {ITERATIONS} iterations on the grid itself, smooth start, one C++ thread)", "",
          "Medians per column, so the parts need not add up to the total; *QP IPM its*: the interior-point "
          "iterations of an iteration's QP, over every setting and screening round it took; *non-QP share*: 1 - the QP time over the "
          "iterations' time, both summed; *linearise* is about 0 where most of the iterations rejected their step "
          "(a rejected step keeps the linearisation). Each m is another discrete problem and its first iterations take another "
          "path (other active rows, other QPs), so a growth exponent over m is that of these iterations, not of "
          "one iteration repeated on finer grids.", ""]
    md += iteration_table(its)
    for d in (None, 0.05):
        g = growth([r for r in its if r["case"] == "paper" and r.get("d_max") == d])
        if g is not None:
            md.append(f"\nd_max {_d(d)}: from m = 1000 to {g[1]} an iteration grows as m^{g[0]:.2f}.")
    md += ["", f"### Complete solves (defaults; budget {budget:g} s: past it the solve is interrupted and returns "
           "its last accepted iterate, verified)", "",
           "With the default coarse-to-fine mesh (`auto_mesh`: 30, then 300 set points above m = 500, then 3000 "
           "above m = 5000) a solve past its budget may still be on a coarse grid; its result is then that grid's "
           "iterate on the problem's grid.", ""]
    md += solve_table(solves)
    md += ["", "### Rigid counterpart against CasADi + IPOPT (same discrete problem; IPOPT: exact Hessian, MUMPS)", ""]
    md += rigid_table(rigid)
    if "arms" in data:
        md += ["", "### The 3-link x 2-mode arms against the paper arm (m = 1000)", ""] + arm_table(data)
    md += ["", "### Targets", ""] + targets(its, solves, rigid)
    (RESULTS / "scaling.md").write_text("\n".join(md) + "\n")
    plot(its, HERE / "scaling.png")
    subprocess.run([sys.executable, str(HERE / "make_results.py")], check=True)
    print("\n".join(md))


if __name__ == "__main__":
    main()
