"""What a sweep leaves on disk: a row per finished point (its presence marks the point done,
so a rerun resumes), each point written whole or not at all, the summary, and the sweep read
back from its folder."""
from __future__ import annotations

import csv
import json
import logging
import os
import shutil
import uuid
from dataclasses import dataclass, field
from typing import Any, Mapping

from ..serialise import atomic_file, plain_data, write_json_atomic
from .errors import INSTALL_HINT, SweepError
from .grid import grid_points

__all__ = ["SUMMARY_COLUMNS", "SweepResult", "make_row", "read_row", "save_point", "remove_half_written",
           "write_summary", "load_sweep", "pending_row", "is_ok"]

_log = logging.getLogger("flexdlcc")


#: Columns of the summary after the point's key and its axes: payload [kg], payload inertia
#: [kg m^2], seconds [s] of the point's task (solve, verification, saving).
SUMMARY_COLUMNS = ("status", "verified", "payload_mass", "payload_inertia", "binding", "iterations", "seconds",
                   "message")


@dataclass
class SweepResult:
    """Outcome of sweep(): out (the output folder), axes ((key, values) in grid order), rows
    (one dict per grid point, grid order: 'key', the axes, then SUMMARY_COLUMNS), computed
    (points solved by this run), skipped (points found finished in `out` and not solved
    again), files (summary and figures written)."""

    out: str
    axes: list
    rows: list
    computed: int = 0
    skipped: int = 0
    files: list = field(default_factory=list)

    @property
    def counts(self) -> dict:
        """Number of rows per status."""
        c: dict = {}
        for r in self.rows:
            c[r["status"]] = c.get(r["status"], 0) + 1
        return c

    @property
    def complete(self) -> bool:
        """Every point has a saved row (none pending or lost to a dead worker)."""
        return all(r.get("saved", True) and r["status"] != "pending" for r in self.rows)

    def __repr__(self) -> str:
        return (f"SweepResult(out={self.out!r}, points={len(self.rows)}, counts={self.counts}, "
                f"computed={self.computed}, skipped={self.skipped})")


def make_row(key: str, point: Mapping[str, Any], status: str, message: str, seconds: float, **kw: Any) -> dict:
    """The summary row of a point (plain JSON data): key, the point's axis values, then
    SUMMARY_COLUMNS (payload [kg], payload inertia [kg m^2], seconds [s] of the task)."""
    r = {"key": key, **point, "status": status, "verified": kw.get("verified", False),
         "payload_mass": kw.get("payload_mass"), "payload_inertia": kw.get("payload_inertia"),
         "binding": kw.get("binding", ""), "iterations": kw.get("iterations", 0),
         "seconds": seconds, "message": message}
    return plain_data(r)


def read_row(folder: str) -> dict | None:
    """The row saved in a point's folder, or None when the point is not finished."""
    try:
        with open(os.path.join(folder, "row.json")) as f:
            r = json.load(f)
        return r if isinstance(r, dict) and "status" in r else None
    except (OSError, ValueError):
        return None


def save_point(out: str, key: str, row: dict, result: Any = None) -> dict:
    """Save a finished point as out/points/<key>: its row (row.json) and its Result (result.json,
    trajectory.npz, trajectory.csv; none for a point that was not solved), written into a
    temporary folder and renamed into place, so that a point is on disk whole or not at all.
    Returns the row that stands: this one, or that of another attempt of the same point that
    got there first."""
    folder = os.path.join(out, "points", key)
    points = os.path.join(out, "points")
    os.makedirs(points, exist_ok=True)
    tmp = os.path.join(points, f".tmp-{key}-{uuid.uuid4().hex[:10]}")
    try:
        os.makedirs(tmp)
        if result is not None:
            result.save(tmp)
        write_json_atomic(os.path.join(tmp, "row.json"), row)
        if os.path.isdir(folder) and read_row(folder) is None:
            shutil.rmtree(folder, ignore_errors=True)  # a folder without its row: not a finished point
        try:
            os.rename(tmp, folder)
        except OSError:
            other = read_row(folder)
            if other is None:
                raise
            return other  # another attempt of this point finished first: its result stands
    finally:
        if os.path.isdir(tmp):
            shutil.rmtree(tmp, ignore_errors=True)
    return row


def remove_half_written(points: str) -> None:
    """Remove the temporary folders in points/ of point attempts that died before their rename
    (a killed process or worker: its finally never ran). Called before a run and after one has
    finished every point, when no attempt of this sweep is still writing."""
    for name in os.listdir(points):
        if name.startswith(".tmp-"):
            shutil.rmtree(os.path.join(points, name), ignore_errors=True)


def _csv_value(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return v


def write_summary(out: str, axes: list, rows: list) -> list:
    """Write out/summary.csv and (with pyarrow) out/summary.parquet, each atomically; returns
    the files written. Columns: key, the axes, SUMMARY_COLUMNS."""
    cols = ["key"] + [k for k, _ in axes] + list(SUMMARY_COLUMNS)
    files = []
    path = os.path.join(out, "summary.csv")
    with atomic_file(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow([_csv_value(r.get(c)) for c in cols])
    files.append(path)
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        _log.warning("sweep: summary.parquet not written: it needs pyarrow (%s)", INSTALL_HINT)
        return files
    arrays = {}
    for c in cols:
        vals = [r.get(c) for r in rows]
        present = [v for v in vals if v is not None]
        if c == "verified" or (present and all(isinstance(v, bool) for v in present)):
            arrays[c] = pa.array(vals, type=pa.bool_())
        elif c == "iterations" or (present and all(isinstance(v, int) and not isinstance(v, bool) for v in present)):
            arrays[c] = pa.array(vals, type=pa.int64())
        elif present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present) or \
                c in ("payload_mass", "payload_inertia", "seconds"):
            arrays[c] = pa.array([None if v is None else float(v) for v in vals], type=pa.float64())
        else:
            arrays[c] = pa.array([None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in vals],
                                 type=pa.string())
    path = os.path.join(out, "summary.parquet")
    with atomic_file(path) as tmp:
        pq.write_table(pa.table(arrays), tmp)
    files.append(path)
    return files


def load_sweep(out: str) -> SweepResult:
    """The sweep saved in folder `out`: its axes and a row per grid point (status 'pending'
    for a point not finished)."""
    try:
        with open(os.path.join(out, "sweep.json")) as f:
            d = json.load(f)
    except (OSError, ValueError) as exc:
        raise SweepError(f"{out}: not a sweep folder (no readable sweep.json: {exc})") from None
    axes = [(k, v) for k, v in d["axes"]]
    rows = []
    for key, point in grid_points(axes):
        r = read_row(os.path.join(out, "points", key))
        rows.append(r if r is not None else pending_row(key, point))
    return SweepResult(out, axes, rows)


def pending_row(key: str, point: dict) -> dict:
    """The row of a point not solved yet (status 'pending')."""
    return make_row(key, point, "pending", "not solved yet (the run stopped first); a rerun with the same "
                                       "output folder solves it", 0.0)


def is_ok(row: dict) -> bool:
    """A row that converged and verified."""
    return row.get("status") == "converged" and bool(row.get("verified"))
