"""Benchmark of the flexdlcc dynamics core against a pure-numpy reference.

Run:  cd /work/main && PYTHONPATH=python python3 bench/bench_dynamics.py [--quick]

Arms: (i) the paper's two-link arm (n1 = 4), (ii) a light 6-link arm, 3 modes per link (n1 = 24).
Timed: f = X' single calls through pybind11 and batched (state_derivative_batch over 10,000
states), f + exact AutoDiff Jacobians (batched), the discrete-map linearisation core.linearise
per interval (rk4 n_sub = 1 and trapezoid, m = 1000, threads = 1 and 2), and the numpy
reference f and its central-difference Jacobian. Median of >= 5 repeats (time.perf_counter).
Before timing, the numpy f is checked against arm.state_derivative (asserted) and the numpy
FD Jacobian against the exact one (reported). Writes bench/RESULTS_dynamics.md.
"""
from __future__ import annotations

import os

# Tiny matrices: keep numpy's BLAS single-threaded. OpenBLAS worker threads otherwise spin
# after every numpy call and steal one of the two cores from the C++ threads=2 runs.
for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import flexdlcc
from flexdlcc import _core
from flexdlcc import Arm, Link

sys.path.insert(0, str(Path(__file__).resolve().parent))
from numpy_reference import NumpyArm  # noqa: E402

HERE = Path(__file__).resolve().parent
PAYLOAD_MASS = 0.5      # kg
PAYLOAD_INERTIA = 1e-3  # kg m^2 (> FD step, so central differences in I_p stay at I_p >= 0)
OMEGA = 1e-3            # s, interval of the linearised maps (t_f = 1 s over m = 1000)
M_INTERVALS = 1000
K_BATCH = 10_000
F_TOL = 1e-9            # assert: max |f_np - f_cpp| / max |f_cpp| per state


def six_link_arm() -> Arm:
    """A light 6-link arm: L = 0.5 m, mu = 0.5 kg/m, EI = 50 N m^2, 3 modes per link,
    small hubs (0.1 kg, 1e-4 kg m^2), 1 % modal damping, tip mass 0.2 kg, no gravity."""
    link = Link(0.5, 0.5, 50.0, modes=3, hub_mass=0.1, hub_inertia=1e-4, damping_ratio=0.01)
    return Arm([link] * 6, tip_mass=0.2)


def random_states(arm: Arm, K: int, rng, scale: float = 1.0):
    """K random states with small deflections and torques (rows of X (K, 2n1), tau (K, n)).

    Joint angles uniform in [-pi, pi]; joint rates N(0, 1 rad/s); modal tip deflections
    N(0, 1 mm) and rates N(0, 1 cm/s) for the first mode, scaled by omega_1/omega_k for the
    higher ones (quasi-static amplitudes); torques N(0, 0.2 N m). `scale` multiplies every
    deflection, rate and torque (not the angles)."""
    n, n1 = arm.n_links, arm.n_coordinates
    X = np.zeros((K, 2 * n1))
    X[:, :n] = rng.uniform(-np.pi, np.pi, (K, n))
    X[:, n1:n1 + n] = scale * rng.normal(0.0, 1.0, (K, n))
    for i in range(n):
        c = arm.link_constants(i)
        f, N = int(c["first_mode"]), arm.links[i].modes
        if N == 0:
            continue
        w = np.asarray(c["omega"]).reshape(N)
        amp = w[0] / w
        X[:, f:f + N] = scale * rng.normal(0.0, 1e-3, (K, N)) * amp
        X[:, n1 + f:n1 + f + N] = scale * rng.normal(0.0, 1e-2, (K, N)) * amp
    tau = scale * rng.normal(0.0, 0.2, (K, n))
    return X, tau


class Timing(float):
    """Median wall time per call [s] (the float value); .best: fastest repeat; .cpu: median
    process CPU time per call (all threads), which other load on the machine inflates less."""

    def __new__(cls, median: float, best: float, cpu: float):
        obj = super().__new__(cls, median)
        obj.best, obj.cpu = best, cpu
        return obj

    def __truediv__(self, k):
        return Timing(float(self) / k, self.best / k, self.cpu / k)


def median_time(fn, repeats: int, number: int) -> Timing:
    """Median (and best, and CPU) over `repeats` of the time per call of fn() (`number` calls
    per repeat)."""
    fn()  # warm-up
    ts, cs = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        for _ in range(number):
            fn()
        ts.append((time.perf_counter() - t0) / number)
        cs.append((time.process_time() - c0) / number)
    return Timing(statistics.median(ts), min(ts), statistics.median(cs))


def trapezoid_newton_iterations(arm, X, tau, h):
    """Newton iterations of one trapezoid sub-step, replicating discretisation.cpp (Euler
    predictor, exact Jacobian, stop when |dY|_inf <= 1e-12 (1 + |Y|_inf)); None if > 50."""
    n1 = arm.n_coordinates
    f1 = arm.state_derivative(X[0], tau[0], PAYLOAD_MASS, PAYLOAD_INERTIA)
    Yn = X[0] + h * f1
    I = np.eye(2 * n1)
    for it in range(1, 51):
        J = arm.state_derivative_jacobians(Yn, tau[1], PAYLOAD_MASS, PAYLOAD_INERTIA)
        G = Yn - X[0] - 0.5 * h * (f1 + J.f)
        dY = np.linalg.solve(I - 0.5 * h * J.fX, G)
        Yn = Yn - dY
        if np.abs(dY).max() <= 1e-12 * (1 + np.abs(Yn).max()):
            return it
    return None


def bench_arm(name: str, arm: Arm, rng, repeats: int, quick: bool) -> dict:
    n, n1, ns = arm.n_links, arm.n_coordinates, arm.n_state
    core = arm.core
    ref = NumpyArm(arm)
    mp, Ip = PAYLOAD_MASS, PAYLOAD_INERTIA
    X, tau = random_states(arm, K_BATCH, rng)
    out = {"name": name, "n": n, "n1": n1, "rows": {}}
    rows = out["rows"]
    wmax = arm.max_natural_frequency(np.zeros(n1), mp, Ip)
    out["wmax"] = wmax
    print(f"\n== {name}: n = {n}, n1 = {n1}, 2n1 = {ns}; w_max (z = 0, free joints) = {wmax:.0f} rad/s, "
          f"h w_max at Omega = {OMEGA:g} s: {OMEGA * wmax:.2f}")

    # ---- correctness: numpy f vs C++ f; numpy FD Jacobian vs exact ----------------------------
    n_chk = 200
    rel = 0.0
    for k in range(n_chk):
        fc = arm.state_derivative(X[k], tau[k], mp, Ip)
        fn = ref.state_derivative(X[k], tau[k], mp, Ip)
        rel = max(rel, np.abs(fn - fc).max() / np.abs(fc).max())
    fb = _core.bench.state_derivative_batch(core, X[:n_chk], tau[:n_chk], mp, Ip, False)
    fs = np.array([arm.state_derivative(X[k], tau[k], mp, Ip) for k in range(n_chk)])
    assert np.abs(fb - fs).max() <= 1e-12 * np.abs(fs).max(), "state_derivative_batch differs from state_derivative"
    conds = [np.linalg.cond(arm.mass_matrix(X[k, :n1], mp, Ip)) for k in range(20)]
    print(f"check f: numpy vs C++ over {n_chk} states: max rel diff {rel:.2e} (assert < {F_TOL:g}); "
          f"cond(M) median {np.median(conds):.1e}")
    assert rel < F_TOL, f"numpy reference disagrees with C++: {rel:.3e}"
    out["f_rel"] = rel
    out["condM"] = float(np.median(conds))
    fd_err = []
    for k in range(3):
        J = arm.state_derivative_jacobians(X[k], tau[k], mp, Ip)
        fX, fT, fm, fI = ref.fd_jacobians(X[k], tau[k], mp, Ip)
        fd_err.append([np.abs(a - b).max() / np.abs(a).max()
                       for a, b in ((J.fX, fX), (J.fT, fT), (J.fm, fm), (J.fI, fI))])
    fd_err = np.max(np.array(fd_err), axis=0)
    print("check FD Jacobian (numpy, central) vs exact (AutoDiff), max rel err: "
          f"fX {fd_err[0]:.1e}, fT {fd_err[1]:.1e}, fm {fd_err[2]:.1e}, fI {fd_err[3]:.1e}")
    out["fd_err"] = fd_err.tolist()

    def row(key, label, sec):
        rows[key] = (label, sec)
        print(f"  {label:<58s} {sec * 1e6:12.2f} us {1.0 / sec:12,.0f} /s   (best {sec.best * 1e6:.2f}, CPU {sec.cpu * 1e6:.2f} us)")

    # ---- C++ -----------------------------------------------------------------------------
    n_single = 2000 if not quick else 500
    Xl = [X[k].copy() for k in range(n_single)]
    Tl = [tau[k].copy() for k in range(n_single)]

    def single(fun):
        def run():
            for k in range(n_single):
                fun(Xl[k], Tl[k], mp, Ip)
        return run

    row("f_single_core", "C++ f, single call via pybind11 (core)",
        median_time(single(core.state_derivative), repeats, 1) / n_single)
    row("f_single_api", "C++ f, single call via Arm.state_derivative",
        median_time(single(arm.state_derivative), repeats, 1) / n_single)
    row("jac_single_core", "C++ f + exact Jacobians, single call (core)",
        median_time(single(core.state_derivative_jacobians), repeats, 1) / n_single)
    row("f_batch", f"C++ f, batched ({K_BATCH} states)",
        median_time(lambda: _core.bench.state_derivative_batch(core, X, tau, mp, Ip, False), repeats, 1) / K_BATCH)
    row("jac_batch", f"C++ f + exact Jacobians, batched ({K_BATCH})",
        median_time(lambda: _core.bench.state_derivative_batch(core, X, tau, mp, Ip, True), repeats, 1) / K_BATCH)

    m = M_INTERVALS
    Xs, Ts = X[:m + 1], tau[:m + 1]
    for th in (1, 2):
        row(f"lin_rk4_t{th}", f"C++ linearise rk4 n_sub=1, per interval, threads={th}",
            median_time(lambda: _core.linearise(core, _core.DiscreteMap("rk4", 1, OMEGA), Xs, Ts[:m], mp, Ip, th), repeats, 1) / m)

    # trapezoid: its Newton (tolerance 1e-12) does not converge from many of these states (the
    # round-off floor of the residual, ~ h/2 cond(M) eps |f|, is above the tolerance), and
    # linearise throws. Count the failures on a sample, then time on states scaled down until
    # every interval converges.
    n_probe = 100 if not quick else 40
    fails = 0
    for j in range(n_probe):
        try:
            arm.discrete_map(Xs[j], Ts[j], Ts[j + 1], scheme="trapezoid", interval=OMEGA,
                             payload_mass=mp, payload_inertia=Ip, jacobians=False)
        except RuntimeError:
            fails += 1
    out["trap_fail"] = (fails, n_probe)
    print(f"  trapezoid Newton fails (RuntimeError) on {fails}/{n_probe} intervals of the random states")
    trap_scale = None
    for s in (1.0, 0.1, 1e-2, 1e-3, 1e-4, 1e-5):
        Xq, Tq = random_states(arm, m + 1, np.random.default_rng(7), scale=s)
        try:
            _core.linearise(core, _core.DiscreteMap("trapezoid", 1, OMEGA), Xq, Tq, mp, Ip, 2)
        except RuntimeError:
            continue
        trap_scale = s
        break
    out["trap_scale"] = trap_scale
    if trap_scale is None:
        print("  trapezoid: no scale converged; not timed")
    else:
        its = [trapezoid_newton_iterations(arm, Xq[j:j + 2], Tq[j:j + 2], OMEGA) for j in range(10)]
        its = [i for i in its if i is not None] or [float("nan")]
        out["trap_iters"] = float(np.mean(its))
        print(f"  trapezoid timed on states scaled by {trap_scale:g} (all {m} intervals converge); "
              f"Newton iterations per interval (Python replica, 10 samples): mean {np.mean(its):.1f}")
        for th in (1, 2):
            row(f"lin_trap_t{th}", f"C++ linearise trapezoid n_sub=1, per interval, threads={th}",
                median_time(lambda: _core.linearise(core, _core.DiscreteMap("trapezoid", 1, OMEGA), Xq, Tq, mp, Ip, th), repeats, 1) / m)

    # ---- numpy reference ---------------------------------------------------------------------
    n_np = 300 if n1 < 10 else 100
    if quick:
        n_np //= 4
    row("np_f", "numpy f, single call",
        median_time(lambda: [ref.state_derivative(X[k], tau[k], mp, Ip) for k in range(n_np)], repeats, 1) / n_np)
    n_fd = 10 if n1 < 10 else 2
    row("np_fd", f"numpy f + FD Jacobians ({2 * (ns + n + 2)} f evals)",
        median_time(lambda: [ref.fd_jacobians(X[k], tau[k], mp, Ip) for k in range(n_fd)], repeats, 1) / n_fd)
    return out


def fmt_us(sec):
    us = sec * 1e6
    return f"{us:,.3f}" if us < 10 else (f"{us:,.1f}" if us < 1000 else f"{us:,.0f}")


def markdown(results, meta) -> str:
    lines = [
        "# flexdlcc dynamics benchmark",
        "",
        f"Machine: {meta['machine']}; Python {meta['python']}, numpy {np.__version__}; "
        f"git {meta['git']}; {meta['date']}. Generated by `bench/bench_dynamics.py`: "
        f"median wall time of {meta['repeats']} repeats (time.perf_counter), 'best' = fastest "
        "repeat, 'CPU' = median process CPU time per call summed over threads (time.process_time); "
        "numpy BLAS single-threaded.",
        "",
        f"Load average at start / end: {meta['load0']} / {meta['load1']}. The 2 cores are shared "
        "with other work (builds, tests): when wall >> CPU for a single-threaded row, the run was "
        "contended, and the threads=2 rows are the first to suffer; CPU and best are then the "
        "better estimates of the cost.",
        "",
        f"Payload m_p = {PAYLOAD_MASS} kg, I_p = {PAYLOAD_INERTIA} kg m^2; random states: joint angles "
        "U(-pi, pi), joint rates N(0, 1 rad/s), first-mode tip deflections N(0, 1 mm) and rates "
        "N(0, 1 cm/s) (higher modes scaled by omega_1/omega_k), torques N(0, 0.2 N m). "
        f"linearise: m = {M_INTERVALS} intervals of Omega = {OMEGA:g} s, time per interval.",
    ]
    for r in results:
        lines += ["", f"## {r['name']} (n = {r['n']}, n1 = {r['n1']}, 2 n1 = {2 * r['n1']})", "",
                  "| operation | us/call (median) | calls/s | best us | CPU us |",
                  "|---|---:|---:|---:|---:|"]
        for k, (label, s) in r["rows"].items():
            lines.append(f"| {label} | {fmt_us(s)} | {1 / s:,.0f} | {fmt_us(s.best)} | {fmt_us(s.cpu)} |")
    lines += ["", "Ratios (how many times faster the first is than the second; from CPU time unless "
              "marked best wall):", "",
              "| ratio | " + " | ".join(r["name"] for r in results) + " |",
              "|---|" + "---:|" * len(results)]
    for label, a, b, basis in ratio_defs():
        cells = []
        for r in results:
            q = ratio(r["rows"], a, b, basis)
            cells.append(f"{q:,.1f}x" if q is not None else "-")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "Checks and context:", "", f"- {meta['extra_check']}"]
    for r in results:
        fe = r["fd_err"]
        tf = r["trap_fail"]
        lines.append(
            f"- {r['name']} (n1 = {r['n1']}): numpy f vs C++ max rel diff {r['f_rel']:.1e} "
            f"(asserted < {F_TOL:g}); median cond(M) {r['condM']:.1e}; FD vs exact Jacobian max rel "
            f"err fX {fe[0]:.0e}, fT {fe[1]:.0e}, fm {fe[2]:.0e}, fI {fe[3]:.0e}; w_max (free joints, "
            f"z = 0) {r['wmax']:.0f} rad/s, h w_max = {OMEGA * r['wmax']:.2f} at Omega = {OMEGA:g} s "
            f"(rk4 n_sub = 1 is outside its stability limit 2.8 when this exceeds it; timing is "
            f"unaffected). Trapezoid Newton failed on {tf[0]}/{tf[1]} intervals of the random states; "
            + (f"trapezoid rows are timed on states scaled by {r['trap_scale']:g} "
               f"(mean {r.get('trap_iters', float('nan')):.1f} Newton iterations per interval)."
               if r["trap_scale"] is not None else "trapezoid not timed."))
    return "\n".join(lines) + "\n"


def ratio_defs():
    """(label, a, b, basis): b / a, from CPU time (single-threaded work, robust to other load)
    or from the best wall time (thread scaling)."""
    return [
        ("C++ f batched vs numpy f", "f_batch", "np_f", "cpu"),
        ("C++ f single call (pybind11) vs numpy f", "f_single_core", "np_f", "cpu"),
        ("C++ f+Jacobians batched vs numpy f+FD Jacobians", "jac_batch", "np_fd", "cpu"),
        ("C++ f batched vs C++ f+Jacobians batched (cost of the exact Jacobians)", "f_batch", "jac_batch", "cpu"),
        ("numpy f vs numpy f+FD Jacobians", "np_f", "np_fd", "cpu"),
        ("C++ f batched vs single call via pybind11 (binding overhead)", "f_batch", "f_single_core", "cpu"),
        ("core.state_derivative vs Arm.state_derivative (Python wrapper overhead)", "f_single_core", "f_single_api", "cpu"),
        ("f+Jacobians batched vs linearise rk4 per interval", "jac_batch", "lin_rk4_t1", "cpu"),
        ("linearise rk4: threads=2 vs threads=1 (best wall)", "lin_rk4_t2", "lin_rk4_t1", "best"),
        ("linearise trapezoid: threads=2 vs threads=1 (best wall)", "lin_trap_t2", "lin_trap_t1", "best"),
    ]


def ratio(R, a, b, basis):
    if a not in R or b not in R:
        return None
    ta, tb = R[a][1], R[b][1]
    return (tb.cpu / ta.cpu) if basis == "cpu" else (tb.best / ta.best)


def extra_check(rng) -> str:
    """numpy vs C++ f on an arm exercising what the timed arms do not: gravity, a rigid link,
    unequal mode counts, hubs, end-effector inertia."""
    arm = Arm([Link(0.7, 1.0, 30.0, modes=2, hub_mass=0.2, hub_inertia=2e-4, damping_ratio=0.02),
               Link(0.4, 0.6, 20.0, modes=0, hub_mass=0.5, hub_inertia=1e-4),
               Link(0.3, 0.3, 10.0, modes=4, damping_ratio=0.05)],
              tip_mass=0.1, tip_inertia=2e-4, gravity=(1.0, -9.81))
    ref = NumpyArm(arm)
    X, tau = random_states(arm, 100, rng)
    rel = max(np.abs(ref.state_derivative(X[k], tau[k], PAYLOAD_MASS, PAYLOAD_INERTIA)
                     - (fc := arm.state_derivative(X[k], tau[k], PAYLOAD_MASS, PAYLOAD_INERTIA))).max()
              / np.abs(fc).max() for k in range(100))
    msg = (f"extra check arm (3 links, modes (2, 0, 4), gravity, hubs, tip inertia, n1 = {arm.n_coordinates}): "
           f"numpy f vs C++ max rel diff {rel:.1e} over 100 states (asserted < {F_TOL:g})")
    print(msg)
    assert rel < F_TOL, msg
    return msg


def load_average() -> str:
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "?"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer calls (smoke test)")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--output", default=str(HERE / "RESULTS_dynamics.md"))
    args = ap.parse_args()
    repeats = max(5, args.repeats)
    t_start = time.perf_counter()
    rng = np.random.default_rng(2024)
    load0 = load_average()
    print(f"load average: {load0}")
    extra = extra_check(rng)
    arms = [("paper arm", flexdlcc.cases.paper_two_link_arm()[0]), ("6-link arm", six_link_arm())]
    results = [bench_arm(name, arm, rng, repeats, args.quick) for name, arm in arms]
    print("\nratios:")
    for label, a, b, basis in ratio_defs():
        vals = [f"{q:8.1f}x" if (q := ratio(r["rows"], a, b, basis)) is not None else "       -"
                for r in results]
        print(f"  {label:<72s} " + "  ".join(vals))
    try:
        git = subprocess.run(["git", "-C", str(HERE.parent), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(HERE.parent), "status", "--porcelain", "--", "cpp"],
                               capture_output=True, text=True).stdout.strip()
        git += " (+ uncommitted cpp changes)" if dirty else ""
    except Exception:  # noqa: BLE001
        git = "?"
    meta = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.processor() or platform.system()}",
            "python": platform.python_version(), "git": git, "repeats": repeats,
            "date": time.strftime("%Y-%m-%d %H:%M"), "load0": load0, "load1": load_average(),
            "extra_check": extra}
    if not args.quick:
        Path(args.output).write_text(markdown(results, meta))
        print(f"\nwrote {args.output}")
    print(f"total {time.perf_counter() - t_start:.1f} s")


if __name__ == "__main__":
    main()
