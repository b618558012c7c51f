"""The grid of a sweep: its axes (problem-file keys by their dotted paths, and the goal tip
point), their values as the command line gives them, and the problem data of each point."""
from __future__ import annotations

import copy
import itertools
import json
import math
import re
from typing import Any, Iterable, Mapping, Sequence

from ..problem_file import tomllib
from .errors import SweepError

__all__ = ["GOAL_AXES", "goal_grid", "parse_goal_grid", "parse_values", "parse_set", "point_data", "grid_axes",
           "grid_points"]


#: The two axes of the goal tip point [m].
GOAL_AXES = ("goal_x", "goal_y")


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


def point_data(data: dict, point: Mapping[str, Any]) -> dict:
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


def grid_axes(grid: Mapping[str, Sequence[Any]]) -> list:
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


def grid_points(axes: list) -> list:
    """[(key, {axis: value})] of the Cartesian product, in grid order (the last axis fastest)."""
    widths = [len(str(len(v) - 1)) for _, v in axes]
    out = []
    for idx in itertools.product(*(range(len(v)) for _, v in axes)):
        key = "p" + "_".join(f"{i:0{w}d}" for i, w in zip(idx, widths))
        out.append((key, {k: v[i] for (k, v), i in zip(axes, idx)}))
    return out
