"""Figures of a saved result folder (matplotlib, optional: `pip install flexdlcc[plot]`).

plot_result(folder) writes, for every format asked:
  joints        joint angles [rad] and velocities [rad/s] against time (paper Fig. 4)
  torques       joint torques against their speed-dependent motor bounds [N m] (Fig. 5)
  tip_path      the tip path in the plane, rigid pose and deflected, with the arm at the
                start and the goal [m] (Fig. 6)
  payload       payload per ILP iteration [kg], accepted and rejected steps (Fig. 7)
  deflection    tip deflection |p_tip - p_rigid| over time against d_max [m]
"""
from __future__ import annotations

import math
import os
from typing import Sequence

import numpy as np

__all__ = ["PlottingUnavailable", "require_matplotlib", "plot_result", "FIGURES"]

FIGURES = ("joints", "torques", "tip_path", "payload", "deflection")


class PlottingUnavailable(RuntimeError):
    """matplotlib is not installed."""


def require_matplotlib():
    """Import matplotlib with the Agg backend (no display needed); a clear error if missing."""
    try:
        import matplotlib
    except ImportError:
        raise PlottingUnavailable("figures need matplotlib, which is not installed: "
                                  "pip install 'flexdlcc[plot]' (or pip install matplotlib), "
                                  "or pass --no-plots") from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def _step(t: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Held torques (m values on m+1 nodes) as a step curve; node torques as they are."""
    if tau.shape[0] == t.shape[0]:
        return t, tau
    return np.repeat(t, 2)[1:-1], np.repeat(tau, 2, axis=0)


def plot_result(folder: str, out: str | None = None, formats: Sequence[str] = ("png", "pdf")) -> list:
    """Write the figures of the result saved in `folder` into `out` (default: the same
    folder). Returns the list of files written."""
    plt = require_matplotlib()
    from .result import Result
    res = Result.load(folder)
    out = folder if out is None else out
    os.makedirs(out, exist_ok=True)
    t, X, T = res.t, res.states, res.torques
    n1 = X.shape[1] // 2
    n = T.shape[1]
    prob = res.problem or {}
    name = prob.get("name") or os.path.basename(os.path.normpath(folder))
    title = f"{name}: {res.status}, payload {res.payload_mass:.4g} kg"
    d_max = prob.get("d_max")
    files = []

    def save(fig, stem):
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        for fmt in formats:
            p = os.path.join(out, f"{stem}.{fmt}")
            fig.savefig(p, dpi=120)
            files.append(p)
        plt.close(fig)

    # Joint angles and velocities (Fig. 4).
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for i in range(n):
        a1.plot(t, X[:, i], marker=".", label=f"$\\theta_{i + 1}$")
        a2.plot(t, X[:, n1 + i], marker=".", label=f"$\\dot\\theta_{i + 1}$")
    a1.set_ylabel("joint angle [rad]")
    a2.set_ylabel("joint velocity [rad/s]")
    a2.set_xlabel("time [s]")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
        a.legend(loc="best")
    save(fig, "joints")

    # Torques against their speed-dependent bounds (Fig. 5).
    lo, hi = res.torque_bounds
    fig, axes = plt.subplots(n, 1, figsize=(7, 2.6 * n + 0.6), sharex=True, squeeze=False)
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
        a.legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    save(fig, "torques")

    # Tip path in the plane, rigid and deflected (Fig. 6), with the arm at start and goal.
    fig, a = plt.subplots(figsize=(6.5, 6))
    a.plot(res.rigid_tip_path[:, 0], res.rigid_tip_path[:, 1], "C1--", marker=".", label="rigid pose tip")
    a.plot(res.tip_path[:, 0], res.tip_path[:, 1], "C0-", marker=".", label="deflected tip")
    try:
        from .model import Arm
        arm = Arm.from_dict(prob["arm"])
        for k, (lab, col) in ((0, ("arm at start", "0.5")), (-1, ("arm at goal", "0.2"))):
            shape = np.asarray(arm.link_shape(X[k, :n1]))
            a.plot(shape[:, 0], shape[:, 1], color=col, lw=1.5, label=lab)
        a.plot([0], [0], "ks", label="base")
    except Exception:  # noqa: BLE001 - the arm drawing is decoration only
        pass
    a.plot(*res.tip_path[0], "go", label="start")
    a.plot(*res.tip_path[-1], "r^", label="goal")
    a.set_xlabel("x [m]")
    a.set_ylabel("y [m]")
    a.set_aspect("equal", adjustable="datalim")
    a.grid(True, alpha=0.3)
    a.legend(loc="best", fontsize=8)
    save(fig, "tip_path")

    # Payload per iteration (Fig. 7).
    fig, a = plt.subplots(figsize=(7, 4))
    h = res.history
    if h:
        it = np.arange(1, len(h) + 1)
        mp = np.array([np.nan if r.payload_mass is None else r.payload_mass for r in h], dtype=float)
        acc = np.array([bool(r.accepted) for r in h])
        phases = [r.phase for r in h]
        a.plot(it, mp, color="0.6", lw=1, label="LP payload")
        a.plot(it[acc], mp[acc], "o", color="C2", ms=4, label="accepted step")
        if (~acc).any():
            a.plot(it[~acc], mp[~acc], "x", color="C3", ms=5, label="rejected step")
        for ph, col in (("rigid", "C4"), ("probe", "C1")):
            sel = np.array([p == ph for p in phases])
            if sel.any():
                a.axvspan(it[sel].min() - 0.5, it[sel].max() + 0.5, color=col, alpha=0.12,
                          label=f"{ph} phase")
    if math.isfinite(res.payload_mass):
        a.axhline(res.payload_mass, color="C0", ls=":", label=f"result {res.payload_mass:.4g} kg")
    a.set_xlabel("ILP iteration")
    a.set_ylabel("payload [kg]")
    a.grid(True, alpha=0.3)
    a.legend(loc="best", fontsize=8)
    save(fig, "payload")

    # Tip deflection over time against d_max.
    fig, a = plt.subplots(figsize=(7, 4))
    dev = np.linalg.norm(res.tip_path - res.rigid_tip_path, axis=1)
    a.plot(t, 1e3 * dev, "C0", marker=".", label="tip deflection (discrete map)")
    if d_max is not None:
        a.axhline(1e3 * d_max, color="C3", ls="--", label=f"$d_{{max}}$ = {1e3 * d_max:.3g} mm")
    v = res.verification
    if v is not None and v.peak_tip_deflection is not None:
        a.axhline(1e3 * v.peak_tip_deflection, color="C2", ls=":",
                  label=f"peak, continuous model = {1e3 * v.peak_tip_deflection:.3g} mm")
    a.set_xlabel("time [s]")
    a.set_ylabel("tip deflection [mm]")
    a.set_ylim(bottom=0)
    a.grid(True, alpha=0.3)
    a.legend(loc="best", fontsize=8)
    save(fig, "deflection")
    return files
