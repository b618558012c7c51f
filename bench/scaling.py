"""Scaling of the ILP with the number of set points m and the arm size (issue 5).

Writes bench/results/scaling.md (tables), bench/results/scaling.json (raw numbers) and
bench/scaling.png (log-log plot), then assembles bench/RESULTS.md (bench/make_results.py).

    PYTHONPATH=python python3 bench/scaling.py            # full run (about 15-20 min, 2 cores)
    PYTHONPATH=python python3 bench/scaling.py --quick    # smoke run, small m only (~1-2 min)

Every case runs in its own subprocess (peak memory = VmHWM of that process; C++ and HiGHS
allocations included, which tracemalloc would not see) under a wall-time budget: ILP runs stop
after the first iteration that ends past the budget (a callback interrupts them), HiGHS gets a
time limit, and the parent kills a child that overruns its hard timeout. A budgeted figure is
reported as what it is (e.g. "> 60 s", "3 of 5 iterations").

Measured:
 1. paper arm, m = 30 ... 10000, both LP forms:
    - components at the zero-torque initial iterate, each the median of R repeats: nonlinear
      rollout, linearisation (threads = all cores), condensed recursion, LP assembly, loading the
      LP into HiGHS; LP size;
    - ILP iterations (initial_torque='zero', one stage, verify off): per-iteration time split
      into linearisation / assembly / LP solve / rollout / second-order correction / rest,
      medians over the iterations run;
    - complete solves (defaults, and with a coarse-to-fine mesh), capped;
 2. arms of n = 2..6 links with 1..3 modes per link at m = 300: per-iteration split;
 3. HiGHS options for a cold LP solve at large m;
 4. the issue's targets, met or missed.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results")
GIB = 1024 ** 3
CONDENSED_MEMORY_LIMIT = 4 * GIB


# --------------------------------------------------------------------------- child side

def _vmhwm() -> int:
    """Peak resident set of this process [bytes] (VmHWM), or ru_maxrss."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _median(xs):
    xs = sorted(xs)
    if not xs:
        return float("nan")
    k = len(xs) // 2
    return xs[k] if len(xs) % 2 else 0.5 * (xs[k - 1] + xs[k])


def _paper(m: int):
    import flexdlcc
    return flexdlcc.cases.paper_two_link().with_set_points(m)


def _arm_problem(n: int, modes: int, m: int):
    """n equal flexible links (the paper's link scaled to a 2.1 m reach), `modes` modes each,
    paper motors; rest to rest, every joint moves 0.3 rad in 1 s."""
    import numpy as np
    import flexdlcc
    from flexdlcc.cases import PAPER_E, PAPER_I, PAPER_MU, PAPER_NO_LOAD_SPEED, PAPER_STALL_TORQUE
    L = 2.1 / n
    link = flexdlcc.Link(L, PAPER_MU, PAPER_E * PAPER_I, modes=modes)
    arm = flexdlcc.Arm([link] * n, tip_mass=0.1)
    motors = [flexdlcc.Motor(PAPER_STALL_TORQUE, PAPER_NO_LOAD_SPEED)] * n
    q0 = np.zeros(n)
    q0[1:] = 0.3
    return flexdlcc.Problem(arm, motors, start=q0, goal=q0 + 0.3, t_final=1.0, set_points=m,
                            name=f"{n}-link x {modes} modes")


TIMED_OUT: list[float] = []  # wall time of HiGHS runs stopped by the benchmark's time limit
LP_CLOCK = {"run": 0.0, "pass": 0.0, "runs": 0}  # HiGHS run() and passModel time since the last iteration


def _instrument_lp(seconds: float | None) -> None:
    """Time every HiGHS run and model load of the ILP (main LP, second-order correction,
    infeasibility diagnosis) and, if seconds is given, give every run a time limit
    (benchmark only). A run that hits the limit ends the ILP (status lp_failed) without
    lp.py's interior-point retry; its time is kept in TIMED_OUT (a lower bound on that LP's
    solve time)."""
    import flexdlcc.solver.iteration as iteration
    from flexdlcc.lp import LpSolution, LpSolver

    class Instrumented(LpSolver):
        def __init__(self, method="simplex", time_limit=None):
            super().__init__(method, time_limit=seconds if seconds is not None else time_limit)
            self._timed_out = False

        def _pass(self, *a, **k):
            t0 = time.perf_counter()
            try:
                return super()._pass(*a, **k)
            finally:
                LP_CLOCK["pass"] += time.perf_counter() - t0

        def _run(self):
            if self._timed_out:
                return LpSolution("time limit reached", None, float("nan"), 0.0, 0)
            if seconds is not None:
                # HiGHS's time_limit counts the instance's whole run time, not this run's.
                self._h.setOptionValue("time_limit", self._h.getRunTime() + seconds)
            t0 = time.perf_counter()
            sol = super()._run()
            LP_CLOCK["run"] += time.perf_counter() - t0
            LP_CLOCK["runs"] += 1
            if seconds is not None and sol.status.lower().startswith("time limit"):
                self._timed_out = True
                TIMED_OUT.append(sol.seconds)
            return sol

    iteration.LpSolver = Instrumented


def child_components(m: int, form: str, repeats: int) -> dict:
    """Rollout, linearisation, recursion, assembly and HiGHS load at the zero-torque iterate."""
    import numpy as np
    import flexdlcc.solver
    from flexdlcc import _core
    from flexdlcc.lp import LpSolver
    p = _paper(m)
    opt = flexdlcc.solver.SolverOptions(form=form)
    core = p.arm.core
    T = np.zeros((p.torque_nodes, p.arm.n_links))
    out = {"m": m, "form": form, "n_sub": p.n_sub_used, "w_max": p.w_max, "repeats": repeats}
    times = {k: [] for k in ("rollout", "linearise", "transition", "assemble", "highs_load")}
    s = flexdlcc.solver.subproblem.lp_settings(p, opt)
    s.Delta_T = p.K1.copy()
    s.Delta_m = flexdlcc.solver.scales.payload_scale(p)
    s.Delta_I = s.Delta_m * 4.41
    solver = LpSolver("simplex")
    for _ in range(repeats):
        t0 = time.perf_counter()
        X = _core.rollout(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), p.X_initial, T, 0.0, 0.0)
        t1 = time.perf_counter()
        lin = _core.linearise(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), X, T, 0.0, 0.0, 0)
        t2 = time.perf_counter()
        tr = lin.transition() if form == "condensed" else None
        t3 = time.perf_counter()
        lp = _core.assemble_lp(core, lin, s, tr)
        t4 = time.perf_counter()
        solver._pass(lp)
        t5 = time.perf_counter()
        for k, v in zip(times, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)):
            times[k].append(v)
        out.update(n_col=int(lp.n_col), n_row=int(lp.n_row), nnz=int(len(lp.a_value)),
                   transition_bytes=int(tr.nbytes) if tr is not None else 0)
        del lp, tr, lin
    out.update({k: _median(v) for k, v in times.items()})
    if form == "sparse":
        out.pop("transition")
    return out


def _records(history, clocks=None) -> list[dict]:
    rows, prev = [], 0.0
    for i, h in enumerate(history):
        total = h.seconds - prev
        prev = h.seconds
        parts = dict(linearise=h.linearise_seconds, assemble=h.assemble_seconds, lp=h.lp_seconds,
                     rollout=h.rollout_seconds, correction=h.correction_seconds)
        row = dict(total=total, other=total - sum(parts.values()), lp_iterations=h.lp_iterations,
                   accepted=h.accepted, phase=h.phase, **parts)
        if clocks is not None and i < len(clocks):
            # every HiGHS run() of the iteration (main LP + correction LP) and every model load
            row.update(lp_all=clocks[i]["run"], highs_load=clocks[i]["pass"], lp_runs=clocks[i]["runs"])
        rows.append(row)
    return rows


class _Budget:
    """ILP callback: interrupt the run after the first iteration that ends past the budget."""

    def __init__(self, seconds: float) -> None:
        self.deadline = time.perf_counter() + seconds
        self.hit = False
        self.clocks: list[dict] = []

    def __call__(self, rec) -> None:
        self.clocks.append(dict(LP_CLOCK))
        LP_CLOCK.update({"run": 0.0, "pass": 0.0, "runs": 0})
        if time.perf_counter() > self.deadline:
            self.hit = True
            raise KeyboardInterrupt


def child_iterations(problem, form: str, iterations: int, budget: float, lp_time_limit: float | None,
                     lp_method: str = "simplex") -> dict:
    import flexdlcc
    _instrument_lp(lp_time_limit)
    cb = _Budget(budget)
    t0 = time.perf_counter()
    r = flexdlcc.solve(problem, form=form, max_iterations=iterations, initial_torque="zero", verify=False,
                       tolerance_continuation=(), penalty_continuation=(), mesh=[], progress=False, callback=cb,
                       lp_method=lp_method)
    wall = time.perf_counter() - t0
    rec = _records(r.history, cb.clocks)
    out = {"n_sub": problem.n_sub_used, "w_max": problem.w_max, "n_state": problem.arm.n_state,
           "iterations_asked": iterations, "iterations_run": len(rec), "budget_hit": cb.hit,
           "status": r.status, "message": r.message, "wall": wall, "records": rec, "lp_method": lp_method,
           "lp_timed_out": list(TIMED_OUT)}
    for k in ("total", "linearise", "assemble", "lp", "rollout", "correction", "other", "lp_all", "highs_load"):
        out["median_" + k] = _median([x.get(k, float("nan")) for x in rec])
    return out


def child_full(m: int, mesh, budget: float, lp_time_limit: float | None = None) -> dict:
    import flexdlcc
    _instrument_lp(lp_time_limit)
    p = _paper(m)
    cb = _Budget(budget)
    t0 = time.perf_counter()
    r = flexdlcc.solve(p, mesh=mesh, progress=False, callback=cb)
    wall = time.perf_counter() - t0
    v = r.verification
    from flexdlcc.solver import auto_mesh
    return {"m": m, "mesh": auto_mesh(p) if mesh is None else mesh, "mesh_auto": mesh is None, "n_sub": p.n_sub_used,
            "fine_iterations": sum(h.phase == "main" for h in r.history), "status": r.status, "iterations": r.iterations,
            "payload": r.payload_mass, "wall": wall, "budget": budget, "budget_hit": cb.hit,
            "verified": None if v is None else bool(v.verified),
            "lp_seconds": sum(h.lp_seconds for h in r.history), "message": r.message,
            "lp_timed_out": list(TIMED_OUT)}


def child_lp_options(m: int, time_limit: float, which: list[int] | None = None) -> dict:
    """A cold LP solve (zero-torque iterate, sparse form) with several HiGHS settings."""
    import numpy as np
    import flexdlcc.solver
    from flexdlcc import _core
    from flexdlcc.lp import LpSolver
    p = _paper(m)
    opt = flexdlcc.solver.SolverOptions()
    core = p.arm.core
    T = np.zeros((p.torque_nodes, p.arm.n_links))
    X = _core.rollout(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), p.X_initial, T, 0.0, 0.0)
    lin = _core.linearise(core, _core.DiscreteMap(p.scheme_used, p.n_sub_used, p.interval), X, T, 0.0, 0.0, 0)
    s = flexdlcc.solver.subproblem.lp_settings(p, opt)
    s.Delta_T = p.K1.copy()
    s.Delta_m = flexdlcc.solver.scales.payload_scale(p)
    s.Delta_I = s.Delta_m * 4.41
    lp = _core.assemble_lp(core, lin, s, None)
    configs = [("dual simplex (default)", "simplex", {}),
               ("primal simplex", "simplex", {"simplex_strategy": 4}),
               ("dual simplex, presolve off", "simplex", {"presolve": "off"}),
               ("ipm + crossover", "ipm", {}),
               ("ipm, no crossover", "ipm", {"run_crossover": "off"})]
    rows = []
    for i, (label, method, extra) in enumerate(configs):
        if which is not None and i not in which:
            continue
        sv = LpSolver(method, time_limit=time_limit)
        for k, v in extra.items():
            sv._h.setOptionValue(k, v)
        t0 = time.perf_counter()
        sol = sv.solve(lp)
        rows.append({"label": label, "status": sol.status, "seconds": time.perf_counter() - t0,
                     "objective": sol.objective, "simplex_iterations": sol.simplex_iterations})
    return {"m": m, "n_col": int(lp.n_col), "n_row": int(lp.n_row), "nnz": int(len(lp.a_value)),
            "time_limit": time_limit, "rows": rows}


def child_main(spec: dict) -> None:
    kind = spec["kind"]
    if kind == "components":
        out = child_components(spec["m"], spec["form"], spec["repeats"])
    elif kind == "iterations":
        prob = _paper(spec["m"]) if "m" in spec else _arm_problem(spec["n"], spec["modes"], spec["set_points"])
        out = child_iterations(prob, spec["form"], spec["iterations"], spec["budget"], spec.get("lp_time_limit"),
                               spec.get("lp_method", "simplex"))
    elif kind == "full":
        out = child_full(spec["m"], spec.get("mesh"), spec["budget"], spec.get("lp_time_limit"))
    elif kind == "lp_options":
        out = child_lp_options(spec["m"], spec["time_limit"], spec.get("which"))
    else:
        raise ValueError(kind)
    out["peak_rss"] = _vmhwm()
    out["spec"] = spec
    sys.stdout.write("\n@@RESULT@@" + json.dumps(out) + "\n")


# --------------------------------------------------------------------------- parent side

def run_child(spec: dict, timeout: float) -> dict:
    t0 = time.perf_counter()
    try:
        cp = subprocess.run([sys.executable, os.path.abspath(__file__), "--child", json.dumps(spec)],
                            capture_output=True, text=True, timeout=timeout, env=os.environ.copy())
    except subprocess.TimeoutExpired:
        out = {"spec": spec, "error": f"killed after the hard timeout of {timeout:.0f} s"}
    else:
        tail = cp.stdout.rsplit("@@RESULT@@", 1)
        if cp.returncode == 0 and len(tail) == 2:
            out = json.loads(tail[1])
        else:
            err = (cp.stderr.strip().splitlines() or ["?"])[-1]
            out = {"spec": spec, "error": f"exit code {cp.returncode}: {err}"}
    out["child_wall"] = time.perf_counter() - t0
    print(f"  [{out['child_wall']:6.1f} s] {json.dumps(spec)}" + (f"  ERROR {out['error']}" if "error" in out else ""),
          flush=True)
    return out


def condensed_bytes_estimate(m: int, n: int = 2, n1: int = 4, substep_points: int = 4) -> float:
    """Rough peak memory of the condensed form [bytes]: alpha (2n1 x n j per state column j),
    and the dense LP rows that expand states through alpha (torque-speed rows at both ends of
    each interval and at up to substep_points interior points, final rows): each of n m / 2
    non-zeros on average, held as triplets (16 B) plus CSC (12 B) in C++, a numpy copy (12 B)
    and HiGHS's copy (~24 B)."""
    ns = 2 * n1
    alpha = 8.0 * ns * n * m * m / 2
    state_rows = n * m * (2 + substep_points) + 2 * ns
    nnz = state_rows * n * m / 2
    return alpha + nnz * (16 + 12 + 12 + 24)


ARM_MEMORY_LIMIT = 0.5 * GIB


def linearisation_bytes(p) -> float:
    """Memory of one Linearisation [bytes]: Psi_x, Psi_p, and the interior sub-step states and
    Jacobians it keeps for every one of the n_sub - 1 interior sub-steps of every interval."""
    n, n1, m, k = p.arm.n_links, p.arm.n_coordinates, p.set_points, p.n_sub_used
    ns, npar = 2 * n1, n + 2
    return 8.0 * m * (ns * (ns + npar) + (n1 + n) * (k - 1) * (1 + ns + npar))


def fit_exponent(ms, ts) -> float:
    import numpy as np
    ms, ts = np.log(np.asarray(ms, float)), np.log(np.asarray(ts, float))
    return float(np.polyfit(ms, ts, 1)[0])


def fmt_s(x) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if x >= 100:
        return f"{x:.0f}"
    if x >= 1:
        return f"{x:.2f}"
    if x >= 0.01:
        return f"{x:.3f}"
    return f"{x * 1e3:.2f} ms"


def fmt_mb(b) -> str:
    return "-" if b is None else f"{b / 2 ** 20:.0f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smoke run: small m only")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--no-results", action="store_true", help="do not rebuild bench/RESULTS.md")
    ap.add_argument("--sections", help="re-measure only these comma-separated sections (components, iterations, "
                                        "full, arms, lp_options) and keep the others from bench/results/scaling.json")
    ap.add_argument("--full-m", help="with --sections full: re-measure only the complete solves at these "
                                     "comma-separated m, keeping the other rows")
    ap.add_argument("--report-only", action="store_true",
                    help="no measurements: rebuild scaling.md, the plot and RESULTS.md from bench/results/scaling.json")
    args = ap.parse_args()
    if args.child:
        child_main(json.loads(args.child))
        return
    if args.report_only:
        with open(os.path.join(RESULTS, "scaling.json")) as f:
            data = json.load(f)
        write_outputs(data, args.no_results)
        return

    t_run = time.perf_counter()
    quick = args.quick
    import flexdlcc
    import numpy as np
    ms = [30, 100, 300] if quick else [30, 100, 300, 1000, 3000, 10000]
    repeats = lambda m: 5 if m <= 1000 else 3  # noqa: E731
    sections = set(args.sections.split(",")) if args.sections else None
    want = lambda name: sections is None or name in sections  # noqa: E731
    previous = None
    if sections is not None:
        with open(os.path.join(RESULTS, "scaling.json")) as f:
            previous = json.load(f)
    data: dict = {"quick": quick, "started": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
                  "nproc": os.cpu_count(), "python": platform.python_version(),
                  "flexdlcc": getattr(flexdlcc, "__version__", "?"),
                  "components": [], "iterations": [], "full": [], "arms": [], "lp_options": [], "skipped": []}

    if previous is not None:
        for k, v in previous.items():
            if k in ("components", "iterations", "full", "arms", "lp_options", "skipped"):
                data[k] = [] if want(k) else v
        # keep the skip notes of the sections not re-run
        data["skipped"] = [x for x in previous.get("skipped", [])
                           if not (want("arms") and x["what"].startswith("arm "))
                           and not (want("components") and x["what"].startswith("condensed m"))
                           and not (want("iterations") and x["what"].startswith("condensed ILP"))]
        data["quick"] = previous["quick"]
    if want("components"):
        print("1a. components at the initial iterate", flush=True)
        for form in ("sparse", "condensed"):
            for m in ms:
                if form == "condensed":
                    est = condensed_bytes_estimate(m)
                    if est > CONDENSED_MEMORY_LIMIT:
                        data["skipped"].append({"what": f"condensed m = {m}",
                                                "why": f"estimated {est / GIB:.1f} GiB > 4 GiB"})
                        continue
                r = run_child({"kind": "components", "m": m, "form": form, "repeats": repeats(m) if form == "sparse" else 3},
                              timeout=600)
                if form == "condensed":
                    r["estimated_bytes"] = condensed_bytes_estimate(m)
                data["components"].append(r)

    if want("iterations"):
        print("1b. ILP iterations (zero torque start, one stage)", flush=True)
        # Budgets keep the run near 15 minutes: the cold LPs of the first iterations take
        # minutes at m >= 1000 with the default dual simplex.
        it_cases = []
        for m in ms:
            if m <= 100:
                it_cases.append(({"m": m, "form": "sparse", "iterations": 5, "budget": 60}, 200))
            elif m == 300:
                it_cases.append(({"m": m, "form": "sparse", "iterations": 5, "budget": 30}, 300))
            elif m == 1000:
                it_cases.append(({"m": m, "form": "sparse", "iterations": 2, "budget": 1, "lp_time_limit": 100}, 500))
            else:
                it_cases.append(({"m": m, "form": "sparse", "iterations": 1, "budget": 1, "lp_time_limit": 45}, 300))
        # lp_method='auto' (lp.py): interior point for the cold first LP, dual simplex from the basis after.
        for m in ms:
            if m in (300, 1000, 10000):
                it_cases.append(({"m": m, "form": "sparse", "iterations": 5 if m == 300 else (3 if m == 1000 else 1),
                                  "budget": 30, "lp_method": "auto", "lp_time_limit": 60}, 300))
        for m in ms:
            est = condensed_bytes_estimate(m)
            if est > CONDENSED_MEMORY_LIMIT:
                data["skipped"].append({"what": f"condensed ILP iterations m = {m}", "why": f"estimated {est / GIB:.1f} GiB > 4 GiB"})
                continue
            if m == 30:
                it_cases.append(({"m": m, "form": "condensed", "iterations": 5, "budget": 30}, 300))
            else:
                it_cases.append(({"m": m, "form": "condensed", "iterations": 1, "budget": 1,
                                  "lp_time_limit": 20 if m <= 100 else 30}, 300))
        for spec, timeout in it_cases:
            spec = dict(kind="iterations", **spec)
            data["iterations"].append(run_child(spec, timeout))

    if want("full"):
        print("1c. complete solves (capped)", flush=True)
        # (m, mesh, cap on the solve [s], HiGHS time limit per LP [s])
        # mesh None: the default (auto_mesh: 30 set points first, then x10 grids); []: no coarse grid.
        full_cases = [(30, None, 400, None)]
        if not quick:
            full_cases += [(300, [], 150, 60), (300, None, 400, 60), (1000, None, 500, 60), (10000, None, 900, 120)]
        if args.full_m:
            only = {int(x) for x in args.full_m.split(",")}
            full_cases = [c for c in full_cases if c[0] in only]
            data["full"] = [r for r in (previous or {}).get("full", []) if r["spec"]["m"] not in only]
        for m, mesh, budget, limit in full_cases:
            data["full"].append(run_child({"kind": "full", "m": m, "mesh": mesh, "budget": budget, "lp_time_limit": limit},
                                          timeout=budget + 2 * (limit or 60) + 120))
        data["full"].sort(key=lambda r: r["spec"]["m"])

    if want("arms"):
        print("2. arm size at m = 300", flush=True)
        arm_cases = [(2, 1), (2, 3), (4, 1)] if quick else [(2, 1), (2, 2), (2, 3), (3, 1), (3, 2), (3, 3), (4, 1), (4, 2),
                                                             (5, 1), (6, 1), (6, 2), (6, 3)]
        m_arm = 100 if quick else 300
        for n, modes in arm_cases:
            p = _arm_problem(n, modes, m_arm)
            est = linearisation_bytes(p)
            if est > ARM_MEMORY_LIMIT:
                data["skipped"].append({"what": f"arm {n} links x {modes} modes (n_sub = {p.n_sub_used})",
                                        "why": f"its linearisation stores every sub-step's Jacobians: estimated {est / GIB:.1f} GiB > "
                                               f"{ARM_MEMORY_LIMIT / GIB:.1f} GiB"})
                data["arms"].append({"spec": {"n": n, "modes": modes, "set_points": m_arm}, "error": f"skipped: estimated {est / GIB:.1f} GiB",
                                     "n_sub": p.n_sub_used, "n_state": p.arm.n_state})
                continue
            data["arms"].append(run_child({"kind": "iterations", "n": n, "modes": modes, "set_points": m_arm,
                                           "form": "sparse", "iterations": 3, "budget": 10, "lp_time_limit": 45,
                                           "lp_method": "auto"}, timeout=300))

    if want("lp_options"):
        print("3. HiGHS options, cold LP", flush=True)
        for m in ([300] if quick else [300, 1000, 10000]):
            data["lp_options"].append(run_child({"kind": "lp_options", "m": m, "time_limit": {300: 20, 1000: 30}.get(m, 300),
                                                 "which": {300: None, 1000: [0, 1, 3, 4]}.get(m, [3])}, timeout=900))

    data["run_seconds"] = time.perf_counter() - t_run + (previous["run_seconds"] if previous else 0.0)
    if previous:
        data["reruns"] = previous.get("reruns", []) + [{"sections": sorted(sections), "at": data["started"],
                                                         "seconds": time.perf_counter() - t_run}]
        data["started"] = previous["started"]
    os.makedirs(RESULTS, exist_ok=True)
    with open(os.path.join(RESULTS, "scaling.json"), "w") as f:
        json.dump(data, f, indent=1)
    write_outputs(data, args.no_results)


def write_outputs(data: dict, no_results: bool = False) -> None:
    md = report(data)
    with open(os.path.join(RESULTS, "scaling.md"), "w") as f:
        f.write(md)
    plot(data, os.path.join(HERE, "scaling.png"))
    print(md)
    print(f"scaling.py: measurements took {data['run_seconds']:.0f} s", flush=True)
    if not no_results:
        sys.path.insert(0, HERE)
        import make_results
        make_results.main()


# --------------------------------------------------------------------------- report

def _ok(x) -> bool:
    return isinstance(x, dict) and "error" not in x


def _iter_rows(data, form, method="simplex"):
    return [r for r in data["iterations"] if _ok(r) and r["spec"].get("form") == form and "m" in r["spec"]
            and r["spec"].get("lp_method", "simplex") == method and r["iterations_run"] > 0]


def report(data: dict) -> str:
    L = []
    A = L.append
    A("## Scaling with the number of set points and the arm size")
    A("")
    A(f"Generated by `bench/scaling.py{' --quick' if data['quick'] else ''}` on {data['started']} "
      f"({data['nproc']} cores, shared with other jobs: timings are noisy); measurements took {data['run_seconds'] / 60:.1f} min"
      + "".join(f" (sections {', '.join(x['sections'])} re-measured at {x['at']}, {x['seconds'] / 60:.1f} min of that)"
                for x in data.get("reruns", [])) + ". "
      "Paper arm (`flexdlcc.cases.paper_two_link()`, d_max = none) with `with_set_points(m)`; default rk4 scheme, "
      "n_sub chosen from the highest natural frequency. Each case ran in its own process; peak memory is its VmHWM "
      "(resident high-water mark, includes the interpreter, numpy and HiGHS, about 60-80 MB at rest). Times in s "
      "unless marked ms.")
    A("")
    A("### 1a. Components at the zero-torque initial iterate (median of R repeats)")
    A("")
    A("Linearisation with threads = all cores. *HiGHS load*: `passModel` of the assembled LP (in lp.py, before the "
      "solve).")
    A("")
    A("| form | m | n_sub | R | rollout | linearise | recursion | assemble | HiGHS load | LP cols | LP rows | LP nnz | peak MB |")
    A("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in data["components"]:
        if not _ok(r):
            A(f"| {r['spec']['form']} | {r['spec']['m']} | - | - | {r['error']} | | | | | | | | |")
            continue
        A(f"| {r['form']} | {r['m']} | {r['n_sub']} | {r['repeats']} | {fmt_s(r['rollout'])} | {fmt_s(r['linearise'])} | "
          f"{fmt_s(r.get('transition'))} | {fmt_s(r['assemble'])} | {fmt_s(r['highs_load'])} | {r['n_col']} | {r['n_row']} | "
          f"{r['nnz']} | {fmt_mb(r['peak_rss'])} |")
    cond = [r for r in data["components"] if _ok(r) and r["form"] == "condensed"]
    if cond:
        A("")
        A("Condensed form memory: estimate used to skip cases (alpha + dense LP rows, see "
          "`condensed_bytes_estimate`) against the measured peak: "
          + "; ".join(f"m = {r['m']}: estimated {r['estimated_bytes'] / 2 ** 20:.0f} MB, measured {fmt_mb(r['peak_rss'])} MB "
                      f"(alpha {r['transition_bytes'] / 2 ** 20:.0f} MB)" for r in cond) + ".")
    if data["skipped"]:
        A("")
        A("Skipped: " + "; ".join(f"{s['what']} ({s['why']})" for s in data["skipped"]) + ".")
    A("")
    A("### 1b. ILP iterations: per-iteration time split (medians over the iterations run)")
    A("")
    A("`flexdlcc.solve(problem, form, max_iterations=k, initial_torque='zero', verify=False, "
      "tolerance_continuation=(), penalty_continuation=(), mesh=[])`: one stage on the grid itself, the first k iterations from zero torque (their LPs are the "
      "hardest: the first is a cold solve, later ones warm-start from the previous basis). *LP* is HiGHS `run()`; "
      "*correction* is the second-order correction (a second LP assembly + solve + rollout, only on poor steps); "
      "*rest* is the remainder of the iteration (loading the LP into HiGHS, reading the solution, bookkeeping). "
      "Budgeted rows stop after the first iteration that ends past the budget, and give HiGHS a time limit. "
      "LP method *auto* is the default: the cold first LP by the interior point method with crossover, the later "
      "ones by the dual simplex with Devex pricing from the basis; *simplex* is the dual simplex throughout "
      "(warm-started from the previous basis).")
    A("")
    A("| form | LP method | m | n_sub | iterations | total / it. | linearise | assemble | LP solve | rollout | correction | rest | all HiGHS runs | non-LP share | simplex its (median) | peak MB | note |")
    A("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in data["iterations"]:
        sp = r["spec"]
        if "m" not in sp:
            continue
        if not _ok(r) or r["iterations_run"] == 0:
            if _ok(r) and r.get("lp_timed_out"):
                note = (f"no iteration completed: the first LP solve hit the HiGHS time limit ({sp['lp_time_limit']} s) "
                        f"after {r['lp_timed_out'][0]:.0f} s")
                lp_col = f"> {r['lp_timed_out'][0]:.0f}"
            else:
                note = r.get("error") or f"no iteration completed: {r.get('status')} ({r.get('message', '')[:90]})"
                lp_col = ""
            A(f"| {sp['form']} | {sp.get('lp_method', 'simplex')} | {sp['m']} | {r.get('n_sub', '-')} | 0 of {sp['iterations']} | "
              f"{'> ' + lp_col[2:] if lp_col else ''} | | | {lp_col} | | | | {lp_col} | | | {fmt_mb(r.get('peak_rss'))} | {note} |")
            continue
        share = _non_lp_share(r)
        its = _median([x["lp_iterations"] for x in r["records"]])
        note = []
        if r["budget_hit"]:
            note.append(f"budget {sp['budget']} s")
        if r["status"] not in ("max_iterations", "converged", "interrupted"):
            note.append(r["status"])
        if sp.get("lp_time_limit"):
            note.append(f"HiGHS limit {sp['lp_time_limit']} s" + (" (hit once: that LP was abandoned)" if r.get("lp_timed_out") else ""))
        A(f"| {sp['form']} | {r['lp_method']} | {sp['m']} | {r['n_sub']} | {r['iterations_run']} of {sp['iterations']} | "
          f"{fmt_s(r['median_total'])} | {fmt_s(r['median_linearise'])} | {fmt_s(r['median_assemble'])} | "
          f"{fmt_s(r['median_lp'])} | {fmt_s(r['median_rollout'])} | {fmt_s(r['median_correction'])} | "
          f"{fmt_s(r['median_other'])} | {fmt_s(r['median_lp_all'])} | {100 * share:.1f}% | {its:.0f} | {fmt_mb(r['peak_rss'])} | {', '.join(note)} |")
    A("")
    A("*all HiGHS runs*: HiGHS `run()` time of the iteration, main LP plus the correction's LP (timed by wrapping "
      "lp.py's solver in the benchmark). *non-LP share* = 1 - all HiGHS runs / total, ratio of sums over the "
      "iterations run: everything else, the correction's assembly and rollout and the loading of the LPs into HiGHS "
      "included.")
    A("")
    A("### 1c. Complete solves of the paper case (sparse form, defaults, capped)")
    A("")
    A("`flexdlcc.solve(paper_two_link().with_set_points(m), mesh=...)` with default options (smooth start, penalty "
      "continuation rho 0.1, 1, tolerance continuation x100, x10, verification). *mesh*: the coarse grids solved "
      "first; *auto* is the default `mesh=None` (`flexdlcc.solver.auto_mesh`: the continuation stages on 30 set points, "
      "then x10 grids below m/2), *none* is `mesh=[]`. *fine its*: iterations on the grid m itself. A callback stops the solve after the first iteration past the cap; "
      "rows with a HiGHS time limit end (lp_failed) when one LP exceeds it. *LP s*: HiGHS time of the iterations "
      "recorded.")
    A("")
    A("| m | mesh | n_sub | status | iterations | fine its | wall s | LP s | payload kg | verified | peak MB | note |")
    A("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in data["full"]:
        sp = r["spec"]
        if not _ok(r):
            A(f"| {sp['m']} | {_mesh_label(sp.get('mesh'), sp.get('mesh') is None)} | - | {r['error']} | | | | | | | | |")
            continue
        status = r["status"] + (f" (cap {r['budget']:.0f} s)" if r["budget_hit"] else "")
        A(f"| {r['m']} | {_mesh_label(r['mesh'], r.get('mesh_auto'))} | {r['n_sub']} | {status} | {r['iterations']} | "
          f"{r.get('fine_iterations', '-')} | {r['wall']:.1f} | "
          f"{r['lp_seconds']:.1f} | {r['payload']:.4g} | {r['verified']} | {fmt_mb(r['peak_rss'])} | "
          + (f"an LP hit the HiGHS time limit ({sp.get('lp_time_limit')} s) after {r['lp_timed_out'][0]:.0f} s; " if r.get("lp_timed_out") else "")
          + (f"{r['message'][:120]}" if r["status"] != "converged" else "") + " |")
    A("")
    A("### 2. Arm size (m = %d, sparse form, lp_method='auto', first 3 iterations from zero torque, 10 s budget, HiGHS limit 45 s)" % (
        data["arms"][0]["spec"]["set_points"] if data["arms"] else 300))
    A("")
    A("n equal links of the paper's cross-section, total reach 2.1 m, paper motors, tip mass 0.1 kg; rest to rest, "
      "every joint moves 0.3 rad in 1 s. n_sub grows with the highest natural frequency (more modes, shorter links).")
    A("")
    A("| links | modes/link | state dim | n_sub | iterations | total / it. | linearise | assemble | LP solve | rollout | correction | rest | peak MB | note |")
    A("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in data["arms"]:
        sp = r["spec"]
        if not _ok(r) or r["iterations_run"] == 0:
            if r.get("error"):
                note = r["error"]
            elif r.get("lp_timed_out"):
                note = (f"no iteration completed: the first LP hit the HiGHS time limit ({sp.get('lp_time_limit')} s) "
                        f"after {r['lp_timed_out'][0]:.0f} s")
            else:
                note = f"no iteration completed: {r.get('status')} ({r.get('message', '')[:90]})"
            A(f"| {sp['n']} | {sp['modes']} | {r.get('n_state', '-')} | {r.get('n_sub', '-')} | 0 | | | | | | | | "
              f"{fmt_mb(r.get('peak_rss'))} | {note} |")
            continue
        note = f"budget {sp['budget']} s" if r["budget_hit"] else ""
        if r["status"] not in ("max_iterations", "converged", "interrupted"):
            note += (", " if note else "") + r["status"]
        A(f"| {sp['n']} | {sp['modes']} | {r['n_state']} | {r['n_sub']} | {r['iterations_run']} of {sp['iterations']} | "
          f"{fmt_s(r['median_total'])} | {fmt_s(r['median_linearise'])} | {fmt_s(r['median_assemble'])} | "
          f"{fmt_s(r['median_lp'])} | {fmt_s(r['median_rollout'])} | {fmt_s(r['median_correction'])} | "
          f"{fmt_s(r['median_other'])} | {fmt_mb(r['peak_rss'])} | {note} |")
    A("")
    A("### 3. HiGHS settings for one cold LP (zero-torque iterate, sparse form)")
    A("")
    for r in data["lp_options"]:
        if not _ok(r):
            A(f"m = {r['spec']['m']}: {r['error']}")
            continue
        A(f"m = {r['m']} ({r['n_col']} columns, {r['n_row']} rows, {r['nnz']} non-zeros), HiGHS time limit {r['time_limit']} s:")
        A("")
        A("| setting | status | wall s | objective | simplex its |")
        A("|---|---|---|---|---|")
        for x in r["rows"]:
            A(f"| {x['label']} | {x['status']} | {x['seconds']:.2f} | {x['objective']:.10g} | {x['simplex_iterations']} |")
        A("")
    A("### 4. Targets of the issue")
    A("")
    for line in targets(data):
        A("- " + line)
    A("")
    return "\n".join(L) + "\n"


def _mesh_label(mesh, auto) -> str:
    """'auto [30, 300]', '[30]' or 'none'."""
    if auto:
        return "auto" + (f" {list(mesh)}" if mesh else "")
    return str(list(mesh)) if mesh else "none"


def _non_lp_share(r) -> float:
    """Share of the iteration time outside HiGHS run() (main and correction LPs), over all
    iterations run (ratio of sums)."""
    rec = r["records"]
    total = sum(x["total"] for x in rec)
    lp = sum(x.get("lp_all", x["lp"]) for x in rec)
    return (total - lp) / total if total > 0 else float("nan")


def targets(data: dict) -> list[str]:
    out = []
    # (a) non-LP share at m >= 1000, sparse
    rows = [r for r in _iter_rows(data, "sparse") + _iter_rows(data, "sparse", "auto") if r["spec"]["m"] >= 1000]
    if rows:
        parts = []
        ok = True
        for r in rows:
            share = _non_lp_share(r)
            ok &= share < 0.10
            parts.append(f"m = {r['spec']['m']} ({r['lp_method']}, {r['iterations_run']} iterations): "
                         f"{100 * share:.1f}% of the iteration time outside HiGHS run() "
                         f"(median iteration {fmt_s(r['median_total'])} s, of which linearise {fmt_s(r['median_linearise'])}, "
                         f"assemble {fmt_s(r['median_assemble'])}, rollout {fmt_s(r['median_rollout'])}, "
                         f"HiGHS load {fmt_s(r['median_highs_load'])})")
        out.append(f"(a) everything but the LP solve < 10% of the iteration time at m >= 1000 (sparse): "
                   f"**{'met' if ok else 'missed'}** — " + "; ".join(parts) + ".")
    else:
        out.append("(a) not measured (no sparse ILP iteration completed at m >= 1000).")
    # (b) exponent of per-iteration time, m = 1000..10000
    for method in ("simplex", "auto"):
        runs = [r for r in data["iterations"] if _ok(r) and r["spec"].get("form") == "sparse" and "m" in r["spec"]
                and r["spec"].get("lp_method", "simplex") == method and 1000 <= r["spec"]["m"] <= 10000]
        done = {r["spec"]["m"]: r for r in runs if r["iterations_run"] > 0}
        lower = {r["spec"]["m"]: r["lp_timed_out"][0] for r in runs if r["iterations_run"] == 0 and r.get("lp_timed_out")}
        if 1000 in done and 10000 in done:
            pts = sorted(done)
            e = fit_exponent(pts, [done[m]["median_total"] for m in pts])
            out.append(f"(b) per-iteration time grows no faster than m^1.2 from m = 1000 to 10000 (LP {method}): "
                       f"**{'met' if e <= 1.2 else 'missed'}** — fitted exponent {e:.2f} over m = {pts} "
                       f"({', '.join(fmt_s(done[m]['median_total']) for m in pts)} s per iteration).")
        elif 1000 in done and 10000 in lower:
            t1, t10 = done[1000]["median_total"], lower[10000]
            e = math.log(t10 / t1) / math.log(10)
            out.append(f"(b) per-iteration time grows no faster than m^1.2 from m = 1000 to 10000 (LP {method}): "
                       f"**{'missed' if e > 1.2 else 'not decided by the iteration runs'}** — {fmt_s(t1)} s per iteration at "
                       f"m = 1000 (median of {done[1000]['iterations_run']}), while the first LP alone at m = 10000 ran "
                       f"{t10:.0f} s without finishing (HiGHS time limit), so the exponent is > {e:.2f} (a bound too weak "
                       f"to decide).")
        else:
            out.append(f"(b) with LP {method}: not measured (ILP iterations completed at m = {sorted(done) or 'none'}).")
    cold = {}
    for r in data["lp_options"]:
        if _ok(r):
            for x in r["rows"]:
                if x["label"] == "ipm + crossover":
                    cold[r["m"]] = x
    if 1000 in cold and 10000 in cold:
        a, b = cold[1000], cold[10000]
        if b["status"] == "optimal":
            e = math.log(b["seconds"] / a["seconds"]) / math.log(10)
            out.append(f"(b'') the cold LP of the first iteration alone (ipm + crossover, the fastest setting of section 3): "
                       f"{a['seconds']:.1f} s at m = 1000, {b['seconds']:.0f} s at m = 10000, i.e. m^{e:.2f}: "
                       + ("the LP solve by itself grows faster than m^1.2, so (b) is **missed** for the first iterations."
                          if e > 1.2 else "within m^1.2."))
        else:
            e = math.log(b["seconds"] / a["seconds"]) / math.log(10)
            out.append(f"(b'') the cold LP of the first iteration alone (ipm + crossover): {a['seconds']:.1f} s at m = 1000, "
                       f"not solved within {b['seconds']:.0f} s at m = 10000 ({b['status']}): exponent > {e:.2f}"
                       + (", so (b) is **missed** for the first iterations." if e > 1.2 else "."))
    comp = {r["m"]: r for r in data["components"] if _ok(r) and r["form"] == "sparse"}
    if 1000 in comp and 10000 in comp:
        f = lambda r: r["rollout"] + r["linearise"] + r["assemble"] + r["highs_load"]  # noqa: E731
        e_nl = math.log(f(comp[10000]) / f(comp[1000])) / math.log(10)
        out.append(f"(b') the non-LP work of an iteration alone (1a: rollout + linearise + assemble + HiGHS load, "
                   f"{fmt_s(f(comp[1000]))} s at m = 1000, {fmt_s(f(comp[10000]))} s at m = 10000) grows as m^{e_nl:.2f} "
                   f"(n_sub falls from {comp[1000]['n_sub']} to {comp[10000]['n_sub']} as m grows, so the sub-step count is "
                   f"{comp[1000]['n_sub'] * 1000} vs {comp[10000]['n_sub'] * 10000}).")
    # (c) complete solve at m = 10000 in < 2 min
    rows = [r for r in data["full"] if r["spec"]["m"] == 10000]
    if rows:
        parts, ok = [], False
        for r in rows:
            if not _ok(r):
                parts.append(f"mesh {_mesh_label(r['spec'].get('mesh'), r['spec'].get('mesh') is None)}: {r['error']} "
                             f"(process wall {r['child_wall']:.0f} s)")
        rows = [r for r in rows if _ok(r)]
        for r in rows:
            done = not r["budget_hit"] and r["status"] in ("converged", "not_verified", "max_iterations", "trust_region_collapsed")
            good = done and r["wall"] < 120 and r["status"] in ("converged",)
            ok |= good
            parts.append(f"mesh {_mesh_label(r['mesh'], r.get('mesh_auto'))}: {r['status']}, {r['payload']:.4g} kg "
                         f"{'verified' if r['verified'] else 'not verified'}, after {r['iterations']} iterations, {r['wall']:.0f} s"
                         + (" (stopped at the cap)" if r["budget_hit"] else "")
                         + (f", an LP hit the HiGHS limit after {r['lp_timed_out'][0]:.0f} s" if r.get("lp_timed_out") else ""))
        out.append(f"(c) complete paper-case solve at m = 10000 in < 2 min: **{'met' if ok else 'missed'}** — " + "; ".join(parts) + ".")
    else:
        err = [r.get("error") for r in data["full"] if r["spec"]["m"] == 10000]
        out.append("(c) not measured" + (f" ({err[0]})" if err else " (quick run)") + ".")
    return out


def plot(data: dict, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    ax = axes[0]
    comp = [r for r in data["components"] if _ok(r)]
    for form, ls in (("sparse", "-"), ("condensed", "--")):
        rs = [r for r in comp if r["form"] == form]
        if not rs:
            continue
        m = [r["m"] for r in rs]
        for key, c in (("rollout", "C0"), ("linearise", "C1"), ("assemble", "C2"), ("highs_load", "C3"), ("transition", "C4")):
            if key in rs[0]:
                ax.loglog(m, [max(r[key], 1e-6) for r in rs], ls, color=c, marker="o", ms=3, label=f"{key} ({form})")
    ax.set_xlabel("set points m")
    ax.set_ylabel("seconds")
    ax.set_title("components at the initial iterate")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax = axes[1]
    for form, method, mk in (("sparse", "simplex", "o"), ("sparse", "auto", "s"), ("condensed", "simplex", "^")):
        rs = _iter_rows(data, form, method)
        if not rs:
            continue
        m = [r["spec"]["m"] for r in rs]
        lp = [_median([x.get("lp_all", x["lp"]) for x in r["records"]]) for r in rs]
        non = [_median([x["total"] - x.get("lp_all", x["lp"]) for x in r["records"]]) for r in rs]
        ax.loglog(m, [r["median_total"] for r in rs], "-", color="C0", marker=mk, label=f"iteration total ({form}, {method})")
        ax.loglog(m, [max(v, 1e-6) for v in lp], ":", color="C3", marker=mk, label=f"HiGHS runs ({form}, {method})")
        ax.loglog(m, [max(v, 1e-6) for v in non], "--", color="C2", marker=mk, label=f"everything else ({form}, {method})")
    import numpy as np
    ms = np.array([1000, 10000])
    ref = [r for r in _iter_rows(data, "sparse") if r["spec"]["m"] == 1000]
    if ref:
        t0 = ref[0]["median_total"]
        ax.loglog(ms, t0 * (ms / 1000.0) ** 1.2, "k-", lw=0.8, alpha=0.5, label="m^1.2 from m = 1000")
    ax.set_xlabel("set points m")
    ax.set_ylabel("seconds per ILP iteration (median)")
    ax.set_title("ILP iterations, paper arm")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
