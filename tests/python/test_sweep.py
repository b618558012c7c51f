"""flexdlcc.sweep and `flexdlcc sweep`: payload maps on a local pool and on a real Dask
LocalCluster (two worker processes), a worker killed mid-run, reruns that recompute nothing
finished, failed points as rows, results equal to serial solves."""
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from flexdlcc.solver import SolverOptions, solve
from flexdlcc.problem_file import ProblemFileError, parse_problem, tomllib
from flexdlcc.sweep import (SweepDefinitionError, SweepError, goal_grid, load_sweep, parse_goal_grid, parse_set,
                            parse_values, solve_point, sweep)
from flexdlcc.sweep.grid import grid_points as _points, point_data as _point_data

# A rigid two-link arm in the plane: each point solves in 0.02 to 1 s. Over the grid below
# some points converge and verify, some stop at max_iterations or are infeasible, some goals
# are out of reach (the arm reaches 1 m).
ARM2 = """
name = "rigid-two-link"
t_final = 1.0
set_points = 20
[arm]
[[arm.links]]
length = 0.5
mass_per_length = 1.0
EI = 300.0
modes = 0
hub_inertia = 0.05
[[arm.links]]
length = 0.5
mass_per_length = 1.0
EI = 300.0
modes = 0
hub_inertia = 0.02
[motors]
stall_torque = 4.0
no_load_speed = 20.0
[start]
q = [0.0, 0.5]
[goal]
tip = [0.5, 0.5]
[solver]
max_iterations = 150
"""
DATA = tomllib.loads(ARM2)
GRID = {**goal_grid(-0.2, 0.8, 3, 0.0, 1.0, 3), "t_final": [0.8, 1.2]}  # 18 points, 6 out of reach


def _serial(data, grid):
    """{key: (status, payload, iterations)} of serial in-process solves of every point."""
    out = {}
    for key, point in _points(list(grid.items())):
        try:
            pf = parse_problem(_point_data(data, point))
        except ProblemFileError as exc:
            assert "out of reach" in str(exc)
            out[key] = ("unreachable", None, 0)
            continue
        r = solve(pf.problem, SolverOptions(**{"threads": 1, **pf.solver}, progress=False))
        out[key] = (r.status, r.payload_mass, r.iterations)
    return out


@pytest.fixture(scope="module")
def serial():
    return _serial(DATA, GRID)


def _same_as_serial(rows, serial):
    assert sorted(r["key"] for r in rows) == sorted(serial)
    for r in rows:
        status, payload, iterations = serial[r["key"]]
        assert r["status"] == status, r
        assert r["iterations"] == iterations, r
        if payload is None:
            assert r["payload_mass"] is None
        else:
            assert math.isclose(r["payload_mass"], payload, rel_tol=1e-12, abs_tol=1e-15), r


def _finished(out):
    p = os.path.join(out, "points")
    return sorted(n for n in os.listdir(p) if os.path.isfile(os.path.join(p, n, "row.json"))) if os.path.isdir(p) else []


def _mtimes(out):
    return {k: os.stat(os.path.join(out, "points", k, "row.json")).st_mtime_ns for k in _finished(out)}


def _exactly_once(out, keys):
    names = os.listdir(os.path.join(out, "points"))
    assert sorted(names) == sorted(keys), "leftover temporary folders or extra points"
    with open(os.path.join(out, "summary.csv")) as f:
        lines = f.read().splitlines()[1:]
    assert sorted(l.split(",")[0] for l in lines) == sorted(keys)


# ---- grid specs ------------------------------------------------------------------------------
def test_grid_specs_and_their_errors():
    g = parse_goal_grid("-1:1:3,0.5:0.5:1")
    assert g == {"goal_x": [-1.0, 0.0, 1.0], "goal_y": [0.5]}
    assert parse_values("0.6,0.8,1", "--t-final") == [0.6, 0.8, 1]
    assert parse_values("0.5:1.5:3", "--t-final") == [0.5, 1.0, 1.5]
    assert parse_set("arm.links[*].EI=1,2,4") == ("arm.links[*].EI", [1, 2, 4])
    assert parse_set("scheme=rk4,euler") == ("scheme", ["rk4", "euler"])
    assert parse_set("start.q=[0, 0.5],[0.1, 0.5]") == ("start.q", [[0, 0.5], [0.1, 0.5]])
    for bad, what in (("1:2:3", "two ranges"), ("a:2:3,1:2:3", "not a number"), ("1:2:0,1:2:3", ">= 1"),
                      ("1:2,1:2:3", "not a range"), ("1:2:2.5,1:2:3", "not an integer")):
        with pytest.raises(SweepError, match="--goal-grid") as e:
            parse_goal_grid(bad)
        assert what in str(e.value) and "X0:X1:NX,Y0:Y1:NY" in str(e.value)
    with pytest.raises(SweepError, match="--set .*KEY=VALUES"):
        parse_set("EI")
    with pytest.raises(SweepError, match=r"not a key name"):
        parse_set("arm.links[x].EI=1")
    with pytest.raises(SweepError, match="goal_x and goal_y go together"):
        sweep(DATA, {"goal_x": [0.1]}, "unused")
    with pytest.raises(ProblemFileError, match=r"unknown key 'EIx'.*grid axis arm.links\[0\].EIx"):
        sweep(DATA, {"arm.links[0].EIx": [1]}, "unused")
    with pytest.raises(SweepError, match="index 5 is out of range"):
        sweep(DATA, {"arm.links[5].EI": [1]}, "unused")
    assert not os.path.exists("unused")


# ---- one point -------------------------------------------------------------------------------
def test_failures_are_rows_and_a_point_is_solved_once(tmp_path, monkeypatch):
    import flexdlcc.solver
    calls = []

    def boom(problem, options):
        calls.append(1)
        raise RuntimeError("boom")
    monkeypatch.setattr(flexdlcc.solver, "solve", boom)
    out = str(tmp_path)
    r = solve_point(DATA, {"goal_x": 0.3, "goal_y": 0.3}, "p1", out)
    assert r["status"] == "error" and "RuntimeError: boom" in r["message"] and r["payload_mass"] is None
    assert solve_point(DATA, {"goal_x": 0.3, "goal_y": 0.3}, "p1", out) == r and len(calls) == 1  # read back
    r = solve_point(DATA, {"goal_x": 2.0, "goal_y": 0.0}, "p2", out)
    assert r["status"] == "unreachable" and "out of reach" in r["message"]
    r = solve_point(DATA, {"arm.links[0].EI": -1.0}, "p3", out)
    assert r["status"] == "invalid" and "EI" in r["message"]
    assert _finished(out) == ["p1", "p2", "p3"] and sorted(os.listdir(tmp_path / "points")) == ["p1", "p2", "p3"]


# ---- local pool ------------------------------------------------------------------------------
def test_local_pool_equals_serial_and_a_rerun_recomputes_nothing_finished(tmp_path, serial, monkeypatch):
    out = str(tmp_path / "map")
    res = sweep(DATA, GRID, out, workers=2, progress=False)
    assert res.computed == 18 and res.skipped == 0 and res.complete
    _same_as_serial(res.rows, serial)
    _exactly_once(out, list(serial))
    assert res.counts.get("unreachable") == 6 and res.counts.get("converged", 0) >= 3
    for r in res.rows:
        if r["status"] != "unreachable":
            for f in ("result.json", "trajectory.npz", "trajectory.csv"):
                assert os.path.getsize(os.path.join(out, "points", r["key"], f)) > 0
    ok = [r for r in res.rows if r["status"] == "converged" and r["verified"]]
    assert ok and all("torque_speed" in r["binding"] for r in ok)

    before = _mtimes(out)
    res2 = sweep(DATA, GRID, out, workers=2, progress=False)
    assert res2.computed == 0 and res2.skipped == 18 and _mtimes(out) == before
    assert res2.rows == res.rows

    # What a killed run leaves: points never written, a half-written temporary folder, a
    # point folder without its row. Only those are solved again.
    import shutil
    gone = [r["key"] for r in res.rows[:4]]
    for k in gone:
        shutil.rmtree(os.path.join(out, "points", k))
    os.makedirs(os.path.join(out, "points", f".tmp-{gone[0]}-0123456789"))
    os.makedirs(os.path.join(out, "points", gone[1]))
    with open(os.path.join(out, "points", gone[1], "result.json"), "w") as f:
        f.write("{half")
    kept = {k: v for k, v in before.items() if k not in gone}
    # ... and what a worker killed mid-write during this run leaves (its point runs again)
    module = sys.modules["flexdlcc.sweep.schedulers"]
    run_local = module.run_local

    def killed_mid_write(todo, *args):
        run_local(todo, *args)
        os.makedirs(os.path.join(out, "points", f".tmp-{todo[0][0]}-9876543210"))
    monkeypatch.setattr(module, "run_local", killed_mid_write)
    res3 = sweep(DATA, GRID, out, workers=1, progress=False)
    assert res3.computed == 4 and res3.skipped == 14
    assert {k: v for k, v in _mtimes(out).items() if k not in gone} == kept
    _same_as_serial(res3.rows, serial)
    _exactly_once(out, list(serial))

    with pytest.raises(SweepDefinitionError, match="axis values"):
        sweep(DATA, {**GRID, "t_final": [0.8, 1.3]}, out, workers=1, progress=False)
    with pytest.raises(SweepDefinitionError, match=r"problem \(\[solver\]\)"):
        sweep({**DATA, "solver": {"max_iterations": 100}}, GRID, out, workers=1, progress=False)


# ---- Dask ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None) as c:
        yield c


def test_dask_worker_killed_mid_run_every_point_exactly_once(tmp_path, serial, cluster):
    import distributed
    out = str(tmp_path / "map")
    grid = dict(GRID)
    with distributed.Client(cluster) as client:
        killed = {}

        def kill_one_worker():
            t0 = time.time()
            while len(_finished(out)) < 2 and time.time() - t0 < 60:
                time.sleep(0.01)
            pids = client.run(os.getpid)  # {worker address: pid}
            killed["done"] = len(_finished(out))
            killed["pid"] = sorted(pids.values())[0]
            os.kill(killed["pid"], signal.SIGKILL)

        th = threading.Thread(target=kill_one_worker)
        th.start()
        res = sweep(DATA, grid, out, client=client, progress=False)
        th.join()
        assert killed["done"] < 18, "the sweep ended before the worker was killed"
        # the nanny restarts the killed worker; its tasks ran again elsewhere
        assert killed["pid"] not in client.run(os.getpid).values()
    assert res.complete and res.computed == 18
    _exactly_once(out, list(serial))
    _same_as_serial(res.rows, serial)
    _same_as_serial(load_sweep(out).rows, serial)


# ---- command line ----------------------------------------------------------------------------
def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "flexdlcc", "sweep", *args], capture_output=True, text=True,
                          timeout=300, **kw)


def test_cli_sweep_on_a_dask_scheduler(tmp_path, serial, cluster):
    prob = tmp_path / "arm.toml"
    prob.write_text(ARM2)
    out = tmp_path / "map"
    p = _cli(str(prob), "--goal-grid", "-0.2:0.8:3,0:1:3", "--t-final", "0.8,1.2", "--out", str(out),
             "--scheduler", cluster.scheduler_address, "--no-plots", "--json")
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["computed"] == 18
    _same_as_serial(load_sweep(str(out)).rows, serial)
    env = {**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "1s"}
    p = _cli(str(prob), "--t-final", "1", "--out", str(tmp_path / "x"), "--scheduler", "tcp://127.0.0.1:9",
             "--no-plots", env=env)
    assert p.returncode == 2 and "--scheduler tcp://127.0.0.1:9: cannot connect" in p.stderr


def test_cli_sweep_writes_the_map_and_refuses_bad_input(tmp_path, serial):
    pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq
    prob = tmp_path / "arm.toml"
    prob.write_text(ARM2)
    out = tmp_path / "map"
    spec = ["--goal-grid", "-0.2:0.8:3,0:1:3", "--t-final", "0.8,1.2"]
    p = _cli(str(prob), *spec, "--out", str(out), "--workers", "2", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["points"] == 18 and d["computed"] == 18 and d["counts"]["unreachable"] == 6
    table = pq.read_table(out / "summary.parquet").to_pylist()
    assert [r["key"] for r in table] == [k for k, _ in _points(list(GRID.items()))]
    assert set(table[0]) == {"key", "goal_x", "goal_y", "t_final", "status", "verified", "payload_mass",
                             "payload_inertia", "binding", "iterations", "seconds", "message"}
    _same_as_serial(table, serial)
    for f in ("payload_map_t_final=0.8.png", "payload_map_t_final=1.2.png", "payload_vs_t_final.png", "sweep.json"):
        assert (out / f).stat().st_size > 0
    p = _cli(str(prob), *spec, "--out", str(out), "--json", "--no-plots")
    assert p.returncode == 0 and json.loads(p.stdout)["computed"] == 0 and json.loads(p.stdout)["skipped"] == 18

    p = _cli(str(prob), "--goal-grid", "-0.2:0.8:3,0:1:4", "--out", str(out))
    assert p.returncode == 2 and "holds another sweep" in p.stderr
    p = _cli(str(prob), "--goal-grid", "0:1:3", "--out", str(tmp_path / "x"))
    assert p.returncode == 2 and "--goal-grid" in p.stderr and "X0:X1:NX,Y0:Y1:NY" in p.stderr
    p = _cli(str(prob), "--set", "arm.links[0].EI", "--out", str(tmp_path / "x"))
    assert p.returncode == 2 and "KEY=VALUES" in p.stderr
    p = _cli(str(prob), "--t-final", "0.5,-1", "--out", str(tmp_path / "x"))
    assert p.returncode == 2 and "t_final" in p.stderr and "must be > 0" in p.stderr
    assert not (tmp_path / "x").exists()


def test_cli_rerun_after_a_killed_run_recomputes_nothing_finished(tmp_path):
    prob = tmp_path / "arm.toml"
    prob.write_text(ARM2)
    out = tmp_path / "map"
    grid = ["--goal-grid", "-0.2:0.8:3,0:1:3", "--t-final", "0.8,1.0,1.2", "--workers", "1", "--no-plots"]
    proc = subprocess.Popen([sys.executable, "-m", "flexdlcc", "sweep", str(prob), *grid, "--out", str(out), "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    t0 = time.time()
    while len(_finished(str(out))) < 4 and time.time() - t0 < 120 and proc.poll() is None:
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)  # the run and its pool process, at once
    proc.wait()
    before = _mtimes(str(out))
    assert 4 <= len(before) < 27
    p = _cli(str(prob), *grid, "--out", str(out), "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["skipped"] == len(before) and d["computed"] == 27 - len(before)
    assert {k: v for k, v in _mtimes(str(out)).items() if k in before} == before
    _exactly_once(str(out), [k for k, _ in _points([("goal_x", [0] * 3), ("goal_y", [0] * 3), ("t_final", [0] * 3)])])


def test_sweep_imports_and_runs_without_dask_or_pyarrow(tmp_path):
    code = f"""
import sys
for m in ("dask", "distributed", "pyarrow"):
    sys.modules[m] = None  # not installed
import tomllib
from flexdlcc.sweep import sweep, SweepError
data = tomllib.loads({ARM2!r})
if __name__ == "__main__":
    r = sweep(data, {{"t_final": [1.0]}}, {str(tmp_path / 'm')!r}, workers=1, progress=False)
    print(r.rows[0]["status"], [f.rsplit("/", 1)[-1] for f in r.files])
    from flexdlcc.cli import main
    sys.exit(main(["sweep", "x.toml", "--t-final", "1", "--out", "o", "--scheduler", "tcp://127.0.0.1:1"]))
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert "summary.csv" in p.stdout and "summary.parquet" not in p.stdout
    assert "pip install flexdlcc[sweep]" in p.stderr
