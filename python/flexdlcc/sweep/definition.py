"""The definition of a sweep (problem data, axes, solver settings), checked before anything
runs, and the output folder it claims: a folder that holds another sweep is refused."""
from __future__ import annotations

import copy
import json
import os
import warnings
from typing import Any, Mapping

from ..problem_file import ProblemFile, ProblemFileError, parse_problem, read_problem_data
from ..serialise import plain_data, write_json_atomic
from ..solver import SolverOptions
from .errors import SweepDefinitionError, SweepError
from .grid import GOAL_AXES, point_data

__all__ = ["FORMAT", "load_data", "check_definition", "make_definition", "definition_differences", "claim_folder"]


FORMAT = "flexdlcc-sweep/1"


def load_data(problem: Any) -> tuple:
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


def check_definition(data: dict, source: str, axes: list, solver: dict) -> None:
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
            parse(point_data(data, {key: v}), f" (grid axis {key} = {json.dumps(v)})")
    base = (pf.solver if pf is not None else {})
    try:
        SolverOptions(**{**base, **solver, "progress": False})
    except (TypeError, ValueError) as exc:
        raise SweepError(f"solver: {exc}") from None


def make_definition(data: dict, source: str, axes: list, solver: dict) -> dict:
    """The sweep definition as sweep.json holds it (plain JSON data): format, problem data,
    axes, solver settings, source."""
    return json.loads(json.dumps(plain_data({"format": FORMAT, "problem": data, "axes": [[k, v] for k, v in axes],
                                         "solver": solver, "source": source}), default=str))


def definition_differences(old: dict, new: dict) -> list:
    """What differs between two sweep definitions (an earlier run's `old`, this one's `new`),
    in words; [] when they define the same sweep."""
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


def claim_folder(out: str, definition: dict) -> None:
    """Make `out` the folder of this sweep: write its sweep.json (the folder made if missing),
    or, when it holds one already (an earlier run, to resume), check that it defines this same
    sweep: SweepDefinitionError naming what differs otherwise."""
    spath = os.path.join(out, "sweep.json")
    if os.path.exists(spath):
        try:
            with open(spath) as f:
                old = json.load(f)
        except (OSError, ValueError) as exc:
            raise SweepDefinitionError(f"{spath}: cannot read the sweep definition of the earlier run ({exc}); "
                                       "use another output folder") from None
        diff = definition_differences(old, definition)
        if diff:
            raise SweepDefinitionError(f"{out} holds another sweep: its sweep.json differs from this one in "
                                       f"{'; '.join(diff)}; use another output folder (or remove {out})")
    else:
        os.makedirs(out, exist_ok=True)
        write_json_atomic(spath, definition)
