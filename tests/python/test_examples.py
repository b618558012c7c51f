"""Every shipped example solves to the outcome its header comment states: converged and
verified, with the expected payload (bench/examples.py holds the expected outcomes and runs
them all). Only the examples that solve within a minute run by default; the others take
minutes (three_link_two_modes about 26) and run with
FLEXDLCC_SLOW_EXAMPLES=1 or in bench/examples.py."""
import importlib.util
import os
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / "examples").glob("*.toml"))
_spec = importlib.util.spec_from_file_location("bench_examples", ROOT / "bench" / "examples.py")
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)

#: Examples that solve in well under a minute here (paper_two_link: 10 to 14 s,
#: vertical_gravity: 4 to 7 s).
FAST = {"paper_two_link", "vertical_gravity"}
SLOW = os.environ.get("FLEXDLCC_SLOW_EXAMPLES") == "1"


def test_every_example_has_an_expected_outcome():
    assert EXAMPLES
    for f in EXAMPLES:
        assert f.stem in bench.EXPECTED, f"{f.name}: no expected outcome in bench/examples.py"
        header = "".join(l for l in f.read_text().splitlines(keepends=True) if l.startswith("#"))
        assert re.search(r"^# Expected", header, re.M), f"{f.name}: its header does not state the expected outcome"
        e = bench.EXPECTED[f.stem]
        if "known_issue" not in e:  # the requirement: converged and verified
            assert e["status"] == "converged" and e["verified"], f.stem
            assert "converged and verified" in header, f"{f.name}: header and EXPECTED disagree"
        else:
            assert "NOT converged" in header, f"{f.name}: a known issue must be said in the header"


def _params():
    out = []
    for f in EXAMPLES:
        marks = []
        if f.stem not in FAST and not SLOW:
            marks.append(pytest.mark.skip(reason=f"takes about {bench.EXPECTED[f.stem]['seconds']:g} s: "
                                                 "FLEXDLCC_SLOW_EXAMPLES=1 or bench/examples.py"))
        if "known_issue" in bench.EXPECTED.get(f.stem, {}):
            marks.append(pytest.mark.xfail(reason=bench.EXPECTED[f.stem]["known_issue"], strict=True))
        out.append(pytest.param(f, marks=marks, id=f.stem))
    return out


@pytest.mark.parametrize("example", _params())
def test_example_converges_and_verifies(example):
    s, seconds, err = bench.solve(example, timeout=1800)
    assert s is not None, err
    assert s["status"] == "converged", s["message"]
    assert s["verified"] is True, s["verification"]["reasons"]
    # the payload its header states, to the tolerance bench/examples.py gives with the measurement
    assert bench.check(example.stem, s) == []
    v = s["verification"]
    if v["d_max"] is not None:
        assert v["peak_tip_deflection"] <= v["d_max"] * (1 + 1e-3)
