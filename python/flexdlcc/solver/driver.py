"""solve(): a whole solve as its stages (`plan_stages`), each an ILP run (`GridSolver`) from
the previous one's torques and payload; the initial guesses that need runs of their own (the
rigid counterpart, the probes of 'best'); several starts; the retries (without the penalty
stages, from the rigid solution); the best iterate after Ctrl-C."""
from __future__ import annotations

import math
import os
import time
from dataclasses import replace
from typing import Any

import numpy as np

from ..result import IterationRecord, Result
from ..verify import verify_refined, warn_refined
from .guesses import initial_torques, interpolate_torques, torques_on_grid, track_path
from ..path_capacity import path_capacity
from ..problem import Problem, rigid_counterpart
from .iteration import GridSolver, Iterates, RolloutError, RunEnd, finish_run
from .merit import Merit
from .options import SolverOptions, solve_arguments, start_label
from .progress import Progress
from .stages import plan_stages, refuse_hopeless_lps
from ..status import Event, Status, render_message
from ..sub_steps import SubStepChoice, at_torques
from .scales import light_hubs

__all__ = ["solve", "PENALTY_STAGE_CAP"]


class _Interrupted(Exception):
    """Ctrl-C inside a run that cannot return a result of the user's problem itself."""


def solve(problem: Problem, options: SolverOptions | None = None, **kwargs: Any) -> Result:
    """Maximum payload of `problem` by Iterative Linear Programming.

    options: SolverOptions (or its fields as keyword arguments). The solve runs the stages of
    `plan_stages` (continuation stages, coarse grids, last the problem itself), each an ILP
    run (`GridSolver`) from the previous one's torques and payload, for up to max_iterations.
    Returns a Result (payload [kg], trajectory, history, events, verification)."""
    options = solve_arguments(problem, options, kwargs)
    result = _solve_from_starts(problem, options) if options.starts is not None else _solve(problem, options)
    _check_refined(problem, options, result)
    return result


def _check_refined(problem: Problem, options: SolverOptions, result: Result) -> None:
    """The refined-model verification (verify_refined), once, of the result solve() returns:
    not of the candidates it discards (earlier iterates tried when the last does not verify,
    the run that a retry or another start beats)."""
    v = result.verification
    if options.verify and v is not None:
        v.refined = verify_refined(problem, result.torques, result.payload_mass, result.payload_inertia,
                                   rtol=options.verify_rtol)
        warn_refined(v.refined)


def _solve(problem: Problem, options: SolverOptions) -> Result:
    """solve() without the refined-model check: the stages, coarse grids and the retry."""
    stages = plan_stages(problem, options)
    refuse_hopeless_lps(problem, options, [st.set_points for st in stages])
    t0 = time.perf_counter()
    result = None
    history: list[IterationRecord] = []
    iterates = Iterates()
    penalty_cap = None
    start_events: list[Event] = []
    try:
        for level, stage in enumerate(stages):
            last = stage.final
            stage_opt, elastic_rho, cap = options, None, None
            if stage.rho is not None:
                stage_opt, elastic_rho = replace(options, rho=stage.rho), options.rho
                if penalty_cap is None:
                    penalty_cap = _penalty_stage_cap(problem.replace(set_points=stages[0].set_points), options,
                                                     history, iterates)
                if math.isfinite(penalty_cap):
                    cap = penalty_cap
            prob = stage.problem(problem, payload_max=cap)
            label = stage.label(level, len(stages), problem)
            if stage.feasibility:
                check = _tip_feasibility(problem, prob, options, label, f"stage {level + 1}/{len(stages)}", history)
                if check is not None:  # the bound cannot be met: that is the answer
                    result = check
                    break
                continue

            def run(T0: np.ndarray, mp0: float, dT: float | None, dm: float | None, Ip0: float | None = None) -> Result:
                with Progress.stage(label):
                    run = GridSolver(prob, stage_opt, iterates=iterates, first_iteration=len(history),
                                     final_level=last, elastic_rho=elastic_rho)
                    return run.solve(T0, mp0, dT, dm, Ip0)

            if result is None:
                dT, dm = options.torque_move_limit, options.payload_move_limit
                try:
                    result = run(*_initial_guess(prob, options, history, iterates, start_events), dT, dm)
                except RolloutError as exc:
                    if not (isinstance(options.initial_torque, str) and options.initial_torque == "auto"):
                        raise
                    # The automatic guess diverged (e.g. explicit Euler with n_sub = 1 rings up a
                    # torque step); zero torque keeps the arm at rest, which every map rolls out.
                    start_events.append(Event("start_diverged", data={"error": str(exc)}))
                    result = run(initial_torques(prob, "zero"), options.initial_payload, dT, dm)
            else:
                T0 = interpolate_torques(result, prob)
                mp0, Ip0 = result.payload_mass, result.payload_inertia
                if prob.q_path is not None and prob.set_points != result.t.size - 1:
                    # held coarse torques leave a finer grid's path points: back onto the path
                    T0 = track_path(prob, T0, mp0)
                dT, dm = options.torque_move_limit, options.payload_move_limit
                if stages[level - 1].modes is None:
                    # Near the last stage's solution (another grid or tolerance): smaller first
                    # moves. After a coarser model the optimum moves by a fifth or more on the
                    # paper arm, and the run starts as from any guess (hubs 0.01 kg m^2 on 2
                    # modes from the 1-mode optimum: 365 iterations with these, 103 without).
                    dT, dm = _near_move_limits(prob, options, mp0)
                result = run(T0, mp0, dT, dm, Ip0)
            for h in result.history:
                h.phase = "main" if last else f"stage {level + 1}/{len(stages)}"
            history.extend(result.history)
            if result.status == Status.INTERRUPTED:  # the best iterate of every run, verified
                raise _Interrupted
            going_on = ("converged", "not_verified", "max_iterations", "trust_region_collapsed")
            if options.elastic:  # the next stage goes on from the least-violating trajectory
                going_on += ("lp_infeasible",)
            if result.status not in going_on and not last:
                break
        result = _refine_sub_steps(problem, options, result, history, iterates)
    except (KeyboardInterrupt, _Interrupted):
        result = _interrupted_result(problem, options, iterates, history)
    result.history = history
    result.iterations = len(history)
    if start_events:
        result.events.extend(start_events)
        result.message = render_message(result.events)
    result.solve_seconds = time.perf_counter() - t0
    result.settings = options.describe()
    result.settings["mesh_used"] = [st.set_points for st in stages if st.grid_only]
    if (options.penalty_continuation is None and any(st.rho is not None for st in stages)
            and result.status in ("max_iterations", "trust_region_collapsed", "not_verified", "lp_infeasible")
            and not result.verified):
        result = _retry_without_penalty_stages(problem, options, result)
    auto = isinstance(options.initial_torque, str) and options.initial_torque == "auto"
    if (auto and _auto_start(problem) == "zero" and problem.torque_limits
            and problem.arm.flexible
            and result.status not in (Status.CONVERGED, Status.NOT_VERIFIED, Status.INTERRUPTED)):
        result = _retry_from_rigid(problem, options, result)
    return result


def _tip_feasibility(problem: Problem, check: Problem, options: SolverOptions, label: str, phase: str,
                     history: list) -> Result | None:
    """The plan's feasibility stage (stages.TIP_FEASIBILITY_CHECK): the problem at 0 kg (check)
    with its tip bound from the first iteration, from zero torque, verified on the problem's own
    grid and not refined. None when it finds a trajectory that meets the bound (the plan goes on
    from its own start); else its result, lp_infeasible, the tip polygon blamed beside the
    families it still breaks, as the solve's answer. Its iterations join the history as `phase`."""
    opt = replace(options, refine_sub_steps=0)
    with Progress.stage(label):
        run = GridSolver(check, opt, iterates=Iterates(), first_iteration=len(history), final_level=True)
        result = run.solve(initial_torques(check, "zero"), 0.0, options.torque_move_limit, options.payload_move_limit)
    for h in result.history:
        h.phase = phase
    history.extend(result.history)
    if result.status == Status.INTERRUPTED:
        raise _Interrupted
    if result.status != Status.LP_INFEASIBLE:
        return None
    result.events = list(result.events) + [Event("tip_bound_infeasible", data={
        "d_max": problem.d_max, "iterations": len(result.history)})]
    result.message = render_message(result.events)
    result.infeasible_groups = ["tip_deflection"] + [g for g in result.infeasible_groups if g != "tip_deflection"]
    result.problem = problem.describe()
    return result


def _near_move_limits(problem: Problem, options: SolverOptions, mp0: float) -> tuple[float, float]:
    """The first move limits [N m, kg] of a run that starts near the solution of a problem
    almost the same (another grid, tolerance or n_sub): a quarter of the largest stall torque
    and 5 % of the payload mp0 [kg] (at least 1 g), unless the options set them."""
    dT, dm = options.torque_move_limit, options.payload_move_limit
    return (0.25 * float(problem.K1.max()) if dT is None else dT,
            max(0.05 * mp0, 1e-3) if dm is None else dm)


def _refinement(problem: Problem, options: SolverOptions, failed: list, result: Result) -> dict:
    """What to refine for a result whose re-simulation fails the checks `failed`
    (verify.CHECKS): a motor bound or the tip deflection broken between the sub-step points
    where the LP holds it, while those points are sparser than the sub-steps, doubles the
    points (substep_points, tip_substep_points); anything else (the final state, a bound held
    at every sub-step) refines n_sub: to what the 'error' rule measures on the result's own
    torques (sub_steps.at_torques), or twice n_sub where the map already meets its target at
    the grid points (the error is then between them) or meets it nowhere up to
    sub_steps.MAX_TRIAL. {name: (old, new)} for n_sub and the options."""
    held_at = {"tip_deflection": "tip_substep_points", "torque_bound": "substep_points"}
    change: dict = {}
    for check in failed:
        points = getattr(options, held_at[check]) if check in held_at else None
        if points is not None and points < problem.n_sub_used - 1:  # sparser than the interior sub-steps
            change[held_at[check]] = (points, max(1, 2 * points))
    if not failed or any(held_at.get(check) not in change for check in failed):
        n = problem.n_sub_used
        measured = at_torques(problem, result.torques, result.payload_mass, n_min=n)
        change["n_sub"] = (n, measured.n_sub if measured.met and measured.n_sub > n else 2 * n)  # points per interval stay
    return change


def _refine_sub_steps(problem: Problem, options: SolverOptions, result: Result, history: list,
                      iterates: Iterates) -> Result:
    """SolverOptions.refine_sub_steps: a result that converged on the discrete problem but that
    the continuous model does not verify is the optimum of a discrete problem too coarse for
    the constraints active at it (or a run stopped on it, GridSolver.discretisation_outgrown).
    With n_sub chosen automatically, solve again from it on the refined discretisation
    (`_refinement`: the sub-steps its torques need, twice the sub-steps, or twice the points
    where the broken rows are held), and keep the better result (`_ranking`: verified first); up to
    refine_sub_steps times while the result stays unverified. The history holds every run (the
    earlier ones as phase 'n_sub N')."""
    if problem.n_sub is not None or not options.verify:
        return result
    rank = _ranking(problem, options)
    current, opt = problem, options
    for done in range(options.refine_sub_steps):
        if result.status != Status.NOT_VERIFIED:
            break
        # why the converged iterate does not verify (the result may be an earlier iterate that does)
        failure = next((e.data for e in result.events if e.kind == "verification_failed"),
                       {"reasons": result.verification.reasons, "failed": result.verification.failed})
        reasons = list(failure["reasons"])
        outgrown = next((e for e in result.events if e.kind == "discretisation_outgrown"), None)
        if outgrown is not None:
            reasons.insert(0, outgrown.text())
        change = _refinement(current, opt, list(failure["failed"]), result)
        n_sub = current.n_sub_used
        fine = current if "n_sub" not in change else current.replace(sub_step_choice=SubStepChoice(
            "error", change["n_sub"][1], current.phase_n_sub, "result", note=f"refined from {n_sub} sub-steps"))
        # (the finer run is still on the 'error' rule: it watches its own iterates, while
        # refinements remain)
        opt = replace(opt, **{k: v[1] for k, v in change.items() if k != "n_sub"},
                      refine_sub_steps=options.refine_sub_steps - done - 1)
        said = [", ".join(f"{k} = {v[i]}" for k, v in change.items()) for i in (0, 1)]
        Progress.announce(options.progress, f"the result on {said[0]} does not verify ({'; '.join(reasons)}); "
                          f"solving again on {said[1]}")
        for h in history:
            if h.phase == "main":
                h.phase = f"n_sub {n_sub}"
        iterates.feasible = []  # the fallbacks of the finer run are its own iterates
        dT, dm = _near_move_limits(fine, opt, result.payload_mass)
        with Progress.stage(said[1]):
            run = GridSolver(fine, opt, iterates=iterates, first_iteration=len(history), final_level=True)
            refined = run.solve(result.torques, result.payload_mass, dT, dm, result.payload_inertia)
        history.extend(refined.history)
        if refined.status == Status.INTERRUPTED:
            raise _Interrupted
        kept = "refined" if rank(refined) > rank(result) else "first"
        best, other = (refined, result) if kept == "refined" else (result, refined)
        best.events = list(best.events) + [Event("sub_steps_refined", data={
            "n_sub": [n_sub, fine.n_sub_used], "refined": {k: list(v) for k, v in change.items()},
            "reasons": reasons, "kept": kept,
            "other": {"status": other.status, "payload_mass": other.payload_mass, "verified": other.verified}})]
        best.message = render_message(best.events)
        result, current = best, fine
        if kept == "first":
            break
    return result


def _ranking(problem: Problem, options: SolverOptions) -> Any:
    """The order of two results of the same problem (the higher the better): verified first,
    then converged, then the merit on the problem itself (rho = options.rho)."""
    ev = Merit(problem, options)

    def rank(r: Result) -> tuple:
        merit = ev.merit(r.states, r.torques, r.payload_mass, r.payload_inertia)[0] if r.states.size else -math.inf
        return r.verified, r.converged, merit
    return rank


def _solve_one_start(problem: Problem, options: SolverOptions, how: Any) -> Result:
    """One of the starts: a whole solve from initial_torque = how (in a worker process)."""
    return _solve(problem, replace(options, starts=None, start_workers=None, initial_torque=how))


def _solve_from_starts(problem: Problem, options: SolverOptions) -> Result:
    """SolverOptions.starts: one independent solve per initial guess, the best returned."""
    starts = options.starts
    workers = options.start_workers or min(len(starts), os.cpu_count() or 1)
    t0 = time.perf_counter()
    Progress.announce(options.progress, f"solving from {len(starts)} starts ({', '.join(map(start_label, starts))})"
                       f" on {workers} process{'es' if workers > 1 else ''}")
    if workers == 1:
        results = [_solve_one_start(problem, options, how) for how in starts]
    else:
        import concurrent.futures as cf
        # Each start is a whole solve; callbacks and progress bars stay in this process. The
        # platform's start method (fork on Linux: a script needs no __main__ guard there).
        worker_opt = replace(options, callback=None, progress=False)
        with cf.ProcessPoolExecutor(workers) as pool:
            futures = [pool.submit(_solve_one_start, problem, worker_opt, how) for how in starts]
            try:
                results = [f.result() for f in futures]
            except KeyboardInterrupt:
                for f in futures:
                    f.cancel()
                pool.shutdown(wait=False, cancel_futures=True)
                raise
    rank = _ranking(problem, options)
    best_i = max(range(len(results)), key=lambda i: rank(results[i]))
    best = results[best_i]
    best.starts = [{"start": start_label(how), "status": r.status, "verified": r.verified,
                    "payload_mass": r.payload_mass, "iterations": r.iterations,
                    "solve_seconds": r.solve_seconds, "returned": i == best_i, "message": r.message}
                   for i, (how, r) in enumerate(zip(starts, results))]
    best.events.append(Event("best_of_starts", data={
        "starts": len(starts), "start": best.starts[best_i]["start"],
        "others": [{k: d[k] for k in ("start", "status", "payload_mass", "verified")} for d in best.starts
                   if not d["returned"]]}))
    best.message = render_message(best.events)
    best.solve_seconds = time.perf_counter() - t0
    best.settings = options.describe()
    Progress.announce(options.progress, f"keeping the result from the {best.starts[best_i]['start']} start "
                       f"({best.status}, {best.payload_mass:.6g} kg)")
    return best


PENALTY_STAGE_CAP = 2.0


def _penalty_stage_cap(problem: Problem, options: SolverOptions, history: list, iterates: Iterates) -> float:
    """Payload bound [kg] of the penalty stages: PENALTY_STAGE_CAP x the DLCC of the rigid
    counterpart (inf without motor limits, or if that solve does not converge). At rho = 0.1
    the merit rewards payload far more than it penalises a missed goal (a bounded violation),
    so a stage could climb to payloads that no later stage pulls back (paper arm, d_max =
    0.02 m: 7,000 kg within 34 iterations)."""
    if not problem.torque_limits:
        return math.inf
    _, _, rigid = _rigid_start(problem, options, iterates)
    history.extend(rigid.history)
    if rigid.status == Status.INTERRUPTED:
        raise _Interrupted
    if rigid.status != "converged":
        return math.inf
    return float(min(problem.payload_bound, PENALTY_STAGE_CAP * rigid.payload_mass))


def _retry_without_penalty_stages(problem: Problem, options: SolverOptions, first: Result) -> Result:
    """The default penalty stages can climb to a payload whose end state the later stages
    cannot pull back (paper arm, d_max = 0.05 m: 0.57 kg, 0.042 rad short of the goal after
    1648 iterations). Solve again without them and keep the better of the two results."""
    return _solve_again(problem, options, first, replace(options, penalty_continuation=()),
                        "retry_without_penalty_stages", "without the penalty stages",
                        ("retry without penalty stages: ", "retry: "))


def _retry_from_rigid(problem: Problem, options: SolverOptions, first: Result) -> Result:
    """A heavy-hub arm solved from zero torque (initial_torque 'auto') whose run did not end at an
    optimum of the discrete problem (lp_infeasible, trust_region_collapsed, max_iterations,
    lp_failed; a not_verified optimum is the refinement's, `_refine_sub_steps`): solve again from
    the rigid counterpart's solution (`initial_torque` 'rigid') and keep the better. From zero
    torque the linearisation can stall where the torques are bang-bang but for one interval: the
    stiff one-link arm with a 0.3 kg m^2 hub ends locally infeasible there at 0.624 kg after 10
    iterations, and converges, verified, at 0.231955 kg in 10 more from the rigid solution."""
    return _solve_again(problem, options, first, replace(options, initial_torque="rigid"),
                        "retry_from_rigid", "from the rigid counterpart's solution",
                        ("retry from the rigid solution: ", "rigid start: "))


def _solve_again(problem: Problem, options: SolverOptions, first: Result, again: SolverOptions, kind: str,
                 how: str, names: tuple[str, str]) -> Result:
    """A second whole solve with the options `again` after `first`; the better of the two by
    `_ranking` (verified first, then converged, then the higher merit), with an event `kind`
    (data: kept 'retry' or 'first', the other's outcome). The history holds both runs, the
    second's iterations numbered on, its runs named with names[0] on the display and its
    phases prefixed by names[1]."""
    said = lambda r: f"{r.status}, {r.payload_mass:.6g} kg, {'verified' if r.verified else 'not verified'}"  # noqa: E731
    offset = len(first.history)
    Progress.announce(options.progress, f"the solve ended after {offset} iterations ({said(first)}); solving again "
                       f"{how} (iterations numbered on from {offset + 1})")
    with Progress.retry(names[0], offset):
        retry = _solve(problem, again)
    for h in retry.history:
        h.iteration += offset
        h.phase = names[1] + h.phase
    if retry.returned_iteration is not None:
        retry.returned_iteration += offset
    rank = _ranking(problem, options)
    best, other = (retry, first) if rank(retry) > rank(first) else (first, retry)
    best.events.append(Event(kind, data={
        "kept": "retry" if best is retry else "first",
        "other": {"status": other.status, "payload_mass": other.payload_mass, "verified": other.verified}}))
    best.message = render_message(best.events)
    best.history = first.history + retry.history
    best.iterations = len(best.history)
    best.solve_seconds = first.solve_seconds + retry.solve_seconds
    Progress.announce(options.progress, f"keeping the {'retry' if best is retry else 'first solve'} ("
                       f"{said(best)}; the {'first solve' if best is retry else 'retry'} ended "
                       f"{said(first if best is retry else retry)})")
    return best


def _auto_start(problem: Problem) -> str:
    """initial_torque 'auto': 'path' on a given path; on a flexible arm with light hubs
    (`light_hubs`) 'smooth'; else (heavy hubs, rigid arm) 'zero', and on a flexible arm with
    motor bounds a run from there that ends short of an optimum is solved again from the
    rigid counterpart (`_retry_from_rigid`)."""
    if problem.q_path is not None:
        return "path"
    return "smooth" if problem.arm.flexible and light_hubs(problem) else "zero"


def _path_start(prob: Problem, events: list) -> tuple[np.ndarray, float]:
    """initial_torque 'path' at initial_payload 0: from the path's capacity in continuous time
    (path_capacity: exact tracking, smooth torques), its torques on the grid (initial_torques
    'path'), the event 'path_capacity' saying it. Measured on the paper's path (m = 30, held
    torques): 0.902517 kg in 16 iterations, where the start at 0 kg converged to 0.520582 kg
    in 17; the same optimum from half the capacity. At m = 60, 120 and on linear torques both
    starts reach the same payload, in 9 / 15, 35 / 11 and 3 / 16 iterations (capacity / 0 kg;
    the continuous capacity is 1.48735 kg). Where not even 0 kg follows the path in continuous
    time, from 0 kg."""
    cap = path_capacity(prob)
    events.append(Event("path_capacity", data={"payload_mass": cap.payload_mass, "feasible": cap.feasible,
                                                "binding": cap.binding, "seconds": cap.seconds}))
    mp0 = cap.payload_mass if cap.feasible else 0.0
    return initial_torques(prob, "path", mp0), mp0


def _initial_guess(prob: Problem, options: SolverOptions, history: list, iterates: Iterates,
                   events: list) -> tuple[np.ndarray, float]:
    """Torques (K, n) and payload to start the ILP from (SolverOptions.initial_torque); events
    collects what the start found out (`_path_start`)."""
    how = options.initial_torque
    if isinstance(how, str) and how == "auto":
        how = _auto_start(prob)
    if isinstance(how, str) and how == "path" and options.initial_payload == 0.0:
        return _path_start(prob, events)
    if not (isinstance(how, str) and how in ("rigid", "best")):
        return initial_torques(prob, how, options.initial_payload), options.initial_payload
    dT, dm = options.torque_move_limit, options.payload_move_limit
    candidates = [(initial_torques(prob, "zero"), options.initial_payload),
                  (initial_torques(prob, "smooth", options.initial_payload), options.initial_payload)]
    if prob.torque_limits:
        T_r, mp_r, rigid = _rigid_start(prob, options, iterates)
        history.extend(rigid.history)
        if rigid.status == Status.INTERRUPTED:
            raise _Interrupted
        if how == "rigid":
            return T_r, mp_r
        candidates.append((T_r, mp_r))
    # 'best': a short probe ILP from each guess; go on from the best merit reached (the merit
    # of the guesses themselves says little: a guess that stops short of the goal looks
    # better than one that arrives ringing).
    ev = Merit(prob, options)
    probe_opt = replace(options, max_iterations=options.probe_iterations, verify=False)
    best = None
    for start, (T_c, mp_c) in zip(("zero", "smooth", "rigid"), candidates):
        try:
            with Progress.stage(f"probe ({start} start)"):
                r = GridSolver(prob, probe_opt, iterates=iterates).solve(T_c, mp_c, dT, dm)
        except RolloutError:
            continue
        for h in r.history:
            h.phase = "probe"
        history.extend(r.history)
        if r.status == "interrupted":
            raise _Interrupted
        score = ev.merit(r.states, r.torques, r.payload_mass, r.payload_inertia)[0]  # its states: the rollout
        if best is None or score > best[0]:
            best = (score, r.torques, r.payload_mass)
    if best is None:
        raise RolloutError("the nonlinear rollout of every initial guess failed (zero, smooth, rigid): "
                           "the discrete map is unstable for this arm"
                           + (f"; {prob.step_warning}" if prob.step_warning else ""))
    return best[1], best[2]


def _rigid_start(problem: Problem, options: SolverOptions,
                 iterates: Iterates | None = None) -> tuple[np.ndarray, float, Result]:
    """Initial guess from the rigid counterpart solved from zero torque: its torques, and
    95% of its payload (flexibility costs capacity; the margin keeps the first LP feasible).
    Solved once per grid and solve (the penalty-stage cap and the initial guess both ask);
    a repeated call returns the Result with an empty history (its iterations are counted once)."""
    if iterates is not None and problem.set_points in iterates.rigid:
        T, mp, r = iterates.rigid[problem.set_points]
        return T, mp, replace(r, history=[])
    rigid = rigid_counterpart(problem)
    opt = replace(options, initial_torque="zero", mesh=[], verify=False, callback=options.callback)
    with Progress.stage("rigid counterpart"):
        r = GridSolver(rigid, opt, iterates=iterates).solve(np.zeros((rigid.torque_nodes, rigid.arm.n_links)),
                                                            options.initial_payload, options.torque_move_limit,
                                                            options.payload_move_limit)
    for h in r.history:
        h.phase = "rigid"
    if r.status != "converged":
        out = np.zeros((problem.torque_nodes, problem.arm.n_links)), options.initial_payload, r
    else:
        T = r.torques
        if rigid.torque_nodes != problem.torque_nodes:
            T = interpolate_torques(r, problem)
        out = T, 0.95 * r.payload_mass, r
    if iterates is not None and r.status != "interrupted":
        iterates.rigid[problem.set_points] = out
    return out


def _interrupted_result(problem: Problem, opt: SolverOptions, iterates: Iterates, history: list) -> Result:
    """Ctrl-C: the best iterate so far, judged by the merit on the user's own problem (the
    last accepted iterate of each run, on the problem's grid), verified, flagged 'interrupted'."""
    t_start = time.perf_counter()
    ev = Merit(problem, opt)
    best = None
    for prob, T, mp, Ip, it in iterates.runs:
        if T.shape[0] != problem.torque_nodes:
            T = torques_on_grid(prob.t, T, problem)
        if problem.inertia_weight is None:
            Ip = problem.payload_inertia
        try:
            X = problem.rollout(T, mp, Ip)
        except (RuntimeError, ValueError):
            continue
        merit = ev.merit(X, T, mp, Ip)[0]
        if best is None or merit > best[0]:
            best = (merit, T, mp, Ip, X, it)
    if best is None:  # interrupted before any run started: the zero-torque trajectory
        T = np.zeros((problem.torque_nodes, problem.arm.n_links))
        mp, Ip = 0.0, problem.payload_inertia
        X = problem.rollout(T, mp, Ip)
        best = (None, T, mp, Ip, X, None)
    _, T, mp, Ip, X, it = best
    event = Event("interrupted", history[-1].iteration if history else None,
                  {"returned_iteration": it, "payload_mass": float(mp)})
    return finish_run(problem, opt, RunEnd(Status.INTERRUPTED, [event], T, mp, Ip, X, it, final_level=opt.verify),
                      history, t_start)
