"""How a solve ended: a Status, and the events that explain it.

A run records what happened as structured `Event`s (the stopping reason, elastic mode, a
fallback to an earlier iterate, a retry, ...); `Result.message` is rendered from them, so
the message and the data cannot disagree, and a program reads the data instead of parsing
the words.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any

__all__ = ["Status", "Event", "EVENT_KINDS", "render_message", "is_outcome", "STOPPING_TESTS"]

# The stopping tests (paper eqs. 35-37), as the messages name them.
STOPPING_TESTS = "the stopping tests (final-state slack, state change, payload change)"


class Status(str, Enum):
    """How a solve (or one ILP run) ended. A str: compares equal to its value, and JSON and
    the CLI print the value."""

    CONVERGED = "converged"
    NOT_VERIFIED = "not_verified"            # converged (or stopped on an outgrown discretisation), but the continuous re-simulation breaks a tolerance
    MAX_ITERATIONS = "max_iterations"
    TRUST_REGION_COLLAPSED = "trust_region_collapsed"
    LP_INFEASIBLE = "lp_infeasible"
    LP_FAILED = "lp_failed"
    INTERRUPTED = "interrupted"

    def __str__(self) -> str:
        return self.value

    def __format__(self, spec: str) -> str:
        return format(self.value, spec)


def _groups(groups: list) -> str:
    return ", ".join(groups) if groups else "no single constraint family (a combination)"


def _elastic_note(e: "Event") -> str:
    return f"elastic mode after the infeasible LP of iteration {e.iteration}"


def _kg(mass: float) -> str:
    """A payload [kg] for a message: below 1e-9 kg (an LP's round-off about 0), 0."""
    return f"{mass if mass > 1e-9 else 0.0:.4g}"


def _settings(e: "Event", which: int) -> str:
    """A sub_steps_refined event's discretisation before (which 0) or after (1) the refinement."""
    return ", ".join(f"{k} = {v[which]}" for k, v in e.data.get("refined", {"n_sub": e.data["n_sub"]}).items())


def _said(d: dict) -> str:
    """'status, payload kg, verified' of an outcome dict (status, payload_mass, verified)."""
    return f"{d['status']}, {d['payload_mass']:.6g} kg, {'verified' if d['verified'] else 'not verified'}"


# kind -> (how it joins the message: '; ' a clause, '(' a parenthetical note, '' the first
# clause; its text from the event)
_RENDER: dict[str, tuple[str, Any]] = {
    "stopping_tests_met": ("", lambda e: f"{STOPPING_TESTS} were met after {e.iteration} iterations"),
    "first_order_optimal": ("", lambda e: (
        f"first-order optimal after {e.iteration} iterations: the LP over the initial move limits gains "
        f"{e.data['gain']:.2g} <= {e.data['fraction']:g} payload_tol")),
    "locally_infeasible": ("", lambda e: (
        f"locally infeasible after {e.iteration} iterations: the trajectory breaks the constraints ("
        + ", ".join([f"final {k} slack {v:.3g}" for k, v in e.data["slack"].items()]
                    + ([f"path violation {e.data['path_violation']:.3g}"] if e.data["path_violation"] > 0 else []))
        + ", in units of slack_scale) and the LP over the initial move limits takes at most "
        f"{e.data['gain'] / e.data['rho']:.2g} more off them (<= {e.data['threshold']:.2g}): no trajectory "
        f"near this one meets them with {_kg(e.data['payload_mass'])} kg (another initial_torque may find one; "
        "flexdlcc.minimum_t_final, CLI --min-t-final, finds the shortest t_final that reaches the goal)")),
    "max_iterations": ("", lambda e: f"stopped after {e.data['max_iterations']} iterations without meeting {STOPPING_TESTS}"),
    "trust_region_collapsed": ("", lambda e: (
        (f"the proximal weight grew above {e.data['factor']:g} times its start" if e.data["cause"] == "proximal_weight"
         else f"move limits shrank below {e.data['factor']:g} of their initial size")
        + f" at iteration {e.iteration}: the linearisation does not predict the nonlinear rollout")),
    "lp_infeasible": ("", lambda e: (f"the LP of iteration {e.iteration} is infeasible; relaxing {_groups(e.data['groups'])} "
                                     "alone would make it feasible")),
    "lp_failed": ("", lambda e: (f"iteration {e.iteration}: {e.data['error']}; the linearised dynamics are out of range"
                                 if "error" in e.data else
                                 f"the LP engine returned '{e.data['solver_status']}' at iteration {e.iteration}")),
    "interrupted": ("", lambda e: (
        f"interrupted by the user after {'the start' if e.iteration is None else f'iteration {e.iteration}'}"
        + ("" if e.data.get("returned_iteration") is None else
           f"; returned: the best iterate so far (iteration {e.data['returned_iteration']}, "
           f"{e.data['payload_mass']:.6g} kg)"))),
    "interrupted_run": ("", lambda e: (f"interrupted by the user at iteration {e.iteration}; the last accepted "
                                       "iterate is returned")),
    # elastic mode: entered after the infeasible (or failed) LP of `iteration`; resolved (a note)
    # or not (the run's end: the constraints still broken)
    "elastic_mode": ("(", _elastic_note),
    "elastic_unresolved": ("", lambda e: (
        _RENDER[e.data["cause"]["kind"]][1](Event(**e.data["cause"]))
        + (" (a nearly infeasible LP)" if e.data["cause"]["kind"] == "lp_failed" else "")
        + (f"; elastic mode from there on converged to a trajectory that still breaks them (largest scaled "
           f"violation {e.data['violation']:.3g}): no feasible trajectory near this one" if e.data["ended"] == "converged"
           else f"; elastic mode from there on ended ({e.data['ended']}: {e.data['ended_message']}) with the "
                f"constraints still broken (scaled violation {e.data['violation']:.3g})"))),
    "discretisation_outgrown": ("", lambda e: (
        f"stopped at iteration {e.iteration} ({e.data['payload_mass']:.6g} kg): the discrete map's error on its "
        f"trajectory is {e.data['error']:.3g} of the tolerances on n_sub = {e.data['n_sub']} (more than "
        f"{e.data['limit']:g}, the part the LP leaves to the discretisation)")),
    "tip_bound_infeasible": ("(", lambda e: (
        f"the feasibility stage: not even 0 kg meets d_max = {e.data['d_max']:g} m from rest, found in "
        f"{e.data['iterations']} iterations before any tip-bound stage")),
    "verification_failed": ("; ", lambda e: "but the continuous re-simulation breaks: " + "; ".join(e.data["reasons"])),
    "earlier_iterate_returned": ("; ", lambda e: (
        f"the last iterate ({e.data['last_payload_mass']:.6g} kg) does not verify (" + "; ".join(e.data["reasons"])
        + f"), so iterate {e.iteration} ({e.data['payload_mass']:.6g} kg), the best that does, is returned")),
    "goal_missed": ("; ", lambda e: (
        "the goal is not reached (final-state slack, in units of slack_scale: "
        + ", ".join(f"{k} {v:.3g}" for k, v in e.data["slack"].items())
        + f"): it may be unreachable in t_final with {e.data['payload_mass']:.4g} kg, or the ILP stalled short of it "
        "(another initial_torque or more iterations may get there); flexdlcc.minimum_t_final "
        "(CLI: --min-t-final) finds the shortest t_final that reaches it with a given payload")),
    "payload_at_cap": ("; ", lambda e: (
        f"the payload is at the ILP's cap of {e.data['cap']:.4g} kg (PAYLOAD_CAP_FACTOR = {e.data['factor']:g} x "
        "a rigid bang-bang estimate): the iterates are far from feasible (a Problem.payload_max replaces "
        "the cap if a payload that heavy is meant)")),
    "path_capacity": ("; ", lambda e: (
        f"along the path in continuous time (exact tracking, smooth torques) the arm carries "
        f"{e.data['payload_mass']:.6g} kg, bound by the {e.data['binding']['family'].replace('_', ' ')}"
        + (f" of joint {e.data['binding']['joint'] + 1}" if e.data['binding'].get('joint') is not None else "")
        + (f" at t = {e.data['binding']['t']:.4g} s" if e.data['binding'].get('t') is not None else "")
        + "; the solve started there" if e.data["feasible"] else
        "not even 0 kg follows the path in continuous time (" + e.data["binding"]["family"].replace("_", " ")
        + "), so the solve started from 0 kg")),
    "start_diverged": ("; ", lambda e: (f"the automatic initial guess diverged ({e.data['error']}), so the solve "
                                        "started from zero torque")),
    "sub_steps_refined": ("(", lambda e: (
        _settings(e, 0) + " gave a result the continuous model does not verify ("
        + "; ".join(e.data["reasons"]) + "), so it was solved again on " + _settings(e, 1)
        + ("" if e.data["kept"] == "refined" else f", which ended {_said(e.data['other'])}; the first result is kept"))),
    "retry_without_penalty_stages": ("(", lambda e: (
        f"solved again without the penalty stages: with them the solve ended {_said(e.data['other'])}"
        if e.data["kept"] == "retry" else f"a second solve without the penalty stages ended {_said(e.data['other'])}")),
    "retry_from_rigid": ("(", lambda e: (
        "solved again from the rigid counterpart's solution: from zero torque the solve ended "
        + _said(e.data["other"])
        if e.data["kept"] == "retry" else
        f"a second solve from the rigid counterpart's solution ended {_said(e.data['other'])}")),
    "best_of_starts": ("(", lambda e: (
        f"best of {e.data['starts']} starts, from {e.data['start']}; "
        + "; ".join(f"{d['start']}: {_said(d)}" for d in e.data["others"]))),
}


@dataclass
class Event:
    """Something that shaped a result: kind (one of EVENT_KINDS), the iteration it refers to
    (None: none), and its data (plain JSON values: payloads [kg], groups, reasons)."""

    kind: str
    iteration: int | None = None
    data: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in _RENDER:
            raise ValueError(f"unknown event kind {self.kind!r}; one of {', '.join(_RENDER)}")

    def text(self) -> str:
        """The event in words, as the message says it."""
        return _RENDER[self.kind][1](self)


#: Every kind of event a result may carry.
EVENT_KINDS = tuple(_RENDER)


def is_outcome(event: Event) -> bool:
    """The event is how a run ended (the message's main clause; a result carries one)."""
    return _RENDER[event.kind][0] == ""


def render_message(events: list[Event]) -> str:
    """Result.message: the outcome event first, then the others in order as '; ' clauses or
    parenthetical notes."""
    out = ""
    for e in sorted(events, key=lambda e: not is_outcome(e)):
        join, _ = _RENDER[e.kind]
        text = e.text()
        if not out:
            out = text
        elif join == "(":
            out += f" ({text})"
        else:
            out += "; " + text
    return out
