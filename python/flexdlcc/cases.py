"""Built-in reference cases (SPEC section 6)."""
from __future__ import annotations

from .model import Arm, Link, Motor

#: Appendix I of the paper: E = 2.06e11 N/m^2, I = 9.9e-12 m^4, L = 1.05 m, mu = 4.05e-3 kg/m.
PAPER_E = 2.06e11
PAPER_I = 9.9e-12
PAPER_L = 1.05
PAPER_MU = 4.05e-3
PAPER_TIP_MASS = 0.1
PAPER_STALL_TORQUE = 0.63
PAPER_NO_LOAD_SPEED = 3.5


def paper_two_link_arm(modes: int = 1) -> tuple[Arm, list[Motor]]:
    """The two-link arm of the paper's Appendix I and its two motors.

    One clamped-free mode per link by default, horizontal plane (no gravity), hubs massless,
    end-effector mass 0.1 kg; motors: stall torque 0.63 N m, no-load speed 3.5 rad/s
    (K2 = 0.18 N m s/rad)."""
    link = Link(PAPER_L, PAPER_MU, PAPER_E * PAPER_I, modes=modes)
    arm = Arm([link, link], tip_mass=PAPER_TIP_MASS)
    motor = Motor(PAPER_STALL_TORQUE, PAPER_NO_LOAD_SPEED)
    return arm, [motor, motor]
