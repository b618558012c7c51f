"""Bench rows measured in their own interpreter: one C++ thread, a time limit, the row printed
by the child as a line `ROW <json>`."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time


def run_child(code: str, args: list[str], row: dict, timeout: float) -> dict:
    """Run `code` with `args` in a new interpreter (OMP_NUM_THREADS=1, warnings off) for at most
    `timeout` seconds: `row` updated with the child's last ROW line, or its failure (status
    'error' with the last line of stderr, or 'did not finish in N s')."""
    env = dict(os.environ, PYTHONWARNINGS="ignore", OMP_NUM_THREADS="1")
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True, text=True,
                           timeout=timeout)
    except subprocess.TimeoutExpired:
        return {**row, "status": f"did not finish in {timeout:g} s", "seconds": time.perf_counter() - t0}
    lines = [l for l in p.stdout.splitlines() if l.startswith("ROW ")]
    if p.returncode != 0 or not lines:
        return {**row, "status": "error", "error": (p.stderr.strip().splitlines() or ["?"])[-1]}
    return {**row, **json.loads(lines[-1][4:])}


def fmt(x, spec: str) -> str:
    """x formatted by spec, '-' for None."""
    return "-" if x is None else format(x, spec)


def stamp(script: str, argv: list[str] | None) -> dict:
    """What a bench run records of itself: the command, the date (UTC) and the commit."""
    import pathlib
    root = pathlib.Path(__file__).resolve().parents[1]
    git = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True).stdout.strip()
    return dict(command=f"python3 bench/{script} " + " ".join(argv if argv is not None else sys.argv[1:]),
                date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), git=git)


def run_label(meta: dict, note: str = "") -> str:
    """How a row names the run that made it: command (date, commit[; note])."""
    return f"{meta['command']} ({meta['date']}, git {meta['git']}{'; ' + note if note else ''})"
