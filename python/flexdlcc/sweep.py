"""Payload maps and design sweeps: one solve per point of a grid, on a local process pool or a
Dask cluster, every point saved as it finishes, a rerun resuming where the last one stopped.

    sweep("arm.toml", {"goal_x": xs, "goal_y": ys, "t_final": [0.8, 1.0]}, out="map")

The grid is the Cartesian product of its axes, each a problem-file key and its values:

  goal_x, goal_y     the goal tip point [m] (together; the file's [goal] becomes tip = [x, y],
                     its elbow kept when the file gives one, else "nearest": the inverse
                     kinematics branch nearest to the start); a point out of reach is a row
                     with status 'unreachable'
  t_final            [s], or any other key of the problem file by its dotted path:
                     "arm.links[0].EI", "arm.links[*].EI" (every link), "motors.stall_torque",
                     "constraints.d_max", "solver.max_iterations", ...

The output folder `out`:

  sweep.json                  the sweep definition (problem data, axes, solver settings); a
                              rerun with another definition is refused (SweepDefinitionError)
  points/<key>/row.json       the point's summary row; its presence marks the point done
  points/<key>/result.json    + trajectory.npz, trajectory.csv: Result.save of the solve
  summary.csv, summary.parquet  one row per grid point (SUMMARY_COLUMNS; parquet needs pyarrow)
  payload_map.png ...         the figures (plot_sweep; the CLI writes them)

A point is written into a temporary folder and renamed into place, so a run killed at any
moment leaves either a complete point or none; a rerun skips the complete ones and solves
the others. A task is a pure function of (problem data, point): a retried task (Dask retries
the tasks of a killed worker) finds the point done, or writes the same result. Points whose
solve fails are rows too: status 'unreachable' (goal out of reach), 'invalid' (the point's
problem is refused, e.g. the motors cannot hold the arm there), 'error' (an exception in
the solve, message naming it), or the Result's status ('converged', 'max_iterations',
'lp_infeasible', 'not_verified', ...). The summary of an interrupted run lists the points
not yet solved with status 'pending'.

dask.distributed (client=) and pyarrow (summary.parquet) are optional:
pip install flexdlcc[sweep].
"""
from __future__ import annotations

import concurrent.futures as cf
import copy
import csv
import hashlib
import itertools
import json
import logging
import math
import multiprocessing
import os
import re
import shutil
import signal
import sys
import time
import uuid
import warnings
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from . import solver as solver_package
from .plotting import require_matplotlib
from .problem_file import ProblemFile, ProblemFileError, parse_problem, read_problem_data, tomllib
from .serialise import plain_data, write_json_atomic
from .solver import SolverOptions
from .solver.progress import Progress, clock

__all__ = ["sweep", "solve_point", "load_sweep", "plot_sweep", "goal_grid", "SweepResult", "SweepError",
           "SweepDefinitionError", "SUMMARY_COLUMNS", "GOAL_AXES", "binding_constraints",
           "parse_goal_grid", "parse_values", "parse_set"]

_log = logging.getLogger("flexdlcc")

#: The two axes of the goal tip point [m].
GOAL_AXES = ("goal_x", "goal_y")
#: Columns of the summary after the point's key and its axes: payload [kg], payload inertia
#: [kg m^2], seconds [s] of the point's task (solve, verification, saving).
SUMMARY_COLUMNS = ("status", "verified", "payload_mass", "payload_inertia", "binding", "iterations", "seconds",
                   "message")
#: Relative margin within which a constraint counts as binding at the returned optimum.
BIND_RTOL = 0.01
FORMAT = "flexdlcc-sweep/1"
INSTALL_HINT = "pip install flexdlcc[sweep]"
#: Restarts of a local process pool whose worker died (killed, out of memory) before the
#: points still unfinished are left as 'error' rows (not saved: a rerun solves them).
POOL_RESTARTS = 3
PROGRESS_INTERVAL = 15.0  # [s] between two progress lines on a stream that is no terminal


class SweepError(ValueError):
    """A sweep that cannot run: a bad grid (the message names the axis or option and the
    allowed form)."""


class SweepDefinitionError(SweepError):
    """The output folder holds another sweep (its sweep.json differs from this definition)."""


@dataclass
class SweepResult:
    """Outcome of sweep(): out (the output folder), axes ((key, values) in grid order), rows
    (one dict per grid point, grid order: 'key', the axes, then SUMMARY_COLUMNS), computed
    (points solved by this run), skipped (points found finished in `out` and not solved
    again), files (summary and figures written)."""

    out: str
    axes: list
    rows: list
    computed: int = 0
    skipped: int = 0
    files: list = field(default_factory=list)

    @property
    def counts(self) -> dict:
        """Number of rows per status."""
        c: dict = {}
        for r in self.rows:
            c[r["status"]] = c.get(r["status"], 0) + 1
        return c

    @property
    def complete(self) -> bool:
        """Every point has a saved row (none pending or lost to a dead worker)."""
        return all(r.get("saved", True) and r["status"] != "pending" for r in self.rows)

    def __repr__(self) -> str:
        return (f"SweepResult(out={self.out!r}, points={len(self.rows)}, counts={self.counts}, "
                f"computed={self.computed}, skipped={self.skipped})")


# ---- grid ------------------------------------------------------------------------------------
def goal_grid(x0: float, x1: float, nx: int, y0: float, y1: float, ny: int) -> dict:
    """The goal axes of a workspace map: nx tip x values from x0 to x1 [m] and ny y values
    from y0 to y1 [m], evenly spaced, ends included ({"goal_x": [...], "goal_y": [...]})."""
    return {"goal_x": _linspace(x0, x1, nx, "goal_x"), "goal_y": _linspace(y0, y1, ny, "goal_y")}


def _linspace(a: float, b: float, n: int, name: str) -> list:
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise SweepError(f"{name}: the number of values must be an integer >= 1, got {n!r}")
    for v in (a, b):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SweepError(f"{name}: the range ends must be finite numbers, got {v!r}")
    if n == 1:
        if a != b:
            raise SweepError(f"{name}: one value from {a:g} to {b:g}: give the same start and end, or more values")
        return [float(a)]
    return [float(a + (b - a) * i / (n - 1)) for i in range(n)]


_RANGE = re.compile(r"^\s*([^:]+):([^:]+):([^:]+)\s*$")


def _number(text: str, option: str, form: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise SweepError(f"{option}: {text.strip()!r} is not a number; expected {form}") from None
    if not math.isfinite(v):
        raise SweepError(f"{option}: {text.strip()!r} is not finite; expected {form}")
    return v


def _range(text: str, option: str, form: str) -> list:
    m = _RANGE.match(text)
    if not m:
        raise SweepError(f"{option}: {text.strip()!r} is not a range; expected {form}")
    a, b = (_number(m.group(i), option, form) for i in (1, 2))
    try:
        n = int(m.group(3))
    except ValueError:
        raise SweepError(f"{option}: the count {m.group(3).strip()!r} is not an integer; expected {form}") from None
    try:
        return _linspace(a, b, n, option)
    except SweepError as exc:
        raise SweepError(f"{exc}; expected {form}") from None


GOAL_GRID_FORM = "X0:X1:NX,Y0:Y1:NY (tip x and y ranges in m, NX and NY values, e.g. 0.2:1.8:10,-0.5:1.5:10)"


def parse_goal_grid(text: str, option: str = "--goal-grid") -> dict:
    """The goal axes from 'X0:X1:NX,Y0:Y1:NY' (tip ranges [m], counts >= 1); SweepError
    naming `option` and the allowed form otherwise."""
    parts = text.split(",")
    if len(parts) != 2:
        raise SweepError(f"{option} {text!r}: expected two ranges, {GOAL_GRID_FORM}")
    xs, ys = (_range(p, option, GOAL_GRID_FORM) for p in parts)
    return {"goal_x": xs, "goal_y": ys}


def _split_top(text: str) -> list:
    """Split at commas outside brackets and quotes."""
    out, depth, quote, cur = [], 0, None, ""
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(cur)
            cur = ""
            continue
        cur += ch
    out.append(cur)
    return out


VALUES_FORM = ("comma-separated values (numbers, true/false, TOML strings or arrays) or a range "
               "START:STOP:COUNT, e.g. 0.6,0.8,1.0 or 0.5:1.5:5")


def _scalar(text: str, option: str) -> Any:
    s = text.strip()
    if not s:
        raise SweepError(f"{option}: an empty value; expected {VALUES_FORM}")
    try:
        return tomllib.loads(f"v = {s}")["v"]
    except tomllib.TOMLDecodeError:
        if re.fullmatch(r"[A-Za-z_][\w.\-]*", s):
            return s  # a bare word: a string ("rk4", "up")
        raise SweepError(f"{option}: cannot read the value {s!r}; expected {VALUES_FORM}") from None


def parse_values(text: str, option: str) -> list:
    """Axis values from the command line: 'V1,V2,...' (TOML numbers, booleans, strings,
    arrays; a bare word is a string) or a range 'START:STOP:COUNT' (evenly spaced, ends
    included). SweepError naming `option` and the allowed form otherwise."""
    if _RANGE.match(text) and "[" not in text and '"' not in text:
        return _range(text, option, VALUES_FORM)
    return [_scalar(p, option) for p in _split_top(text)]


SET_FORM = "KEY=VALUES with KEY a problem-file key by its dotted path (e.g. arm.links[0].EI=1,2,4)"


def parse_set(text: str, option: str = "--set") -> tuple:
    """(key, values) from 'KEY=V1,V2,...' or 'KEY=START:STOP:COUNT' (see parse_values)."""
    if "=" not in text:
        raise SweepError(f"{option} {text!r}: expected {SET_FORM}")
    key, _, vals = text.partition("=")
    key = key.strip()
    _path(key, option)
    return key, parse_values(vals, f"{option} {key}")


_SEG = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[(?:\d+|\*)\])*)$")


def _path(key: str, where: str = "grid") -> list:
    """A dotted key as [(name, [index or '*', ...]), ...]."""
    if not isinstance(key, str) or not key:
        raise SweepError(f"{where}: axis {key!r}: expected a problem-file key by its dotted path "
                         "(e.g. t_final, arm.links[0].EI, constraints.d_max)")
    out = []
    for seg in key.split("."):
        m = _SEG.match(seg)
        if not m:
            raise SweepError(f"{where}: axis {key!r}: {seg!r} is not a key name with optional [index] or [*] "
                             "(e.g. arm.links[0].EI, arm.links[*].EI, motors[1].stall_torque)")
        idx = [i if i == "*" else int(i) for i in re.findall(r"\[(\d+|\*)\]", m.group(2))]
        out.append((m.group(1), idx))
    return out


def _set(data: dict, key: str, value: Any) -> None:
    """Set the dotted key in the problem data (tables made when missing; list items must exist)."""
    segs = _path(key)
    targets = [data]
    for si, (name, idx) in enumerate(segs):
        last = si == len(segs) - 1
        nxt = []
        for t in targets:
            if not isinstance(t, dict):
                raise SweepError(f"axis {key!r}: {name!r} is inside a value that is no table")
            if last and not idx:
                t[name] = copy.deepcopy(value)
                continue
            if name not in t:
                if idx:
                    raise SweepError(f"axis {key!r}: the problem has no {name!r} to index")
                t[name] = {}
            cur = [t[name]]
            for k, i in enumerate(idx):
                new = []
                for c in cur:
                    if not isinstance(c, list):
                        raise SweepError(f"axis {key!r}: {name!r} is not an array of tables, cannot index it")
                    if i == "*":
                        picks = list(range(len(c)))
                    elif i < len(c):
                        picks = [i]
                    else:
                        raise SweepError(f"axis {key!r}: index {i} is out of range ({name!r} has {len(c)} entries)")
                    if last and k == len(idx) - 1:
                        for j in picks:
                            c[j] = copy.deepcopy(value)
                    else:
                        new += [c[j] for j in picks]
                cur = new
            nxt += cur
        targets = nxt


def _point_data(data: dict, point: Mapping[str, Any]) -> dict:
    """The problem data of one grid point: the base data with the point's values set."""
    d = copy.deepcopy(data)
    for key, v in point.items():
        if key in GOAL_AXES:
            continue
        _set(d, key, v)
    if GOAL_AXES[0] in point:
        g = d.get("goal")
        elbow = g.get("elbow", "nearest") if isinstance(g, dict) and "tip" in g else "nearest"
        d["goal"] = {"tip": [float(point["goal_x"]), float(point["goal_y"])], "elbow": elbow}
    return d


def _json_value(v: Any, key: str) -> Any:
    try:
        s = json.dumps(v, allow_nan=False)
    except (TypeError, ValueError):
        raise SweepError(f"axis {key!r}: value {v!r} is not a number, boolean, string or array of them") from None
    return json.loads(s)


def _axes(grid: Mapping[str, Sequence[Any]]) -> list:
    """[(key, [values])] in the grid's order, checked."""
    if not isinstance(grid, Mapping) or not grid:
        raise SweepError("grid: expected a non-empty mapping {axis key: values}, e.g. "
                         "{'goal_x': [...], 'goal_y': [...], 't_final': [0.8, 1.0]}")
    axes = []
    for key, values in grid.items():
        if key not in GOAL_AXES:
            _path(key)
        if isinstance(values, (str, bytes)) or not isinstance(values, Iterable):
            raise SweepError(f"grid: axis {key!r}: expected a sequence of values, got {values!r}")
        vals = [_json_value(v.item() if hasattr(v, "item") else v, key) for v in values]
        if not vals:
            raise SweepError(f"grid: axis {key!r} has no values")
        if key in GOAL_AXES:
            for v in vals:
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise SweepError(f"grid: axis {key!r}: the goal tip coordinates must be numbers [m], got {v!r}")
            vals = [float(v) for v in vals]
        if len({json.dumps(v) for v in vals}) != len(vals):
            raise SweepError(f"grid: axis {key!r} repeats a value: {vals}")
        axes.append((key, vals))
    keys = [k for k, _ in axes]
    if (GOAL_AXES[0] in keys) != (GOAL_AXES[1] in keys):
        raise SweepError("grid: goal_x and goal_y go together (the goal tip point [m]); give both")
    return axes


def _points(axes: list) -> list:
    """[(key, {axis: value})] of the Cartesian product, in grid order (the last axis fastest)."""
    widths = [len(str(len(v) - 1)) for _, v in axes]
    out = []
    for idx in itertools.product(*(range(len(v)) for _, v in axes)):
        key = "p" + "_".join(f"{i:0{w}d}" for i, w in zip(idx, widths))
        out.append((key, {k: v[i] for (k, v), i in zip(axes, idx)}))
    return out


# ---- one point -------------------------------------------------------------------------------
def binding_constraints(problem: Any, result: Any) -> str:
    """The constraint families that bind at a result, '+'-joined in a fixed order (names
    of flexdlcc.solver.engines.ROW_GROUPS, and payload_max / slcc for the payload bounds): for
    an infeasible LP, those blamed for it; otherwise those within BIND_RTOL (1 %) of their bound along the
    returned trajectory: torque_speed (worst motor-bound margin of the verification within 1 %
    of the smallest stall torque), tip_deflection (peak tip deflection >= 99 % of d_max),
    joint_speed, joint_position (within 1 % of the bound, joint range or 1 rad), deflection
    (modal coordinates), payload_max and slcc (the payload at the bound). '' when none."""
    if result.status == "lp_infeasible":
        return "+".join(result.infeasible_groups) or "combination"
    v = result.verification
    fam = []
    n, n1 = problem.arm.n_links, problem.arm.n_coordinates
    X = np.asarray(result.states, dtype=float)
    if problem.torque_limits and v is not None and math.isfinite(v.worst_torque_violation) and \
            v.worst_torque_violation >= -BIND_RTOL * float(problem.K1.min()):
        fam.append("torque_speed")
    if X.ndim == 2 and X.shape[1] == 2 * n1:
        q, qd, d = X[:, :n], X[:, n1:n1 + n], X[:, n:n1]
        lo, hi = problem.q_lower, problem.q_upper
        span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
        if np.any(np.isfinite(hi) & (q.max(axis=0) >= hi - BIND_RTOL * span)) or \
                np.any(np.isfinite(lo) & (q.min(axis=0) <= lo + BIND_RTOL * span)):
            fam.append("joint_position")
        if np.any(np.isfinite(problem.qd_max) & (np.abs(qd).max(axis=0) >= (1 - BIND_RTOL) * problem.qd_max)):
            fam.append("joint_speed")
        if d.size and np.any(np.isfinite(problem.delta_max) &
                             (np.abs(d).max(axis=0) >= (1 - BIND_RTOL) * problem.delta_max)):
            fam.append("deflection")
    if problem.d_max is not None and v is not None and math.isfinite(v.peak_tip_deflection) and \
            v.peak_tip_deflection >= (1 - BIND_RTOL) * problem.d_max:
        fam.append("tip_deflection")
    mp = result.payload_mass
    if problem.payload_max is not None and math.isfinite(mp) and mp >= problem.payload_max * (1 - 1e-6):
        fam.append("payload_max")
    if math.isfinite(problem.slcc) and math.isfinite(mp) and mp >= problem.slcc * (1 - 1e-3):
        fam.append("slcc")
    return "+".join(fam)


def _row(key: str, point: Mapping[str, Any], status: str, message: str, seconds: float, **kw: Any) -> dict:
    r = {"key": key, **point, "status": status, "verified": kw.get("verified", False),
         "payload_mass": kw.get("payload_mass"), "payload_inertia": kw.get("payload_inertia"),
         "binding": kw.get("binding", ""), "iterations": kw.get("iterations", 0),
         "seconds": seconds, "message": message}
    return plain_data(r)


def _read_row(folder: str) -> dict | None:
    try:
        with open(os.path.join(folder, "row.json")) as f:
            r = json.load(f)
        return r if isinstance(r, dict) and "status" in r else None
    except (OSError, ValueError):
        return None


def solve_point(data: dict, point: Mapping[str, Any], key: str, out: str, solver: Mapping[str, Any] | None = None,
                source: str = "<sweep>") -> dict:
    """Solve one grid point and save it as out/points/<key> (the task of a sweep, run by a
    pool process or a Dask worker). data: the problem file's data (parsed TOML); point:
    {axis key: value}; solver: SolverOptions fields over the file's [solver] (progress off;
    threads 1 unless given). Returns the point's summary row.

    Idempotent: a point already saved is read back, not solved again; the point is written
    into a temporary folder and renamed into place (when another attempt got there first,
    its result stays and this one is dropped). A point interrupted by Ctrl-C (status
    'interrupted') is returned unsaved (the row has saved = False), to be solved by a rerun."""
    folder = os.path.join(out, "points", key)
    done = _read_row(folder)
    if done is not None:
        return done
    t0 = time.perf_counter()
    result = problem = None
    try:
        d = _point_data(data, point)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                pf = parse_problem(d, source)
            except ProblemFileError as exc:
                msg = str(exc)
                status = "unreachable" if "out of reach" in msg else "invalid"
                row = _row(key, point, status, msg, time.perf_counter() - t0)
                pf = None
            if pf is not None:
                problem = pf.problem
                opts = {"threads": 1, **pf.solver, **dict(solver or {})}
                opts["progress"] = False
                result = solver_package.solve(problem, SolverOptions(**opts))  # looked up when called
    except Exception as exc:  # noqa: BLE001 - any failure of one point is a row, not a hole
        row = _row(key, point, "error", f"{type(exc).__name__}: {exc}", time.perf_counter() - t0)
        result = None
    if result is not None:
        if result.status == "interrupted":
            r = _row(key, point, "interrupted", result.message, time.perf_counter() - t0)
            r["saved"] = False
            return r
        try:
            binding = binding_constraints(problem, result)
        except Exception as exc:  # noqa: BLE001 - a row without the binding family rather than none
            binding = f"? ({type(exc).__name__})"
        row = _row(key, point, result.status, result.message, result.solve_seconds, verified=result.verified,
                   payload_mass=result.payload_mass, payload_inertia=result.payload_inertia, binding=binding,
                   iterations=result.iterations)
    points = os.path.join(out, "points")
    os.makedirs(points, exist_ok=True)
    tmp = os.path.join(points, f".tmp-{key}-{uuid.uuid4().hex[:10]}")
    try:
        os.makedirs(tmp)
        if result is not None:
            result.save(tmp)
        write_json_atomic(os.path.join(tmp, "row.json"), row)
        if os.path.isdir(folder) and _read_row(folder) is None:
            shutil.rmtree(folder, ignore_errors=True)  # a folder without its row: not a finished point
        try:
            os.rename(tmp, folder)
        except OSError:
            other = _read_row(folder)
            if other is None:
                raise
            return other  # another attempt of this point finished first: its result stands
    finally:
        if os.path.isdir(tmp):
            shutil.rmtree(tmp, ignore_errors=True)
    return row


def _remove_half_written(points: str) -> None:
    """Remove the temporary folders in points/ of point attempts that died before their rename
    (a killed process or worker: its finally never ran). Called before a run and after one has
    finished every point, when no attempt of this sweep is still writing."""
    for name in os.listdir(points):
        if name.startswith(".tmp-"):
            shutil.rmtree(os.path.join(points, name), ignore_errors=True)


# ---- definition, summary -----------------------------------------------------------------------
def _load_data(problem: Any) -> tuple:
    """(data, source) from a problem file path, its parsed data (dict) or a ProblemFile."""
    if isinstance(problem, ProblemFile):
        return copy.deepcopy(problem.data), problem.path
    if isinstance(problem, Mapping):
        return copy.deepcopy(dict(problem)), "<problem>"
    if isinstance(problem, (str, os.PathLike)):
        src = os.fspath(problem)
        return read_problem_data(src), src
    raise SweepError(f"problem: expected a problem file path, its data (a dict of the parsed TOML) or a "
                     f"ProblemFile, got {type(problem).__name__} (a flexdlcc.Problem cannot be sent to worker "
                     "processes; describe it in a problem file)")


def _check(data: dict, source: str, axes: list, solver: dict) -> None:
    """Refuse, before anything runs, a base problem or an axis value the problem file refuses
    (an unreachable goal excepted: that is a row of the map)."""
    def parse(d: dict, what: str) -> Any:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return parse_problem(d, source)
        except ProblemFileError as exc:
            if "out of reach" not in str(exc):
                raise ProblemFileError(f"{exc}{what}") from None
        return None
    pf = parse(data, "")
    for key, values in axes:
        if key in GOAL_AXES:
            continue
        for v in values:
            parse(_point_data(data, {key: v}), f" (grid axis {key} = {json.dumps(v)})")
    base = (pf.solver if pf is not None else {})
    try:
        SolverOptions(**{**base, **solver, "progress": False})
    except (TypeError, ValueError) as exc:
        raise SweepError(f"solver: {exc}") from None


def _definition(data: dict, source: str, axes: list, solver: dict) -> dict:
    return json.loads(json.dumps(plain_data({"format": FORMAT, "problem": data, "axes": [[k, v] for k, v in axes],
                                         "solver": solver, "source": source}), default=str))


def _differences(old: dict, new: dict) -> list:
    out = []
    for k in ("format", "problem", "axes", "solver"):
        if old.get(k) != new.get(k):
            if k == "axes":
                ok = [a[0] for a in old.get("axes") or []]
                nk = [a[0] for a in new["axes"]]
                out.append(f"the axes ({', '.join(ok)} there, {', '.join(nk)} here)" if ok != nk else
                           "the axis values")
            elif k == "problem":
                keys = sorted({*(old.get(k) or {}), *new[k]})
                diff = [x for x in keys if (old.get(k) or {}).get(x) != new[k].get(x)]
                out.append("the problem (" + ", ".join(f"[{x}]" if isinstance(new[k].get(x, old[k].get(x)), dict)
                                                      else x for x in diff) + ")")
            else:
                out.append(f"{k} ({json.dumps(old.get(k))} there, {json.dumps(new.get(k))} here)")
    return out


def _csv_value(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return v


def write_summary(out: str, axes: list, rows: list) -> list:
    """Write out/summary.csv and (with pyarrow) out/summary.parquet, each atomically; returns
    the files written. Columns: key, the axes, SUMMARY_COLUMNS."""
    cols = ["key"] + [k for k, _ in axes] + list(SUMMARY_COLUMNS)
    files = []
    path = os.path.join(out, "summary.csv")
    tmp = f"{path}.{uuid.uuid4().hex[:8]}.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow([_csv_value(r.get(c)) for c in cols])
    os.replace(tmp, path)
    files.append(path)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        _log.warning("sweep: summary.parquet not written: it needs pyarrow (%s)", INSTALL_HINT)
        return files
    arrays = {}
    for c in cols:
        vals = [r.get(c) for r in rows]
        present = [v for v in vals if v is not None]
        if c == "verified" or (present and all(isinstance(v, bool) for v in present)):
            arrays[c] = pa.array(vals, type=pa.bool_())
        elif c == "iterations" or (present and all(isinstance(v, int) and not isinstance(v, bool) for v in present)):
            arrays[c] = pa.array(vals, type=pa.int64())
        elif present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present) or \
                c in ("payload_mass", "payload_inertia", "seconds"):
            arrays[c] = pa.array([None if v is None else float(v) for v in vals], type=pa.float64())
        else:
            arrays[c] = pa.array([None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in vals],
                                 type=pa.string())
    path = os.path.join(out, "summary.parquet")
    tmp = f"{path}.{uuid.uuid4().hex[:8]}.tmp"
    pq.write_table(pa.table(arrays), tmp)
    os.replace(tmp, path)
    files.append(path)
    return files


def load_sweep(out: str) -> SweepResult:
    """The sweep saved in folder `out`: its axes and a row per grid point (status 'pending'
    for a point not finished)."""
    try:
        with open(os.path.join(out, "sweep.json")) as f:
            d = json.load(f)
    except (OSError, ValueError) as exc:
        raise SweepError(f"{out}: not a sweep folder (no readable sweep.json: {exc})") from None
    axes = [(k, v) for k, v in d["axes"]]
    rows = []
    for key, point in _points(axes):
        r = _read_row(os.path.join(out, "points", key))
        rows.append(r if r is not None else _pending(key, point))
    return SweepResult(out, axes, rows)


def _pending(key: str, point: dict) -> dict:
    return _row(key, point, "pending", "not solved yet (the run stopped first); a rerun with the same "
                                       "output folder solves it", 0.0)


# ---- progress --------------------------------------------------------------------------------
class _SweepProgress:
    """Points finished (ok: converged and verified; failed: any other row) / running and an
    ETA, on stderr: a tqdm bar on a terminal, else a line every PROGRESS_INTERVAL s (and at the
    start and end); nothing for setting False (see SolverOptions.progress)."""

    def __init__(self, setting: bool | None, total: int, rows: list, slots: int) -> None:
        self.mode = Progress.display_mode(setting)
        self.total, self.slots = total, max(1, slots)
        self.ok = sum(_ok(r) for r in rows)
        self.failed = len(rows) - self.ok
        self.n0 = self.n = len(rows)
        self.t0 = self.last = time.perf_counter()
        self.bar = None
        what = f"{total} points, {self.n0} finished before, {total - self.n0} to solve on {self.slots} workers"
        _log.info("sweep: %s", what)
        if self.mode == "bar":
            from tqdm.auto import tqdm
            self.bar = tqdm(total=total, initial=self.n0, desc="sweep", unit="pt", file=sys.stderr,
                            dynamic_ncols=True, leave=True, mininterval=0.2,
                            bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}{postfix}]")
            self._postfix()
        elif self.mode == "lines":
            self._line(f"started: {what}")

    def _running(self) -> int:
        return min(self.slots, self.total - self.n)

    def _state(self) -> str:
        return f"{self.ok} ok, {self.failed} failed, {self._running()} running"

    def _postfix(self, refresh: bool = True) -> None:
        self.bar.set_postfix_str(self._state(), refresh=refresh)

    def _line(self, text: str) -> None:
        print(f"flexdlcc: sweep: {text}", file=sys.stderr, flush=True)

    def update(self, row: dict) -> None:
        self.n += 1
        if _ok(row):
            self.ok += 1
        else:
            self.failed += 1
        _log.info("sweep: %s %s: %s, payload %s kg (%d/%d)", row["key"],
                  ", ".join(f"{k}={row[k]}" for k in row if k not in ("key", *SUMMARY_COLUMNS, "saved")),
                  row["status"], "-" if row.get("payload_mass") is None else f"{row['payload_mass']:.6g}",
                  self.n, self.total)
        if self.bar is not None:
            self._postfix(refresh=False)
            self.bar.update(1)
        elif self.mode == "lines":
            now = time.perf_counter()
            if now - self.last >= PROGRESS_INTERVAL:
                self.last = now
                self._line(f"{self.n}/{self.total} points ({self._state()}), {self._times(now)}")

    def _times(self, now: float, eta: bool = True) -> str:
        spent = now - self.t0
        solved = self.n - self.n0
        left = spent / solved * (self.total - self.n) if solved and eta else math.nan
        return f"{clock(spent)} spent" + (f", about {clock(left)} left" if math.isfinite(left) else "")

    def close(self, stopped: bool = False) -> None:
        text = f"{'stopped' if stopped else 'ended'}: {self.n}/{self.total} points ({self.ok} ok, {self.failed} failed)"
        _log.info("sweep: %s", text)
        if self.bar is not None:
            self.bar.close()
        elif self.mode == "lines":
            self._line(f"{text}, {self._times(time.perf_counter(), eta=stopped)}")


def _ok(row: dict) -> bool:
    return row.get("status") == "converged" and bool(row.get("verified"))


# ---- execution -------------------------------------------------------------------------------
def _ignore_sigint() -> None:
    """Pool processes leave Ctrl-C to the parent, which stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_local(tasks: list, workers: int, on_row: Callable, mp_context: Any, started: Callable) -> None:
    """Run the tasks on a process pool; started() once its processes exist (with the fork
    start method they are forked at the first submit: before the progress display starts
    tqdm's monitor thread, so that no process forks with other threads running)."""
    ctx = multiprocessing.get_context(mp_context) if isinstance(mp_context, str) else mp_context
    pending = {key: args for key, args in tasks}
    restarts = 0
    while pending:
        ex = cf.ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=ctx,
                                    initializer=_ignore_sigint)
        broken = False
        try:
            futs = {ex.submit(solve_point, *args): key for key, args in pending.items()}
            started()
            for f in cf.as_completed(futs):
                key = futs[f]
                try:
                    row = f.result()
                except BrokenProcessPool:
                    broken = True
                    continue
                except Exception as exc:  # noqa: BLE001 - e.g. a disk error while saving: a row, not saved
                    row = _lost(pending[key], exc)
                del pending[key]
                on_row(row)
        except BaseException:
            procs = list((getattr(ex, "_processes", None) or {}).values())  # shutdown() forgets them
            for p in procs:
                p.terminate()  # a point cut short leaves no trace (written into a temporary folder)
            ex.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                p.join(5)
            raise
        ex.shutdown(wait=True)
        if broken and pending:
            restarts += 1
            _log.warning("sweep: a pool process died (killed or out of memory); %s %d unfinished points",
                         "restarting the pool for" if restarts <= POOL_RESTARTS else "giving up on", len(pending))
            if restarts > POOL_RESTARTS:
                for key, args in list(pending.items()):
                    del pending[key]
                    on_row(_lost(args, RuntimeError(f"the pool process died {restarts} times")))


def _lost(args: tuple, exc: BaseException) -> dict:
    """The row of a point whose task did not return (not saved: a rerun solves it)."""
    _, point, key = args[:3]
    r = _row(key, point, "error", f"{type(exc).__name__}: {exc} (not saved: a rerun solves this point)", 0.0)
    r["saved"] = False
    return r


def _run_dask(client: Any, tasks: list, on_row: Callable, tag: str) -> None:
    try:
        from distributed import as_completed
    except ImportError:  # pragma: no cover - a client without distributed cannot exist
        raise SweepError(f"client=: dask.distributed is not installed ({INSTALL_HINT})") from None
    run = uuid.uuid4().hex[:8]
    futs = {}
    for key, args in tasks:
        f = client.submit(solve_point, *args, key=f"flexdlcc-sweep-{tag}-{run}-{key}", pure=False)
        futs[f] = (key, args)
    try:
        for f in as_completed(list(futs)):
            key, args = futs[f]
            try:
                row = f.result()
            except Exception as exc:  # noqa: BLE001 - KilledWorker after repeated worker deaths, ...
                row = _lost(args, exc)
            on_row(row)
            f.release()
    except BaseException:
        client.cancel(list(futs))
        raise


def _slots(client: Any, workers: int) -> int:
    if client is None:
        return workers
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:  # noqa: BLE001 - only for the progress display
        return 1


def sweep(problem: Any, grid: Mapping[str, Sequence[Any]], out: str, *, solver: Mapping[str, Any] | None = None,
          workers: int | None = None, client: Any = None, progress: bool | None = None, figures: bool = False,
          formats: Sequence[str] = ("png",), mp_context: Any = None) -> SweepResult:
    """Solve `problem` at every point of `grid` and save each point and the summary in `out`.

    problem: a problem file path (TOML), its data (dict) or a ProblemFile; grid: {axis key:
    values}, the Cartesian product of the axes (see the module docstring: goal_x/goal_y [m],
    t_final [s], any problem-file key by its dotted path; goal_grid() makes the goal axes);
    out: the output folder (made if missing; a folder of an earlier run of this same sweep is
    resumed: its finished points are kept, the others solved); solver: SolverOptions fields
    over the file's [solver] (progress is always off inside the tasks, threads 1 unless given);
    workers: processes of the local pool (default os.cpu_count()); client: a
    dask.distributed.Client to run the tasks on its cluster instead (its workers need flexdlcc
    and must see `out` at the same path, e.g. a shared file system); progress: None (a bar on a
    terminal, else a line every 15 s on stderr), True (the bar), False (nothing); figures: also
    write plot_sweep's figures in `formats` into `out`; mp_context: the multiprocessing start
    method of the pool (None: the platform's default).

    Raises SweepError (a bad grid), SweepDefinitionError (out holds another sweep) or
    flexdlcc.problem_file.ProblemFileError (the problem or an axis value is refused) before
    anything is solved. On KeyboardInterrupt the pool is stopped, the summary written with the
    unfinished points 'pending', and the interrupt raised again. Returns a SweepResult."""
    data, source = _load_data(problem)
    axes = _axes(grid)
    solver = dict(solver or {})
    for k in ("progress", "callback"):
        if k in solver:
            raise SweepError(f"solver: {k!r} cannot be set for the tasks of a sweep (progress is the sweep's own)")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise SweepError(f"workers must be an integer >= 1, got {workers!r}")
    if client is not None and workers is not None:
        raise SweepError("give workers (a local pool) or client (a Dask cluster), not both")
    if client is not None and not (hasattr(client, "submit") and hasattr(client, "nthreads")):
        raise SweepError(f"client must be a dask.distributed.Client, got {type(client).__name__}")
    _check(data, source, axes, solver)
    out = os.path.abspath(os.fspath(out))
    if os.path.exists(out) and not os.path.isdir(out):
        raise SweepError(f"out {out}: exists and is not a folder")
    definition = _definition(data, source, axes, solver)
    spath = os.path.join(out, "sweep.json")
    if os.path.exists(spath):
        try:
            with open(spath) as f:
                old = json.load(f)
        except (OSError, ValueError) as exc:
            raise SweepDefinitionError(f"{spath}: cannot read the sweep definition of the earlier run ({exc}); "
                                       "use another output folder") from None
        diff = _differences(old, definition)
        if diff:
            raise SweepDefinitionError(f"{out} holds another sweep: its sweep.json differs from this one in "
                                       f"{'; '.join(diff)}; use another output folder (or remove {out})")
    else:
        os.makedirs(out, exist_ok=True)
        write_json_atomic(spath, definition)
    pdir = os.path.join(out, "points")
    os.makedirs(pdir, exist_ok=True)
    _remove_half_written(pdir)  # what a killed run left

    points = _points(axes)
    rows: dict = {}
    todo = []
    for key, point in points:
        r = _read_row(os.path.join(pdir, key))
        if r is not None:
            rows[key] = r
        else:
            todo.append((key, (data, point, key, out, solver, source)))
    skipped = len(rows)
    workers = workers or os.cpu_count() or 1
    computed = 0
    bar: list = []  # the progress display, made once the pool has started (see _run_local)

    def start() -> None:
        if not bar:
            bar.append(_SweepProgress(progress, len(points), list(rows.values()),
                                      min(_slots(client, workers), max(1, len(todo)))))

    def on_row(row: dict) -> None:
        nonlocal computed
        rows[row["key"]] = row
        computed += 1
        start()
        bar[0].update(row)

    stopped = True
    try:
        if todo and client is not None:
            start()
            tag = hashlib.sha1(json.dumps(definition, sort_keys=True).encode()).hexdigest()[:10]
            _run_dask(client, todo, on_row, tag)
        elif todo:
            _run_local(todo, workers, on_row, mp_context, start)
        start()
        stopped = False
        _remove_half_written(pdir)  # what a worker killed mid-write left; its point ran again
    finally:
        start()
        bar[0].close(stopped)
        ordered = [rows.get(key) or _pending(key, point) for key, point in points]
        res = SweepResult(out, axes, ordered, computed=computed, skipped=skipped)
        res.files = write_summary(out, axes, [{k: v for k, v in r.items() if k != "saved"} for r in ordered])
    if figures:
        res.files += plot_sweep(res, formats=formats)
    return res


# ---- figures ---------------------------------------------------------------------------------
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
    if _ok(row):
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
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Rectangle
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
    names = [k for k, _ in res.axes]
    others = [k for k in names if k not in GOAL_AXES]
    files: list = []

    def save(fig: Any, stem: str) -> None:
        for fmt in formats:
            p = os.path.join(out, f"{stem}.{fmt}")
            fig.savefig(p, dpi=120)
            files.append(p)
        plt.close(fig)

    def pay(r: dict) -> float:
        return float(r["payload_mass"]) if _shown(r) else math.nan

    if GOAL_AXES[0] in axes:
        xs, ys = axes["goal_x"], axes["goal_y"]
        combos = list(itertools.product(*(axes[k] for k in others)))[:12]
        for combo in combos:
            fixed = dict(zip(others, combo))
            sel = [r for r in res.rows if all(json.dumps(r.get(k)) == json.dumps(v) for k, v in fixed.items())]
            P = np.full((len(ys), len(xs)), np.nan)
            B = np.full((len(ys), len(xs)), np.nan)
            families = sorted({r.get("binding") or "none" for r in sel if _shown(r)})
            cat = {}
            for r in sel:
                i, j = ys.index(r["goal_y"]), xs.index(r["goal_x"])
                P[i, j] = pay(r)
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
            ex_, ey_ = np.asarray(ex), np.asarray(ey)
            for ax in (a1, a2):
                for x, y in cat.get("lower_bound", []):  # hatched: verified, not converged
                    j, i = xs.index(x), ys.index(y)
                    ax.add_patch(Rectangle((ex_[j], ey_[i]), ex_[j + 1] - ex_[j], ey_[i + 1] - ey_[i], fill=False,
                                           hatch="///", edgecolor="w", lw=0, zorder=2))
                for c, mk, col, label in _FAIL_STYLE:
                    if cat.get(c):
                        p = np.array(cat[c])
                        ax.scatter(p[:, 0], p[:, 1], marker=mk, color=col, s=28, zorder=3,
                                   facecolors="none" if mk in ("^", "s", "o") else None, label=label)
                if reach is not None and "arm.links[*].length" not in axes and \
                        not any(k.startswith("arm.links") and k.endswith(".length") for k in axes):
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
            a1.set_title("payload of the verified points")
            a2.set_title("binding constraint family")
            marks = [Line2D([], [], marker=mk, color=col, ls="none", mfc="none" if mk in ("^", "s", "o") else col,
                            label=label) for c, mk, col, label in _FAIL_STYLE if cat.get(c)]
            if cat.get("lower_bound"):
                marks.insert(0, Patch(facecolor="0.6", hatch="///", edgecolor="w",
                                      label="verified, not converged:\na lower bound"))
            if start is not None:
                marks.append(Line2D([], [], marker="*", color="tab:orange", mec="k", ms=10, ls="none", label="start tip"))
            a2.legend(handles=handles + marks, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
            ok = sum(_ok(r) for r in sel)
            title = f"{name}: {ok}/{len(sel)} points converged and verified"
            if cat.get("lower_bound"):
                title += f", {len(cat['lower_bound'])} verified lower bounds"
            if fixed:
                title += " at " + ", ".join(f"{k} = {_fmt(v)}" for k, v in fixed.items())
            fig.suptitle(title)
            save(fig, "payload_map" + "".join(f"_{_slug(k)}={_slug(_fmt(v))}" for k, v in fixed.items()))

    for key in others:
        vals = axes[key]
        if len(vals) < 2:
            continue
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)
        xpos = [float(v) for v in vals] if numeric else list(range(len(vals)))
        rest = [k for k in names if k != key]
        groups: dict = {}
        for r in res.rows:
            groups.setdefault(json.dumps([r.get(k) for k in rest]), []).append(r)
        fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
        def ycurve(rs: list) -> list:
            by = {json.dumps(r.get(key)): pay(r) for r in rs}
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
        lb = [(xpos[vals.index(r[key])], pay(r)) for r in res.rows if _category(r) == "lower_bound" and r.get(key) in vals]
        if lb:
            ax.scatter(*zip(*lb), marker="o", s=60, facecolors="none", edgecolors="k", zorder=3,
                       label=f"verified, not converged: a lower bound ({len(lb)})")
        ax.set_ylabel("payload [kg] (verified points)")
        ax.set_title(f"{name}: payload against {key}")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
        save(fig, f"payload_vs_{_slug(key)}")
    return files
