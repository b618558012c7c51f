"""The progress display of an ILP run and the 'flexdlcc' logger (SolverOptions.progress)."""
from __future__ import annotations

import contextlib
import logging
import sys
import time
from contextvars import ContextVar
from dataclasses import asdict
from typing import Any

from ..problem import Problem
from ..result import IterationRecord, Result

__all__ = ["Progress", "clock", "PROGRESS_INTERVAL"]

_log = logging.getLogger("flexdlcc")


_log.addHandler(logging.NullHandler())  # no output unless the user configures logging


# The name of the ILP run under way, for the progress display and the log: a stage of solve(),
# the rigid counterpart, a probe; in the retry without the penalty stages, a prefix and the
# offset of its iteration numbers (its history is numbered on from the first solve's).
_RUN_LABEL: ContextVar[str] = ContextVar("flexdlcc_run_label", default="main")


_RUN_PREFIX: ContextVar[tuple] = ContextVar("flexdlcc_run_prefix", default=("", 0))


def _in_notebook() -> bool:
    """A Jupyter session (an IPython kernel), as tqdm.autonotebook decides."""
    ipython = sys.modules.get("IPython")
    try:
        shell = ipython.get_ipython() if ipython is not None else None
        return shell is not None and "IPKernelApp" in getattr(shell, "config", {})
    except Exception:  # noqa: BLE001 - an unusual shell: no notebook
        return False


def _log_value(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def clock(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.1f} s"
    from tqdm import tqdm
    return tqdm.format_interval(seconds)


PROGRESS_INTERVAL = 15.0  # [s] between two progress lines on a stream that is no terminal


class Progress:
    """Progress of one ILP run (SolverOptions.progress): a tqdm bar (tqdm.auto: a widget in
    Jupyter) on a terminal; on another stream (a file, a pipe, CI) no animation, whose carriage
    returns would pile up in a log, but plain lines: when the run starts, every
    PROGRESS_INTERVAL seconds (so a redirected run is never silent for long, however fast or slow its
    iterations) and when it ends. Whatever the display: the logger 'flexdlcc' (INFO at the
    start and end of the run, one DEBUG record per iteration, WARNING for a failed end)."""

    @staticmethod
    @contextlib.contextmanager
    def stage(label: str):
        """The runs inside are named `label` (a stage, 'rigid counterpart', a probe)."""
        token = _RUN_LABEL.set(label)
        try:
            yield
        finally:
            _RUN_LABEL.reset(token)

    @staticmethod
    @contextlib.contextmanager
    def retry(prefix: str, offset: int):
        """Runs inside are named prefix + label, their iterations numbered on from offset."""
        token = _RUN_PREFIX.set((prefix, offset))
        try:
            yield
        finally:
            _RUN_PREFIX.reset(token)

    @staticmethod
    def display_mode(setting: bool | None) -> str | None:
        """'bar', 'lines' or None (nothing) for SolverOptions.progress."""
        if (setting is not None and not setting) or sys.stderr is None:  # False; or no stderr (pythonw)
            return None
        if setting or _in_notebook():
            return "bar"
        try:
            tty = sys.stderr.isatty()
        except (AttributeError, ValueError):  # not a stream, or a closed one
            tty = False
        return "bar" if tty else "lines"

    @classmethod
    def announce(cls, setting: bool | None, message: str) -> None:
        """An event between runs (the retry): INFO, and a line on the display."""
        _log.info("%s", message)
        mode = cls.display_mode(setting)
        if mode == "bar":
            from tqdm.auto import tqdm
            tqdm.write(f"flexdlcc: {message}", file=sys.stderr)
        elif mode == "lines":
            print(f"flexdlcc: {message}", file=sys.stderr, flush=True)

    def __init__(self, setting: bool | None, problem: Problem, total: int, final_level: bool = False) -> None:
        prefix, self.offset = _RUN_PREFIX.get()
        self.label = prefix + _RUN_LABEL.get()
        self.mode = self.display_mode(setting)
        self.total, self.final_level, self.n = total, final_level, 0
        self.t0 = self.last = time.perf_counter()
        self.bar = None
        what = f"{problem.set_points} set points, up to {total} iterations"
        _log.info("%s: started (%s)", self.label, what)
        if self.mode == "bar":
            from tqdm.auto import tqdm
            # the budget as total gives the ETA (an upper bound: a run may converge earlier)
            self.bar = tqdm(total=total, desc=self.label, unit="it", file=sys.stderr, dynamic_ncols=True,
                            leave=True, mininterval=0.2,
                            bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}{postfix}]")
        elif self.mode == "lines":
            self._line(f"started ({what})")

    def _line(self, text: str) -> None:
        print(f"flexdlcc: {self.label}: {text}", file=sys.stderr, flush=True)

    @staticmethod
    def _trust(r: IterationRecord) -> str:
        """The trust region: the proximal weight of a proximal step, else the move limits."""
        if r.proximal_weight > 0:
            return f"proximal weight {r.proximal_weight:.2g}"
        return f"trust region {r.move_limit_torque:.3g} N m / {r.move_limit_payload:.3g} kg"

    @classmethod
    def _state(cls, r: IterationRecord) -> str:
        return (f"payload {r.payload_mass:.6g} kg, merit {r.merit_new:.6g}, max slack {r.max_slack:.2e}, "
                f"{cls._trust(r)}")

    def __call__(self, r: IterationRecord) -> None:
        self.n += 1
        if _log.isEnabledFor(logging.DEBUG):
            d = asdict(r)
            d["iteration"] += self.offset
            d["phase"] = self.label
            _log.debug("%s: %s", self.label, ", ".join(f"{k}={_log_value(v)}" for k, v in d.items() if k != "phase"),
                       extra={"flexdlcc_iteration": d})
        if self.bar is not None:
            self.bar.set_postfix_str(f"payload {r.payload_mass:.6g} kg, merit {r.merit_new:.4g}, slack "
                                     f"{r.max_slack:.1e}, {self._trust(r)}", refresh=False)
            self.bar.update(1)
        elif self.mode == "lines":
            now = time.perf_counter()
            if now - self.last >= PROGRESS_INTERVAL:
                self.last = now
                spent = now - self.t0
                left = spent / self.n * max(self.total - self.n, 0)
                self._line(f"iteration {self.n}/{self.total} (#{r.iteration + self.offset}), {self._state(r)}, "
                           f"{clock(spent)} spent, at most {clock(left)} left")

    def close(self, result: Result) -> None:
        """The run's end: how it ended, on the display and in the log."""
        spent = time.perf_counter() - self.t0
        text = f"ended: {result.status} after {self.n} iterations, payload {result.payload_mass:.6g} kg, {clock(spent)}"
        if result.verification is not None:
            text += ", verified" if result.verified else ", not verified"
        failed = result.status in ("lp_failed", "not_verified") or (
            self.final_level and result.status not in ("converged", "interrupted"))
        _log.log(logging.WARNING if failed else logging.INFO, "%s: %s: %s", self.label, text, result.message)
        if self.bar is not None:
            self.bar.set_description_str(f"{self.label}: {result.status}", refresh=False)
            self.bar.close()
        elif self.mode == "lines":
            self._line(text)
