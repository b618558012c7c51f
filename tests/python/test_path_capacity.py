"""The capacity along a given path in continuous time (flexdlcc.path_capacity)."""
import math

import numpy as np
import pytest

from flexdlcc import Arm, Link, cases
from flexdlcc.path_capacity import PathCapacity, joint_motion, path_capacity, path_torques_continuous
from flexdlcc.problem import rigid_counterpart

L, MU, TIP = cases.PAPER_L, cases.PAPER_MU, cases.PAPER_TIP_MASS
K1, K2 = cases.PAPER_STALL_TORQUE, cases.PAPER_STALL_TORQUE / cases.PAPER_NO_LOAD_SPEED


def _rigid_paper_torques(t, mp):
    """Joint torques of the rigid paper arm along eq. 41, derived here and not by the model:
    two uniform links (mass mu L, inertia about the joint m L^2 / 3), massless hubs, the tip
    mass and the payload a point at the end, no gravity; relative joint angles from the
    closed-form inverse kinematics (elbow as at the start), their rates through the tip
    Jacobian of the analytic tip speeds and accelerations."""
    x, y = L + (-t ** 2 / 2 + t ** 3 / 3), L + (-t ** 3 / 3 + t ** 4 / 4)
    xd, yd = -t + t ** 2, -t ** 2 + t ** 3
    xdd, ydd = -1 + 2 * t, -2 * t + 3 * t ** 2
    q2 = np.arccos((x ** 2 + y ** 2 - 2 * L ** 2) / (2 * L ** 2))  # elbow up: q2 = +pi/2 at the start
    q1 = np.arctan2(y, x) - np.arctan2(L * np.sin(q2), L + L * np.cos(q2))
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q1 + q2), np.cos(q1 + q2)
    qd = np.empty((len(t), 2))
    qdd = np.empty((len(t), 2))
    for k in range(len(t)):
        J = np.array([[-L * s1[k] - L * s12[k], -L * s12[k]], [L * c1[k] + L * c12[k], L * c12[k]]])
        qd[k] = np.linalg.solve(J, [xd[k], yd[k]])
        w1, w12 = qd[k, 0], qd[k, 0] + qd[k, 1]
        Jdqd = np.array([-L * c1[k] * w1 ** 2 - L * c12[k] * w12 ** 2, -L * s1[k] * w1 ** 2 - L * s12[k] * w12 ** 2])
        qdd[k] = np.linalg.solve(J, np.array([xdd[k], ydd[k]]) - Jdqd)
    ml, mt = MU * L, TIP + mp
    c2, s2 = np.cos(q2), np.sin(q2)
    M11 = ml * L ** 2 / 3 + ml * (L ** 2 / 3 + L ** 2 + L ** 2 * c2) + mt * (2 * L ** 2 + 2 * L ** 2 * c2)
    M12 = ml * (L ** 2 / 3 + L ** 2 * c2 / 2) + mt * (L ** 2 + L ** 2 * c2)
    M22 = ml * L ** 2 / 3 + mt * L ** 2
    H = L * (ml * L / 2 + mt * L) * s2
    tau1 = M11 * qdd[:, 0] + M12 * qdd[:, 1] - H * (2 * qd[:, 0] * qd[:, 1] + qd[:, 1] ** 2)
    tau2 = M12 * qdd[:, 0] + M22 * qdd[:, 1] + H * qd[:, 0] ** 2
    return np.column_stack([tau1, tau2]), qd


def test_the_rigid_paper_path_capacity_is_the_closed_form():
    """Rigid links along eq. 41: the capacity is where the affine torques first meet a motor
    line, here computed from an independent derivation of the rigid arm: 0.4229 kg, joint 2
    at t = 1 s (the path ends at rest with a non-zero acceleration)."""
    p = rigid_counterpart(cases.paper_two_link_path(path_end="impose"))
    c = path_capacity(p)
    t = np.linspace(0.0, 1.0, 20001)
    tau0, qd = _rigid_paper_torques(t, 0.0)
    b = _rigid_paper_torques(t, 1.0)[0] - tau0
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = np.minimum(np.where(b > 0, (K1 - K2 * qd - tau0) / b, np.inf),
                           np.where(b < 0, (-K1 - K2 * qd - tau0) / b, np.inf))
    assert c.feasible and c.rigid and c.simulations == 0
    assert c.payload_mass == pytest.approx(cross.min(), rel=1e-6) and c.payload_mass == pytest.approx(0.42287, abs=1e-5)
    assert c.binding == {"family": "torque_bound", "joint": 1, "t": pytest.approx(1.0)}
    assert c.final_error is not None and c.final_error < 1e-3  # the path ends at the goal, at rest
    tau, _ = _rigid_paper_torques(c.t, c.payload_mass)
    assert np.abs(c.torques - tau).max() < 1e-6
    assert "0.422867 kg, bound by the torque bound of joint 2 at t = 1 s" in c.text()


def test_the_flexible_path_torques_drive_the_model_along_the_path():
    """On the flexible paper arm the torques come from the modal equations under the prescribed
    joints; the model's own forward simulation under them (an independent integrator) stays on
    the path, and the capacity is a root of the margin: a motor line touched, crossed 0.1 %
    above it."""
    p = cases.paper_two_link_path()
    c = path_capacity(p)
    assert c.feasible and not c.rigid and c.simulations > 3
    assert c.payload_mass == pytest.approx(1.48735, rel=1e-4)
    assert c.binding["family"] == "torque_bound" and c.binding["joint"] == 1
    t = np.linspace(0.0, 1.0, 2001)
    mo = path_torques_continuous(p, c.payload_mass, t)
    sim = p.arm.simulate(p.X_initial, t, mo["torques"], c.payload_mass, torque="linear", rtol=1e-10)
    assert np.abs(sim.states[:, :2] - joint_motion(p, t)[0]).max() < 1e-6
    assert np.abs(sim.states - mo["states"]).max() < 1e-4
    line = K1 - np.abs(c.torques + K2 * c.joint_speeds)
    assert line.min() == pytest.approx(0.0, abs=1e-6)
    over = path_torques_continuous(p, 1.001 * c.payload_mass)
    assert (K1 - np.abs(over["torques"] + K2 * over["joint_speeds"])).min() < 0


def test_a_tip_bound_along_the_path_binds_or_refuses():
    """d_max 0.05 m on the paper path: the tip touches the bound at the capacity (far below the
    motors' 1.487 kg); 0.04 m is broken at 0 kg already, the path leaving no choice."""
    c = path_capacity(cases.paper_two_link_path(d_max=0.05))
    assert c.feasible and c.binding["family"] == "tip_deflection" and 0.05 < c.payload_mass < 0.07
    assert c.tip_deflection.max() == pytest.approx(0.05, rel=1e-4)
    none = path_capacity(cases.paper_two_link_path(d_max=0.04))
    assert not none.feasible and none.payload_mass == 0.0 and none.binding["family"] == "tip_deflection"
    assert none.simulations == 1 and "no payload follows the path" in none.text()


def test_a_stiffer_link_tends_to_the_rigid_capacity():
    """Along a rest-to-rest quintic tip line the modes ring only from the jerk at the start, so
    the torque beyond the rigid arm's falls as the links stiffen (as 1 / omega): the capacity
    climbs towards the rigid counterpart's with EI."""
    a, b = np.array([L, L]), cases.paper_tip_path([1.0])[0]

    def line(t):
        s = 10 * t ** 3 - 15 * t ** 4 + 6 * t ** 5
        return a + np.outer(s, b - a)

    caps = []
    for stiffer in (1e2, 1e4):
        link = Link(L, MU, cases.PAPER_E * cases.PAPER_I * stiffer, modes=1)
        p = cases.paper_two_link(path=line).replace(arm=Arm([link, link], tip_mass=TIP))
        caps.append(path_capacity(p).payload_mass)
    rigid = path_capacity(rigid_counterpart(p)).payload_mass
    assert caps[0] < caps[1] < rigid and rigid - caps[1] < 0.3 * (rigid - caps[0])


def test_path_capacity_needs_a_path_and_serialises():
    with pytest.raises(ValueError, match="needs a problem with a given path"):
        path_capacity(cases.paper_two_link())
    with pytest.raises(ValueError, match="payload_upper"):
        path_capacity(cases.paper_two_link_path(), payload_upper=-1.0)
    capped = path_capacity(cases.paper_two_link_path(payload_max=0.3))  # below the motors' 1.487 kg
    assert capped.payload_mass == 0.3 and capped.binding["family"] == "payload_max"
    assert max(mp for mp, _ in capped.searched) == 0.3
    c = path_capacity(rigid_counterpart(cases.paper_two_link_path()))
    d = c.to_dict()
    assert isinstance(c, PathCapacity) and d["payload_mass"] == c.payload_mass and len(d["t"]) == len(c.t)
    assert d["binding"]["family"] == "torque_bound" and d["final_error"] is None  # path_end 'report'
