"""The maximum-payload problem (docs/method.md §4): arm, motors, end points, time, set points, constraints."""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from . import _core
from . import _validate as V
from .kinematics import TipPoint, inverse_kinematics, joint_path
from .model import SCHEMES, TORQUE_SHAPES, Arm, Link, Motor
from .sub_steps import (SUB_STEP_RULES, SubStepChoice, by_error, choose_sub_steps, probe_torques,
                        stable_minimum)

__all__ = ["Problem", "FinalTolerance", "static_load_capacity", "rigid_counterpart", "holding_torque", "unheld_joints", "choose_sub_steps"]

@dataclass(frozen=True)
class FinalTolerance:
    """Final-state tolerances |X(m+1) - X_f| <= tol per group: joint_position [rad],
    joint_velocity [rad/s], deflection [m], deflection_rate [m/s]."""

    joint_position: float = 1e-3
    joint_velocity: float = 1e-3
    deflection: float = 1e-4
    deflection_rate: float = 1e-3

    def __post_init__(self) -> None:
        for k in ("joint_position", "joint_velocity", "deflection", "deflection_rate"):
            object.__setattr__(self, k, V.positive(getattr(self, k), f"final_tolerance.{k}"))

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.joint_position, self.joint_velocity, self.deflection, self.deflection_rate)


def _per_joint(value: Any, n: int, name: str, allow_inf: bool = True) -> np.ndarray:
    """A scalar or n values -> (n,) float array (None -> +inf)."""
    if value is None:
        return np.full(n, np.inf)
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a scalar or {n} real numbers: {exc}") from None
    bad = V._first_non_real(raw.ravel().tolist())[1] if raw.dtype.kind == "O" else None
    if raw.dtype.kind not in "iufO" or bad is not None:
        what = f"{type(bad).__name__} {bad!r}" if bad is not None else f"an array of dtype {raw.dtype}"
        raise ValueError(f"{name} must hold real numbers, got {what}")
    try:
        a = raw.astype(float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must hold real numbers: {exc}") from None
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name} must be a scalar or {n} values (one per joint), got shape {a.shape}")
    if np.any(np.isnan(a)) or (not allow_inf and not np.all(np.isfinite(a))):
        raise ValueError(f"{name} must be {'finite' if not allow_inf else 'not NaN'}, got {a.tolist()}")
    return a


def holding_torque(arm: Arm, q: np.ndarray, payload_mass: float = 0.0) -> np.ndarray:
    """Joint torques [N m] that hold the arm at rest at joint angles q [rad] under gravity,
    in the flexible static equilibrium (modal coordinates solved by Newton)."""
    n, n1 = arm.n_links, arm.n_coordinates
    z = np.zeros(n1)
    z[:n] = q
    zero = np.zeros(n1)
    for _ in range(50):  # Newton on the modal equilibrium K delta + dV_g/d delta = 0
        Q = arm.inverse_dynamics(z, zero, zero, payload_mass)
        if n1 == n or np.abs(Q[n:]).max() < 1e-13 * max(1.0, np.abs(Q).max()):
            break
        Ks = arm.static_stiffness(z, payload_mass)[n:, n:]
        z[n:] -= np.linalg.solve(Ks, Q[n:])
    return arm.inverse_dynamics(z, zero, zero, payload_mass)[:n]


def static_load_capacity(arm: Arm, motors: Sequence[Motor], q: np.ndarray, upper: float = 1e6) -> float:
    """Static load carrying capacity [kg] at joint angles q [rad] (paper eq. 20): the largest
    payload whose static gravity torques, in the flexible static equilibrium, stay within
    every motor's stall torque. +inf when gravity is off; 0 when the motors cannot even hold
    the unloaded arm there."""
    if not np.any(arm.gravity):
        return math.inf
    K1 = np.array([mt.K1 for mt in motors])
    holds = lambda mp: bool(np.all(np.abs(holding_torque(arm, q, mp)) <= K1))
    if not holds(0.0):
        return 0.0
    lo, hi = 0.0, 1.0
    while holds(hi):
        lo, hi = hi, 2 * hi
        if hi > upper:
            return math.inf
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if holds(mid):
            lo = mid
        else:
            hi = mid
    return lo


def unheld_joints(problem: "Problem") -> list[str]:
    """Why the motors cannot hold the unloaded arm at rest at the start or at the goal under
    gravity, one sentence per end point and joint (empty when they can, or without gravity or
    torque limits):
    then no payload and no rest-to-rest motion exist at all, whatever t_final."""
    if not problem.torque_limits or not np.any(problem.arm.gravity):
        return []
    out = []
    for where, q in (("start", problem.q_start), ("goal", problem.q_goal)):
        tau = holding_torque(problem.arm, q)
        for i, (t, k1) in enumerate(zip(tau, problem.K1)):
            if abs(t) > k1:
                out.append(f"joint {i + 1} needs {abs(t):.3g} N m to hold the arm at rest at the {where} "
                           f"(q = {np.array2string(np.asarray(q), precision=4)} rad), its motor stalls at {k1:.3g} N m")
    return out


#: Fields whose change keeps a problem's sub-step choice (Problem.replace): the solver's stages
#: loosen them and must stay on one discretisation.
KEEPS_SUB_STEPS = frozenset({"final_tolerance", "eps_path", "d_max", "payload_max", "name", "sub_step_choice"})


@dataclass
class Problem:
    """Maximum payload carried rest to rest from `start` to `goal` in t_final seconds.

    arm, motors (one Motor per joint); start, goal: joint angles [rad] (n values) or a
    TipPoint [m]; t_final [s]; set_points m (intervals of the time grid, >= 2).
    path: None (free, optimal trajectory) or a prescribed tip path (callable t [s] ->
      (len(t), 2) [m], or an (m+1, 2) array): the joint angles then follow its inverse
      kinematics within eps_path [rad] at every grid point (given-path DLCC). path_end:
      'report' (default): the final joint speeds, deflections and deflection rates, which
      the path and the held torques fix (docs/method.md §4.6), are not imposed but reported by the
      verification; 'impose': the final-state rows with their slacks as on a free path (the
      ILP then trades payload for a smaller end-state error: 0 kg on the paper case).
    scheme: 'euler', 'trapezoid', 'rk4', or the implicit A-stable collocation schemes 'gauss2'
      (Gauss-Legendre, order 4) and 'radau3' (Radau IIA, order 5, damps unresolved modes)
      (None: rk4); n_sub: sub-steps per interval (None: chosen by the sub_steps rule).
    sub_steps: how n_sub is chosen when it is None (flexdlcc.sub_steps): 'error' the fewest
      sub-steps whose map stays within ERROR_TARGET of the continuous model, in units of the
      problem's tolerances, under a smooth rest-to-rest probe torque; 'phase' the fewest whose
      fastest linearised mode (w_max) keeps its phase within PHASE_TOL over the motion
      (h w_max <= 0.5 for the explicit schemes); 'both' the larger of the two; 'auto'
      (default) 'phase' on a flexible arm, 'error' on a rigid one; explicit Euler always uses
      'phase'.
      sub_step_choice records how (a SubStepChoice); given, it is kept (replace() passes it
      on when only stage fields change: KEEPS_SUB_STEPS).
    torque: 'hold' (m torques, each held over its interval) or 'linear' (m + 1 node torques,
      linear in between: continuous, so a change of torque does not step every mode into
      ringing); None: the scheme's own ('linear' for trapezoid, else 'hold').
    Constraints: torque_limits (motor torque-speed bounds on/off); d_max [m]: end-effector
      deflection bound (None: off), as a polygon of polygon_sides sides inscribed in the circle;
      joint_lower/joint_upper [rad], joint_speed_max [rad/s] (scalar or per joint);
      deflection_max [m] (scalar or per link) on every modal coordinate;
      final_tolerance (FinalTolerance); payload_max [kg] (besides the SLCC bound with gravity).
    Objective: m_p + inertia_weight I_p when inertia_weight is given (I_p optimised), else
      m_p with I_p fixed at payload_inertia [kg m^2].
    """

    arm: Arm
    motors: Sequence[Motor]
    start: Any
    goal: Any
    t_final: float
    set_points: int = 30
    path: Callable[[np.ndarray], np.ndarray] | np.ndarray | None = None
    scheme: str | None = None
    n_sub: int | None = None
    torque: str | None = None
    torque_limits: bool = True
    d_max: float | None = None
    polygon_sides: int = 8
    joint_lower: Any = None
    joint_upper: Any = None
    joint_speed_max: Any = None
    deflection_max: Any = None
    final_tolerance: FinalTolerance = field(default_factory=FinalTolerance)
    payload_max: float | None = None
    inertia_weight: float | None = None
    payload_inertia: float = 0.0
    eps_path: float = 1e-4
    path_end: str = "report"
    t_start: float = 0.0
    name: str = ""
    sub_steps: str = "auto"
    sub_step_choice: SubStepChoice | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.arm, Arm):
            raise ValueError(f"arm must be a flexdlcc.Arm, got {type(self.arm).__name__}")
        n = self.arm.n_links
        self.motors = list(self.motors) if not isinstance(self.motors, Motor) else [self.motors] * n
        if len(self.motors) != n or not all(isinstance(mt, Motor) for mt in self.motors):
            raise ValueError(f"motors must be {n} flexdlcc.Motor (one per joint), got {len(self.motors)}")
        self.t_start = V.finite_scalar(self.t_start, "t_start")
        self.t_final = V.positive(self.t_final, "t_final")
        if self.t_final <= self.t_start:
            raise ValueError(f"t_final must be > t_start = {self.t_start}, got {self.t_final}")
        self.set_points = V.integer(self.set_points, "set_points", 2)
        if self.scheme is not None and self.scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {SCHEMES} or None, got {self.scheme!r}")
        if self.n_sub is not None:
            self.n_sub = V.integer(self.n_sub, "n_sub", 1, 100000)
        if self.sub_steps not in SUB_STEP_RULES:
            raise ValueError(f"sub_steps must be one of {', '.join(repr(r) for r in SUB_STEP_RULES)}, "
                             f"got {self.sub_steps!r}")
        if self.sub_step_choice is not None and not isinstance(self.sub_step_choice, SubStepChoice):
            raise ValueError("sub_step_choice must be a flexdlcc.sub_steps.SubStepChoice or None")
        if self.torque is not None and self.torque not in TORQUE_SHAPES:
            raise ValueError(f"torque must be 'hold', 'linear' or None, got {self.torque!r}")
        if self.torque == "hold" and self.scheme == "trapezoid":
            raise ValueError("torque 'hold' is not possible with scheme 'trapezoid' (its torque is linear "
                             "between nodes); use scheme 'rk4' or 'euler'")
        if not isinstance(self.torque_limits, (bool, np.bool_)):
            raise ValueError(f"torque_limits must be True or False, got {self.torque_limits!r}")
        if self.d_max is not None:
            self.d_max = V.positive(self.d_max, "d_max")
        self.polygon_sides = V.integer(self.polygon_sides, "polygon_sides", 3, 1000)
        if not isinstance(self.final_tolerance, FinalTolerance):
            raise ValueError("final_tolerance must be a flexdlcc.FinalTolerance")
        if self.payload_max is not None:
            self.payload_max = V.non_negative(self.payload_max, "payload_max")
        if self.inertia_weight is not None:
            self.inertia_weight = V.positive(self.inertia_weight, "inertia_weight")
        self.payload_inertia = V.non_negative(self.payload_inertia, "payload_inertia")
        self.eps_path = V.positive(self.eps_path, "eps_path")
        if self.path_end not in ("report", "impose"):
            raise ValueError(f"path_end must be 'report' or 'impose', got {self.path_end!r}")
        if not self.torque_limits and self.d_max is None and self.payload_max is None:
            raise ValueError("torque_limits is False and d_max is None: nothing bounds the payload; "
                             "set d_max or payload_max")
        self.q_lower = _per_joint(self.joint_lower, n, "joint_lower")
        self.q_upper = _per_joint(self.joint_upper, n, "joint_upper")
        self.q_lower = np.where(np.isinf(self.q_lower), -np.inf, self.q_lower)
        if np.any(self.q_lower >= self.q_upper):
            raise ValueError(f"joint_lower must be < joint_upper, got {self.q_lower.tolist()} and {self.q_upper.tolist()}")
        self.qd_max = _per_joint(self.joint_speed_max, n, "joint_speed_max")
        if np.any(self.qd_max <= 0):
            raise ValueError(f"joint_speed_max must be > 0, got {self.qd_max.tolist()}")
        dm = _per_joint(self.deflection_max, n, "deflection_max (per link)")
        if np.any(dm <= 0):
            raise ValueError(f"deflection_max must be > 0, got {dm.tolist()}")
        self.delta_max = np.concatenate([np.full(l.modes, dm[i]) for i, l in enumerate(self.arm.links)])

        # End points: the goal's inverse kinematics branch follows the start unless said.
        self.q_start = self._end_point(self.start, "start", None)
        self.q_goal = self._end_point(self.goal, "goal", self.q_start)
        for name, q in (("start", self.q_start), ("goal", self.q_goal)):
            if np.any(q < self.q_lower) or np.any(q > self.q_upper):
                raise ValueError(f"{name} joint angles {q.tolist()} violate the joint bounds "
                                 f"[{self.q_lower.tolist()}, {self.q_upper.tolist()}]")
        n1 = self.arm.n_coordinates
        self.X_initial = np.zeros(2 * n1)
        self.X_initial[:n] = self.q_start
        self.X_final = np.zeros(2 * n1)
        self.X_final[:n] = self.q_goal
        self.t = self.t_start + (self.t_final - self.t_start) * np.arange(self.set_points + 1) / self.set_points

        self.q_path = None
        if self.path is not None:
            self.q_path = joint_path(self.arm, self.path, self.t, self.q_start)
            if np.abs(self.q_path[0] - self.q_start).max() > self.eps_path:
                raise ValueError(f"path starts at joint angles {self.q_path[0].tolist()}, not at start {self.q_start.tolist()}")
            if np.abs(self.q_path[-1] - self.q_goal).max() > max(self.eps_path, self.final_tolerance.joint_position):
                raise ValueError(f"path ends at joint angles {self.q_path[-1].tolist()}, not at goal {self.q_goal.tolist()}")

        unheld = unheld_joints(self)
        if unheld:
            # No rest-to-rest motion, and no payload, exists at all: say so before any solve.
            raise ValueError("the motors cannot hold the unloaded arm at rest under gravity: " + "; ".join(unheld)
                             + " (static load capacity 0 kg): stronger motors (stall_torque), a lighter arm "
                             "or other end points are needed")
        slcc = min(static_load_capacity(self.arm, self.motors, self.q_start),
                   static_load_capacity(self.arm, self.motors, self.q_goal))
        self.slcc = slcc
        self.payload_bound = min(slcc, math.inf if self.payload_max is None else self.payload_max)

        # Step size from the highest linearised frequency along the motion (free joints).
        poses = [self.q_start, self.q_goal] + ([] if self.q_path is None else list(self.q_path[:: max(1, self.set_points // 10)]))
        loads = [0.0] + ([self.payload_bound] if math.isfinite(self.payload_bound) else [])
        z = np.zeros(n1)
        w = 0.0
        for q in poses:
            z[:n] = q
            for mp in loads:
                w = max(w, self.arm.max_natural_frequency(z, mp, self.payload_inertia))
        self.w_max = w
        self.scheme_used = self.scheme or "rk4"
        self.phase_n_sub = choose_sub_steps(self.scheme_used, self.interval, w, None, self.set_points)[0]
        # (the warning is about a given n_sub only)
        msg = None if self.n_sub is None else choose_sub_steps(self.scheme_used, self.interval, w, self.n_sub,
                                                               self.set_points)[1]
        self.sub_step_choice = self._choose_sub_steps()
        self.n_sub_used = self.sub_step_choice.n_sub
        self.step_warning = msg
        if msg:
            warnings.warn(msg, stacklevel=3)

    def _choose_sub_steps(self) -> SubStepChoice:
        """n_sub by the problem's rule (docs/method.md §2.3): given, 'phase', or 'error' on the
        smooth probe at 0 kg from the scheme's stable minimum ('both': from the phase rule's
        n_sub; 'auto': 'phase' on a flexible arm, else 'error'); a choice passed in is kept."""
        if self.n_sub is not None:
            return SubStepChoice("given", self.n_sub, self.phase_n_sub)
        if self.sub_step_choice is not None:  # passed on by replace(), or a refinement's
            return self.sub_step_choice
        rule = self.sub_steps
        if rule == "auto":
            rule = "phase" if self.arm.flexible else "error"
        if rule == "phase" or self.scheme_used == "euler":
            return SubStepChoice("phase", self.phase_n_sub, self.phase_n_sub)
        low = stable_minimum(self.scheme_used, self.interval, self.w_max)
        if rule == "both":
            low = max(low, self.phase_n_sub)
        return by_error(self, probe_torques(self), 0.0, n_min=low, rule=rule)

    def _end_point(self, value: Any, name: str, q_ref: np.ndarray | None) -> np.ndarray:
        n = self.arm.n_links
        if isinstance(value, TipPoint):
            return inverse_kinematics(self.arm, (value.x, value.y), value.elbow, q_ref, name=f"{name} tip point")
        return V.array(value, f"{name} (joint angles)", (n,))

    @property
    def interval(self) -> float:
        """Omega = (t_final - t_start) / m [s]."""
        return (self.t_final - self.t_start) / self.set_points

    @property
    def linear_torque(self) -> bool:
        """Torque linear between m + 1 nodes (torque 'linear', or the trapezoid scheme) instead of
        held on each interval."""
        return self.torque == "linear" or self.scheme_used == "trapezoid"

    @property
    def torque_nodes(self) -> int:
        return self.set_points + 1 if self.linear_torque else self.set_points

    @property
    def K1(self) -> np.ndarray:
        return np.array([mt.K1 for mt in self.motors])

    @property
    def K2(self) -> np.ndarray:
        return np.array([mt.K2 for mt in self.motors])

    # -- the problem's discrete map (docs/method.md §2): its scheme, n_sub and Omega, from X(1)
    @property
    def discrete_map(self) -> Any:
        """The discrete map of one interval (`flexdlcc._core.DiscreteMap`): scheme_used,
        n_sub_used sub-steps, the interval [s], the torque held or linear."""
        return _core.DiscreteMap(self.scheme_used, self.n_sub_used, self.interval,
                                 "linear" if self.linear_torque else "hold")

    def rollout(self, T: np.ndarray, payload_mass: float, payload_inertia: float) -> np.ndarray:
        """States (m+1, 2 n1) of the discrete map from X_initial under torques T (K, n) [N m],
        payload [kg] and its inertia [kg m^2] (RuntimeError if the map diverges)."""
        return _core.rollout(self.arm.core, self.discrete_map, self.X_initial, T, payload_mass, payload_inertia)

    def rollout_values(self, T: np.ndarray, payload_mass: float, payload_inertia: float) -> tuple:
        """The rollout (states (m+1, 2 n1)) and the Linearisation that holds its values, every
        Jacobian zero (`flexdlcc._core` rollout_values: the sub-step values, and the LP rows'
        values once assembled)."""
        return _core.rollout_values(self.arm.core, self.discrete_map, self.X_initial, T, payload_mass,
                                    payload_inertia)

    def linearise(self, X: np.ndarray, T: np.ndarray, payload_mass: float, payload_inertia: float,
                  threads: int = 0) -> Any:
        """The discrete map linearised about every interval of the trajectory (states X
        (m+1, 2 n1), torques T (K, n) [N m]; threads: C++ threads, 0 all cores)."""
        return _core.linearise(self.arm.core, self.discrete_map, X, T, payload_mass, payload_inertia, threads)

    def track_joint_path(self, q_target: np.ndarray, T_guess: np.ndarray, payload_mass: float,
                         payload_inertia: float) -> tuple:
        """Torques (K, n) [N m] under which the map's joint angles hit q_target (m+1, n) [rad]
        at every grid point, by Newton per interval from T_guess: (T, states, largest residual
        [rad], the first interval where Newton failed or -1)."""
        return _core.track_joint_path(self.arm.core, self.discrete_map, self.X_initial, q_target, T_guess,
                                      payload_mass, payload_inertia)

    def with_set_points(self, m: int, **changes: Any) -> "Problem":
        """The same problem on a grid of m intervals (mesh refinement), with other fields
        changed as given."""
        return self.replace(set_points=m, **changes)

    def replace(self, **changes: Any) -> "Problem":
        """The same problem with some fields changed (start and goal kept as joint angles); the
        sub-step choice is kept when only KEEPS_SUB_STEPS fields change (a solver stage's
        loosened tolerances keep its discretisation), else made again."""
        kw = {f: getattr(self, f) for f in self.__dataclass_fields__}
        if not set(changes) <= KEEPS_SUB_STEPS:
            kw["sub_step_choice"] = None  # another discretisation or dynamics: choose again
        kw.update(start=self.q_start, goal=self.q_goal, **changes)
        return Problem(**kw)

    @property
    def imposed_final_tolerance(self) -> tuple[float, float, float, float]:
        """The final-state tolerances the LP imposes (joint position [rad], joint velocity
        [rad/s], deflection [m], deflection rate [m/s]); inf: not imposed (given path with
        path_end 'report': the path fixes them)."""
        tol = self.final_tolerance.as_tuple()
        if self.q_path is not None and self.path_end == "report":
            return (tol[0], math.inf, math.inf, math.inf)
        return tol

    def tolerance_vector(self) -> np.ndarray:
        """Per-component final-state tolerances (2 n1); inf where not imposed."""
        n, n1 = self.arm.n_links, self.arm.n_coordinates
        tp, tv, td, tr = self.imposed_final_tolerance
        return np.concatenate([np.full(n, tp), np.full(n1 - n, td), np.full(n, tv), np.full(n1 - n, tr)])

    def final_weights(self) -> np.ndarray:
        """Weights of the final-state rows (2 n1): the final tolerances bound w_q |X_q - X_f,q|,
        1 for the joints and, for a modal coordinate and its rate, the peak of its shape along
        the link (Arm.modal_peaks): what is bounded is the deflection the mode leaves anywhere
        on the link, not only at its tip. Clamped-free shapes peak at the tip (weights 1); a
        clamped-mass shape under a heavy tip can peak 100 times higher inside the link."""
        n = self.arm.n_links
        peaks = self.arm.modal_peaks()
        return np.concatenate([np.ones(n), peaks, np.ones(n), peaks])

    def describe(self) -> dict:
        """Plain-data summary of the problem (JSON-serialisable)."""
        f = lambda a: [None if not math.isfinite(x) else float(x) for x in np.asarray(a, float).ravel()]
        return {
            "name": self.name, "arm": self.arm.to_dict(),
            "motors": [{"stall_torque": mt.stall_torque, "no_load_speed": mt.no_load_speed} for mt in self.motors],
            "q_start": self.q_start.tolist(), "q_goal": self.q_goal.tolist(),
            "t_start": self.t_start, "t_final": self.t_final, "set_points": self.set_points,
            "scheme": self.scheme_used, "n_sub": self.n_sub_used, "w_max": self.w_max,
            "sub_steps": self.sub_step_choice.to_dict(),
            "torque": "linear" if self.linear_torque else "hold",
            "given_path": self.q_path is not None, "eps_path": self.eps_path, "path_end": self.path_end,
            "torque_limits": bool(self.torque_limits), "d_max": self.d_max, "polygon_sides": self.polygon_sides,
            "joint_lower": f(self.q_lower), "joint_upper": f(self.q_upper), "joint_speed_max": f(self.qd_max),
            "deflection_max": f(self.delta_max),
            "final_tolerance": dict(zip(("joint_position", "joint_velocity", "deflection", "deflection_rate"),
                                        self.final_tolerance.as_tuple())),
            "payload_max": self.payload_max, "slcc": None if not math.isfinite(self.slcc) else self.slcc,
            "inertia_weight": self.inertia_weight, "payload_inertia": self.payload_inertia,
        }


def rigid_counterpart(problem: Problem) -> Problem:
    """The same task for the arm with every link rigid (modes = 0) and no deflection
    constraints."""
    arm = problem.arm
    links = [Link(l.length, l.mass_per_length, l.EI, 0, l.hub_mass, l.hub_inertia, 0.0) for l in arm.links]
    # (another arm: replace() chooses its sub-steps again, for its own dynamics)
    return problem.replace(arm=Arm(links, arm.tip_mass, arm.tip_inertia, arm.gravity), d_max=None,
                           deflection_max=None, scheme=None if problem.scheme_used == "rk4" else problem.scheme_used,
                           n_sub=None, name=(problem.name or "problem") + " (rigid counterpart)")
