"""A sweep run: the definition checked, the output folder claimed, the points not yet
finished solved by a scheduler, and the summary written (also when interrupted)."""
from __future__ import annotations

import hashlib
import json
import os
from typing import Any, Callable, Mapping, Sequence

from . import schedulers
from .definition import check_definition, claim_folder, load_data, make_definition
from .errors import SweepError
from .figures import plot_sweep
from .grid import grid_axes, grid_points
from .progress import SweepProgress
from .storage import SweepResult, pending_row, read_row, remove_half_written, write_summary

__all__ = ["sweep"]


def sweep(problem: Any, grid: Mapping[str, Sequence[Any]], out: str, *, solver: Mapping[str, Any] | None = None,
          workers: int | None = None, client: Any = None, progress: bool | None = None, figures: bool = False,
          formats: Sequence[str] = ("png",), mp_context: Any = None) -> SweepResult:
    """Solve `problem` at every point of `grid` and save each point and the summary in `out`.

    problem: a problem file path (TOML), its data (dict) or a ProblemFile; grid: {axis key:
    values}, the Cartesian product of the axes (see the module docstring: goal_x/goal_y [m],
    t_final [s], any problem-file key by its dotted path; goal_grid() makes the goal axes);
    out: the output folder (made if missing; a folder of an earlier run of this same sweep is
    resumed: its finished points are kept, the others solved); solver: SolverOptions fields
    over the file's [solver] (progress is always off inside the tasks, threads 1 unless given);
    workers: processes of the local pool (default os.cpu_count()); client: a
    dask.distributed.Client to run the tasks on its cluster instead (its workers need flexdlcc
    and must see `out` at the same path, e.g. a shared file system); progress: None (a bar on a
    terminal, else a line every 15 s on stderr), True (the bar), False (nothing); figures: also
    write plot_sweep's figures in `formats` into `out`; mp_context: the multiprocessing start
    method of the pool (None: the platform's default).

    Raises SweepError (a bad grid), SweepDefinitionError (out holds another sweep) or
    flexdlcc.problem_file.ProblemFileError (the problem or an axis value is refused) before
    anything is solved. On KeyboardInterrupt the pool is stopped, the summary written with the
    unfinished points 'pending', and the interrupt raised again. Returns a SweepResult."""
    data, source = load_data(problem)
    axes = grid_axes(grid)
    solver = dict(solver or {})
    _check_arguments(solver, workers, client)
    check_definition(data, source, axes, solver)
    out = os.path.abspath(os.fspath(out))
    if os.path.exists(out) and not os.path.isdir(out):
        raise SweepError(f"out {out}: exists and is not a folder")
    definition = make_definition(data, source, axes, solver)
    claim_folder(out, definition)
    pdir = os.path.join(out, "points")
    os.makedirs(pdir, exist_ok=True)
    remove_half_written(pdir)  # what a killed run left

    points = grid_points(axes)
    rows: dict = {}
    todo = []
    for key, point in points:
        r = read_row(os.path.join(pdir, key))
        if r is not None:
            rows[key] = r
        else:
            todo.append((key, (data, point, key, out, solver, source)))
    skipped = len(rows)
    workers = workers or os.cpu_count() or 1
    tally = _Tally(progress, points, rows, lambda: min(schedulers.slots(client, workers), max(1, len(todo))))
    stopped = True
    try:
        if todo and client is not None:
            tally.start()
            tag = hashlib.sha1(json.dumps(definition, sort_keys=True).encode()).hexdigest()[:10]
            schedulers.run_dask(client, todo, tally.on_row, tag)
        elif todo:
            schedulers.run_local(todo, workers, tally.on_row, mp_context, tally.start)
        tally.start()
        stopped = False
        remove_half_written(pdir)  # what a worker killed mid-write left; its point ran again
    finally:
        tally.close(stopped)
        ordered = tally.ordered()
        res = SweepResult(out, axes, ordered, computed=tally.computed, skipped=skipped)
        res.files = write_summary(out, axes, [{k: v for k, v in r.items() if k != "saved"} for r in ordered])
    if figures:
        res.files += plot_sweep(res, formats=formats)
    return res


def _check_arguments(solver: dict, workers: int | None, client: Any) -> None:
    """Refuse solver settings a task cannot take, and a bad choice of scheduler."""
    for k in ("progress", "callback"):
        if k in solver:
            raise SweepError(f"solver: {k!r} cannot be set for the tasks of a sweep (progress is the sweep's own)")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise SweepError(f"workers must be an integer >= 1, got {workers!r}")
    if client is not None and workers is not None:
        raise SweepError("give workers (a local pool) or client (a Dask cluster), not both")
    if client is not None and not (hasattr(client, "submit") and hasattr(client, "nthreads")):
        raise SweepError(f"client must be a dask.distributed.Client, got {type(client).__name__}")


class _Tally:
    """The rows of a run (those found finished, then each as its point finishes), how many this
    run computed, and the progress display: made at `start()`, once the pool has started (see
    schedulers.run_local), on `slots()` workers."""

    def __init__(self, progress: bool | None, points: list, rows: dict, slots: Callable[[], int]) -> None:
        self.points, self.rows, self.computed = points, rows, 0
        self._progress, self._slots, self._bar = progress, slots, None

    def start(self) -> None:
        if self._bar is None:
            self._bar = SweepProgress(self._progress, len(self.points), list(self.rows.values()), self._slots())

    def on_row(self, row: dict) -> None:
        self.rows[row["key"]] = row
        self.computed += 1
        self.start()
        self._bar.update(row)

    def close(self, stopped: bool) -> None:
        self.start()
        self._bar.close(stopped)

    def ordered(self) -> list:
        """A row per grid point, in grid order ('pending' for a point not finished)."""
        return [self.rows.get(key) or pending_row(key, point) for key, point in self.points]
