"""The progress of a sweep on stderr: points finished, running, and the time left."""
from __future__ import annotations

import logging
import math
import sys
import time

from ..solver.progress import Progress, clock
from .storage import SUMMARY_COLUMNS, is_ok

__all__ = ["PROGRESS_INTERVAL", "SweepProgress"]

_log = logging.getLogger("flexdlcc")


PROGRESS_INTERVAL = 15.0  # [s] between two progress lines on a stream that is no terminal


class SweepProgress:
    """Points finished (ok: converged and verified; failed: any other row) / running and an
    ETA, on stderr: a tqdm bar on a terminal, else a line every PROGRESS_INTERVAL s (and at the
    start and end); nothing for setting False (see SolverOptions.progress)."""

    def __init__(self, setting: bool | None, total: int, rows: list, slots: int) -> None:
        self.mode = Progress.display_mode(setting)
        self.total, self.slots = total, max(1, slots)
        self.ok = sum(is_ok(r) for r in rows)
        self.failed = len(rows) - self.ok
        self.n0 = self.n = len(rows)
        self.t0 = self.last = time.perf_counter()
        self.bar = None
        what = f"{total} points, {self.n0} finished before, {total - self.n0} to solve on {self.slots} workers"
        _log.info("sweep: %s", what)
        if self.mode == "bar":
            from tqdm.auto import tqdm
            self.bar = tqdm(total=total, initial=self.n0, desc="sweep", unit="pt", file=sys.stderr,
                            dynamic_ncols=True, leave=True, mininterval=0.2,
                            bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}{postfix}]")
            self._postfix()
        elif self.mode == "lines":
            self._line(f"started: {what}")

    def _running(self) -> int:
        return min(self.slots, self.total - self.n)

    def _state(self) -> str:
        return f"{self.ok} ok, {self.failed} failed, {self._running()} running"

    def _postfix(self, refresh: bool = True) -> None:
        self.bar.set_postfix_str(self._state(), refresh=refresh)

    def _line(self, text: str) -> None:
        print(f"flexdlcc: sweep: {text}", file=sys.stderr, flush=True)

    def update(self, row: dict) -> None:
        self.n += 1
        if is_ok(row):
            self.ok += 1
        else:
            self.failed += 1
        _log.info("sweep: %s %s: %s, payload %s kg (%d/%d)", row["key"],
                  ", ".join(f"{k}={row[k]}" for k in row if k not in ("key", *SUMMARY_COLUMNS, "saved")),
                  row["status"], "-" if row.get("payload_mass") is None else f"{row['payload_mass']:.6g}",
                  self.n, self.total)
        if self.bar is not None:
            self._postfix(refresh=False)
            self.bar.update(1)
        elif self.mode == "lines":
            now = time.perf_counter()
            if now - self.last >= PROGRESS_INTERVAL:
                self.last = now
                self._line(f"{self.n}/{self.total} points ({self._state()}), {self._times(now)}")

    def _times(self, now: float, eta: bool = True) -> str:
        spent = now - self.t0
        solved = self.n - self.n0
        left = spent / solved * (self.total - self.n) if solved and eta else math.nan
        return f"{clock(spent)} spent" + (f", about {clock(left)} left" if math.isfinite(left) else "")

    def close(self, stopped: bool = False) -> None:
        text = f"{'stopped' if stopped else 'ended'}: {self.n}/{self.total} points ({self.ok} ok, {self.failed} failed)"
        _log.info("sweep: %s", text)
        if self.bar is not None:
            self.bar.close()
        elif self.mode == "lines":
            self._line(f"{text}, {self._times(time.perf_counter(), eta=stopped)}")
