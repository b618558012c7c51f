"""Figures of a saved result folder (matplotlib, a dependency of the package).

plot_result(folder) writes, for every format asked:
  joints        joint angles [rad] and velocities [rad/s] against time (paper Fig. 4): the
                continuous re-simulation of the torques (dense samples: between the grid
                points a light arm's joints ring at its fastest mode), grid points as markers
  torques       joint torques against their speed-dependent motor bounds [N m] (Fig. 5)
  tip_path      the tip path in the plane, rigid pose and deflected, zoomed on the motion
                (equal aspect), start and goal marked, beside an overview of the whole arm at
                the start and the goal [m] (Fig. 6)
  payload       payload per ILP iteration [kg] in solve order, accepted and rejected steps,
                each phase (rigid, probe, stage k/N, main) in its own colour between labelled
                boundaries, a discarded run before a retry shaded and drawn faint (Fig. 7)
  deflection    tip deflection |p_tip - p_rigid| over time [mm], continuous and at the grid
                points, against d_max

make_figures(result) returns the same figures as matplotlib Figure objects, unsaved;
resimulate(result) the dense continuous re-simulation they are drawn from.
"""
from __future__ import annotations

import math
import os
from typing import Any, Sequence

import numpy as np

from .model import Arm, Simulation
from .result import Result

__all__ = ["PlottingUnavailable", "require_matplotlib", "plot_result", "make_figures", "resimulate", "save_figure",
           "FIGURES"]

FIGURES = ("joints", "torques", "tip_path", "payload", "deflection")


class PlottingUnavailable(RuntimeError):
    """matplotlib is not installed."""


def require_matplotlib() -> Any:
    """Import matplotlib with the Agg backend (no display needed); a clear error if missing."""
    try:
        import matplotlib
    except ImportError:
        raise PlottingUnavailable("figures need matplotlib, which is not installed (a dependency of "
                                  "flexdlcc: the installation is incomplete): pip install matplotlib, "
                                  "or pass --no-plots") from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def _step(t: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Held torques (m values on m+1 nodes) as a step curve; node torques as they are."""
    if tau.shape[0] == t.shape[0]:
        return t, tau
    return np.repeat(t, 2)[1:-1], np.repeat(tau, 2, axis=0)


#: Output samples per period of the arm's highest natural frequency in the dense re-simulation,
#: the range of samples per interval, and the most samples in all.
SAMPLES_PER_PERIOD = 16
SAMPLES_PER_INTERVAL_RANGE = (16, 512)
MAX_SAMPLES = 40000


def _dense_samples(res: "Result", samples_per_interval: int | None) -> int:
    """Samples per interval resolving the highest natural frequency w_max [rad/s] of the
    problem (SAMPLES_PER_PERIOD per period), within SAMPLES_PER_INTERVAL_RANGE and MAX_SAMPLES."""
    m = max(1, res.t.size - 1)
    if samples_per_interval is not None:
        return max(1, int(samples_per_interval))
    w = (res.problem or {}).get("w_max") or 0.0
    dt = float(res.t[-1] - res.t[0]) / m
    lo, hi = SAMPLES_PER_INTERVAL_RANGE
    s = math.ceil(SAMPLES_PER_PERIOD * w * dt / (2 * math.pi)) if math.isfinite(w) else hi
    return max(1, min(max(lo, s), hi, MAX_SAMPLES // m))


def resimulate(res: "Result", samples_per_interval: int | None = None,
               rtol: float | None = None) -> "Simulation | None":
    """The continuous re-simulation of a Result's torques (held or linear, from its initial
    state, with its payload [kg] and payload inertia [kg m^2]), densely sampled: a
    flexdlcc.Simulation (t [s], states, tip paths [m]), or None if the result cannot be
    re-simulated (no arm description, no finite payload, or the integrator fails).

    samples_per_interval: output points per interval (None: SAMPLES_PER_PERIOD per period of
    the problem's highest natural frequency w_max, 16 to 512, at most MAX_SAMPLES in all);
    rtol: integrator tolerance (None: the verification's, else 1e-9). The Result keeps only the
    verification's scalars, so the figures run this re-simulation again (milliseconds to a
    second)."""
    prob = res.problem or {}
    mp, Ip = res.payload_mass, res.payload_inertia
    if "arm" not in prob or not (math.isfinite(mp) and math.isfinite(Ip)) or res.t.size < 2:
        return None
    v = res.verification
    if rtol is None:
        rtol = v.rtol if v is not None and v.rtol else 1e-9
    torque = "linear" if res.torques.shape[0] == res.t.size else "hold"
    try:
        arm = Arm.from_dict(prob["arm"])
        return arm.simulate(res.states[0], res.t, res.torques, mp, Ip, torque=torque, rtol=rtol,
                            atol=1e-12, samples_per_interval=_dense_samples(res, samples_per_interval))
    except (RuntimeError, ValueError, KeyError, TypeError):
        return None


def _bound_text(d_max: float | None) -> str:
    """'d_max = 20 mm' for a tip-deflection bound d_max [m], or that there is none."""
    return "no tip-deflection bound" if d_max is None else f"$d_{{max}}$ = {1e3 * d_max:.3g} mm"


def _fit_limits(points: np.ndarray, margin: float = 0.08, min_aspect: float = 0.5,
                min_span: float = 1e-3) -> tuple[tuple[float, float], tuple[float, float]]:
    """Axes limits [m] around points (K, 2) [m]: the data range plus `margin` of the larger
    extent on each side, the smaller side widened (centred) to at least `min_aspect` of the
    larger so that an equal-aspect box stays readable; at least min_span [m] wide."""
    p = points[np.all(np.isfinite(points), axis=1)]
    if not p.size:
        return (-1.0, 1.0), (-1.0, 1.0)
    lo, hi = p.min(axis=0), p.max(axis=0)
    span = max(float((hi - lo).max()), min_span)
    half = 0.5 * (hi - lo) + margin * span
    half = np.maximum(half, 0.5 * min_aspect * half.max())
    c = 0.5 * (lo + hi)
    return (c[0] - half[0], c[0] + half[0]), (c[1] - half[1], c[1] + half[1])


#: Colours of the phases other than rigid (C4), probe (C1) and main (C0), in order of appearance.
PHASE_COLOURS = ("C2", "C3", "C5", "C6", "C8", "C9")


def _phase_colours(phases: Sequence[str]) -> dict[str, str]:
    """A colour per distinct phase: rigid, probe and main (also a retry's) fixed, the stages
    from PHASE_COLOURS in order of appearance."""
    fixed = {"rigid": "C4", "probe": "C1", "main": "C0"}
    out: dict = {}
    k = 0
    for ph in phases:
        if ph in out:
            continue
        base = ph.split("retry: ", 1)[-1]
        if base in fixed:
            out[ph] = fixed[base]
        else:
            out[ph] = PHASE_COLOURS[k % len(PHASE_COLOURS)]
            k += 1
    return out


def _segments(phases: Sequence[str]) -> list[tuple[int, int, str]]:
    """Runs of equal consecutive phases: (first index, end index (exclusive), phase)."""
    out = []
    for i, ph in enumerate(phases):
        if out and out[-1][2] == ph:
            out[-1] = (out[-1][0], i + 1, ph)
        else:
            out.append((i, i + 1, ph))
    return out


def plot_result(folder: str, out: str | None = None, formats: Sequence[str] = ("png", "pdf")) -> list[str]:
    """Write the figures of the result saved in `folder` into `out` (default: the same
    folder). Returns the list of files written."""
    require_matplotlib()  # the clear error first, before the result is read
    res = Result.load(folder)
    out = folder if out is None else out
    os.makedirs(out, exist_ok=True)
    files = []
    for stem, fig in make_figures(res, name=os.path.basename(os.path.normpath(folder))).items():
        files += save_figure(fig, os.path.join(out, stem), formats)
    return files


def save_figure(fig: Any, stem: str, formats: Sequence[str]) -> list[str]:
    """Write fig as stem.<fmt> for every format (120 dpi), close it; the files written."""
    plt = require_matplotlib()
    files = []
    for fmt in formats:
        files.append(f"{stem}.{fmt}")
        fig.savefig(files[-1], dpi=120)
    plt.close(fig)
    return files


def make_figures(res: "Result", name: str | None = None,
                 simulation: "Simulation | None" = None) -> dict[str, Any]:
    """The figures of a Result (see the module docstring), as {stem: matplotlib Figure},
    laid out and not saved (close them with matplotlib.pyplot.close). name: the title's
    name when the problem has none; simulation: a dense re-simulation to draw from (None:
    `resimulate(res)`). Lengths in m (the deflection in mm), times in s, torques in N m."""
    plt = require_matplotlib()
    prob = res.problem or {}
    name = prob.get("name") or name or "result"
    title = f"{name}: {res.status}, payload {res.payload_mass:.4g} kg, {_bound_text(prob.get('d_max'))}"
    sim = resimulate(res) if simulation is None else simulation
    figs = {"joints": _joints_figure(plt, res, sim), "torques": _torques_figure(plt, res),
            "tip_path": _tip_path_figure(plt, res, sim), "payload": _payload_figure(plt, res),
            "deflection": _deflection_figure(plt, res, sim)}
    for fig in figs.values():
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
    return figs


def _joints_figure(plt: Any, res: Result, sim: Simulation | None) -> Any:
    """Joint angles [rad] and velocities [rad/s] against time [s] (the paper's Fig. 4): the
    continuous model between the grid points."""
    from matplotlib.lines import Line2D
    t, X, n = res.t, res.states, res.torques.shape[1]
    n1 = X.shape[1] // 2
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True)
    for i in range(n):
        c = f"C{i}"
        if sim is not None:
            a1.plot(sim.t, sim.states[:, i], color=c, lw=1.2, label=f"$\\theta_{i + 1}$")
            a2.plot(sim.t, sim.states[:, n1 + i], color=c, lw=0.9, label=f"$\\dot\\theta_{i + 1}$")
            a1.plot(t, X[:, i], "o", color=c, ms=3.5, mfc="white", zorder=3)
            a2.plot(t, X[:, n1 + i], "o", color=c, ms=3.5, mfc="white", zorder=3)
        else:
            a1.plot(t, X[:, i], color=c, marker="o", ms=3.5, label=f"$\\theta_{i + 1}$")
            a2.plot(t, X[:, n1 + i], color=c, marker="o", ms=3.5, label=f"$\\dot\\theta_{i + 1}$")
    a1.set_ylabel("joint angle [rad]")
    a2.set_ylabel("joint velocity [rad/s]")
    a2.set_xlabel("time [s]")
    if sim is not None:
        a1.set_title(f"lines: continuous model ({(sim.t.size - 1) // max(t.size - 1, 1)} samples per interval); "
                     "circles: grid points (discrete map)", fontsize=8)
    else:
        a1.set_title("grid points only (the continuous re-simulation is not available)", fontsize=8)
    grid_key = Line2D([], [], ls="none", marker="o", ms=3.5, mfc="white", color="0.3", label="grid points")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
        h, _ = a.get_legend_handles_labels()
        a.legend(handles=h + ([grid_key] if sim is not None else []), loc="upper left",
                 bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
    return fig


def _torques_figure(plt: Any, res: Result) -> Any:
    """Each joint's torque [N m] against its speed-dependent motor bounds (Fig. 5)."""
    t, T = res.t, res.torques
    n = T.shape[1]
    lo, hi = res.torque_bounds
    fig, axes = plt.subplots(n, 1, figsize=(8.5, 2.6 * n + 0.6), sharex=True, squeeze=False)
    for i in range(n):
        a = axes[i, 0]
        ts, tau = _step(t, T[:, i:i + 1])
        a.plot(ts, tau[:, 0], color="C0", label=f"torque $T_{i + 1}$")
        ts, b = _step(t, lo[:, i:i + 1])
        a.plot(ts, b[:, 0], color="C3", ls="--", label="motor bounds $\\pm K_1 - K_2\\dot\\theta$")
        ts, b = _step(t, hi[:, i:i + 1])
        a.plot(ts, b[:, 0], color="C3", ls="--")
        a.set_ylabel(f"joint {i + 1} torque [N m]")
        a.grid(True, alpha=0.3)
        # outside the axes, right: inside, any corner covers a bound (they span the plot)
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    return fig


def _tip_path_figure(plt: Any, res: Result, sim: Simulation | None) -> Any:
    """The tip path in the plane [m], rigid and deflected (Fig. 6): an overview of the whole
    arm at the start and the goal (left) and the motion itself, zoomed (right; equal aspect
    both)."""
    from matplotlib.patches import Rectangle
    X, n = res.states, res.torques.shape[1]
    n1 = X.shape[1] // 2
    prob = res.problem or {}
    fig, (ov, a) = plt.subplots(1, 2, figsize=(11.5, 5.2), gridspec_kw={"width_ratios": [1.0, 1.5]})
    tips = [res.rigid_tip_path, res.tip_path]
    if sim is not None:
        tips.append(sim.tip_path)
    target = None
    try:
        arm = Arm.from_dict(prob["arm"])
        if prob.get("q_goal") is not None:
            z_goal = np.concatenate([np.asarray(prob["q_goal"], dtype=float), np.zeros(n1 - n)])
            target = np.asarray(arm.tip_position(z_goal), dtype=float)
            tips.append(target[None, :])
        for k, (lab, col) in ((0, ("arm at start", "0.55")), (-1, ("arm at the end", "0.2"))):
            shape = np.asarray(arm.link_shape(X[k, :n1]))
            for ax in (ov, a):
                ax.plot(shape[:, 0], shape[:, 1], color=col, lw=1.5, label=lab if ax is a else None)
        ov.plot([0], [0], "ks")
        a.plot([], [], "ks", label="base (overview)")
    except Exception:  # noqa: BLE001 - the arm drawing is decoration only
        arm = None
    (xl, yl) = _fit_limits(np.vstack(tips))
    for ax in (ov, a):
        ax.plot(res.rigid_tip_path[:, 0], res.rigid_tip_path[:, 1], "C1--", marker=".", ms=4,
                label="rigid-pose tip (grid points)" if ax is a else None)
        if sim is not None:
            ax.plot(sim.tip_path[:, 0], sim.tip_path[:, 1], "C0-", lw=1.0,
                    label="deflected tip (continuous model)" if ax is a else None)
            ax.plot(res.tip_path[:, 0], res.tip_path[:, 1], "o", color="C0", ms=3.5, mfc="white",
                    label="deflected tip (grid points)" if ax is a else None)
        else:
            ax.plot(res.tip_path[:, 0], res.tip_path[:, 1], "C0-", marker=".",
                    label="deflected tip (grid points)" if ax is a else None)
        ax.plot(*res.tip_path[0], "go", ms=7, label="start" if ax is a else None, zorder=4)
        if target is not None:
            ax.plot(*target, "r^", ms=8, mfc="none", mew=1.5, label="goal (target)" if ax is a else None, zorder=4)
        ax.plot(*res.tip_path[-1], "rx", ms=7, mew=1.5, label="tip at the end" if ax is a else None, zorder=4)
        ax.set_xlabel("x [m]")
        ax.grid(True, alpha=0.3)
    ov.set_ylabel("y [m]")
    ov.set_aspect("equal", adjustable="datalim")
    ov.add_patch(Rectangle((xl[0], yl[0]), xl[1] - xl[0], yl[1] - yl[0], fill=False, ls=":", ec="k", lw=1.0))
    ov.set_title("overview (dotted box: the zoom)", fontsize=9)
    a.set_xlim(*xl)
    a.set_ylim(*yl)
    a.set_aspect("equal", adjustable="box")  # keeps the limits fitted to the motion
    a.set_label("motion")
    a.set_title("the motion (zoom)", fontsize=9)
    a.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=8)
    return fig


def _payload_figure(plt: Any, res: Result) -> Any:
    """The payload [kg] per ILP iteration (Fig. 7), in solve order: one line per phase, the
    boundaries labelled; a run discarded for a retry (or a retry discarded) shaded and drawn
    faint."""
    from matplotlib.lines import Line2D
    fig, a = plt.subplots(figsize=(10, 4.8))
    h = res.history
    marker_keys = []
    if h:
        N = len(h)
        it = np.arange(1, N + 1)
        mp = np.array([np.nan if r.payload_mass is None else r.payload_mass for r in h], dtype=float)
        acc = np.array([bool(r.accepted) for r in h])
        phases = [str(r.phase) for r in h]
        discarded = _shade_discarded_run(a, res, phases)
        labelled = set()
        colours = _phase_colours(phases)
        for k, (i0, i1, ph) in enumerate(_segments(phases)):
            c = colours[ph]
            faint = i0 in discarded
            style = {"color": c, "alpha": 0.5 if faint else 1.0}
            sl = slice(i0, i1)
            a.plot(it[sl], mp[sl], ls="--" if faint else "-", lw=1.2, label=None if ph in labelled else ph,
                   gid=f"phase:{ph}", **style)
            labelled.add(ph)
            ok = acc[sl]
            a.plot(it[sl][ok], mp[sl][ok], "o", ms=4, **style)
            a.plot(it[sl][~ok], mp[sl][~ok], "x", ms=5, mew=1.2, **style)
            if k:
                a.axvline(i0 + 0.5, color="0.45", lw=0.8, ls=":", zorder=1)
            a.text(i0 + 0.7, 0.98, ph, transform=a.get_xaxis_transform(), rotation=90, va="top", ha="left",
                   fontsize=7, color=c, gid=f"phase-label:{ph}")
        marker_keys = [Line2D([], [], ls="none", marker="o", ms=4, color="0.3", label="accepted step"),
                       Line2D([], [], ls="none", marker="x", ms=5, mew=1.2, color="0.3", label="rejected step")]
        ret = [i for i in range(N) if h[i].iteration == res.returned_iteration and i not in discarded]
        if ret and math.isfinite(mp[ret[-1]]):
            a.plot(it[ret[-1]], mp[ret[-1]], "*", ms=13, color="gold", mec="k", zorder=5, label="returned iterate")
        top = np.nanmax(mp) if np.isfinite(mp).any() else 1.0
        bottom = min(0.0, np.nanmin(mp)) if np.isfinite(mp).any() else 0.0
        span = max(top - bottom, 1e-9)
        a.set_ylim(bottom - 0.03 * span, top + 0.35 * span)  # headroom for the phase labels
        a.set_xlim(0.5, N + 0.5)
    if math.isfinite(res.payload_mass):
        a.axhline(res.payload_mass, color="k", ls=":", lw=1, label=f"result {res.payload_mass:.4g} kg")
    a.set_xlabel("ILP iteration (all phases, in solve order)")
    a.set_ylabel("payload [kg]")
    a.grid(True, alpha=0.3)
    hd, _ = a.get_legend_handles_labels()
    a.legend(handles=hd + marker_keys, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
    return fig


def _shade_discarded_run(a: Any, res: Result, phases: list) -> range:
    """The iterations (indices into res.history) of a run discarded for a retry, or of a
    retry discarded, shaded on the axes a; an empty range when the solve had no retry."""
    retry_from = next((i for i, p in enumerate(phases) if p.startswith("retry: ")), None)
    if not retry_from:
        return range(0)
    # The retry's iterations are numbered after the first run's (solver.driver._retry_without_penalty_stages).
    if res.returned_iteration is not None:
        retry_kept = res.returned_iteration > retry_from
    else:
        retry_kept = "solved again without the penalty stages" in (res.message or "")
    discarded = range(0, retry_from) if retry_kept else range(retry_from, len(phases))
    a.axvspan(discarded.start + 0.5, discarded.stop + 0.5, color="0.88", zorder=0,
              label=("discarded run (with the penalty\nstages; the retry is kept)"
                     if retry_kept else "discarded retry (without\nthe penalty stages)"))
    return discarded


def _deflection_figure(plt: Any, res: Result, sim: Simulation | None) -> Any:
    """The tip deflection [mm] against time [s], and its bound d_max."""
    t, d_max = res.t, (res.problem or {}).get("d_max")
    fig, a = plt.subplots(figsize=(8.5, 4))
    dev = np.linalg.norm(res.tip_path - res.rigid_tip_path, axis=1)
    v = res.verification
    if sim is not None:
        dc = sim.tip_deflection
        a.plot(sim.t, 1e3 * dc, "C0", lw=1.0, label=f"continuous model (peak {1e3 * float(dc.max()):.3g} mm)")
        a.plot(t, 1e3 * dev, "o", color="C0", ms=3.5, mfc="white", label="grid points (discrete map)")
    else:
        a.plot(t, 1e3 * dev, "C0", marker=".", label="tip deflection (discrete map)")
        if v is not None and v.peak_tip_deflection is not None and math.isfinite(v.peak_tip_deflection):
            a.axhline(1e3 * v.peak_tip_deflection, color="C2", ls=":",
                      label=f"peak, continuous model = {1e3 * v.peak_tip_deflection:.3g} mm")
    if d_max is not None:
        a.axhline(1e3 * d_max, color="C3", ls="--", label=_bound_text(d_max))
    a.set_xlabel("time [s]")
    a.set_ylabel("tip deflection [mm]")
    a.set_ylim(bottom=0)
    a.grid(True, alpha=0.3)
    a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)
    return fig
