"""An arm whose motors cannot hold it at rest under gravity has no solution at all: the problem
says so when it is made, naming the joint, the end point and the torques, instead of an ILP
that iterates for minutes and then advises a longer t_final."""
from __future__ import annotations

import time

import numpy as np
import pytest

import flexdlcc
from flexdlcc import cli


def _three_links(stall: float):
    link = flexdlcc.Link(1.0, 0.1, 50.0, modes=0)
    arm = flexdlcc.Arm([link, link, link], tip_mass=0.0, gravity=(0.0, -9.81))
    motors = [flexdlcc.Motor(stall, 10.0) for _ in range(3)]
    return arm, motors


def test_motors_that_cannot_hold_the_start_are_named_at_once():
    arm, motors = _three_links(4.0)  # joint 1 holds 0.3 kg at 1.5 m: 4.41 N m at the horizontal start
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=r"joint 1 needs 4\.41 N m to hold the arm at rest at the start .* stalls at 4 N m") as e:
        flexdlcc.Problem(arm, motors, start=[0.0, 0.0, 0.0], goal=[-1.0, 0.0, 0.0], t_final=1.0, set_points=10)
    assert time.perf_counter() - t0 < 1.0
    assert "static load capacity 0 kg" in str(e.value)
    assert "at the goal" not in str(e.value)  # hanging down at the goal, joint 1 needs 2.4 N m


def test_the_same_arm_with_stronger_motors_is_a_problem():
    arm, motors = _three_links(5.0)
    p = flexdlcc.Problem(arm, motors, start=[0.0, 0.0, 0.0], goal=[-1.0, 0.0, 0.0], t_final=1.0, set_points=10)
    assert p.slcc > 0


def test_cli_reports_it_as_bad_input(tmp_path, capsys):
    f = tmp_path / "arm.toml"
    f.write_text("""
t_final = 1.0
set_points = 10
[arm]
gravity = [0.0, -9.81]
[[arm.links]]
length = 1.0
mass_per_length = 0.1
EI = 50.0
modes = 0
[[arm.links]]
length = 1.0
mass_per_length = 0.1
EI = 50.0
modes = 0
[[arm.links]]
length = 1.0
mass_per_length = 0.1
EI = 50.0
modes = 0
[motors]
stall_torque = 4.0
no_load_speed = 10.0
[start]
q = [0.0, 0.0, 0.0]
[goal]
q = [-1.0, 0.0, 0.0]
""")
    assert cli.main(["solve", str(f), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "joint 1 needs 4.41 N m" in err
