"""The capacity of the arm, not of one discretisation: a convergence study (docs/method.md §7).

A solve answers for the discrete problem it is given: m set points, a torque shape (held or
linear), N clamped-free modes per link. The arm's capacity is the limit as the set points and
the modes are refined; both torque shapes tend to it. `converge` walks towards it level by
level. From the current level it solves one neighbour in each direction, from the current
solution (a level with more modes from the options' own initial guess):

  set_points  twice the set points (n_sub follows the problem's own rule);
  torque      the other torque shape on the same grid (held <-> linear between nodes);
  modes       one more mode on every flexible link (up to max_modes), on the A-stable
              radau3 map (MODE_SCHEME) whose sub-steps do not follow the top mode's stability.

When every neighbour changes the payload by at most rtol (relative) and the level holds on
the refined model (`RefinedVerification.holds`), the study has converged. Otherwise: when the
other torque shape carries more on the same grid it becomes the current level (both are
trajectories the arm can follow; on the paper arm linear torques carry 130 % more at 30 set
points, on a stiff link with a bang-bang optimum held ones 85 % more at 10); else the set-point
or mode neighbour that moved the payload most does (its solve is the one just made), a torque
shape difference alone counting as a set-point error. A direction that cannot be refined any
more (max_set_points, max_modes, the trapezoid scheme's linear torque) is reported as
exhausted: the study then converges in the others only and says so.
"""
from __future__ import annotations

import csv
import json
import logging
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Callable


from .plotting import require_matplotlib, save_figure
from .problem import Problem
from .result import Result, Verdict, plain_data
from .solver import SolverOptions, solve
from .solver.guesses import torques_on_grid

__all__ = ["DIRECTIONS", "MODE_SCHEME", "Level", "Convergence", "converge", "richardson_error"]

_log = logging.getLogger("flexdlcc")

#: The refinement directions, in the order they are tried.
DIRECTIONS = ("set_points", "torque", "modes")
#: The discrete map of a level that adds modes: A-stable, so its sub-steps follow its phase
#: error, not rk4's stability. The paper arm with 0.01 kg m^2 hubs: rk4 needs 149 / 601
#: sub-steps per interval with 2 / 3 modes, radau3 39 / 163; on 2 modes radau3 at 16
#: sub-steps converged and verified in 13 iterations and 5.5 s where rk4 took 28 and 27.5 s,
#: on 3 modes at 64 in 13 iterations and 24 s where rk4 did not finish in 45 min
#: (bench/results/implicit_maps.md).
MODE_SCHEME = "radau3"


@dataclass
class Level:
    """One solve of the study: its discretisation (set_points m, torque 'hold' or 'linear',
    modes per link, n_sub sub-steps per interval its result was solved on, after any
    sub-step refinement) and outcome: payload_mass [kg], status, verified (continuous
    re-simulation on its own model), refined_verified (the verdict on the refined model,
    `RefinedVerification.holds`; None when not checked), iterations, seconds
    [s]; refines: the direction that made it from level `parent` ('start' for the first);
    change: |payload - parent's payload| / max of the two (None for the first); start: where
    its solve started ('previous': the parent's torques and payload; 'options': the options'
    own initial guess, with why when the parent's start was tried first); refined_reasons: why
    it does not hold on the refined model (RefinedVerification.holds_reasons)."""

    index: int
    set_points: int
    torque: str
    modes: list
    n_sub: int
    payload_mass: float
    status: str
    verified: bool
    refined_verified: bool | None
    iterations: int
    seconds: float
    refines: str = "start"
    parent: int | None = None
    change: float | None = None
    start: str = "options"
    refined_reasons: list = field(default_factory=list)

    def label(self) -> str:
        """'m = 60, hold, modes 1/1'."""
        return f"m = {self.set_points}, {self.torque}, modes {'/'.join(map(str, self.modes))}"


@dataclass
class Convergence:
    """Outcome of `converge`.

    converged: every refinement from the final level changed the payload by at most rtol
    and the final level holds on the refined model; payload_mass [kg]: the finest level that
    is converged, verified and holds among the final level and its refinements (NaN when
    none is); error_estimate [kg]: Richardson's estimate of the set-point error (richardson_error)
    plus the last change in each other direction; levels: every solve (Level), in solve order;
    final_level: index of the level the study stopped at; answer_level: index of the level
    payload_mass comes from (None: none); result: that level's Result (else the final level's);
    exhausted: the directions that could not be refined further; message: why it stopped;
    seconds [s]. results holds every level's Result (not serialised in the summary;
    `save` writes each)."""

    converged: bool
    payload_mass: float
    error_estimate: float
    rtol: float
    levels: list
    final_level: int
    answer_level: int | None
    result: Result
    exhausted: list
    message: str
    seconds: float
    results: list = field(default_factory=list, repr=False)

    @property
    def holds(self) -> bool:
        """The study converged and its answer holds on the refined model (an answer whose
        refined check was off does not count)."""
        answer = None if self.answer_level is None else self.levels[self.answer_level]
        return self.converged and answer is not None and answer.refined_verified is True

    def summary(self) -> dict:
        """Plain data (JSON-ready): every field but the Results, the answer's summary as 'result'."""
        d = {k: getattr(self, k) for k in ("converged", "payload_mass", "error_estimate", "rtol", "final_level",
                                           "answer_level", "exhausted", "message", "seconds")}
        d["holds"] = self.holds
        d["levels"] = [asdict(lv) for lv in self.levels]
        d["result"] = self.result.summary()
        return plain_data(d)

    def describe(self) -> str:
        """The study in a few lines: the verdict first, then one line per level."""
        head = (f"capacity {self.payload_mass:.6g} kg (± {self.error_estimate:.2g} kg), converged to "
                f"{self.rtol:.0%} and holds on the refined model" if self.holds else
                f"NOT converged: {self.message}")
        lines = [head]
        for lv in self.levels:
            change = "" if lv.change is None else f", {lv.change:+.1%} from level {lv.parent} ({lv.refines})"
            holds = {True: "holds", False: "does not hold", None: "refined check off"}[lv.refined_verified]
            lines.append(f"  level {lv.index}: {lv.label()}, n_sub {lv.n_sub}: {lv.payload_mass:.6g} kg, "
                         f"{lv.status}, {'verified' if lv.verified else 'not verified'}, {holds}, "
                         f"{lv.iterations} it, {lv.seconds:.1f} s{change}")
        return "\n".join(lines)

    def save(self, path: str, plots: bool = True, formats: tuple = ("png",)) -> list[str]:
        """Write the study into folder `path`: convergence.json (summary), levels.csv (one row
        per level), result/ (the answer's Result, as Result.save writes it), levels/NN/ (each
        level's Result) and, with plots, convergence.<fmt> (payload against level). Returns
        the files and folders written."""
        os.makedirs(path, exist_ok=True)
        written = [os.path.join(path, "convergence.json"), os.path.join(path, "levels.csv")]
        with open(written[0], "w") as f:
            json.dump(self.summary(), f, indent=2)
        cols = ["index", "set_points", "torque", "modes", "n_sub", "payload_mass", "status", "verified",
                "refined_verified", "iterations", "seconds", "refines", "parent", "change", "start", "refined_reasons"]
        with open(written[1], "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(cols)
            for lv in self.levels:
                row = asdict(lv)
                row["modes"] = "/".join(map(str, lv.modes))
                row["refined_reasons"] = "; ".join(lv.refined_reasons)
                w.writerow([row[c] for c in cols])
        written.append(self.result.save(os.path.join(path, "result")))
        for lv, r in zip(self.levels, self.results):
            written.append(r.save(os.path.join(path, "levels", f"{lv.index:02d}")))
        if plots:
            written += save_figure(figure(self), os.path.join(path, "convergence"), formats)
        return written


def figure(study: Convergence) -> Any:
    """Payload [kg] of every level against its index, coloured by the direction that made it,
    filled where the level holds on the refined model, with its discretisation as a label
    (a matplotlib Figure)."""
    plt = require_matplotlib()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    colours = {"start": "black", "set_points": "tab:blue", "torque": "tab:orange", "modes": "tab:green"}
    for lv in study.levels:
        y = lv.payload_mass if math.isfinite(lv.payload_mass) else 0.0
        if lv.parent is not None:
            p = study.levels[lv.parent]
            ax.plot([p.index, lv.index], [p.payload_mass, y], color=colours[lv.refines], lw=1, alpha=0.6)
        ax.plot(lv.index, y, "o", ms=8, color=colours[lv.refines],
                mfc=colours[lv.refines] if lv.refined_verified else "white",
                label=lv.refines.replace("_", " "))
        ax.annotate(f"{lv.set_points}, {lv.torque}, {'/'.join(map(str, lv.modes))}", (lv.index, y),
                    textcoords="offset points", xytext=(4, 6), fontsize=7)
    if study.answer_level is not None:
        ax.axhline(study.payload_mass, color="grey", ls="--", lw=1)
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    ax.legend(unique.values(), [f"refines {k}" if k != "start" else k for k in unique], fontsize=8)
    ax.set_xlabel("level (solve order)")
    ax.set_ylabel("payload [kg]")
    ax.set_title("convergence study: filled = holds on the refined model" +
                 (f"; capacity {study.payload_mass:.4g} kg" if study.holds else "; not converged"), fontsize=9)
    fig.tight_layout()
    return fig


def richardson_error(levels: list, final: int) -> float:
    """Richardson's estimate [kg] of the set-point error of level `final`'s set-point
    refinement (the level made from it by doubling m): |P_2m - P_m| / (2^p - 1), the order p
    measured from a third level at m / 2 of the same torque shape and modes when the study has
    one (clipped to [0.5, 4]), else 1 for held torque and 2 for linear (the order of the
    torque's approximation). 0 when there is no set-point refinement of it."""
    base = levels[final]
    same = lambda lv, m: lv.set_points == m and lv.torque == base.torque and lv.modes == base.modes  # noqa: E731
    fine = [lv for lv in levels if same(lv, 2 * base.set_points)]
    if not fine:
        return 0.0
    d_fine = abs(fine[-1].payload_mass - base.payload_mass)
    p = 1.0 if base.torque == "hold" else 2.0
    coarse = [lv for lv in levels if base.set_points % 2 == 0 and same(lv, base.set_points // 2)]
    if coarse and d_fine > 0:
        d_coarse = abs(base.payload_mass - coarse[-1].payload_mass)
        if d_coarse > 0:
            p = min(max(math.log2(d_coarse / d_fine), 0.5), 4.0)
    return d_fine / (2 ** p - 1)


def _refine(problem: Problem, direction: str, max_set_points: int, max_modes: int,
            mode_scheme: str | None = None) -> Problem | None:
    """The problem refined one step in `direction`, or None when it cannot be refined; a mode
    refinement on the discrete map mode_scheme (None: the problem's), its n_sub automatic."""
    if direction == "set_points":
        m = 2 * problem.set_points
        return problem.replace(set_points=m) if m <= max_set_points else None
    if direction == "torque":  # the other shape on the same grid (the trapezoid scheme is linear only)
        if problem.scheme_used == "trapezoid":
            return None
        return problem.replace(torque="hold" if problem.linear_torque else "linear")
    if direction == "modes":
        arm = problem.arm
        if not arm.flexible or arm.max_modes >= max_modes:
            return None
        more = arm.with_modes(lambda n: n + 1)
        return problem.replace(arm=more) if mode_scheme is None else \
            problem.replace(arm=more, scheme=mode_scheme, n_sub=None)
    raise ValueError(f"direction must be one of {', '.join(DIRECTIONS)}, got {direction!r}")


def _change(a: float, b: float) -> float:
    """|a - b| relative to the larger (0 when both are 0; inf when either is not finite)."""
    if not (math.isfinite(a) and math.isfinite(b)):
        return math.inf
    top = max(abs(a), abs(b))
    return 0.0 if top == 0 else abs(a - b) / top


def _holds(r: Result) -> bool | None:
    """The refined verdict of r: RefinedVerification.holds; None when the refined check did not
    run on a flexible arm; a rigid arm has nothing to refine and holds when it verifies."""
    ref = r.verification.refined if r.verification is not None else None
    if ref is not None:
        return bool(ref.holds)
    return None if r.verdict == Verdict.OPTIMISED_MODEL_ONLY else bool(r.verified)


def converge(problem: Problem, rtol: float = 0.01, options: SolverOptions | None = None,
             directions: tuple = DIRECTIONS, max_set_points: int = 960, max_modes: int = 4,
             max_levels: int = 16, max_seconds: float = math.inf, progress: bool | Callable[[str], None] = True,
             mode_scheme: str | None = MODE_SCHEME, **option_fields: Any) -> Convergence:
    """The arm's capacity: solve `problem`, then refine it level by level (module docstring)
    until one more refinement in every direction changes the payload by at most rtol and the
    level holds on the refined model.

    rtol: relative payload change that counts as converged (0.01: 1 %); options (or their
    fields as keyword arguments): the SolverOptions of every solve (the first level's initial
    guess is theirs, every later level starts from the torques and payload of the level it
    refines); directions: which of DIRECTIONS to refine; max_set_points, max_modes (per link):
    the finest set-point count and mode count tried; max_levels: solves at most; max_seconds
    [s]: no new level is started after this; progress: a line per level on stderr (True),
    none (False), or a callable that takes each line (each also an INFO record of the logger
    'flexdlcc'); mode_scheme: the discrete map of a level that adds modes (MODE_SCHEME;
    None: the problem's own).
    Returns a Convergence."""
    if not isinstance(problem, Problem):
        raise ValueError(f"problem must be a flexdlcc.Problem, got {type(problem).__name__}")
    if not (isinstance(rtol, (int, float)) and 0 < rtol < 1):
        raise ValueError(f"rtol must be in (0, 1) (a relative payload change), got {rtol!r}")
    bad = [d for d in directions if d not in DIRECTIONS]
    if bad or not directions:
        raise ValueError(f"directions must be a non-empty subset of {DIRECTIONS}, got {directions!r}")
    if options is None:
        options = SolverOptions(**option_fields)
    elif option_fields:
        raise ValueError("pass either options or keyword arguments, not both")
    show = progress if callable(progress) else (lambda line: print(line, file=sys.stderr, flush=True)) \
        if progress else (lambda line: None)

    def say(line: str) -> None:
        _log.info("%s", line)  # the logger 'flexdlcc' has every line, whatever the display
        show(line)

    t0 = time.perf_counter()
    levels: list[Level] = []
    results: list[Result] = []
    problems: list[Problem] = []

    def run(prob: Problem, parent: int | None, refines: str) -> int:
        t = time.perf_counter()
        start = "options"
        if parent is None or refines == "modes":
            # A level with more modes starts from the options' own guess: the extra modes move
            # the optimum by a fifth or more and the coarse one breaks the finer model's motor
            # bounds (hub arm, 2 modes on radau3, 39 sub-steps: 113 iterations and 132 s from the
            # 1-mode optimum, 15 and 38 s from the default start, both to 0.4893 kg).
            r = solve(prob, options)
        else:
            prev = results[parent]
            guess = torques_on_grid(prev.t, prev.torques, prob)
            r = solve(prob, replace(options, initial_torque=guess, initial_payload=prev.payload_mass))
            start = "previous"
            if not (r.converged and r.verified):
                # The previous level's torques are no start for this one (held torques
                # interpolated to linear nodes ended lp_infeasible on a stiff link): the
                # options' own start, the better of the two kept.
                cold = solve(prob, options)
                if _rank(cold) > _rank(r):
                    r, start = cold, f"options (the previous level's start ended {r.status})"
        idx = len(levels)
        lv = Level(index=idx, set_points=prob.set_points, torque="linear" if prob.linear_torque else "hold",
                   modes=[l.modes for l in prob.arm.links], n_sub=int((r.problem or {}).get("n_sub", prob.n_sub_used)),
                   payload_mass=float(r.payload_mass),
                   status=str(r.status), verified=bool(r.verified), refined_verified=_holds(r),
                   iterations=int(r.iterations), seconds=time.perf_counter() - t, refines=refines, parent=parent,
                   start=start, refined_reasons=_refined_reasons(r),
                   change=None if parent is None else _change(r.payload_mass, results[parent].payload_mass))
        levels.append(lv)
        results.append(r)
        problems.append(prob)
        change = "" if lv.change is None else f"; {lv.change:.2%} from level {parent} ({refines})"
        say(f"converge: level {idx} ({lv.label()}, n_sub {lv.n_sub}): {lv.payload_mass:.6g} kg, {lv.status}, "
            f"{'verified' if lv.verified else 'not verified'}, refined "
            f"{ {True: 'holds', False: 'does not hold', None: 'not checked'}[lv.refined_verified] }, "
            f"{lv.iterations} it, {lv.seconds:.1f} s{change}")
        return idx

    def ok(i: int) -> bool:
        return levels[i].status == "converged" and levels[i].verified

    current = run(problem, None, "start")
    exhausted: list[str] = []
    message = ""
    converged = False
    while True:
        children: dict[str, int] = {}
        exhausted = []
        for d in directions:
            fine = _refine(problems[current], d, max_set_points, max_modes, mode_scheme)
            if fine is None:
                exhausted.append(d)
                continue
            known = [i for i, lv in enumerate(levels) if _key(lv) == _key_of(fine)]
            if known:  # solved already (the other torque shape of a level that switched to it)
                children[d] = known[-1]
                continue
            if len(levels) >= max_levels or time.perf_counter() - t0 > max_seconds:
                break
            children[d] = run(fine, current, d)
        if len(children) < len([d for d in directions if d not in exhausted]):
            message = (f"stopped at {len(levels)} levels (max_levels {max_levels})" if len(levels) >= max_levels else
                       f"stopped after {time.perf_counter() - t0:.0f} s (max_seconds {max_seconds:g})")
            break
        change = {d: _change(levels[i].payload_mass, levels[current].payload_mass) for d, i in children.items()}
        good = {d: i for d, i in children.items() if ok(i)}
        other_shape = good.get("torque")
        if other_shape is not None and change["torque"] > rtol and (
                not ok(current) or levels[other_shape].payload_mass > levels[current].payload_mass):
            # The other torque shape carries more on the same grid: it is the better
            # discretisation there (a feasible trajectory of the arm either way), go on with it.
            current = other_shape
            continue
        # Hold and linear differ by the set points' error: a torque change is refined in m.
        moved = {d: i for d, i in good.items() if d != "torque" and change[d] > rtol}
        if not moved and "torque" in good and change["torque"] > rtol and "set_points" in good:
            moved = {"set_points": good["set_points"]}
        if moved:  # the refinement that moved the payload most becomes the next level
            current = max(moved.values(), key=lambda i: _change(levels[i].payload_mass, levels[current].payload_mass))
            continue
        failed = [i for i in children.values() if not ok(i)]
        if failed:
            lv = levels[failed[0]]
            message = (f"level {lv.index} ({lv.label()}) ended {lv.status}"
                       f"{'' if lv.verified else ', not verified'}: its {lv.refines} refinement cannot be judged")
            break
        if not ok(current) and good:  # the refinements agree and solve where this level did not
            current = max(good.values(), key=lambda i: _fineness(levels[i]))
            continue
        if "torque" in good and change["torque"] > rtol:
            message = (f"at level {current} hold and linear torques differ by {change['torque']:.1%} and the set "
                       f"points cannot be refined further (max_set_points {max_set_points})")
            break
        if ok(current) and levels[current].refined_verified is not False:
            converged = True
            message = (f"every refinement from level {current} changes the payload by at most {rtol:.0%}"
                       + (f" ({', '.join(exhausted)} not refinable further)" if exhausted else ""))
            break
        if "modes" in good:  # converged in the payload, not holding: the refined check asks for modes
            current = good["modes"]
            continue
        message = (f"the payload converged at level {current}, but it does not hold on the refined model and no "
                   f"more modes can be added (max_modes {max_modes})" if ok(current) else
                   f"level {current} ended {levels[current].status} and has no refinement left")
        break
    answer = _answer(levels, [current] + list(children.values()), converged)
    chosen = results[answer if answer is not None else current]
    error = math.nan
    if converged:
        # Richardson in m, plus the last change in each other direction [kg].
        others = sum(change[d] for d in children if d != "set_points")
        error = richardson_error(levels, current) + others * abs(levels[current].payload_mass)
    study = Convergence(converged=converged, payload_mass=levels[answer].payload_mass if answer is not None else math.nan,
                        error_estimate=error, rtol=rtol, levels=levels, final_level=current, answer_level=answer,
                        result=chosen, exhausted=exhausted, message=message, seconds=time.perf_counter() - t0,
                        results=results)
    say("converge: " + study.describe().splitlines()[0])
    return study


def _answer(levels: list, family: list, converged: bool) -> int | None:
    """The finest level that is converged, verified and holds among `family` (the final level
    and its refinements; finest: most modes, then most set points, then linear torque); None
    when the study did not converge or none of them does."""
    if not converged:
        return None
    good = [levels[i] for i in family
            if levels[i].status == "converged" and levels[i].verified and levels[i].refined_verified is not False]
    return max(good, key=_fineness).index if good else None


def _key(lv: Level) -> tuple:
    """A level's discretisation."""
    return (lv.set_points, lv.torque, tuple(lv.modes))


def _key_of(problem: Problem) -> tuple:
    return (problem.set_points, "linear" if problem.linear_torque else "hold", tuple(l.modes for l in problem.arm.links))


def _refined_reasons(r: Result) -> list:
    ref = r.verification.refined if r.verification is not None else None
    return [] if ref is None else list(ref.holds_reasons)


def _rank(r: Result) -> tuple:
    """Which of two solves of one level to keep: converged and verified first, then the payload."""
    return (r.converged and r.verified, r.verified, r.payload_mass if math.isfinite(r.payload_mass) else -math.inf)


def _fineness(lv: Level) -> tuple:
    """Order of refinement: most modes, then most set points, then linear torque."""
    return (sum(lv.modes), lv.set_points, lv.torque == "linear")
