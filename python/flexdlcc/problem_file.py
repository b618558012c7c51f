"""Problem files in TOML: load and validate an arm, motors, task, constraints, objective and
solver settings, every key checked before any computation.

Layout (SI units; every key optional unless marked *):

    name = "my-arm"
    t_final* = 1.0                 # [s]
    set_points = 30                # intervals m
    scheme = "rk4"                 # euler | trapezoid | rk4 | gauss2 | radau3
    n_sub = 42                     # sub-steps per interval (default: by the sub_steps rule)
    sub_steps = "auto"             # auto | both | error | phase: how n_sub is chosen when not given

    [arm]
    tip_mass = 0.1                 # [kg]
    tip_inertia = 0.0              # [kg m^2]
    gravity = [0.0, -9.81]         # [m/s^2]
    [[arm.links]]*                 # one table per link
    length* = 1.0                  # [m]
    mass_per_length* = 1.0         # [kg/m]
    EI* = 300.0                    # [N m^2]
    modes = 1
    hub_mass = 0.0                 # [kg]
    hub_inertia = 0.0              # [kg m^2]
    damping_ratio = 0.0
    mode_shapes = "clamped-free"   # clamped-free | clamped-mass (the outboard arm at the tip)

    [motors]                       # one table for all joints, or [[motors]] one per joint
    stall_torque* = 0.63           # [N m]
    no_load_speed* = 3.5           # [rad/s]; inf: no speed term (K2 = 0)

    [start]*                       # q = [...] joint angles [rad], or tip = [x, y] [m] with
    q = [0.0, 1.5708]              #   elbow = "nearest" | "up" | "down"
    [goal]*
    tip = [0.88, 0.97]

    [constraints]
    torque = true                  # motor torque-speed bounds
    d_max = 0.01                   # [m] tip deflection bound
    polygon_sides = 8
    joint_lower / joint_upper      # [rad], scalar or one per joint
    joint_speed_max                # [rad/s], scalar or one per joint
    deflection_max                 # [m], scalar or one per link
    [constraints.final_tolerance]  # joint_position, joint_velocity, deflection, deflection_rate

    [objective]
    payload_max = 2.0              # [kg]
    payload_inertia = 0.0          # [kg m^2] (fixed), or
    inertia_weight = 1.0           # maximise m_p + w I_p

    [solver]                       # flexdlcc.SolverOptions fields (form, max_iterations, ...),
                                   #   all but callback and progress
"""
from __future__ import annotations

import difflib
import math
import os
import re
import sys
import warnings
from dataclasses import dataclass, fields
from typing import Any

from . import _core
from .kinematics import TipPoint, inverse_kinematics
from .model import MODE_SHAPES, SCHEMES, TORQUE_SHAPES, Arm, Link, Motor
from .problem import FinalTolerance, Problem
from .solver import SolverOptions
from .solver.options import MAX_LINE_SEARCH_HALVINGS, MAX_SUB_STEP_REFINEMENTS
from .sub_steps import SUB_STEP_RULES

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.9/3.10
    import tomli as tomllib

__all__ = ["ProblemFileError", "ProblemFile", "load_problem_file", "read_problem_data", "parse_problem"]


class ProblemFileError(ValueError):
    """A problem file that cannot be used: the message names the file, the key path, the
    value and what is allowed."""


TOP_KEYS = ("name", "t_final", "set_points", "scheme", "n_sub", "sub_steps", "torque", "arm", "motors", "start", "goal",
            "constraints", "objective", "solver")
ARM_KEYS = ("links", "tip_mass", "tip_inertia", "gravity")
LINK_KEYS = ("length", "mass_per_length", "EI", "modes", "hub_mass", "hub_inertia", "damping_ratio", "mode_shapes")
MOTOR_KEYS = ("stall_torque", "no_load_speed")
END_KEYS = ("q", "tip", "elbow")
CONSTRAINT_KEYS = ("torque", "d_max", "polygon_sides", "joint_lower", "joint_upper", "joint_speed_max",
                   "deflection_max", "final_tolerance")
TOL_KEYS = ("joint_position", "joint_velocity", "deflection", "deflection_rate")
OBJECTIVE_KEYS = ("inertia_weight", "payload_inertia", "payload_max")
#: SolverOptions fields a problem file cannot set: a function, and the progress lines (the
#: command line's --quiet/--verbose).
SOLVER_EXCLUDED = ("callback", "progress")
#: The [solver] keys: the SolverOptions fields themselves, so that the two cannot drift apart
#: (each is checked with its range in _solver below; tests/python/test_api_details.py holds
#: that every one is).
SOLVER_KEYS = tuple(f.name for f in fields(SolverOptions) if f.name not in SOLVER_EXCLUDED)
INITIAL_TORQUES = ("auto", "zero", "smooth", "rigid", "best", "random")
# Where each key belongs (key path prefix, the table as written in TOML), for the hint on a
# key given in the wrong table.
_SECTIONS = (("", "the top level", TOP_KEYS), ("arm", "[arm]", ARM_KEYS),
             ("arm.links[i]", "[[arm.links]]", LINK_KEYS), ("motors", "[motors]", MOTOR_KEYS),
             ("start", "[start]", END_KEYS), ("goal", "[goal]", END_KEYS),
             ("constraints", "[constraints]", CONSTRAINT_KEYS),
             ("constraints.final_tolerance", "[constraints.final_tolerance]", TOL_KEYS),
             ("objective", "[objective]", OBJECTIVE_KEYS), ("solver", "[solver]", SOLVER_KEYS))


@dataclass
class ProblemFile:
    """A loaded problem file: the Problem, the SolverOptions keyword arguments and the source."""

    path: str
    problem: Any
    solver: dict
    data: dict


class _Checker:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, value: Any, allowed: str) -> None:
        shown = _show(value)
        where = f"{key}: " if key else ""
        raise ProblemFileError(f"{self.source}: {where}{shown} is not allowed; {allowed}")

    def table(self, d: Any, key: str, allowed: tuple, required: tuple = ()) -> dict:
        if not isinstance(d, dict):
            self.fail(key, d, "expected a table" + (f" with keys {', '.join(allowed)}" if allowed else ""))
        for k in d:
            if k not in allowed:
                raise ProblemFileError(f"{self.source}: {_join(key, k)}: unknown key {k!r}{_hint(k, key, allowed)}; "
                                       f"allowed keys{' in ' + key if key else ''}: {', '.join(allowed)}")
        for k in required:
            if k not in d:
                raise ProblemFileError(f"{self.source}: {_join(key, k)} is missing (required)")
        return d

    def real(self, v: Any, key: str, lo: float | None = None, lo_open: bool = False, hi: float | None = None,
             unit: str = "", allow_inf: bool = False) -> float:
        u = f" [{unit}]" if unit else ""
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(key, v, f"expected a real number{u}")
        f = float(v)
        if allow_inf and f == math.inf:
            return f
        if not math.isfinite(f):
            self.fail(key, v, f"expected a finite real number{u}" + (" or inf" if allow_inf else ""))
        if lo is not None and (f < lo or (lo_open and f == lo)):
            self.fail(key, v, f"must be {'>' if lo_open else '>='} {lo:g}{u}")
        if hi is not None and f > hi:
            self.fail(key, v, f"must be <= {hi:g}{u}")
        return f

    def integer(self, v: Any, key: str, lo: int, hi: int | None = None) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(key, v, "expected an integer" + (f" in [{lo}, {hi}]" if hi is not None else f" >= {lo}"))
        if v < lo or (hi is not None and v > hi):
            self.fail(key, v, f"must be an integer in [{lo}, {hi}]" if hi is not None else f"must be an integer >= {lo}")
        return v

    def boolean(self, v: Any, key: str) -> bool:
        if not isinstance(v, bool):
            self.fail(key, v, "expected true or false")
        return v

    def choice(self, v: Any, key: str, choices: tuple) -> str:
        if not isinstance(v, str) or v not in choices:
            self.fail(key, v, "expected one of " + ", ".join(f'"{c}"' for c in choices))
        return v

    def reals(self, v: Any, key: str, length: int | None, lo: float | None = None, lo_open: bool = False,
              unit: str = "") -> list:
        if not isinstance(v, list):
            self.fail(key, v, f"expected an array of {length if length is not None else ''} real numbers".replace("  ", " "))
        if length is not None and len(v) != length:
            self.fail(key, v, f"expected {length} values, got {len(v)}")
        return [self.real(x, f"{key}[{i}]", lo, lo_open, unit=unit) for i, x in enumerate(v)]

    def per_joint(self, v: Any, key: str, n: int, what: str, lo: float | None = None, lo_open: bool = False,
                  unit: str = "") -> Any:
        if isinstance(v, list):
            if len(v) != n:
                self.fail(key, v, f"expected a number or {n} values (one per {what}), got {len(v)}")
            return self.reals(v, key, n, lo, lo_open, unit)
        return self.real(v, key, lo, lo_open, unit=unit)


def _hint(k: Any, key: str, allowed: tuple) -> str:
    """What an unknown key k in table `key` was probably meant to be: a close spelling of an
    allowed key, or the same key in the table where it belongs."""
    close = difflib.get_close_matches(str(k), allowed, n=1, cutoff=0.6)
    if close:
        return f" (did you mean {close[0]!r}?)"
    if key == "solver" and k in SOLVER_EXCLUDED:
        return (" (not a problem-file setting: progress lines are the command line's --quiet/--verbose, "
                "a callback is set in Python)")
    homes = [(prefix, where) for prefix, where, keys in _SECTIONS if k in keys]
    if homes:
        paths = " or ".join(_join(p, k) for p, _ in homes)
        return f" (did you mean {paths}? {k!r} is a key of {' and '.join(w for _, w in homes)})"
    return ""


def _join(key: str, k: Any) -> str:
    return f"{key}.{k}" if key else str(k)


def _show(v: Any) -> str:
    if isinstance(v, str):
        return f'value "{v}"'
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, bool):
        return f"value {str(v).lower()}"
    return f"value {v!r}"


def read_problem_data(path: str) -> dict:
    """The parsed TOML of a problem file, not yet validated. Raises ProblemFileError naming
    the file (missing, a folder, not TOML, not UTF-8)."""
    src = str(path)
    try:
        with open(src, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ProblemFileError(f"{src}: no such file") from None
    except IsADirectoryError:
        raise ProblemFileError(f"{src}: is a directory, expected a TOML problem file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ProblemFileError(f"{src}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ProblemFileError(f"{src}: not valid UTF-8 text: {exc}") from None


def load_problem_file(path: str, overrides: dict | None = None) -> ProblemFile:
    """Read, validate and build a problem file. overrides: top-level keys (set_points, ...)
    and 'solver.<key>' entries applied before validation. Raises ProblemFileError."""
    src = str(path)
    data = read_problem_data(src)
    for k, v in (overrides or {}).items():
        if v is None:
            continue
        if k.startswith("solver."):
            data.setdefault("solver", {})
            if isinstance(data["solver"], dict):
                data["solver"][k[len("solver."):]] = v
        else:
            data[k] = v
    return parse_problem(data, src)


def parse_problem(data: dict, source: str = "<problem>") -> ProblemFile:
    """Validate a problem description (the parsed TOML) and build the Problem."""
    c = _Checker(source)
    c.table(data, "", TOP_KEYS, ("t_final", "arm", "motors", "start", "goal"))
    name = data.get("name", os.path.splitext(os.path.basename(source))[0])
    if not isinstance(name, str):
        c.fail("name", name, "expected a string")
    t_final = c.real(data["t_final"], "t_final", 0.0, True, unit="s")
    set_points = c.integer(data.get("set_points", 30), "set_points", 2, 100000)
    scheme = c.choice(data["scheme"], "scheme", SCHEMES) if "scheme" in data else None
    n_sub = c.integer(data["n_sub"], "n_sub", 1, 100000) if "n_sub" in data else None
    sub_steps = c.choice(data.get("sub_steps", SUB_STEP_RULES[0]), "sub_steps", SUB_STEP_RULES)
    torque = c.choice(data["torque"], "torque", TORQUE_SHAPES) if "torque" in data else None

    arm = _arm(c, data["arm"])
    n = arm.n_links
    motors = _motors(c, data["motors"], n)
    ends = _ends(c, data, arm, source)
    kw = _constraints(c, data.get("constraints", {}), n)
    _objective(c, data.get("objective", {}), kw)
    solver = _solver(c, data.get("solver", {}))

    # Everything checked: build the problem (the step-size warning is left to the caller).
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            problem = Problem(arm, motors, start=ends["start"], goal=ends["goal"], t_final=t_final,
                              set_points=set_points, scheme=scheme, n_sub=n_sub, sub_steps=sub_steps, torque=torque,
                              name=name, **kw)
    except ValueError as exc:
        raise ProblemFileError(f"{source}: {exc}") from None
    return ProblemFile(source, problem, solver, data)


def _arm(c: _Checker, data: Any) -> Arm:
    """The [arm] table and its [[arm.links]]: lengths [m], masses per length [kg/m], EI
    [N m^2], modes, hubs [kg, kg m^2], the tip [kg, kg m^2] and gravity [m/s^2]."""
    arm_d = c.table(data, "arm", ARM_KEYS, ("links",))
    links_d = arm_d["links"]
    if not isinstance(links_d, list) or not links_d:
        c.fail("arm.links", links_d, "expected one or more [[arm.links]] tables")
    links = []
    for i, ld in enumerate(links_d):
        key = f"arm.links[{i}]"
        c.table(ld, key, LINK_KEYS, ("length", "mass_per_length", "EI"))
        kw = dict(length=c.real(ld["length"], f"{key}.length", 0.0, True, unit="m"),
                  mass_per_length=c.real(ld["mass_per_length"], f"{key}.mass_per_length", 0.0, True, unit="kg/m"),
                  EI=c.real(ld["EI"], f"{key}.EI", 0.0, True, unit="N m^2"),
                  modes=c.integer(ld.get("modes", 1), f"{key}.modes", 0, _max_modes()),
                  hub_mass=c.real(ld.get("hub_mass", 0.0), f"{key}.hub_mass", 0.0, unit="kg"),
                  hub_inertia=c.real(ld.get("hub_inertia", 0.0), f"{key}.hub_inertia", 0.0, unit="kg m^2"),
                  damping_ratio=c.real(ld.get("damping_ratio", 0.0), f"{key}.damping_ratio", 0.0, hi=10.0),
                  mode_shapes=c.choice(ld.get("mode_shapes", "clamped-free"), f"{key}.mode_shapes", MODE_SHAPES))
        links.append(Link(**kw))
    tip_mass = c.real(arm_d.get("tip_mass", 0.0), "arm.tip_mass", 0.0, unit="kg")
    tip_inertia = c.real(arm_d.get("tip_inertia", 0.0), "arm.tip_inertia", 0.0, unit="kg m^2")
    gravity = c.reals(arm_d.get("gravity", [0.0, 0.0]), "arm.gravity", 2, unit="m/s^2")
    return Arm(links, tip_mass=tip_mass, tip_inertia=tip_inertia, gravity=gravity)


def _motors(c: _Checker, md: Any, n: int) -> list:
    """The motors of the n joints: one [motors] table for all, or [[motors]] tables (1 or n);
    stall torque [N m], no-load speed [rad/s] (inf: no speed limit)."""
    if isinstance(md, dict):
        md_list, one = [md], True
    elif isinstance(md, list) and md:
        md_list, one = md, False
        if len(md_list) not in (1, n):
            c.fail("motors", f"{len(md_list)} [[motors]] tables",
                   f"expected 1 (for all joints) or {n} (one per joint)")
    else:
        c.fail("motors", md, "expected a [motors] table or [[motors]] tables (1 or one per joint)")
    motors = []
    for i, m in enumerate(md_list):
        key = "motors" if one else f"motors[{i}]"
        c.table(m, key, MOTOR_KEYS, MOTOR_KEYS)
        motors.append(Motor(c.real(m["stall_torque"], f"{key}.stall_torque", 0.0, True, unit="N m"),
                            c.real(m["no_load_speed"], f"{key}.no_load_speed", 0.0, True, unit="rad/s",
                                   allow_inf=True)))  # inf: K2 = 0, a pure stall-torque bound
    if len(motors) == 1:
        motors = motors * n
    return motors


def _ends(c: _Checker, data: dict, arm: Arm, source: str) -> dict:
    """The [start] and [goal] of the motion, each joint angles q [rad] or a tip point [m]
    (the inverse kinematics' branch from elbow; the goal's nearest the start)."""
    n = arm.n_links
    ends = {}
    q_ref = None
    for which in ("start", "goal"):
        e = c.table(data[which], which, END_KEYS)
        if ("q" in e) == ("tip" in e):
            c.fail(which, e, "give exactly one of q = [joint angles, rad] or tip = [x, y] (m)")
        if "q" in e:
            if "elbow" in e:
                c.fail(f"{which}.elbow", e["elbow"], "elbow goes with tip = [x, y], not with q")
            q = c.reals(e["q"], f"{which}.q", n, unit="rad")
            ends[which] = q
            q_ref = q if q_ref is None else q_ref
        else:
            xy = c.reals(e["tip"], f"{which}.tip", 2, unit="m")
            elbow = c.choice(e.get("elbow", "nearest"), f"{which}.elbow", ("nearest", "up", "down"))
            if elbow != "nearest" and n != 2:
                c.fail(f"{which}.elbow", elbow, '"up"/"down" need a two-link arm; use "nearest"')
            try:
                q = inverse_kinematics(arm, xy, elbow, q_ref if which == "goal" else None, name=f"{which}.tip")
            except ValueError as exc:
                raise ProblemFileError(f"{source}: {exc}") from None
            ends[which] = TipPoint(xy[0], xy[1], elbow)
            q_ref = list(q) if q_ref is None else q_ref
    return ends


def _constraints(c: _Checker, data: Any, n: int) -> dict:
    """The Problem's keyword arguments from [constraints]: torque bounds on or off, d_max [m],
    joint ranges [rad] and speeds [rad/s], deflections [m], the final tolerances."""
    cd = c.table(data, "constraints", CONSTRAINT_KEYS)
    kw: dict = {}
    kw["torque_limits"] = c.boolean(cd.get("torque", True), "constraints.torque")
    if "d_max" in cd:
        kw["d_max"] = c.real(cd["d_max"], "constraints.d_max", 0.0, True, unit="m")
    kw["polygon_sides"] = c.integer(cd.get("polygon_sides", 8), "constraints.polygon_sides", 3, 1000)
    for k, what, lo, lo_open, unit in (("joint_lower", "joint", None, False, "rad"),
                                       ("joint_upper", "joint", None, False, "rad"),
                                       ("joint_speed_max", "joint", 0.0, True, "rad/s"),
                                       ("deflection_max", "link", 0.0, True, "m")):
        if k in cd:
            kw[k] = c.per_joint(cd[k], f"constraints.{k}", n, what, lo, lo_open, unit)
    if "joint_lower" in kw and "joint_upper" in kw:
        lo_v = kw["joint_lower"] if isinstance(kw["joint_lower"], list) else [kw["joint_lower"]] * n
        hi_v = kw["joint_upper"] if isinstance(kw["joint_upper"], list) else [kw["joint_upper"]] * n
        if any(a >= b for a, b in zip(lo_v, hi_v)):
            c.fail("constraints.joint_lower", cd["joint_lower"], f"must be < constraints.joint_upper = {cd['joint_upper']!r}")
    if "final_tolerance" in cd:
        td = c.table(cd["final_tolerance"], "constraints.final_tolerance", TOL_KEYS)
        units = {"joint_position": "rad", "joint_velocity": "rad/s", "deflection": "m", "deflection_rate": "m/s"}
        kw["final_tolerance"] = FinalTolerance(**{k: c.real(v, f"constraints.final_tolerance.{k}", 0.0, True,
                                                            unit=units[k]) for k, v in td.items()})
    return kw


def _objective(c: _Checker, data: Any, kw: dict) -> None:
    """The Problem's keyword arguments from [objective] into kw: payload_max [kg],
    payload_inertia [kg m^2], inertia_weight [1/m^2]; refused when nothing bounds the payload."""
    od = c.table(data, "objective", OBJECTIVE_KEYS)
    if "payload_max" in od:
        kw["payload_max"] = c.real(od["payload_max"], "objective.payload_max", 0.0, unit="kg")
    if "payload_inertia" in od:
        kw["payload_inertia"] = c.real(od["payload_inertia"], "objective.payload_inertia", 0.0, unit="kg m^2")
    if "inertia_weight" in od:
        kw["inertia_weight"] = c.real(od["inertia_weight"], "objective.inertia_weight", 0.0, True, unit="1/m^2")
    if not kw["torque_limits"] and "d_max" not in kw and "payload_max" not in kw:
        c.fail("constraints.torque", False, "with the torque bounds off, set constraints.d_max or "
               "objective.payload_max (nothing else bounds the payload)")


def _max_modes() -> int:
    """The most assumed modes a link may have (the C++ core's fixed-size limit)."""
    return int(_core.MAX_MODES_PER_LINK)


def _initial_guess(c: _Checker, v: Any, key: str) -> str:
    """A named initial guess (INITIAL_TORQUES) or 'random:SEED'."""
    if isinstance(v, str) and re.fullmatch(r"random:\d+", v):
        return v
    return c.choice(v, key, INITIAL_TORQUES)


def _solver(c: _Checker, sd: Any) -> dict:
    sd = c.table(sd, "solver", SOLVER_KEYS)
    out: dict = {}
    for k, v in sd.items():
        key = f"solver.{k}"
        if k == "form":
            out[k] = c.choice(v, key, ("sparse", "condensed"))
        elif k == "lp_method":
            out[k] = c.choice(v, key, ("auto", "simplex", "ipm", "choose", "pdlp", "piqp"))
        elif k in ("max_iterations", "probe_iterations"):
            out[k] = c.integer(v, key, 1, 100000)
        elif k == "threads":
            out[k] = c.integer(v, key, 0, 256)
        elif k in ("substep_points", "tip_substep_points"):
            out[k] = c.integer(v, key, 0, 10**6)
        elif k in ("slack_tol", "state_tol", "payload_tol", "rho", "min_move_limit", "verify_rtol",
                   "torque_move_limit", "payload_move_limit", "step_smoothing"):
            out[k] = c.real(v, key, 0.0, True)
        elif k == "max_lp_seconds":
            out[k] = c.real(v, key, 0.0, True, unit="s", allow_inf=True)
        elif k == "initial_payload":
            out[k] = c.real(v, key, 0.0, unit="kg")
        elif k == "lp_tolerance_fraction":
            out[k] = c.real(v, key, 0.0, True, hi=1.0)
        elif k == "slack_scale":
            out[k] = tuple(c.reals(v, key, 4, 0.0, True))
        elif k == "correction":
            out[k] = c.choice(v, key, ("projection", "lp", "none"))
        elif k == "projection_passes":
            out[k] = c.integer(v, key, 1, 100)
        elif k == "line_search_halvings":
            out[k] = c.integer(v, key, 0, MAX_LINE_SEARCH_HALVINGS)
        elif k == "refine_sub_steps":
            out[k] = c.integer(v, key, 0, MAX_SUB_STEP_REFINEMENTS)
        elif k == "step":
            out[k] = c.choice(v, key, ("auto", "lp", "proximal"))
        elif k == "proximal_weight":
            out[k] = c.real(v, key, 0.0, True)
        elif k == "proximal_time_scale":
            out[k] = c.real(v, key, 0.0, unit="s")
        elif k in ("verify", "elastic", "screen_rows"):
            out[k] = c.boolean(v, key)
        elif k == "initial_torque":
            out[k] = _initial_guess(c, v, key)
        elif k == "mesh":
            if not isinstance(v, list):
                c.fail(key, v, "expected an array of integers >= 2 (coarse to fine)")
            out[k] = [c.integer(x, f"{key}[{i}]", 2, 100000) for i, x in enumerate(v)]
        elif k == "penalty_continuation":
            if not isinstance(v, list):
                c.fail(key, v, "expected an array of penalties > 0 (smallest first)")
            out[k] = [c.real(x, f"{key}[{i}]", 0.0, True) for i, x in enumerate(v)]
        elif k == "path_continuation":
            if not isinstance(v, list):
                c.fail(key, v, "expected an array of path tolerances > 0 [rad] (loosest first)")
            out[k] = [c.real(x, f"{key}[{i}]", 0.0, True, unit="rad") for i, x in enumerate(v)]
        elif k == "tolerance_continuation":
            if not isinstance(v, list):
                c.fail(key, v, "expected an array of factors >= 1 on the final-state tolerances (loosest first)")
            out[k] = [c.real(x, f"{key}[{i}]", 1.0) for i, x in enumerate(v)]
        elif k == "tip_continuation":
            if not isinstance(v, list):
                c.fail(key, v, "expected an array of factors >= 1 on d_max (inf: no tip bound; loosest first)")
            out[k] = [c.real(x, f"{key}[{i}]", 1.0, allow_inf=True) for i, x in enumerate(v)]
        elif k == "mode_continuation":
            if not isinstance(v, list):
                c.fail(key, v, "expected an array of mode counts per link below the arm's (fewest first)")
            out[k] = [c.integer(x, f"{key}[{i}]", 1, _max_modes() - 1) for i, x in enumerate(v)]
        elif k == "expand_ratio":
            out[k] = c.real(v, key, 0.0, True)
        elif k == "step_cost":
            out[k] = c.real(v, key, 0.0)
        elif k == "start_workers":
            out[k] = c.integer(v, key, 1, 256)
        elif k == "starts":
            if not isinstance(v, list) or not v:
                c.fail(key, v, "expected a non-empty array of initial guesses (e.g. [\"zero\", \"smooth\", "
                               "\"rigid\", \"random\"]; \"random:SEED\")")
            out[k] = [_initial_guess(c, x, f"{key}[{i}]") for i, x in enumerate(v)]
        else:  # a SolverOptions field without a check here: SolverOptions' own below
            out[k] = v
    if out.get("verify_rtol") is not None and not 1e-14 <= out["verify_rtol"] < 1:
        c.fail("solver.verify_rtol", out["verify_rtol"], "must be in [1e-14, 1)")
    try:
        SolverOptions(**out)  # its own checks (and those between fields)
    except (TypeError, ValueError) as exc:
        raise ProblemFileError(f"{c.source}: solver: {exc}") from None
    return out
