"""The trust region of an ILP run: the move limits of the LP step, the weight of the proximal
step, and how a step's ratio changes them (docs/method.md §5.4)."""
from __future__ import annotations

import numpy as np

__all__ = ["TrustRegion", "MIN_PROXIMAL_WEIGHT", "PROXIMAL_INCREASE", "PROXIMAL_DECREASE", "PROXIMAL_FAST_DECREASE"]

#: Smallest proximal weight mu (SolverOptions.proximal_weight): the subproblem stays a strictly
#: convex QP in the torques.
MIN_PROXIMAL_WEIGHT = 1e-9


#: The proximal weight is the trust region of the proximal step: x PROXIMAL_INCREASE after a
#: rejected step (or a ratio below 0.25; a rejected step from a feasible iterate raises it to at
#: least the weight that halves that step, `subproblem.halving_weight`), / PROXIMAL_DECREASE
#: after a ratio above expand_ratio.
#: On the paper case an accepted step's ratio is ~1 and a rejected one's projection failed, so
#: the pair sets the share of rejected iterations (log 1.25 / log 2.5 = 1 in 4). Measured there
#: (identity metric, no smoothing): 4 / 2: 472 iterations, 149 rejected; 4 / 1.25: 387, 49
#: rejected; 2 / 1.25: 347, 72 rejected. With the halving weight and the smoothing (paper case):
#: 93 iterations, 18 rejected, at / 1.25; 96, 27 rejected, at / 1.5; 108, 43 rejected, at / 2.
PROXIMAL_INCREASE, PROXIMAL_DECREASE = 2.0, 1.25


#: / PROXIMAL_FAST_DECREASE instead after a good step that needed no projection: the linear
#: model holds at this step size without correction, far from where projections fail. Measured
#: (near-vertex optima, where a small mu only slows the approach): the single flexible link of
#: the EI tests from the rigid start took 73 / 86 / 68 iterations (EI 30 / 300 / 3000 N m^2)
#: with 1.25 and 36 / 45 / 31 with 4 (the LP step: 11 / 19 / 11); the paper case is unchanged
#: (87: its steps all need the projection).
PROXIMAL_FAST_DECREASE = 4.0


#: A step is accepted above ACCEPT_RATIO of the merit it predicted and counts as poor below
#: POOR_RATIO (then the region shrinks); above SolverOptions.expand_ratio it may grow. The
#: classical trust-region values (Nocedal & Wright, Algorithm 4.1; Fletcher's SL1QP).
ACCEPT_RATIO, POOR_RATIO = 0.1, 0.25
#: LP step: the move limits x REJECT_SHRINK after a rejected step, x POOR_SHRINK after a poor
#: accepted one, x EXPAND after a good one that reached them (a step whose largest relative
#: move is above AT_LIMIT), up to MAX_TORQUE_GROWTH x and MAX_PAYLOAD_GROWTH x their initial size.
REJECT_SHRINK, POOR_SHRINK, EXPAND, AT_LIMIT = 0.25, 0.5, 2.0, 0.9
MAX_TORQUE_GROWTH, MAX_PAYLOAD_GROWTH = 4.0, 1e3


class TrustRegion:
    """The trust region of one ILP run.

    The LP step is bounded by move limits (dT per joint [N m], dm [kg], dI [kg m^2]); the
    proximal step by its weight mu (SolverOptions.proximal_weight: the subproblem pays
    1/2 mu dm0 (|(T - T^k) / dT0|^2 + ((m_p - m_p^k) / dm0)^2 + ...), a Levenberg-Marquardt
    trust region), its move limits a safeguard at their initial size dT0, dm0, dI0 while the
    iterate meets the subproblem's rows. `update` applies a step's outcome; `collapsed` says
    whether the region has shrunk to nothing."""

    def __init__(self, dT0: np.ndarray, dm0: float, dI0: float, *, proximal: bool = False, weight: float = 0.01,
                 expand_ratio: float = 0.75, min_move_limit: float = 1e-7) -> None:
        self.dT0, self.dm0, self.dI0 = np.array(dT0, dtype=float), float(dm0), float(dI0)
        self.dT, self.dm, self.dI = self.dT0.copy(), self.dm0, self.dI0
        self.proximal, self.weight0, self.mu = proximal, float(weight), float(weight)
        self.expand_ratio, self.min_move_limit = expand_ratio, min_move_limit

    def scale(self, factor: float) -> None:
        """The move limits x factor (a widening after an LP infeasible inside them, a shrink)."""
        self.dT = self.dT * factor
        self.dm *= factor
        self.dI *= factor

    def relative_step(self, dT: np.ndarray, dm: float, dI: float) -> float:
        """The largest move of a step [N m per joint, kg, kg m^2] relative to the move limits
        (1: at the limit)."""
        return max(float((np.abs(dT) / self.dT).max()), abs(dm) / self.dm, abs(dI) / self.dI)

    def proximal_weights(self) -> tuple[np.ndarray, float, float]:
        """The proximal term's weights (per joint [kg per (N m)^2], payload [1/kg], inertia [kg
        per (kg m^2)^2]): mu dm0 (the weight in units of the capacity) over the squared initial
        move limits."""
        w = self.mu * self.dm0
        return w / self.dT0 ** 2, w / self.dm0 ** 2, w / self.dI0 ** 2

    def update(self, ratio: float, accepted: bool, *, at_limit: bool = False, linear_enough: bool = False,
               iterate_breaks_rows: bool = False, halving_weight: float = 0.0) -> None:
        """A step's outcome: ratio (gained / predicted merit), accepted; at_limit: it reached
        the move limits; linear_enough: its own rollout matched the model (no correction was
        needed); iterate_breaks_rows: the iterate it started from breaks rows the subproblem
        holds (a ringing start's motor bounds: any step must restore them whatever the weight,
        so the move limits shorten it until the iterate is feasible); halving_weight: the weight
        at which the subproblem would take half of this step (`subproblem.halving_weight`): a
        rejected proximal step raises mu to at least that, so that the next step is shorter even
        when rows, not the weight, set this one's length."""
        poor = not accepted or ratio < POOR_RATIO
        if poor and self.proximal and not iterate_breaks_rows:
            self.mu = max(self.mu * PROXIMAL_INCREASE, halving_weight if not accepted else 0.0)
        elif poor:
            self.scale(REJECT_SHRINK if not accepted else POOR_SHRINK)
        elif self.proximal:
            if ratio > self.expand_ratio:
                self.mu = max(self.mu / (PROXIMAL_FAST_DECREASE if linear_enough else PROXIMAL_DECREASE),
                              MIN_PROXIMAL_WEIGHT)
            # back towards their initial size
            self.dT = np.minimum(EXPAND * self.dT, self.dT0)
            self.dm, self.dI = min(EXPAND * self.dm, self.dm0), min(EXPAND * self.dI, self.dI0)
        elif ratio > self.expand_ratio and at_limit:
            self.dT = np.minimum(EXPAND * self.dT, MAX_TORQUE_GROWTH * self.dT0)
            self.dm = min(EXPAND * self.dm, MAX_PAYLOAD_GROWTH * self.dm0)
            self.dI *= EXPAND

    def collapsed(self) -> dict | None:
        """None while the region is usable; else why not, as event data (cause
        'proximal_weight': mu above its start / min_move_limit; 'move_limits': every move
        limit below min_move_limit of its initial size)."""
        if self.proximal and self.mu * self.min_move_limit > self.weight0:
            return {"cause": "proximal_weight", "factor": 1 / self.min_move_limit}
        if self.dT.max() < self.min_move_limit * self.dT0.max() and self.dm < self.min_move_limit * self.dm0:
            return {"cause": "move_limits", "factor": self.min_move_limit}
        return None
