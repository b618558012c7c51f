"""The README's promises: its Python example runs and prints what the README says, its set-up
commands name things that exist, and its links point at files of the repository."""
import os
import pathlib
import re
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()


def _blocks(lang):
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def test_readme_is_short():
    assert len(README.encode()) <= 8192


def test_python_example_prints_what_the_readme_says(tmp_path):
    import flexdlcc
    (code,) = _blocks("python")
    (expected,) = _blocks("text")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.path.dirname(os.path.dirname(flexdlcc.__file__)) + os.pathsep + env.get("PYTHONPATH", "")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == expected.split(), (p.stdout, expected)
    assert (tmp_path / "out" / "result.json").is_file()


def test_setup_commands_name_what_exists():
    from flexdlcc.cli import CASES
    bash = "\n".join(_blocks("bash"))
    assert "python3 -m venv .venv && .venv/bin/pip install . && .venv/bin/flexdlcc case stiff-one-link --converge --max-modes 1" in bash
    assert "stiff-one-link" in CASES and "paper-two-link" in CASES
    assert "bash tests/run_tests.sh" in bash and (ROOT / "tests" / "run_tests.sh").is_file()
    for example in re.findall(r"examples/\S+\.toml", README):
        assert (ROOT / example).is_file(), example


def test_links_point_at_files():
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README)
    assert targets
    for t in targets:
        if "://" not in t:
            assert (ROOT / t).exists(), t
    assert "SPEC" not in README and "session" not in README.lower()


def test_the_core_example_in_method_md_runs(tmp_path):
    """docs/method.md's example of the core called directly (the bindings' API)."""
    import flexdlcc
    method = (ROOT / "docs" / "method.md").read_text()
    (code,) = re.findall(r"```python\n(.*?)```", method, flags=re.S)
    code += "\nassert X.shape == (p.set_points + 1, p.arm.n_state) and lin.m == p.set_points and f.shape == (4,)\n"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.path.dirname(os.path.dirname(flexdlcc.__file__)) + os.pathsep + env.get("PYTHONPATH", "")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env,
                       timeout=120)
    assert p.returncode == 0, p.stderr
