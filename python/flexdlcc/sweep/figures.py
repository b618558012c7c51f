"""The figures of a sweep: payload maps over the goal tip points, and the payload against
each other axis."""
from __future__ import annotations

import itertools
import json
import math
import os
import re
import warnings
from typing import Any, Sequence

import numpy as np

from ..plotting import require_matplotlib
from .grid import GOAL_AXES
from .storage import SweepResult, is_ok, load_sweep

__all__ = ["plot_sweep"]


#: How failed points are marked on the figures: (category, marker, colour, label).
_FAIL_STYLE = (("unreachable", ".", "0.55", "out of reach"),
               ("infeasible", "x", "k", "LP infeasible"),
               ("not_verified", "^", "tab:red", "not verified"),
               ("error", "s", "tab:purple", "refused / error"),
               ("pending", "o", "0.8", "not solved yet"))


def _shown(row: dict) -> bool:
    """A payload the figures draw: a verified point's (converged, or a verified iterate of a
    run that stopped early: a lower bound on the capacity)."""
    return bool(row.get("verified")) and row.get("payload_mass") is not None


def _category(row: dict) -> str:
    s = row.get("status")
    if is_ok(row):
        return "ok"
    if _shown(row):
        return "lower_bound"
    if s == "unreachable":
        return "unreachable"
    if s == "lp_infeasible":
        return "infeasible"
    if s in ("error", "invalid", "lp_failed"):
        return "error"
    if s == "pending":
        return "pending"
    return "not_verified"


def _edges(v: list) -> list:
    if len(v) == 1:
        return [v[0] - 0.5, v[0] + 0.5]
    mids = [(a + b) / 2 for a, b in zip(v[:-1], v[1:])]
    return [2 * v[0] - mids[0]] + mids + [2 * v[-1] - mids[-1]]


def _slug(text: str) -> str:
    """A file-name part: arm.links[*].EI -> arm.links-all.EI, motors[1].x -> motors-1.x."""
    text = re.sub(r"\[(\d+)\]", r"-\1", text.replace("[*]", "-all"))
    return re.sub(r"[^A-Za-z0-9.=_-]+", "_", text).strip("_")


def _reach(data: dict) -> tuple | None:
    """(inner, outer) reach [m] of the rigid arm described in data, if its link lengths are numbers."""
    try:
        L = [float(l["length"]) for l in data["arm"]["links"]]
    except (KeyError, TypeError, ValueError):
        return None
    return max(0.0, 2 * max(L) - sum(L)), sum(L)


def _start_tip(data: dict) -> tuple | None:
    try:
        s = data["start"]
        if "tip" in s:
            return float(s["tip"][0]), float(s["tip"][1])
        L = [float(l["length"]) for l in data["arm"]["links"]]
        x = y = a = 0.0
        for li, qi in zip(L, s["q"]):
            a += float(qi)
            x, y = x + li * math.cos(a), y + li * math.sin(a)
        return x, y
    except (KeyError, TypeError, ValueError, IndexError):
        return None


def _fmt(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else json.dumps(v) if not isinstance(v, str) else v


def plot_sweep(sweep_result: SweepResult | str, out: str | None = None, formats: Sequence[str] = ("png",)) -> list:
    """Figures of a sweep (a SweepResult or its folder), written into `out` (default: the
    sweep's folder) in each format; returns the files written.

    payload_map[_<other axes>]: with goal axes, for each combination of the other axes (at most
      12): the payload [kg] of the verified points as a heat map over the goal tip points [m]
      (left; hatched: verified but not converged, a lower bound on the capacity), the binding
      constraint family of each of them (right); the other points marked by their kind (out of
      reach, LP infeasible, not verified, refused or error), the reach of the arm and its
      start tip drawn.
    payload_vs_<axis>: for each other axis of two or more values: the payload [kg] against the
      axis value; one line per combination of the remaining axes (up to 10), else their median
      and range; failed points as markers at 0."""
    plt = require_matplotlib()
    res = load_sweep(sweep_result) if isinstance(sweep_result, str) else sweep_result
    out = res.out if out is None else out
    os.makedirs(out, exist_ok=True)
    try:
        with open(os.path.join(res.out, "sweep.json")) as f:
            data = json.load(f).get("problem", {})
    except (OSError, ValueError):
        data = {}
    name = data.get("name") or os.path.basename(os.path.normpath(res.out))
    axes = dict(res.axes)
    others = [k for k, _ in res.axes if k not in GOAL_AXES]
    files: list = []

    def save(fig: Any, stem: str) -> None:
        for fmt in formats:
            p = os.path.join(out, f"{stem}.{fmt}")
            fig.savefig(p, dpi=120)
            files.append(p)
        plt.close(fig)

    if GOAL_AXES[0] in axes:
        for combo in list(itertools.product(*(axes[k] for k in others)))[:12]:
            fixed = dict(zip(others, combo))
            fig = _payload_map(plt, res, data, name, fixed)
            save(fig, "payload_map" + "".join(f"_{_slug(k)}={_slug(_fmt(v))}" for k, v in fixed.items()))
    for key in others:
        if len(axes[key]) >= 2:
            save(_payload_against(plt, res, name, key), f"payload_vs_{_slug(key)}")
    return files


def _payload(row: dict) -> float:
    """The payload [kg] a figure draws for a row (NaN for a point not verified)."""
    return float(row["payload_mass"]) if _shown(row) else math.nan


def _payload_map(plt: Any, res: SweepResult, data: dict, name: str, fixed: dict) -> Any:
    """The payload map of the points at the values `fixed` of the other axes: the payload [kg]
    over the goal tip points [m] (left) and the binding constraint family (right)."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch
    axes = dict(res.axes)
    xs, ys = axes["goal_x"], axes["goal_y"]
    sel = [r for r in res.rows if all(json.dumps(r.get(k)) == json.dumps(v) for k, v in fixed.items())]
    P = np.full((len(ys), len(xs)), np.nan)
    B = np.full((len(ys), len(xs)), np.nan)
    families = sorted({r.get("binding") or "none" for r in sel if _shown(r)})
    cat: dict = {}
    for r in sel:
        i, j = ys.index(r["goal_y"]), xs.index(r["goal_x"])
        P[i, j] = _payload(r)
        if _shown(r):
            B[i, j] = families.index(r.get("binding") or "none")
        cat.setdefault(_category(r), []).append((r["goal_x"], r["goal_y"]))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 5.2), constrained_layout=True)
    ex, ey = _edges(xs), _edges(ys)
    if np.isfinite(P).any():
        m = a1.pcolormesh(ex, ey, P, cmap="viridis", shading="flat")
        fig.colorbar(m, ax=a1, label="payload [kg]")
    if families:
        cmap = ListedColormap([plt.get_cmap("tab10")(k % 10) for k in range(len(families))])
        a2.pcolormesh(ex, ey, B, cmap=cmap, vmin=-0.5, vmax=len(families) - 0.5, shading="flat")
    handles = [Patch(color=plt.get_cmap("tab10")(k % 10), label=f.replace("+", " + "))
               for k, f in enumerate(families)]
    reach, start = _reach(data), _start_tip(data)
    for ax in (a1, a2):
        _mark_map(ax, xs, ys, cat, reach if _fixed_reach(axes) else None, start)
    a1.set_title("payload of the verified points")
    a2.set_title("binding constraint family")
    a2.legend(handles=handles + _map_marks(cat, start), loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    ok = sum(is_ok(r) for r in sel)
    title = f"{name}: {ok}/{len(sel)} points converged and verified"
    if cat.get("lower_bound"):
        title += f", {len(cat['lower_bound'])} verified lower bounds"
    if fixed:
        title += " at " + ", ".join(f"{k} = {_fmt(v)}" for k, v in fixed.items())
    fig.suptitle(title)
    return fig


def _fixed_reach(axes: dict) -> bool:
    """The arm's reach is the same at every point: no axis changes a link length."""
    return "arm.links[*].length" not in axes and \
        not any(k.startswith("arm.links") and k.endswith(".length") for k in axes)


def _mark_map(ax: Any, xs: list, ys: list, cat: dict, reach: tuple | None, start: tuple | None) -> None:
    """On one map: the verified lower bounds hatched, the failed points by their kind, the
    reach circles [m] of the arm and its start tip; equal axes over the grid's cells."""
    from matplotlib.patches import Rectangle
    ex, ey = _edges(xs), _edges(ys)
    ex_, ey_ = np.asarray(ex), np.asarray(ey)
    for x, y in cat.get("lower_bound", []):  # hatched: verified, not converged
        j, i = xs.index(x), ys.index(y)
        ax.add_patch(Rectangle((ex_[j], ey_[i]), ex_[j + 1] - ex_[j], ey_[i + 1] - ey_[i], fill=False,
                               hatch="///", edgecolor="w", lw=0, zorder=2))
    for c, mk, col, label in _FAIL_STYLE:
        if cat.get(c):
            p = np.array(cat[c])
            ax.scatter(p[:, 0], p[:, 1], marker=mk, color=col, s=28, zorder=3,
                       facecolors="none" if mk in ("^", "s", "o") else None, label=label)
    if reach is not None:
        th = np.linspace(0, 2 * np.pi, 361)
        for rr in reach:
            if rr > 0:
                ax.plot(rr * np.cos(th), rr * np.sin(th), "--", color="0.5", lw=0.8)
    if start is not None:
        ax.plot(*start, marker="*", color="tab:orange", ms=12, mec="k", zorder=4, ls="none", label="start tip")
    ax.set_xlim(ex[0], ex[-1])
    ax.set_ylim(ey[0], ey[-1])
    ax.set_aspect("equal")
    ax.set_xlabel("goal tip x [m]")
    ax.set_ylabel("goal tip y [m]")


def _map_marks(cat: dict, start: tuple | None) -> list:
    """The legend entries of a map's marks: lower bounds, each kind of failed point, the start tip."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    marks = [Line2D([], [], marker=mk, color=col, ls="none", mfc="none" if mk in ("^", "s", "o") else col,
                    label=label) for c, mk, col, label in _FAIL_STYLE if cat.get(c)]
    if cat.get("lower_bound"):
        marks.insert(0, Patch(facecolor="0.6", hatch="///", edgecolor="w",
                              label="verified, not converged:\na lower bound"))
    if start is not None:
        marks.append(Line2D([], [], marker="*", color="tab:orange", mec="k", ms=10, ls="none", label="start tip"))
    return marks


def _payload_against(plt: Any, res: SweepResult, name: str, key: str) -> Any:
    """The payload [kg] against the values of axis `key`: a line per combination of the other
    axes (up to 10), else their median and range; failed points as markers at 0."""
    names = [k for k, _ in res.axes]
    vals = dict(res.axes)[key]
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)
    xpos = [float(v) for v in vals] if numeric else list(range(len(vals)))
    rest = [k for k in names if k != key]
    groups: dict = {}
    for r in res.rows:
        groups.setdefault(json.dumps([r.get(k) for k in rest]), []).append(r)
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)

    def ycurve(rs: list) -> list:
        by = {json.dumps(r.get(key)): _payload(r) for r in rs}
        return [by.get(json.dumps(v), math.nan) for v in vals]

    if len(groups) <= 10:
        for g, rs in groups.items():
            label = ", ".join(f"{k} = {_fmt(v)}" for k, v in zip(rest, json.loads(g))) or None
            ax.plot(xpos, ycurve(rs), "o-", label=label)
    else:
        Y = np.array([ycurve(rs) for rs in groups.values()])
        with np.errstate(all="ignore"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                med, lo, hi = np.nanmedian(Y, 0), np.nanmin(Y, 0), np.nanmax(Y, 0)
        ax.fill_between(xpos, lo, hi, alpha=0.25, label=f"range over {len(groups)} points of {', '.join(rest)}")
        ax.plot(xpos, med, "o-", label="median")
    for c, mk, col, label in _FAIL_STYLE:
        fx = [xpos[vals.index(r[key])] for r in res.rows if _category(r) == c and r.get(key) in vals]
        if fx:
            ax.scatter(fx, [0.0] * len(fx), marker=mk, color=col, zorder=3,
                       facecolors="none" if mk in ("^", "s", "o") else None, label=f"{label} ({len(fx)})")
    if not numeric:
        ax.set_xticks(xpos, [_fmt(v) for v in vals])
    ax.set_xlabel(key + (" [s]" if key == "t_final" else ""))
    lb = [(xpos[vals.index(r[key])], _payload(r)) for r in res.rows if _category(r) == "lower_bound" and r.get(key) in vals]
    if lb:
        ax.scatter(*zip(*lb), marker="o", s=60, facecolors="none", edgecolors="k", zorder=3,
                   label=f"verified, not converged: a lower bound ({len(lb)})")
    ax.set_ylabel("payload [kg] (verified points)")
    ax.set_title(f"{name}: payload against {key}")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="best")
    return fig
