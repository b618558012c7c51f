"""Payload maps and design sweeps: one solve per point of a grid, on a local process pool or a
Dask cluster, every point saved as it finishes, a rerun resuming where the last one stopped.

    sweep("arm.toml", {"goal_x": xs, "goal_y": ys, "t_final": [0.8, 1.0]}, out="map")

The grid is the Cartesian product of its axes, each a problem-file key and its values:

  goal_x, goal_y     the goal tip point [m] (together; the file's [goal] becomes tip = [x, y],
                     its elbow kept when the file gives one, else "nearest": the inverse
                     kinematics branch nearest to the start); a point out of reach is a row
                     with status 'unreachable'
  t_final            [s], or any other key of the problem file by its dotted path:
                     "arm.links[0].EI", "arm.links[*].EI" (every link), "motors.stall_torque",
                     "constraints.d_max", "solver.max_iterations", ...

The output folder `out`:

  sweep.json                  the sweep definition (problem data, axes, solver settings); a
                              rerun with another definition is refused (SweepDefinitionError)
  points/<key>/row.json       the point's summary row; its presence marks the point done
  points/<key>/result.json    + trajectory.npz, trajectory.csv: Result.save of the solve
  summary.csv, summary.parquet  one row per grid point (SUMMARY_COLUMNS; parquet needs pyarrow)
  payload_map.png ...         the figures (plot_sweep; the CLI writes them)

A point is written into a temporary folder and renamed into place, so a run killed at any
moment leaves either a complete point or none; a rerun skips the complete ones and solves
the others. A task is a pure function of (problem data, point): a retried task (Dask retries
the tasks of a killed worker) finds the point done, or writes the same result. Points whose
solve fails are rows too: status 'unreachable' (goal out of reach), 'invalid' (the point's
problem is refused, e.g. the motors cannot hold the arm there), 'error' (an exception in
the solve, message naming it), or the Result's status ('converged', 'max_iterations',
'lp_infeasible', 'not_verified', ...). The summary of an interrupted run lists the points
not yet solved with status 'pending'.

dask.distributed (client=) and pyarrow (summary.parquet) are optional:
pip install flexdlcc[sweep].

Modules, one job each:

- grid: the axes, their values from the command line, the problem data of each point;
- definition: the sweep definition (sweep.json), checked, and the output folder it claims;
- point: one point solved and saved (the task), and the constraints binding at its result;
- storage: rows, points written whole or not at all, the summary, a sweep read back;
- schedulers: the local process pool and the Dask cluster;
- progress: the progress display;
- run: sweep(), the above in order;
- figures: plot_sweep().
"""
from __future__ import annotations

from .definition import FORMAT
from .errors import INSTALL_HINT, SweepDefinitionError, SweepError
from .figures import plot_sweep
from .grid import GOAL_AXES, GOAL_GRID_FORM, SET_FORM, VALUES_FORM, goal_grid, parse_goal_grid, parse_set, parse_values
from .point import BIND_RTOL, binding_constraints, solve_point
from .progress import PROGRESS_INTERVAL
from .run import sweep
from .schedulers import POOL_RESTARTS
from .storage import SUMMARY_COLUMNS, SweepResult, load_sweep, write_summary

__all__ = ["sweep", "solve_point", "load_sweep", "plot_sweep", "goal_grid", "SweepResult", "SweepError",
           "SweepDefinitionError", "SUMMARY_COLUMNS", "GOAL_AXES", "binding_constraints",
           "parse_goal_grid", "parse_values", "parse_set"]
