"""Results as plain data: per-iteration history, verification, the optimal trajectory.
Serialise to JSON (summary and arrays) and NPZ/CSV (trajectory)."""
from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field, fields
from enum import Enum
from typing import Any

import numpy as np

from ._version import _package_version
from .serialise import plain_data  # the name result.json's writers have long imported
from .status import Event, Status

__all__ = ["IterationRecord", "Verification", "RefinedVerification", "Result", "Verdict", "plain_data"]


def _shape(a: Any) -> str:
    """An array's shape for a repr ("None" for None)."""
    return str(tuple(np.shape(a))) if a is not None else "None"


class Verdict(str, Enum):
    """What a result is worth for the arm (Result.verdict), the first line of its summary and
    the command line's exit code (0, 3, 1, 1)."""

    HOLDS = "holds"  # converged, verified, and it holds on the refined model (or the arm is rigid)
    OPTIMISED_MODEL_ONLY = "optimised_model_only"  # verified on its own model; the refined one disagrees or was not run
    LOWER_BOUND = "lower_bound"  # the run did not converge; the payload it returns verifies, so the arm carries at least that
    NOT_VERIFIED = "not_verified"  # its own re-simulation breaks a tolerance

    def describe(self) -> str:
        return {"holds": "holds on the refined model",
                "optimised_model_only": "verified on the optimised model only",
                "lower_bound": "a verified lower bound, not the capacity",
                "not_verified": "not verified"}[self.value]

    @property
    def is_capacity(self) -> bool:
        """The payload is an optimum the solver converged to (HOLDS or OPTIMISED_MODEL_ONLY),
        not a lower bound or an unverified iterate."""
        return self in (Verdict.HOLDS, Verdict.OPTIMISED_MODEL_ONLY)


@dataclass
class IterationRecord:
    """One ILP iteration: LP payload [kg] and inertia [kg m^2], max final-state slack (scaled),
    merit before/after and as predicted by the LP, the step ratio, accepted or not, move limits
    (torque [N m, max over joints], payload [kg]) used, LP wall time [s] and simplex iterations,
    and the change of the trajectory max |X^{k+1} - X^k| and of the payload; wall time [s] of
    the iteration's linearisation, LP assembly (with the condensed recursion), nonlinear
    rollout(s) and second-order correction; proximal_weight: the proximal step's mu (0: an LP
    step); step_fraction: the share of the subproblem's step taken (1/2, 1/4, ...: a shorter
    step of the line search, SolverOptions.line_search_halvings); phase: 'rigid'
    for iterations on the rigid counterpart that made an initial guess, 'probe' for the short
    runs that chose between initial guesses, else 'main'."""

    iteration: int
    payload_mass: float
    payload_inertia: float
    max_slack: float
    merit: float
    merit_new: float
    merit_predicted: float
    ratio: float
    accepted: bool
    move_limit_torque: float
    move_limit_payload: float
    lp_seconds: float
    lp_iterations: int
    state_change: float
    payload_change: float
    seconds: float
    phase: str = "main"
    linearise_seconds: float = 0.0
    assemble_seconds: float = 0.0
    rollout_seconds: float = 0.0
    correction_seconds: float = 0.0
    proximal_weight: float = 0.0
    step_fraction: float = 1.0


@dataclass
class RefinedVerification:
    """Re-simulation of the optimal torques on a refined model: the same arm with more modes
    per flexible link (modes: per link), started from the start state with its modes at rest.
    final_error per group against the problem's final tolerance (deflection and deflection_rate:
    the largest link tip deflection, the sum of the link's modal tip deflections, and its rate,
    against the goal's zero); tip_deviation: |p_tip(t_f) - goal tip point| [m]; tip_speed [m/s] and joint_speed (largest |qdot|) [rad/s] at t_f;
    peak tip deflection [m] (against d_max); worst torque-bound excess [N m]. verified False
    (with the reasons) flags modal residuals: the refined model's joint and link states at t_f
    outside the problem's final tolerances.

    The verdict is `holds`, in physical terms (holds_reasons, holds_failed: why not), of the
    motion the motors deliver when they saturate on their torque-speed lines (a command
    beyond the line gets the line): the tip within tip_tolerance [m] of the goal at t_f
    (delivered_tip_deviation; the final tolerances said at the tip, verify.tip_tolerances),
    tip_residual_vibration (the tip's largest distance from the goal over two slowest-mode
    periods after t_f, the motors holding the goal's static torque) [m] within tip_tolerance,
    and delivered_peak_tip_deflection [m] within d_max. delivered_tip_speed [m/s] is reported
    beside tip_speed_tolerance, not judged (precision is a position). A light arm's
    joints and modal coordinates can trade against each other while the tip is at rest
    (massless hubs), so the tip, not the state, decides. The result's status does not change."""

    modes: list
    rtol: float
    final_error: dict
    final_tolerance: dict
    tip_deviation: float
    tip_speed: float
    joint_speed: float
    peak_tip_deflection: float
    d_max: float | None
    worst_torque_violation: float
    torque_violation_allowed: float
    verified: bool
    reasons: list = field(default_factory=list)
    failed: list = field(default_factory=list)  # the checks behind the reasons (verify.CHECKS)
    delivered_tip_deviation: float = float("nan")
    delivered_tip_speed: float = float("nan")
    delivered_peak_tip_deflection: float = float("nan")
    tip_residual_vibration: float = float("nan")
    tip_tolerance: float = float("nan")
    tip_speed_tolerance: float = float("nan")
    holds: bool = False
    holds_reasons: list = field(default_factory=list)
    holds_failed: list = field(default_factory=list)

    @classmethod
    def from_dict(cls, d: dict | None) -> "RefinedVerification | None":
        if d is None:
            return None
        nan = lambda v: float("nan") if v is None else v  # noqa: E731
        inf = lambda v: math.inf if v is None else v  # noqa: E731
        kw = {k: d[k] for k in (f.name for f in fields(cls)) if k in d}
        for k in ("tip_deviation", "tip_speed", "joint_speed", "peak_tip_deflection", "worst_torque_violation",
                  "tip_residual_vibration", "tip_tolerance", "tip_speed_tolerance", "delivered_tip_deviation",
                  "delivered_tip_speed", "delivered_peak_tip_deflection"):
            if k in kw:
                kw[k] = nan(kw[k])
        kw["final_error"] = {g: nan(v) for g, v in kw.get("final_error", {}).items()}
        kw["final_tolerance"] = {g: inf(v) for g, v in kw.get("final_tolerance", {}).items()}
        return cls(**kw)


@dataclass
class Verification:
    """Continuous re-simulation of the optimal torques (adaptive integrator, rtol):
    final_error per group (joint_position [rad], joint_velocity [rad/s], deflection [m],
    deflection_rate [m/s]) against the tolerance; peak tip deflection from the rigid pose [m];
    residual vibration: peak tip deflection after the stop with the joints locked [m];
    worst torque-bound violation [N m] (negative: margin); gap between the discrete map and
    the continuous model at the grid points (max |X_discrete - X_continuous|); given path:
    path_error, the largest joint-angle deviation from the path at the grid points [rad] (what
    the LP holds within eps_path), and path_deviation, the same at every sample (between the
    grid points a light arm's joints ring; reported, not judged). A
    final_tolerance of inf (None in JSON) marks a group that is not imposed (given path,
    path_end 'report'). reasons: why it fails, in words; failed: the checks that fail
    (flexdlcc.verify.CHECKS: 'final_state', 'tip_deflection', 'torque_bound', 'path',
    'simulation'). refined: the same torques on a model with more modes per link
    (RefinedVerification; None when off or the arm is rigid); it does not change `verified`."""

    rtol: float
    final_error: dict
    final_tolerance: dict
    peak_tip_deflection: float
    d_max: float | None
    residual_vibration: float
    worst_torque_violation: float
    torque_violation_allowed: float
    discretisation_gap: float
    verified: bool
    reasons: list = field(default_factory=list)
    failed: list = field(default_factory=list)  # the checks behind the reasons (verify.CHECKS)
    path_error: float | None = None      # given path: max |q - q_path| at the grid points [rad]
    path_deviation: float | None = None  # given path: the same at every sample, between grid points too
    refined: RefinedVerification | None = None


@dataclass
class Result:
    """Outcome of flexdlcc.solve.

    status: a `flexdlcc.solver.Status` (a str): 'converged', 'max_iterations',
    'trust_region_collapsed', 'lp_infeasible', 'lp_failed', 'interrupted' or 'not_verified'
    (converged, but the continuous re-simulation breaks a tolerance); message says why in words.
    payload_mass [kg], payload_inertia [kg m^2]; t (m+1,) [s]; states (m+1, 2 n1) of the
    discrete map; torques (K, n) [N m] (K = m held, m+1 linear); torque_bounds (lower,
    upper) each (K, n) [N m] at the nodes' joint speeds; tip_path and rigid_tip_path
    (m+1, 2) [m]; history: IterationRecord per iteration; verification; problem: the
    problem's description; infeasible_groups: constraint families blamed for an infeasible LP;
    returned_iteration: the iteration whose iterate this is (an earlier one than the last when
    the last does not verify and an earlier one does, or after an interruption);
    minimum_t_final [s]: the shortest t_final that reaches the goal without payload, when it
    was asked for (flexdlcc.minimum_t_final; CLI --min-t-final); flexdlcc_version: the
    version of flexdlcc that solved it (None for a result saved by a version that did not
    record it); starts: with SolverOptions.starts, one dict per start (start, status,
    verified, payload_mass [kg], iterations, solve_seconds [s], returned, message); events:
    what shaped the result, as `flexdlcc.solver.Event`s (kind, iteration, data), the outcome
    first in the message, which is rendered from them."""

    status: str
    message: str
    payload_mass: float
    payload_inertia: float
    iterations: int
    history: list
    t: np.ndarray
    states: np.ndarray
    torques: np.ndarray
    torque_bounds: tuple
    tip_path: np.ndarray
    rigid_tip_path: np.ndarray
    verification: Verification | None
    problem: dict
    solve_seconds: float
    infeasible_groups: list = field(default_factory=list)
    settings: dict = field(default_factory=dict)
    returned_iteration: int | None = None
    minimum_t_final: float | None = None
    flexdlcc_version: str | None = field(default_factory=_package_version)
    starts: list = field(default_factory=list)
    events: list = field(default_factory=list)

    def __repr__(self) -> str:
        # The scalars that say what the result is and the arrays' shapes, not the arrays and
        # the history (the dataclass repr of a small result ran to 125 kB).
        return (f"Result(status={self.status!r}, payload_mass={self.payload_mass:.6g}, "
                f"payload_inertia={self.payload_inertia:.6g}, verified={self.verified}, "
                f"iterations={self.iterations}, solve_seconds={self.solve_seconds:.3g}, "
                f"t={_shape(self.t)}, states={_shape(self.states)}, torques={_shape(self.torques)}, "
                f"history={len(self.history)} records, problem={(self.problem or {}).get('name', '')!r})")

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def verified(self) -> bool:
        return self.verification is not None and self.verification.verified

    @property
    def verdict(self) -> Verdict:
        """HOLDS: converged, verified, and it holds on the refined model (RefinedVerification.holds;
        a rigid arm has no refined model and holds when verified); OPTIMISED_MODEL_ONLY:
        converged and verified, but the refined model says it does not hold, or the refined
        check was off; LOWER_BOUND: the run ended without converging (any other status) but
        the payload it returns verifies: the arm carries at least that much, and more may be
        possible; NOT_VERIFIED: the returned iterate's re-simulation breaks a tolerance."""
        if not self.verified:
            return Verdict.NOT_VERIFIED
        if not self.converged:
            return Verdict.LOWER_BOUND
        refined = self.verification.refined
        if refined is not None:
            return Verdict.HOLDS if refined.holds else Verdict.OPTIMISED_MODEL_ONLY
        links = (self.problem or {}).get("arm", {}).get("links", [])
        flexible = any(l.get("modes", 0) > 0 for l in links)
        return Verdict.OPTIMISED_MODEL_ONLY if flexible else Verdict.HOLDS

    def summary(self) -> dict:
        """Scalars and the history (JSON-ready), without the trajectory arrays."""
        d = {
            "flexdlcc_version": self.flexdlcc_version,
            "status": self.status, "message": self.message, "payload_mass": self.payload_mass,
            "payload_inertia": self.payload_inertia, "iterations": self.iterations,
            "solve_seconds": self.solve_seconds, "verified": self.verified, "verdict": self.verdict.value,
            "verification": None if self.verification is None else asdict(self.verification),
            "infeasible_groups": self.infeasible_groups, "returned_iteration": self.returned_iteration,
            "minimum_t_final": self.minimum_t_final, "starts": self.starts, "events": self.events,
            "history": [asdict(h) for h in self.history], "problem": self.problem, "settings": self.settings,
        }
        return plain_data(d)

    def to_dict(self) -> dict:
        """Everything, arrays as nested lists."""
        d = self.summary()
        d.update(plain_data({"t": self.t, "states": self.states, "torques": self.torques,
                         "torque_lower": self.torque_bounds[0], "torque_upper": self.torque_bounds[1],
                         "tip_path": self.tip_path, "rigid_tip_path": self.rigid_tip_path}))
        return d

    def to_json(self, indent: int | None = 2) -> str:
        """The full result as JSON text."""
        return json.dumps(self.to_dict(), indent=indent)

    def save(self, path: str) -> str:
        """Save: 'x.json' (everything as JSON), 'x.npz' (arrays, with the summary as JSON
        text under 'summary'), or a directory (result.json, trajectory.npz, trajectory.csv).
        Returns the path written."""
        if path.endswith(".json"):
            with open(path, "w") as f:
                f.write(self.to_json())
            return path
        if path.endswith(".npz"):
            np.savez(path, **self._arrays(), summary=json.dumps(self.summary()))
            return path
        os.makedirs(path, exist_ok=True)
        with open(os.path.join(path, "result.json"), "w") as f:
            json.dump(self.summary(), f, indent=2)
        np.savez(os.path.join(path, "trajectory.npz"), **self._arrays())
        header, table = self._table()
        np.savetxt(os.path.join(path, "trajectory.csv"), table, delimiter=",", header=",".join(header), comments="")
        return path

    def _arrays(self) -> dict:
        return {"t": self.t, "states": self.states, "torques": self.torques,
                "torque_lower": self.torque_bounds[0], "torque_upper": self.torque_bounds[1],
                "tip_path": self.tip_path, "rigid_tip_path": self.rigid_tip_path}

    def _table(self) -> tuple[list, np.ndarray]:
        """One row per grid point: t, states, torques and bounds (last row repeats the last
        held torque), tip paths."""
        m1, ns = self.states.shape
        n = self.torques.shape[1]
        pad = lambda a: a if a.shape[0] == m1 else np.vstack([a, a[-1:]])
        n1 = ns // 2
        hdr = ["t_s"] + [f"z{i}" for i in range(n1)] + [f"zdot{i}" for i in range(n1)]
        hdr += [f"torque{i}_Nm" for i in range(n)] + [f"torque{i}_lower_Nm" for i in range(n)]
        hdr += [f"torque{i}_upper_Nm" for i in range(n)] + ["tip_x_m", "tip_y_m", "rigid_tip_x_m", "rigid_tip_y_m"]
        table = np.column_stack([self.t, self.states, pad(self.torques), pad(self.torque_bounds[0]),
                                 pad(self.torque_bounds[1]), self.tip_path, self.rigid_tip_path])
        return hdr, table

    @classmethod
    def load(cls, path: str) -> "Result":
        """Load a result saved as .json or as a directory."""
        if os.path.isdir(path):
            with open(os.path.join(path, "result.json")) as f:
                d = json.load(f)
            arr = dict(np.load(os.path.join(path, "trajectory.npz")))
        elif path.endswith(".npz"):
            z = np.load(path)
            d = json.loads(str(z["summary"]))
            arr = {k: z[k] for k in z.files if k != "summary"}
        else:
            with open(path) as f:
                d = json.load(f)
            arr = {k: np.asarray(d[k], dtype=float) for k in ("t", "states", "torques", "torque_lower",
                                                               "torque_upper", "tip_path", "rigid_tip_path")}
        nan = lambda v: float("nan") if v is None else v  # noqa: E731
        ver = d.get("verification")
        if ver is not None:
            ver = {**ver, "refined": RefinedVerification.from_dict(ver.get("refined"))}
        return cls(
            status=Status(d["status"]), message=d["message"], payload_mass=nan(d["payload_mass"]),
            payload_inertia=nan(d["payload_inertia"]), iterations=d["iterations"],
            history=[IterationRecord(**{k: nan(v) for k, v in h.items()}) for h in d["history"]],
            t=arr["t"], states=arr["states"], torques=arr["torques"],
            torque_bounds=(arr["torque_lower"], arr["torque_upper"]), tip_path=arr["tip_path"],
            rigid_tip_path=arr["rigid_tip_path"],
            verification=None if ver is None else Verification(**{k: ver[k] for k in (f.name for f in fields(Verification)) if k in ver}),
            problem=d["problem"], solve_seconds=d["solve_seconds"],
            infeasible_groups=d.get("infeasible_groups", []), settings=d.get("settings", {}),
            returned_iteration=d.get("returned_iteration"), minimum_t_final=d.get("minimum_t_final"),
            flexdlcc_version=d.get("flexdlcc_version"), starts=d.get("starts", []),
            events=[Event(**e) for e in d.get("events", [])])
