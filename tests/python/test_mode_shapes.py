"""Clamped-mass mode shapes (Link.mode_shapes, docs/method.md §1.1).

A link clamped at its hub carrying the outboard arm as a rigid body at its tip. The references
are independent of the core: the characteristic equation solved here by brentq, the clamped-free
Rayleigh-Ritz sequence of the same arm (an upper bound that falls onto the exact value), and the
outboard bodies summed by hand.
"""
from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest
from scipy.optimize import brentq

try:
    import tomllib
except ImportError:  # Python < 3.11
    import tomli as tomllib

from flexdlcc import Arm, Link, cases
from flexdlcc import _core
from flexdlcc.problem_file import ProblemFileError, parse_problem

from _problems import one_link_toml


def tip_body_root(k: int, rm: float, rj: float) -> float:
    """k-th root of the clamped-mass frequency equation in its textbook form, divided by
    cosh x (so that it stays finite): 1 + cos cosh + rm x (cos sinh - sin cosh)
    - rj x^3 (cos sinh + sin cosh) + rm rj x^4 (1 - cos cosh) = 0, by brentq on a scan."""
    def f(x):
        c, s, ch, sh = math.cos(x), math.sin(x), math.cosh(x), math.sinh(x)
        return (1 + c * ch + rm * x * (c * sh - s * ch) - rj * x ** 3 * (c * sh + s * ch)
                + rm * rj * x ** 4 * (1 - c * ch)) / ch
    xs = np.linspace(1e-6, 4 * k + 2, 4000 * k)
    roots = [brentq(f, a, b, xtol=1e-15) for a, b in zip(xs[:-1], xs[1:]) if f(a) * f(b) < 0]
    return roots[k - 1]


def locked_first_frequency(arm: Arm) -> float:
    """Lowest natural frequency [rad/s] with the joints held."""
    return float(arm.natural_frequencies(np.zeros(arm.n_coordinates), joints="locked")[1][0])


@pytest.mark.parametrize("rm, rj", [(1.0, 0.0), (0.4, 0.05), (3.0, 0.2)])
def test_roots_match_the_textbook_equation(rm, rj):
    for k in (1, 2, 3, 5):
        assert _core.clamped_mass_root(k, rm, rj) == pytest.approx(tip_body_root(k, rm, rj), rel=1e-12)


@pytest.mark.parametrize("tip_mass, tip_inertia", [(1.2, 0.0), (0.6, 0.05)])
def test_one_clamped_mass_mode_gives_the_exact_first_frequency(tip_mass, tip_inertia):
    """One link on a hub held still, end effector (tip_mass, tip_inertia): the clamped-mass mode
    is the exact eigenfunction, so one of them gives the beam's first frequency; clamped-free
    modes approach it from above (Rayleigh-Ritz), and need many more for the same figure."""
    L, mu, EI = 1.0, 1.2, 20.0
    exact = tip_body_root(1, tip_mass / (mu * L), tip_inertia / (mu * L ** 3)) ** 2 * math.sqrt(EI / (mu * L ** 4))

    def arm(shapes, modes):
        return Arm([Link(L, mu, EI, modes=modes, mode_shapes=shapes)], tip_mass=tip_mass, tip_inertia=tip_inertia)

    assert locked_first_frequency(arm("clamped-mass", 1)) == pytest.approx(exact, rel=1e-10)
    assert locked_first_frequency(arm("clamped-mass", 3)) == pytest.approx(exact, rel=1e-10)
    free = [locked_first_frequency(arm("clamped-free", n)) for n in (1, 2, 4, 12)]
    assert all(w >= exact * (1 - 1e-12) for w in free)
    assert all(a >= b * (1 - 1e-12) for a, b in zip(free, free[1:]))
    assert free[-1] == pytest.approx(exact, rel=1e-3)
    assert free[0] - exact > 1e3 * abs(locked_first_frequency(arm("clamped-mass", 1)) - exact)


def test_fewer_modes_for_the_hub_arm_frequencies():
    """The paper arm on 0.01 kg m^2 hubs, joints free: the four lowest elastic frequencies of
    two clamped-mass modes per link lie within 1e-4 of the six-mode values, those of four
    clamped-free modes up to 0.3 % off, and one clamped-mass mode gives the first pair as
    well as six clamped-free ones."""
    def elastic(shapes, modes):
        arm, _ = cases.paper_two_link_arm(modes=modes, hub_inertia=0.01, mode_shapes=shapes)
        z = np.zeros(arm.n_coordinates)
        z[1] = math.pi / 2
        w = arm.natural_frequencies(z, joints="free")[1]
        return w[w > 1e-6][:4]
    ref = elastic("clamped-mass", 6)
    assert np.allclose(elastic("clamped-free", 6), ref, rtol=3e-3)
    err = lambda shapes, modes, k=4: np.abs(elastic(shapes, modes)[:k] / ref[:k] - 1).max()
    assert err("clamped-mass", 2) < 1e-4
    assert err("clamped-free", 4) > 2e-3
    assert err("clamped-mass", 1, 2) < 1e-3 < err("clamped-free", 1, 2)


def test_shape_tip_bodies_by_hand():
    links = [Link(0.8, 0.9, 40.0, modes=2, hub_mass=0.5, hub_inertia=0.01, mode_shapes="clamped-mass"),
             Link(0.6, 0.6, 20.0, modes=1, hub_mass=0.3, hub_inertia=0.005),
             Link(0.5, 0.4, 10.0, modes=1, hub_mass=0.2, hub_inertia=0.002, mode_shapes="clamped-mass")]
    arm = Arm(links, tip_mass=0.1, tip_inertia=0.003)
    bodies = arm.shape_tip_bodies()
    # Link 1 carries hubs 2 and 3, links 2 and 3 and the end effector, through a free joint.
    assert bodies[0] == pytest.approx((0.3 + 0.6 * 0.6 + 0.2 + 0.5 * 0.4 + 0.1, 0.0))
    assert bodies[1] == (0.0, 0.0)
    assert bodies[2] == pytest.approx((0.1, 0.003))
    # The core's shapes are those of these bodies: the link's omega is the clamped-mass one.
    L, mu, EI = 0.8, 0.9, 40.0
    rm, rj = bodies[0][0] / (mu * L), bodies[0][1] / (mu * L ** 3)
    for k in (1, 2):
        w = tip_body_root(k, rm, rj) ** 2 * math.sqrt(EI / (mu * L ** 4))
        assert arm.link_constants(0)["omega"][k - 1] == pytest.approx(w, rel=1e-12)


def test_the_paper_case_keeps_clamped_free_modes():
    p = cases.paper_two_link()
    assert all(l.mode_shapes == "clamped-free" for l in p.arm.links)
    assert p.arm.shape_tip_bodies() == [(0.0, 0.0), (0.0, 0.0)]


def test_mode_shapes_survive_copies_and_files():
    arm, _ = cases.paper_two_link_arm(modes=2, mode_shapes="clamped-mass")
    for copy in (Arm.from_dict(arm.to_dict()), pickle.loads(pickle.dumps(arm)), arm.with_modes(4)):
        assert [l.mode_shapes for l in copy.links] == ["clamped-mass", "clamped-mass"]
    assert arm.with_modes(4).link_constants(1)["omega"][0] == pytest.approx(arm.link_constants(1)["omega"][0], rel=1e-12)
    old = arm.to_dict()
    for l in old["links"]:
        del l["mode_shapes"]  # a result file written before the key existed
    assert [l.mode_shapes for l in Arm.from_dict(old).links] == ["clamped-free", "clamped-free"]
    assert dataclasses.replace(arm.links[0], modes=3).mode_shapes == "clamped-mass"


PROBLEM = one_link_toml(50.0, mass_per_length=0.5, hub_inertia=0.05, link_extra='mode_shapes = "clamped-mass"',
                        stall_torque=1.0, no_load_speed="10.0", goal=0.5)


def test_problem_file_key_and_errors():
    pf = parse_problem(tomllib.loads(PROBLEM), "p.toml")
    assert pf.problem.arm.links[0].mode_shapes == "clamped-mass"
    assert pf.problem.arm.shape_tip_bodies() == [(0.1, 0.0)]
    with pytest.raises(ProblemFileError, match=r"arm\.links\[0\]\.mode_shapes.*clamped-free"):
        parse_problem(tomllib.loads(PROBLEM.replace('"clamped-mass"', '"pinned"')), "p.toml")
    with pytest.raises(ValueError, match="mode_shapes must be one of clamped-free, clamped-mass, got 'pinned'"):
        Link(1.0, 1.0, 1.0, mode_shapes="pinned")


def test_cli_case_mode_shapes(tmp_path):
    """`flexdlcc case --mode-shapes clamped-mass`: the result's arm says so; a bad name is exit 2."""
    import json
    import subprocess
    import sys
    run = lambda *a: subprocess.run([sys.executable, "-m", "flexdlcc", *a], capture_output=True, text=True, timeout=600)
    p = run("case", "stiff-one-link", "--mode-shapes", "clamped-mass", "--max-iterations", "3", "--quiet", "--json")
    assert p.returncode in (0, 1, 3), p.stderr
    links = json.loads(p.stdout)["problem"]["arm"]["links"]
    assert [l["mode_shapes"] for l in links] == ["clamped-mass"]
    p = run("case", "stiff-one-link", "--mode-shapes", "pinned", "--quiet")
    assert p.returncode == 2 and "--mode-shapes" in p.stderr


def shape_peak(rm: float, k: int) -> float:
    """max |phi_k| / |phi_k(L)| of the clamped-mass shape (tip mass ratio rm, no inertia) from
    its closed form, phi = cosh - cos - s (sinh - sin), s from the tip's shear condition."""
    x = tip_body_root(k, rm, 0.0)
    b = rm * x
    s = (math.sinh(x) - math.sin(x) + b * (math.cosh(x) - math.cos(x))) / (
        math.cosh(x) + math.cos(x) + b * (math.sinh(x) - math.sin(x)))
    u = np.linspace(0.0, x, 20001)
    phi = np.cosh(u) - np.cos(u) - s * (np.sinh(u) - np.sin(u))
    return float(np.abs(phi).max() / abs(phi[-1]))


def test_final_rows_bound_the_peak_deflection_of_each_mode():
    """Problem.final_weights: 1 for joints and clamped-free modes (which peak at the tip), the
    shape's peak along the link for a clamped-mass mode; the verification measures the final
    deflection the same way."""
    from flexdlcc.verify import group_errors
    free = cases.paper_two_link(modes=2, hub_inertia=0.01)
    assert np.array_equal(free.final_weights(), np.ones(2 * free.arm.n_coordinates))
    p = cases.paper_two_link(modes=2, hub_inertia=0.01, mode_shapes="clamped-mass")
    arm = p.arm
    peaks = arm.modal_peaks()
    for i, (mass, _) in enumerate(arm.shape_tip_bodies()):
        rm = mass / arm.links[i].mass
        for k in (1, 2):
            assert peaks[2 * i + k - 1] == pytest.approx(shape_peak(rm, k), rel=1e-5)
    assert peaks[0] == 1.0 and 100 < peaks[1] < 110
    n, n1 = arm.n_links, arm.n_coordinates
    w = p.final_weights()
    assert np.array_equal(w, np.concatenate([np.ones(n), peaks, np.ones(n), peaks]))
    X = p.X_final.copy()
    X[n + 1] += 1e-6       # link 1, mode 2: 1 um at the tip, ~0.1 mm inside the link
    X[n1 + n + 3] += 2e-6  # link 2, mode 2 rate
    e = group_errors(p, X)
    assert e["deflection"] == pytest.approx(1e-6 * peaks[1])
    assert e["deflection_rate"] == pytest.approx(2e-6 * peaks[3])
    assert e["joint_position"] == 0.0
