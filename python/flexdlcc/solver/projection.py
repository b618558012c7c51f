"""Projection of an LP step back onto the constraints it relies on (a second-order correction).

The LP step of an ILP iteration is a straight line in torque space, but on a light flexible arm
the constraints it leans on are curved: the final state (the fast mode's residual vibration
depends on the torques through its phase) and the motor bounds at the sub-steps where the
joint speeds ring. Rolled out, the step misses them by an amount quadratic in its length, and
the l1 merit rejects it unless the move limits are tiny. Measured at the 0.1928 kg trajectory
where the ILP with the LP re-solve correction stops on the paper case (docs/method.md §5.3): an LP step of 1e-3 N m
predicts +1.0e-3 kg, its rollout loses 664 in merit (final deflection rate off by 0.43 scaled
units, motor bounds by 1.1e-3); after five projections it gains the predicted +1.0e-3 kg with
every violation below 1e-9.

The projection is a chord (simplified Newton) iteration with the Jacobian of the step's own
rollout: the first pass linearises the dynamics about it, and every pass rolls out the
corrected step and evaluates every LP row at it (the rows assembled about the rollout's
values, without derivatives: a rollout, not a linearisation, per pass). The LP's own
Jacobian, taken at the iterate, describes the arm poorly where the step lands: with it the
chord diverged on steps that the step's Jacobian projects (paper case: 114 iterations to the
optimum with the LP's, 65 with the step's; docs/design.md). Each pass
takes the smallest torque change (scaled by the move limits' units; the payload stays the
LP's) that, to first order, puts back

- the final state where the LP predicted it,
- every row the LP held active at the value the LP gave it,
- every row the rollout now breaks at its bound,

while the states follow the linearised dynamics. Held as equalities, those rows may ask more
than the torques can give: on a tip polygon the rollout breaks an arc of sub-step rows, and
holding the whole arc on the polygon is more rows than torques (paper arm, 0.01 kg m^2 hubs,
d_max 0.05 m: 57 broken and 42 active rows for 60 torques; the correction came out 17 times
the step, and the run took 168 iterations to its optimum in steps of 1/8 to 1/4 of the
subproblem's). When the equality correction is longer than the step, or misses its own rows,
the pass solves the inequality problem instead: the rows within PROJECTION_MARGIN of a bound
(or past it) kept inside their bounds, a QP (PIQP), made exact on the rows it holds at a bound
(one KKT solve), and every later pass of that projection solves it too. The QP is solved in
the torques alone, the states eliminated through the linearised dynamics, while its dense
problem is small enough (DENSE_CORRECTION_WORK).
The same run then takes 17 iterations, and the paper case 26 / 37 from the smooth / zero
start (45 / 63 with equalities only). The equality correction stays first: with the QP in
every pass (its rows aimed 1e-9 inside their bounds), PIQP failed on the projections of the
rigid counterpart's bang-bang steps (as many rows at a bound as torques, where the equality
solve is exact) and the paper case took 529 iterations from the smooth start.

The projection stops when the final state is on the LP's to `PROJECTION_TOLERANCE` and no row
is broken, and gives up (the step is then judged unprojected) when a correction is longer than
the LP step itself: outside that radius the linearisation no longer describes the arm and
another LP is the better use of the time.

Memory and time are O(m): the correction is one sparse KKT solve (or sparse QP) over the LP's
own columns.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .. import _core
from .engines import PiqpEngine

__all__ = ["Projection", "project_step", "PROJECTION_TOLERANCE"]

#: Scaled residual [row units, or slack units for the final state] at which a projected step
#: counts as on its constraints. HiGHS holds rows to 1e-9; the merit ignores 1e-6 (slack_tol).
PROJECTION_TOLERANCE = 1e-9
#: A row whose value is within this of a bound (times 1 + |value|) enters the correction as an
#: inequality: the rows a correction may reach; those it then breaks enter the next pass.
PROJECTION_MARGIN = 0.01
#: Interior-point iterations a correction's QP may take before the step is judged unprojected.
#: The QPs that solved along the paper case, d_max 0.05 m and the heavy hubs with d_max 0.05 m
#: (m = 30, zero start) took 9 to 45 iterations, most 10 to 20. At m = 1000 those that did not
#: (a chord already diverging, thousands of rows broken) ran PIQP's whole settings chain, 1400
#: iterations and 6 to 7 s each, for nothing: 7.6 s an iteration, 1.26 s with this cap, 0.90 s
#: with the equality correction alone (the same iterates).
PROJECTION_QP_ITERATIONS = 50
#: Work (multiply-adds: (states + rows) x torques^2, that of one dense interior-point
#: iteration and of the states' elimination) up to which a correction's QP is solved in the
#: torques alone, the states eliminated through the linearised dynamics (dense rows), instead
#: of over torques and states (sparse). Over both, the states carry no weight in the
#: correction's metric, and PIQP took 50 to 840 iterations on the paper case with linear
#: torques (m = 30: 302 columns, about 2200 rows within reach, work 9e6), so the cap above
#: judged most of its steps unprojected; in the torques alone the same QPs solve in 20 to 71
#: iterations, 0.02 s each. On the paper case at m = 300 (600 torques, 2400 states, work up
#: to 2.4e9) the dense corrections took 1.3 s an iteration against 0.26 s sparse, the same
#: iterates; at m = 100 (work up to 6e7) 0.27 against 0.23 s.
DENSE_CORRECTION_WORK = 1e8
#: Interior-point iterations of the dense correction QP: those of the paper case with linear
#: torques took 48 to 71 near its optimum (one QP 0.02 to 0.05 s), past the sparse QP's cap.
DENSE_QP_ITERATIONS = 200
#: Once a pass of a projection needed the inequality QP, its later passes take it too. Going
#: back to the equality correction, which holds other rows, made the chord cycle (paper case,
#: linear torques: a final-state miss of 9e-4, 2e-4, 4e-6, 1e-4, 9e-4 over five passes); kept, the
#: solver table went from 101 / 104 to 43 / 45 iterations with linear torques, 184 / 196 to
#: 89 / 104 with d_max 0.05 m (docs/design.md, "Step correction"); the hub arm with two modes,
#: linear torques, m = 60: 148 iterations against 323.
KEEP_INEQUALITIES = True
#: An equality correction whose own rows (scaled to unit size) it misses by more than this
#: (times 1 + the largest target) asks the impossible of the torques: the rows are then solved
#: as inequalities. At 1e-8 the regularised solve's miss on rows that nearly repeat one another
#: tripped it: the given path took 37 iterations from its start instead of 17, the heavy hubs
#: with d_max 0.05 m 104 instead of 62 (solver table, 'auto' start).
CONSISTENT = 1e-4

_GROUPS = list(_core.ROW_GROUPS)
_DYNAMICS = _GROUPS.index("dynamics")
_NOT_TARGETS = {_DYNAMICS, _GROUPS.index("move_limits")} | {
    _GROUPS.index(g) for g in ("final_joint_position", "final_joint_velocity", "final_deflection",
                               "final_deflection_rate")}


@dataclass
class Projection:
    """A projected step: torques (K, n) [N m], payload mass [kg] and inertia [kg m^2], its
    rollout states (m+1, 2 n1), the passes it took and whether it reached the constraints;
    values: what the caller's evaluate rolled out with it (set by the caller)."""
    T: np.ndarray
    mp: float
    Ip: float
    X: np.ndarray
    passes: int
    converged: bool
    values: Any = None


def project_step(lp: Any, x: np.ndarray, x_iterate: np.ndarray, *, variable_scale: np.ndarray,
                 step_scale: np.ndarray, state_scale: np.ndarray, evaluate: Callable[[np.ndarray], tuple],
                 linearise: Callable[[], Any], max_passes: int, n_states: int) -> Projection | None:
    """Project the LP solution x onto the rows the LP relies on.

    lp: the assembled LP (`flexdlcc._core.LpData`, whose predicted final state X(m+1) the
    projection holds); x: its solution (columns); x_iterate: the iterate's columns (the step is
    x - x_iterate); variable_scale: per column, the unit
    of a correction (N m for torques, kg for the payload, kg m^2 for its inertia; 0 for a column
    the projection leaves alone, such as the slacks; the states are free and follow the
    linearised dynamics); step_scale: the same units for measuring the step (0: not counted),
    e.g. with the payload; state_scale: slack units of the 2 n1 state components;
    evaluate(columns) -> ((T, X, mp, Ip), rows): the rollout of those columns and the LP
    assembled about it (only its row values there are used: a linearisation without
    derivatives, `rollout_values`, serves); linearise() -> rows: the LP assembled about a
    linearisation of the last evaluated rollout (its Jacobian is the chord's); max_passes:
    corrections at most; n_states: the state columns X(2..m+1) of the sparse form (0 in the
    condensed one).

    Returns None when a correction is longer than the step or a rollout fails."""
    final_state = lp.predicted_final_state(x)
    rows = _Rows.of(lp, x)
    moved = variable_scale > 0
    states = np.zeros(len(x), dtype=bool)
    if lp.col_X >= 0:
        states[lp.col_X:lp.col_X + n_states] = True
    cols = np.flatnonzero(moved | states)
    weight = np.where(moved[cols], 1.0 / np.where(moved, variable_scale, 1.0)[cols] ** 2, 0.0)
    counted = step_scale > 0
    step_length = float(np.linalg.norm((x - x_iterate)[counted] / step_scale[counted]))

    def longer_than_step(dx: np.ndarray) -> bool:  # outside the radius where the linearisation holds
        return bool(np.linalg.norm(dx[moved] / variable_scale[moved]) > step_length)

    engine = PiqpEngine()
    xc = x.copy()
    inequalities = False  # a pass needed the inequality QP (KEEP_INEQUALITIES)
    for k in range(max_passes + 1):
        try:
            (T, X, mp, Ip), lp_t = evaluate(xc)
        except (RuntimeError, ValueError):
            return None
        x_t = xc.copy()
        if states.any():
            x_t[states] = X[1:].ravel()
        c = rows.values_at(lp_t, x_t)
        broken = rows.broken(c)
        final_error = (X[-1] - final_state) / state_scale
        if np.abs(final_error).max() <= PROJECTION_TOLERANCE and not broken.any():
            return Projection(T, mp, Ip, X, passes=k, converged=True)
        if k == max_passes:
            break
        if k == 0:  # the chord's Jacobian: the rows linearised about the step's rollout
            chord = _Chord(linearise(), cols, rows.dyn, state_scale, weight)
        # min 1/2 |dx|_W^2 s.t. the linearised dynamics (A_dyn dx = 0), the final state on the
        # LP's (J_f dx = -error) and the rows on their targets: first as equalities, the LP's
        # active rows at their values and the broken ones at their bounds (one KKT solve);
        # when that correction is longer than the step or misses its own rows, the rows the
        # correction may reach as inequalities (a QP), in that pass and every later one
        # (KEEP_INEQUALITIES).
        dx = np.zeros(len(x))
        if not inequalities:
            dx[cols], E, b = chord.equality_correction(rows, c, broken, final_error)
        if inequalities or (not np.isfinite(dx).all() or np.abs(E @ dx[cols] - b).max()
                            > CONSISTENT * (1 + np.abs(b).max()) or longer_than_step(dx)):
            inequalities = KEEP_INEQUALITIES
            # Held as equalities the rows may ask more than the torques can give (on the paper
            # arm with d_max 0.05 m and 0.01 kg m^2 hubs: 57 broken tip rows, an arc of sub-steps
            # on the polygon, and 42 active ones for 60 torques; the correction came out 17x
            # the step, or it misses its own rows): inside their bounds, the arc need not stay
            # on the polygon.
            v = chord.inequality_correction(engine, rows, c, final_error)
            if v is None:
                return None  # no correction meets the linearised rows
            dx[cols] = v
        if longer_than_step(dx):
            return None  # outside the radius where the linearisation describes the arm
        xc = xc + dx
    return Projection(T, mp, Ip, X, passes=max_passes, converged=False)


@dataclass
class _Rows:
    """The LP's rows as the projection sees them: bounds lo, hi; the dynamics rows; targets,
    the rows a correction may hold (two-sided or one-sided inequalities, not the move limits
    or the final state's); the LP solution's row values and the targets active there."""
    lo: np.ndarray
    hi: np.ndarray
    dyn: np.ndarray
    targets: np.ndarray
    value: np.ndarray
    active: np.ndarray

    @classmethod
    def of(cls, lp: Any, x: np.ndarray) -> "_Rows":
        lo, hi = lp.row_lower, lp.row_upper
        group = lp.row_group
        dyn = np.flatnonzero(group == _DYNAMICS)
        targets = ~np.isin(group, list(_NOT_TARGETS)) & (lo != hi)
        value = lp.A @ x
        tol = PROJECTION_TOLERANCE * (1 + np.abs(value))
        active = targets & ((np.abs(value - lo) <= tol) | (np.abs(value - hi) <= tol))
        return cls(lo, hi, dyn, targets, value, active)

    def values_at(self, lp_t: Any, x_t: np.ndarray) -> np.ndarray:
        """The rows' values at a rollout: lp_t, the LP assembled about it, at its columns x_t,
        less the change of the rows' constants (which sit in the bounds)."""
        with np.errstate(invalid="ignore"):  # inf - inf where a row has no bound on that side
            shift = np.where(np.isfinite(self.lo), lp_t.row_lower - self.lo, lp_t.row_upper - self.hi)
        return lp_t.A @ x_t - np.where(np.isfinite(shift), shift, 0.0)

    def broken(self, c: np.ndarray) -> np.ndarray:
        """The targets whose values c are outside their bounds."""
        tol = PROJECTION_TOLERANCE * (1 + np.abs(c))
        return self.targets & ((c < self.lo - tol) | (c > self.hi + tol))


class _Chord:
    """The chord's Jacobian, fixed for every pass: the rows linearised about the step's
    rollout (lp_step), on the columns cols a correction moves, with the final state scaled to
    slack units; and the corrections it gives, weighted by weight (the columns' 1/unit^2)."""

    def __init__(self, lp_step: Any, cols: np.ndarray, dyn: np.ndarray, state_scale: np.ndarray,
                 weight: np.ndarray) -> None:
        self.A_free = lp_step.A.tocsr()[:, cols]
        self.A_dyn = self.A_free[dyn]
        self.J_final = sp.diags(1.0 / state_scale) @ lp_step.final_state.tocsr()[:, cols]
        self.weight = weight
        self._held: dict = {}
        self._S: np.ndarray | None = None  # dX = S dT (`condensed`)

    def stacked(self, rows: np.ndarray) -> tuple[Any, np.ndarray]:
        """[dynamics; the rows, scaled to unit size; final state], and the rows' scales."""
        A_rows = self.A_free[rows]
        scale = 1.0 / np.maximum(abs(A_rows).max(axis=1).toarray().ravel(), 1e-300)
        return sp.vstack([self.A_dyn, sp.diags(scale) @ A_rows, self.J_final]).tocsr(), scale

    def held_system(self, rows: np.ndarray) -> tuple[Any, np.ndarray, _MinNorm]:
        """stacked(rows) and its minimum-norm solve. Passes that hold the same rows solve with
        the same KKT matrix: its factorisation is kept (rigid counterpart at m = 3000: 24 of
        its 54 solves reuse one)."""
        key = rows.tobytes()
        if self._held.get("key") != key:
            E, scale = self.stacked(rows)
            self._held.update(key=key, system=(E, scale, _MinNorm(self.weight, E)))
        return self._held["system"]

    def equality_correction(self, rows: _Rows, c: np.ndarray, broken: np.ndarray,
                            final_error: np.ndarray) -> tuple[np.ndarray, Any, np.ndarray]:
        """The correction holding the LP's active rows at their values and the broken ones at
        their bounds, as equalities (one KKT solve): (its columns, the system E, its b)."""
        held = np.flatnonzero(rows.active | broken)
        target = np.where(rows.active, rows.value, np.clip(c, rows.lo, rows.hi))[held]
        E, scale_H, min_norm = self.held_system(held)
        b = np.r_[np.zeros(len(rows.dyn)), (target - c[held]) * scale_H, -final_error]
        return min_norm(b), E, b

    def inequality_correction(self, engine: PiqpEngine, rows: _Rows, c: np.ndarray,
                              final_error: np.ndarray) -> np.ndarray | None:
        """The correction keeping the rows it may reach (within PROJECTION_MARGIN of a bound)
        inside their bounds (a QP); None when the QP finds none. The QP is solved in the
        torques alone (`condensed`) when that is cheap (DENSE_CORRECTION_WORK), else
        over the torques and states (sparse)."""
        margin = PROJECTION_MARGIN * (1 + np.abs(c))
        reach = np.flatnonzero(rows.targets & ((c < rows.lo + margin) | (c > rows.hi - margin)))
        E, scale_R = self.stacked(reach)
        lower = np.r_[np.zeros(len(rows.dyn)), (rows.lo - c)[reach] * scale_R, -final_error]
        upper = np.r_[np.zeros(len(rows.dyn)), (rows.hi - c)[reach] * scale_R, -final_error]
        condensed = self.condensed(len(reach))
        if condensed is not None:
            free, states, S = condensed
            n_dyn, n_final = len(rows.dyn), self.J_final.shape[0]
            R = E[n_dyn:]  # the scaled rows, then the final state, in the torques alone:
            D = np.asarray(R[:, free] + R[:, states] @ S)
            sol = engine.solve_dense(np.diag(self.weight[free]), D[-n_final:], -final_error, D[:-n_final],
                                     lower[n_dyn:-n_final], upper[n_dyn:-n_final], max_iter=DENSE_QP_ITERATIONS)
        else:
            sol = engine.solve_sparse(sp.diags(self.weight, format="csc"), np.zeros(len(self.weight)), E, lower,
                                      upper, max_iter=PROJECTION_QP_ITERATIONS)
        if sol.status != "optimal" or not np.all(np.isfinite(sol.x)):
            return None
        v = sol.x
        if condensed is not None:  # the states back from the torques
            v = np.empty(len(self.weight))
            v[free], v[states] = sol.x, S @ sol.x
        return _polished(v, self.weight, E, lower, upper)

    def condensed(self, n_rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The states as functions of the torques through the linearised dynamics, dX = S dT
        (the dynamics rows are square and regular in the states): (the torque columns, the
        state columns, S), or None when the dense QP over n_rows rows would pass
        DENSE_CORRECTION_WORK. Made once per chord."""
        free, states = np.flatnonzero(self.weight > 0), np.flatnonzero(self.weight == 0)
        if (len(states) + n_rows + self.J_final.shape[0]) * len(free) ** 2 > DENSE_CORRECTION_WORK:
            return None
        if self._S is None:
            self._S = np.zeros((len(states), len(free)))
            if len(states):
                self._S = -spla.splu(self.A_dyn[:, states].tocsc()).solve(self.A_dyn[:, free].toarray())
        return free, states, self._S


class _MinNorm:
    """v(b) = argmin 1/2 |v|_W^2 s.t. E v = b for one weight W (a diagonal) and matrix E and any
    b: the sparse KKT matrix, with a 1e-12 regularisation for rows that repeat one another,
    factorised once (SuperLU, COLAMD). A singular one gives NaN (the callers test for it)."""

    def __init__(self, weight: np.ndarray, E: Any) -> None:
        self.n_v, n_e = len(weight), E.shape[0]
        K = sp.bmat([[sp.diags(weight), E.T], [E, -1e-12 * sp.identity(n_e)]], format="csc")
        try:
            self._lu = spla.splu(K)
        except RuntimeError:  # exactly singular
            self._lu = None

    def __call__(self, b: np.ndarray) -> np.ndarray:
        if self._lu is None:
            return np.full(self.n_v, np.nan)
        return self._lu.solve(np.r_[np.zeros(self.n_v), b])[:self.n_v]


def _polished(v: np.ndarray, weight: np.ndarray, E: Any, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The interior-point solution v of min 1/2 |v|_W^2 over lower <= E v <= upper made exact:
    the equality-constrained minimum with the rows v holds at a bound (to 1e-7) fixed there,
    when it keeps every row inside its bounds (else v). The chord's passes otherwise stall at
    the interior point's accuracy (1e-8 of the final-state miss, where they are asked for
    1e-9)."""
    value = E @ v
    near = 1e-7 * (1 + np.abs(value))
    at_lower, at_upper = value - lower <= near, upper - value <= near
    held = np.flatnonzero(at_lower | at_upper)
    exact = _MinNorm(weight, E[held])(np.where(at_lower, lower, upper)[held])
    value = E @ exact
    slack = 1e-9 * (1 + np.abs(value))
    if np.all(np.isfinite(exact)) and np.all(value >= lower - slack) and np.all(value <= upper + slack):
        return exact
    return v
