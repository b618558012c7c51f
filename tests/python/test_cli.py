"""The console entry point end to end in a subprocess."""
import json
import subprocess
import sys


def run(*args):
    return subprocess.run([sys.executable, "-m", "flexdlcc", *args], capture_output=True, text=True, timeout=600)


def test_case_json_and_saved_results(tmp_path):
    out = tmp_path / "res"
    p = run("case", "paper-two-link", "--set-points", "6", "--max-iterations", "3", "--quiet", "--json",
            "--out", str(out))
    assert p.returncode in (0, 1, 3), p.stderr
    summary = json.loads(p.stdout)  # stdout is JSON only
    assert summary["problem"]["set_points"] == 6
    assert summary["iterations"] >= 1
    assert (p.returncode == 0) == (summary["verdict"] == "holds")
    assert (p.returncode in (0, 3)) == (summary["status"] == "converged" and summary["verified"])
    for f in ("result.json", "trajectory.npz", "trajectory.csv"):
        assert (out / f).stat().st_size > 0


def test_case_given_path_reports_the_end_state(tmp_path):
    """--path: the summary carries the path error; the end state the path fixes is reported
    with an infinite (null) tolerance; --path-end needs --path."""
    p = run("case", "paper-two-link", "--path", "--max-iterations", "3", "--quiet", "--json")
    assert p.returncode in (0, 1, 3), p.stderr
    v = json.loads(p.stdout)["verification"]
    assert v["final_tolerance"]["deflection"] is None and v["final_tolerance"]["joint_position"] == 1e-3
    assert v["path_error"] <= 1e-4 + v["discretisation_gap"]
    p = run("case", "paper-two-link", "--path", "--path-end", "impose", "--max-iterations", "1", "--quiet", "--json")
    assert p.returncode in (0, 1, 3), p.stderr
    assert json.loads(p.stdout)["verification"]["final_tolerance"]["deflection"] == 1e-4
    p = run("case", "paper-two-link", "--path-end", "impose", "--quiet")
    assert p.returncode == 2 and "--path-end needs --path" in p.stderr


def test_bad_input_exit_code_2():
    p = run("case", "paper-two-link", "--d-max", "-1", "--quiet")
    assert p.returncode == 2
    assert "d_max" in p.stderr
    p = run("case", "no-such-case")
    assert p.returncode == 2
    # a mode continuation needs an arm with more modes than its entries, before any solve
    p = run("case", "paper-two-link", "--mode-continuation", "1", "--quiet")
    assert p.returncode == 2 and "mode_continuation" in p.stderr and "no coarser flexible model" in p.stderr
    p = run("case", "paper-two-link", "--modes", "2", "--mode-continuation", "2", "--quiet")
    assert p.returncode == 2 and "mode_continuation[0] = 2" in p.stderr and "[1, 1]" in p.stderr
    p = run("case", "paper-two-link", "--modes", "2", "--mode-continuation", "one", "--quiet")
    assert p.returncode == 2 and "--mode-continuation must be comma-separated integers" in p.stderr


def test_ctrl_c_saves_best_iterate_flagged_interrupted(tmp_path):
    """SIGINT during `flexdlcc solve`: stops after the current LP, saves the best iterate so
    far to --out with status 'interrupted', verified by re-simulation, exit code 130."""
    import os
    import signal
    import time
    problem = os.path.join(os.path.dirname(__file__), "..", "..", "examples", "paper_two_link.toml")
    out = tmp_path / "res"
    # the probes of 'best' keep it running past 30 iterations (its default start converges in 17)
    proc = subprocess.Popen([sys.executable, "-m", "flexdlcc", "solve", problem, "--max-iterations", "1000",
                             "--initial-torque", "best", "--out", str(out), "--no-plots", "--verbose"],
                            stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            # SIGINT must not be inherited as ignored (a background job without job control)
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines = []
    t0 = time.time()
    try:
        while time.time() - t0 < 300:  # wait for a few progress lines (iterations)
            line = proc.stderr.readline()
            if not line:
                break
            lines.append(line)
            if sum(1 for l in lines if l.startswith("flexdlcc DEBUG: ") and " iteration=" in l) >= 30:
                break
        assert proc.poll() is None, "".join(lines)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, "".join(lines) + stderr
    saved = json.loads((out / "result.json").read_text())
    assert saved["status"] == "interrupted"
    assert "interrupted by the user" in saved["message"]
    assert saved["iterations"] >= 30
    assert saved["verification"] is not None and "final_error" in saved["verification"]
    assert saved["payload_mass"] >= 0
    import numpy as np
    tr = np.load(out / "trajectory.npz")
    assert np.all(np.isfinite(tr["torques"])) and tr["torques"].shape == (30, 2)
