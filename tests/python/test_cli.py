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
    assert p.returncode in (0, 1), p.stderr
    summary = json.loads(p.stdout)  # stdout is JSON only
    assert summary["problem"]["set_points"] == 6
    assert summary["iterations"] >= 1
    assert (p.returncode == 0) == (summary["status"] == "converged" and summary["verified"])
    for f in ("result.json", "trajectory.npz", "trajectory.csv"):
        assert (out / f).stat().st_size > 0


def test_bad_input_exit_code_2():
    p = run("case", "paper-two-link", "--d-max", "-1", "--quiet")
    assert p.returncode == 2
    assert "d_max" in p.stderr
    p = run("case", "no-such-case")
    assert p.returncode == 2
