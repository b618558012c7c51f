"""Built-in reference cases (docs/method.md §6)."""
from __future__ import annotations

import math

import numpy as np

from .kinematics import TipPoint
from .model import Arm, Link, Motor
from .problem import Problem

#: Appendix I of the paper: E = 2.06e11 N/m^2, I = 9.9e-12 m^4, L = 1.05 m, mu = 4.05e-3 kg/m.
PAPER_E = 2.06e11
PAPER_I = 9.9e-12
PAPER_L = 1.05
PAPER_MU = 4.05e-3
PAPER_TIP_MASS = 0.1
PAPER_STALL_TORQUE = 0.63
PAPER_NO_LOAD_SPEED = 3.5


def paper_two_link_arm(modes: int = 1, hub_inertia: float = 0.0,
                       mode_shapes: str = "clamped-free") -> tuple[Arm, list[Motor]]:
    """The two-link arm of the paper's Appendix I and its two motors.

    One clamped-free mode per link by default (mode_shapes: Link.mode_shapes), horizontal
    plane (no gravity), hubs massless (hub_inertia [kg m^2] adds a rotor inertia at both
    joints, which the paper does not have), end-effector mass 0.1 kg; motors: stall torque
    0.63 N m, no-load speed 3.5 rad/s (K2 = 0.18 N m s/rad)."""
    link = Link(PAPER_L, PAPER_MU, PAPER_E * PAPER_I, modes=modes, hub_inertia=hub_inertia, mode_shapes=mode_shapes)
    arm = Arm([link, link], tip_mass=PAPER_TIP_MASS)
    motor = Motor(PAPER_STALL_TORQUE, PAPER_NO_LOAD_SPEED)
    return arm, [motor, motor]

#: Paper eq. 41 with a = b = 1: x_d = L + a(-t^2/2 + t^3/3), y_d = L + b(-t^3/3 + t^4/4).
PAPER_T_FINAL = 1.0
PAPER_SET_POINTS = 30


def paper_tip_path(t, a: float = 1.0, b: float = 1.0, L: float = PAPER_L):
    """The paper's prescribed tip path (eq. 41) at times t [s] -> (len(t), 2) [m]: rest to rest
    on [0, 1] s from (L, L) to (L - a/6, L - b/12)."""
    t = np.asarray(t, dtype=float)
    return np.column_stack([L + a * (-t ** 2 / 2 + t ** 3 / 3), L + b * (-t ** 3 / 3 + t ** 4 / 4)])


def paper_two_link(d_max: float | None = None, set_points: int = PAPER_SET_POINTS, hub_inertia: float = 0.0,
                   modes: int = 1, mode_shapes: str = "clamped-free", **kwargs):
    """docs/method.md §6, optimal trajectory: the paper's arm from joint angles (0, 90 deg) (tip at
    (L, L)) to the tip point (L - 1/6, L - 1/12) m in 1 s, m = 30 set points, with the
    end-effector deflection bound d_max [m] (None: actuator constraints only). hub_inertia
    [kg m^2]: a variant with motor rotor inertia (the paper's hubs are massless); modes:
    modes per link (the paper's one), of mode_shapes (Link.mode_shapes). Further Problem
    fields may be given as keyword arguments."""
    arm, motors = paper_two_link_arm(modes=modes, hub_inertia=hub_inertia, mode_shapes=mode_shapes)
    end = paper_tip_path([PAPER_T_FINAL])[0]
    kwargs.setdefault("name", "paper-two-link")
    return Problem(arm, motors, start=np.array([0.0, np.pi / 2]), goal=TipPoint(end[0], end[1]),
                   t_final=PAPER_T_FINAL, set_points=set_points, d_max=d_max, **kwargs)


def paper_two_link_path(d_max: float | None = None, set_points: int = PAPER_SET_POINTS, hub_inertia: float = 0.0,
                        **kwargs):
    """docs/method.md §6, given path: the same task with the tip on the paper's path (eq. 41); the
    payload is the DLCC along that path (paper: 1.2 kg)."""
    kwargs.setdefault("name", "paper-two-link-path")
    return paper_two_link(d_max, set_points, hub_inertia, path=paper_tip_path, **kwargs)


#: A stiff link on a heavy hub, driven by a motor without speed limit: its capacity tends to the
#: rigid arm's, which is closed form (bang-bang, switching at t_f / 2).
STIFF_LENGTH, STIFF_MU, STIFF_EI, STIFF_HUB, STIFF_TIP_MASS, STIFF_STALL_TORQUE = 1.0, 1.0, 2000.0, 0.2, 0.1, 4.0


def stiff_rigid_capacity(hub_inertia: float = STIFF_HUB, t_final: float = 1.0, angle: float = 1.0) -> float:
    """The rigid limit [kg] of `stiff_one_link`: rest to rest over `angle` [rad] in t_final [s]
    at the stall torque K1, J = K1 t_f^2 / (4 angle) = hub + mu L^3 / 3 + (m_e + m_p) L^2."""
    J = STIFF_STALL_TORQUE * t_final ** 2 / (4 * angle)
    return (J - hub_inertia - STIFF_MU * STIFF_LENGTH ** 3 / 3) / STIFF_LENGTH ** 2 - STIFF_TIP_MASS


def stiff_one_link(d_max: float | None = None, set_points: int = 10, hub_inertia: float = STIFF_HUB,
                   modes: int = 1, mode_shapes: str = "clamped-free", **kwargs):
    """A stiff one-link arm whose converged capacity is known: L = 1 m, mu = 1 kg/m,
    EI = 2000 N m^2 (first mode near 230 rad/s free-joint), hub 0.2 kg m^2, end effector
    0.1 kg, a motor of 4 N m stall torque and no speed limit; from 0 to 1 rad in 1 s on
    set_points intervals. Its rigid limit is `stiff_rigid_capacity()` (0.3667 kg); `flexdlcc
    converge` finds 0.3676 kg, holding on the refined model. mode_shapes: Link.mode_shapes.
    Further Problem fields may be given as keyword arguments."""
    arm = Arm([Link(STIFF_LENGTH, STIFF_MU, STIFF_EI, modes=modes, hub_inertia=hub_inertia, mode_shapes=mode_shapes)],
              tip_mass=STIFF_TIP_MASS)
    kwargs.setdefault("name", "stiff-one-link")
    return Problem(arm, [Motor(STIFF_STALL_TORQUE, math.inf)], start=[0.0], goal=[1.0], t_final=1.0,
                   set_points=set_points, d_max=d_max, **kwargs)
