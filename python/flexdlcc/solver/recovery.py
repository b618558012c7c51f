"""What an ILP run does when its subproblem has no solution (the recovery policy).

An LP infeasible only because of its move limits is retried with wider ones (unless the
step at the wider ones was just rejected); one infeasible
for the constraints themselves switches the run to elastic mode (Sl1QP: the path constraints
penalised like the merit, so the iteration goes on towards the least-violating trajectory);
an LP the engine fails on does the same, and, already elastic, is retried with a smaller step
(an elastic LP called infeasible counts as such a failure: it is feasible by construction).
"""
from __future__ import annotations

from typing import Any

from ..status import Event
from .trust_region import TrustRegion

__all__ = ["Recovery", "MAX_WIDENINGS", "WIDEN", "MAX_ELASTIC_SHRINKS", "ELASTIC_SHRINK"]

#: Move limits x WIDEN after an LP infeasible only inside them, at most MAX_WIDENINGS times
#: between accepted steps (4^6: a region 4096 times wider, beyond which the rows are at fault).
WIDEN, MAX_WIDENINGS = 4.0, 6
#: In elastic mode, a failing LP is retried with the move limits x ELASTIC_SHRINK (a smaller
#: step is a better scaled LP), at most MAX_ELASTIC_SHRINKS times in a row.
ELASTIC_SHRINK, MAX_ELASTIC_SHRINKS = 0.25, 6


class Recovery:
    """The recovery state of one run: widenings since the last accepted step, failed LPs in a
    row, and the event that started elastic mode (None: not elastic)."""

    def __init__(self, settings: Any, elastic: bool) -> None:
        self.settings = settings   # the LP settings whose `elastic` flag it switches
        self.allow_elastic = elastic
        self.widenings = 0
        self.after_rejection = False  # the last step was rejected (and the region shrunk)
        self.failures = 0
        self.elastic_cause: Event | None = None  # the lp_infeasible / lp_failed event that started it
        self.groups: list = []          # the constraint families blamed for the last infeasible LP
        self.elastic_groups: list = []  # those blamed for the one that started elastic mode

    @property
    def elastic(self) -> bool:
        return self.elastic_cause is not None

    def solved(self) -> None:
        """The subproblem solved."""
        self.failures = 0

    def accepted(self) -> None:
        """A step was accepted."""
        self.widenings = 0
        self.after_rejection = False

    def rejected(self) -> None:
        """A step was rejected: the region shrank because the wider one's step failed, so an LP
        infeasible inside the smaller one is not widened back to it (that would only repeat
        the rejected step: paper case, d_max 0.02 m, 12 of the first 15 iterations went so)."""
        self.after_rejection = True

    def _enter_elastic(self, cause: Event) -> bool:
        if self.allow_elastic and not self.settings.elastic:
            self.settings.elastic = True
            self.elastic_cause = cause
            return True
        return False

    @property
    def may_widen(self) -> bool:
        """An LP infeasible only inside its move limits would be retried with wider ones."""
        return self.widenings < MAX_WIDENINGS and not self.after_rejection

    def after_infeasible(self, iteration: int, groups: list, region: TrustRegion) -> Event | None:
        """An infeasible LP, blamed on `groups` (LpSolver.diagnose_infeasible): None to try
        again (widened, or now elastic), else the run's outcome event (lp_infeasible)."""
        if self.settings.elastic:
            # The elastic LP is feasible by construction (the iterate itself, its violations
            # taken up by the slacks), so "infeasible" is the engine failing on it. (PIQP said so
            # of the paper arm with two modes per link while the dense fixed I_p column was in its
            # QPs: flexdlcc.solver.engines._without_fixed_columns.)
            return self.after_failure(iteration, "infeasible (an elastic LP)", region)
        if "move_limits" in groups and self.may_widen:
            self.widenings += 1
            region.scale(WIDEN)
            self.groups = []
            return None
        cause = Event("lp_infeasible", iteration, {"groups": list(groups)})
        if self._enter_elastic(cause):
            self.groups = self.elastic_groups = list(groups)
            return None
        self.groups = list(groups)
        return cause

    def after_failure(self, iteration: int, solver_status: str, region: TrustRegion) -> Event | None:
        """An LP the engine failed on (not optimal, not infeasible): None to try again, else
        the run's outcome event (lp_failed)."""
        cause = Event("lp_failed", iteration, {"solver_status": solver_status})
        # HiGHS fails this way on nearly infeasible, badly scaled LPs ("excessive dual
        # values"); the elastic LP is always feasible.
        if self._enter_elastic(cause):
            self.groups = []
            return None
        if self.settings.elastic and self.failures < MAX_ELASTIC_SHRINKS:
            self.failures += 1
            region.scale(ELASTIC_SHRINK)
            return None
        return cause
